"""Closed-loop episodes of a controller on a tabletop task, with per-episode JSON and GIFs.

Every controller evaluated on a task sees the same instances: instance ``i`` of a run with seed
``S`` is sampled from seed ``S + i``, and the planner is reseeded at the start of each episode. An
interrupted run resumes: episodes whose JSON is already written are loaded, not run again.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from rac_core.control.controller import Controller
from rac_core.control.frames import EpisodeFrames, episode_gif_frames, load_frames, save_frames, write_gif
from rac_core.io import atomic_write_text
from rac_core.resume import claim_folder
from rac_core.robot.arm import SimulatedRobot
from rac_core.sim.env import TabletopEnv
from rac_core.sim.scene import SceneConfig
from rac_core.sim.tasks import Task, TaskInstance
from rac_core.stats import wilson_interval
from rac_core.threads import tick as follow_free_cores
from rac_core.world_models.simulator import SimulatorWorldModel

__all__ = [
    "EpisodeResult",
    "EpisodeFrames",
    "environment_for",
    "run_episode",
    "run_episodes",
    "summarise",
    "episode_gif_frames",
    "write_gif",
    "save_frames",
    "load_frames",
]


def environment_for(controller: Controller, task: Task, threads: int = 0) -> TabletopEnv:
    """The tabletop with the controller's robot (and variant) seen through the controller's cameras.

    Raises:
        ValueError: the controller plans with a simulator world model built for another task or
            another scene than the episodes' (its saved states would restore into the wrong
            objects without an error), or the task refuses the controller's robot (pick-and-place
            without a gripper).
    """
    if controller.config is None:
        raise ValueError("environment_for needs a controller from rac_core.build (it reads the config's cameras)")
    model = controller.world_model
    if isinstance(model, SimulatorWorldModel) and model.task != task.name:
        raise ValueError(f"world_model.task is {model.task!r} but the episodes run the {task.name!r} task; set world_model.task: {task.name}")
    robot = _simulated(controller)
    task.check_robot(robot.spec)
    env = TabletopEnv(robot.spec, task.scene(SceneConfig(cameras=list(controller.config.cameras))), robot.variant, threads=threads)
    if isinstance(model, SimulatorWorldModel) and model.env.scene.config != env.scene.config:
        env.close()
        raise ValueError(
            f"the simulator world model simulates another {task.name!r} scene than the episodes run in; give world_model.task "
            "the episodes' task config (its fields with kind) and leave world_model.scene unset"
        )
    return env


def _simulated(controller: Controller) -> SimulatedRobot:
    """The controller's robot, which the tabletop must be able to simulate (a robot built from a spec)."""
    if not isinstance(controller.robot, SimulatedRobot):
        raise ValueError(f"robot {type(controller.robot).__name__} has no RobotSpec, so the tabletop cannot simulate it")
    return controller.robot


@dataclass
class EpisodeResult:
    """What one episode did (the JSON written per episode).

    Attributes:
        task: task name.
        seed: the instance's seed.
        robot: robot kind.
        success: the task's success criterion at the end.
        start_distance: object-to-goal distance before the first action, metres.
        final_distance: the same after the last action.
        distances: [T] distance after each action.
        actions: [T, A] executed actions.
        planning_seconds: [T] wall-clock planning time per action.
        plan_costs: [T] objective value of each executed plan.
        evaluations: [T] candidate sequences scored per action.
        object_positions: [T + 1, 3] (x, y, z) of the task's object (object 0) from the start on,
            metres (empty in results written before it was recorded).
        stopped_at: the action before which the controller's stop rule ended the episode (the
            lists above then hold that many actions), or None when it ran every action.
    """

    task: str
    seed: int
    robot: str
    success: bool
    start_distance: float
    final_distance: float
    distances: list[float] = field(default_factory=list)
    actions: list[list[float]] = field(default_factory=list)
    planning_seconds: list[float] = field(default_factory=list)
    plan_costs: list[float] = field(default_factory=list)
    evaluations: list[int] = field(default_factory=list)
    object_positions: list[list[float]] = field(default_factory=list)
    stopped_at: int | None = None

    @classmethod
    def from_json(cls, path: Path) -> "EpisodeResult":
        try:
            return cls(**json.loads(path.read_text()))
        except (json.JSONDecodeError, TypeError) as exc:
            raise ValueError(f"{path}: not an episode result ({exc})") from exc


