"""`rac train`, `rac finetune`, `rac evaluate prediction` and `rac evaluate world-pixels` on a small collected dataset."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from rac_core.cli import app
from rac_core.data import SyntheticEpisodes, collect
from rac_core.training import load_checkpoint


def test_train_resume_and_finetune_from_the_cli(tmp_path: Path) -> None:
    data = tmp_path / "data"
    collect(SyntheticEpisodes(length=8), 4, data, episodes_per_shard=2, workers=1, progress=False)
    run = tmp_path / "run"
    args = ["train", "--data", str(data), "--out", str(run), "--kind", "ra", "--batch-size", "2"]
    tiny = tmp_path / "tiny.yaml"
    tiny.write_text("channels: [8, 8]\ng_dim: 8\nz_dim: 2\npredictor_dim: 8\nlatent_dim: 8\nn_future: 2\n")
    result = CliRunner().invoke(app, [*args, "--steps", "2", "--config", str(tiny)])
    assert result.exit_code == 0, result.output
    assert "ra at step 2" in result.output
    result = CliRunner().invoke(app, [*args, "--steps", "3", "--config", str(tiny)])
    assert result.exit_code == 0 and "at step 3" in result.output, "a rerun resumes the run in the folder"
    assert load_checkpoint(run / "checkpoint.pt").step == 3

    tuned = tmp_path / "tuned"
    result = CliRunner().invoke(app, ["finetune", str(run / "checkpoint.pt"), "--data", str(data), "--out", str(tuned), "--steps", "1", "--batch-size", "2"])
    assert result.exit_code == 0, result.output
    assert "at step 1" in result.output

    table = tmp_path / "table"
    result = CliRunner().invoke(app, ["evaluate", "prediction", "--model", f"ra={run / 'checkpoint.pt'}",
                                      "--model", f"ra_tuned={tuned / 'checkpoint.pt'}", "--data", f"synthetic={data}",
                                      "--out", str(table), "--samples", "2", "--max-sequences", "4"])
    assert result.exit_code == 0, result.output
    assert "| ra | " in result.output and "| ra_tuned | " in result.output and "synthetic" in result.output
    assert (table / "prediction.json").is_file() and (table / "prediction.md").is_file()

    pixels = tmp_path / "pixels"
    result = CliRunner().invoke(app, ["evaluate", "world-pixels", "--model", f"ra={run / 'checkpoint.pt'}", "--data", f"synthetic={data}",
                                      "--out", str(pixels), "--max-sequences", "4", "--margin", "1"])
    assert result.exit_code == 0, result.output
    assert "| ra | " in result.output and "| copy start frame | " in result.output and "synthetic: disoccluded" in result.output and "synthetic: near" in result.output
    saved = json.loads((pixels / "world_pixels.json").read_text())
    assert set(saved["psnr"]) == {"ra", "copy start frame"} and saved["sequences"] == {"synthetic": 4} and saved["margin"] == 1
    # --memory: each robot-aware model scored again, filling uncovered pixels from the episode's memory
    common = ["--memory", "--model", f"ra={run / 'checkpoint.pt'}", "--data", f"synthetic={data}", "--max-sequences", "4"]
    for args in (["world-pixels", *common, "--out", str(tmp_path / "pixels-memory")],
                 ["prediction", *common, "--samples", "1", "--out", str(tmp_path / "table-memory")]):
        result = CliRunner().invoke(app, ["evaluate", *args])
        assert result.exit_code == 0, result.output
        assert "| ra | " in result.output and "| ra+memory | " in result.output

    result = CliRunner().invoke(app, ["train", "--data", str(tmp_path / "missing"), "--out", str(run)])
    assert result.exit_code == 1 and "error" in result.output
