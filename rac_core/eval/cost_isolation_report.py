"""What the cost-isolation study writes beside its episodes: how much of the goal and the object
the robot hid (an episode replayed from its recorded actions), the per-instance plot, and the
Markdown / HTML report (:func:`rac_core.eval.cost_isolation.run_cost_isolation` calls these)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rac_core.io import atomic_write_bytes, figure_png

__all__ = ["PAPER", "coverage_summary", "object_moved", "plot_final_distances", "robot_coverage", "save_png", "write_report"]

PAPER = {"ra": 0.95, "pixel": 0.16}  # success rates in the paper's appendix (10 cm push, simulated Fetch)
MOVED = 0.002  # metres: an object displaced less than this was never pushed


def object_moved(result) -> bool:
    """Whether the episode's object left its start by ``MOVED`` (episodes without recorded positions count as moved)."""
    if not result.object_positions:
        return True
    xy = np.asarray(result.object_positions)[:, :2]
    return bool(np.linalg.norm(xy - xy[0], axis=1).max() >= MOVED)


def robot_coverage(env, task, result, robot) -> tuple[float, float, float]:
    """Shares of the goal object's and of the object's pixels the robot hides at the end of an
    episode, and the share of the image the robot covers then (how far it left the view).

    The episode is replayed from its instance with its recorded actions (the simulation is
    deterministic). Goal-object pixels are those where the goal image differs from the world without
    the object; object pixels, those where the world at the end (robot hidden) differs from it; the
    robot's pixels come from the simulator's segmentation. A robot-aware cost cannot see errors under
    the robot, so failures with much of the goal hidden are the occlusion minima of a single view.
    """
    instance = task.instance(result.seed, robot)
    observation = task.reset(env, instance)
    goal_images = task.goals(env, instance)[0].images.numpy()
    for action in result.actions:
        observation = env.step(np.asarray(action, dtype=np.float64))
    if abs(task.distance(observation, instance) - result.final_distance) > 1e-3:
        return float("nan"), float("nan"), float("nan")  # not the recorded episode (written by other code): unknown
    poses = env.object_poses().astype(np.float64)
    away = poses.copy()
    away[0, :3] = (5.0, 5.0, 0.0)  # far off the table: out of every view
    empty = env.render_world(away)
    goal_pixels = np.any(goal_images != empty, axis=-1)
    object_pixels = np.any(env.render_world(poses) != empty, axis=-1)
    robot_pixels = observation.masks
    shares = [float((p & robot_pixels).sum() / p.sum()) if p.any() else 0.0 for p in (goal_pixels, object_pixels)]
    return shares[0], shares[1], float(robot_pixels.mean())


def coverage_summary(coverage: list[tuple[float, float, float]], success: list[bool]) -> dict[str, float | None]:
    goal = np.array([c[0] for c in coverage])
    mask = np.array(success, dtype=bool)

    def mean(values: np.ndarray) -> float | None:
        values = values[np.isfinite(values)]
        return float(values.mean()) if len(values) else None

    return {
        "goal_hidden_mean_successes": mean(goal[mask]),
        "goal_hidden_mean_failures": mean(goal[~mask]),
        "robot_in_view_mean": mean(np.array([c[2] for c in coverage])),
    }


def plot_final_distances(per_cost: dict[str, Any], threshold: float):
    """Final object-to-goal distance of every task instance for each cost, instances sorted by the
    first cost's distance, with the success threshold dashed (the paper's figure)."""
    from matplotlib.figure import Figure

    names = list(per_cost)
    first = np.asarray(per_cost[names[0]]["final_distances"])
    order = np.argsort(first, kind="stable")
    figure = Figure(figsize=(8, 4))
    axes = figure.add_subplot()
    markers = "os^dvx*"
    for i, name in enumerate(names):
        distances = 100 * np.asarray(per_cost[name]["final_distances"])[order]
        rate = per_cost[name]["success_rate"]
        axes.plot(np.arange(len(distances)), distances, markers[i % len(markers)], label=f"{name} cost ({rate:.0%})", alpha=0.8)
    axes.axhline(100 * threshold, linestyle="--", color="k", linewidth=1, label=f"success threshold ({100 * threshold:g} cm)")
    axes.set_xlabel(f"task instance (sorted by the {names[0]} cost's final distance)")
    axes.set_ylabel("final distance to goal (cm)")
    axes.set_ylim(bottom=0)
    axes.legend()
    axes.grid(alpha=0.3)
    figure.tight_layout()
    return figure


def save_png(figure, path: Path) -> None:
    atomic_write_bytes(path, figure_png(figure))


def _lift_text(lift_bound: float) -> str:
    return f" and {100 * lift_bound:g} cm up or down (the arm can rise out of view)" if lift_bound > 0 else " at the push height"


