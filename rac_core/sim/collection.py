"""Random-policy episodes for world-model training data (RoboNet style).

:class:`RandomEpisodes` is the picklable ``make_episode(seed) -> Episode`` that
:func:`rac_core.data.collect.collect` runs in its worker processes: each worker builds its own
environment on first use (MuJoCo rendering contexts do not cross processes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rac_core.data.schema import Episode
from rac_core.robot.spec import RobotSpec
from rac_core.robot.variants import RobotVariant
from rac_core.sim.env import EnvObservation, TabletopEnv
from rac_core.sim.scene import SceneConfig

__all__ = ["RandomPolicyConfig", "RandomEpisodes", "episode_from"]


class RandomPolicyConfig(BaseModel):
    """Gaussian end-effector displacements at the push height.

    Attributes:
        length: frames per episode (actions = length - 1).
        xy_sigma: standard deviation of (dx, dy) per action, metres (RoboNet: 3.5 cm).
        correlation: 0 gives independent actions; closer to 1 gives smoother, temporally correlated
            motion (AR(1) with this coefficient, same marginal sigma).
        object_spread: objects are placed uniformly within this distance of the workspace centre.
        start_spread: the gripper starts uniformly within this distance of the workspace centre.
        start_yaw: the gripper's start yaw is uniform in [-start_yaw, start_yaw] radians (0: always 0).
            Actions are (dx, dy), so the yaw stays where it starts: a learned P_r
            (:mod:`rac_core.robot.learned_dynamics`) only knows the yaws its data started at, and the
            push task starts at any yaw in [-pi/2, pi/2) (give pi/2 to cover it).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    length: int = Field(30, ge=2)
    xy_sigma: float = Field(0.035, gt=0)
    correlation: float = Field(0.0, ge=0, lt=1)
    object_spread: float = Field(0.06, ge=0)
    start_spread: float = Field(0.08, ge=0)
    start_yaw: float = Field(0.0, ge=0, le=math.pi)


@dataclass
class RandomEpisodes:
    """``make_episode(seed)`` for one robot in the tabletop scene.

    Attributes:
        robot: the robot spec.
        scene: the scene config.
        policy: the random policy.
        variant: robot variant (name stored in the episode).
        depth: record depth images too.
    """

    robot: RobotSpec
    scene: SceneConfig = field(default_factory=SceneConfig)
    policy: RandomPolicyConfig = field(default_factory=RandomPolicyConfig)
    variant: RobotVariant | None = None
    depth: bool = False
    _env: TabletopEnv | None = field(default=None, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_env"] = None  # rebuilt in each worker
        return state

    @property
    def env(self) -> TabletopEnv:
        if self._env is None:
            self._env = TabletopEnv(self.robot, self.scene, self.variant, depth=self.depth)
        return self._env

    def __call__(self, seed: int) -> Episode:
        env, p = self.env, self.policy
        rng = np.random.default_rng(seed)
        observations = [self._reset(env, rng)]
        actions = np.zeros((p.length - 1, 5), dtype=np.float32)
        noise = np.zeros(2)
        scale = np.sqrt(1.0 - p.correlation**2)
        for t in range(p.length - 1):
            noise = p.correlation * noise + scale * rng.normal(0.0, p.xy_sigma, size=2)
            obs = env.step(noise)
            actions[t, :2] = noise
            actions[t, 4] = env.gripper
            observations.append(obs)
        return episode_from(env, observations, actions, seed, self.variant, self.depth)

    def _reset(self, env: TabletopEnv, rng: np.random.Generator) -> EnvObservation:
        objects, q = self.sample_start(env, rng)
        return env.reset(object_poses=objects, joints=q, gripper=1.0)

    def sample_start(self, env: TabletopEnv, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """An episode's start from ``rng``: object poses ``[N, 3]`` (x, y, yaw) and arm joints ``[J]``.

        The gripper's sampled start is moved horizontally away from the nearest object until the robot
        clears every object (:meth:`TabletopEnv.clear_start`), so no episode starts with the hand on
        an object; that takes no draws from ``rng``.
        """
        p = self.policy
        n = len(env.scene.object_qpos)
        objects = np.zeros((n, 3))
        for i in range(n):  # rejection-sample non-overlapping placements
            for _ in range(100):
                xy = _disc(rng, p.object_spread)
                clear = all(
                    np.linalg.norm(xy - objects[j, :2]) > env.scene.config.objects[i].radius + env.scene.config.objects[j].radius + 0.01
                    for j in range(i)
                )
                if clear:
                    break
            objects[i] = [*xy, rng.uniform(-np.pi, np.pi)]
        xy = _disc(rng, p.start_spread)
        yaw = rng.uniform(-p.start_yaw, p.start_yaw) if p.start_yaw > 0 else 0.0  # no draw at 0: earlier collections stay bit for bit
        start = np.array([*xy, self.robot.push_height, yaw])
        _, q = env.clear_start(start, _away_from_objects(env, start[:2], objects), objects, gripper=1.0)
        return objects, q


def episode_from(
    env: TabletopEnv,
    obs: list[EnvObservation],
    actions: np.ndarray,
    seed: int,
    variant: RobotVariant | None,
    depth: bool,
    task: str = "random",
) -> Episode:
    """An :class:`Episode` of ``env``'s robot from its T+1 observations and ``actions [T, 5]``."""
    return Episode(
        images=np.stack([o.images for o in obs]),
        masks=np.stack([o.masks for o in obs]),
        depth=np.stack([o.depth for o in obs]) if depth else None,
        ee_pose=np.stack([o.ee_pose for o in obs]).astype(np.float32),
        ee_state=np.stack([o.ee_state for o in obs]).astype(np.float32),
        joints=np.stack([o.joints for o in obs]).astype(np.float32),
        gripper=np.array([o.gripper for o in obs], dtype=np.float32),
        actions=actions,
        object_poses=np.stack([o.object_poses for o in obs]).astype(np.float32),
        robot=env.spec.name,
        variant=variant.name if variant else "default",
        seed=int(seed),
        camera_names=tuple(c.name for c in env.cameras),
        intrinsics=np.stack([c.K for c in env.cameras]),
        extrinsics=np.stack([c.world_to_camera for c in env.cameras]),
        task=task,
    )


def _away_from_objects(env: TabletopEnv, xy: np.ndarray, objects: np.ndarray) -> np.ndarray:
    """[3] horizontal unit direction from the object nearest ``xy [2]`` (of ``objects [N, 3]``) to ``xy``:
    where a start that lands on an object moves to clear it. Toward the robot's base if ``xy`` is that
    object's centre."""
    offsets = xy - objects[:, :2]
    offset = offsets[np.argmin(np.linalg.norm(offsets, axis=1))]
    if np.linalg.norm(offset) < 1e-6:
        offset = np.asarray(env.spec.base_position[:2], dtype=np.float64) - xy
    return np.array([*(offset / np.linalg.norm(offset)), 0.0])


def _disc(rng: np.random.Generator, radius: float) -> np.ndarray:
    r = radius * np.sqrt(rng.uniform())
    a = rng.uniform(0.0, 2.0 * np.pi)
    return np.array([r * np.cos(a), r * np.sin(a)])
