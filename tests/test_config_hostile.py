"""Hostile and broken config input: safe YAML reading, bounded messages, and validation that catches
what would otherwise fail at build or run time."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from rac_core import yaml_files
from rac_core.camera import Camera
from rac_core.config import CameraConfig, ConfigError, load_config
from rac_core.registry import ComponentConfig, Registration, Registry
from rac_core.validation import QUOTE_CHARS, SEED_MAX, quote
from rac_core.world_models.static import StaticWorldConfig, StaticWorldModel
from rac_core.yaml_files import (
    YAML_MAX_BYTES,
    YAML_MAX_DEPTH,
    YAML_MAX_VALUES,
    YAMLFileError,
    read_yaml,
    read_yaml_mapping,
)

HOSTILE = Path(__file__).parent / "fixtures" / "hostile"


def _alias_bomb_text(levels: int) -> str:
    lines = ["a0: &a0 [" + ", ".join(["lol"] * 9) + "]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, levels)]
    return "\n".join(lines) + "\n"


def _unused(config, context):  # configs are validated, never built, in these tests
    raise AssertionError("not built")


@pytest.fixture()
def registry() -> Registry:
    reg = Registry()
    for component, name in [("robot", "arm"), ("cost", "pix"), ("planner", "search")]:
        reg.add(Registration(component, name, ComponentConfig, _unused, f"{name} for tests", "tests"))
    reg.add(Registration("world_model", "static", StaticWorldConfig, StaticWorldModel.from_config, "static for tests", "tests"))
    return reg


GOOD = {"robot": "arm", "world_model": "static", "cost": "pix", "planner": "search"}


def problems(exc: pytest.ExceptionInfo[ConfigError]) -> dict[str, str]:
    return dict(exc.value.problems)


# ------------------------------------------------------------------------------------ YAML files


def test_alias_bomb_is_refused_before_it_expands(registry: Registry) -> None:
    path = HOSTILE / "alias_bomb.yaml"
    with pytest.raises(YAMLFileError, match=f"more than the limit of {YAML_MAX_VALUES:,} values") as exc:
        read_yaml(path, "config file")
    assert str(path) in str(exc.value) and "alias" in str(exc.value)
    with pytest.raises(ConfigError) as config_exc:
        load_config(path, registry)
    assert config_exc.value.source == str(path)
    assert len(str(config_exc.value)) < 500


@pytest.mark.parametrize("libyaml", [True, False], ids=["libyaml", "pure-python"])
@pytest.mark.parametrize(
    ("text", "message"),
    [
        (_alias_bomb_text(9), f"more than the limit of {YAML_MAX_VALUES:,} values"),
        (_alias_bomb_text(6), f"more than the limit of {YAML_MAX_VALUES:,} values"),
        ("loop: &loop [1, *loop]\n", "refers to a value that contains it"),
        ("deep: " + "[" * (YAML_MAX_DEPTH + 1) + "]" * (YAML_MAX_DEPTH + 1) + "\n", f"deeper than the limit of {YAML_MAX_DEPTH} levels"),
    ],
    ids=["bomb-9", "bomb-6", "recursive", "deep"],
)
def test_both_parsers_enforce_the_limits(libyaml: bool, text: str, message: str) -> None:
    if libyaml and not __import__("yaml").__with_libyaml__:
        pytest.skip("PyYAML was built without libyaml")
    loader = yaml_files._bounded_loader(libyaml)(text)
    try:
        with pytest.raises(yaml_files._YAMLLimitError, match=message):
            loader.get_single_data()
    finally:
        loader.dispose()


def test_values_below_the_limits_and_shared_anchors_still_load(tmp_path: Path) -> None:
    path = tmp_path / "ok.yaml"
    path.write_text(_alias_bomb_text(4) + "base: &b {x: 1}\nmerged: {<<: *b, y: 2}\n")  # 4 levels: 7381 values
    data = read_yaml_mapping(path, "config")
    assert data["a3"][8][8][8] == ["lol"] * 9 and data["merged"] == {"x": 1, "y": 2}
    nested = tmp_path / "nested.yaml"
    nested.write_text("x: " + "[" * (YAML_MAX_DEPTH - 1) + "]" * (YAML_MAX_DEPTH - 1) + "\n")  # the mapping is a level
    assert read_yaml(nested) is not None


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("recursive_alias.yaml", r"alias \*loop at line 3, column \d+ refers to a value that contains it"),
        ("deep_nesting.yaml", f"nested deeper than the limit of {YAML_MAX_DEPTH} levels at line 3"),
        ("bad_syntax.yaml", r"not valid YAML at line 2, column \d+: did not find expected ',' or '}'"),
        ("not_utf8.yaml", r"not UTF-8 text: byte 0xe9 at offset 51 \(line 3\)"),
    ],
)
def test_hostile_files_are_refused_naming_file_and_reason(name: str, message: str, registry: Registry) -> None:
    path = HOSTILE / name
    with pytest.raises(YAMLFileError, match=message) as exc:
        read_yaml(path, "config file")
    assert exc.value.path == path and str(exc.value).startswith(f"{path}: ")
    with pytest.raises(ConfigError, match=message) as config_exc:
        load_config(path, registry)
    assert config_exc.value.source == str(path)


def test_a_large_file_is_refused_by_its_size(tmp_path: Path, registry: Registry) -> None:
    path = tmp_path / "huge.yaml"
    with path.open("wb") as f:  # one 50 MB list
        f.write(b"x: [")
        chunk = b"1, " * 100_000
        for _ in range(50_000_000 // len(chunk)):
            f.write(chunk)
        f.write(b"1]\n")
    size = path.stat().st_size
    with pytest.raises(YAMLFileError) as exc:
        read_yaml(path, "config file")
    assert f"{size:,} bytes" in str(exc.value) and f"{YAML_MAX_BYTES:,} bytes" in str(exc.value) and str(path) in str(exc.value)
    with pytest.raises(ConfigError, match="over the limit"):
        load_config(path, registry)


def test_a_long_list_below_the_size_limit_is_refused_by_its_values(tmp_path: Path) -> None:
    path = tmp_path / "long.yaml"
    path.write_text("x: [" + ", ".join(["1"] * (YAML_MAX_VALUES + 10)) + "]\n")
    assert path.stat().st_size < YAML_MAX_BYTES
    with pytest.raises(YAMLFileError, match="more than the limit"):
        read_yaml(path)


def test_directories_missing_files_and_devices(tmp_path: Path, registry: Registry) -> None:
    with pytest.raises(YAMLFileError, match="is a directory, not a file"):
        read_yaml(tmp_path, "config file")
    with pytest.raises(ConfigError, match="is a directory, not a file") as exc:
        load_config(tmp_path, registry)
    assert "not found" not in str(exc.value)
    with pytest.raises(FileNotFoundError, match="study config not found: .*nope.yaml"):
        read_yaml(tmp_path / "nope.yaml", "study config")
    if Path("/dev/zero").exists():  # endless: must be refused, not read
        with pytest.raises(YAMLFileError, match="not a regular file"):
            read_yaml("/dev/zero")


def test_empty_files_and_values_pyyaml_cannot_build(tmp_path: Path) -> None:
    empty = HOSTILE / "empty.yaml"
    assert read_yaml(empty) is None and read_yaml_mapping(empty, "config") == {}
    with pytest.raises(YAMLFileError, match=r"study config is empty; write the fields you want, or \{\} for the defaults"):
        read_yaml_mapping(empty, "study config", allow_empty=False)
    path = tmp_path / "c.yaml"
    for text, message in [
        ("[1, 2]\n", "expected a mapping of fields at the top level of the config, got list"),
        ("when: 2024-13-01\n", "not valid YAML: month must be in 1..12"),
        ("run: !!python/object/apply:os.system [ls]\n", "not valid YAML at line 1, column 6: could not determine a constructor"),
        ("a: 1\n---\nb: 2\n", r"but found another document \(expected a single document in the stream\)"),
        ("a: \x00\n", "not valid YAML: unacceptable character"),
    ]:
        path.write_text(text)
        with pytest.raises(YAMLFileError, match=message):
            read_yaml_mapping(path, "config")


def test_the_cli_refuses_an_alias_bomb_quickly() -> None:
    rac = Path(sys.executable).with_name("rac")
    if not rac.exists():
        pytest.skip("the rac command is not installed beside this Python")
    path = HOSTILE / "alias_bomb.yaml"
    result = subprocess.run([str(rac), "config", "validate", str(path)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 1
    output = " ".join((result.stdout + result.stderr).split())  # the console may wrap lines
    assert "alias_bomb.yaml" in output and "values" in output
    assert len(result.stdout + result.stderr) < 2000


# ---------------------------------------------------------------------------------- messages


def test_quote_is_bounded_even_for_shared_structures() -> None:
    bomb: object = ["lol"] * 9
    for _ in range(8):  # 9**9 strings if walked in full
        bomb = [bomb] * 9
    for value in (bomb, "x" * 10_000, list(range(100_000)), {"k" * 500: 1}):
        assert len(quote(value)) <= QUOTE_CHARS
    assert quote(0.5) == "0.5" and quote("cpu") == "'cpu'"
    assert "..." in quote("y" * 200) and quote(list(range(100))).endswith("...]")

    class Broken:
        def __repr__(self) -> str:
            raise RuntimeError("no repr")

    assert quote(Broken()).startswith("<Broken")  # the message survives a failing repr


def test_validation_messages_quote_inputs_in_bounded_length(registry: Registry) -> None:
    bomb: object = ["lol"] * 9
    for _ in range(8):
        bomb = [bomb] * 9
    with pytest.raises(ConfigError) as exc:
        load_config({**GOOD, "a8": bomb, "cameras": [{"name": "n" * 5000, "eye": ["x" * 5000, 0, 0]}]}, registry)
    found = problems(exc)
    assert "a8" in found and "Extra inputs are not permitted" in found["a8"]
    assert "cameras.0.eye.0" in found and "cameras.0.name" in found
    assert all(len(message) < 300 for message in found.values())


# ---------------------------------------------------------------------------- controller fields


@pytest.mark.parametrize(
    ("fields", "path"),
    [
        ({"action": {"low": [-math.inf, -0.05], "high": [0.05, 0.05]}}, "action.low.0"),
        ({"action": {"low": [-0.05, -0.05], "high": [0.05, math.nan]}}, "action.high.1"),
        ({"device": "banana"}, "device"),
        ({"device": "cuda:-1"}, "device"),
        ({"seed": 2**70}, "seed"),
        ({"seed": SEED_MAX + 1}, "seed"),
        ({"seed": -1}, "seed"),
        ({"cameras": [{"eye": [math.nan, 0.0, 0.5]}]}, "cameras.0.eye.0"),
        ({"cameras": [{"target": [0.0, math.inf, 0.0]}]}, "cameras.0.target.1"),
        ({"cameras": [{"eye": [0.1, 0.2, 0.3], "target": [0.1, 0.2, 0.3]}]}, "cameras.0"),
        ({"cameras": [{"eye": [0.1, 0.2, 0.3], "target": [0.1, 0.2, 0.3005]}]}, "cameras.0"),
        ({"cameras": [{"eye": [0.0, 0.0, 1.0], "target": [0.0, 0.0, 0.0]}]}, "cameras.0"),
        ({"cameras": [{"eye": None}]}, "cameras.0"),
        ({"cameras": [{"width": 100_000}]}, "cameras.0.width"),
        ({"cameras": [{"height": 4097}]}, "cameras.0.height"),
        ({"cameras": [{"name": "front"}, {"name": "front", "eye": [0.0, 0.7, 0.5]}]}, "cameras"),
    ],
)
def test_validation_refuses_what_would_fail_later(fields: dict, path: str, registry: Registry) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config({**GOOD, **fields}, registry)
    assert path in problems(exc), problems(exc)


def test_valid_devices_pass_without_the_hardware(registry: Registry) -> None:
    for device in ("cpu", "cuda", "cuda:1", "mps"):
        assert load_config({**GOOD, "device": device}, registry).device == device
    assert load_config({**GOOD, "seed": SEED_MAX}, registry).seed == SEED_MAX


def test_too_close_eye_and_target_are_named() -> None:
    with pytest.raises(ValidationError, match="must be at least 1 mm apart"):
        CameraConfig(eye=(0.1, 0.2, 0.3), target=(0.1, 0.2, 0.3))
    with pytest.raises(ValidationError, match="parallel to up"):
        CameraConfig(eye=(0.0, 0.0, 1.0), target=(0.0, 0.0, 0.0))


def _camera_file(tmp_path: Path, **changes: object) -> Path:
    data = Camera.look_at("front", (0.6, 0.0, 0.5), (0.0, 0.0, 0.0), 45.0, 64, 48).to_dict()
    data.update(changes)
    path = tmp_path / "front.json"
    path.write_text(json.dumps(data))
    return path


def test_camera_files_are_loaded_when_validated(tmp_path: Path, registry: Registry) -> None:
    good = _camera_file(tmp_path)
    config = load_config({**GOOD, "cameras": [{"file": str(good), "width": 32, "height": 24}]}, registry)
    assert config.cameras[0].to_camera().width == 32

    K = np.array(Camera.load(good).K)
    cases = [
        (tmp_path / "missing.json", "no such file"),
        (tmp_path, "is a directory, not a file"),
    ]
    for focal, message in [(0.0, "fx, fy > 0"), (-50.0, "fx, fy > 0"), (math.nan, "finite")]:
        bad_K = K.copy()
        bad_K[0, 0] = focal
        folder = tmp_path / f"focal{focal}"
        folder.mkdir()
        cases.append((_camera_file(folder, K=bad_K.tolist()), message))
    for file, message in cases:
        with pytest.raises(ConfigError) as exc:
            load_config({**GOOD, "cameras": [{"file": str(file)}]}, registry)
        assert message in problems(exc)["cameras.0.file"] and str(file) in problems(exc)["cameras.0.file"]


# ------------------------------------------------------------------------- scene and training


def test_scene_config_refuses_non_finite_and_absurd_values() -> None:
    from rac_core.sim.scene import SceneConfig

    for fields, field in [
        ({"objects": [{"mass": math.inf}]}, "objects.0.mass"),
        ({"objects": [{"friction": math.nan}]}, "objects.0.friction"),
        ({"objects": [{"size": [0.02, math.nan, 0.02]}]}, "objects.0.size.1"),
        ({"objects": [{"rgba": [0.5, 0.5, 0.5, math.nan]}]}, "objects.0.rgba.3"),
        ({"platform": {"position": [math.inf, 0.0]}}, "platform.position.0"),
        ({"table_size": [1e9, 0.5]}, "table_size.0"),
        ({"grip_force": math.inf}, "grip_force"),
        ({"robot_friction": math.nan}, "robot_friction"),
        ({"cameras": [{"name": "a"}, {"name": "a", "eye": [0.0, 0.7, 0.5]}]}, "cameras"),
    ]:
        with pytest.raises(ValidationError) as exc:
            SceneConfig.model_validate(fields)
        assert field in [".".join(map(str, e["loc"])) for e in exc.value.errors()], (fields, exc.value)


def test_train_config_refuses_what_would_fail_in_training() -> None:
    import torch

    from rac_core.training import TrainConfig
    from rac_core.training.trainer import MAX_STEPS, step_seed
    from rac_core.validation import SEED_MAX

    for fields, field in [
        ({"seed": 2**70}, "seed"),
        ({"seed": SEED_MAX + 1}, "seed"),
        ({"seed": -1}, "seed"),
        ({"device": "banana"}, "device"),
        ({"lr": math.inf}, "lr"),
        ({"schedule_k": math.nan}, "schedule_k"),
        ({"kl_weight": math.inf}, "kl_weight"),
        ({"dataset_weights": [1.0, math.nan]}, "dataset_weights.1"),
        ({"batch_size": 10**9}, "batch_size"),
        ({"steps": 10**12}, "steps"),
    ]:
        with pytest.raises(ValidationError) as exc:
            TrainConfig.model_validate(fields)
        assert field in [".".join(map(str, e["loc"])) for e in exc.value.errors()], (fields, exc.value)
    # The largest seed keeps the per-step noise seed of training within torch's range ...
    torch.Generator().manual_seed(step_seed(SEED_MAX, 1023, MAX_STEPS))
    assert TrainConfig(seed=SEED_MAX).seed == SEED_MAX
    # ... and small seeds keep the noise of runs made before the wrap-around existed.
    assert step_seed(7, 1, 300) == (7 * 1_000_003 + 1) * 1_000_000_007 + 300
