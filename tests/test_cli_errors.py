"""The `rac` command's one error path: user errors as one markup-safe line, bugs with their traceback."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import typer
from typer.testing import CliRunner

from rac_core import cli
from rac_core.cli import app, user_errors
from rac_core.protocols import ContractError

CONFIG = """\
robot: {kind: franka}
world_model: {kind: static}
cost: {kind: pixel}
planner: {kind: cem, samples: 8, elites: 2, iterations: 1, horizon: 2}
"""


def invoke(*args: str, env: dict[str, str] | None = None):
    return CliRunner().invoke(app, list(args), env={"RAC_DEBUG": "", **(env or {})})


def assert_one_line_error(result, code: int = 1) -> str:
    assert result.exit_code == code, result.output
    assert isinstance(result.exception, SystemExit), repr(result.exception)  # not a bug's traceback
    output = "".join(line for line in result.output.splitlines(keepends=True) if not line.startswith("torch threads:"))
    assert output.startswith("error: "), result.output
    return output


def test_every_command_goes_through_the_error_path() -> None:
    def commands(group: typer.Typer):
        yield from (c.callback for c in group.registered_commands)
        for sub in group.registered_groups:
            yield from commands(sub.typer_instance)

    callbacks = list(commands(app))
    assert len(callbacks) >= 12
    assert all(getattr(c, "__wrapped__", None) is not None and c.__name__ == c.__wrapped__.__name__ for c in callbacks)
    assert all(getattr(c, "handles_user_errors", False) for c in callbacks)


def test_a_missing_checkpoint_is_one_line(tmp_path: Path) -> None:
    result = invoke("finetune", str(tmp_path / "nope.pt"), "--data", str(tmp_path), "--out", str(tmp_path / "run"))
    assert "checkpoint not found" in assert_one_line_error(result) and "nope.pt" in result.output


def test_debug_flag_and_env_var_keep_the_traceback(tmp_path: Path) -> None:
    from rac_core.world_models.checkpoints import CheckpointError

    for args, env in ((["--debug"], {}), ([], {"RAC_DEBUG": "1"})):
        result = invoke(*args, "finetune", str(tmp_path / "nope.pt"), "--data", str(tmp_path), "--out", str(tmp_path / "r"), env=env)
        assert result.exit_code != 0
        assert isinstance(result.exception, CheckpointError)


def test_paths_and_messages_with_brackets_print_verbatim(tmp_path: Path) -> None:
    folder = tmp_path / "[red]" / "[" / "x]"  # "[/x]" once crashed rich's markup parser
    folder.mkdir(parents=True)
    config = folder / "c.yaml"
    config.write_text(CONFIG)
    result = invoke("config", "validate", str(config))
    assert result.exit_code == 0, result.output
    assert str(config) in result.output.replace("\n", "")

    points = tmp_path / "points.csv"
    points.write_text("x,y,z,u,v\n" + "".join(f"{i * 0.01},{i * 0.02},0.1,{i},{2 * i}\n" for i in range(8)))
    intrinsics = tmp_path / "intrinsics.json"
    intrinsics.write_text(json.dumps({"K": [[-1, 0, 32], [0, 50, 24], [0, 0, 1]], "width": 64, "height": 48}))
    result = invoke("calibrate", str(points), "--intrinsics", str(intrinsics), "--out", str(tmp_path / "front.json"))
    assert "[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]" in assert_one_line_error(result).replace("\n", "")


def test_os_errors_name_the_path(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    result = invoke("config", "schema", "--out", str(blocker / "schema.json"))
    output = assert_one_line_error(result).replace("\n", "")
    assert f"{blocker}:" in output and ("Not a directory" in output or "File exists" in output)


def test_an_empty_dataset_folder_is_an_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["dataset", "info", str(tmp_path)])
    assert result.exit_code == 1
    assert f"no dataset shards in {tmp_path}" in result.output.replace("\n", "")


def test_messages_are_bounded() -> None:
    long = ValueError("x" * 100_000)
    message = cli.describe_error(long)
    assert len(message) < 5000 and "more characters" in message


def test_bugs_keep_their_traceback_and_ctrl_c_exits_130(capsys: pytest.CaptureFixture[str]) -> None:
    @user_errors
    def buggy() -> None:
        raise TypeError("a bug")

    with pytest.raises(TypeError):
        buggy()

    @user_errors
    def interrupted() -> None:
        raise KeyboardInterrupt

    with pytest.raises(typer.Exit) as exit_info:
        interrupted()
    assert exit_info.value.exit_code == 130
    assert "interrupted" in capsys.readouterr().err


class ListPlanner:
    """A broken planner plugin: returns a list instead of a tensor."""

    horizon = 2

    def plan(self, objective, bounds):  # noqa: ANN001 - deliberately off-protocol
        return [[0.0, 0.0], [0.0, 0.0]]

    def reset(self) -> None:
        pass


class WrongShapePlanner(ListPlanner):
    def plan(self, objective, bounds):  # noqa: ANN001
        return torch.zeros(2, 3)


@pytest.mark.parametrize("planner", [ListPlanner(), WrongShapePlanner()], ids=["list", "shape"])
def test_a_planner_returning_garbage_is_named(planner, tmp_path: Path) -> None:
    import rac_core
    from rac_core.protocols import Goal, Observation

    controller = rac_core.build({**_config_dict(), "cameras": [{"width": 16, "height": 12}]})
    controller.planner = planner
    state = controller.robot.state_from_joints(controller.robot.kinematics.home.float(), torch.tensor(1.0))
    observation = Observation(images=torch.zeros(1, 12, 16, 3, dtype=torch.uint8), robot_state=state)
    goal = Goal(images=torch.zeros(1, 12, 16, 3, dtype=torch.uint8))
    with pytest.raises(ContractError, match=r"planner 'cem' returned .*expected a (float )?tensor \[T, A\] with A = 2"):
        controller.plan(observation, goal)


def _config_dict() -> dict:
    import yaml

    return yaml.safe_load(CONFIG)


def test_command_line_overrides_are_validated_too(tmp_path: Path) -> None:
    result = invoke("experiment", "transfer", "--runs", str(tmp_path), "--device", "banana")
    output = assert_one_line_error(result).replace("\n", "")
    assert "train.device" in output and "banana" in output
    assert not any(tmp_path.iterdir())  # nothing started


def test_every_yaml_option_is_read_within_limits(tmp_path: Path) -> None:
    bomb = Path(__file__).parent / "fixtures" / "hostile" / "alias_bomb.yaml"
    for args in (
        ["collect", "--episodes", "1", "--out", str(tmp_path / "d"), "--scene", str(bomb)],
        ["collect", "--episodes", "1", "--out", str(tmp_path / "d"), "--variant", str(bomb)],
        ["train", "--data", str(tmp_path), "--out", str(tmp_path / "r"), "--config", str(bomb)],
    ):
        output = assert_one_line_error(invoke(*args)).replace("\n", "")
        assert "alias_bomb.yaml" in output and "limit" in output, args
