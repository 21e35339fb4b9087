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
``out/report.html`` the report (:mod:`rac_core.eval.cost_isolation_report`). A run resumes: finished
episodes are read back, not planned again.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from rac_core.config import CameraConfig, CameraList, ConfigError, load_config
from rac_core.eval.cost_isolation_report import coverage_summary, object_moved, plot_final_distances, robot_coverage, save_png, write_report
from rac_core.io import atomic_write_text
from rac_core.resume import claim_folder
from rac_core.validation import Device, PositiveFinite, Seed, load_model_file, quote

__all__ = ["CostIsolationConfig", "check_controllers", "controller_config", "load_study_config", "run_cost_isolation"]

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
        "ra_inpaint": {"kind": "ra", "ee_weight": 0.0, "hidden": "last_seen", "never_seen": "inpaint"},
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
    claim_folder(out, config.model_dump(mode="json"), "a study", free={"episodes", "gifs", "threads"}, open_keys={"costs"}, file="study.json")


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
            **coverage_summary(coverage, [r.success for r in results]),
            "never_moved": sum(not object_moved(r) for r in results),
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
    save_png(figure, out / "final_distances.png")
    write_report(summary, out, figure)
    return summary
