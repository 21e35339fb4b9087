"""Pick-and-place (the paper's simulated pick-and-place, scaled to the shared workspace).

A block starts on the table next to an elevated platform and must end on the platform at a goal
position. The controller gets three goals in turn, ``steps_per_goal`` actions each:

1. pick: the gripper closed on the block where it lies;
2. lift: the block held ``lift_height`` above the table;
3. place: the block released on the platform at the goal.

Each goal has an object-only image (robot hidden, block at the goal pose; for the lift goal the
block is drawn floating at the lift height), a goal end-effector pose and a goal gripper command,
for costs with a robot term (the paper weighs an end-effector L2 term against the image term
here; the gripper command is ours: the world term cannot see a block hidden in the hand). Every
goal is due when the next takes over (:meth:`PickPlaceTask.actions_left`), so plans are scored
there. The end-effector poses depend on where each robot holds the block (:func:`rac_core.sim.grasp.measure_grasp`); the
block's start and goals depend only on the seed, so every robot gets the same instances.
Success: the block's centre ends within ``success_threshold`` of the place goal (3-D distance, so
a block next to the platform is not a success).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
from pydantic import Field

from rac_core.protocols import Goal
from rac_core.registry import ComponentConfig
from rac_core.robot.spec import RobotSpec
from rac_core.sim.env import EnvObservation, TabletopEnv
from rac_core.sim.grasp import Grasp, measure_grasp, require_gripper
from rac_core.sim.scene import ObjectConfig, PlatformConfig, SceneConfig
from rac_core.sim.tasks.common import goal, with_others_parked

__all__ = ["PickPlaceTaskConfig", "PickPlaceInstance", "PickPlaceTask", "GOALS"]

GOALS = ("pick", "lift", "place")
GOAL_GRIPPER = (1.0, 1.0, 0.0)  # closed on the block, still closed, released on the platform


def _default_platform() -> PlatformConfig:
    return PlatformConfig(position=(0.0, 0.05), size=(0.05, 0.035, 0.015))


def _default_block() -> ObjectConfig:
    return ObjectConfig(size=(0.015, 0.015, 0.015), mass=0.05, friction=1.0)


class PickPlaceTaskConfig(ComponentConfig):
    """Pick-and-place geometry, metres and radians.

    The paper starts the block with 6 cm of uniform noise next to the platform and the gripper
    above it with 3 cm of noise; in the shared workspace (x, y in [-0.09, 0.09]) the block's
    region is 6 x 3 cm and the gripper noise 1.5 cm, which keeps the open fingers clear of the
    platform and every goal inside the workspace.

    Attributes:
        platform: the elevated platform (its top is the place height).
        block: the object to move (object 0 of the scene); 3 cm, 50 g, friction 1 grasps reliably.
        start_centre: (x, y) centre of the block's start region.
        start_noise: (x, y) half-widths of the uniform start region.
        yaw_noise: the block's yaw is uniform in +-this.
        place_noise: (x, y) half-widths of the uniform place goal region around the platform centre.
        lift_height: how far the lift goal raises the block.
        hover_height: the gripper starts this far above the grasp height ...
        ee_noise: ... with this much uniform noise per axis.
        steps_per_goal: actions per goal (the paper: 5).
        success_threshold: success when the block ends within this distance of the place goal.
        grip_force: newtons the gripper squeezes with (the scene's ``grip_force``; a robot's
            ``RobotSpec.max_grip_force`` caps it). A Panda squeezes with up to 70 N; at the scenes'
            default 10 N a block held 5 mm off the pad centre, or 5 mm high, spins out of the
            Panda's and the SO-101's fingers, at 30 N neither does.
    """

    kind: str = "pick_place"
    platform: PlatformConfig = Field(default_factory=_default_platform)
    block: ObjectConfig = Field(default_factory=_default_block)
    start_centre: tuple[float, float] = (0.0, -0.045)
    start_noise: tuple[float, float] = (0.03, 0.015)
    yaw_noise: float = Field(math.pi / 8, ge=0, le=math.pi / 4)
    place_noise: tuple[float, float] = (0.03, 0.01)
    lift_height: float = Field(0.08, gt=0)
    hover_height: float = Field(0.04, ge=0)
    ee_noise: float = Field(0.015, ge=0)
    steps_per_goal: int = Field(5, ge=1)
    success_threshold: float = Field(0.025, gt=0)
    grip_force: float = Field(30.0, gt=0, allow_inf_nan=False)

    @property
    def steps(self) -> int:
        """Actions per episode: three goals."""
        return len(GOALS) * self.steps_per_goal

    def scene(self, base: SceneConfig | None = None) -> SceneConfig:
        """``base`` (default scene) with the task's block as object 0, its platform and grip force."""
        base = base or SceneConfig()
        update = {"objects": [self.block, *base.objects[1:]], "platform": self.platform, "grip_force": self.grip_force}
        return base.model_copy(update=update)


