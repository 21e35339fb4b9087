"""Two-step config validation, its error messages, and the JSON schema."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pydantic import Field
from typer.testing import CliRunner

from rac_core.config import ConfigError, ControllerConfig, config_schema, load_config
from rac_core.registry import ComponentConfig, Registration, Registry
from rac_core.world_models.static import StaticWorldConfig, StaticWorldModel


class ArmConfig(ComponentConfig):
    kind: str = "arm"
    speed: float = 1.0


class GripperArmConfig(ComponentConfig):
    kind: str = "gripper_arm"
    fingers: int = Field(2, ge=1)


class PixelConfig(ComponentConfig):
    kind: str = "pix"
    weight: float = 1.0


class SearchConfig(ComponentConfig):
    kind: str = "search"
    samples: int = Field(300, ge=1)
    horizon: int = Field(5, ge=1)


def _unused(config, context):  # configs are validated, never built, in these tests
    raise AssertionError("not built")


@pytest.fixture()
def registry() -> Registry:
    reg = Registry()
    for component, name, model, factory in [
        ("robot", "arm", ArmConfig, _unused),
        ("robot", "gripper_arm", GripperArmConfig, _unused),
        ("world_model", "static", StaticWorldConfig, StaticWorldModel.from_config),
        ("cost", "pix", PixelConfig, _unused),
        ("planner", "search", SearchConfig, _unused),
    ]:
        reg.add(Registration(component, name, model, factory, f"{name} for tests", "tests"))
    return reg


GOOD = {
    "robot": {"kind": "arm", "speed": 2.0},
    "world_model": {"kind": "static"},
    "cost": "pix",
    "planner": {"kind": "search", "samples": 100},
    "cameras": [{"name": "front", "eye": [0.7, 0.0, 0.5]}],
}


def problems(exc: pytest.ExceptionInfo[ConfigError]) -> dict[str, str]:
    return dict(exc.value.problems)


def test_valid_config_validates_each_section_with_its_kind(registry: Registry) -> None:
    cfg = load_config(GOOD, registry)
    assert isinstance(cfg.robot, ArmConfig) and cfg.robot.speed == 2.0
    assert isinstance(cfg.cost, PixelConfig), "a bare string is shorthand for {kind: ...}"
    assert isinstance(cfg.planner, SearchConfig) and cfg.planner.samples == 100 and cfg.planner.horizon == 5
    assert cfg.cameras[0].width == 64 and cfg.cameras[0].height == 48
    dumped = cfg.model_dump()
    assert dumped["robot"] == {"kind": "arm", "speed": 2.0}, "subclass fields must survive serialisation"
    assert load_config(cfg, registry) is cfg


def test_unknown_kind_lists_installed_kinds(registry: Registry) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config({**GOOD, "robot": {"kind": "armm"}}, registry)
    message = problems(exc)["robot.kind"]
    assert "'armm'" in message and "arm, gripper_arm" in message


def test_misspelled_field_is_named(registry: Registry) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config({**GOOD, "planner": {"kind": "search", "sampels": 10}}, registry)
    assert list(problems(exc)) == ["planner.sampels"]
    assert "Extra inputs are not permitted" in str(exc.value)


def test_wrong_type_names_field_and_value(registry: Registry) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config({**GOOD, "robot": {"kind": "arm", "speed": "fast"}}, registry)
    assert "robot.speed" in problems(exc)
    assert "'fast'" in problems(exc)["robot.speed"]


def test_every_problem_is_reported_at_once(registry: Registry) -> None:
    bad = {**GOOD, "cost": {"kind": "pix", "weight": "x"}, "planner": {"kind": "search", "horizon": 0}, "devise": "cpu"}
    with pytest.raises(ConfigError) as exc:
        load_config(bad, registry)
    assert set(problems(exc)) == {"cost.weight", "planner.horizon", "devise"}
    assert "3 problems" in str(exc.value)


def test_missing_section_and_missing_kind(registry: Registry) -> None:
    data = {k: v for k, v in GOOD.items() if k != "planner"}
    data["cost"] = {"weight": 1.0}
    with pytest.raises(ConfigError) as exc:
        load_config(data, registry)
    assert "installed planner kinds: search" in problems(exc)["planner"]
    assert "must name its kind" in problems(exc)["cost.kind"]


def test_top_level_fields_are_validated(registry: Registry) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config({**GOOD, "action": {"low": [0.1, -0.1], "high": [0.05, 0.1]}, "cameras": []}, registry)
    found = problems(exc)
    assert "low must not exceed high" in found["action"] and "[0]" in found["action"]
    assert "cameras" in found


def test_equal_bounds_hold_a_dimension_fixed(registry: Registry) -> None:
    held = {"low": [-0.03, -0.03, -0.03, 0.0, 1.0], "high": [0.03, 0.03, 0.03, 0.0, 1.0]}
    config = load_config({**GOOD, "action": held}, registry)
    assert config.action.dim == 5 and config.action.low[3:] == config.action.high[3:] == (0.0, 1.0)


def test_missing_file_and_bad_yaml(tmp_path: Path, registry: Registry) -> None:
    with pytest.raises(ConfigError, match="config file not found: .*nope.yaml"):
        load_config(tmp_path / "nope.yaml", registry)
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: {kind: arm\n")
    with pytest.raises(ConfigError, match=r"(?s)bad.yaml.*not valid YAML at line 2, column 1"):
        load_config(bad, registry)
    scalar = tmp_path / "scalar.yaml"
    scalar.write_text("42\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_config(scalar, registry)


def test_yaml_file_round_trip(tmp_path: Path, registry: Registry) -> None:
    import yaml

    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(GOOD))
    assert load_config(path, registry) == load_config(GOOD, registry)


def test_schema_has_every_installed_kind(registry: Registry) -> None:
    schema = config_schema(registry)
    text = json.dumps(schema)
    for name in ("arm", "gripper_arm", "static", "pix", "search"):
        assert f'"const": "{name}"' in text
    assert schema["properties"]["robot"]["discriminator"]["propertyName"] == "kind"
    assert set(schema["required"]) >= {"robot", "world_model", "cost", "planner"}


def test_cli_validate_reports_problems(tmp_path: Path) -> None:
    from rac_core.cli import app

    path = tmp_path / "c.yaml"
    path.write_text("robot: {kind: no_such_robot}\n")
    result = CliRunner().invoke(app, ["config", "validate", str(path)])
    assert result.exit_code == 1
    assert "robot.kind" in result.output and "no_such_robot" in result.output
    result = CliRunner().invoke(app, ["config", "validate", str(tmp_path / "missing.yaml")])
    assert result.exit_code == 1 and "config file not found" in result.output


def test_cli_schema_writes_json(tmp_path: Path) -> None:
    from rac_core.cli import app

    out = tmp_path / "schema.json"
    result = CliRunner().invoke(app, ["config", "schema", "--out", str(out)])
    assert result.exit_code == 0, result.output
    schema = json.loads(out.read_text())
    assert schema["title"] == "ControllerConfig"
    assert ControllerConfig.model_fields.keys() <= schema["properties"].keys()
