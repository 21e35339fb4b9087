"""Example rac plugin: mean absolute pixel error between prediction and goal.

A plugin is a module with ``@rac_core.hookimpl`` functions; the entry point in pyproject.toml
tells rac where to find it.
"""

from __future__ import annotations

from typing import Literal

import torch

import rac_core
from rac_core.images import goal_images_for


class L1CostConfig(rac_core.ComponentConfig):
    """Config of the ``example_l1`` cost.

    Attributes:
        steps: score the last predicted step only, or the sum over all steps.
    """

    kind: str = "example_l1"
    steps: Literal["last", "all"] = "last"


class L1Cost:
    """Mean absolute error over all pixels and views."""

    def __init__(self, steps: Literal["last", "all"]) -> None:
        self.steps = steps

    def __call__(self, prediction: rac_core.Prediction, goal: rac_core.Goal) -> torch.Tensor:
        """Cost [B] of predicted images [B, T, V, 3, H, W] against goal images [V, H, W, 3]."""
        target = goal_images_for(prediction.images, goal.images)  # [V, 3, H, W]
        images = prediction.images if self.steps == "all" else prediction.images[:, -1:]
        return (images - target).abs().mean(dim=(2, 3, 4, 5)).sum(dim=1)


@rac_core.hookimpl
def rac_register_costs(register: rac_core.Register) -> None:
    register(
        "example_l1",
        L1CostConfig,
        lambda config, context: L1Cost(config.steps),
        description="mean absolute pixel error (example plugin)",
    )
