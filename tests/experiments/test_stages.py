"""Stages run once per settings, are reused afterwards, and rerun after a failure."""

from __future__ import annotations

from pathlib import Path

import pytest

from rac_core.experiments.stages import MARKER, StageRunner


def test_a_finished_stage_is_reused_and_new_settings_run_again(tmp_path: Path) -> None:
    calls: list[Path] = []

    def work(folder: Path) -> dict:
        calls.append(folder)
        (folder / "out.txt").write_text("data")
        return {"value": len(calls)}

    first = StageRunner(tmp_path).run("collect", {"episodes": 3}, work)
    again = StageRunner(tmp_path).run("collect", {"episodes": 3}, work)
    other = StageRunner(tmp_path).run("collect", {"episodes": 4}, work)
    assert len(calls) == 2 and not first.reused and again.reused and not other.reused
    assert again.folder == first.folder and again.result == {"value": 1}
    assert other.folder != first.folder and other.result == {"value": 2}


def test_the_key_depends_on_the_inputs(tmp_path: Path) -> None:
    runner = StageRunner(tmp_path)
    a = runner.run("data", {"seed": 0}, lambda folder: None)
    b = runner.run("data", {"seed": 1}, lambda folder: None)
    assert runner.key("train", {}, [a]) != runner.key("train", {}, [b])


def test_a_failed_stage_leaves_no_marker_and_runs_again(tmp_path: Path) -> None:
    def broken(folder: Path) -> None:
        (folder / "partial.txt").write_text("half")
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        StageRunner(tmp_path).run("train", {"steps": 5}, broken)
    (folder,) = tmp_path.iterdir()
    assert not (folder / MARKER).exists() and (folder / "partial.txt").exists()
    seen = []
    stage = StageRunner(tmp_path).run("train", {"steps": 5}, lambda f: seen.append(sorted(p.name for p in f.iterdir())) or "ok")
    assert stage.folder == folder and not stage.reused and seen == [["partial.txt"]] and stage.result == "ok"


def test_a_reused_stage_names_its_files_where_the_store_is_now(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A store written through a relative path and read from elsewhere, or moved, still finds a stage's files."""

    def train(folder: Path) -> dict:
        (folder / "checkpoint.pt").write_text("weights")
        return {"checkpoint": str(folder / "checkpoint.pt"), "loss": 0.5, "files": [str(folder / "tb")], "note": "runs/elsewhere"}

    monkeypatch.chdir(tmp_path)
    written = StageRunner(Path("runs/stages")).run("train", {"steps": 3}, train)
    assert written.result["checkpoint"] == "runs/stages/" + written.key + "/checkpoint.pt"
    (tmp_path / "runs").rename(tmp_path / "moved")
    for root in (tmp_path / "moved" / "stages", Path("moved/stages")):
        reused = StageRunner(root).run("train", {"steps": 3}, train)
        assert reused.reused and Path(reused.result["checkpoint"]).read_text() == "weights"
        assert reused.result["files"] == [str(root / written.key / "tb")]
        assert reused.result["loss"] == 0.5 and reused.result["note"] == "runs/elsewhere"  # not a path under the stage
