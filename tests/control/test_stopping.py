"""The stop rule: the observed world error with hidden pixels from the world memory, and episodes
that end once the camera sees the goal reached."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from typer.testing import CliRunner

import rac_core
from rac_core.build import build_task
from rac_core.cli import app
from rac_core.config import ConfigError, StopConfig
from rac_core.control.episodes import environment_for, run_episode
from rac_core.control.stopping import GoalStop, observed_world_error
from rac_core.protocols import Goal
from rac_core.world_memory import WorldMemory

REPO = Path(__file__).resolve().parents[2]
V, H, W = 1, 6, 8


def _scene(value: int) -> torch.Tensor:
    return torch.full((V, H, W, 3), value, dtype=torch.uint8)


def test_the_error_is_the_mean_squared_error_over_world_pixels() -> None:
    goal = Goal(images=_scene(0))
    observed = _scene(0)
    observed[0, 0, :4] = 255  # 4 wrong pixels of 48
    masks = torch.zeros(V, H, W, dtype=torch.bool)
    assert observed_world_error(observed, masks, goal, None) == pytest.approx(4 / 48)
    masks[0, 0, :2] = True  # the robot hides two of them, never seen before: dropped
    assert observed_world_error(observed, masks, goal, None) == pytest.approx(2 / 46)
    excluded = torch.zeros(V, H, W, dtype=torch.bool)
    excluded[0, 0, 2] = True  # the goal excludes a third
    assert observed_world_error(observed, masks, Goal(images=_scene(0), exclusion_mask=excluded), None) == pytest.approx(1 / 45)
    everything = torch.ones(V, H, W, dtype=torch.bool)
    assert observed_world_error(observed, everything, goal, None) == 0.0


def test_a_hand_over_what_is_wrong_does_not_hide_it() -> None:
    """The object last seen off its goal still counts under the hand that covers it now."""
    goal = Goal(images=_scene(0))
    earlier = _scene(0)
    earlier[0, 2, 3] = 255  # the object, off its goal
    nothing = torch.zeros(V, H, W, dtype=torch.bool)
    memory = WorldMemory.empty(V, H, W).update(earlier, nothing)
    now = _scene(0)
    now[0, 1:4, 2:5] = 90  # the hand, over the object
    hand = torch.zeros(V, H, W, dtype=torch.bool)
    hand[0, 1:4, 2:5] = True
    assert observed_world_error(now, hand, goal, None) == 0.0  # the paper's exclusion: looks solved
    assert observed_world_error(now, hand, goal, memory) == pytest.approx(1 / 48)


def test_mismatched_inputs_are_named() -> None:
    masks = torch.zeros(V, H, W, dtype=torch.bool)
    with pytest.raises(ValueError, match="goal images"):
        observed_world_error(_scene(0), masks, Goal(images=torch.zeros(2, H, W, 3, dtype=torch.uint8)), None)
    with pytest.raises(ValueError, match="robot masks"):
        observed_world_error(_scene(0), masks[:, :3], Goal(images=_scene(0)), None)
    with pytest.raises(ValueError, match="world memory"):
        observed_world_error(_scene(0), masks, Goal(images=_scene(0)), WorldMemory.empty(V, H, 4))
    with pytest.raises(ValueError, match="exclusion_mask"):
        observed_world_error(_scene(0), masks, Goal(images=_scene(0), exclusion_mask=masks[:, :2]), None)


def test_the_rule_stops_below_a_fraction_of_the_largest_error() -> None:
    rule = GoalStop(StopConfig(ratio=0.5))
    assert [rule.reached(e) for e in (2.0, 4.0, 2.5, 2.0, 0.1)] == [False, False, False, True, True]
    rule.reset()
    assert not rule.reached(0.0)  # the first observation never stops
    assert rule.reached(0.0)
    with pytest.raises(ValueError, match="observed world error"):
        rule.reached(float("nan"))


@pytest.mark.parametrize("ratio", [0.0, 1.0, -0.2, "half"])
def test_a_bad_ratio_is_refused_with_its_field(tmp_path: Path, ratio: object) -> None:
    config = yaml.safe_load((REPO / "configs" / "push_franka.yaml").read_text())
    config["stop"] = {"ratio": ratio}
    with pytest.raises(ConfigError, match="stop.ratio"):
        rac_core.load_config(config)


def _simulated_push(stop: dict | None) -> dict:
    config = yaml.safe_load((REPO / "configs" / "push_franka.yaml").read_text())
    config["world_model"] = {"kind": "simulator", "action_dim": 2}
    config["planner"] = {"kind": "cem", "samples": 16, "elites": 4, "iterations": 2, "horizon": 2}
    if stop is not None:
        config["stop"] = stop
    return config


def _observed_errors(config: dict, actions: list[list[float]], seed: int) -> list[float]:
    """The observed world error before each action and after the last, replaying ``actions``."""
    task = build_task("push")
    with rac_core.build(config) as controller:
        env = environment_for(controller, task)
        try:
            instance = task.instance(seed, controller.robot.spec)
            observation = task.reset(env, instance)
            goal = task.goals(env, instance)[0]
            memory, errors = None, []
            for step in range(len(actions) + 1):
                seen = observation.to_observation()
                state = seen.robot_state
                masks = controller.robot.masks(state.joint_positions[None], state.gripper.reshape(1), controller.cameras)[0]
                errors.append(observed_world_error(seen.images, masks, goal, memory))
                memory = (memory or WorldMemory.empty(*seen.images.shape[:3])).update(seen.images, masks)
                if step < len(actions):
                    observation = env.step(np.asarray(actions[step], dtype=np.float64))
        finally:
            env.close()
    return errors


def test_an_episode_ends_where_the_rule_says_and_is_the_full_one_cut_there() -> None:
    """Run an episode in full, replay its observed errors, pick the ratio that stops it at the step of
    its lowest relative error, and run it again with that rule: it stops there with the same actions."""
    task, seed = build_task("push"), 3
    with rac_core.build(_simulated_push(None)) as controller:
        env = environment_for(controller, task)
        full, _ = run_episode(controller, env, task, task.instance(seed, controller.robot.spec))
        env.close()
    assert full.stopped_at is None and len(full.actions) == task.steps
    errors = np.array(_observed_errors(_simulated_push(None), full.actions, seed))
    relative = errors / np.maximum.accumulate(errors)
    stop_at = int(np.argmin(relative[1 : task.steps])) + 1
    assert relative[stop_at] < 1.0, f"the observed error never fell in this episode: {errors}"
    ratio = float(relative[stop_at]) * (1 + 1e-6)

    with rac_core.build(_simulated_push({"ratio": ratio})) as controller:
        env = environment_for(controller, task)
        cut, frames = run_episode(controller, env, task, task.instance(seed, controller.robot.spec))
        env.close()
    assert cut.stopped_at == stop_at
    assert len(cut.actions) == len(cut.distances) == len(cut.planning_seconds) == stop_at
    assert np.allclose(cut.actions, full.actions[:stop_at]) and cut.distances == pytest.approx(full.distances[:stop_at])
    assert cut.final_distance == pytest.approx(full.distances[stop_at - 1])
    assert cut.success == (cut.final_distance < task.config.success_threshold)
    assert frames.frames.shape[0] == stop_at + 1 and len(frames.goal_index) == stop_at + 1


def test_rac_control_records_the_stopped_episodes(tmp_path: Path) -> None:
    config = _simulated_push({"ratio": 0.95})
    config["planner"] = {"kind": "cem", "samples": 8, "elites": 2, "iterations": 1, "horizon": 2}
    path = tmp_path / "stop.yaml"
    path.write_text(yaml.safe_dump(config))
    out = tmp_path / "push"
    result = CliRunner().invoke(app, ["control", "--config", str(path), "--episodes", "2", "--seed", "3", "--out", str(out), "--no-gifs"])
    assert result.exit_code == 0, result.output
    episodes = [json.loads(p.read_text()) for p in sorted(out.glob("episode-*.json"))]
    stopped = [e for e in episodes if e["stopped_at"] is not None]
    assert stopped, "no episode's observed error fell to 95 % of its largest under the true dynamics"
    for episode in stopped:
        assert 1 <= episode["stopped_at"] == len(episode["actions"]) < build_task("push").steps
    summary = json.loads((out / "summary.json").read_text())
    assert summary.get("stopped", 0) == len(stopped)
    assert json.loads((out / "run.json").read_text())["controller"]["stop"] == {"ratio": 0.95}
