"""The learned robot dynamics P_r: fitting on real MuJoCo episodes, its weights file, the robot model
that uses it, its config field and its command."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from rac_core.build import BuildError, build_component, registered_spec
from rac_core.cli import app
from rac_core.data import ShardWriter, SyntheticEpisodes, read_episode
from rac_core.plugins import get_registry
from rac_core.protocols import RobotModel
from rac_core.registry import BuildContext
from rac_core.robot.arm import ArmRobot, LearnedArmRobot, SimulatedRobot
from rac_core.robot.dynamics_training import DynamicsTrainConfig, evaluate_dynamics, fit_dynamics, read_transitions
from rac_core.robot.learned_dynamics import (
    DynamicsCheckpointError,
    LearnedDynamics,
    TransitionNet,
    load_dynamics,
    save_dynamics,
)
from rac_core.robot.spec import RobotSpec
from rac_core.sim.collection import RandomEpisodes, RandomPolicyConfig
from rac_core.testing import RobotContract
from rac_core.testing.robots import contract_cameras

EPISODES, LENGTH = 8, 8
FIT = DynamicsTrainConfig(steps=150, batch_size=64, horizon=1, val_fraction=0.25)


@pytest.fixture(scope="module", autouse=True)
def one_thread_here() -> Iterator[None]:
    """A tiny network runs fastest on one thread, and stays fast when other jobs share the cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def franka() -> RobotSpec:
    return registered_spec("franka")[0]


