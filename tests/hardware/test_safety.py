"""The safety layer: refused, clipped and latched commands, checked against a fake arm."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from hardware_fakes import FakeArm
from pydantic import ValidationError

from rac_core.hardware import EmergencyStopped, SafeDriver, SafetyLimits, UnsafeCommand, install_sigint_emergency_stop
from rac_core.robot.spec import RobotSpec


@pytest.mark.parametrize(
    ("action", "message"),
    [
        ([0.01, float("nan")], r"action dy = nan is not finite: \[0.01, nan\]"),
        ([0.0, 0.0, float("inf"), 0.0, 0.0], r"action dz = inf is not finite"),
        ([0.01, 0.0, 0.0], r"2 \(dx, dy\) or 5 .* got shape \[3\]: \[0.01, 0.0, 0.0\]"),
        ([[0.01, 0.0]], r"got shape \[1, 2\]"),
        (["left", 0.0], r"must be 2 or 5 numbers, got \['left', 0.0\]"),
    ],
)
def test_malformed_actions_are_refused_naming_the_value(arm: FakeArm, action: list, message: str) -> None:
    safe = SafeDriver(arm)
    with pytest.raises(UnsafeCommand, match=message):
        safe.command(action)
    assert arm.commands == [] and isinstance(UnsafeCommand("x"), ValueError)


def test_oversize_steps_are_clipped_per_axis(arm: FakeArm) -> None:
    safe = SafeDriver(arm, SafetyLimits(max_translation=0.02, max_yaw=0.3))
    safe.observe()
    safe.command([0.05, -0.01, -0.04, 1.0, 1.7])
    np.testing.assert_allclose(arm.commands[-1], [0.02, -0.01, -0.02, 0.3, 1.0])
    np.testing.assert_allclose(safe.last_command, arm.commands[-1])
    safe.command([0.01, 0.0])  # within the limits: passed on unchanged
    np.testing.assert_allclose(arm.commands[-1], [0.01, 0.0])
    assert safe.clipped == 1


def test_oversize_steps_are_refused_without_clipping(arm: FakeArm) -> None:
    safe = SafeDriver(arm, SafetyLimits(clip=False))
    with pytest.raises(UnsafeCommand, match=r"action dy = -0.05 exceeds the limit of 0.03 per action"):
        safe.command([0.0, -0.05])
    with pytest.raises(UnsafeCommand, match=r"action dyaw = 0.5 exceeds the limit of 0.4"):
        safe.command([0.0, 0.0, 0.0, 0.5, 0.0])
    with pytest.raises(UnsafeCommand, match=r"action gripper = -0.2 is outside \[0, 1\]"):
        safe.command([0.0, 0.0, 0.0, 0.0, -0.2])
    assert arm.commands == []


def test_targets_are_clipped_into_the_workspace(spec: RobotSpec) -> None:
    arm = FakeArm(spec, pose=(0.09, -0.095, 0.01, 0.0))  # workspace x, y in [-0.1, 0.1], z in [0, 0.2]
    safe = SafeDriver(arm)
    safe.command([0.03, -0.03, -0.03, 0.0, 0.0])
    np.testing.assert_allclose(arm.commands[-1], [0.01, -0.005, -0.01, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(arm.pose[:3], [0.1, -0.1, 0.0], atol=1e-12)
    safe.command([0.02, 0.01])  # 2-D: x stays at the wall, y moves
    np.testing.assert_allclose(arm.commands[-1], [0.0, 0.01], atol=1e-12)


def test_a_narrower_box_is_enforced_and_refused_when_not_clipping(spec: RobotSpec) -> None:
    limits = SafetyLimits(workspace_low=(-0.05, -0.05, 0.02), clip=False)
    safe = SafeDriver(FakeArm(spec, pose=(0.0, -0.04, 0.05, 0.0)), limits)
    np.testing.assert_allclose(safe.low, [-0.05, -0.05, 0.02])
    np.testing.assert_allclose(safe.high, spec.workspace.high)  # the corner not given is the spec's
    with pytest.raises(UnsafeCommand, match=r"action dy = -0.02 takes the end effector from -0.0400 to -0.0600 m on y, outside the workspace \[-0.0500, 0.1000\]"):
        safe.command([0.0, -0.02])


def test_from_outside_the_box_it_steps_back_no_faster_than_the_limit(spec: RobotSpec) -> None:
    arm = FakeArm(spec, pose=(0.2, 0.0, 0.05, 0.0))  # 10 cm beyond the x wall
    SafeDriver(arm).command([0.0, 0.0])
    np.testing.assert_allclose(arm.commands[-1], [-0.03, 0.0])


def test_the_pose_checked_against_is_never_older_than_the_last_command(arm: FakeArm) -> None:
    safe = SafeDriver(arm)
    safe.observe()
    safe.command([0.01, 0.0])
    safe.command([0.01, 0.0])  # no observe in between: the safety layer takes one itself
    assert arm.calls == ["observe", "command", "observe", "command"]


def test_emergency_stop_latches_until_reset(arm: FakeArm) -> None:
    safe = SafeDriver(arm)
    safe.emergency_stop()
    assert arm.calls == ["stop"] and safe.emergency_stopped
    for _ in range(2):
        with pytest.raises(EmergencyStopped, match="emergency stop is latched"):
            safe.command([0.01, 0.0])
    assert "command" not in arm.calls
    safe.reset_emergency_stop()
    safe.command([0.01, 0.0])
    assert arm.calls[-1] == "command" and len(arm.commands) == 1


def test_a_latch_during_a_command_stops_the_arm_again_after_it(arm: FakeArm) -> None:
    safe = SafeDriver(arm)
    move = arm.command

    def watchdog_fires_mid_motion(action) -> None:
        safe.emergency_stop()  # e.g. a watchdog thread, while the arm is moving
        move(action)

    arm.command = watchdog_fires_mid_motion  # type: ignore[method-assign]
    safe.command([0.01, 0.0])
    assert arm.calls == ["observe", "stop", "command", "stop"]
    with pytest.raises(EmergencyStopped):
        safe.command([0.01, 0.0])


def test_only_a_driver_can_be_wrapped(arm: FakeArm) -> None:
    with pytest.raises(TypeError, match=r"a str lacks \['spec', 'cameras', 'observe'"):
        SafeDriver("arm")  # type: ignore[arg-type]


def test_stop_keeps_working_after_a_failed_command(arm: FakeArm) -> None:
    arm.fail_command = ConnectionError("controller box unplugged")
    safe = SafeDriver(arm)
    with pytest.raises(ConnectionError):
        safe.command([0.01, 0.0])
    safe.stop()
    safe.stop()
    assert arm.calls[-2:] == ["stop", "stop"]


def test_commands_closer_than_the_interval_wait_or_are_refused(arm: FakeArm) -> None:
    safe = SafeDriver(arm, SafetyLimits(min_command_interval=0.15))
    safe.command([0.0, 0.0])
    start = time.monotonic()
    safe.command([0.0, 0.0])
    assert time.monotonic() - start >= 0.14
    strict = SafeDriver(arm, SafetyLimits(min_command_interval=10.0, clip=False))
    strict.command([0.0, 0.0])
    with pytest.raises(UnsafeCommand, match="min_command_interval is 10 s"):
        strict.command([0.0, 0.0])


def test_limits_are_validated(spec: RobotSpec) -> None:
    with pytest.raises(ValidationError, match="max_translation"):
        SafetyLimits(max_translation=-0.01)
    with pytest.raises(ValidationError, match="max_yaw"):
        SafetyLimits(max_yaw=float("nan"))
    with pytest.raises(ValidationError, match="min_command_interval"):
        SafetyLimits(min_command_interval=-1)
    with pytest.raises(ValidationError, match="max_step"):
        SafetyLimits(max_step=0.01)  # type: ignore[call-arg]
    with pytest.raises(ValidationError, match=r"workspace_low must be below workspace_high on every axis"):
        SafetyLimits(workspace_low=(0.0, 0.0, 0.0), workspace_high=(0.1, 0.0, 0.1))
    with pytest.raises(ValueError, match=r"for robot 'fake'.* low=\[0.5, -0.1, 0.0\]"):
        SafeDriver(FakeArm(spec), SafetyLimits(workspace_low=(0.5, -0.1, 0.0)))
    defaults = SafetyLimits()
    assert (defaults.max_translation, defaults.max_yaw, defaults.min_command_interval, defaults.clip) == (0.03, 0.4, 0.0, True)


def test_ctrl_c_stops_the_arm_first(arm: FakeArm) -> None:
    safe = SafeDriver(arm)
    before = signal.getsignal(signal.SIGINT)
    with install_sigint_emergency_stop(safe):
        with pytest.raises(KeyboardInterrupt, match="the arm was stopped"):
            signal.raise_signal(signal.SIGINT)
            time.sleep(1)  # the handler runs at the next bytecode; never gets here
        assert arm.calls == ["stop"] and safe.emergency_stopped
        with pytest.raises(EmergencyStopped):
            safe.command([0.01, 0.0])
    assert signal.getsignal(signal.SIGINT) is before

    plain = FakeArm(arm.spec)  # a driver without an emergency stop is stopped all the same
    with install_sigint_emergency_stop(plain), pytest.raises(KeyboardInterrupt):
        signal.raise_signal(signal.SIGINT)
        time.sleep(1)
    assert plain.calls == ["stop"] and signal.getsignal(signal.SIGINT) is before