@dataclass(frozen=True)
class PickPlaceInstance:
    """One pick-and-place task.

    Attributes:
        seed: the seed it was sampled from.
        object_start: [3] (x, y, yaw) of the block on the table.
        object_place: [3] (x, y, yaw) of the block on the platform at the place goal.
        ee_noise: [3] (x, y, z) offset of the gripper start from its spot above the block.
    """

    seed: int
    object_start: np.ndarray
    object_place: np.ndarray
    ee_noise: np.ndarray


class PickPlaceTask:
    """Samples pick-and-place instances, sets them up, gives their three goals and measures success."""

    name = "pick_place"
    action_dim = 5  # (dx, dy, dz, dyaw, gripper) (TaskActions)

    def __init__(self, config: PickPlaceTaskConfig | None = None) -> None:
        self.config = config or PickPlaceTaskConfig()
        self._grasps: weakref.WeakKeyDictionary[TabletopEnv, Grasp] = weakref.WeakKeyDictionary()

    @property
    def steps(self) -> int:
        """Actions per episode."""
        return self.config.steps

    def scene(self, base: SceneConfig | None = None) -> SceneConfig:
        """``base`` (default scene) with the task's block and platform."""
        return self.config.scene(base)

    def check_robot(self, robot: RobotSpec) -> None:
        """Refuse a robot that cannot grasp, before any episode runs.

        Raises:
            GripperError: ``robot`` has no gripper (see :func:`rac_core.sim.grasp.require_gripper`).
        """
        require_gripper(robot)

    def instance(self, seed: int, robot: RobotSpec) -> PickPlaceInstance:
        """The instance of ``seed``: the same for every robot."""
        return self.sample(seed)

    def sample(self, seed: int) -> PickPlaceInstance:
        """The instance of ``seed`` (the same for every robot)."""
        c = self.config
        rng = np.random.default_rng(seed)
        start = np.asarray(c.start_centre) + rng.uniform(-1.0, 1.0, size=2) * np.asarray(c.start_noise)
        yaw = rng.uniform(-c.yaw_noise, c.yaw_noise)
        place = np.asarray(c.platform.position) + rng.uniform(-1.0, 1.0, size=2) * np.asarray(c.place_noise)
        noise = rng.uniform(-c.ee_noise, c.ee_noise, size=3)
        return PickPlaceInstance(
            seed=seed, object_start=np.array([*start, yaw]), object_place=np.array([*place, yaw]), ee_noise=noise
        )

    def grasp(self, env: TabletopEnv) -> Grasp:
        """How ``env``'s robot holds the block (measured once per environment).

        Raises:
            ValueError: ``env``'s scene is not this task's (see :meth:`PickPlaceTaskConfig.scene`).
        """
        scene = env.scene.config
        if scene.platform != self.config.platform or scene.objects[0] != self.config.block:
            raise ValueError(
                f"the environment's scene is not this task's: platform {scene.platform}, object 0 {scene.objects[0]}; "
                "build it with TabletopEnv(robot, PickPlaceTaskConfig(...).scene())"
            )
        if env not in self._grasps:
            self._grasps[env] = measure_grasp(env)
        return self._grasps[env]

    def grip_yaw(self, object_yaw: float) -> float:
        """The gripper yaw that closes on the block's faces: its yaw modulo its symmetry, nearest 0."""
        block = self.config.block
        if block.shape == "cylinder":
            return 0.0
        period = math.pi / 2 if math.isclose(block.size[0], block.size[1]) else math.pi
        return (object_yaw + period / 2) % period - period / 2

    def start(self, env: TabletopEnv, instance: PickPlaceInstance) -> tuple[np.ndarray, np.ndarray]:
        """``env``'s robot's start for ``instance``: (ee pose [4], joints [J]), the open gripper above the
        block (plus the instance's noise, yaw 0), raised until the robot clears the block and the
        platform (:meth:`TabletopEnv.clear_start`)."""
        grasp = self.grasp(env)
        xy = grasp.tool_xy(instance.object_start[:2], 0.0, held=False) + instance.ee_noise[:2]
        ee = np.array([*xy, grasp.height + self.config.hover_height + instance.ee_noise[2], 0.0])
        ee[:3] = np.clip(ee[:3], env.spec.workspace.low, env.spec.workspace.high)
        objects = with_others_parked(env, instance.object_start)
        return env.clear_start(ee, np.array([0.0, 0.0, 1.0]), objects, gripper=0.0)

    def reset(self, env: TabletopEnv, instance: PickPlaceInstance) -> EnvObservation:
        """Block at its start, gripper open at the robot's start (:meth:`start`); the observation's
        ``ee_pose`` is the start used."""
        _, q = self.start(env, instance)
        return env.reset(object_poses=with_others_parked(env, instance.object_start), joints=q, gripper=0.0)

    def goal_object_poses(self, instance: PickPlaceInstance) -> np.ndarray:
        """[3, 7] block pose (position + quaternion wxyz) of the pick, lift and place goals."""
        c = self.config
        half = c.block.half_height
        (x, y, yaw), (px, py, _) = instance.object_start, instance.object_place
        quat = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        top = 2 * c.platform.size[2]
        return np.array([[x, y, half, *quat], [x, y, half + c.lift_height, *quat], [px, py, top + half, *quat]])

    def goal_ee_poses(self, env: TabletopEnv, instance: PickPlaceInstance) -> np.ndarray:
        """[3, 4] end-effector (x, y, z, yaw) of the pick, lift and place goals for ``env``'s robot."""
        grasp = self.grasp(env)
        yaw = self.grip_yaw(instance.object_start[2])
        lift = self.config.lift_height
        # The hand closes where it came down (the block slides into the hold) and rises straight up.
        pick = grasp.tool_xy(instance.object_start[:2], yaw, held=False)
        place = grasp.tool_xy(instance.object_place[:2], yaw, held=True)
        raised = grasp.height + 2 * self.config.platform.size[2]
        return np.array([[*pick, grasp.height, yaw], [*pick, grasp.height + lift, yaw], [*place, raised, yaw]])

    def goals(self, env: TabletopEnv, instance: PickPlaceInstance) -> list[Goal]:
        """The pick, lift and place goals: object-only images, end-effector poses and gripper
        commands (:data:`GOAL_GRIPPER`)."""
        poses, ee = self.goal_object_poses(instance), self.goal_ee_poses(env, instance)
        return [goal(env, pose, ee_pose, gripper) for pose, ee_pose, gripper in zip(poses, ee, GOAL_GRIPPER)]

    def goal_index(self, step: int) -> int:
        """Which goal (0 pick, 1 lift, 2 place) action ``step`` (0-based) works toward."""
        if step < 0:
            raise ValueError(f"step must be >= 0, got {step}")
        return min(step // self.config.steps_per_goal, len(GOALS) - 1)

    def actions_left(self, step: int) -> int:
        """Actions left for the goal of action ``step`` (0-based), this one included: the goal is
        due when the next one takes over, so plans are scored there (the last goal: at the end)."""
        if step < 0:
            raise ValueError(f"step must be >= 0, got {step}")
        per_goal = self.config.steps_per_goal
        if step >= (len(GOALS) - 1) * per_goal:
            return max(1, self.steps - step)
        return per_goal - step % per_goal

    def distance(self, observation: EnvObservation, instance: PickPlaceInstance) -> float:
        """Distance (metres) of the block's centre from the place goal."""
        return float(np.linalg.norm(observation.object_poses[0, :3] - self.goal_object_poses(instance)[2, :3]))

    def success(self, observation: EnvObservation, instance: PickPlaceInstance) -> bool:
        return self.distance(observation, instance) < self.config.success_threshold
