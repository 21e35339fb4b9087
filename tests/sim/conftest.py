"""Shared simulator fixtures: one environment per robot and scene, built once per session."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from rac_core.build import registered_spec  # noqa: E402
from rac_core.sim.env import TabletopEnv  # noqa: E402
from rac_core.sim.scene import SceneConfig  # noqa: E402
from rac_core.sim.tasks import PickPlaceTaskConfig  # noqa: E402

ROBOTS = ("so101", "franka", "ur5")
SCENES = {"default": SceneConfig(), "pick_place": PickPlaceTaskConfig().scene()}


@pytest.fixture(scope="session")
def make_env() -> Iterator[Callable[..., TabletopEnv]]:
    """``make_env(robot, scene="default") -> TabletopEnv``, cached: reset it before use."""
    envs: dict[tuple[str, str], TabletopEnv] = {}

    def make(robot: str, scene: str = "default") -> TabletopEnv:
        if (robot, scene) not in envs:
            spec, variant = registered_spec(robot)
            envs[robot, scene] = TabletopEnv(spec, SCENES[scene], variant)
        return envs[robot, scene]

    yield make
    for env in envs.values():
        env.close()
