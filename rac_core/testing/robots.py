"""The robot contract: what every robot plugin must pass, checked against independent references.

A robot plugin's test module::

    from rac_core.testing import RobotContract

    class TestFranka(RobotContract):
        kind = "franka"
        expected_dof = 7

References: pinocchio (kinematics, from the same URDF) and MuJoCo (segmentation masks, physics).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, ClassVar

import numpy as np
import pytest
import torch

from rac_core.camera import Camera
from rac_core.robot.arm import ArmRobot
from rac_core.robot.ik import solve_ik
from rac_core.robot.kinematics import Kinematics, rpy_matrix
from rac_core.robot.spec import RobotSpec
from rac_core.robot.urdf import load_urdf
from rac_core.testing.contract import ComponentContract

__all__ = ["RobotContract", "PinocchioReference", "contract_cameras", "random_joints", "mask_iou"]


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
        """Pinocchio configuration for arm joints ``[J]`` and named gripper joint values."""
        q = self._pin.neutral(self.model)
        for name, value in [*zip(self.spec.arm_joints, q_arm), *q_gripper.items()]:
            q[self.model.joints[self.model.getJointId(name)].idx_q] = value
        return q

    def frame(self, q: np.ndarray, name: str) -> np.ndarray:
        """[4, 4] world pose of frame ``name``."""
        self._pin.framesForwardKinematics(self.model, self.data, q)
        return (self.base * self.data.oMf[self.model.getFrameId(name)]).homogeneous

    def all_frames(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Every frame's [4, 4] world pose."""
        self._pin.framesForwardKinematics(self.model, self.data, q)
        return {f.name: (self.base * self.data.oMf[i]).homogeneous for i, f in enumerate(self.model.frames)}

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """[6, J] world-frame Jacobian of the ee link (linear rows first)."""
        pin = self._pin
        frame = self.model.getFrameId(self.spec.ee_link)
        jac = pin.computeFrameJacobian(self.model, self.data, q, frame, pin.LOCAL_WORLD_ALIGNED)
        cols = [self.model.joints[self.model.getJointId(n)].idx_v for n in self.spec.arm_joints]
        rb = self.base.rotation
        return np.vstack([rb @ jac[:3, cols], rb @ jac[3:, cols]])


def random_joints(kinematics: Kinematics, n: int, seed: int = 0) -> torch.Tensor:
    """[n, J] float64 joint positions uniform within the limits (continuous joints within +-pi)."""
    g = torch.Generator().manual_seed(seed)
    lower, upper = kinematics.lower.clamp_min(-math.pi), kinematics.upper.clamp_max(math.pi)
    return lower + torch.rand(n, kinematics.dof, generator=g, dtype=torch.float64) * (upper - lower)


def contract_cameras(width: int = 64, height: int = 48) -> list[Camera]:
    """The tabletop scene's two views (front and side), where the robot's masks are used."""
    from rac_core.sim.scene import FRONT_VIEW, SIDE_VIEW

    return [view.model_copy(update={"width": width, "height": height}).to_camera() for view in (FRONT_VIEW, SIDE_VIEW)]


