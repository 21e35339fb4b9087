"""The tabletop environment: end-effector displacement actions executed by IK and joint position control.

One step: the action moves the end-effector target (clipped to the workspace and yaw limits), IK
(:class:`rac_core.sim.ik.ArmIK`, warm-started at the current joints) turns it into joint targets,
and the position actuators follow a smooth joint reference to them for ``action_seconds``
(:class:`rac_core.sim.motion.JointMotion`); a gripper command takes effect at the start of the step.
Then every camera is rendered (:class:`rac_core.sim.render.SceneRenderer`).

:meth:`TabletopEnv.simulate` runs B candidate joint-target sequences from one saved state with the
same commands, on a thread pool, and renders their outcomes: the simulator as a ground-truth
dynamics model for planning. Everything is deterministic.

Why one module: stepping, observing, saving and restoring the state and simulating candidates in
batches share one MuJoCo model, its data and its state layout.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from mujoco import batch as mj_batch  # noqa: E402

from rac_core.protocols import Observation, RobotState, SimState  # noqa: E402
from rac_core.robot.kinematics import Kinematics  # noqa: E402
from rac_core.robot.spec import RobotSpec  # noqa: E402
from rac_core.robot.variants import RobotVariant  # noqa: E402
from rac_core.sim.ik import ArmIK, clip_target  # noqa: E402
from rac_core.sim.motion import JointMotion  # noqa: E402
from rac_core.sim.render import Capsule, SceneRenderer  # noqa: E402
from rac_core.sim.scene import Scene, SceneConfig, build_scene  # noqa: E402

__all__ = ["EnvObservation", "SimState", "Simulation", "TabletopEnv"]

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION  # everything mj_step reads: positions, velocities, controls, warm start


@dataclass
class EnvObservation:
    """Everything the environment reports at one step (numpy, V views).

    Attributes:
        images: [V, H, W, 3] uint8 RGB.
        masks: [V, H, W] bool visible robot pixels.
        depth: [V, H, W] float32 camera z in metres, or None when depth is off.
        ee_pose: [4] end-effector (x, y, z, yaw), world frame.
        ee_state: [5] normalised state (xyz in [0, 1] by the workspace, yaw, gripper).
        joints: [J] arm joint positions.
        gripper: gripper command in [0, 1].
        object_poses: [N, 7] object position + quaternion (w, x, y, z); for evaluation only.
        sim_state: the full simulator state at this step (for ground-truth dynamics).
    """

    images: np.ndarray
    masks: np.ndarray
    depth: np.ndarray | None
    ee_pose: np.ndarray
    ee_state: np.ndarray
    joints: np.ndarray
    gripper: float
    object_poses: np.ndarray
    sim_state: SimState | None = None

    def to_observation(self) -> Observation:
        """The controller's view of this step: robot state and images, no object poses (the simulator
        state travels along for the ground-truth ``simulator`` world model only)."""
        state = RobotState(
            joint_positions=torch.from_numpy(self.joints.astype(np.float32)),
            ee_pose=torch.from_numpy(self.ee_pose.astype(np.float32)),
            gripper=torch.tensor(float(self.gripper)),
        )
        depth = None if self.depth is None else torch.from_numpy(self.depth)
        return Observation(images=torch.from_numpy(self.images), robot_state=state, depth=depth, sim_state=self.sim_state)


@dataclass(frozen=True)
class Simulation:
    """Outcomes of B candidate sequences of T actions (:meth:`TabletopEnv.simulate`).

    Attributes:
        images: [B, T, V, H, W, 3] uint8 after every action (``render="all"``), or [B, 1, V, H, W, 3]
            after the last one (``render="last"``).
        object_poses: [B, T, N, 7] object position + quaternion (w, x, y, z) after every action.
        joints: [B, T, J] arm joints after every action.
    """

    images: np.ndarray
    object_poses: np.ndarray
    joints: np.ndarray


class TabletopEnv:
    """A robot in the tabletop scene.

    Args:
        robot: the robot spec (from its plugin).
        scene: the scene config (objects, cameras, ...).
        variant: appearance / morphology variant of the robot.
        action_seconds: simulated time per action.
        depth: also render depth images.
        threads: worker threads of :meth:`simulate` (0: one per CPU).
    """

    def __init__(
        self,
        robot: RobotSpec,
        scene: SceneConfig | None = None,
        variant: RobotVariant | None = None,
        *,
        action_seconds: float = 0.2,
        depth: bool = False,
        threads: int = 0,
    ) -> None:
        if action_seconds <= 0:
            raise ValueError(f"action_seconds must be positive, got {action_seconds}")
        self.spec = robot
        self.scene: Scene = build_scene(robot, scene, variant)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.kinematics = Kinematics.from_spec(robot, variant)
        self.cameras = self.scene.cameras
        self.substeps = max(1, round(action_seconds / self.model.opt.timestep))
        self.depth = depth
        self.threads = threads
        self.renderer = SceneRenderer(self.scene, self.scene.config.supersample)
        self.height, self.width = self.renderer.height, self.renderer.width
        self.ik = ArmIK(self.scene, self.kinematics)
        self.motion = JointMotion(self.scene, self.substeps)
        self._render_data = mujoco.MjData(self.model)
        self._probe = mujoco.MjData(self.model)  # clearance checks of candidate starts
        self._colliders, self._obstacles = _clearance_geoms(self.scene)
        self._low = np.asarray(robot.workspace.low)
        self._span = np.asarray(robot.workspace.high) - self._low
        self.gripper = 0.0

    def close(self) -> None:
        self.renderer.close()

    # ------------------------------------------------------------------ state
    def reset(
        self,
        object_poses: np.ndarray | None = None,
        joints: np.ndarray | None = None,
        gripper: float = 0.0,
        settle_seconds: float = 0.1,
    ) -> EnvObservation:
        """Place objects ``[N, 3]`` (x, y, yaw) or ``[N, 7]``, set the arm joints ``[J]`` (default home)
        and the gripper command, let everything settle for ``settle_seconds`` and observe.

        Raises:
            ValueError: object poses or joints of the wrong shape or not finite (nothing is changed).
        """
        rows = None if object_poses is None else self._pose_rows(object_poses)
        q = np.asarray(self.spec.home if joints is None else joints, dtype=np.float64)
        if q.shape != (self.spec.dof,) or not np.isfinite(q).all():
            raise ValueError(f"joints must be {self.spec.dof} finite values, got shape {list(q.shape)}: {q.tolist()}")
        mujoco.mj_resetData(self.model, self.data)
        self.gripper = float(np.clip(gripper, 0.0, 1.0))
        q_grip = self.motion.gripper_joints(self.gripper)
        self.scene.robot.set_positions(self.data, q, q_grip)
        self.scene.robot.set_targets(self.data, q, q_grip)
        if rows is not None:
            self._write_poses(rows, self.data)
        mujoco.mj_forward(self.model, self.data)
        settle = round(settle_seconds / self.model.opt.timestep)
        if settle > 0:
            mujoco.mj_step(self.model, self.data, nstep=settle)
        return self.observe()

    def set_object_poses(self, poses: np.ndarray, data: mujoco.MjData | None = None) -> None:
        """Object poses ``[N, 3]`` (x, y, yaw, resting on the table) or ``[N, 7]`` (position + quaternion
        wxyz), at rest, written into ``data`` (default: the simulation's)."""
        self._write_poses(self._pose_rows(poses), self.data if data is None else data)

    def _pose_rows(self, poses: np.ndarray) -> np.ndarray:
        """Checked object poses as [N, 7] rows (position + quaternion)."""
        poses = np.asarray(poses, dtype=np.float64)
        n = len(self.scene.object_qpos)
        if poses.ndim != 2 or poses.shape[0] != n or poses.shape[1] not in (3, 7):
            raise ValueError(f"object poses must be [{n}, 3] (x, y, yaw) or [{n}, 7], got shape {list(poses.shape)}")
        if not np.isfinite(poses).all():
            raise ValueError(f"object poses must be finite, got {poses.tolist()}")
        if poses.shape[1] == 7:
            return poses
        z = np.array([obj.half_height for obj in self.scene.config.objects])
        half, zero = poses[:, 2] / 2, np.zeros(n)
        return np.stack([poses[:, 0], poses[:, 1], z, np.cos(half), zero, zero, np.sin(half)], axis=1)

    def _write_poses(self, rows: np.ndarray, data: mujoco.MjData) -> None:
        for adr, dof, row in zip(self.scene.object_qpos, self.scene.object_dof, rows):
            data.qpos[adr : adr + 7] = row
            data.qvel[dof : dof + 6] = 0.0

    def object_poses(self) -> np.ndarray:
        """[N, 7] object positions + quaternions (w, x, y, z)."""
        return _object_poses(self.data.qpos, self.scene.object_qpos)

    def get_state(self) -> SimState:
        """The full state (see :class:`SimState`)."""
        physics = np.empty(mujoco.mj_stateSize(self.model, _STATE))
        mujoco.mj_getState(self.model, self.data, physics, _STATE)
        return SimState(physics=physics, gripper=self.gripper)

    def set_state(self, state: SimState) -> None:
        """Restore a state from :meth:`get_state`; the next step continues exactly as from the original."""
        self.check_state(state)
        mujoco.mj_setState(self.model, self.data, state.physics, _STATE)
        self.gripper = state.gripper
        mujoco.mj_forward(self.model, self.data)

    def check_state(self, state: SimState) -> None:
        """Raise ValueError unless ``state`` is a :class:`SimState` of this environment's model."""
        size = mujoco.mj_stateSize(self.model, _STATE)
        physics = np.asarray(getattr(state, "physics", None))
        if not isinstance(state, SimState) or physics.shape != (size,):
            raise ValueError(
                f"state must be a SimState of this environment (physics shape ({size},)), "
                f"got {type(state).__name__} with shape {list(physics.shape)}"
            )

    # ------------------------------------------------------------------ acting
    def joints(self) -> np.ndarray:
        """[J] current arm joint positions."""
        return self.data.qpos[self.scene.robot.arm_qpos].copy()

    def ee_pose(self) -> np.ndarray:
        """[4] current end-effector (x, y, z, yaw)."""
        return self.ik.ee_pose(self.joints())

    def joints_for(self, ee_pose: np.ndarray) -> np.ndarray:
        """Joints ``[J]`` placing the gripper at ``ee_pose`` (x, y, z, yaw), solved from home via a point above
        it, so the arm comes down onto the table the way it would move there."""
        target = np.asarray(ee_pose, dtype=np.float64)
        if target.shape != (4,) or not np.isfinite(target).all():
            raise ValueError(f"ee_pose must be 4 finite values (x, y, z, yaw), got {target.tolist()}")
        above = target.copy()
        above[2] = self.spec.workspace.high[2]
        q, _ = self.ik.solve(above, np.asarray(self.spec.home, dtype=np.float64))
        return self.ik.solve(target, q)[0]

    def clearance(self, joints: np.ndarray, object_poses: np.ndarray, gripper: float, within: float = 0.05) -> float:
        """Smallest distance, metres, between the robot's colliding geoms and the objects (and the
        platform) with the arm at ``joints [J]``, the gripper at command ``gripper`` and the objects at
        ``object_poses [N, 3]`` / ``[N, 7]``; negative when they interpenetrate, ``within`` when
        nothing is closer than that. The simulation's state is not touched."""
        d = self._probe
        mujoco.mj_resetData(self.model, d)
        self.scene.robot.set_positions(d, np.asarray(joints, dtype=np.float64), self.motion.gripper_joints(gripper))
        self.set_object_poses(object_poses, d)
        mujoco.mj_kinematics(self.model, d)
        return _min_distance(self.model, d, self._colliders, self._obstacles, within)

    def clear_start(
        self,
        ee_pose: np.ndarray,
        away: np.ndarray,
        object_poses: np.ndarray,
        gripper: float,
        min_clearance: float = 0.004,
        max_travel: float = 0.2,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The robot's start nearest ``ee_pose [4]`` along ``away [3]`` that keeps its hand clear of the objects.

        A sampled start ignores how big the hand is; placing a wide one there would shove the objects
        when the reset settles. Candidates ``ee_pose + s * away`` (s >= 0, height and yaw moved only as
        ``away`` says) are tried from s = 0, each solved by :meth:`joints_for`, until the robot is at
        least ``min_clearance`` from every object and the platform. Each move is the missing clearance
        (at least 1 mm): moving the hand by s changes its distance by at most s, so it never overshoots.
        Deterministic; returns ``ee_pose`` itself when it is already clear.

        Returns:
            (ee [4], joints [J]): the start actually used (the pose reached at those joints) and its joints.

        Raises:
            ValueError: ``away`` is not a finite non-zero 3-vector.
            RuntimeError: no clear start within ``max_travel``.
        """
        away = np.asarray(away, dtype=np.float64)
        norm = float(np.linalg.norm(away)) if away.shape == (3,) and np.isfinite(away).all() else 0.0
        if norm == 0.0:
            raise ValueError(f"away must be a finite non-zero 3-vector, got {away.tolist()}")
        unit, start = away / norm, np.asarray(ee_pose, dtype=np.float64)
        travel, gap = 0.0, -np.inf
        while travel <= max_travel:
            candidate = start.copy()
            candidate[:3] += travel * unit
            q = self.joints_for(candidate)
            gap = self.clearance(q, object_poses, gripper, within=2 * min_clearance)
            if gap >= min_clearance:
                return (start if travel == 0.0 else self.ik.ee_pose(q)), q
            travel += max(min_clearance - gap, 1e-3)
        raise RuntimeError(
            f"no start clear of the objects within {max_travel} m of {start.tolist()} along {unit.tolist()} "
            f"(robot {self.spec.name!r}, last clearance {gap * 1000:.1f} mm)"
        )

    def ik_target(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        """Joint targets ``[J]`` for an action (and whether IK reached the clipped target)."""
        return self._ik_target(_check_action(action))

    def _ik_target(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        q = self.joints()
        return self.ik.solve(clip_target(self.spec, self.ik.ee_pose(q), action), q)

    def step(self, action: np.ndarray) -> EnvObservation:
        """Execute one end-effector displacement ``[2]`` (dx, dy) or ``[5]`` (dx, dy, dz, dyaw, gripper)
        and return the new observation."""
        action = _check_action(action)
        q_target, _ = self._ik_target(action)
        if len(action) == 5:
            self.gripper = float(np.clip(action[4], 0.0, 1.0))
        self.drive(q_target)
        return self.observe()

    def drive(self, q_target: np.ndarray) -> None:
        """Move the arm to joint targets ``[J]`` over one action's duration (gripper at its command)."""
        q_target = np.asarray(q_target, dtype=np.float64)
        if q_target.shape != (self.spec.dof,) or not np.isfinite(q_target).all():
            raise ValueError(
                f"q_target must be {self.spec.dof} finite joint positions, got shape {list(q_target.shape)}: {q_target.tolist()}"
            )
        ctrl = self.motion.controls(self.data.qpos[None], self.data.ctrl[None], q_target[None], np.array([self.gripper]))[0]
        for row in ctrl:
            self.data.ctrl[:] = row
            mujoco.mj_step(self.model, self.data)

    # ------------------------------------------------------------------ planning
    def simulate(
        self,
        state: SimState,
        joint_targets: np.ndarray,
        gripper: np.ndarray,
        render: Literal["last", "all"] = "last",
    ) -> Simulation:
        """Run B candidate sequences of T actions from ``state`` and render their outcomes.

        Candidate b starts from ``state`` and applies, at action t, the joint targets
        ``joint_targets[b, t]`` and gripper command ``gripper[b, t]`` exactly as :meth:`drive` does;
        ``P_r`` (:meth:`rac_core.robot.arm.ArmRobot.rollout`) already computed those joints, so no IK
        runs here. The environment's own state is left untouched.

        Args:
            state: where every candidate starts (:meth:`get_state`).
            joint_targets: [B, T, J] arm joint targets.
            gripper: [B, T] gripper commands in [0, 1].
            render: ``"last"`` renders the outcome of the last action only, ``"all"`` every action.

        Returns:
            :class:`Simulation`; identical for identical inputs, whatever the thread count.

        Raises:
            ValueError: a wrong state, shape, non-finite value or render mode (named).
        """
        self.check_state(state)
        joint_targets = np.asarray(joint_targets, dtype=np.float64)
        gripper = np.asarray(gripper, dtype=np.float64)
        J = self.spec.dof
        if joint_targets.ndim != 3 or joint_targets.shape[2] != J or 0 in joint_targets.shape:
            raise ValueError(f"joint_targets must be [B, T, {J}] with B, T >= 1, got shape {list(joint_targets.shape)}")
        B, T, _ = joint_targets.shape
        if gripper.shape != (B, T):
            raise ValueError(f"gripper must be [B, T] = [{B}, {T}] like joint_targets, got shape {list(gripper.shape)}")
        for name, value in (("joint_targets", joint_targets), ("gripper", gripper)):
            if not np.isfinite(value).all():
                bad = np.argwhere(~np.isfinite(value.reshape(B, T, -1)).all(-1))[:5].tolist()
                raise ValueError(f"{name} contains NaN or inf at [b, t] = {bad}")
        if render not in ("last", "all"):
            raise ValueError(f"render must be 'last' or 'all', got {render!r}")

        sims = mj_batch.Batch(self.model, nsim=B, nthread=self.threads)
        sims.state[:] = state.physics
        qpos, ctrl = sims.bind("qpos"), sims.bind("ctrl")
        poses = np.empty((B, T, len(self.scene.object_qpos), 7))
        joints = np.empty((B, T, J))
        images = []
        for t in range(T):
            commands = self.motion.controls(qpos, ctrl, joint_targets[:, t], gripper[:, t])
            sims.rollout(self.substeps, commands, record=())
            unstable = np.flatnonzero(sims.warning[:, :, 0].any(axis=1))
            if len(unstable):
                raise RuntimeError(f"simulate: the physics of candidates {unstable[:5].tolist()} became unstable at action {t}")
            poses[:, t] = _object_poses(qpos, self.scene.object_qpos, batched=True)
            joints[:, t] = qpos[:, self.scene.robot.arm_qpos]
            if render == "all" or t == T - 1:
                images.append(np.stack([self._render_qpos(qpos[b]) for b in range(B)]))
        return Simulation(images=np.stack(images, axis=1), object_poses=poses, joints=joints)

    def _render_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """Images [V, H, W, 3] of the scene at positions ``qpos [nq]``."""
        d = self._render_data
        d.qpos[:] = qpos
        _update_kinematics(self.model, d)
        return self.renderer.render(d, masks=False).images

    # ------------------------------------------------------------------ rendering
    def observe(self) -> EnvObservation:
        """Render every view and report the robot's and objects' state."""
        _update_kinematics(self.model, self.data)
        frames = self.renderer.render(self.data, masks=True, depth=self.depth)
        joints = self.joints()
        ee = self.ik.ee_pose(joints)
        ee_state = np.concatenate([(ee[:3] - self._low) / self._span, ee[3:], [self.gripper]])
        return EnvObservation(
            images=frames.images,
            masks=frames.masks,  # type: ignore[arg-type]
            depth=frames.depth,
            ee_pose=ee.astype(np.float32),
            ee_state=ee_state.astype(np.float32),
            joints=joints.astype(np.float32),
            gripper=self.gripper,
            object_poses=self.object_poses().astype(np.float32),
            sim_state=self.get_state(),
        )

    def render_world(self, object_poses: np.ndarray | None = None) -> np.ndarray:
        """Images ``[V, H, W, 3]`` with the robot hidden, objects at ``object_poses`` ``[N, 3]`` / ``[N, 7]``
        (default: where they are). The simulation's state is not touched.

        This is how goal images are made: the goal world configuration without the robot.
        """
        d = self._render_data
        d.qpos[:] = self.data.qpos
        if object_poses is not None:
            self.set_object_poses(object_poses, d)
        _update_kinematics(self.model, d)
        return self.renderer.render_world(d)

    def render_world_with(self, object_poses: np.ndarray | None, capsules: Sequence[Capsule]) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`render_world` with ``capsules`` drawn in: images ``[V, H, W, 3]`` and the capsules'
        pixels ``[V, H, W]`` bool (:meth:`SceneRenderer.render_world_with`).

        The capsules exist in this render only, never in the model: goal images can show another
        agent (:mod:`rac_core.sim.other_agent`) that no episode's physics or observation contains.
        """
        d = self._render_data
        d.qpos[:] = self.data.qpos
        if object_poses is not None:
            self.set_object_poses(object_poses, d)
        _update_kinematics(self.model, d)
        return self.renderer.render_world_with(d, capsules)


def _update_kinematics(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Body, geom, camera and light poses of ``data.qpos``: all rendering reads; the state is unchanged."""
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)


def _clearance_geoms(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Ids of the robot geoms that collide with anything ``[R]`` and of what a start must stay clear
    of ``[O]``: every object geom and the platform (the table is where the hand works)."""
    model = scene.model
    colliders = np.array([g for g in scene.robot.geoms if model.geom_contype[g] or model.geom_conaffinity[g]], dtype=int)
    obstacles = [g for g in range(model.ngeom) if model.geom_bodyid[g] in scene.object_bodies]
    platform = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "platform")
    return colliders, np.array(obstacles + ([platform] if platform >= 0 else []), dtype=int)


def _min_distance(model: mujoco.MjModel, data: mujoco.MjData, a: np.ndarray, b: np.ndarray, within: float) -> float:
    """Smallest signed distance between geoms ``a [R]`` and ``b [O]`` that can collide, at ``data``'s
    kinematics, capped at ``within``; bounding spheres skip the pairs that are surely farther."""
    best = within
    for g in b:
        centre = np.linalg.norm(data.geom_xpos[a] - data.geom_xpos[g], axis=1)
        near = a[centre - model.geom_rbound[a] - model.geom_rbound[g] < best]
        for r in near:
            if (model.geom_contype[r] & model.geom_conaffinity[g]) or (model.geom_contype[g] & model.geom_conaffinity[r]):
                best = min(best, mujoco.mj_geomDistance(model, data, int(r), int(g), best, None))
    return float(best)


def _object_poses(qpos: np.ndarray, addresses: np.ndarray, batched: bool = False) -> np.ndarray:
    """Object poses [N, 7] from ``qpos [nq]`` (or [B, N, 7] from ``[B, nq]``)."""
    index = addresses[:, None] + np.arange(7)
    return qpos[:, index] if batched else qpos[index]


def _check_action(action: np.ndarray) -> np.ndarray:
    action = np.asarray(action, dtype=np.float64)
    if action.shape not in ((2,), (5,)) or not np.isfinite(action).all():
        raise ValueError(
            "an action is 2 (dx, dy) or 5 (dx, dy, dz, dyaw, gripper) finite values, "
            f"got shape {list(action.shape)}: {action.tolist()}"
        )
    return action
