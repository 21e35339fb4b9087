"""Does a world model rank the planner's candidates as the true dynamics do? (run by hand)

Diagnostics, not speed. World PSNR scores a model on recorded episodes; what MPC needs is that the
model orders candidate action sequences by cost the way the real world would. This script replays
the episodes of one finished push run (the tabletop is deterministic, so every model is scored on
the same states), and at every step draws the same candidates (uniform in the action bounds,
seeded by instance and step) for each model and for the ``simulator`` world model (MuJoCo itself,
the truth), scoring them all with the controller's cost against the step's goal. Per state:

* ``spearman``: rank correlation between the model's costs and the true costs;
* ``top-k``: share of the true k best candidates among the model's k best (k = the CEM's elites);
* ``regret``: true cost of the model's best candidate above the true best, over the true median's
  distance from the true best (0: it picks the truly best; 1: as good as a median candidate).

With ``--planned`` each controller also runs its planner at every state (the search, not just a
ranking of random candidates: a search can find the candidates its model gets most wrong), and
``plan regret`` is the true cost of the model's plan above that of the simulator's own plan, over
the same distance (0: as good as planning with the truth; 1: as good as a median random candidate).

Every model gets its own controller (its own world memory, filled from the replayed observations).

    python benchmarks/planning_fidelity.py --config configs/push_franka.yaml --reference runs/ra_ra \\
        --model RA=runs/ra/checkpoint.pt --model VF+State=runs/vf_state/checkpoint.pt --episodes 10
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch
from _sections import emit, header, named_paths

from rac_core.build import build, build_task
from rac_core.config import load_config
from rac_core.control.episodes import environment_for
from rac_core.eval.control_runs import read_control_run
from rac_core.training import load_checkpoint

REPLAY_TOLERANCE_M = 1e-6
PARAMETERLESS = ("static",)  # world-model kinds a --model may name instead of a checkpoint


def ranks(values: torch.Tensor) -> torch.Tensor:
    """Ranks 0..n-1 of ``values [n]`` (ties broken by position)."""
    order = values.argsort(stable=True)
    out = torch.empty_like(order)
    out[order] = torch.arange(len(values))
    return out.to(torch.float64)


def fidelity(model: torch.Tensor, truth: torch.Tensor, k: int) -> dict[str, float]:
    """The three figures of one state: costs [n] of the model and of the truth for the same candidates."""
    a, b = ranks(model), ranks(truth)
    a, b = a - a.mean(), b - b.mean()
    spearman = float((a * b).sum() / (a.norm() * b.norm()).clamp_min(1e-12))
    top = len(set(model.argsort()[:k].tolist()) & set(truth.argsort()[:k].tolist())) / k
    best, median = truth.min(), truth.median()
    regret = float((truth[model.argmin()] - best) / (median - best).clamp_min(1e-12))
    return {"spearman": spearman, f"top-{k}": top, "regret": regret}


def controllers(config: Path, models: dict[str, Path]) -> dict[str, object]:
    """One controller per model (the base config with that world model) and ``truth`` (the simulator)."""
    base = load_config(config).model_dump(mode="json")
    action_dim = len(base["action"]["low"])
    out = {}
    for name, checkpoint in models.items():
        if not checkpoint.is_file() and str(checkpoint) in PARAMETERLESS:  # e.g. static: the robot moves, the world does not
            out[name] = build({**base, "world_model": {"kind": str(checkpoint), "action_dim": action_dim}})
            continue
        kind = str(load_checkpoint(checkpoint).kind)
        world = {"kind": kind, "checkpoint": str(checkpoint), "action_dim": action_dim}
        if kind == "ra":
            world["world_memory"] = bool(base["world_model"].get("world_memory", True))  # the config's, if it has an ra model
        out[name] = build({**base, "world_model": world})
    out["truth"] = build({**base, "world_model": {"kind": "simulator", "action_dim": action_dim}})
    return out


def plan_regret(planned: float, truth_planned: float, truth: torch.Tensor) -> float:
    """True cost of a model's plan above the simulator's plan, over the median random candidate's
    distance from the simulator's plan (``truth``: the true costs [n] of the random candidates)."""
    return (planned - truth_planned) / max(float(truth.median()) - truth_planned, 1e-12)


