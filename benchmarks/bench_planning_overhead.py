"""Where one planning step's time goes: P_r, world model, cost and planner (run by hand).

A Franka push controller (``configs/push_franka.yaml``: one front camera 64 x 48, CEM, horizon 5)
plans one step from a push instance, and the step's wall time is split into

* **P_r IK**: ``robot.rollout`` minus the masks it renders (workspace clipping, batched IK, the
  end-effector states);
* **P_r masks**: every ``robot.masks`` call (the candidates' future masks, and the current mask the
  controller renders once per step);
* **world model**: ``world_model.predict``, the forward pass;
* **cost**: ``cost(prediction, goal)``;
* **planner + rest**: everything else: the planner's sampling, sorting and refitting, the
  controller's objective plumbing and its final evaluation of the chosen plan.

The split wraps those callables on the built controller with ``time.perf_counter`` accumulators
(the controller looks them up at call time, so the wrappers see every call); ``torch.profiler`` would
attribute the same time to hundreds of ATen operators instead of to the components. The wrappers
cost a few microseconds per call, a handful of calls per CEM iteration. Each row is the median of
``--repeats`` cold planning steps (the planner is reset before each, so every step does the same
work) after one warm-up step; the rows' timed steps alternate.

World models: ``static`` (no work: the share outside it is the whole overhead), ``simulator``
(ground-truth MuJoCo, :mod:`rac_core.world_models.simulator`), the learned ``ra`` model at the
``cpu`` and ``paper`` presets with fresh weights (the forward pass costs the same trained or not),
the ``cpu`` one with ``compile: true`` (its first step compiles, or reads inductor's on-disk cache:
the "first step" column) and, given ``--checkpoint`` (repeatable, ``NAME=PATH``), trained ones.
Budgets: the paper's CEM (300 samples x 10 iterations, top 10), the budget of the cost study and the
paper's zero-shot Franka runs (100 x 3, top 10), the cheaper iCEM budget of the cost study (50 x 3,
top 5, coloured noise beta 2, 30 % elite carry-over, best sequence kept) and MPPI with as many
candidates as the study budget (100 x 3).

    python benchmarks/bench_planning_overhead.py --checkpoint runs/ra/checkpoint.pt
    python benchmarks/bench_planning_overhead.py --models --checkpoint old=a.pt --checkpoint new=b.pt
    python benchmarks/bench_planning_overhead.py --models "ra cpu" "ra paper" --budgets "study (100 x 3)"
    python benchmarks/bench_planning_overhead.py --append benchmarks/RESULTS.md
    python benchmarks/bench_planning_overhead.py --device cuda --models "ra cpu" "ra paper"
    python benchmarks/bench_planning_overhead.py --models static "ra cpu" --mask-scans compiled torch

With ``--device cuda`` the controller (world model, robot masks and IK) runs on the GPU and every
timed call ends with ``torch.cuda.synchronize``, so each part is charged its own kernels.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path
from typing import Any, Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
import yaml  # noqa: E402
from _sections import emit, header, named_paths  # noqa: E402

import rac_core  # noqa: E402
from rac_core.build import build_task  # noqa: E402
from rac_core.control.episodes import environment_for  # noqa: E402
from rac_core.robot.raster import resolve_scan  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "push_franka.yaml"
BUDGETS = {
    "paper (300 x 10)": {"kind": "cem", "samples": 300, "elites": 10, "iterations": 10, "horizon": 5},
    "study (100 x 3)": {"kind": "cem", "samples": 100, "elites": 10, "iterations": 3, "horizon": 5},
    "icem (50 x 3)": {
        "kind": "cem", "samples": 50, "elites": 5, "iterations": 3, "horizon": 5,
        "beta": 2.0, "carry_over": 0.3, "keep_best": True,
    },
    "mppi (100 x 3)": {"kind": "mppi", "samples": 100, "iterations": 3, "horizon": 5},
}
PARTS = ("P_r IK", "P_r masks", "world model", "cost", "planner + rest")


class Stopwatch:
    """Accumulated seconds per component; knows whether a call happens inside ``robot.rollout``."""

    def __init__(self, device: torch.device) -> None:
        self.seconds: dict[str, float] = {}
        self.in_rollout = False
        self.sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)

    def add(self, name: str, seconds: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + seconds

    def wrap(self, name: str | Callable[[], str], fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            label = name() if callable(name) else name
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.sync()
                self.add(label, time.perf_counter() - start)

        return timed


def instrument(controller: rac_core.Controller, watch: Stopwatch) -> None:
    """Route the controller's robot rollout, masks, world model and cost through ``watch``."""
    robot = controller.robot
    masks = type(robot).masks.__get__(robot)
    rollout = type(robot).rollout.__get__(robot)
    # rollout calls self.masks, so the instance attribute sees the candidates' masks too.
    robot.masks = watch.wrap(lambda: "rollout masks" if watch.in_rollout else "current masks", masks)

    def flagged(*args: Any, **kwargs: Any) -> Any:
        watch.in_rollout = True
        try:
            return rollout(*args, **kwargs)
        finally:
            watch.in_rollout = False

    robot.rollout = watch.wrap("rollout", flagged)
    world_model = controller.world_model
    world_model.predict = watch.wrap("world model", type(world_model).predict.__get__(world_model))
    controller.cost = watch.wrap("cost", controller.cost)


