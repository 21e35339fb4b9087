import pytest
import torch
from pydantic import ValidationError
from rac_planner_mppi import MppiConfig, MppiPlanner

from rac_core.protocols import ActionBounds
from rac_core.testing.planners import PlannerContract, RecordingObjective, quadratic

BOUNDS = ActionBounds(torch.tensor([-0.05, -0.05]), torch.tensor([0.05, 0.05]))
TARGET = torch.tensor([0.02, -0.03])


class TestMppi(PlannerContract):
    kind = "mppi"


class TestMppiSmoothedPerDimension(PlannerContract):
    kind = "mppi"
    config = {"sigma": [0.3, 0.2], "smoothing": 3, "iterations": 2}
    dims = (2,)  # one sigma per dimension fixes A


def _lag_one_correlation(actions):
    """Mean correlation of consecutive steps of ``[B, T, A]`` sequences around their mean."""
    centred = actions - actions.mean(0)
    return float((centred[:, 1:] * centred[:, :-1]).mean() / centred.square().mean())


def test_converges_over_a_few_warm_started_steps():
    planner = MppiPlanner(MppiConfig())
    objective = quadratic(TARGET)
    errors = [float((planner.plan(objective, BOUNDS) - TARGET).abs().max()) for _ in range(6)]
    assert errors[0] > 0.01  # one MPPI update is not enough...
    assert errors[-1] < 0.006  # ...but warm starting keeps improving (6% of the bound range)


def test_more_iterations_converge_in_one_step():
    objective = quadratic(TARGET)
    one = MppiPlanner(MppiConfig()).plan(objective, BOUNDS)
    three = MppiPlanner(MppiConfig(iterations=3)).plan(objective, BOUNDS)
    assert (three - TARGET).abs().max() < (one - TARGET).abs().max()


def test_plan_is_the_softmax_weighted_mean_of_the_samples():
    objective = RecordingObjective(quadratic(TARGET))
    plan = MppiPlanner(MppiConfig(temperature=0.5)).plan(objective, BOUNDS)
    costs, actions = objective.costs[0], objective.batches[0]
    weights = torch.softmax(-(costs - costs.min()) / (0.5 * (costs.max() - costs.min())), dim=0)
    torch.testing.assert_close(plan, (weights[:, None, None] * actions).sum(0))


def test_low_temperature_approaches_the_best_sample():
    objective = RecordingObjective(quadratic(TARGET))
    plan = MppiPlanner(MppiConfig(temperature=1e-4)).plan(objective, BOUNDS)
    best = objective.batches[0][objective.costs[0].argmin()]
    torch.testing.assert_close(plan, best)


def test_temperature_is_independent_of_the_cost_scale():
    a = MppiPlanner(MppiConfig()).plan(quadratic(TARGET), BOUNDS)
    b = MppiPlanner(MppiConfig()).plan(lambda actions: 1e4 * quadratic(TARGET)(actions) + 3.0, BOUNDS)
    torch.testing.assert_close(a, b)


def test_smoothing_correlates_the_noise_along_the_horizon_at_the_same_spread():
    samples = {}
    for window in (1, 4):
        objective = RecordingObjective(quadratic(torch.zeros(2)))
        MppiPlanner(MppiConfig(horizon=12, samples=2000, sigma=0.05, smoothing=window)).plan(objective, BOUNDS)
        samples[window] = objective.batches[0]
    assert abs(_lag_one_correlation(samples[1])) < 0.1
    assert _lag_one_correlation(samples[4]) > 0.6
    torch.testing.assert_close(samples[4].std(0), samples[1].std(0), atol=5e-4, rtol=0)


def test_per_dimension_sigma():
    objective = RecordingObjective(quadratic(torch.zeros(2)))
    MppiPlanner(MppiConfig(samples=4000, sigma=[0.02, 0.08])).plan(objective, BOUNDS)
    std = objective.batches[0].std(dim=(0, 1))
    torch.testing.assert_close(std, torch.tensor([0.002, 0.008]), atol=3e-4, rtol=0)
    with pytest.raises(ValueError, match="2 values but the actions have 3 dimensions"):
        MppiPlanner(MppiConfig(sigma=[0.1, 0.1])).plan(
            quadratic(torch.zeros(3)), ActionBounds(-torch.ones(3), torch.ones(3))
        )


def test_warm_start_shifts_the_previous_mean():
    ramp = torch.linspace(-0.04, 0.04, 5).unsqueeze(1).expand(5, 2)  # a plan that differs from its shift
    planner = MppiPlanner(MppiConfig(samples=4000, sigma=0.1, iterations=5))
    first = planner.plan(quadratic(ramp), BOUNDS)
    assert (first[1:] - first[:-1]).abs().min() > 0.005
    objective = RecordingObjective(quadratic(ramp))
    planner.plan(objective, BOUNDS)
    shifted = torch.cat([first[1:], first[-1:]])
    torch.testing.assert_close(objective.batches[0].mean(0), shifted, atol=5e-4, rtol=0)
    planner.reset()
    objective = RecordingObjective(quadratic(ramp))
    planner.plan(objective, BOUNDS)
    torch.testing.assert_close(objective.batches[0].mean(0), torch.zeros(5, 2), atol=5e-4, rtol=0)


def test_non_finite_costs_get_no_weight():
    def objective(actions):
        return torch.where(actions[:, 0, 0] > 0, torch.nan, quadratic(TARGET)(actions))

    plan = MppiPlanner(MppiConfig(temperature=10.0)).plan(objective, BOUNDS)
    assert bool(torch.isfinite(plan).all()) and plan[0, 0] <= 0
    with pytest.raises(ValueError, match="no finite cost"):
        MppiPlanner(MppiConfig()).plan(lambda actions: torch.full((actions.shape[0],), torch.nan), BOUNDS)


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"horizon": 0}, "horizon"),
        ({"samples": 1}, "samples"),
        ({"iterations": 0}, "iterations"),
        ({"temperature": 0.0}, "temperature"),
        ({"temperature": -1.0}, "temperature"),
        ({"sigma": 0.0}, "sigma"),
        ({"sigma": 1.5}, "sigma"),
        ({"sigma": [0.1, -0.1]}, "sigma"),
        ({"sigma": []}, "sigma"),
        ({"smoothing": 0}, "smoothing"),
        ({"samples": 100_001}, "samples"),  # would allocate samples x horizon x images
        ({"horizon": 101}, "horizon"),
        ({"iterations": 1001}, "iterations"),
        ({"temperature": float("inf")}, "temperature"),
        ({"temperature": float("nan")}, "temperature"),
        ({"sigma": [0.1, float("nan")]}, "sigma"),
    ],
)
def test_config_rejects_nonsense(fields, message):
    with pytest.raises(ValidationError, match=message):
        MppiConfig(**fields)
