"""MPPI (Williams et al., 2017): a cost-weighted average of perturbed action sequences."""

from __future__ import annotations

import torch

from rac_core.protocols import ActionBounds, Objective
from rac_core.planning import SeededPlanner, evaluate, shift_plan
from rac_planner_mppi.config import MppiConfig

__all__ = ["MppiPlanner"]


class MppiPlanner(SeededPlanner):
    """Each iteration perturbs the mean ``[T, A]`` with Gaussian noise, clips to the bounds, scores
    the ``samples`` sequences in one batch and moves the mean to their softmax(-cost / lambda)
    weighted average. The plan is the final mean; warm starting carries it into the next step.

    Args:
        config: validated settings.
        device: where samples are drawn; the bounds given to :meth:`plan` must live there too.
        seed: seed of the planner's own generator; :meth:`reset` restores it.
    """

    config: MppiConfig

    def plan(self, objective: Objective, bounds: ActionBounds) -> torch.Tensor:
        """Action sequence ``[T, A]`` within ``bounds`` for ``objective(actions [B, T, A]) -> [B]``."""
        cfg = self.config
        low, high = bounds.low.to(self.device), bounds.high.to(self.device)
        prior = ((low + high) / 2).expand(self.horizon, -1)
        mean = prior.clone()
        if cfg.warm_start and self._mean is not None and self._mean.shape == prior.shape:
            mean = shift_plan(self._mean)
        sigma = self._sigma(bounds.dim, low.dtype) * (high - low)
        for _ in range(cfg.iterations):
            candidates = torch.clamp(mean + sigma * self._noise(bounds.dim, low.dtype), low, high)
            costs = evaluate(objective, candidates)
            lowest = costs.min()
            spread = (costs[costs < torch.inf].max() - lowest).clamp_min(torch.finfo(costs.dtype).tiny)
            weights = torch.softmax(-(costs - lowest) / (spread * cfg.temperature), dim=0)
            # In bounds up to rounding (weights summing to 1 + eps): clamp, so held dimensions stay exact.
            mean = torch.clamp(torch.einsum("b,bta->ta", weights.to(candidates.dtype), candidates), low, high)
        self._mean = mean
        return mean.clone()  # callers may edit the plan; the warm start must not change

    def _sigma(self, dim: int, dtype: torch.dtype) -> torch.Tensor:
        sigma = self.config.sigma
        values = [float(sigma)] * dim if isinstance(sigma, (int, float)) else list(sigma)
        if len(values) != dim:
            raise ValueError(f"mppi sigma has {len(values)} values but the actions have {dim} dimensions")
        return torch.tensor(values, device=self.device, dtype=dtype)

    def _noise(self, dim: int, dtype: torch.dtype) -> torch.Tensor:
        """Unit-variance noise ``[samples, T, A]``, moving-averaged over ``smoothing`` steps."""
        window = self.config.smoothing
        white = torch.randn(
            self.config.samples,
            self.horizon + window - 1,
            dim,
            generator=self._generator,
            device=self.device,
            dtype=dtype,
        )
        if window == 1:
            return white
        # A mean of `window` independent unit normals has variance 1 / window; sqrt(window) undoes it.
        return white.unfold(1, window, 1).mean(dim=-1) * window**0.5
