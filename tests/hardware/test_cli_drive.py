"""``rac drive`` end to end on the simulated driver, and driver kinds from entry points."""

from __future__ import annotations

import json
from importlib import metadata
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from hardware_fakes import tiny_config
from typer.testing import CliRunner

from rac_core.cli import app
from rac_core.hardware import DriverPluginWarning, SimulatedDriver, UnknownDriverError, driver_kinds, make_driver, registry
from rac_core.protocols import ContractError


@pytest.fixture(scope="module")
def goal_png(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Instance 0's object-only goal, saved 4x larger as a photo would be (``rac drive`` resizes it)."""
    with SimulatedDriver("franka", instance=0) as sim:
        image = sim.goal().images[0].numpy()
    path = tmp_path_factory.mktemp("goal") / "goal.png"
    iio.imwrite(path, image.repeat(4, axis=0).repeat(4, axis=1))
    return path


def entry(name: str, value: str) -> metadata.EntryPoint:
    return metadata.EntryPoint(name=name, value=value, group=registry.ENTRY_POINT_GROUP)


def test_rac_drive_runs_the_simulated_arm(tmp_path: Path, goal_png: Path) -> None:
    out = tmp_path / "drive"
    safety = tmp_path / "safety.yaml"
    safety.write_text("max_translation: 0.025\n")
    args = ["drive", "--config", str(tiny_config(tmp_path)), "--goal", str(goal_png), "--steps", "3", "--out", str(out)]
    result = CliRunner().invoke(app, [*args, "--sim-instance", "0", "--safety", str(safety)])
    assert result.exit_code == 0, result.output
    assert "3 action(s) on SafeDriver(SimulatedDriver) (franka)" in result.output and "end effector moved" in result.output
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "completed" and len(record["sent"]) == 3
    assert all(max(abs(x) for x in a) <= 0.025 + 1e-9 for a in record["sent"])
    assert np.linalg.norm(np.subtract(record["ee_poses"][-1][:2], record["ee_poses"][0][:2])) > 0.005
    assert (out / "run.gif").is_file()


def test_unknown_driver_is_one_line_listing_the_known_ones(tmp_path: Path, goal_png: Path) -> None:
    args = ["drive", "--config", str(tiny_config(tmp_path)), "--goal", str(goal_png), "--steps", "1", "--out", str(tmp_path / "x")]
    result = CliRunner().invoke(app, [*args, "--driver", "ur5_rtde"])
    assert result.exit_code == 1
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert lines[-1].startswith("error: unknown driver kind 'ur5_rtde'; known driver kinds: sim")
    assert not (tmp_path / "x").exists()
    missing = CliRunner().invoke(app, ["drive", "--config", str(tiny_config(tmp_path)), "--goal", str(tmp_path / "no.png"), "--steps", "1", "--out", str(tmp_path / "x")])
    assert missing.exit_code == 1 and "no.png: no such file" in missing.output


def test_plugin_drivers_come_from_entry_points(tmp_path: Path, goal_png: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    installed = metadata.entry_points

    def with_lab_driver(**selection):
        if selection.get("group") == registry.ENTRY_POINT_GROUP:
            return [entry("lab_sim", "rac_core.hardware.sim_driver:SimulatedDriver"), entry("broken", "no_such_lab_module:make")]
        return installed(**selection)

    monkeypatch.setattr(metadata, "entry_points", with_lab_driver)
    options = tmp_path / "lab.yaml"
    options.write_text("robot: franka\ninstance: 0\n")
    args = ["drive", "--config", str(tiny_config(tmp_path)), "--goal", str(goal_png), "--steps", "1", "--out", str(tmp_path / "lab")]
    result = CliRunner().invoke(app, [*args, "--driver", "lab_sim", "--driver-config", str(options)])
    assert result.exit_code == 0, result.output
    assert "warning: skipped driver 'broken'" in result.output and "ModuleNotFoundError" in result.output
    assert json.loads((tmp_path / "lab" / "run.json").read_text())["status"] == "completed"
    sim_only = CliRunner().invoke(app, [*args, "--driver", "lab_sim", "--sim-robot", "franka"])
    assert sim_only.exit_code == 1 and "--sim-robot apply to --driver sim only" in sim_only.output


def test_broken_entry_points_are_named_and_skipped() -> None:
    found = [
        entry("good", "rac_core.hardware.sim_driver:SimulatedDriver"),
        entry("good", "rac_core.hardware.sim_driver:SimulatedDriver"),  # an editable and a regular install
        entry("missing", "no_such_lab_module:make"),
        entry("constant", "math:pi"),
        entry("sim", "math:floor"),
        entry("twice", "math:floor"),
        entry("twice", "math:ceil"),
        entry("nodriver", "builtins:dict"),
    ]
    with pytest.warns(DriverPluginWarning) as caught:
        kinds = driver_kinds(found)
    assert sorted(kinds.factories) == ["good", "nodriver", "sim"]
    problems = "\n".join(str(w.message) for w in caught)
    assert "driver 'missing'" in problems and "failed to load: ModuleNotFoundError" in problems
    assert "driver 'constant'" in problems and "not a factory" in problems
    assert "'sim' is a built-in driver kind" in problems
    assert "driver 'twice'" in problems and "none is used" in problems
    with pytest.raises(ContractError, match=r"driver 'nodriver' .* returned a dict, not a RobotDriver: it lacks \['spec', 'cameras'"):
        make_driver("nodriver", kinds)
    with pytest.raises(UnknownDriverError, match=r"known driver kinds: good, nodriver, sim \(4 broken entry point\(s\) skipped\)"):
        make_driver("missing", kinds)
