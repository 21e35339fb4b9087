"""The transfer experiment end to end at toy size, through the ``rac demo`` command."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from rac_core.cli import app
from rac_core.experiments import load_transfer_config

TINY = {
    "collect": {"episodes": 3, "eval_episodes": 1, "length": 8, "workers": 1},
    "train": {"steps": 2, "batch_size": 2},
    "samples": 1,
    "control": {"episodes": 1, "steps": 2, "planner": {"kind": "cem", "samples": 6, "elites": 2, "iterations": 1, "horizon": 2}},
}


def test_demo_runs_end_to_end_and_a_rerun_reuses_every_stage(tmp_path: Path) -> None:
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    runs = tmp_path / "runs"
    first = CliRunner().invoke(app, ["demo", "--config", str(config), "--runs", str(runs)])
    assert first.exit_code == 0, first.output
    (report,) = [p for p in runs.iterdir() if p.is_dir() and p.name != "stages"]
    assert "RA/RA on franka push" in (runs / "RESULTS.md").read_text()
    results = json.loads((report / "results.json").read_text())
    assert [row["controller"] for row in results["control"]] == ["RA/RA", "VF+State/Pixel"]
    assert all(row["episodes"] == 1 and row["robot"] == "franka" for row in results["control"])
    assert set(results["prediction"]["sequences"]) == {"so101", "franka"}
    assert set(results["models"]) == {"RA", "VF+State"} and all(Path(p).is_file() for p in results["models"].values())
    html = (report / "report.html").read_text()
    assert "data:image/gif;base64," in html and "data:image/png;base64," in html
    assert not re.search(r'src="(?!data:)', html), "the HTML page must embed every image"
    md = (report / "report.md").read_text()
    assert "RA/RA" in md and "VF+State/Pixel" in md and "world PSNR" in md
    for link in re.findall(r"\]\((assets/[^)]+)\)", md):
        assert (report / link).is_file(), link

    second = CliRunner().invoke(app, ["demo", "--config", str(config), "--runs", str(runs)])
    assert second.exit_code == 0, second.output
    newest = max((p for p in runs.iterdir() if p.is_dir() and p.name != "stages"), key=lambda p: p.name)
    assert newest != report
    stages = json.loads((newest / "results.json").read_text())["stages"]
    assert stages and all(stage["reused"] for stage in stages)


def test_controllers_must_use_trained_models() -> None:
    with pytest.raises(ValueError, match=r"world models \['vf'\] that are not in models"):
        load_transfer_config(None, control={"controllers": [{"world_model": "vf", "cost": "pixel"}]})


def test_bad_experiment_configs_name_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"models": ["ra", "svg"], "collect": {"episods": 3}}))
    result = CliRunner().invoke(app, ["experiment", "transfer", "--config", str(bad), "--runs", str(tmp_path)])
    assert result.exit_code == 1
    assert "svg" in result.output and "episods" in result.output
    missing = CliRunner().invoke(app, ["experiment", "transfer", "--config", str(tmp_path / "nope.yaml")])
    assert missing.exit_code == 1 and "nope.yaml" in missing.output


def test_variants_mixes_and_finetuning_add_rows_and_columns(tmp_path: Path) -> None:
    from rac_core.experiments import TransferConfig, run_transfer

    config = TransferConfig.model_validate(
        {
            **TINY,
            "control": None,
            "models": ["ra"],
            "variants": [{"name": "so101-blue", "robot": "so101", "variant": {"name": "blue", "colour": [0.1, 0.2, 0.9, 1.0]}}],
            "mixes": [["so101", "ur5"]],
            "finetune": {"episodes": 5, "steps": 1},
        }
    )
    results = run_transfer(config, tmp_path)
    assert set(results.models) == {"RA", "RA (so101+ur5)", "RA (+5 franka)"}
    assert list(results.prediction["sequences"]) == ["so101", "franka", "so101-blue"]
    assert set(results.prediction["scores"]["world_psnr"]) == set(results.models)
    assert results.control == []
    names = [stage["stage"] for stage in results.stages]
    assert "collect-ur5-train" in names and "collect-franka-train5" in names and "finetune-ra@so101-franka" in names