@pytest.fixture(scope="module")
def shard(franka: RobotSpec, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real shard of 8 random-policy Franka episodes of 8 frames, recorded in the MuJoCo tabletop."""
    path = tmp_path_factory.mktemp("franka") / "shard-00000.h5"
    maker = RandomEpisodes(franka, policy=RandomPolicyConfig(length=LENGTH))
    with ShardWriter(path) as writer:
        for seed in range(EPISODES):
            writer.add(maker(seed))
    return path


@pytest.fixture(scope="module")
def fitted(franka: RobotSpec, shard: Path) -> LearnedDynamics:
    train, val = read_transitions(shard, franka).split(FIT.val_fraction, FIT.seed)
    return fit_dynamics(franka, train, FIT, val=val, progress=False)[0]


@pytest.fixture(scope="module")
def checkpoint(fitted: LearnedDynamics, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_dynamics(tmp_path_factory.mktemp("weights") / "pr.pt", fitted)


def _untrained(robot: str, joints: tuple[str, ...]) -> LearnedDynamics:
    return LearnedDynamics(TransitionNet(len(joints)), robot=robot, variant="default", joints=joints)


# ---------------------------------------------------------------------------------------------- fitting


def test_reading_the_shard_keeps_every_frame(franka: RobotSpec, shard: Path) -> None:
    data = read_transitions(shard, franka)
    assert data.episodes == EPISODES and tuple(data.joints.shape) == (EPISODES * LENGTH, franka.dof)
    assert len(data.windows(1)) == EPISODES * (LENGTH - 1) and len(data.windows(3)) == EPISODES * (LENGTH - 3)
    train, val = data.split(0.25, 0)
    assert val is not None and train.episodes + val.episodes == EPISODES
    assert not {s for s in train.sources} & {s for s in val.sources}


@pytest.mark.parametrize("horizon", [1, 3])
def test_fitting_reduces_the_loss_and_the_end_effector_error(franka: RobotSpec, shard: Path, horizon: int) -> None:
    data = read_transitions(shard, franka)
    config = FIT.model_copy(update={"horizon": horizon})
    untrained, before = fit_dynamics(franka, data, config.model_copy(update={"steps": 1}), progress=False)
    trained, after = fit_dynamics(franka, data, config, progress=False)
    assert after.loss < 0.5 * before.loss, f"loss {before.loss:.4f} after one step, {after.loss:.4f} after {config.steps}"
    assert after.windows == EPISODES * (LENGTH - horizon)
    error_before, error_after = (evaluate_dynamics(d, franka, data, steps=horizon)[-1] for d in (untrained, trained))
    assert error_after < 0.75 * error_before, (
        f"ee error after {horizon} step(s): {1e3 * error_before:.2f} mm untrained, {1e3 * error_after:.2f} mm trained"
    )
    # The random policy pushes at a fixed height with the gripper closed: named, not hidden.
    assert {"gripper", "gripper command"} <= set(after.constant_inputs)


def test_a_dataset_of_another_robot_or_joint_count_is_refused(franka: RobotSpec, shard: Path, tmp_path: Path) -> None:
    recorded = read_episode(shard, 0)
    for name, make, expected in [
        ("so101.h5", SyntheticEpisodes(robot="so101", joints=5), "robot 'so101'"),
        ("three.h5", SyntheticEpisodes(robot="franka", joints=3), "frames/joints has 3 columns"),
        ("no-joints.h5", lambda seed: replace(recorded, joints=np.full_like(recorded.joints, np.nan)), "episode 0: frames/joints holds NaN"),
    ]:
        with ShardWriter(tmp_path / name) as writer:
            writer.add(make(0))
        with pytest.raises(ValueError, match=expected) as error:
            read_transitions(tmp_path / name, franka)
        assert name in str(error.value)
    with pytest.raises(FileNotFoundError, match="missing"):
        read_transitions(tmp_path / "missing", franka)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no readable episode shards"):
        read_transitions(tmp_path / "empty", franka)


# ---------------------------------------------------------------------------------------------- weights file


def test_weights_round_trip(fitted: LearnedDynamics, checkpoint: Path) -> None:
    loaded = load_dynamics(checkpoint)
    assert (loaded.robot, loaded.variant, loaded.joints, loaded.path) == (fitted.robot, fitted.variant, fitted.joints, checkpoint)
    assert loaded.net.hidden == fitted.net.hidden == (128, 128)
    for key, value in fitted.net.state_dict().items():
        assert torch.equal(loaded.net.state_dict()[key], value), key
    assert float(loaded.net.input_std.min()) > 0 and float(loaded.net.output_std.max()) < 1.0  # statistics travel with the weights
    q, state, action = torch.zeros(3, 7), torch.rand(3, 5), torch.rand(3, 5) * 0.02
    assert torch.equal(loaded.next_joints(q, state, action), fitted.next_joints(q, state, action))
    assert loaded.training["steps"] == FIT.steps and loaded.training["config"]["horizon"] == 1
    assert [p.name for p in checkpoint.parent.iterdir()] == ["pr.pt"]  # no temporary file left behind


def test_a_corrupt_unsafe_or_foreign_file_is_refused(checkpoint: Path, tmp_path: Path) -> None:
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(checkpoint.read_bytes()[:2000])
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(np.random.default_rng(0).bytes(4096))
    unsafe = tmp_path / "unsafe.pt"
    torch.save({"format": "rac-robot-dynamics/1", "robot": Path("x")}, unsafe)  # a pickled class
    foreign = tmp_path / "world-model.pt"
    torch.save({"format": "rac-world-model/1", "kind": "ra"}, foreign)
    lacking = tmp_path / "lacking.pt"
    torch.save({"format": "rac-robot-dynamics/1", "robot": "franka"}, lacking)
    mismatched = tmp_path / "mismatched.pt"
    payload = torch.load(checkpoint, weights_only=True)
    torch.save({**payload, "joints": payload["joints"][:5]}, mismatched)
    cases = {
        tmp_path / "nope.pt": "robot dynamics not found",
        tmp_path: "is a directory",
        truncated: "truncated or corrupt",
        garbage: "cannot read robot dynamics",
        unsafe: "refusing to load",
        foreign: "not a rac robot-dynamics file .*'rac-world-model/1'",
        lacking: "lacks field.*joints",
        mismatched: "do not fit 5 joints",
    }
    for path, message in cases.items():
        with pytest.raises(DynamicsCheckpointError, match=message) as error:
            load_dynamics(path)
        assert str(path) in str(error.value)


# ---------------------------------------------------------------------------------------------- the robot model


def test_learned_robot_rolls_out_like_a_robot_model(franka: RobotSpec, fitted: LearnedDynamics, shard: Path) -> None:
    robot = LearnedArmRobot(franka, fitted)
    analytical = ArmRobot(franka)
    assert isinstance(robot, RobotModel) and isinstance(robot, SimulatedRobot)
    assert (robot.name, robot.dof) == ("franka", 7)
    cameras = contract_cameras()
    start = read_episode(shard, 0)  # where the model has seen the arm: the push height, gripper closed
    state = robot.state_from_joints(torch.from_numpy(start.joints[0]), torch.tensor(1.0))
    actions = torch.zeros(4, 3, 2)
    actions[..., 0] = torch.linspace(-0.02, 0.02, 4)[:, None]
    rollout = robot.rollout(state, actions, cameras)
    shapes = {"ee_pose": (4, 3, 4), "ee_state": (4, 3, 5), "joint_positions": (4, 3, 7), "masks": (4, 3, 2, 48, 64), "reachable": (4, 3)}
    assert {k: tuple(getattr(rollout, k).shape) for k in shapes} == shapes
    assert rollout.masks.dtype == torch.bool and bool(rollout.reachable.all())
    # Everything but the joint step is the analytical robot's: FK, normalisation, masks.
    joints = rollout.joint_positions.reshape(-1, 7).double()
    fk = analytical.kinematics.ee_xyzyaw(joints).reshape(4, 3, 4).float()
    assert torch.allclose(rollout.ee_pose, fk, atol=1e-6)
    assert torch.allclose(rollout.ee_state[..., :4], analytical.normalise(rollout.ee_pose))
    assert torch.equal(rollout.masks.reshape(12, 2, 48, 64), analytical.masks(joints, torch.ones(12), cameras))
    # ... and the step itself moves the hand the way the actions point.
    assert bool((rollout.ee_pose[-1, :, 0] > rollout.ee_pose[0, :, 0]).all())


def test_planning_from_a_state_outside_the_data_warns_once(franka: RobotSpec, fitted: LearnedDynamics, shard: Path) -> None:
    import warnings

    robot = LearnedArmRobot(franka, fitted)
    cameras = contract_cameras()
    start = read_episode(shard, 0)
    inside = robot.state_from_joints(torch.from_numpy(start.joints[0]), torch.tensor(1.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a start like the data's plans silently
        robot.rollout(inside, torch.zeros(2, 2, 2), cameras)
    # The push task's start: the hand turned to yaw -1.31 rad, the last joint far from the data's.
    q = torch.from_numpy(start.joints[0]).clone()
    q[-1] += 1.3
    outside = robot.state_from_joints(q, torch.tensor(1.0))
    with pytest.warns(RuntimeWarning, match=r"outside its training data: .*joint7"):
        robot.rollout(outside, torch.zeros(2, 2, 2), cameras)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once per robot, not once per planner iteration
        robot.rollout(outside, torch.zeros(2, 2, 2), cameras)
    assert fitted.outside_data(q.double(), robot.ee_state(outside.ee_pose.double()[None], torch.ones(1, dtype=torch.float64))[0])


def test_predictions_outside_the_joint_limits_are_clamped_and_unreachable(franka: RobotSpec) -> None:
    dynamics = _untrained("franka", tuple(franka.arm_joints))
    with torch.no_grad():  # every step asks for +10 rad on joint 0 and -10 rad on joint 1
        dynamics.net.output_mean.copy_(torch.tensor([10.0, -10.0, 0, 0, 0, 0, 0]))
    robot = LearnedArmRobot(franka, dynamics)
    state = robot.state_from_joints(torch.tensor(franka.home), torch.tensor(0.0))
    rollout = robot.rollout(state, torch.zeros(2, 2, 5), contract_cameras()[:1])
    q = rollout.joint_positions.double()
    assert torch.allclose(q[..., 0], robot.kinematics.upper[0].expand(2, 2)) and torch.allclose(q[..., 1], robot.kinematics.lower[1].expand(2, 2))
    assert not bool(rollout.reachable.any())
    assert torch.isfinite(rollout.ee_pose).all()


def test_robot_config_without_dynamics_builds_the_analytical_robot_unchanged(franka: RobotSpec) -> None:
    registry = get_registry()
    config = registry.config("robot", "franka")
    assert config.dynamics is None
    robot = build_component("robot", config, BuildContext(), registry)
    assert type(robot) is ArmRobot
    reference = ArmRobot(franka)
    state = reference.state_from_joints(torch.tensor(franka.home), torch.tensor(0.0))
    actions = torch.tensor([[[0.03, -0.02, 0.01, 0.2, 1.0], [0.5, 0.5, 0.0, 0.0, 0.0]]])
    ours, theirs = robot.rollout(state, actions, contract_cameras()), reference.rollout(state, actions, contract_cameras())
    for name in ("ee_pose", "ee_state", "joint_positions", "masks", "reachable"):
        assert torch.equal(getattr(ours, name), getattr(theirs, name)), name


def test_robot_config_with_dynamics_builds_the_learned_robot(checkpoint: Path) -> None:
    registry = get_registry()
    config = registry.config("robot", {"kind": "franka", "dynamics": {"checkpoint": str(checkpoint)}})
    robot = build_component("robot", config, BuildContext(), registry)
    assert isinstance(robot, LearnedArmRobot) and robot.dynamics.path == checkpoint
    with pytest.raises(Exception, match="checkpoint"):  # a typo in the section is named
        registry.config("robot", {"kind": "franka", "dynamics": {"chekpoint": str(checkpoint)}})


def test_dynamics_of_another_robot_or_variant_are_refused(franka: RobotSpec, tmp_path: Path) -> None:
    so101 = registered_spec("so101")[0]
    path = save_dynamics(tmp_path / "so101.pt", _untrained("so101", tuple(so101.arm_joints)))
    registry = get_registry()
    config = registry.config("robot", {"kind": "franka", "dynamics": {"checkpoint": str(path)}})
    with pytest.raises(BuildError, match=r"trained on robot 'so101' \(5 joints.*not on 'franka' \(7 joints") as error:
        build_component("robot", config, BuildContext(), registry)
    assert str(path) in str(error.value)
    with pytest.raises(DynamicsCheckpointError, match="5 joints"):
        LearnedArmRobot(franka, load_dynamics(path))
    from rac_core.robot.variants import RobotVariant

    with pytest.raises(DynamicsCheckpointError, match="variant 'default' of 'franka', but the robot is variant 'red'"):
        LearnedArmRobot(franka, _untrained("franka", tuple(franka.arm_joints)), RobotVariant(name="red", colour=(1.0, 0.0, 0.0, 1.0)))


# ---------------------------------------------------------------------------------------------- the command


def test_train_dynamics_command(shard: Path, tmp_path: Path) -> None:
    out = tmp_path / "pr.pt"
    runner = CliRunner()
    args = ["robot", "train-dynamics", "--data", str(shard), "--out", str(out), "--steps", "20", "--val-fraction", "0.25"]
    result = runner.invoke(app, [*args, "--robot", "franka"], env={"RAC_DEBUG": ""})
    assert result.exit_code == 0, result.output
    assert f"{out}: P_r for 'franka' from" in result.output and "held-out ee error" in result.output
    assert "never varied" in result.output and load_dynamics(out).training["steps"] == 20
    wrong = runner.invoke(app, [*args, "--robot", "so101"], env={"RAC_DEBUG": ""})
    assert wrong.exit_code == 1 and isinstance(wrong.exception, SystemExit), wrong.output  # one line, no traceback
    assert f"error: {shard}: the episodes show robot 'franka' (shard attribute 'robot'), not 'so101'" in wrong.output
    missing = runner.invoke(app, ["robot", "train-dynamics", "--robot", "franka", "--data", str(tmp_path / "nope"), "--out", str(out)])
    assert missing.exit_code == 1 and f"error: {tmp_path / 'nope'}: no such shard file or folder" in missing.output


def test_train_dynamics_command_takes_the_hidden_widths(shard: Path, tmp_path: Path) -> None:
    out = tmp_path / "pr.pt"
    runner = CliRunner()
    args = ["robot", "train-dynamics", "--robot", "franka", "--data", str(shard), "--out", str(out), "--steps", "2", "--val-fraction", "0"]
    result = runner.invoke(app, [*args, "--hidden", "32", "--hidden", "16", "--hidden", "8"], env={"RAC_DEBUG": ""})
    assert result.exit_code == 0, result.output
    assert load_dynamics(out).net.hidden == (32, 16, 8)
    zero = runner.invoke(app, [*args, "--hidden", "0"], env={"RAC_DEBUG": ""})
    assert zero.exit_code == 1 and "hidden" in zero.output and "greater than 0" in zero.output, zero.output


# ---------------------------------------------------------------------------------------------- the contract


def _not_about_p_r(reason: str):
    @pytest.mark.skip(reason=reason)
    def test(self) -> None: ...

    return test


_ANALYTICAL = "the spec, the simulated arm and its IK are the analytical robot's: the franka plugin's contract checks them"


# The contract plans from states far from the tiny training shard: the warning is right, and not what it checks.
@pytest.mark.filterwarnings("ignore:the learned P_r.*outside its training data:RuntimeWarning")
class TestLearnedFrankaContract(RobotContract):
    """rac's robot contract for the Franka with learned dynamics, where it concerns the robot model."""

    kind = "franka"
    expected_dof = 7
    mask_configs = 20

    @pytest.fixture(scope="class")
    @classmethod
    def component_config(cls, registration, checkpoint: Path):  # type: ignore[override]
        return registration.config_model.model_validate({"kind": cls.kind, "dynamics": {"checkpoint": str(checkpoint)}})

    def test_builds_the_learned_robot(self, built) -> None:
        assert isinstance(built, LearnedArmRobot)

    test_resets_never_move_the_object = _not_about_p_r(_ANALYTICAL)
    test_hand_pushes_the_object_to_its_goal = _not_about_p_r(_ANALYTICAL)
    test_gripper_lifts_the_block_or_is_refused = _not_about_p_r(_ANALYTICAL)
    test_arm_reaches_its_commanded_targets = _not_about_p_r(_ANALYTICAL)
    test_every_link_with_geometry_renders = _not_about_p_r(_ANALYTICAL)
    test_fk_matches_pinocchio = _not_about_p_r(_ANALYTICAL)
    test_workspace_reachable_pointing_down = _not_about_p_r(_ANALYTICAL)
    test_ik_round_trip = _not_about_p_r(_ANALYTICAL)
    test_mujoco_model_steps_one_second = _not_about_p_r(_ANALYTICAL)
    test_rollout_shapes_and_workspace_clipping = _not_about_p_r(
        "it asks the hand to stop within 2 mm of the workspace corner after a 13 cm step, far outside a learned "
        "model's data; shapes and clamping are tested above, accuracy by benchmarks/bench_learned_pr.py"
    )
