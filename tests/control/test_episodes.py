"""Closed-loop episodes through ``rac control``: per-episode records, GIFs, resume, summary."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from rac_core.build import build_task
from rac_core.cli import app
from rac_core.control.episodes import EpisodeFrames, EpisodeResult, episode_gif_frames, load_frames, summarise
from rac_core.stats import wilson_interval

REPO = Path(__file__).resolve().parents[2]


def tiny_config(tmp_path: Path) -> Path:
    config = yaml.safe_load((REPO / "configs" / "push_franka.yaml").read_text())
    config["planner"] = {"kind": "cem", "samples": 8, "elites": 2, "iterations": 1, "horizon": 2}
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def test_rac_control_writes_episodes_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "push"
    args = ["control", "--config", str(tiny_config(tmp_path)), "--episodes", "2", "--seed", "7", "--out", str(out)]
    first = CliRunner().invoke(app, args)
    assert first.exit_code == 0, first.output
    assert "0/2" in first.output or "1/2" in first.output or "2/2" in first.output
    records = sorted(out.glob("episode-*.json"))
    assert [p.name for p in records] == ["episode-00007.json", "episode-00008.json"]
    episode = json.loads(records[0].read_text())
    steps = build_task("push").steps
    assert episode["seed"] == 7 and episode["robot"] == "franka" and episode["task"] == "push"
    assert len(episode["actions"]) == len(episode["distances"]) == len(episode["planning_seconds"]) == steps
    assert len(episode["object_positions"]) == steps + 1 and episode["object_positions"][0][2] > 0
    assert all(len(a) == 2 and max(abs(x) for x in a) <= 0.03 + 1e-6 for a in episode["actions"])
    assert episode["final_distance"] == pytest.approx(episode["distances"][-1])
    assert episode["start_distance"] == pytest.approx(0.06, abs=1e-3)  # the push goal is 6 cm from the start
    assert episode["success"] == (episode["final_distance"] < 0.03)

    frames = load_frames(records[0].with_suffix(".npz"))
    assert frames.frames.shape == (steps + 1, 1, 48, 64, 3) and frames.goals.shape == (1, 1, 48, 64, 3)
    gif = iio.imread(records[0].with_suffix(".gif"), index=None)
    assert gif.shape[1:3] == (48 * 4, 2 * 64 * 4)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 2 and 0 <= summary["success_ci95"][0] <= summary["success_rate"] <= summary["success_ci95"][1]

    stamps = [p.stat().st_mtime_ns for p in records]
    again = CliRunner().invoke(app, [*args[:3], "--episodes", "3", "--seed", "7", "--out", str(out)])
    assert again.exit_code == 0, again.output
    assert [p.stat().st_mtime_ns for p in records] == stamps  # finished episodes are read back, not rerun
    assert json.loads((out / "summary.json").read_text())["episodes"] == 3


def test_rac_control_rejects_bad_input(tmp_path: Path) -> None:
    missing = CliRunner().invoke(app, ["control", "--config", str(tmp_path / "none.yaml")])
    assert missing.exit_code == 1 and "none.yaml" in missing.output
    task = CliRunner().invoke(app, ["control", "--config", str(tiny_config(tmp_path)), "--task", "stack"])
    assert task.exit_code == 1 and "unknown task kind 'stack'; installed task kinds: pick_place, push" in task.output


def test_gif_frames_blend_the_goal_beside_it() -> None:
    frames = np.zeros((3, 1, 4, 5, 3), dtype=np.uint8)
    goals = np.full((1, 1, 4, 5, 3), 200, dtype=np.uint8)
    gif = episode_gif_frames(EpisodeFrames(frames, goals, [0, 0, 0]), scale=2, goal_alpha=0.5)
    assert gif.shape == (3, 8, 20, 3)
    assert (gif[:, :, :10] == 100).all() and (gif[:, :, 10:] == 200).all()


def test_summary_and_wilson_interval() -> None:
    results = [EpisodeResult("push", s, "franka", s < 3, 0.06, 0.01 * s, planning_seconds=[1.0, 3.0]) for s in range(4)]
    summary = summarise(results)
    assert summary["successes"] == 3 and summary["success_rate"] == 0.75
    assert summary["planning_seconds_per_action"] == 2.0 and summary["final_distance_median"] == pytest.approx(0.015)
    low, high = wilson_interval(19, 20)
    assert low == pytest.approx(0.7639, abs=1e-3) and high == pytest.approx(0.9911, abs=1e-3)
    assert wilson_interval(0, 10)[0] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(5, 4)
    assert "lifted" not in summary  # no object positions recorded
    # The closest approach counts the start too: one episode came to 1 cm and was pushed off to 5 cm.
    overshot = EpisodeResult("push", 0, "franka", False, 0.06, 0.05, distances=[0.03, 0.01, 0.05])
    never = EpisodeResult("push", 1, "franka", False, 0.06, 0.07, distances=[0.07, 0.08, 0.07])
    assert summarise([overshot, never])["closest_distance_mean"] == pytest.approx((0.01 + 0.06) / 2)


def test_summary_counts_episodes_that_lift_the_object() -> None:
    def episode(heights: list[float]) -> EpisodeResult:
        return EpisodeResult("pick_place", 0, "franka", False, 0.1, 0.1, object_positions=[[0.0, 0.0, z] for z in heights])

    summary = summarise([episode([0.015, 0.03, 0.05, 0.015]), episode([0.015, 0.02, 0.015]), episode([0.045, 0.045])])
    assert summary["lifted"] == 1  # the second rose 5 mm; the third starts high and stays


def test_a_simulator_built_for_another_task_is_refused(tmp_path: Path) -> None:
    import rac_core
    from rac_core.control.episodes import environment_for

    config = yaml.safe_load((REPO / "configs" / "push_franka.yaml").read_text())
    config["world_model"] = {"kind": "simulator", "action_dim": 5, "task": "push"}
    config["action"] = {"low": [-0.03] * 3 + [-0.4, 0.0], "high": [0.03] * 3 + [0.4, 1.0]}
    controller = rac_core.build(config)
    try:
        with pytest.raises(ValueError, match="world_model.task is 'push' but the episodes run the 'pick_place' task"):
            environment_for(controller, build_task("pick_place"))
        environment_for(controller, build_task("push")).close()
    finally:
        controller.close()


def test_a_simulator_of_another_task_geometry_is_refused() -> None:
    """Same task kind, other config: the simulator's scene would hold another grip force, so it is refused;
    the simulator built from the episodes' task config is accepted."""
    import rac_core
    from rac_core.control.episodes import environment_for

    config = yaml.safe_load((REPO / "configs" / "push_franka.yaml").read_text())
    config["action"] = {"low": [-0.03] * 3 + [-0.4, 0.0], "high": [0.03] * 3 + [0.4, 1.0]}
    task = build_task({"kind": "pick_place", "grip_force": 20.0})
    for simulated, refused in (("pick_place", True), ({"kind": "pick_place", "grip_force": 20.0}, False)):
        config["world_model"] = {"kind": "simulator", "action_dim": 5, "task": simulated}
        with rac_core.build(config) as controller:
            if refused:
                with pytest.raises(ValueError, match="simulates another 'pick_place' scene than the episodes run in"):
                    environment_for(controller, task)
            else:
                environment_for(controller, task).close()


def test_exact_mcnemar_matches_the_binomial_tail() -> None:
    from rac_core.stats import exact_mcnemar

    assert exact_mcnemar(0, 0) == 1.0 and exact_mcnemar(3, 3) == 1.0
    assert exact_mcnemar(7, 4) == pytest.approx(2 * (1 + 11 + 55 + 165 + 330) / 2**11)  # 0.549
    assert exact_mcnemar(10, 0) == pytest.approx(2 / 2**10) and exact_mcnemar(0, 10) == exact_mcnemar(10, 0)
    with pytest.raises(ValueError, match="discordant counts"):
        exact_mcnemar(-1, 2)
