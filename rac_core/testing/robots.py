"""The robot contract: what every robot plugin must pass, checked against independent references.

A robot plugin's test module::

    from rac_core.testing import RobotContract

    class TestFranka(RobotContract):
        kind = "franka"
        expected_dof = 7

References: pinocchio (kinematics, from the same URDF) and MuJoCo (the simulator's data masks, physics).

Why one module: a plugin author subclasses one contract class; its checks and the independent
references they compare against stay with it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any, ClassVar

import numpy as np
import pytest
import torch

from rac_core.camera import Camera
from rac_core.config import CameraConfig
from rac_core.robot.arm import ArmRobot
from rac_core.robot.ik import solve_ik
from rac_core.robot.kinematics import Kinematics, rpy_matrix
from rac_core.robot.spec import RobotSpec
from rac_core.robot.urdf import load_urdf
from rac_core.robot.variants import RobotVariant
from rac_core.testing.contract import ComponentContract

__all__ = ["PinocchioReference", "RobotContract", "contract_cameras", "contract_views", "data_masks", "mask_iou", "random_joints"]


class PinocchioReference:
    """World-frame poses and Jacobians from pinocchio for the same spec (base placement applied)."""

    def __init__(self, spec: RobotSpec, urdf: str) -> None:
        import pinocchio as pin

        self._pin = pin
        self.spec = spec
        self.model = pin.buildModelFromXML(urdf)
        self.data = self.model.createData()
        self.base = pin.SE3(rpy_matrix((0.0, 0.0, spec.base_yaw)), np.array(spec.base_position, dtype=np.float64))

    def q(self, q_arm: np.ndarray, q_gripper: dict[str, float]) -> np.ndarray:
        """Pinocchio configuration for arm joints ``[J]`` and named gripper joint values.

        Pinocchio stores a continuous (unbounded revolute) joint as (cos, sin), two coordinates.
        """
        q = self._pin.neutral(self.model)
        for name, value in [*zip(self.spec.arm_joints, q_arm), *q_gripper.items()]:
            joint = self.model.joints[self.model.getJointId(name)]
            if joint.nq == 2:
                q[joint.idx_q : joint.idx_q + 2] = math.cos(value), math.sin(value)
            else:
                q[joint.idx_q] = value
        return q

    def link_frame_id(self, link: str) -> int:
        """Index of URDF link ``link``'s BODY frame.

        Pinocchio also makes a frame per joint; asking by name alone fails ("Several frames match
        the filter") where a joint and a link share a name, which URDFs allow.

        Raises:
            KeyError: the URDF has no link ``link`` (pinocchio would return an out-of-range index).
        """
        pin = self._pin
        if not self.model.existFrame(link, pin.FrameType.BODY):
            links = [f.name for f in self.model.frames if f.type == pin.FrameType.BODY]
            raise KeyError(f"no link {link!r} in the URDF; its links: {links}")
        return self.model.getFrameId(link, pin.FrameType.BODY)

    def frame(self, q: np.ndarray, name: str) -> np.ndarray:
        """[4, 4] world pose of link ``name``."""
        self._pin.framesForwardKinematics(self.model, self.data, q)
        return (self.base * self.data.oMf[self.link_frame_id(name)]).homogeneous

    def all_frames(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Every frame's [4, 4] world pose; where a joint and a link share a name, the link's."""
        self._pin.framesForwardKinematics(self.model, self.data, q)
        poses = {f.name: (self.base * self.data.oMf[i]).homogeneous for i, f in enumerate(self.model.frames)}
        poses.update({name: self.frame(q, name) for name in self._shared_names()})
        return poses

    def _shared_names(self) -> set[str]:
        """Names that a link's BODY frame shares with another frame."""
        body = self._pin.FrameType.BODY
        links = {f.name for f in self.model.frames if f.type == body}
        return {f.name for f in self.model.frames if f.type != body and f.name in links}

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """[6, J] world-frame Jacobian of the ee link (linear rows first)."""
        pin = self._pin
        frame = self.link_frame_id(self.spec.ee_link)
        jac = pin.computeFrameJacobian(self.model, self.data, q, frame, pin.LOCAL_WORLD_ALIGNED)
        cols = [self.model.joints[self.model.getJointId(n)].idx_v for n in self.spec.arm_joints]
        rb = self.base.rotation
        return np.vstack([rb @ jac[:3, cols], rb @ jac[3:, cols]])


def random_joints(kinematics: Kinematics, n: int, seed: int = 0) -> torch.Tensor:
    """[n, J] float64 joint positions uniform within the limits (continuous joints within +-pi)."""
    g = torch.Generator().manual_seed(seed)
    lower, upper = kinematics.lower.clamp_min(-math.pi), kinematics.upper.clamp_max(math.pi)
    return lower + torch.rand(n, kinematics.dof, generator=g, dtype=torch.float64) * (upper - lower)


def contract_views(width: int = 64, height: int = 48) -> list[CameraConfig]:
    """The tabletop scene's two views (front and side), where the robot's masks are used."""
    from rac_core.sim.scene import FRONT_VIEW, SIDE_VIEW

    return [view.model_copy(update={"width": width, "height": height}) for view in (FRONT_VIEW, SIDE_VIEW)]


def contract_cameras(width: int = 64, height: int = 48) -> list[Camera]:
    """The cameras of :func:`contract_views`."""
    return [view.to_camera() for view in contract_views(width, height)]


def data_masks(
    spec: RobotSpec,
    variant: RobotVariant | None,
    views: Sequence[CameraConfig],
    q_arm: np.ndarray,
    q_gripper: np.ndarray | None = None,
) -> np.ndarray:
    """Robot masks ``[B, V, H, W]`` bool as the simulator's data renderer draws them, the masks the world
    models are trained on: :class:`~rac_core.sim.render.SceneRenderer` on the tabletop scene with these
    views (``SceneConfig.supersample`` samples per pixel, a pixel set where the robot covers at least half
    of them), with everything but the robot hidden, for arm joints ``q_arm`` [B, J] and gripper joints
    ``q_gripper`` [B, G] (default: as the scene is built)."""
    import mujoco

    from rac_core.sim.render import SceneRenderer
    from rac_core.sim.scene import SceneConfig, build_scene

    config = SceneConfig(cameras=list(views))
    scene = build_scene(spec, config, variant)
    robot = np.zeros(scene.model.ngeom, dtype=bool)
    robot[scene.robot.geoms] = True
    scene.model.geom_rgba[~robot, 3] = 0.0  # MuJoCo skips invisible geoms: table, objects, pedestal
    renderer = SceneRenderer(scene, config.supersample)
    data = mujoco.MjData(scene.model)
    out = np.empty((len(q_arm), len(views), views[0].height, views[0].width), dtype=bool)
    try:
        for b in range(len(q_arm)):
            scene.robot.set_positions(data, q_arm[b], None if q_gripper is None else q_gripper[b])
            mujoco.mj_kinematics(scene.model, data)
            mujoco.mj_camlight(scene.model, data)
            out[b] = renderer.render(data, masks=True).masks
    finally:
        renderer.close()
    return out


def mask_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-mask IoU of ``[..., H, W]`` bool arrays (1 where both are empty)."""
    inter, union = (a & b).sum((-2, -1)), (a | b).sum((-2, -1))
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


def _listed(lines: list[str], limit: int = 10) -> str:
    """The first ``limit`` of ``lines``, indented one per line, and how many more were left out."""
    shown = "".join(f"\n  {line}" for line in lines[:limit])
    return shown + (f"\n  ... and {len(lines) - limit} more" if len(lines) > limit else "")


def _xyzyaw(p: np.ndarray) -> str:
    """``(x, y, z, yaw)`` or ``(x, y, z)`` of one pose row, metres and radians."""
    return "(" + ", ".join(f"{v:+.3f}" for v in p) + ")"


class RobotContract(ComponentContract):
    """Checks for a robot kind built on :class:`rac_core.robot.arm.ArmRobot` (a RobotSpec).

    Set ``kind`` and ``expected_dof``; ``mask_configs`` / ``ik_targets`` size the checks.
    """

    component = "robot"
    expected_dof: ClassVar[int]
    mask_configs: ClassVar[int] = 200
    ik_targets: ClassVar[int] = 500
    min_mask_iou: ClassVar[float] = 0.9
    # A push start moves back by about the hand's depth along the push minus 3 cm; the shipped UR5's
    # round flange and the Z1's wide jaws need up to 23 mm, a hand rotated a quarter turn 7-9 cm.
    max_push_start_travel: ClassVar[float] = 0.035

    @pytest.fixture(scope="class")
    @classmethod
    def spec(cls, built: Any) -> RobotSpec:
        assert isinstance(built, ArmRobot), f"{cls.kind!r} should build an ArmRobot, got {type(built).__name__}"
        return built.spec

    def test_resets_never_move_the_object(self, built: ArmRobot, spec: RobotSpec) -> None:
        """Push (20 seeds) and pick-and-place (5 seeds, robots with a gripper) resets start the robot clear of the object: it
        stays within 1 mm of the instance's start, and that start and the goal are the same for
        every robot (they only depend on the seed). Push starts stay within
        ``max_push_start_travel`` of the instance's nominal start."""
        from rac_core.sim.env import TabletopEnv
        from rac_core.sim.tasks import PickPlaceTask, PushTask

        def moved(env: TabletopEnv, start: np.ndarray, observed: np.ndarray) -> float:
            half = env.scene.config.objects[0].half_height
            return float(np.linalg.norm(observed[0, :3] - np.array([start[0], start[1], half])))

        push, pick = PushTask(), PickPlaceTask()
        reference = PushTask().sample(0, push_height=0.0)  # what any robot's instance of seed 0 holds
        instance = push.sample(0, spec.push_height)
        np.testing.assert_array_equal(instance.object_start, reference.object_start)
        np.testing.assert_array_equal(instance.object_goal, reference.object_goal)
        moves: dict[str, float] = {}
        push_travel: dict[int, float] = {}
        tasks = [(push, push.scene(), range(20))] + ([(pick, pick.scene(), range(5))] if spec.gripper_joints else [])
        for task, scene, seeds in tasks:
            env = TabletopEnv(spec, scene, built.variant)
            try:
                for seed in seeds:
                    inst = push.sample(seed, spec.push_height) if task is push else pick.sample(seed)
                    obs = task.reset(env, inst)
                    moves[f"{task.name} seed {seed}"] = moved(env, inst.object_start, obs.object_poses)
                    if task is push:
                        push_travel[seed] = float(np.linalg.norm(obs.ee_pose[:2] - inst.ee_start[:2]))
            finally:
                env.close()
        bad = {k: v for k, v in moves.items() if v > 1e-3}
        assert not bad, f"{spec.name}: resets moved the object (> 1 mm): " + ", ".join(f"{k}: {v * 1000:.1f} mm" for k, v in bad.items())
        far = {seed: v for seed, v in push_travel.items() if v > self.max_push_start_travel}
        assert not far, (
            f"{spec.name}: push starts moved back more than {self.max_push_start_travel * 1000:.0f} mm to clear the object "
            + ", ".join(f"(seed {seed}: {v * 1000:.0f} mm)" for seed, v in far.items())
            + "; the hand is deep along the push: check ee_down_rpy's yaw (at yaw 0 the hand should close along world x "
            "and push along world y, its thin side)"
        )

    def test_hand_pushes_the_object_to_its_goal(self, built: ArmRobot, spec: RobotSpec) -> None:
        """The scripted straight-line push (:class:`~rac_core.sim.scripted.ScriptedPush`, tool point
        at ``push_height``) brings the object to its goal on seeds 0-4: a hand whose tool point
        sits in free space (between splayed fingers, above a short flange) passes over or around
        the object instead."""
        from rac_core.sim.env import TabletopEnv
        from rac_core.sim.scripted import ScriptedPush
        from rac_core.sim.tasks import PushTask

        task = PushTask()
        env = TabletopEnv(spec, task.scene(), built.variant)
        missed = {}
        try:
            for seed in range(5):
                instance = task.sample(seed, spec.push_height)
                obs, script = task.reset(env, instance), ScriptedPush(instance)
                for _ in range(task.steps):
                    obs = env.step(script.action(obs))
                if not task.success(obs, instance):
                    moved = np.linalg.norm(obs.object_poses[0, :2] - instance.object_start[:2])
                    missed[seed] = (task.distance(obs, instance), moved)
        finally:
            env.close()
        assert not missed, f"{spec.name}: the scripted push missed its goal: " + ", ".join(
            f"seed {seed}: {d * 100:.1f} cm from the goal, object moved {m * 100:.1f} cm" for seed, (d, m) in missed.items()
        ) + " (check push_height and ee_offset: the tool point should be just above the hand's lowest point)"

    def test_gripper_lifts_the_block_or_is_refused(self, built: ArmRobot, spec: RobotSpec) -> None:
        """A robot with gripper joints closes them on the pick-and-place block and lifts it
        (:func:`~rac_core.sim.grasp.measure_grasp`); one without is refused by pick-and-place with
        an error naming it."""
        from rac_core.sim.env import TabletopEnv
        from rac_core.sim.grasp import GripperError, measure_grasp
        from rac_core.sim.tasks import PickPlaceTask

        task = PickPlaceTask()
        if not spec.gripper_joints:
            with pytest.raises(GripperError, match=f"robot '{spec.name}' has no gripper"):
                task.check_robot(spec)
            return
        env = TabletopEnv(spec, task.scene(), built.variant)
        try:
            measure_grasp(env)  # raises GripperError naming what it tried
        finally:
            env.close()

    def test_arm_reaches_its_commanded_targets(self, built: ArmRobot, spec: RobotSpec) -> None:
        """20 random 5-D actions in the simulator: the end effector ends within 2 mm (median) and
        0.02 rad of yaw of each commanded target (weak gains or joint friction would show here)."""
        from rac_core.testing.tracking import tracking_errors

        errors = tracking_errors(spec, built.variant, actions=20)
        position, yaw = float(np.median(errors.position_mm)), float(np.median(errors.yaw_rad))
        assert position <= 2.0 and yaw <= 0.02, (
            f"{spec.name}: the arm misses its targets by {position:.1f} mm and {yaw:.3f} rad (median; need <= 2 mm, "
            f"0.02 rad); worst: {errors.worst()}"
        )

    def test_every_link_with_geometry_renders(self, built: ArmRobot, spec: RobotSpec) -> None:
        """Every URDF link with a visual or collision element has triangles in MuJoCo's model and
        triangles in the torch mask renderer: a link dropped by both would still pass the IoU check."""
        import xml.etree.ElementTree as ET

        from rac_core.robot.mask_renderer import TorchMaskRenderer, link_triangles

        root = ET.fromstring(load_urdf(spec))
        shaped = [link.get("name", "") for link in root.iter("link") if link.find("visual") is not None or link.find("collision") is not None]
        triangles = link_triangles(spec, built.variant)
        missing = [name for name in shaped if len(triangles.get(name, ())) == 0]
        assert not missing, f"{spec.name}: links with geometry in the URDF that MuJoCo does not render: {missing}"
        renderer = TorchMaskRenderer(spec, contract_cameras()[:1], built.variant)
        unsampled = [name for name in shaped if name not in renderer.link_names]
        assert not unsampled, f"{spec.name}: links the torch mask renderer has no triangles for: {unsampled}"

    def test_dof(self, built: ArmRobot, spec: RobotSpec) -> None:
        assert built.dof == spec.dof == self.expected_dof

    def test_fk_matches_pinocchio(self, spec: RobotSpec) -> None:
        kin = Kinematics.from_spec(spec)
        reference = PinocchioReference(spec, load_urdf(spec))
        q = random_joints(kin, 200, seed=1)
        poses = kin.ee_pose(q).numpy()
        for i in range(len(q)):
            expected = reference.frame(reference.q(q[i].numpy(), {}), spec.ee_link)
            expected[:3, 3] += expected[:3, :3] @ np.asarray(spec.ee_offset)  # the tool point
            np.testing.assert_allclose(poses[i, :3, 3], expected[:3, 3], atol=1e-6)
            rotation_error = np.linalg.norm(reference._pin.log3(poses[i, :3, :3].T @ expected[:3, :3]))
            assert rotation_error < 1e-6

    def test_workspace_reachable_pointing_down(self, spec: RobotSpec) -> None:
        kin = Kinematics.from_spec(spec)
        low, high = np.array(spec.workspace.low), np.array(spec.workspace.high)
        grid = np.stack(np.meshgrid(*[np.linspace(lo, hi, 5) for lo, hi in zip(low, high)], indexing="ij"), -1).reshape(-1, 3)
        yaw = np.resize(np.linspace(*spec.yaw_limits, 5), len(grid))
        target = torch.from_numpy(np.c_[grid, yaw])
        result = solve_ik(kin, target, kin.home[None].expand(len(target), -1).clone())
        missed = np.flatnonzero(~result.converged.numpy())
        lines = [
            f"(x, y, z, yaw) = {_xyzyaw(target[i].numpy())}: position error {1e3 * result.position_error[i]:.1f} mm, "
            f"orientation error {result.orientation_error[i]:.4f} rad"
            for i in missed
        ]
        assert result.converged.double().mean() >= 0.99, (
            f"only {result.converged.double().mean():.1%} of the workspace grid reachable pointing down (need 99%): "
            f"{len(missed)} of {len(target)} points unreachable{_listed(lines)}"
        )

    def test_ik_round_trip(self, spec: RobotSpec) -> None:
        kin = Kinematics.from_spec(spec)
        g = torch.Generator().manual_seed(2)
        low, high = torch.tensor(spec.workspace.low), torch.tensor(spec.workspace.high)
        xyz = (low + torch.rand(self.ik_targets, 3, generator=g) * (high - low)).double()
        yaw = (torch.rand(self.ik_targets, 1, generator=g).double() - 0.5) * (spec.yaw_limits[1] - spec.yaw_limits[0])
        target = torch.cat([xyz, yaw], 1)
        result = solve_ik(kin, target, kin.home[None].expand(len(target), -1).clone())
        reached = kin.ee_xyzyaw(result.q)
        error = (reached[:, :3] - target[:, :3]).norm(dim=1)
        ok = error < 1e-3
        worst = [
            f"target (x, y, z, yaw) {_xyzyaw(target[i].numpy())}: reached (x, y, z) {_xyzyaw(reached[i, :3].numpy())}, "
            f"{1e3 * error[i]:.1f} mm off"
            for i in error.argsort(descending=True)[: int((~ok).sum())].tolist()
        ]
        assert ok.double().mean() >= 0.99, (
            f"IK missed {int((~ok).sum())} of {len(target)} targets by 1 mm or more (at most 1% may miss); worst:{_listed(worst)}"
        )
        within = (result.q >= kin.lower - 1e-9) & (result.q <= kin.upper + 1e-9)  # NaN is outside
        outside = (~within).nonzero().tolist()
        beyond = [
            f"target {i}, joint {spec.arm_joints[j]}: {result.q[i, j]:.6f} outside [{kin.lower[j]:.6f}, {kin.upper[j]:.6f}]"
            for i, j in outside
        ]
        assert not outside, f"IK left the joint limits in {len(outside)} joint value(s):{_listed(beyond)}"

    def test_torch_masks_match_the_data_masks(self, spec: RobotSpec, built: ArmRobot) -> None:
        """The planning masks (torch, at the robot's defaults) match the masks the world models are trained
        on (:func:`data_masks`: the simulator's supersampled masks) at mean IoU >= ``min_mask_iou`` per
        view. MuJoCo's one-sample segmentation is not the reference: at 64 x 48 it differs from the data
        masks by up to 0.2 IoU (the UR5's side view)."""
        views = contract_views()
        cameras = [view.to_camera() for view in views]
        q = random_joints(built.kinematics, self.mask_configs, seed=3)
        gripper = torch.rand(len(q), generator=torch.Generator().manual_seed(4), dtype=torch.float64)
        q_grip = built.gripper_joints(gripper) if spec.gripper_joints else None
        truth = data_masks(spec, built.variant, views, q.numpy(), None if q_grip is None else q_grip.numpy())
        ours = built.masks(q, gripper, cameras).numpy()
        scores = mask_iou(ours, truth)
        for v, camera in enumerate(cameras):
            assert scores[:, v].mean() >= self.min_mask_iou, (
                f"{spec.name} {camera.name}: mean IoU {scores[:, v].mean():.3f} against the data masks over {len(q)} "
                f"random configurations (need {self.min_mask_iou}); worst {np.sort(scores[:, v])[:5].round(2).tolist()}"
            )

    def test_mujoco_model_steps_one_second(self, spec: RobotSpec) -> None:
        import mujoco

        from rac_core.robot.mujoco_model import robot_scene

        scene = robot_scene(spec)
        model, ids, data = scene.model, scene.ids, mujoco.MjData(scene.model)
        lo, hi = (np.array([model.joint(scene.handles.name(j)).range[k] for j in spec.arm_joints]) for k in (0, 1))
        ids.set_positions(data, np.array(spec.home))
        rng = np.random.default_rng(0)
        for _ in range(10):  # a new random target every 0.1 s
            ids.set_targets(data, rng.uniform(lo, hi))
            for _ in range(round(0.1 / model.opt.timestep)):
                mujoco.mj_step(model, data)
        assert [int(w.number) for w in data.warning] == [0] * len(data.warning)
        assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()

    def test_rollout_shapes_and_workspace_clipping(self, built: ArmRobot, spec: RobotSpec) -> None:
        cameras = contract_cameras()
        state = built.state_from_joints(torch.tensor(spec.home), torch.tensor(0.0))
        actions = torch.full((4, 3, 2), 0.2)  # far beyond the workspace: must clip
        rollout = built.rollout(state, actions, cameras)
        shapes = {"masks": (4, 3, 2, 48, 64), "ee_pose": (4, 3, 4), "ee_state": (4, 3, 5)}
        for name, expected in shapes.items():
            got = tuple(getattr(rollout, name).shape)
            assert got == expected, f"rollout.{name} has shape {list(got)}, expected {list(expected)} ([B, T, ...] for 4 x 3 actions)"
        corner = torch.tensor(spec.workspace.high[:2]).float()
        final = rollout.ee_pose[:, -1, :2]
        assert torch.allclose(final, corner, atol=2e-3), (
            f"actions beyond the workspace should stop the ee at its corner (x, y) = {_xyzyaw(corner.numpy())} "
            f"within 2 mm; the final (x, y) of the 4 candidates: {', '.join(_xyzyaw(p) for p in final.numpy())}"
        )
        unreachable = (~rollout.reachable).nonzero().tolist()
        assert bool(rollout.reachable.all()), (
            f"IK did not reach the clipped targets at [b, t] = {unreachable} "
            f"(ee (x, y, z, yaw) there: {', '.join(_xyzyaw(rollout.ee_pose[b, t].numpy()) for b, t in unreachable[:5])})"
        )

    def test_bad_input_is_rejected(self, built: ArmRobot, spec: RobotSpec) -> None:
        state = built.state_from_joints(torch.tensor(spec.home), torch.tensor(0.0))
        with pytest.raises(ValueError, match="NaN or inf"):
            built.rollout(state, torch.tensor([[[float("nan"), 0.0]]]), contract_cameras())
        with pytest.raises(ValueError, match="no_such_link"):
            Kinematics.from_spec(replace(spec, ee_link="no_such_link"))
        with pytest.raises(FileNotFoundError):
            load_urdf(replace(spec, urdf=spec.urdf.with_name("missing.urdf")))