class Row:
    """One (world model, budget, mask scan) controller, instrumented, planning from push instance 0."""

    def __init__(self, config: dict[str, Any], mask_scan: str | None = None) -> None:
        self.controller = rac_core.build(config)
        if mask_scan is not None:
            robot = self.controller.robot
            robot.mask_scan = resolve_scan(mask_scan, robot.device)
        task = build_task("push")
        self.env = environment_for(self.controller, task)
        instance = task.instance(0, self.controller.robot.spec)
        self.observation = task.reset(self.env, instance).to_observation()
        self.goal = task.goals(self.env, instance)[0]
        self.watch = Stopwatch(torch.device(config.get("device", "cpu")))
        instrument(self.controller, self.watch)
        self.steps: list[tuple[dict[str, float], float]] = []
        self.evaluations = 0

    def plan(self) -> float:
        """One cold planning step (the planner reset first); records its split, returns its seconds."""
        self.controller.reset()
        self.watch.seconds = {}
        start = time.perf_counter()
        step = self.controller.plan(self.observation, self.goal)
        total = time.perf_counter() - start
        s = self.watch.seconds
        parts = {
            "P_r IK": s.get("rollout", 0.0) - s.get("rollout masks", 0.0),
            "P_r masks": s.get("rollout masks", 0.0) + s.get("current masks", 0.0),
            "world model": s.get("world model", 0.0),
            "cost": s.get("cost", 0.0),
        }
        parts["planner + rest"] = total - sum(parts.values())
        self.evaluations = step.evaluations
        self.steps.append((parts, total))
        return total

    def medians(self) -> tuple[dict[str, float], float]:
        """Median seconds per part and of the whole step over the timed steps."""
        return {p: statistics.median(r[p] for r, _ in self.steps) for p in PARTS}, statistics.median(t for _, t in self.steps)

    def close(self) -> None:
        self.env.close()
        self.controller.close()


# Timing does not depend on the weights, so the learned rows use freshly initialised networks of
# each preset; --checkpoint adds a trained model.
WORLD_MODELS: dict[str, dict[str, Any]] = {
    "static": {"kind": "static"},
    "simulator": {"kind": "simulator"},
    "ra cpu": {"kind": "ra", "preset": "cpu"},
    "ra paper": {"kind": "ra", "preset": "paper"},
    "ra cpu compiled": {"kind": "ra", "preset": "cpu", "compile": True},
}


