"""Tasks in the tabletop scene. Instances come from a seed, so every controller sees the same ones.

Push (the paper's simulated push, scaled to the shared workspace): the object starts near the
workspace centre, the goal is a fixed distance away in a random direction, and the gripper starts
behind the object (on the far side from the goal) at the push height, with a little noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from rac_core.protocols import Goal
from rac_core.sim.env import EnvObservation, TabletopEnv

__all__ = ["PushTaskConfig", "PushInstance", "PushTask"]


class PushTaskConfig(BaseModel):
    """Push task geometry, metres. The paper (WidowX-sized workspace) used 5 cm / 10 cm / 1 cm.

    Attributes:
        start_radius: the object starts within this distance of the workspace centre.
        goal_distance: the goal is this far from the start, in a uniformly random direction.
        behind_distance: gripper start distance behind the object's centre (away from the goal).
        start_noise: uniform noise on the gripper start, per axis.
        steps: actions per episode.
        success_threshold: success when the object ends within this distance of the goal.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    start_radius: float = Field(0.03, ge=0)
    goal_distance: float = Field(0.06, gt=0)
    behind_distance: float = Field(0.045, gt=0)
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
        ee_start: [4] (x, y, z, yaw) gripper start.
    """

    seed: int
    object_start: np.ndarray
    object_goal: np.ndarray
    ee_start: np.ndarray


class PushTask:
    """Samples push instances, sets them up in an environment, and measures success."""

    def __init__(self, config: PushTaskConfig | None = None) -> None:
        self.config = config or PushTaskConfig()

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
        goal = start + c.goal_distance * unit
        ee_xy = start - c.behind_distance * unit + rng.uniform(-c.start_noise, c.start_noise, size=2)
        return PushInstance(
            seed=seed,
            object_start=np.array([*start, yaw]),
            object_goal=np.array([*goal, yaw]),
            ee_start=np.array([*ee_xy, push_height, 0.0]),
        )

    def reset(self, env: TabletopEnv, instance: PushInstance) -> EnvObservation:
        """Put the object at its start and the gripper (closed) at its start pose."""
        q = env.joints_for(instance.ee_start)
        return env.reset(object_poses=self._objects(env, instance.object_start), joints=q, gripper=1.0)

    def goal(self, env: TabletopEnv, instance: PushInstance) -> Goal:
        """The object-only goal image (robot hidden) for ``instance``."""
        images = env.render_world(self._objects(env, instance.object_goal))
        return Goal(images=torch.from_numpy(images))

    def distance(self, observation: EnvObservation, instance: PushInstance) -> float:
        """Distance (metres) of the first object's centre from its goal, in the table plane."""
        return float(np.linalg.norm(observation.object_poses[0, :2] - instance.object_goal[:2]))

    def success(self, observation: EnvObservation, instance: PushInstance) -> bool:
        return self.distance(observation, instance) < self.config.success_threshold

    @staticmethod
    def _objects(env: TabletopEnv, first: np.ndarray) -> np.ndarray:
        """Poses [N, 3] with the task object first and any others parked out of the workspace."""
        n = len(env.scene.object_qpos)
        parked = [np.array([0.3, -0.3 + 0.12 * i, 0.0]) for i in range(1, n)]
        return np.stack([first, *parked])
