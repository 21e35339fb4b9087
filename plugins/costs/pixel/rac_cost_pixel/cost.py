"""The pixel cost: mean squared error between predicted and goal images over the whole image."""

from __future__ import annotations

from typing import Literal

import torch

from rac_core.images import goal_images_for
from rac_core.protocols import Goal, Prediction
from rac_core.registry import BuildContext, ComponentConfig

__all__ = ["PixelCostConfig", "PixelCost"]

Steps = Literal["last", "all"]


class PixelCostConfig(ComponentConfig):
    """Config of the ``pixel`` cost.

    Attributes:
        steps: ``"last"`` scores the final predicted image only; ``"all"`` sums the per-step costs.
    """

    kind: str = "pixel"
    steps: Steps = "last"


class PixelCost:
    """Visual Foresight cost: ``mean((predicted - goal)^2)`` over views, channels and pixels.

    Every pixel counts, the robot's included, which is why a robot in the prediction but absent
    from the goal dominates this cost; the ``ra`` cost exists to avoid that.
    """

    def __init__(self, steps: Steps = "last") -> None:
        self.steps = steps

    @classmethod
    def from_config(cls, config: PixelCostConfig, context: BuildContext) -> "PixelCost":
        return cls(steps=config.steps)

    def __call__(self, prediction: Prediction, goal: Goal) -> torch.Tensor:
        """Cost ``[B]`` of ``prediction.images [B, T, V, 3, H, W]`` against ``goal.images [V, H, W, 3]``."""
        images = prediction.images
        target = goal_images_for(images, goal.images)  # [V, 3, H, W]
        if self.steps == "last":
            images = images[:, -1:]
        per_step = (images - target).square().mean(dim=(2, 3, 4, 5))  # [B, S]
        return per_step.sum(dim=1)

