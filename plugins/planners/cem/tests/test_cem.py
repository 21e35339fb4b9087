import pytest
import torch
from pydantic import ValidationError
from rac_planner_cem import CemConfig, CemPlanner, coloured_noise, colouring_filter

from rac_core.protocols import ActionBounds
from rac_core.testing.planners import PlannerContract, RecordingObjective, quadratic

BOUNDS = ActionBounds(torch.tensor([-0.05, -0.05]), torch.tensor([0.05, 0.05]))


class TestCem(PlannerContract):
    kind = "cem"


class TestIcem(PlannerContract):
    kind = "cem"
    config = {
        "samples": 100,
        "iterations": 4,
        "beta": 2.0,
        "carry_over": 0.3,
        "population_decay": 0.7,
        "min_samples": 30,
        "keep_best": True,
    }


def _target(horizon=5, seed=0):
    """A target ``[T, A]`` varying along time, inside the pushing bounds."""
    generator = torch.Generator().manual_seed(seed)
    return 0.08 * (torch.rand(horizon, 2, generator=generator) - 0.5)


def _low_frequency_share(actions):
    """Share of the (mean-removed) power of ``[B, T, A]`` sequences in the lowest quarter of frequencies."""
    power = torch.fft.rfft(actions - actions.mean(1, keepdim=True), dim=1).abs().square()[:, 1:]
    return float(power[:, : max(1, power.shape[1] // 4)].sum() / power.sum())


def test_paper_budget_finds_the_quadratic_optimum():
    target = _target()
    objective = RecordingObjective(quadratic(target))
    plan = CemPlanner(CemConfig()).plan(objective, BOUNDS)
    assert (plan - target).abs().max() < 1e-3  # 1% of the bound range
    assert [len(actions) for actions in objective.batches] == [300] * 10


def test_paper_defaults():
    config = CemConfig()
    assert (config.samples, config.elites, config.iterations, config.horizon) == (300, 10, 10, 5)
    assert (config.beta, config.carry_over, config.population_decay, config.keep_best) == (0.0, 0.0, 1.0, False)


def test_plain_cem_returns_the_final_elite_mean():
    objective = RecordingObjective(quadratic(_target()))
    plan = CemPlanner(CemConfig(iterations=2, samples=50)).plan(objective, BOUNDS)
    costs, batch = objective.costs[-1], objective.batches[-1]
    torch.testing.assert_close(plan, batch[torch.topk(costs, 10, largest=False).indices].mean(0))


def test_coloured_noise_has_unit_variance_and_more_low_frequency_power():
    generator = torch.Generator().manual_seed(0)
    white = coloured_noise(4000, 32, 2, 0.0, generator, device=torch.device("cpu"))
    red = coloured_noise(4000, 32, 2, 2.0, generator, device=torch.device("cpu"))
    assert red.shape == (4000, 32, 2)
    torch.testing.assert_close(red.std(0), torch.ones(32, 2), atol=0.05, rtol=0)
    assert _low_frequency_share(red) > 0.8 > 0.4 > _low_frequency_share(white)


def test_colouring_filter_is_the_fft_filter_of_white_noise():
    white = torch.randn(7, 16, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    gain = torch.fft.rfftfreq(16, dtype=torch.float64).clamp_min(1 / 16).pow(-1.0)  # f^(-beta / 2), beta = 2
    norm = torch.fft.fftfreq(16, dtype=torch.float64).abs().clamp_min(1 / 16).pow(-2.0).mean().sqrt()
    direct = torch.fft.irfft(torch.fft.rfft(white, dim=1) * (gain / norm)[:, None], n=16, dim=1)
    matrix = colouring_filter(16, 2.0, torch.device("cpu"), torch.float64)
    torch.testing.assert_close(torch.einsum("st,nsa->nta", matrix, white), direct)


def test_beta_makes_the_sampled_sequences_smoother():
    shares = {}
    for beta in (0.0, 2.5):
        objective = RecordingObjective(quadratic(torch.zeros(2)))
        CemPlanner(CemConfig(horizon=16, iterations=1, init_std=0.05, beta=beta)).plan(objective, BOUNDS)
        shares[beta] = _low_frequency_share(objective.batches[0])
    assert shares[2.5] > shares[0.0] + 0.3, shares


def test_population_decays_to_its_minimum():
    objective = RecordingObjective(quadratic(_target()))
    CemPlanner(CemConfig(samples=100, iterations=4, population_decay=0.5, min_samples=20)).plan(objective, BOUNDS)
    assert [len(actions) for actions in objective.batches] == [100, 50, 25, 20]


def test_carry_over_puts_elites_into_the_next_population():
    objective = RecordingObjective(quadratic(_target()))
    CemPlanner(CemConfig(samples=50, iterations=2, carry_over=0.5)).plan(objective, BOUNDS)
    first, second = objective.batches
    assert len(second) == 50 + 5
    elites = first[torch.topk(objective.costs[0], 5, largest=False).indices]
    torch.testing.assert_close(second[50:], elites)


def test_carry_over_continues_into_the_next_step_shifted():
    planner = CemPlanner(CemConfig(samples=50, iterations=2, carry_over=0.2))
    objective = RecordingObjective(quadratic(_target()))
    planner.plan(objective, BOUNDS)
    planner.plan(objective, BOUNDS)
    last, nxt = objective.batches[1], objective.batches[2]
    carried = last[torch.topk(objective.costs[1], 2, largest=False).indices]
    torch.testing.assert_close(nxt[50:], torch.cat([carried[:, 1:], carried[:, -1:]], dim=1))


def test_keep_best_never_returns_worse_than_the_best_evaluated():
    # A noisy objective with a small budget: the final mean need not beat the best sample seen.
    generator = torch.Generator().manual_seed(5)
    bumps = torch.randn(5, 2, generator=generator)

    def rugged(actions):
        return quadratic(_target())(actions) + 1e-3 * torch.sin(400 * actions * bumps).sum((1, 2))

    for seed in range(5):
        objective = RecordingObjective(rugged)
        plan = CemPlanner(CemConfig(samples=30, elites=5, iterations=3, keep_best=True), seed=seed).plan(
            objective, BOUNDS
        )
        assert float(rugged(plan.unsqueeze(0))[0]) <= float(torch.cat(objective.costs).min()) + 1e-12
        # the mean joins every population, the best so far every population after the first
        assert [len(actions) for actions in objective.batches] == [31, 32, 32]
        torch.testing.assert_close(objective.batches[0][30], torch.zeros(5, 2))


def test_keep_best_changes_the_result():
    plain = CemPlanner(CemConfig(samples=30, elites=5, iterations=3)).plan(quadratic(_target()), BOUNDS)
    best = CemPlanner(CemConfig(samples=30, elites=5, iterations=3, keep_best=True)).plan(quadratic(_target()), BOUNDS)
    assert not torch.equal(plain, best)


def test_stay_holds_still_when_nothing_beats_the_motionless_plan():
    """At the goal (cost minimal at zero displacement) a small budget's samples all score worse than
    not moving: ``stay`` returns exactly zero, plain CEM a noisy mean."""
    at_goal = quadratic(torch.zeros(5, 2))
    objective = RecordingObjective(at_goal)
    plan = CemPlanner(CemConfig(samples=30, elites=5, iterations=3, stay=True)).plan(objective, BOUNDS)
    assert torch.equal(plan, torch.zeros(5, 2))
    assert [len(actions) for actions in objective.batches] == [31, 30, 30]  # the still plan joins the first only
    torch.testing.assert_close(objective.batches[0][30], torch.zeros(5, 2))
    assert not torch.equal(CemPlanner(CemConfig(samples=30, elites=5, iterations=3)).plan(at_goal, BOUNDS), torch.zeros(5, 2))


def test_stay_margin_holds_still_unless_a_plan_saves_that_share_of_its_cost():
    """Holding still costs 1.0 here and the best reachable plan saves 20 % of it: a 10 % margin moves,
    a 30 % margin holds still; with keep_best the motionless plan is found among the extra candidates too."""
    target = torch.full((5, 2), 0.05)

    def saving_at_most_20_percent(actions):
        # 1.0 at zero displacement (L1 distance 0.5 from the target), 0.8 at the target
        return 1.0 - 0.2 * (1.0 - (actions - target).abs().sum((1, 2)) / 0.5).clamp(min=0.0)

    for keep_best in (False, True):
        moves = CemPlanner(CemConfig(samples=200, elites=10, iterations=3, stay=True, stay_margin=0.1, keep_best=keep_best))
        holds = CemPlanner(CemConfig(samples=200, elites=10, iterations=3, stay=True, stay_margin=0.3, keep_best=keep_best))
        assert not torch.equal(moves.plan(saving_at_most_20_percent, BOUNDS), torch.zeros(5, 2))
        assert torch.equal(holds.plan(saving_at_most_20_percent, BOUNDS), torch.zeros(5, 2))
    with pytest.raises(ValidationError):
        CemConfig(stay=True, stay_margin=1.0)


def test_stay_plans_as_usual_when_moving_is_better():
    objective = RecordingObjective(quadratic(_target()))
    plan = CemPlanner(CemConfig(samples=50, elites=10, iterations=3, stay=True)).plan(objective, BOUNDS)
    costs, batch = objective.costs[-1], objective.batches[-1]
    torch.testing.assert_close(plan, batch[torch.topk(costs, 10, largest=False).indices].mean(0))
    # bounds without zero: the still plan is the nearest sequence within them
    shifted = ActionBounds(torch.tensor([0.01, -0.05]), torch.tensor([0.05, 0.05]))
    recorded = RecordingObjective(quadratic(torch.zeros(5, 2)))
    CemPlanner(CemConfig(samples=30, elites=5, iterations=1, stay=True)).plan(recorded, shifted)
    torch.testing.assert_close(recorded.batches[0][30], torch.tensor([[0.01, 0.0]]).expand(5, 2))


def test_warm_start_shifts_the_previous_plan():
    planner = CemPlanner(CemConfig(samples=4000, elites=100, iterations=3, init_std=0.1))
    first = planner.plan(quadratic(_target()), BOUNDS)
    objective = RecordingObjective(quadratic(_target()))
    planner.plan(objective, BOUNDS)
    expected = torch.cat([first[1:], first[-1:]])
    torch.testing.assert_close(objective.batches[0].mean(0), expected, atol=5e-4, rtol=0)


def test_without_warm_start_or_after_reset_each_step_starts_at_the_centre():
    for warm, reset in ((False, False), (True, True)):
        planner = CemPlanner(CemConfig(samples=4000, elites=100, iterations=3, init_std=0.1, warm_start=warm))
        planner.plan(quadratic(_target()), BOUNDS)
        if reset:
            planner.reset()
        objective = RecordingObjective(quadratic(_target()))
        planner.plan(objective, BOUNDS)
        torch.testing.assert_close(objective.batches[0].mean(0), torch.zeros(5, 2), atol=5e-4, rtol=0)


def test_different_seeds_sample_differently():
    first = CemPlanner(CemConfig(), seed=0).plan(quadratic(_target()), BOUNDS)
    second = CemPlanner(CemConfig(), seed=1).plan(quadratic(_target()), BOUNDS)
    assert not torch.equal(first, second)


def test_objective_returning_the_wrong_shape_is_a_clear_error():
    with pytest.raises(ValueError, match=r"costs \[B\] = \[300\].*\(300, 1\)"):
        CemPlanner(CemConfig()).plan(lambda actions: actions.sum((1, 2)).unsqueeze(1), BOUNDS)


def test_nan_costs_rank_last():
    def objective(actions):
        cost = quadratic(_target())(actions)
        return torch.where(actions[:, 0, 0] > 0, torch.nan, cost)

    plan = CemPlanner(CemConfig()).plan(objective, BOUNDS)
    assert plan[0, 0] <= 0 and bool(torch.isfinite(plan).all())


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"horizon": 0}, "horizon"),
        ({"samples": 5}, r"elites \(10\) must not exceed samples \(5\)"),
        ({"elites": 0}, "elites"),
        ({"iterations": 0}, "iterations"),
        ({"init_std": 0.0}, "init_std"),
        ({"init_std": 1.5}, "init_std"),
        ({"carry_over": 1.2}, "carry_over"),
        ({"carry_over": -0.1}, "carry_over"),
        ({"population_decay": 0.0}, "population_decay"),
        ({"population_decay": 1.5}, "population_decay"),
        ({"beta": -1.0}, "beta"),
        ({"min_samples": 5}, r"min_samples \(5\) must lie between elites \(10\) and samples \(300\)"),
        ({"samples": 100_001}, "samples"),  # would allocate samples x horizon x images
        ({"horizon": 101}, "horizon"),
        ({"iterations": 1001}, "iterations"),
        ({"init_std": float("nan")}, "init_std"),
    ],
)
def test_config_rejects_nonsense(fields, message):
    with pytest.raises(ValidationError, match=message):
        CemConfig(**fields)