def _percent(value: float | None) -> str:
    return "-" if value is None else f"{value:.0%}"


def _examples(per_cost: dict[str, Any], count: int = 3) -> list[int]:
    """Indices of instances to show: first where the costs disagree, then any."""
    names = list(per_cost)
    success = np.array([per_cost[name]["success"] for name in names])  # [costs, instances]
    disagree = [i for i in range(success.shape[1]) if len(set(success[:, i])) > 1]
    rest = [i for i in range(success.shape[1]) if i not in disagree]
    return (disagree + rest)[:count]


def write_report(summary: dict[str, Any], out: Path, figure=None) -> tuple[Path, Path]:
    """``out/report.md`` and ``out/report.html``: the table, the plot and a few episodes of each cost."""
    import imageio.v3 as iio

    from rac_core.eval.report import Report

    config, per_cost = summary["config"], summary["costs"]
    report = Report("The robot-aware cost in isolation", out)
    planner = ", ".join(f"{k} {v}" for k, v in config["planner"].items() if k != "kind")
    report.paragraph(
        f"Push with the `{config['robot']}` robot and the MuJoCo simulator as the world model (ground-truth "
        f"dynamics), so only the cost differs. {summary['instances']} task instances (seeds {config['seed']}-"
        f"{config['seed'] + summary['instances'] - 1}) shared by every cost; object-only goal images "
        f"{100 * config['goal_distance']:g} cm from the start; {config['steps']} actions of at most "
        f"{100 * config['action_bound']:g} cm along x and y{_lift_text(config.get('lift_bound', 0.0))}; success when the object ends within "
        f"{100 * config['success_threshold']:g} cm of the goal. Planner `{config['planner']['kind']}` ({planner})."
    )
    rows = []
    for name, r in per_cost.items():
        low, high = r["success_ci95"]
        paper = f"{PAPER[name]:.0%}" if name in PAPER else "-"
        rows.append([
            name, f"{r['successes']}/{r['episodes']} ({r['success_rate']:.0%})", f"{low:.0%}-{high:.0%}",
            f"{100 * r['final_distance_mean']:.2f}", f"{100 * r['final_distance_median']:.2f}",
            str(r.get("never_moved", "-")), _percent(r.get("robot_in_view_mean")),
            f"{r['planning_seconds_per_action']:.2f}", paper,
        ])
    report.heading("Results")
    report.table(
        ["cost", "success", "95% CI (Wilson)", "final distance mean (cm)", "median (cm)", "object never moved",
         "robot's share of the image at the end", "s per planning step", "paper"],
        rows,
    )
    report.paragraph(
        "The paper (10 cm push with a simulated Fetch) reports 95% for the robot-aware cost and 16% for the "
        "pixel cost."
    )
    if figure is None:
        figure = plot_final_distances(per_cost, config["success_threshold"])
    report.figure(figure, "final_distances", caption="Final distance to the goal per task instance; dashed: success threshold.")
    report.heading("Occlusion by the robot")
    report.paragraph(
        "Share of the goal object's pixels (in the goal image) that the robot covers at the end of an episode. "
        "A robot-aware cost ignores robot pixels, so an arm parked over the goal and the object hides the remaining "
        "error: a local minimum of single-view robot-aware costs (the paper's remedy is a second view; "
        "`hidden: last_seen` scores hidden pixels by what was last seen there instead)."
    )
    hidden_rows = []
    for name, r in per_cost.items():
        cells = [_percent(r.get(key)) for key in ("goal_hidden_mean_successes", "goal_hidden_mean_failures")]
        failures = [h for h, ok in zip(r.get("goal_hidden", []), r["success"]) if not ok and np.isfinite(h)]
        over = f"{np.mean(np.array(failures) > 0.5):.0%}" if failures else "-"
        hidden_rows.append([name, *cells, over])
    report.table(["cost", "goal hidden, successes (mean)", "goal hidden, failures (mean)", "failures with over half hidden"], hidden_rows)
    if config.get("gifs", True):
        report.heading("Example episodes")
        report.paragraph("Left: the observation with the goal image blended in; right: the goal image.")
        for index in _examples(per_cost):
            for name, r in per_cost.items():
                gif = out / name / f"episode-{r['seeds'][index]:05d}.gif"
                if not gif.is_file():
                    continue
                frames = np.asarray(iio.imread(gif, index=None))[..., :3]
                outcome = "success" if r["success"][index] else "failure"
                report.gif(
                    frames, f"{name}_{r['seeds'][index]}",
                    caption=f"{name} cost, instance {r['seeds'][index]}: {outcome}, "
                    f"{100 * r['final_distances'][index]:.1f} cm",
                    fps=3.0,
                )
    return report.write()
