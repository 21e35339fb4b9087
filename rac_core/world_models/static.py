"""The static world model: predicts that nothing but the robot moves.

A baseline with no parameters: every predicted frame is the current observation. With a
robot-aware cost that ignores robot pixels, planning against it optimises only the robot term,
which makes it the cheapest way to exercise a whole controller without a trained model.
"""

from __future__ import annotations

import torch
from pydantic import Field

from rac_core.hookspecs import hookimpl
from rac_core.images import to_model
from rac_core.protocols import Observation, Prediction, RobotRollout
from rac_core.registry import BuildContext, ComponentConfig, Register

__all__ = ["StaticWorldConfig", "StaticWorldModel"]


class StaticWorldConfig(ComponentConfig):
    """Config of the ``static`` world model.

    Attributes:
        action_dim: action size A it accepts (2 for pushing, 5 for the full action space).
    """

    kind: str = "static"
    action_dim: int = Field(2, ge=1)


class StaticWorldModel:
    """Repeats the current images for every candidate and step."""

    def __init__(self, action_dim: int, image_size: tuple[int, int]) -> None:
        self.action_dim = action_dim
        self.image_size = image_size

    @classmethod
    def from_config(cls, config: StaticWorldConfig, context: BuildContext) -> "StaticWorldModel":
        if not context.cameras:
            raise ValueError("the static world model needs at least one camera to know its image size")
        camera = context.cameras[0]
        return cls(config.action_dim, (camera.width, camera.height))

    def predict(self, observation: Observation, actions: torch.Tensor, robot: RobotRollout) -> Prediction:
        """Images ``[B, T, V, 3, H, W]``: the observation's images, unchanged."""
        if actions.ndim != 3 or actions.shape[-1] != self.action_dim:
            raise ValueError(f"actions must be [B, T, {self.action_dim}], got {tuple(actions.shape)}")
        B, T = actions.shape[:2]
        frame = to_model(observation.images).to(actions.device)  # [V, 3, H, W]
        return Prediction.starting_at(observation, frame.expand(B, T, *frame.shape), robot)

    def close(self) -> None:
        """Nothing to release."""


@hookimpl
def rac_register_world_models(register: Register) -> None:
    """The built-in plugin ``builtins.static``."""
    register("static", StaticWorldConfig, StaticWorldModel.from_config, description="nothing but the robot moves (baseline, no training)")