def world_models(names: list[str], checkpoints: dict[str, Path]) -> dict[str, dict[str, Any]]:
    """The chosen fresh-weight rows, then one row per named trained ``ra`` checkpoint."""
    models = {name: WORLD_MODELS[name] for name in names}
    for name, path in checkpoints.items():
        if not path.is_file():
            raise SystemExit(f"checkpoint not found: {path}")
        models[name] = {"kind": "ra", "checkpoint": str(path)}
    return models


def run(models: dict[str, dict[str, Any]], budgets: list[str], repeats: int, device: str, mask_scans: list[str | None]) -> str:
    """Every row's first step (a warm-up: with ``compile``, the compilation), then the timed steps in
    alternation, row after row, so that a machine getting busier or quieter affects all rows alike."""
    base = {**yaml.safe_load(CONFIG.read_text()), "device": device}
    rows = {
        (wm_name + (f", {scan} mask scan" if scan else ""), budget_name): Row({**base, "world_model": wm, "planner": BUDGETS[budget_name]}, scan)
        for wm_name, wm in models.items()
        for budget_name in budgets
        for scan in mask_scans
    }
    try:
        first = {}
        for key, row in rows.items():
            first[key] = row.plan()
            row.steps.clear()
        for _ in range(repeats):
            for row in rows.values():
                row.plan()
    finally:
        for row in rows.values():
            row.close()
    lines = [
        "| world model | budget | candidates / step | step s | "
        + " | ".join(f"{p} s" for p in PARTS)
        + " | outside the world model | first step s |",
        "|---|---|---|---|" + "---|" * len(PARTS) + "---|---|",
    ]
    for (wm_name, budget_name), row in rows.items():
        parts, total = row.medians()
        outside = 1.0 - parts["world model"] / total
        cells = " | ".join(f"{parts[p]:.3f} ({100 * parts[p] / total:.0f}%)" for p in PARTS)
        lines.append(f"| {wm_name} | {budget_name} | {row.evaluations} | {total:.3f} | {cells} | {100 * outside:.0f}% | {first[wm_name, budget_name]:.1f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", action="append", default=[], metavar="[NAME=]PATH",
                        help="also time a trained ra world model (64 x 48, 2-D actions); repeat for several")
    parser.add_argument("--models", nargs="*", choices=list(WORLD_MODELS), default=list(WORLD_MODELS), help="world models to time")
    parser.add_argument("--budgets", nargs="+", choices=list(BUDGETS), default=list(BUDGETS), help="planner budgets to time")
    parser.add_argument("--repeats", type=int, default=3, help="timed planning steps per row (the median is reported)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is faster when other jobs share the cores)")
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"], help="where the controller runs")
    parser.add_argument("--mask-scans", nargs="+", choices=["compiled", "torch"], default=None,
                        help="a row per mask rasteriser scan (default: the device's own, one row)")
    parser.add_argument("--append", type=Path, help="append the section to this markdown file")
    args = parser.parse_args()
    if args.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch sees no CUDA device")
    if args.device == "cuda" and args.mask_scans and "compiled" in args.mask_scans:
        raise SystemExit("--mask-scans compiled: the compiled scan runs on the CPU only")
    torch.set_num_threads(args.threads)

    load = os.getloadavg()[0]
    try:
        checkpoints = named_paths(args.checkpoint, "--checkpoint", bare_name="ra (trained)")
    except ValueError as error:
        parser.error(str(error))
    table = run(world_models(args.models, checkpoints), args.budgets, args.repeats, args.device, args.mask_scans or [None])
    head = header(
        "Planning step breakdown (P_r, world model, cost, planner)",
        f"load average {load:.1f} before, {os.getloadavg()[0]:.1f} after",
        f"Franka push controller of `configs/push_franka.yaml` on {args.device} (one front camera 64 x 48, horizon 5), one cold "
        f"planning step from push instance 0, median of {args.repeats} after a warm-up, the rows' steps alternated; percentages are shares of the step",
    )
    emit(f"{head}\n{table}\n", args.append)

if __name__ == "__main__":
    main()
