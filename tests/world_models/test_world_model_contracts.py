"""Every shipped world-model kind passes rac_core.testing.WorldModelContract, as installed."""

from __future__ import annotations

import os
from typing import Any, ClassVar, Iterator

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from rac_core.build import build_task  # noqa: E402
from rac_core.protocols import Observation, RobotRollout  # noqa: E402
from rac_core.registry import BuildContext, ComponentConfig, Registration  # noqa: E402
from rac_core.sim.env import TabletopEnv  # noqa: E402
from rac_core.sim.scene import SceneConfig  # noqa: E402
from rac_core.testing import WorldModelContract  # noqa: E402
from rac_core.world_models.cyclegan import CycleGANSpec, TranslatorCheckpoint, save_translator  # noqa: E402
from rac_core.world_models.cyclegan.networks import ResnetGenerator  # noqa: E402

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


class TestEnsemble(WorldModelContract):
    """Two members of different kinds: the world as it is and a tiny fresh Visual Foresight model."""

    kind = "ensemble"
    config: ClassVar[dict] = {"members": [{"kind": "static"}, {"kind": "vf", **TINY}]}


class TestCycleGAN(WorldModelContract):
    """An untrained tiny translator in front of a tiny fresh VF+State model."""

    kind = "cyclegan"
    config: ClassVar[dict] = {"translator": "set-by-the-fixture.pt", "world_model": {"kind": "vf_state", **TINY}, "action_dim": 5}

    @pytest.fixture(scope="class")
    @classmethod
    def component_config(cls, registration: Registration, tmp_path_factory: pytest.TempPathFactory) -> ComponentConfig:
        spec = CycleGANSpec(image_size=(cls.width, cls.height), ngf=4, ndf=4, blocks=1, disc_layers=2)
        torch.manual_seed(0)
        nets = ResnetGenerator(spec), ResnetGenerator(spec)
        path = save_translator(tmp_path_factory.mktemp("translator") / "translator.pt",
                               TranslatorCheckpoint(spec, nets[0].state_dict(), nets[1].state_dict(), {"a": "franka", "b": "so101"}))
        return registration.config_model.model_validate({"kind": cls.kind, **cls.config, "translator": str(path)})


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
