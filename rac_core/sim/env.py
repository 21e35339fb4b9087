"""The tabletop environment: end-effector displacement actions executed by IK and joint position control.

One step: the action moves the end-effector target (clipped to the workspace), IK gives joint
targets warm-started from the current joints, the position actuators track them, with the target
interpolated in joint space over the step so motions are smooth. Everything is deterministic.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from rac_core.protocols import Observation, RobotState  # noqa: E402
from rac_core.robot.arm import ArmRobot  # noqa: E402
from rac_core.robot.ik import solve_ik  # noqa: E402
from rac_core.robot.spec import RobotSpec  # noqa: E402
from rac_core.robot.variants import RobotVariant  # noqa: E402
from rac_core.sim.scene import ROBOT_GROUP, Scene, SceneConfig, build_scene  # noqa: E402

__all__ = ["EnvObservation", "SimState", "TabletopEnv"]


@dataclass
class EnvObservation:
    """Everything the environment reports at one step (numpy, V views).

    Attributes:
        images: [V, H, W, 3] uint8 RGB.
        masks: [V, H, W] bool visible robot pixels (MuJoCo segmentation of the full scene).
        depth: [V, H, W] float32 camera z in metres, or None when depth is off.
        ee_pose: [4] end-effector (x, y, z, yaw), world frame.
        ee_state: [5] normalised state (xyz in [0, 1] by the workspace, yaw, gripper).
        joints: [J] arm joint positions.
        gripper: gripper command in [0, 1].
        object_poses: [N, 7] object position + quaternion (w, x, y, z); for evaluation only.
    """

    images: np.ndarray
    masks: np.ndarray
    depth: np.ndarray | None
    ee_pose: np.ndarray
    ee_state: np.ndarray
    joints: np.ndarray
    gripper: float
    object_poses: np.ndarray

    def to_observation(self) -> Observation:
        """The controller's view of this step (robot state and images only, no object poses)."""
        state = RobotState(
            joint_positions=torch.from_numpy(self.joints.astype(np.float32)),
            ee_pose=torch.from_numpy(self.ee_pose.astype(np.float32)),
            gripper=torch.tensor(float(self.gripper)),
        )
        depth = None if self.depth is None else torch.from_numpy(self.depth)
        return Observation(images=torch.from_numpy(self.images), robot_state=state, depth=depth)


@dataclass(frozen=True)
class SimState:
    """A full simulator state to restore later (physics plus the gripper command)."""

    physics: np.ndarray
    gripper: float


