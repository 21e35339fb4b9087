"""Grasp measurement for any gripper, and a clear refusal for robots that cannot grasp."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from rac_core.build import registered_spec
from rac_core.cli import app
from rac_core.sim.env import TabletopEnv
from rac_core.sim.grasp import GripperError, measure_grasp, require_gripper
from rac_core.sim.pick_place_data import PickPlaceEpisodes
from rac_core.sim.scripted import ScriptedPickPlace
from rac_core.sim.tasks import PickPlaceTask

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("robot", ["ur5"])
def test_a_robot_without_a_gripper_is_refused_by_name(robot: str) -> None:
    spec, variant = registered_spec(robot)
    with pytest.raises(GripperError, match=f"robot '{robot}' has no gripper .*gripper_joints is empty"):
        require_gripper(spec)
    task = PickPlaceTask()
    env = TabletopEnv(spec, task.scene(), variant)
    try:
        with pytest.raises(GripperError, match=f"'{robot}' has no gripper"):
            measure_grasp(env)
        with pytest.raises(GripperError, match=f"'{robot}' has no gripper"):
            task.reset(env, task.sample(0))
    finally:
        env.close()
    with pytest.raises(GripperError, match=f"'{robot}' has no gripper"):
        PickPlaceEpisodes(spec)  # refused before any worker starts


def test_a_gripper_that_never_closes_is_refused() -> None:
    spec, _ = registered_spec("so101")
    stuck = dataclasses.replace(spec, gripper_closed=spec.gripper_open)
    with pytest.raises(GripperError, match=r"'so101': gripper_open and gripper_closed are the same \(\[1.0\]\)"):
        require_gripper(stuck)


def test_a_gripper_that_cannot_hold_the_block_is_refused() -> None:
    """Closing no further than the open position leaves the block on the table: the lift check
    refuses it, naming each free stretch it tried and how far the block rose."""
    spec, variant = registered_spec("franka")
    barely = dataclasses.replace(spec, gripper_closed=tuple(0.9 * np.asarray(spec.gripper_open)))
    env = TabletopEnv(barely, PickPlaceTask().scene(), variant)
    try:
        with pytest.raises(GripperError, match=r"robot 'franka' cannot lift object 0 .*rose"):
            measure_grasp(env)
    finally:
        env.close()


@pytest.mark.parametrize("robot", ["franka", "so101", "z1", "kinova"])
def test_parallel_and_single_jaw_grippers_lift_the_block(robot: str) -> None:
    """The Panda (two sliding fingers), the SO-101 (a jaw that swings above the block when open),
    the Z1 (a damped jaw, tool point set by ee_offset) and the Kinova (two fingers that curl down
    and in, unfrozen from fixed joints): the measured grasp drives the scripted pick-and-place to
    lift and place the block."""
    spec, variant = registered_spec(robot)
    task = PickPlaceTask()
    env = TabletopEnv(spec, task.scene(), variant)
    try:
        grasp = task.grasp(env)
        assert abs(grasp.hold) < 0.03 and abs(grasp.approach - grasp.hold) <= 0.02
        instance = task.sample(3)
        obs = task.reset(env, instance)
        script, heights = ScriptedPickPlace(task, env, instance), []
        for t in range(task.config.steps):
            obs = env.step(script.action(t, obs))
            heights.append(obs.object_poses[0, 2])
        assert max(heights) > task.config.block.half_height + 0.05, f"{robot}: the block was not lifted"
        assert task.success(obs, instance), f"{robot}: {task.distance(obs, instance):.3f} m from the goal"
    finally:
        env.close()


def test_rac_control_pick_place_on_a_gripperless_robot_is_one_line_error(tmp_path: Path) -> None:
    config = yaml.safe_load((REPO / "configs" / "push_franka.yaml").read_text())
    config["robot"] = {"kind": "ur5"}
    config["world_model"] = {"kind": "static", "action_dim": 5}
    config["action"] = {"low": [-0.03] * 3 + [-0.4, 0.0], "high": [0.03] * 3 + [0.4, 1.0]}
    path = tmp_path / "ur5_pick.yaml"
    path.write_text(yaml.safe_dump(config))
    result = CliRunner().invoke(app, ["control", "--config", str(path), "--task", "pick_place", "--episodes", "1", "--out", str(tmp_path / "out")])
    assert result.exit_code == 1, result.output
    assert "robot 'ur5' has no gripper" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_transfer_config_with_pick_and_place_on_a_gripperless_robot_fails_validation() -> None:
    from rac_core.experiments import load_transfer_config

    with pytest.raises(ValueError, match=r"pick_place.robots.*robot 'ur5' has no gripper"):
        load_transfer_config(None, targets=["ur5"], control=None, pick_place={"episodes": 2})
    with pytest.raises(ValueError, match=r"source.*robot 'ur5' has no gripper"):
        load_transfer_config(None, source=["ur5"], targets=["franka"], control=None, pick_place={"episodes": 2})