def run_episode(controller: Controller, env: TabletopEnv, task: Task, instance: TaskInstance) -> tuple[EpisodeResult, EpisodeFrames]:
    """Run ``task.steps`` closed-loop MPC steps from ``instance`` and report what happened.

    A goal with a deadline (``task.actions_left``) is planned for up to its deadline only. With a
    stop rule (``controller.config.stop``) the episode ends once the controller sees its last goal
    reached."""
    controller.reset()
    observation = task.reset(env, instance)
    goals = task.goals(env, instance)
    seed = int(instance.seed)
    result = EpisodeResult(
        task=task.name,
        seed=seed,
        robot=controller.robot.name,
        success=False,
        start_distance=task.distance(observation, instance),
        final_distance=float("nan"),
    )
    frames, goal_index = [observation.images], []
    result.object_positions.append(observation.object_poses[0, :3].astype(float).tolist())
    for step in range(task.steps):
        index = task.goal_index(step)
        follow_free_cores()  # other work on the machine may have started or stopped
        seen = observation.to_observation()
        if index == len(goals) - 1 and controller.goal_reached(seen, goals[index]):
            result.stopped_at = step
            break
        plan = controller.plan(seen, goals[index], horizon=task.actions_left(step))
        action = plan.action.detach().cpu().numpy().astype(np.float64)
        observation = env.step(action)
        frames.append(observation.images)
        goal_index.append(index)
        result.distances.append(task.distance(observation, instance))
        result.object_positions.append(observation.object_poses[0, :3].astype(float).tolist())
        result.actions.append(action.tolist())
        result.planning_seconds.append(plan.seconds)
        result.plan_costs.append(plan.cost)
        result.evaluations.append(plan.evaluations)
    goal_index.append(goal_index[-1] if goal_index else 0)
    result.final_distance = task.distance(observation, instance)
    result.success = bool(task.success(observation, instance))
    pictures = EpisodeFrames(frames=np.stack(frames), goals=np.stack([g.images.numpy() for g in goals]), goal_index=goal_index)
    return result, pictures


def run_episodes(
    controller: Controller,
    env: TabletopEnv,
    task: Task,
    episodes: int,
    seed: int = 0,
    out: Path | None = None,
    gifs: bool = True,
    progress: bool = True,
    label: str = "episodes",
) -> list[EpisodeResult]:
    """Run ``episodes`` episodes on instances ``seed, seed + 1, ...``; with ``out``, write
    ``out/episode-<seed>.json`` (+ ``.gif`` and the frames as ``.npz``) per episode and ``out/summary.json``, and skip
    episodes already written there.

    Raises:
        ResumeError: ``out`` holds episodes of another task, controller config or first seed
            (:func:`rac_core.resume.claim_folder`; the episode count may change).
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    if out is not None:
        settings = {"task": task.name, "steps": task.steps, "seed": seed, "controller": controller.config.recorded() if controller.config else None}
        claim_folder(out, settings, "episodes")
    results: list[EpisodeResult] = []
    columns = (TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns, disable=not progress, transient=False) as bar:
        job = bar.add_task(label, total=episodes)
        for i in range(episodes):
            instance_seed = seed + i
            path = out / f"episode-{instance_seed:05d}.json" if out is not None else None
            if path is not None and path.is_file():
                results.append(EpisodeResult.from_json(path))
            else:
                result, pictures = run_episode(controller, env, task, task.instance(instance_seed, _simulated(controller).spec))
                if path is not None:
                    if gifs:
                        write_gif(path.with_suffix(".gif"), episode_gif_frames(pictures))
                        save_frames(path.with_suffix(".npz"), pictures)
                    atomic_write_text(path, json.dumps(asdict(result), indent=1))  # last: marks the episode done
                results.append(result)
            successes = sum(r.success for r in results)
            bar.update(job, advance=1, description=f"{label}: {successes}/{len(results)} succeeded")
    if out is not None:
        atomic_write_text(out / "summary.json", json.dumps(summarise(results), indent=1))
    return results


LIFT_HEIGHT = 0.02  # metres above its start: the object was picked up (a push never raises it this far)


def summarise(results: list[EpisodeResult]) -> dict:
    """Success rate with its 95% Wilson interval, distances (metres; ``closest``: the object's nearest
    approach to its goal over the episode, the start included), planning time per action and,
    when the episodes recorded the object's positions, ``lifted``: episodes in which the object
    rose ``LIFT_HEIGHT`` above its start; ``stopped``: episodes a stop rule ended (only when one did)."""
    if not results:
        raise ValueError("no episode results to summarise")
    successes = sum(r.success for r in results)
    low, high = wilson_interval(successes, len(results))
    final = np.array([r.final_distance for r in results])
    seconds = np.array([s for r in results for s in r.planning_seconds] or [float("nan")])
    lifted = {} if not all(r.object_positions for r in results) else {"lifted": sum(_lifted(r) for r in results)}
    stopped = sum(r.stopped_at is not None for r in results)
    return {
        "episodes": len(results),
        "successes": successes,
        "success_rate": successes / len(results),
        "success_ci95": [low, high],
        "final_distance_mean": float(final.mean()),
        "final_distance_median": float(np.median(final)),
        "start_distance_mean": float(np.mean([r.start_distance for r in results])),
        "closest_distance_mean": float(np.mean([min([r.start_distance, *r.distances]) for r in results])),
        "planning_seconds_per_action": float(seconds.mean()),
        **lifted,
        **({"stopped": stopped} if stopped else {}),
    }


def _lifted(result: EpisodeResult) -> bool:
    heights = np.asarray(result.object_positions)[:, 2]
    return bool(heights.max() - heights[0] > LIFT_HEIGHT)
