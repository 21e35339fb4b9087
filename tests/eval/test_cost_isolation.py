"""The cost study: every cost on the same push instances with ground-truth dynamics, resumable."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import yaml
from pydantic import ValidationError
from typer.testing import CliRunner

os.environ.setdefault("MUJOCO_GL", "egl")

from rac_core.config import ConfigError  # noqa: E402
from rac_core.eval.cost_isolation import (  # noqa: E402
    CostIsolationConfig,
    controller_config,
    load_study_config,
    run_cost_isolation,
)

TINY = dict(
    episodes=2,
    steps=2,
    planner={"kind": "cem", "samples": 6, "elites": 2, "iterations": 1, "horizon": 2},
    threads=1,
)


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> tuple[CostIsolationConfig, Path, dict]:
    out = tmp_path_factory.mktemp("cost_isolation")
    config = CostIsolationConfig(**TINY)
    return config, out, run_cost_isolation(config, out, progress=False)


def test_writes_results_plot_report_and_episodes(study) -> None:
    config, out, results = study
    assert json.loads((out / "results.json").read_text()) == results
    assert results["instances"] == 2 and set(results["costs"]) == {"ra", "ra_last_seen", "ra_inpaint", "pixel"}
    for name, r in results["costs"].items():
        assert r["episodes"] == 2 and len(r["final_distances"]) == 2 and len(r["success"]) == 2
        low, high = r["success_ci95"]
        assert 0.0 <= low <= r["success_rate"] <= high <= 1.0
        episodes = sorted((out / name).glob("episode-*.json"))
        assert [p.name for p in episodes] == ["episode-00000.json", "episode-00001.json"]
        for path in episodes:
            episode = json.loads(path.read_text())
            assert len(episode["actions"]) == 2 and episode["task"] == "push"
            for dx, dy, dz, dyaw, gripper in episode["actions"]:
                assert max(abs(dx), abs(dy)) <= config.action_bound + 1e-6 and abs(dz) <= config.lift_bound + 1e-6
                assert dyaw == 0.0 and gripper == 1.0  # held: yaw unchanged, gripper closed
        assert (out / name / "episode-00000.gif").is_file()
        coverage = r["goal_hidden"] + r["object_hidden"] + r["robot_in_view"]
        assert len(r["robot_in_view"]) == 2 and all(0.0 <= c <= 1.0 for c in coverage)
        assert 0 < min(r["robot_in_view"]) and 0 <= r["never_moved"] <= 2
    assert results["costs"]["ra"]["seeds"] == results["costs"]["pixel"]["seeds"] == [0, 1]
    starts = {
        name: [json.loads((out / name / f"episode-{s:05d}.json").read_text())["start_distance"] for s in (0, 1)]
        for name in ("ra", "ra_last_seen", "ra_inpaint", "pixel")
    }
    assert starts["ra"] == starts["ra_last_seen"] == starts["ra_inpaint"] == starts["pixel"]  # the same instances
    assert (out / "final_distances.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (out / "report.md").read_text()
    assert "| ra |" in report and "| pixel |" in report and "final_distances" in report and "goal hidden" in report
    assert "object never moved" in report and "rise out of view" in report
    assert (out / "report.html").is_file() and list((out / "assets").glob("*.gif"))


def test_rerun_resumes_without_planning(study, monkeypatch) -> None:
    config, out, results = study
    episodes = sorted(out.glob("*/episode-*.json"))
    mtimes = {p: p.stat().st_mtime_ns for p in episodes}

    def no_planning(*args, **kwargs):
        raise AssertionError("a finished episode was run again")

    monkeypatch.setattr("rac_core.control.episodes.run_episode", no_planning)
    again = run_cost_isolation(config, out, progress=False)
    assert again["costs"] == results["costs"]
    assert {p: p.stat().st_mtime_ns for p in episodes} == mtimes


def test_cli_runs_from_yaml_and_resumes(study, tmp_path, monkeypatch) -> None:
    from rac_core.cli import app

    config, out, _ = study
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({**config.model_dump(mode="json"), "episodes": 5}))
    monkeypatch.setattr("rac_core.control.episodes.run_episode", lambda *a, **k: pytest.fail("re-planned"))
    result = CliRunner().invoke(app, ["experiment", "cost-isolation", "--config", str(path), "--out", str(out), "--episodes", "2"])
    assert result.exit_code == 0, result.output
    assert "ra: " in result.output and "pixel: " in result.output and "95% CI" in result.output


def test_other_settings_in_the_same_folder_are_refused(study) -> None:
    config, out, _ = study
    with pytest.raises(ValueError, match="other settings.*success_threshold"):
        run_cost_isolation(config.model_copy(update={"success_threshold": 0.02}), out, progress=False)


def test_a_cost_added_to_a_finished_study_is_the_only_one_planned(study, tmp_path, monkeypatch) -> None:
    import shutil

    import rac_core.control.episodes as episodes

    config, out, results = study
    copy = tmp_path / "study"
    shutil.copytree(out, copy)
    planned = []
    real = episodes.run_episode

    def counting(controller, *args, **kwargs):
        planned.append(controller.config.cost.kind)
        return real(controller, *args, **kwargs)

    monkeypatch.setattr("rac_core.control.episodes.run_episode", counting)
    costs = {**config.costs, "ra_all_steps": {"kind": "ra", "steps": "all"}}
    again = run_cost_isolation(config.model_copy(update={"costs": costs}), copy, progress=False)
    assert planned == ["ra", "ra"] and set(again["costs"]) == set(costs)
    for name, r in results["costs"].items():
        assert again["costs"][name] == r


def test_a_changed_cost_under_the_same_name_is_refused(study) -> None:
    config, out, _ = study
    costs = {**config.costs, "pixel": {"kind": "pixel", "steps": "all"}}
    with pytest.raises(ValueError, match="other settings.*costs.pixel"):
        run_cost_isolation(config.model_copy(update={"costs": costs}), out, progress=False)


def test_bad_values_give_clear_errors(tmp_path) -> None:
    with pytest.raises(ValidationError, match="episodes"):
        CostIsolationConfig(episodes=0)
    with pytest.raises(ValidationError, match="cost name"):
        CostIsolationConfig(costs={"a/b": {"kind": "ra"}})
    with pytest.raises(ValidationError, match="must be a section with a kind"):
        CostIsolationConfig(costs={"ra": {"ee_weight": 0.0}})
    with pytest.raises(ConfigError, match="planner.samples"):
        run_cost_isolation(CostIsolationConfig(planner={"kind": "cem", "samples": 0}), tmp_path / "bad", progress=False)
    assert not (tmp_path / "bad").exists()  # nothing ran
    path = tmp_path / "study.yaml"
    path.write_text("episodes: many\n")
    with pytest.raises(ConfigError, match=r"(?s)study.yaml.*episodes"):  # a file's errors name the file
        load_study_config(path)
    with pytest.raises(FileNotFoundError):
        load_study_config(tmp_path / "missing.yaml")


def test_controller_config_uses_ground_truth_dynamics() -> None:
    section = controller_config(CostIsolationConfig(), "ra")
    assert section["world_model"]["kind"] == "simulator"
    assert section["cost"] == {"kind": "ra", "ee_weight": 0.0}
    assert section["action"] == {"low": [-0.03, -0.03, -0.03, 0.0, 1.0], "high": [0.03, 0.03, 0.03, 0.0, 1.0]}
    assert section["world_model"]["action_dim"] == 5
    flat = controller_config(CostIsolationConfig(lift_bound=0.0), "ra")  # pushes at a fixed height
    assert flat["action"] == {"low": [-0.03, -0.03], "high": [0.03, 0.03]} and flat["world_model"]["action_dim"] == 2


@pytest.mark.parametrize("name", ["cost_isolation.yaml", "cost_isolation_2views.yaml"])
def test_shipped_study_configs_build_valid_controllers(name: str) -> None:
    from rac_core.config import load_config

    config = load_study_config(Path(__file__).parents[2] / "configs" / name)
    for cost in config.costs:
        controller = load_config(controller_config(config, cost))
        assert len(controller.cameras) == len(config.cameras) and controller.action.dim == 5


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"success_threshold": float("inf")}, "success_threshold"),
        ({"success_threshold": float("nan")}, "success_threshold"),
        ({"goal_distance": 1e9}, "goal_distance"),
        ({"goal_distance": float("inf")}, "goal_distance"),
        ({"action_bound": float("nan")}, "action_bound"),
        ({"lift_bound": float("inf")}, "lift_bound"),
        ({"success_threshold": 0.06, "goal_distance": 0.06}, r"success_threshold \(0.06 m\) must be below goal_distance \(0.06 m\)"),
        ({"seed": 2**70}, "seed"),
        ({"device": "banana"}, "unknown torch device 'banana'"),
        ({"episodes": 10**9}, "episodes"),
        ({"cameras": [{"name": "front"}, {"name": "front", "eye": [0.0, 0.7, 0.5]}]}, "camera names must be unique"),
    ],
)
def test_values_that_would_mislead_or_fail_later_are_refused(fields: dict, message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        CostIsolationConfig(**fields)


def test_an_empty_study_file_is_refused_and_braces_mean_the_defaults(tmp_path) -> None:
    empty = tmp_path / "empty.yaml"
    empty.write_text("# to do\n")
    with pytest.raises(ConfigError, match=r"(?s)empty.yaml.*empty; write the fields you want, or \{\} for the defaults"):
        load_study_config(empty)
    braces = tmp_path / "defaults.yaml"
    braces.write_text("{}\n")
    assert load_study_config(braces) == CostIsolationConfig()


def test_controller_problems_name_the_study_file_and_its_fields(tmp_path) -> None:
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({"planner": {"kind": "cem", "samples": 0}, "costs": {"ra": {"kind": "ra", "ee_weight": -1.0}, "pixel": {"kind": "pixel"}}}))
    with pytest.raises(ConfigError) as exc:
        load_study_config(path)
    assert exc.value.source == str(path) and "<dict>" not in str(exc.value)
    paths = [p for p, _ in exc.value.problems]
    assert "costs.ra.ee_weight" in paths
    assert paths.count("planner.samples") == 1  # shared by both controllers, reported once
    path.write_text(yaml.safe_dump({"robot": "no_such_robot"}))
    with pytest.raises(ConfigError, match=r"robot: unknown robot kind 'no_such_robot'"):
        load_study_config(path)


def test_hostile_study_files_are_refused_naming_the_file() -> None:
    bomb = Path(__file__).parents[1] / "fixtures" / "hostile" / "alias_bomb.yaml"
    with pytest.raises(ConfigError, match="alias_bomb.yaml") as exc:
        load_study_config(bomb)
    assert "values" in str(exc.value) and len(str(exc.value)) < 500
