"""The cross-entropy method over action sequences, with the iCEM options (Pinneri et al., 2020)."""

from __future__ import annotations

import torch

from rac_core.protocols import ActionBounds, Objective
from rac_core.planning import SeededPlanner, evaluate, shift_plan
from rac_planner_cem.config import CemConfig
from rac_planner_cem.noise import coloured_noise

__all__ = ["CemPlanner"]


class CemPlanner(SeededPlanner):
    """Iteratively refits a diagonal Gaussian over ``[T, A]`` sequences to the lowest-cost samples.

    Each iteration draws ``config.population(i)`` sequences ``mean + std * noise`` clipped to the
    bounds, adds the carried-over elites (and with ``keep_best`` the mean and the best so far),
    scores them with the objective in one batch and refits mean and std to the ``elites`` best. The
    returned plan is the final mean, or with ``keep_best`` the best sequence evaluated in this step;
    with ``stay`` the motionless sequence, evaluated in the first iteration, when nothing beat it by
    more than ``stay_margin`` of its cost.

    Args:
        config: validated settings.
        device: where samples are drawn; the bounds given to :meth:`plan` must live there too.
        seed: seed of the planner's own generator; :meth:`reset` restores it.
    """

    config: CemConfig

    def reset(self) -> None:
        """Forget the warm start and reseed, so every episode plans as a freshly built planner would."""
        super().reset()
        self._carry: torch.Tensor | None = None  # [K, T, A] elites carried into the next step

    def plan(self, objective: Objective, bounds: ActionBounds) -> torch.Tensor:
        """Best action sequence ``[T, A]`` within ``bounds`` for ``objective(actions [B, T, A]) -> [B]``."""
        cfg = self.config
        low, high = bounds.low.to(self.device), bounds.high.to(self.device)
        prior = ((low + high) / 2).expand(self.horizon, -1)
        mean = prior.clone()
        carried = None
        if cfg.warm_start and self._mean is not None and self._mean.shape == prior.shape:
            mean = shift_plan(self._mean)
            carried = None if self._carry is None else shift_plan(self._carry)
        std = (cfg.init_std * (high - low)).expand(self.horizon, -1)
        keep = round(cfg.carry_over * cfg.elites)
        best, best_cost, still_cost = None, float("inf"), float("nan")
        still = torch.zeros_like(prior).clamp(low, high).unsqueeze(0) if cfg.stay else None
        for iteration in range(cfg.iterations):
            noise = coloured_noise(
                cfg.population(iteration),
                self.horizon,
                bounds.dim,
                cfg.beta,
                self._generator,
                device=self.device,
                dtype=low.dtype,
            )
            candidates = [torch.clamp(mean + std * noise, low, high)]
            if carried is not None:
                candidates.append(carried)
            if still is not None and iteration == 0:
                still_at = sum(len(c) for c in candidates)
                candidates.append(still)
            if cfg.keep_best:
                # The mean itself is a candidate: on smooth objectives it beats every single sample.
                candidates.append(mean.unsqueeze(0))
                if best is not None:
                    candidates.append(best.unsqueeze(0))
            population = torch.cat(candidates)
            costs = evaluate(objective, population)
            if still is not None and iteration == 0:
                still_cost = float(costs[still_at])
            order = torch.topk(costs, cfg.elites, largest=False).indices
            elites = population[order]
            mean, std = elites.mean(dim=0), elites.std(dim=0, correction=0)
            if costs[order[0]] < best_cost:
                best, best_cost = elites[0].clone(), float(costs[order[0]])
            carried = elites[:keep] if keep else None
        self._mean, self._carry = mean, carried
        if still is not None and best_cost >= still_cost - cfg.stay_margin * abs(still_cost):
            return still[0].clone()  # nothing improves enough on holding still
        return best if cfg.keep_best and best is not None else mean.clone()
