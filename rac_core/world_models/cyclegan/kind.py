"""The ``cyclegan`` world-model kind: the paper's CycleGAN baseline (Table 2, following AVID).

A CycleGAN trained between images of the test-time robot (domain A, e.g. the Franka) and the
train-time robot (domain B, e.g. the SO-101) makes the test robot look like the train robot; the
train robot's world model (VF+State in the paper) then predicts from the translated images, and
the cost compares those predictions with the goal.

The goal image is not translated: rac's goals show the world without any robot (object-only), so
there is no robot in it to restyle, and the translator, trained only on frames with a robot in
them, could only alter the scene it should keep.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import torch
from pydantic import Field, field_validator

from rac_core.hookspecs import hookimpl
from rac_core.images import to_model, to_uint8
from rac_core.protocols import Observation, Prediction, RobotRollout, WorldModel
from rac_core.registry import BuildContext, ComponentConfig, Register
from rac_core.world_models.cyclegan.translator import Translator

__all__ = ["CycleGANWorldConfig", "CycleGANWorldModel", "build_cyclegan_world_model"]


class CycleGANWorldConfig(ComponentConfig):
    """Config of the ``cyclegan`` world model.

    Attributes:
        translator: CycleGAN checkpoint written by ``rac train --kind cyclegan`` (its A -> B generator is used).
        world_model: the inner world-model section, e.g. ``{kind: vf_state, checkpoint: runs/so101/vf_state.pt}``,
            built through the registry; its ``action_dim`` defaults to this one's.
        action_dim: A, the action size (the inner model's must agree).
    """

    kind: Literal["cyclegan"] = "cyclegan"
    translator: Path
    world_model: dict[str, Any]
    action_dim: int = Field(2, ge=1)

    @field_validator("world_model")
    @classmethod
    def _inner_kind(cls, section: dict[str, Any]) -> dict[str, Any]:
        kind = section.get("kind")
        if not isinstance(kind, str) or not kind:
            raise ValueError("the inner world_model section needs a kind, e.g. {kind: vf_state, checkpoint: ...}")
        if kind == "cyclegan":
            raise ValueError("the inner world_model of a cyclegan world model cannot itself be a cyclegan")
        return section


class CycleGANWorldModel:
    """Translates the observation A -> B, then predicts with the train robot's world model.

    Attributes:
        translator: the CycleGAN generators.
        inner: the world model that predicts from the translated images.
        action_dim, image_size: the inner model's.
    """

    def __init__(self, translator: Translator, inner: WorldModel) -> None:
        if tuple(translator.image_size) != tuple(inner.image_size):
            raise ValueError(f"the translator works on {translator.image_size} images but the inner world model predicts {inner.image_size}")
        self.translator = translator
        self.inner = inner
        self.action_dim = inner.action_dim
        self.image_size = inner.image_size
        self.stochastic = bool(getattr(inner, "stochastic", False))

    def translate(self, observation: Observation) -> Observation:
        """The observation with its images ``[V, H, W, 3]`` uint8 translated A -> B (every view, by the one generator).

        Masks, state and depth are kept: the robot is where it was, only its look changes.
        """
        images = observation.images
        if images.ndim != 4 or images.shape[-1] != 3:
            raise ValueError(f"observation images must be [V, H, W, 3], got {tuple(images.shape)}")
        translated = self.translator.translate(to_model(images))  # [V, 3, H, W] in [0, 1]
        return replace(observation, images=to_uint8(translated).to(images.device))

    def predict(self, observation: Observation, actions: torch.Tensor, robot: RobotRollout) -> Prediction:
        """Images ``[B, T, V, 3, H, W]`` the inner model predicts from the translated observation.

        The prediction names the untranslated observation as its start frame (``start_images``):
        the frame the camera saw.
        """
        if actions.ndim != 3 or actions.shape[-1] != self.action_dim:
            raise ValueError(f"actions must be [B, T, {self.action_dim}], got {tuple(actions.shape)}")
        inner = self.inner.predict(self.translate(observation), actions, robot)
        prediction = Prediction.starting_at(observation, inner.images, inner.robot)
        prediction.members = inner.members  # an inner ensemble's
        return prediction

    def close(self) -> None:
        self.inner.close()


def build_cyclegan_world_model(config: CycleGANWorldConfig, context: BuildContext) -> CycleGANWorldModel:
    """Factory: load the translator and check it against the cameras, then build the inner world
    model through ``context.registry`` (a bad translator fails before any inner model is loaded)."""
    if context.registry is None:
        raise ValueError("the cyclegan world model builds its inner world model through the registry, but the build context has none")
    translator = Translator.from_checkpoint(config.translator, context.device)
    if context.cameras:
        sizes = {(c.width, c.height) for c in context.cameras}
        if sizes != {tuple(translator.image_size)}:
            w, h = translator.image_size
            raise ValueError(
                f"translator {config.translator} works on {w}x{h} images, "
                f"but the cameras are {', '.join(f'{cw}x{ch}' for cw, ch in sorted(sizes))}"
            )
    section = {"action_dim": config.action_dim, **config.world_model}
    inner_config = context.registry.config("world_model", section)
    inner = context.registry.get("world_model", inner_config.kind).factory(inner_config, context)
    if not isinstance(inner, WorldModel):
        raise ValueError(f"the inner world model {inner_config.kind!r} built a {type(inner).__name__}, which is no rac_core.WorldModel")
    if inner.action_dim != config.action_dim:
        inner.close()
        raise ValueError(f"the inner world model takes {inner.action_dim}-D actions, but the cyclegan config says action_dim={config.action_dim}")
    return CycleGANWorldModel(translator, inner)


@hookimpl
def rac_register_world_models(register: Register) -> None:
    """The built-in plugin ``builtins.cyclegan``."""
    register("cyclegan", CycleGANWorldConfig, build_cyclegan_world_model,
             description="CycleGAN baseline: translate the robot's look A -> B, then predict with B's world model")
