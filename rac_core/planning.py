"""Pieces every sampling planner needs: its own seeded generator, warm-start shifting, checked costs."""

from __future__ import annotations

from typing import Any

import torch

from rac_core.protocols import Objective
from rac_core.registry import BuildContext

__all__ = ["SeededPlanner", "shift_plan", "evaluate"]


class SeededPlanner:
    """Base of a planner with a config, a device and a generator that :meth:`reset` reseeds.

    Args:
        config: the planner's validated config; must have ``horizon``.
        device: where samples are drawn; the bounds given to ``plan`` must live there too.
        seed: seed of the planner's own generator; :meth:`reset` restores it, so every episode plans
            as a freshly built planner would.
    """

    def __init__(self, config: Any, device: torch.device | str = "cpu", seed: int = 0) -> None:
        self.config = config
        self.horizon: int = config.horizon
        self.device = torch.device(device)
        self.seed = seed
        self._generator = torch.Generator(device=self.device)
        self.reset()

    @classmethod
    def from_config(cls, config: Any, context: BuildContext) -> "SeededPlanner":
        return cls(config, device=context.device, seed=context.seed)

    def reset(self) -> None:
        """Forget the warm start and reseed. Subclasses clear their own state and call this."""
        self._generator.manual_seed(self.seed)
        self._mean: torch.Tensor | None = None  # [T, A] the previous step's plan, for warm starts


def shift_plan(sequences: torch.Tensor) -> torch.Tensor:
    """``[..., T, A]`` one step on: drop the executed first step and repeat the last one."""
    return torch.cat([sequences[..., 1:, :], sequences[..., -1:, :]], dim=-2)


def evaluate(objective: Objective, actions: torch.Tensor) -> torch.Tensor:
    """``objective(actions [B, T, A])`` checked to be ``[B]``; non-finite costs become +inf.

    Raises:
        ValueError: the objective returned another shape, or no finite cost at all.
    """
    costs = objective(actions)
    if not isinstance(costs, torch.Tensor) or tuple(costs.shape) != (actions.shape[0],):
        shape = tuple(costs.shape) if isinstance(costs, torch.Tensor) else type(costs).__name__
        raise ValueError(f"objective must return costs [B] = [{actions.shape[0]}] for actions {tuple(actions.shape)}, got {shape}")
    costs = costs.detach().to(actions.device)
    finite = torch.isfinite(costs)
    if not bool(finite.any()):
        raise ValueError("objective returned no finite cost for any of the sampled action sequences")
    return torch.where(finite, costs, torch.inf)
