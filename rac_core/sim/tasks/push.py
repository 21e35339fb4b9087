"""Push (the paper's simulated push, scaled to the shared workspace).

The object starts near the workspace centre, the goal is a fixed distance away in a random
direction, and the gripper starts closed behind the object (on the far side from the goal) at the
push height, with a little noise. Its yaw puts the closing axis across the push direction: the
shipped hands are about 2 cm thick that way (5 cm along the closing axis), so they push with a
broad face and start clear of the object whatever its yaw; a wider hand (a bare flange) starts
further back, just clear of the object (:meth:`PushTask.start`). Success: the object's centre ends within ``success_threshold``
of the goal in the table plane. Instances come from a seed, so every controller and every robot
sees the same ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from rac_core.protocols import Goal
from rac_core.registry import ComponentConfig
from rac_core.robot.spec import RobotSpec
from rac_core.sim.env import EnvObservation, TabletopEnv
from rac_core.sim.scene import SceneConfig
from rac_core.sim.tasks.common import goal, with_others_parked

__all__ = ["PushTaskConfig", "PushInstance", "PushTask"]


class PushTaskConfig(ComponentConfig):
    """Push task geometry, metres.

    The paper's push (a WidowX-sized workspace) starts the object within 5 cm of the centre and puts
    the goal 10 cm away, with 1 cm of gripper noise and success under 5 cm. The shared workspace is
    x, y in [-0.09, 0.09] (the SO-101 reaches no further pointing down), so start radius and goal
    distance are scaled by 0.6 to 3 cm and 6 cm: start and goal then always lie inside it.

    Attributes:
        start_radius: the object starts within this distance of the workspace centre.
        goal_distance: the goal is this far from the start, in a uniformly random direction.
        behind_distance: gripper start distance behind the object's centre (away from the goal);
            5.5 cm keeps a 1 cm-thick hand clear of a 4 cm block at any yaw despite the noise.
        start_noise: uniform noise on the gripper start, per axis.
        steps: actions per episode.
        success_threshold: success when the object ends within this distance of the goal.
    """

    kind: str = "push"
    start_radius: float = Field(0.03, ge=0)
    goal_distance: float = Field(0.06, gt=0)
    behind_distance: float = Field(0.055, gt=0)
    start_noise: float = Field(0.01, ge=0)
    steps: int = Field(10, ge=1)
    success_threshold: float = Field(0.03, gt=0)


@dataclass(frozen=True)
class PushInstance:
    """One push task: where things start and where the object should go.

    Attributes:
        seed: the seed it was sampled from.
        object_start: [3] (x, y, yaw) of the object.
        object_goal: [3] (x, y, yaw) goal of the object (same yaw).
        ee_start: [4] (x, y, z, yaw) nominal gripper start; a robot whose hand would touch the object
            there starts further back (:meth:`PushTask.start`).
    """

    seed: int
    object_start: np.ndarray
    object_goal: np.ndarray
    ee_start: np.ndarray


class PushTask:
    """Samples push instances, sets them up in an environment, and measures success."""

    name = "push"
    action_dim = 2  # (dx, dy) at the push height (TaskActions)

    def __init__(self, config: PushTaskConfig | None = None) -> None:
        self.config = config or PushTaskConfig()

    @property
    def steps(self) -> int:
        """Actions per episode."""
        return self.config.steps

    def scene(self, base: SceneConfig | None = None) -> SceneConfig:
        """The scene pushing runs in: ``base`` (default scene) unchanged."""
        return base or SceneConfig()

    def check_robot(self, robot: RobotSpec) -> None:
        """Every robot can push: a bare flange as well as a hand."""

    def instance(self, seed: int, robot: RobotSpec) -> PushInstance:
        """The instance of ``seed`` for ``robot`` (pushing at its push height)."""
        return self.sample(seed, robot.push_height)

    def sample(self, seed: int, push_height: float) -> PushInstance:
        """The instance of ``seed`` for a robot pushing at ``push_height``."""
        c = self.config
        rng = np.random.default_rng(seed)
        r = c.start_radius * np.sqrt(rng.uniform())
        a = rng.uniform(0, 2 * np.pi)
        start = np.array([r * np.cos(a), r * np.sin(a)])
        direction = rng.uniform(0, 2 * np.pi)
        unit = np.array([np.cos(direction), np.sin(direction)])
        yaw = rng.uniform(-np.pi / 4, np.pi / 4)
        target = start + c.goal_distance * unit
        ee_xy = start - c.behind_distance * unit + rng.uniform(-c.start_noise, c.start_noise, size=2)
        ee_yaw = (direction + np.pi / 2 + np.pi / 2) % np.pi - np.pi / 2  # closing axis across the push, in [-pi/2, pi/2)
        return PushInstance(
            seed=seed,
            object_start=np.array([*start, yaw]),
            object_goal=np.array([*target, yaw]),
            ee_start=np.array([*ee_xy, push_height, ee_yaw]),
        )

    def start(self, env: TabletopEnv, instance: PushInstance) -> tuple[np.ndarray, np.ndarray]:
        """``env``'s robot's start for ``instance``: (ee pose [4], joints [J]).

        ``instance.ee_start`` moved back against the push direction (same height and yaw) until the
        robot clears the object (:meth:`TabletopEnv.clear_start`): a hand wider than the sampled
        ``behind_distance`` allows would otherwise shove the object as the reset settles. Only the
        robot's start depends on the robot; the object's start and goal do not.
        """
        line = instance.object_goal[:2] - instance.object_start[:2]
        away = np.array([*(-line / np.linalg.norm(line)), 0.0])
        objects = with_others_parked(env, instance.object_start)
        return env.clear_start(instance.ee_start, away, objects, gripper=1.0)

    def reset(self, env: TabletopEnv, instance: PushInstance) -> EnvObservation:
        """Put the object at its start and the gripper (closed) at the robot's start (:meth:`start`);
        the observation's ``ee_pose`` is the start used."""
        _, q = self.start(env, instance)
        return env.reset(object_poses=with_others_parked(env, instance.object_start), joints=q, gripper=1.0)

    def goal(self, env: TabletopEnv, instance: PushInstance) -> Goal:
        """The object-only goal image (robot hidden) for ``instance``."""
        return goal(env, instance.object_goal)

    def goals(self, env: TabletopEnv, instance: PushInstance) -> list[Goal]:
        """The episode's goals: one."""
        return [self.goal(env, instance)]

    def goal_index(self, step: int) -> int:
        """Which goal action ``step`` pursues: always the only one."""
        return 0

    def actions_left(self, step: int) -> None:
        """The push goal has no deadline within the plan: every plan is scored at its horizon."""
        return None

    def distance(self, observation: EnvObservation, instance: PushInstance) -> float:
        """Distance (metres) of the first object's centre from its goal, in the table plane."""
        return float(np.linalg.norm(observation.object_poses[0, :2] - instance.object_goal[:2]))

    def success(self, observation: EnvObservation, instance: PushInstance) -> bool:
        return self.distance(observation, instance) < self.config.success_threshold
