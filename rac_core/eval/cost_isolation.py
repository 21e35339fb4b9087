"""The robot-aware cost in isolation: costs compared under ground-truth dynamics.

The paper's appendix "Evaluating the robot-aware cost in isolation" plans pushes with the simulator
itself as the world model, so that only the cost differs between controllers: object-only goal
images, five actions per episode, success when the object ends within 1 cm of its goal, the same
task instances for every cost. With a perfect world model the robot-aware cost reached 95 % and the
pixel cost 16 %: the robot in the predicted images, absent from the goal image, dominates the pixel
error, so planners learn to move the arm out of view instead of pushing.

Here the push is scaled to the shared workspace (:class:`rac_core.sim.tasks.PushTaskConfig`: a
6 cm goal distance instead of 10 cm, actions bounded to +-3 cm per step). The gripper may also move
up and down (``lift_bound``), so that, as in the paper, the arm can leave the camera's view: at a
fixed height it cannot, and the pixel cost then does as well as the robot-aware one. One controller
per cost is built through :func:`rac_core.build` with ``world_model: {kind: simulator}``; all run the
episodes of :func:`rac_core.control.episodes.run_episodes` on instances ``seed, seed + 1, ...``::

    config = CostIsolationConfig(episodes=50)
    results = run_cost_isolation(config, Path("runs/cost_isolation"))

``out/<cost>/`` holds each cost's episode JSON, GIFs and ``summary.json``; ``out/results.json``
the comparison, ``out/final_distances.png`` the per-instance plot and ``out/report.md`` /
``out/report.html`` the report. A run resumes: finished episodes are read back, not planned again.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from rac_core.config import CameraConfig, CameraList, ConfigError, load_config
from rac_core.io import atomic_write_bytes, atomic_write_text, figure_png
from rac_core.validation import Device, PositiveFinite, Seed, load_model_file, quote

__all__ = ["CostIsolationConfig", "check_controllers", "controller_config", "load_study_config", "run_cost_isolation", "write_report"]

PAPER = {"ra": 0.95, "pixel": 0.16}  # success rates in the paper's appendix (10 cm push, simulated Fetch)
MAX_DISTANCE = 0.5  # metres: the table's half-width; a goal, threshold or step beyond it leaves the table
MAX_EPISODES = 10_000
MAX_STEPS = 100
MAX_THREADS = 256


def _default_planner() -> dict[str, Any]:
    # iCEM at about half the candidates of CEM 100 x 3 (159 vs 300 per step) succeeds more often with
    # every cost here (docs/experiments.md).
    return {"kind": "cem", "samples": 50, "elites": 5, "iterations": 3, "horizon": 5, "beta": 2.0, "carry_over": 0.3, "keep_best": True}


def _default_costs() -> dict[str, dict[str, Any]]:
    return {
        "ra": {"kind": "ra", "ee_weight": 0.0},
        "ra_last_seen": {"kind": "ra", "ee_weight": 0.0, "hidden": "last_seen"},
        "pixel": {"kind": "pixel"},
    }


def _default_cameras() -> list[CameraConfig]:
    # The front camera zoomed onto the workspace: ~0.6 cm per pixel at the table (1.2 cm at fovy 55),
    # so a 1 cm miss shows in the images.
    return [CameraConfig(name="front", eye=(0.32, 0.22, 0.38), target=(-0.04, 0.0, 0.03), fovy_deg=30.0)]


class CostIsolationConfig(BaseModel):
    """Settings of the cost study.

    Distances are finite and at most 0.5 m (the table's half-width), and the success threshold is
    below the goal distance: at or above it, an object that never moved would count as a success.

    Attributes:
        robot: robot kind (see ``rac plugins``).
        episodes: task instances, shared by every cost (the paper: at least 50), at most 10 000.
        seed: seed of the first instance (instance i is sampled from ``seed + i``); also the
            controllers' planning seed. 0 to 2**32 - 1.
        steps: actions per episode, at most 100.
        success_threshold: success when the object ends this close to its goal, metres; below
            ``goal_distance``.
        goal_distance: how far the goal lies from the object's start, metres.
        action_bound: each action's dx and dy lie in [-action_bound, action_bound] metres.
        lift_bound: each action's height change dz lies in [-lift_bound, lift_bound] metres, so the
            arm can rise out of view; the actions are then (dx, dy, dz, dyaw, gripper) with yaw and
            gripper held (0, closed). 0: (dx, dy) at the push height.
        planner: the planner section of every controller (any installed planner kind).
        costs: name -> cost section; each name gets its own folder ``out/<name>/``.
        cameras: the views (the controllers' and the environment's), names unique.
        threads: simulator threads of the ground-truth world model (0: one per CPU), at most 256.
        device: torch device of the controllers.
        gifs: write a GIF per episode (the report shows a few).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    robot: str = "franka"
    episodes: int = Field(50, ge=1, le=MAX_EPISODES)
    seed: Seed = 0
    steps: int = Field(5, ge=1, le=MAX_STEPS)
    success_threshold: PositiveFinite = Field(0.01, le=MAX_DISTANCE)
    goal_distance: PositiveFinite = Field(0.06, le=MAX_DISTANCE)
    action_bound: PositiveFinite = Field(0.03, le=MAX_DISTANCE)
    lift_bound: float = Field(0.03, ge=0, le=MAX_DISTANCE, allow_inf_nan=False)
    planner: dict[str, Any] = Field(default_factory=_default_planner)
    costs: dict[str, dict[str, Any]] = Field(default_factory=_default_costs, min_length=1)
    cameras: CameraList = Field(default_factory=_default_cameras)
    threads: int = Field(0, ge=0, le=MAX_THREADS)
    device: Device = "cpu"
    gifs: bool = True

    @field_validator("costs")
    @classmethod
    def _check_costs(cls, costs: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        for name, section in costs.items():
            if not name or not name.replace("_", "").replace("-", "").isalnum():
                raise ValueError(f"cost name {quote(name)} must be a non-empty identifier (it names a folder)")
            if not isinstance(section, dict) or "kind" not in section:
                raise ValueError(f"cost {quote(name)} must be a section with a kind, e.g. {{kind: ra}}, got {quote(section)}")
        return costs

    @model_validator(mode="after")
    def _check_sections(self) -> "CostIsolationConfig":
        if "kind" not in self.planner:
            raise ValueError(f"planner must name its kind, e.g. {{kind: cem}}, got {quote(self.planner)}")
        if self.success_threshold >= self.goal_distance:
            raise ValueError(
                f"success_threshold ({self.success_threshold:g} m) must be below goal_distance ({self.goal_distance:g} m): "
                "otherwise an object that never moved counts as a success"
            )
        return self

    def push(self):
        """The push task geometry of the study."""
        from rac_core.sim.tasks import PushTaskConfig

        return PushTaskConfig(steps=self.steps, success_threshold=self.success_threshold, goal_distance=self.goal_distance)


def load_study_config(path: Path, **overrides: Any) -> CostIsolationConfig:
    """Read a study config from YAML (missing fields take their defaults), with ``overrides`` on top
    (None values ignored), and validate the controller of every cost.

    An empty file is refused: it is more likely a mistake than a request for the whole default
    study, which ``{}`` asks for.

    Raises:
        FileNotFoundError: no such file.
        ConfigError: the file is empty, unreadable or not a mapping, or a study field or a
            controller section is invalid; the message names the file and each field.
    """
    config = load_model_file(CostIsolationConfig, path, "study config", overrides, allow_empty=False)
    check_controllers(config, str(path))
    return config


def check_controllers(config: CostIsolationConfig, source: str = "<cost-isolation study>") -> dict[str, dict[str, Any]]:
    """The controller config of every cost (:func:`controller_config`), each validated.

    Raises:
        ConfigError: every problem of every controller, named by the study's fields (e.g.
            ``costs.ra.ee_weight``, ``planner.samples``) and ``source``.
    """
    sections, problems = {}, []
    for name in config.costs:
        sections[name] = controller_config(config, name)
        try:
            load_config(sections[name])
        except ConfigError as exc:
            problems += [(_study_field(path, name), message) for path, message in exc.problems]
    if problems:
        raise ConfigError(list(dict.fromkeys(problems)), source)  # shared sections fail once, not per cost
    return sections


def _study_field(path: str, cost: str) -> str:
    """The study field behind the controller field ``path`` of cost ``cost``'s controller."""
    head, _, rest = path.partition(".")
    if head == "cost":
        return f"costs.{cost}" + (f".{rest}" if rest else "")
    if head == "robot":
        return "robot"
    if path == "world_model.threads":
        return "threads"
    return path  # planner.*, cameras.*, device and seed are the study's own


def controller_config(config: CostIsolationConfig, cost: str) -> dict[str, Any]:
    """The controller config of ``cost``: the study's robot, planner and cameras, ground-truth dynamics."""
    bound, lift = config.action_bound, config.lift_bound
    low, high = [-bound, -bound], [bound, bound]
    if lift > 0:
        low, high = low + [-lift, 0.0, 1.0], high + [lift, 0.0, 1.0]  # yaw held at 0, gripper closed
    return {
        "robot": {"kind": config.robot},
        "world_model": {"kind": "simulator", "action_dim": len(low), "task": "push", "threads": config.threads},
        "cost": dict(config.costs[cost]),
        "planner": dict(config.planner),
        "cameras": [camera.model_dump(mode="json") for camera in config.cameras],
        "action": {"low": low, "high": high},
        "device": config.device,
        "seed": config.seed,
    }


def _check_resumable(config: CostIsolationConfig, out: Path) -> None:
    """Refuse to mix episodes of different settings in one folder.

    The episode count may change, and costs may be added (each has its own folder); a cost whose
    settings changed under the same name, or any shared setting that changed, is refused.
    """
    path = out / "study.json"
    current = config.model_dump(mode="json", exclude={"episodes", "gifs", "threads"})
    if path.is_file():
        previous = json.loads(path.read_text())
        for key in ("gifs", "threads"):  # compared by study folders written before they were exempt
            previous.pop(key, None)
        costs, previous_costs = current.pop("costs"), previous.pop("costs", {})
        changed = sorted(k for k in set(current) | set(previous) if current.get(k) != previous.get(k))
        changed += sorted(f"costs.{name}" for name in costs if name in previous_costs and costs[name] != previous_costs[name])
        if changed:
            raise ValueError(
                f"{out} holds a study with other settings ({', '.join(changed)} differ); "
                "use another --out folder or delete it"
            )
        current["costs"] = {**previous_costs, **costs}
    atomic_write_text(path, json.dumps(current, indent=1))


def run_cost_isolation(config: CostIsolationConfig, out: Path, progress: bool = True) -> dict[str, Any]:
    """Run every cost on the same push instances with the simulator as world model; write the results.

    Returns:
        The content of ``out/results.json``: per cost its success rate, Wilson 95 % interval, mean
        and median final distance, planning seconds per action, and per instance the seed, final
        distance and success.

    Raises:
        ValueError: invalid controller settings (named, before anything runs), or ``out`` holding a
            study with other settings.
    """
    from rac_core.build import build
    from rac_core.control.episodes import environment_for, run_episodes, summarise
    from rac_core.sim.tasks import PushTask

    out = Path(out)
    sections = check_controllers(config)  # every problem of every controller before the first episode
    out.mkdir(parents=True, exist_ok=True)
    _check_resumable(config, out)
    task = PushTask(config.push())

    per_cost: dict[str, Any] = {}
    for name, section in sections.items():
        controller = build(section)
        env = environment_for(controller, task, threads=config.threads)
        try:
            results = run_episodes(
                controller, env, task, config.episodes, seed=config.seed, out=out / name,
                gifs=config.gifs, progress=progress, label=name,
            )
            coverage = [robot_coverage(env, task, r, controller.robot.spec) for r in results]
        finally:
            env.close()
            controller.close()
        per_cost[name] = {
            **summarise(results),
            **_coverage_summary(coverage, [r.success for r in results]),
            "never_moved": sum(not _object_moved(r) for r in results),
            "seeds": [r.seed for r in results],
            "final_distances": [r.final_distance for r in results],
            "success": [r.success for r in results],
            "goal_hidden": [c[0] for c in coverage],
            "object_hidden": [c[1] for c in coverage],
            "robot_in_view": [c[2] for c in coverage],
        }
    seeds = {name: tuple(r["seeds"]) for name, r in per_cost.items()}
    if len(set(seeds.values())) != 1:
        raise RuntimeError(f"the costs ran on different instances: {seeds}")

    summary = {
        "study": "cost_isolation",
        "instances": config.episodes,
        "config": config.model_dump(mode="json"),
        "costs": per_cost,
    }
    atomic_write_text(out / "results.json", json.dumps(summary, indent=1))
    figure = plot_final_distances(per_cost, config.success_threshold)
    _save_png(figure, out / "final_distances.png")
    write_report(summary, out, figure)
    return summary


MOVED = 0.002  # metres: an object displaced less than this was never pushed


def _object_moved(result) -> bool:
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


def _coverage_summary(coverage: list[tuple[float, float, float]], success: list[bool]) -> dict[str, float | None]:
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


def _save_png(figure, path: Path) -> None:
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
