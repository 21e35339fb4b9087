"""Every shipped world-model kind passes rac_core.testing.WorldModelContract, as installed."""

from __future__ import annotations

import os
from typing import Any, ClassVar, Iterator

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from rac_core.build import build_task  # noqa: E402
from rac_core.protocols import Observation, RobotRollout  # noqa: E402
from rac_core.registry import BuildContext  # noqa: E402
from rac_core.sim.env import TabletopEnv  # noqa: E402
from rac_core.sim.scene import SceneConfig  # noqa: E402
from rac_core.testing import WorldModelContract  # noqa: E402

TINY = dict(channels=(4, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4)


class TestStatic(WorldModelContract):
    kind = "static"


class TestRA(WorldModelContract):
    kind = "ra"
    config: ClassVar[dict] = TINY
    robot = "so101"
    views = 2


class TestVF(WorldModelContract):
    kind = "vf"
    config: ClassVar[dict] = TINY


class TestVFState(WorldModelContract):
    kind = "vf_state"
    config: ClassVar[dict] = {**TINY, "action_dim": 5}  # the unit-box stand-in normalises its states


class TestSimulator(WorldModelContract):
    """The simulator predicts from the tabletop's state, so its observation and rollout are real ones."""

    kind = "simulator"
    config: ClassVar[dict] = {"threads": 1}
    robot = "franka"

    @pytest.fixture(scope="class")
    @classmethod
    def env(cls, context: BuildContext) -> Iterator[TabletopEnv]:
        env = TabletopEnv(context.robot.spec, SceneConfig(cameras=context.camera_configs))
        yield env
        env.close()

    @pytest.fixture
    def observation(self, env: TabletopEnv, context: BuildContext) -> Observation:
        task = build_task("push")
        return task.reset(env, task.instance(0, env.spec)).to_observation()

    @pytest.fixture
    def rollout(self, built: Any, observation: Observation, context: BuildContext, generator: torch.Generator) -> RobotRollout:
        actions = (torch.rand(self.batch, self.steps, built.action_dim, generator=generator) - 0.5) * 0.02
        return context.robot.rollout(observation.robot_state, actions, context.cameras)
