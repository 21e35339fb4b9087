"""Comparing finished control runs: Wilson intervals, closest distances and paired exact McNemar tests."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rac_core.cli import app
from rac_core.control.episodes import EpisodeResult
from rac_core.eval.control_runs import compare_control_runs, paired_counts, read_control_run
from rac_core.stats import exact_mcnemar, wilson_interval


def _write_run(folder: Path, outcomes: dict[int, bool], task: str = "push") -> Path:
    """A run folder as run_episodes writes it: run.json and one episode JSON per instance."""
    folder.mkdir(parents=True)
    (folder / "run.json").write_text(json.dumps({"task": task, "steps": 3, "seed": min(outcomes)}))
    for seed, success in outcomes.items():
        # Successful episodes end at 1 cm; failed ones come within 2 cm and end at 5 cm.
        distances = [0.04, 0.02, 0.01] if success else [0.04, 0.02, 0.05]
        result = EpisodeResult(task=task, seed=seed, robot="franka", success=success, start_distance=0.06, final_distance=distances[-1],
                               distances=distances, actions=[[0.0, 0.0]] * 3, planning_seconds=[2.0, 3.0, 4.0])
        (folder / f"episode-{seed:05d}.json").write_text(json.dumps(asdict(result)))
    return folder


def test_rows_count_successes_and_pair_the_shared_instances(tmp_path: Path) -> None:
    first = _write_run(tmp_path / "a", {0: True, 1: True, 2: True, 3: False, 4: True})
    second = _write_run(tmp_path / "b", {1: False, 2: False, 3: True, 4: True, 5: True})
    text = compare_control_runs({"A": first, "B": second})
    low, high = wilson_interval(4, 5)
    assert f"| A | 0-4 | 4/5 | 80% [{low:.0%}, {high:.0%}] | 1.8 (from 6.0) | 1.2 | 3.0 |" in text
    # Shared instances 1-4: A solved 1, 2 and 4, B 3 and 4.
    assert f"| A | B | 4 | 1 | 2 | 1 | 0 | {exact_mcnemar(2, 1):.3g} |" in text
    counts = paired_counts(read_control_run(first).outcomes(), read_control_run(second).outcomes())
    assert (counts.instances, counts.both, counts.only_first, counts.only_second, counts.neither) == (4, 1, 2, 1, 0)


def test_runs_without_shared_instances_still_get_their_rows(tmp_path: Path) -> None:
    first = _write_run(tmp_path / "a", {0: True, 2: False})
    second = _write_run(tmp_path / "b", {10: True})
    text = compare_control_runs({"A": first, "B": second})
    assert "| A | 0-2 (2 of them) | 1/2 |" in text and "| A | B | 0 | - | - | - | - | - |" in text


def test_bad_runs_are_named(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no such folder"):
        read_control_run(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"empty: no episode-\*\.json"):
        read_control_run(tmp_path / "empty")
    broken = _write_run(tmp_path / "broken", {0: True})
    (broken / "episode-00001.json").write_text("{not json")
    with pytest.raises(ValueError, match="episode-00001.json: not an episode result"):
        read_control_run(broken)
    push = _write_run(tmp_path / "push", {0: True})
    other = _write_run(tmp_path / "other", {0: True}, task="push_other_agent")
    with pytest.raises(ValueError, match="different tasks.*push_other_agent"):
        compare_control_runs({"push": push, "other": other})


def test_the_command_prints_and_writes_the_tables(tmp_path: Path) -> None:
    first = _write_run(tmp_path / "a", {0: True, 1: False})
    second = _write_run(tmp_path / "b", {0: False, 1: False})
    out = tmp_path / "compare.md"
    result = CliRunner().invoke(app, ["evaluate", "control", "-r", f"RA/RA={first}", "-r", f"VF+State/Pixel={second}", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "| RA/RA | VF+State/Pixel | 2 | 0 | 1 | 0 | 1 | 1 |" in out.read_text()
    assert "RA/RA" in result.output
    bad = CliRunner().invoke(app, ["evaluate", "control", "-r", str(first)])
    assert bad.exit_code != 0 and "NAME=PATH" in bad.output
    missing = CliRunner().invoke(app, ["evaluate", "control", "-r", f"x={tmp_path / 'nope'}"])
    assert missing.exit_code == 1 and "nope: no such folder" in missing.output
