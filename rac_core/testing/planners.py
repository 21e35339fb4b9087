"""What every planner kind must satisfy, checked on quadratic objectives over box bounds."""

from __future__ import annotations

from typing import Any, Callable, ClassVar

import pytest
import torch

from rac_core.build import build_component
from rac_core.protocols import ActionBounds, Objective
from rac_core.registry import BuildContext, ComponentConfig, Registry
from rac_core.testing.contract import ComponentContract

__all__ = ["PlannerContract", "quadratic", "RecordingObjective"]


def quadratic(target: torch.Tensor) -> Objective:
    """``objective(actions [B, T, A]) = sum((actions - target)^2)`` for ``target [T, A]`` (or ``[A]``)."""

    def objective(actions: torch.Tensor) -> torch.Tensor:
        return (actions - target).square().sum(dim=(1, 2))

    return objective


class RecordingObjective:
    """Wraps an objective and keeps every batch of actions ``[B, T, A]`` it was asked to score, and the costs."""

    def __init__(self, objective: Objective) -> None:
        self.objective = objective
        self.batches: list[torch.Tensor] = []
        self.costs: list[torch.Tensor] = []

    def __call__(self, actions: torch.Tensor) -> torch.Tensor:
        costs = self.objective(actions)
        self.batches.append(actions.detach().clone())
        self.costs.append(costs.detach().clone())
        return costs