def measure(config: Path, reference: Path, models: dict[str, Path], episodes: int, candidates: int,
            planned: bool = False) -> tuple[dict[str, dict[str, float]], int]:
    """Model -> mean of each figure over every replayed state; and the number of states."""
    built = controllers(config, models)
    truth = built["truth"]
    task = build_task("push")
    env = environment_for(truth, task)
    k = int(getattr(truth.config.planner, "elites", 10))
    horizon = int(getattr(truth.config.planner, "horizon", 5))
    low, high = truth.bounds.low, truth.bounds.high
    scores: dict[str, list[dict[str, float]]] = {name: [] for name in models}
    try:
        run = read_control_run(reference)
        for seed in list(run.episodes)[:episodes]:
            episode = run.episodes[seed]
            instance = task.instance(seed, truth.robot.spec)
            observation = task.reset(env, instance)
            goals = task.goals(env, instance)
            for controller in built.values():
                controller.reset()
            for step, action in enumerate(episode.actions):
                generator = torch.Generator().manual_seed(seed * 1000 + step)
                batch = low + (high - low) * torch.rand(candidates, horizon, len(low), generator=generator)
                goal = goals[task.goal_index(step)]
                now = observation.to_observation()
                true_objective = truth.objective(now, goal)
                true_costs = true_objective(batch).double()
                truth_planned = float(true_objective(truth.plan(now, goal).plan[None])[0]) if planned else 0.0
                for name in models:
                    costs = built[name].objective(now, goal)(batch).double()
                    scores[name].append(fidelity(costs, true_costs, k))
                    if planned:
                        model_plan = built[name].plan(now, goal).plan[None]
                        scores[name][-1]["plan regret"] = plan_regret(float(true_objective(model_plan)[0]), truth_planned, true_costs)
                observation = env.step(np.asarray(action, dtype=np.float64))
                drift = abs(task.distance(observation, instance) - episode.distances[step])
                if drift > REPLAY_TOLERANCE_M:
                    raise SystemExit(f"{reference}: episode {seed} replays {drift * 100:.2f} cm away from its record (another robot or camera?)")
    finally:
        env.close()
        for controller in built.values():
            controller.close()
    states = len(next(iter(scores.values())))
    means = {name: {key: float(np.mean([s[key] for s in rows])) for key in rows[0]} for name, rows in scores.items()}
    return means, states


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, required=True, help="controller YAML: robot, cameras, cost, planner, action bounds")
    parser.add_argument("--reference", type=Path, required=True, help="a finished push run whose episodes are replayed")
    parser.add_argument("--model", action="append", required=True, help="NAME=CHECKPOINT, or NAME=static (the world unchanged, only the robot moves); repeat")
    parser.add_argument("--episodes", type=int, default=10, help="replay this many of the reference run's episodes (the first)")
    parser.add_argument("--candidates", type=int, default=100, help="candidates drawn per state")
    parser.add_argument("--planned", action="store_true", help="also plan with every model and the simulator at each state (plan regret)")
    parser.add_argument("--append", type=Path, help="append the section to this markdown file")
    args = parser.parse_args()
    torch.set_num_threads(1)
    try:
        models = named_paths(args.model, "--model")
    except ValueError as error:
        parser.error(str(error))
    means, states = measure(args.config, args.reference, models, args.episodes, args.candidates, args.planned)
    keys = list(next(iter(means.values())))
    lines = ["| model | " + " | ".join(keys) + " |", "|---|" + "---|" * len(keys)]
    lines += [f"| {name} | " + " | ".join(f"{m[key]:.3f}" for key in keys) + " |" for name, m in means.items()]
    section = header(
        "Planning fidelity: candidates ranked by each world model against the simulator",
        f"config: {args.config}; reference run: {args.reference}; {states} states, {args.candidates} candidates each",
    )
    emit(section + "\n" + "\n".join(lines) + "\n", args.append)


if __name__ == "__main__":
    main()
