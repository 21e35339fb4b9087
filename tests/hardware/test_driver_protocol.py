"""The driver protocol: who satisfies it, what an observation must hold, and the simulated driver."""

from __future__ import annotations

import numpy as np
import pytest
from hardware_fakes import FakeArm, fake_spec

from rac_core.hardware import DriverObservation, RobotDriver, SafeDriver, SimulatedDriver, check_observation, protocol_gaps
from rac_core.protocols import ContractError
from rac_core.registry import UnknownKindError


@pytest.fixture(scope="module")
def sim() -> SimulatedDriver:
    driver = SimulatedDriver("franka", "push", instance=3)
    yield driver
    driver.close()


def observation(**changes) -> DriverObservation:
    fields = dict(images=np.zeros((1, 6, 8, 3), np.uint8), joints=np.zeros(3), gripper=0.5, ee_pose=np.zeros(4), timestamp=1.0)
    return DriverObservation(**{**fields, **changes})


def test_simulated_and_safe_drivers_satisfy_the_protocol(sim: SimulatedDriver, arm: FakeArm) -> None:
    assert isinstance(sim, RobotDriver) and protocol_gaps(sim) == []
    assert isinstance(SafeDriver(sim), RobotDriver) and protocol_gaps(SafeDriver(sim)) == []
    assert isinstance(arm, RobotDriver)  # structural: FakeArm does not inherit RobotDriver

    class NoStop:
        spec, cameras = arm.spec, arm.cameras

        def observe(self): ...
        def command(self, action): ...
        def close(self): ...
        def __enter__(self): ...
        def __exit__(self, *exc): ...

    assert not isinstance(NoStop(), RobotDriver) and protocol_gaps(NoStop()) == ["stop"]


def test_observation_refuses_what_a_driver_must_not_report() -> None:
    with pytest.raises(ValueError, match=r"images must be a uint8 array .* float64 array of shape \[1, 6, 8, 3\]"):
        observation(images=np.zeros((1, 6, 8, 3)))
    with pytest.raises(ValueError, match=r"joints must be finite, got \[0.0, nan, 0.0\]"):
        observation(joints=[0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match=r"ee_pose must be 4 values, got shape \[3\]"):
        observation(ee_pose=np.zeros(3))
    with pytest.raises(ValueError, match=r"gripper must be in \[0, 1\].*got 1.5"):
        observation(gripper=1.5)
    with pytest.raises(ValueError, match="timestamp must be finite, got inf"):
        observation(timestamp=float("inf"))
    ok = observation(joints=[1, 2, 3])
    assert ok.joints.dtype == np.float64 and ok.to_observation().robot_state.joint_positions.dtype.is_floating_point


def test_check_observation_names_the_mismatch(arm: FakeArm) -> None:
    assert check_observation(arm.observe(), arm).joints.shape == (3,)
    with pytest.raises(ContractError, match=r"images of \(H, W\) \[\(5, 8\)\], expected \[\(6, 8\)\]"):
        check_observation(observation(images=np.zeros((1, 5, 8, 3), np.uint8)), arm)
    with pytest.raises(ContractError, match="returned 4 joints, expected 3"):
        check_observation(observation(joints=np.zeros(4)), arm)
    with pytest.raises(ContractError, match="returned a dict, expected a DriverObservation"):
        check_observation({}, arm)


def test_leaving_with_stops_then_closes_even_if_stop_raises(arm: FakeArm) -> None:
    with pytest.raises(RuntimeError, match="in the block"):
        with arm:
            raise RuntimeError("in the block")
    assert arm.calls == ["stop", "close"]

    def broken_stop() -> None:
        raise OSError("bus down")

    other = FakeArm(fake_spec())
    other.stop = broken_stop  # type: ignore[method-assign]
    with pytest.raises(OSError, match="bus down"):
        with other:
            pass
    assert other.calls == ["close"]


def test_simulated_driver_observes_in_the_protocol_shapes(sim: SimulatedDriver) -> None:
    seen = sim.observe()
    assert seen.images.shape == (1, 48, 64, 3) and seen.images.dtype == np.uint8
    assert seen.joints.shape == (sim.spec.dof,) and seen.joints.dtype == np.float64
    assert seen.ee_pose.shape == (4,) and seen.gripper == 1.0  # push starts with the gripper closed
    assert [(c.name, c.width, c.height) for c in sim.cameras] == [("front", 64, 48)]
    goal = sim.goal()
    assert tuple(goal.images.shape) == (1, 48, 64, 3) and not np.array_equal(goal.images.numpy(), seen.images)
    assert len(sim.goals()) == 1 and sim.distance() == pytest.approx(0.06, abs=1e-3)


def test_simulated_driver_moves_stops_and_closes() -> None:
    driver = SimulatedDriver("franka", instance=1)
    start = driver.observe()
    driver.command(np.array([0.02, 0.0]))
    moved = driver.observe()
    assert moved.ee_pose[0] - start.ee_pose[0] == pytest.approx(0.02, abs=0.004)
    assert moved.timestamp > start.timestamp
    driver.stop()
    driver.stop()
    held = driver.observe()
    np.testing.assert_array_equal(held.ee_pose, moved.ee_pose)
    robot = driver.env.scene.robot
    np.testing.assert_allclose(driver.env.data.ctrl[robot.arm_actuators], driver.env.data.qpos[robot.arm_qpos])
    with pytest.raises(ValueError, match=r"got shape \[3\]"):
        driver.command(np.zeros(3))
    driver.stop()  # after a refused command too
    driver.close()
    driver.close()
    driver.stop()  # after close: a no-op, never an error
    assert driver.stops == 4
    with pytest.raises(RuntimeError, match="is closed"):
        driver.observe()


def test_simulated_driver_refuses_bad_arguments() -> None:
    with pytest.raises(ValueError, match="instance must be an integer from 0 to 4294967295, got -1"):
        SimulatedDriver(instance=-1)
    with pytest.raises(UnknownKindError, match="unknown task kind 'stack'; installed task kinds: pick_place, push"):
        SimulatedDriver(task="stack")
    with pytest.raises(UnknownKindError, match="frnaka"):
        SimulatedDriver(robot="frnaka")


def test_simulated_pick_and_place_has_its_three_goals() -> None:
    with SimulatedDriver("franka", task="pick_place", instance=0) as driver:
        assert driver.observe().gripper == 0.0  # pick-and-place starts with the gripper open
        goals = driver.goals()
        assert len(goals) == 3 and driver.goal() is goals[-1] and goals[-1].ee_pose.shape == (4,)
        driver.command(np.array([0.0, 0.0, 0.01, 0.0, 1.0]))
        assert driver.observe().gripper == 1.0
