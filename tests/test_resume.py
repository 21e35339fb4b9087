"""One resume rule: a run continues only with the settings it started with."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from rac_core.cli import app
from rac_core.resume import RUN_FILE, ResumeError, changed_settings, claim_folder

REPO = Path(__file__).resolve().parents[1]


def test_changed_settings_names_each_difference() -> None:
    old = {"lr": 1e-3, "steps": 10, "costs": {"ra": {"w": 1}, "pixel": {}}, "gone": 1}
    new = {"lr": 3e-4, "steps": 20, "costs": {"ra": {"w": 2}, "extra": {}}, "added": 2}
    assert changed_settings(old, new, free={"steps"}, open_keys={"costs"}) == [
        "added: None -> 2",
        "costs.ra: {'w': 1} -> {'w': 2}",
        "gone: 1 -> None",
        "lr: 0.001 -> 0.0003",
    ]
    assert changed_settings(old, old) == []


def test_claim_folder_records_resumes_and_refuses(tmp_path: Path) -> None:
    first = claim_folder(tmp_path / "run", {"a": (1, 2), "n": 3, "parts": {"x": 1}}, "a run", free={"n"}, open_keys={"parts"})
    assert first == {"a": [1, 2], "n": 3, "parts": {"x": 1}}
    again = claim_folder(tmp_path / "run", {"a": [1, 2], "n": 9, "parts": {"y": 2}}, "a run", free={"n"}, open_keys={"parts"})
    assert again["parts"] == {"x": 1, "y": 2} and again["n"] == 9
    assert json.loads((tmp_path / "run" / RUN_FILE).read_text()) == again
    with pytest.raises(ResumeError, match=r"holds a run with other settings \(a: \[1, 2\] -> \[1, 3\]\)"):
        claim_folder(tmp_path / "run", {"a": [1, 3], "n": 9, "parts": {}}, "a run", free={"n"}, open_keys={"parts"})


def test_rac_control_refuses_to_resume_with_another_controller(tmp_path: Path) -> None:
    config = yaml.safe_load((REPO / "configs" / "push_franka.yaml").read_text())
    config["planner"] = {"kind": "cem", "samples": 4, "elites": 2, "iterations": 1, "horizon": 2}
    first, second = tmp_path / "a.yaml", tmp_path / "b.yaml"
    first.write_text(yaml.safe_dump(config))
    config["cost"]["ee_weight"] = 0.5
    second.write_text(yaml.safe_dump(config))
    out = tmp_path / "episodes"
    args = ["control", "--episodes", "1", "--no-gifs", "--out", str(out), "--config"]
    assert CliRunner().invoke(app, [*args, str(first)]).exit_code == 0
    refused = CliRunner().invoke(app, [*args, str(second)])
    assert refused.exit_code == 1 and "other settings" in refused.output and "controller" in refused.output
    assert sorted(p.name for p in out.glob("episode-*.json")) == ["episode-00000.json"], "nothing of the refused run is written"
    more = CliRunner().invoke(app, [*[a if a != "1" else "2" for a in args], str(first)])
    assert more.exit_code == 0 and len(list(out.glob("episode-*.json"))) == 2, "the same controller resumes with more episodes"