def mask_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-mask IoU of ``[..., H, W]`` bool arrays (1 where both are empty)."""
    inter, union = (a & b).sum((-2, -1)), (a | b).sum((-2, -1))
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


class RobotContract(ComponentContract):
    """Checks for a robot kind built on :class:`rac_core.robot.arm.ArmRobot` (a RobotSpec).

    Set ``kind`` and ``expected_dof``; ``mask_configs`` / ``ik_targets`` size the checks.
    """

    component = "robot"
    expected_dof: ClassVar[int]
    mask_configs: ClassVar[int] = 200
    ik_targets: ClassVar[int] = 500
    min_mask_iou: ClassVar[float] = 0.9

    @pytest.fixture(scope="class")
    @classmethod
    def spec(cls, built: Any) -> RobotSpec:
        assert isinstance(built, ArmRobot), f"{cls.kind!r} should build an ArmRobot, got {type(built).__name__}"
        return built.spec

    def test_dof(self, built: ArmRobot, spec: RobotSpec) -> None:
        assert built.dof == spec.dof == self.expected_dof

    def test_fk_matches_pinocchio(self, spec: RobotSpec) -> None:
        kin = Kinematics.from_spec(spec)
        reference = PinocchioReference(spec, load_urdf(spec))
        q = random_joints(kin, 200, seed=1)
        poses = kin.ee_pose(q).numpy()
        for i in range(len(q)):
            expected = reference.frame(reference.q(q[i].numpy(), {}), spec.ee_link)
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
        assert result.converged.double().mean() >= 0.99, f"only {result.converged.double().mean():.1%} of the workspace grid reachable"

    def test_ik_round_trip(self, spec: RobotSpec) -> None:
        kin = Kinematics.from_spec(spec)
        g = torch.Generator().manual_seed(2)
        low, high = torch.tensor(spec.workspace.low), torch.tensor(spec.workspace.high)
        xyz = (low + torch.rand(self.ik_targets, 3, generator=g) * (high - low)).double()
        yaw = (torch.rand(self.ik_targets, 1, generator=g).double() - 0.5) * (spec.yaw_limits[1] - spec.yaw_limits[0])
        target = torch.cat([xyz, yaw], 1)
        result = solve_ik(kin, target, kin.home[None].expand(len(target), -1).clone())
        reached = kin.ee_xyzyaw(result.q)
        ok = (reached[:, :3] - target[:, :3]).norm(dim=1) < 1e-3
        assert ok.double().mean() >= 0.99
        assert bool(((result.q >= kin.lower - 1e-9) & (result.q <= kin.upper + 1e-9)).all()), "IK left the joint limits"

    def test_torch_masks_match_mujoco(self, spec: RobotSpec, built: ArmRobot) -> None:
        from rac_core.robot.masks import MujocoMaskRenderer
        from rac_core.robot.mujoco_model import robot_scene

        cameras = contract_cameras()
        scene = robot_scene(spec, cameras, built.variant)
        q = random_joints(built.kinematics, self.mask_configs, seed=3)
        gripper = torch.rand(len(q), generator=torch.Generator().manual_seed(4), dtype=torch.float64)
        q_grip = built.gripper_joints(gripper) if spec.gripper_joints else None
        renderer = MujocoMaskRenderer(scene.model, scene.ids, cameras)
        truth = renderer.render(q.numpy(), None if q_grip is None else q_grip.numpy())
        renderer.close()
        ours = built.masks(q, gripper, cameras).numpy()
        scores = mask_iou(ours, truth)
        for v, camera in enumerate(cameras):
            assert scores[:, v].mean() >= self.min_mask_iou, f"{camera.name}: mean IoU {scores[:, v].mean():.3f}"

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
        assert rollout.masks.shape == (4, 3, 2, 48, 64)
        assert rollout.ee_pose.shape == (4, 3, 4) and rollout.ee_state.shape == (4, 3, 5)
        assert torch.allclose(rollout.ee_pose[:, -1, :2], torch.tensor(spec.workspace.high[:2]).float(), atol=2e-3)
        assert bool(rollout.reachable.all())

    def test_bad_input_is_rejected(self, built: ArmRobot, spec: RobotSpec) -> None:
        state = built.state_from_joints(torch.tensor(spec.home), torch.tensor(0.0))
        with pytest.raises(ValueError, match="NaN or inf"):
            built.rollout(state, torch.tensor([[[float("nan"), 0.0]]]), contract_cameras())
        with pytest.raises(ValueError, match="no_such_link"):
            Kinematics.from_spec(replace(spec, ee_link="no_such_link"))
        with pytest.raises(FileNotFoundError):
            load_urdf(replace(spec, urdf=spec.urdf.with_name("missing.urdf")))