class PlannerContract(ComponentContract):
    """Contract of a :class:`rac_core.Planner` kind.

    Class attributes a subclass may override:
        low, high: the action bounds of the checks (pushing bounds by default).
        dims: action dimensions A the shape and bounds check runs with.
        plan_calls: warm-started planning steps allowed on the quadratic before its cost is checked.
        quadratic_ratio: the plan's cost must fall below this fraction of a uniformly random
            sequence's expected cost.
    """

    component = "planner"
    low: ClassVar[tuple[float, ...]] = (-0.05, -0.05)
    high: ClassVar[tuple[float, ...]] = (0.05, 0.05)
    dims: ClassVar[tuple[int, ...]] = (1, 2, 5)
    plan_calls: ClassVar[int] = 3
    quadratic_ratio: ClassVar[float] = 0.1

    @pytest.fixture
    def bounds(self) -> ActionBounds:
        return ActionBounds(torch.tensor(self.low), torch.tensor(self.high))

    @pytest.fixture
    def make(self, component_config: ComponentConfig, context: BuildContext, registry: Registry) -> Callable[..., Any]:
        """``make(seed=0, **fields)``: a freshly built planner, optionally with config fields changed."""

        def make(seed: int = 0, **fields: Any) -> Any:
            current = {"kind": component_config.kind, **component_config.model_dump(exclude_unset=True)}
            config = component_config.model_validate({**current, **fields})
            ctx = BuildContext(device=context.device, seed=seed, cameras=context.cameras)
            return build_component("planner", config, ctx, registry)

        return make

    @staticmethod
    def _inside_target(bounds: ActionBounds, horizon: int, seed: int = 7) -> torch.Tensor:
        """A target ``[T, A]`` well inside the bounds, constant along time (warm starts stay consistent)."""
        generator = torch.Generator().manual_seed(seed)
        fraction = 0.15 + 0.7 * torch.rand(bounds.dim, generator=generator)
        return (bounds.low + fraction * (bounds.high - bounds.low)).expand(horizon, -1)

    def test_horizon_is_a_positive_int(self, built: Any) -> None:
        assert isinstance(built.horizon, int) and built.horizon >= 1

    def test_plan_is_horizon_by_dim_within_bounds(self, make: Callable[..., Any]) -> None:
        for dim in self.dims:
            # The target lies outside the bounds: the plan must stay inside all the same.
            bounds = ActionBounds(-0.1 * torch.arange(1, dim + 1, dtype=torch.float32), torch.full((dim,), 0.2))
            planner = make()
            objective = RecordingObjective(quadratic(torch.full((dim,), 1.0)))
            plan = planner.plan(objective, bounds)
            expected = (planner.horizon, dim)
            assert tuple(plan.shape) == expected, f"expected [T, A] = {list(expected)}, got {tuple(plan.shape)}"
            assert plan.dtype == bounds.low.dtype and plan.device == bounds.low.device
            assert bool(torch.isfinite(plan).all())
            assert bool(((plan >= bounds.low) & (plan <= bounds.high)).all()), f"plan {plan.tolist()} leaves the bounds"
            assert objective.batches, "the planner never called the objective"
            for actions in objective.batches:
                assert actions.ndim == 3 and actions.shape[1:] == expected, tuple(actions.shape)
                inside = (actions >= bounds.low) & (actions <= bounds.high)
                assert bool(inside.all()), "the objective was given actions outside the bounds"

    def test_a_dimension_with_equal_bounds_is_held(self, make: Callable[..., Any]) -> None:
        # 5-D pushes that may change height hold yaw at 0 and the gripper closed (docs/config.md).
        if 5 not in self.dims:
            pytest.skip(f"{self.kind!r} is configured here for {', '.join(map(str, self.dims))}-D actions only")
        bounds = ActionBounds(torch.tensor([-0.03, -0.03, -0.03, 0.0, 1.0]), torch.tensor([0.03, 0.03, 0.03, 0.0, 1.0]))
        planner = make()
        objective = RecordingObjective(quadratic(torch.tensor([0.01, -0.02, 0.02, 0.3, 0.0])))
        for _ in range(2):  # the warm-started second step too
            plan = planner.plan(objective, bounds)
            assert bool(torch.isfinite(plan).all())
            assert bool((plan[:, 3:] == bounds.low[3:]).all()), f"held dimensions moved: {plan[:, 3:].tolist()}"
        assert all(bool((actions[..., 3:] == bounds.low[3:]).all()) for actions in objective.batches)

    def test_deterministic_for_a_seed(self, make: Callable[..., Any], bounds: ActionBounds) -> None:
        first, second = make(seed=3), make(seed=3)
        objective = quadratic(self._inside_target(bounds, first.horizon))
        for _ in range(2):  # the warm-started second step too
            torch.testing.assert_close(first.plan(objective, bounds), second.plan(objective, bounds), rtol=0, atol=0)

    def test_reduces_a_quadratic_well_below_random(self, make: Callable[..., Any], bounds: ActionBounds) -> None:
        planner = make()
        target = self._inside_target(bounds, planner.horizon)
        objective = quadratic(target)
        for _ in range(self.plan_calls):
            plan = planner.plan(objective, bounds)
        generator = torch.Generator().manual_seed(0)
        uniform = torch.rand(2000, planner.horizon, bounds.dim, generator=generator)
        random_cost = float(objective(bounds.low + uniform * (bounds.high - bounds.low)).mean())
        cost = float(objective(plan.unsqueeze(0))[0])
        assert cost < self.quadratic_ratio * random_cost, (
            f"plan cost {cost:.3g} is not below {self.quadratic_ratio} x the random cost {random_cost:.3g}"
        )

    def test_reset_plans_like_a_fresh_planner(self, make: Callable[..., Any], bounds: ActionBounds) -> None:
        planner = make()
        objective = quadratic(self._inside_target(bounds, planner.horizon))
        first = planner.plan(objective, bounds)
        planner.plan(quadratic(self._inside_target(bounds, planner.horizon, seed=8)), bounds)
        planner.reset()
        torch.testing.assert_close(planner.plan(objective, bounds), first, rtol=0, atol=0)

    def test_respects_a_configured_horizon(
        self, make: Callable[..., Any], registration: Any, bounds: ActionBounds
    ) -> None:
        if "horizon" not in registration.config_model.model_fields:
            pytest.skip(f"{self.kind!r} has no horizon field")
        planner = make(horizon=3)
        assert planner.horizon == 3
        objective = RecordingObjective(quadratic(self._inside_target(bounds, 3)))
        assert tuple(planner.plan(objective, bounds).shape) == (3, bounds.dim)
        assert all(actions.shape[1] == 3 for actions in objective.batches)