class TabletopEnv:
    """A robot in the tabletop scene.

    Args:
        robot: the robot spec (from its plugin).
        scene: the scene config (objects, cameras, ...).
        variant: appearance / morphology variant of the robot.
        action_seconds: simulated time per action.
        depth: also render depth images.
    """

    def __init__(
        self,
        robot: RobotSpec,
        scene: SceneConfig | None = None,
        variant: RobotVariant | None = None,
        *,
        action_seconds: float = 0.2,
        depth: bool = False,
    ) -> None:
        self.spec = robot
        self.scene: Scene = build_scene(robot, scene, variant)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.arm = ArmRobot(robot, variant)
        self.cameras = self.scene.cameras
        self.substeps = max(1, round(action_seconds / self.model.opt.timestep))
        self.depth = depth
        sizes = {(c.height, c.width) for c in self.cameras}
        if len(sizes) != 1:
            raise ValueError(f"all scene cameras must share one resolution, got (H, W) = {sorted(sizes)}")
        ((self.height, self.width),) = sizes
        self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._robot_geom = np.zeros(self.model.ngeom, dtype=bool)
        self._robot_geom[self.scene.robot.geoms] = True
        self._no_robot = mujoco.MjvOption()
        self._no_robot.geomgroup[ROBOT_GROUP] = 0
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self.gripper = 0.0
        self._q_gripper_target = self.arm.gripper_joints(torch.tensor(0.0)).numpy()

    def close(self) -> None:
        self._renderer.close()

    # ------------------------------------------------------------------ state
    def reset(
        self,
        object_poses: np.ndarray | None = None,
        joints: np.ndarray | None = None,
        gripper: float = 0.0,
        settle_seconds: float = 0.1,
    ) -> EnvObservation:
        """Place objects ``[N, 3]`` (x, y, yaw) or ``[N, 7]``, set the arm joints ``[J]`` (default home)."""
        mujoco.mj_resetData(self.model, self.data)
        q = np.asarray(self.spec.home if joints is None else joints, dtype=np.float64)
        self.gripper = float(np.clip(gripper, 0.0, 1.0))
        q_grip = self.arm.gripper_joints(torch.tensor(self.gripper, dtype=torch.float64)).numpy()
        self.scene.robot.set_positions(self.data, q, q_grip)
        self.scene.robot.set_targets(self.data, q, q_grip)
        self._q_gripper_target = q_grip
        if object_poses is not None:
            self.set_object_poses(object_poses)
        mujoco.mj_forward(self.model, self.data)
        for _ in range(max(0, round(settle_seconds / self.model.opt.timestep))):
            mujoco.mj_step(self.model, self.data)
        return self.observe()

    def set_object_poses(self, poses: np.ndarray) -> None:
        """Object poses ``[N, 3]`` (x, y, yaw on the table) or ``[N, 7]`` (position + quaternion wxyz)."""
        poses = np.asarray(poses, dtype=np.float64)
        n = len(self.scene.object_qpos)
        if poses.ndim != 2 or poses.shape[0] != n or poses.shape[1] not in (3, 7):
            raise ValueError(f"object poses must be [{n}, 3] (x, y, yaw) or [{n}, 7], got {poses.shape}")
        if not np.isfinite(poses).all():
            raise ValueError(f"object poses must be finite, got {poses.tolist()}")
        for i, (adr, dof, pose) in enumerate(zip(self.scene.object_qpos, self.scene.object_dof, poses)):
            if pose.shape[0] == 3:
                z = self.scene.config.objects[i].half_height
                pose = np.array([pose[0], pose[1], z, np.cos(pose[2] / 2), 0.0, 0.0, np.sin(pose[2] / 2)])
            self.data.qpos[adr : adr + 7] = pose
            self.data.qvel[dof : dof + 6] = 0.0

    def object_poses(self) -> np.ndarray:
        """[N, 7] object positions + quaternions (w, x, y, z)."""
        return np.stack([self.data.qpos[adr : adr + 7].copy() for adr in self.scene.object_qpos])

    def get_state(self) -> SimState:
        size = mujoco.mj_stateSize(self.model, self._state_spec)
        physics = np.empty(size)
        mujoco.mj_getState(self.model, self.data, physics, self._state_spec)
        return SimState(physics=physics, gripper=self.gripper)

    def set_state(self, state: SimState) -> None:
        mujoco.mj_setState(self.model, self.data, state.physics, self._state_spec)
        self.gripper = state.gripper
        self._q_gripper_target = self.arm.gripper_joints(torch.tensor(self.gripper, dtype=torch.float64)).numpy()
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ acting
    def joints(self) -> np.ndarray:
        return self.data.qpos[self.scene.robot.arm_qpos].copy()

    def ee_pose(self) -> np.ndarray:
        q = torch.from_numpy(self.joints())[None]
        return self.arm.kinematics.ee_xyzyaw(q)[0].numpy()

    def joints_for(self, ee_pose: np.ndarray) -> np.ndarray:
        """Joints ``[J]`` placing the gripper at ``ee_pose`` (x, y, z, yaw), solved from home via a point above
        it, so the arm comes down onto the table the way it would move there."""
        kin = self.arm.kinematics
        target = torch.as_tensor(np.asarray(ee_pose, dtype=np.float64))[None]
        above = target.clone()
        above[:, 2] = self.spec.workspace.high[2]
        q = solve_ik(kin, above, kin.home.to(target)[None]).q
        return solve_ik(kin, target, q).q[0].numpy()

    def ik_target(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        """Joint targets ``[J]`` for an action (and whether IK reached the clipped target)."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape not in ((2,), (5,)) or not np.isfinite(action).all():
            raise ValueError(f"an action is 2 (dx, dy) or 5 (dx, dy, dz, dyaw, gripper) finite values, got {action}")
        q = torch.from_numpy(self.joints())[None]
        ee = self.arm.kinematics.ee_xyzyaw(q)
        target = self.arm.targets(ee, torch.from_numpy(action)[None])
        result = solve_ik(self.arm.kinematics, target, q)
        return result.q[0].numpy(), bool(result.converged[0])

    def step(self, action: np.ndarray) -> EnvObservation:
        """Execute one end-effector displacement and return the new observation."""
        q_target, _ = self.ik_target(action)
        if len(action) == 5:
            self.gripper = float(np.clip(action[4], 0.0, 1.0))
            self._q_gripper_target = self.arm.gripper_joints(torch.tensor(self.gripper, dtype=torch.float64)).numpy()
        self.drive(q_target)
        return self.observe()

    def drive(self, q_target: np.ndarray) -> None:
        """Track joint targets ``[J]`` for one action's duration, interpolated from the current joints."""
        q_start = self.joints()
        for i in range(self.substeps):
            alpha = min(1.0, (i + 1) / (0.6 * self.substeps))  # reach the target early, then settle
            self.scene.robot.set_targets(self.data, q_start + alpha * (q_target - q_start), self._q_gripper_target)
            mujoco.mj_step(self.model, self.data)

    # ------------------------------------------------------------------ rendering
    def observe(self) -> EnvObservation:
        mujoco.mj_forward(self.model, self.data)
        images, masks, depths = [], [], []
        r = self._renderer
        for camera in self.cameras:
            r.update_scene(self.data, camera.name)
            images.append(r.render().copy())
            r.enable_segmentation_rendering()
            seg = r.render()
            r.disable_segmentation_rendering()
            masks.append((seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & self._robot_geom[np.maximum(seg[..., 0], 0)] & (seg[..., 0] >= 0))
            if self.depth:
                r.enable_depth_rendering()
                depths.append(r.render().astype(np.float32))
                r.disable_depth_rendering()
        ee = self.ee_pose()
        ee_state = self.arm.ee_state(torch.from_numpy(ee), torch.tensor(self.gripper, dtype=torch.float64)).numpy()
        return EnvObservation(
            images=np.stack(images),
            masks=np.stack(masks),
            depth=np.stack(depths) if self.depth else None,
            ee_pose=ee.astype(np.float32),
            ee_state=ee_state.astype(np.float32),
            joints=self.joints().astype(np.float32),
            gripper=self.gripper,
            object_poses=self.object_poses().astype(np.float32),
        )

    def render_world(self, object_poses: np.ndarray | None = None) -> np.ndarray:
        """Images ``[V, H, W, 3]`` with the robot hidden, objects at ``object_poses`` (default: where they are).

        This is how goal images are made: the goal world configuration without the robot.
        """
        saved = self.get_state() if object_poses is not None else None
        if object_poses is not None:
            self.set_object_poses(object_poses)
        mujoco.mj_forward(self.model, self.data)
        images = []
        for camera in self.cameras:
            self._renderer.update_scene(self.data, camera.name, scene_option=self._no_robot)
            images.append(self._renderer.render().copy())
        if saved is not None:
            self.set_state(saved)
        return np.stack(images)
