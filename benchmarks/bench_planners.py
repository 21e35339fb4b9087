"""Planning step time of the ``cem`` and ``mppi`` planners on synthetic objectives (run by hand).

Compares the paper's CEM budget (300 samples x 10 iterations, horizon 5) with smaller budgets, and
splits each planning step into time spent inside the objective and planner overhead (sampling,
clipping, sorting, refitting). Two synthetic objectives stand in for world model + cost:

* ``quadratic``: squared distance of the sequence to a target, nearly free, so the step time is
  almost all planner overhead;
* ``blob``: the actions move a Gaussian blob over a 64 x 48 image (a perfect world model of a
  pushed object) scored by the pixel error to the goal image at every step, so a candidate costs
  a few image operations, a lower bound for a learned world model.

Quality is the plan's cost relative to the mean cost of uniformly random sequences (median over
seeds): on the quadratic after one cold planning step (a straight-line target sequence) and after
five warm-started steps (a constant target); on the blob after one cold step (a random goal).

    python benchmarks/bench_planners.py                   # print the table
    python benchmarks/bench_planners.py --append benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any, Callable

import torch

from _sections import emit, header
from rac_core.protocols import ActionBounds, Objective
from rac_planner_cem import CemConfig, CemPlanner
from rac_planner_mppi import MppiConfig, MppiPlanner

BOUNDS = ActionBounds(torch.tensor([-0.05, -0.05]), torch.tensor([0.05, 0.05]))
HORIZON = 5

PLANNERS: dict[str, Callable[[int], Any]] = {
    "cem paper (300 x 10)": lambda seed: CemPlanner(CemConfig(), seed=seed),
    "cem 100 x 3": lambda seed: CemPlanner(CemConfig(samples=100, iterations=3), seed=seed),
    "icem 100 x 3 (beta 2, carry 0.3, keep-best)": lambda seed: CemPlanner(
        CemConfig(samples=100, iterations=3, beta=2.0, carry_over=0.3, keep_best=True), seed=seed
    ),
    "icem 100 x 4 (beta 2, carry 0.3, keep-best)": lambda seed: CemPlanner(
        CemConfig(samples=100, iterations=4, beta=2.0, carry_over=0.3, keep_best=True), seed=seed
    ),
    "icem 100 x 4 as above, decay 0.7 to 30": lambda seed: CemPlanner(
        CemConfig(
            samples=100, iterations=4, beta=2.0, carry_over=0.3, keep_best=True, population_decay=0.7, min_samples=30
        ),
        seed=seed,
    ),
    "mppi (300 x 1)": lambda seed: MppiPlanner(MppiConfig(), seed=seed),
}


def quadratic(target: torch.Tensor) -> Objective:
    """``sum((actions [B, T, A] - target [T, A])^2)`` per candidate."""
    return lambda actions: (actions - target).square().sum(dim=(1, 2))


def blob(goal_shift: torch.Tensor, width: int = 64, height: int = 48) -> Objective:
    """Pixel error of a pushed blob: the blob moves by the cumulative action, 5 mm per pixel."""
    xs, ys = torch.arange(width, dtype=torch.float32), torch.arange(height, dtype=torch.float32)
    centre = torch.tensor([width / 2, height / 2])

    def render(offset: torch.Tensor) -> torch.Tensor:  # [..., 2] metres -> [..., 3, H, W]
        position = centre + offset / 5e-3
        # A Gaussian is separable: two 1-D profiles and an outer product instead of H x W exponentials.
        column = torch.exp(-(xs - position[..., 0, None]).square() / 30.0)  # [..., W]
        row = torch.exp(-(ys - position[..., 1, None]).square() / 30.0)  # [..., H]
        image = row.unsqueeze(-1) * column.unsqueeze(-2)
        return torch.stack([image, 0.5 * image, 1.0 - image], dim=-3)

    goal = render(goal_shift)

    def score(actions: torch.Tensor) -> torch.Tensor:
        frames = render(actions.cumsum(dim=1))  # [B, T, 3, H, W]
        return (frames - goal).square().mean(dim=(2, 3, 4)).sum(dim=1)

    def objective(actions: torch.Tensor) -> torch.Tensor:
        # Chunks keep the image temporaries small enough for the allocator to reuse; whole-batch
        # temporaries (tens of MB) are mapped and unmapped on every call, and page faults dominate.
        return torch.cat([score(chunk) for chunk in actions.split(32)])

    return objective


class Timed:
    """Objective wrapper that accumulates the seconds spent inside it and the candidates scored."""

    def __init__(self, objective: Objective) -> None:
        self.objective = objective
        self.seconds = 0.0
        self.evaluations = 0

    def __call__(self, actions: torch.Tensor) -> torch.Tensor:
        start = time.perf_counter()
        costs = self.objective(actions)
        self.seconds += time.perf_counter() - start
        self.evaluations += int(actions.shape[0])
        return costs


def step_times(make: Callable[[int], Any], objective: Objective, steps: int) -> tuple[float, float, int]:
    """Fastest of ``steps`` warm-started steps (s), its share inside the objective, evaluations per step.

    The fastest step is the one least disturbed by other work on the machine.
    """
    planner = make(0)
    planner.plan(objective, BOUNDS)  # warm-up: allocator, first-call dispatch
    runs = []
    for _ in range(steps):
        timed = Timed(objective)
        start = time.perf_counter()
        planner.plan(timed, BOUNDS)
        total = time.perf_counter() - start
        runs.append((total, timed.seconds / total, timed.evaluations))
    return min(runs)


def _relative(objective: Objective, plan: torch.Tensor, random: torch.Tensor) -> float:
    return float(objective(plan.unsqueeze(0))[0]) / float(objective(random).mean())


def quality(make: Callable[[int], Any], seeds: int) -> tuple[float, float, float]:
    """Median over seeds of plan cost / mean random cost: quadratic cold and warm, blob cold.

    Quadratic cold: one step towards a straight-line target sequence (a smooth motion, as in pushing).
    Quadratic warm: five warm-started steps towards a constant target. Blob: one step, random goal.
    """
    span = BOUNDS.high - BOUNDS.low
    cold, warm, pushed = [], [], []
    for seed in range(seeds):
        generator = torch.Generator().manual_seed(100 + seed)
        start, end = (BOUNDS.low + (0.1 + 0.8 * torch.rand(2, generator=generator)) * span for _ in range(2))
        line = start + torch.linspace(0, 1, HORIZON).unsqueeze(1) * (end - start)  # [T, 2]
        random = BOUNDS.low + torch.rand(1000, HORIZON, 2, generator=generator) * span
        objective = quadratic(line)
        cold.append(_relative(objective, make(seed).plan(objective, BOUNDS), random))
        objective, planner = quadratic(start.expand(HORIZON, 2)), make(seed)
        for _ in range(5):
            plan = planner.plan(objective, BOUNDS)
        warm.append(_relative(objective, plan, random))
        objective = blob(0.5 * HORIZON * end)  # reachable in 2-3 steps, within 20 px of the centre
        pushed.append(_relative(objective, make(seed).plan(objective, BOUNDS), random))
    return statistics.median(cold), statistics.median(warm), statistics.median(pushed)


def run(steps: int, seeds: int) -> str:
    rows = []
    for name, make in PLANNERS.items():
        generator = torch.Generator().manual_seed(0)
        target = 0.08 * (torch.rand(HORIZON, 2, generator=generator) - 0.5)
        q_time, q_share, evaluations = step_times(make, quadratic(target), steps)
        b_time, b_share, _ = step_times(make, blob(torch.tensor([0.03, -0.02])), steps)
        cold, warm, pushed = quality(make, seeds)
        rows.append(
            f"| {name} | {evaluations} | {1e3 * q_time:.2f} | {100 * q_share:.0f}% | {1e3 * b_time:.0f} | "
            f"{100 * b_share:.0f}% | {cold:.1e} | {warm:.1e} | {pushed:.1e} |"
        )
    header = (
        "| planner | evaluations / step | quadratic: ms / step | in objective | blob: ms / step | in objective | "
        "quality: quadratic, 1 cold step | quadratic, 5 warm steps | blob, 1 cold step |\n"
        "|---|---|---|---|---|---|---|---|---|"
    )
    return header + "\n" + "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps", type=int, default=10, help="timed planning steps per planner and objective (the fastest is reported)"
    )
    parser.add_argument("--seeds", type=int, default=10, help="seeds of the quality columns (median)")
    parser.add_argument("--append", type=Path, help="append the section to this markdown file")
    args = parser.parse_args()
    torch.set_num_threads(2)

    table = run(args.steps, args.seeds)
    head = header(
        "Planner step time (synthetic objective)",
        f"fastest of {args.steps} warm-started steps, horizon {HORIZON}, 2-D actions in [-0.05, 0.05]; "
        "quality is the plan's cost / the mean cost of uniformly random sequences (lower is better), "
        f"median of {args.seeds} seeds",
    )
    emit(f"{head}\n{table}\n", args.append)

if __name__ == "__main__":
    main()
