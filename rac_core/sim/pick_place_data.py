"""Grasping episodes for pick-and-place world models.

Gaussian displacements alone almost never close the gripper on the block, so a world model trained
on them has never seen a block lifted. :class:`PickPlaceEpisodes` starts every episode like a
pick-and-place instance (block by the platform, open gripper above it) and, in a share of the
episodes, follows the scripted solution (:class:`~rac_core.sim.scripted.ScriptedPickPlace`) with
Gaussian noise on every displacement and random gripper flips; the other episodes and every action
after the script's 15 are random 5-D actions. The data therefore holds grasps, lifts, carries,
drops and misses, from the same start distribution the controller sees.

:class:`PickPlaceEpisodes` is the picklable ``make_episode(seed) -> Episode`` that
:func:`rac_core.data.collect.collect` runs in its workers, like
:class:`~rac_core.sim.collection.RandomEpisodes`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rac_core.data.schema import Episode
from rac_core.robot.spec import RobotSpec
from rac_core.robot.variants import RobotVariant
from rac_core.sim.collection import episode_from
from rac_core.sim.env import EnvObservation, TabletopEnv
from rac_core.sim.grasp import require_gripper
from rac_core.sim.scene import SceneConfig
from rac_core.sim.scripted import ScriptedPickPlace
from rac_core.sim.tasks.pick_place import PickPlaceTask, PickPlaceTaskConfig

__all__ = ["PickPlacePolicyConfig", "PickPlaceEpisodes"]


class PickPlacePolicyConfig(BaseModel):
    """The noisy scripted / random policy of the grasping data.

    Attributes:
        length: frames per episode (actions = length - 1).
        scripted_share: probability that an episode follows the scripted solution for its first
            ``task.steps`` actions (the others are random from the start).
        noise: standard deviation added to each scripted (dx, dy, dz), metres.
        flip: probability per action that the gripper command is inverted.
        xyz_sigma: standard deviation of the random (dx, dy, dz), metres.
        yaw_sigma: standard deviation of the random dyaw, radians.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    length: int = Field(30, ge=2)
    scripted_share: float = Field(0.7, ge=0.0, le=1.0)
    noise: float = Field(0.005, ge=0.0)
    flip: float = Field(0.1, ge=0.0, le=1.0)
    xyz_sigma: float = Field(0.02, gt=0.0)
    yaw_sigma: float = Field(0.1, ge=0.0)


@dataclass
class PickPlaceEpisodes:
    """``make_episode(seed)`` for one robot in the pick-and-place scene.

    The instance of episode ``seed`` is ``task.sample(seed)``: collect with a seed range disjoint
    from the control episodes' instances (the transfer experiment offsets it by a million).

    Attributes:
        robot: the robot spec.
        task: the pick-and-place geometry (its scene: block and platform).
        policy: the data policy.
        scene: the base scene (its views; the task adds its block and platform), as for
            :class:`~rac_core.sim.collection.RandomEpisodes`.
        variant: robot variant (name stored in the episode).
    """

    robot: RobotSpec
    task: PickPlaceTaskConfig = field(default_factory=PickPlaceTaskConfig)
    policy: PickPlacePolicyConfig = field(default_factory=PickPlacePolicyConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    variant: RobotVariant | None = None
    _env: TabletopEnv | None = field(default=None, init=False, repr=False, compare=False)
    _task: PickPlaceTask | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        require_gripper(self.robot)  # before any worker starts

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_env"] = state["_task"] = None  # rebuilt in each worker
        return state

    @property
    def env(self) -> TabletopEnv:
        if self._env is None:
            self._task = PickPlaceTask(self.task)
            self._env = TabletopEnv(self.robot, self._task.scene(self.scene), self.variant)
        return self._env

    def __call__(self, seed: int) -> Episode:
        env, p = self.env, self.policy
        assert self._task is not None
        rng = np.random.default_rng(seed)
        instance = self._task.sample(seed)
        observations = [self._task.reset(env, instance)]
        script = ScriptedPickPlace(self._task, env, instance) if rng.uniform() < p.scripted_share else None
        actions = np.zeros((p.length - 1, 5), dtype=np.float32)
        for t in range(p.length - 1):
            action = self._action(t, observations[-1], script, rng)
            observations.append(env.step(action))
            actions[t] = action
        return episode_from(env, observations, actions, seed, self.variant, depth=False, task="pick_place_random")

    def _action(self, t: int, obs: EnvObservation, script: ScriptedPickPlace | None, rng: np.random.Generator) -> np.ndarray:
        p = self.policy
        if script is not None and t < self._task.steps:  # type: ignore[union-attr]
            action = script.action(t, obs)
            action[:3] += rng.normal(0.0, p.noise, size=3)
        else:
            action = np.array([*rng.normal(0.0, p.xyz_sigma, size=3), rng.normal(0.0, p.yaw_sigma), obs.gripper])
        if rng.uniform() < p.flip:
            action[4] = 1.0 - round(float(action[4]))
        return action
