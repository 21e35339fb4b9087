"""The safety layer between a controller and a robot: every command is checked in the driver layer.

:class:`SafeDriver` wraps any :class:`~rac_core.hardware.driver.RobotDriver` and never trusts what
it is told to do, whoever computed it:

* an action that is not 2 or 5 finite numbers raises :class:`UnsafeCommand` naming the value;
* a translation step beyond ``max_translation`` on any axis, or a yaw step beyond ``max_yaw``, is
  clipped to the limit on that axis (``clip=False``: refused);
* the target, the current end-effector pose plus the step, is clipped into the workspace box
  (``clip=False``: refused); the pose is one observed after the previous command, never older;
* a gripper command outside [0, 1] is clipped (``clip=False``: refused);
* commands closer together than ``min_command_interval`` wait (``clip=False``: refused);
* :meth:`SafeDriver.emergency_stop` stops the arm and latches: every later command raises
  :class:`EmergencyStopped` until :meth:`SafeDriver.reset_emergency_stop`.

:func:`install_sigint_emergency_stop` makes Ctrl-C call that emergency stop before anything else.

What it cannot do: it checks displacements against the last observed pose, so it is only as good
as the driver's pose and its execution of a command (collisions, joint limits and speed within one
motion are the arm controller's business), and it cannot stop an arm whose ``stop()`` does not.
"""

from __future__ import annotations

import signal
import threading
import time
from types import FrameType, TracebackType
from typing import Any, Callable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from rac_core.camera import Camera
from rac_core.hardware.driver import DriverObservation, RobotDriver, check_observation, protocol_gaps
from rac_core.robot.spec import RobotSpec
from rac_core.validation import Finite, PositiveFinite

__all__ = [
    "SafetyLimits",
    "SafeDriver",
    "UnsafeCommand",
    "EmergencyStopped",
    "SigintEmergencyStop",
    "install_sigint_emergency_stop",
]

_AXES = ("dx", "dy", "dz", "dyaw", "gripper")


class UnsafeCommand(ValueError):
    """A command the safety layer refuses: malformed, non-finite, or (with ``clip=False``) beyond a limit."""


class EmergencyStopped(RuntimeError):
    """A command after :meth:`SafeDriver.emergency_stop`, before :meth:`SafeDriver.reset_emergency_stop`."""


class SafetyLimits(BaseModel):
    """What :class:`SafeDriver` lets through.

    Attributes:
        workspace_low: (x, y, z) lower corner of the box end-effector targets stay in, world frame,
            metres; default: the robot spec's ``workspace.low``.
        workspace_high: (x, y, z) upper corner; default: the spec's ``workspace.high``.
        max_translation: largest step per action on each of x, y, z, metres.
        max_yaw: largest yaw step per action, radians.
        min_command_interval: fewest seconds between the starts of two commands (0: no limit).
        clip: clip what exceeds a limit (True) or refuse it with :class:`UnsafeCommand` (False).
            Malformed and non-finite actions are always refused.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    workspace_low: tuple[Finite, Finite, Finite] | None = None
    workspace_high: tuple[Finite, Finite, Finite] | None = None
    max_translation: PositiveFinite = 0.03
    max_yaw: PositiveFinite = 0.4
    min_command_interval: float = Field(0.0, ge=0.0, allow_inf_nan=False)
    clip: bool = True

    @model_validator(mode="after")
    def _ordered(self) -> "SafetyLimits":
        if self.workspace_low is not None and self.workspace_high is not None:
            _check_box(np.asarray(self.workspace_low), np.asarray(self.workspace_high), "")
        return self

    def box(self, spec: RobotSpec) -> tuple[np.ndarray, np.ndarray]:
        """The workspace box ``(low [3], high [3])`` for ``spec``: the given corners, the spec's for
        those not given.

        Raises:
            ValueError: a given corner is not below the other on every axis.
        """
        low = np.asarray(self.workspace_low if self.workspace_low is not None else spec.workspace.low, dtype=np.float64)
        high = np.asarray(self.workspace_high if self.workspace_high is not None else spec.workspace.high, dtype=np.float64)
        _check_box(low, high, f" for robot {spec.name!r} (a corner not given is the spec's workspace)")
        return low, high


def _check_box(low: np.ndarray, high: np.ndarray, context: str) -> None:
    if not (low < high).all():
        raise ValueError(f"workspace_low must be below workspace_high on every axis{context}, got low={low.tolist()} high={high.tolist()}")


class SafeDriver:
    """A :class:`RobotDriver` that checks every command before the wrapped driver sees it.

    Args:
        driver: the driver to protect.
        limits: what to let through (default :class:`SafetyLimits`).

    Attributes:
        driver: the wrapped driver.
        limits: the limits.
        low, high: [3] the workspace box in use.
        last_command: [A] the action last passed to ``driver.command`` (after clipping), or None.
        clipped: how many commands were changed by clipping.
    """

    def __init__(self, driver: RobotDriver, limits: SafetyLimits | None = None) -> None:
        missing = protocol_gaps(driver)
        if missing:
            raise TypeError(f"SafeDriver wraps a RobotDriver; a {type(driver).__name__} lacks {missing}")
        self.driver = driver
        self.limits = limits or SafetyLimits()
        self.low, self.high = self.limits.box(driver.spec)
        self.last_command: np.ndarray | None = None
        self.clipped = 0
        self._estop = threading.Event()
        self._pose: np.ndarray | None = None  # [4] ee pose observed since the last command, else None
        self._last_sent: float | None = None  # time.monotonic() of the last command sent

    @property
    def spec(self) -> RobotSpec:
        return self.driver.spec

    @property
    def cameras(self) -> list[Camera]:
        return self.driver.cameras

    # ------------------------------------------------------------------ driver protocol
    def observe(self) -> DriverObservation:
        """The wrapped driver's observation, checked (:func:`check_observation`); its pose is the
        one the next command is checked against."""
        observation = check_observation(self.driver.observe(), self.driver)
        self._pose = observation.ee_pose.copy()
        return observation

    def command(self, action: np.ndarray) -> None:
        """Check ``action`` (see :meth:`check`), wait out the command interval, then send it.

        If the emergency stop latches while the command is being sent, the wrapped driver is
        stopped again when ``command`` returns.

        Raises:
            EmergencyStopped: the emergency stop is latched (checked again just before sending).
            UnsafeCommand: malformed or non-finite action, or beyond a limit with ``clip=False``.
        """
        self._refuse_if_stopped()
        safe, changed = self._checked(action)
        self._keep_interval()
        self._refuse_if_stopped()
        self._pose = None  # from here on the arm may move: the next check needs a new observation
        self._last_sent = time.monotonic()
        try:
            self.driver.command(safe)
        finally:
            if self._estop.is_set():  # latched while sending: the stop may have come before the motion began
                self.driver.stop()
        self.last_command = safe
        self.clipped += int(changed)

    def stop(self) -> None:
        """Stop the wrapped driver; works whatever happened before (it keeps no state that could refuse)."""
        self.driver.stop()

    def close(self) -> None:
        self.driver.close()

    def __enter__(self) -> "SafeDriver":
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None) -> None:
        try:
            self.stop()
        finally:
            self.close()

    # ------------------------------------------------------------------ emergency stop
    def emergency_stop(self) -> None:
        """Latch the emergency stop, then stop the wrapped driver. Safe from a signal handler or
        another thread; the latch holds even if ``stop()`` raises (the error propagates)."""
        self._estop.set()
        self.driver.stop()

    def reset_emergency_stop(self) -> None:
        """Release the latch: commands are accepted again."""
        self._estop.clear()

    @property
    def emergency_stopped(self) -> bool:
        return self._estop.is_set()

    def _refuse_if_stopped(self) -> None:
        if self._estop.is_set():
            raise EmergencyStopped("emergency stop is latched: no command is sent until reset_emergency_stop() is called")

    # ------------------------------------------------------------------ checks
    def check(self, action: np.ndarray) -> np.ndarray:
        """The action that may be sent for ``action`` (a float64 copy, clipped), nothing sent.

        Needs the current pose: the last observation if there was one since the last command, else
        one taken now.

        Raises:
            UnsafeCommand: naming the value, the axis and the limit.
        """
        return self._checked(action)[0]

    def _checked(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        """(the action to send, whether clipping changed it)."""
        safe = _well_formed(action)
        limits = self.limits
        step_limits = np.array([limits.max_translation] * 3 + [limits.max_yaw])[: min(4, len(safe))]
        changed = False
        for i, limit in enumerate(step_limits):
            if abs(safe[i]) > limit:
                if not limits.clip:
                    raise UnsafeCommand(f"action {_AXES[i]} = {safe[i]:.6g} exceeds the limit of {limit:g} per action: {safe.tolist()}")
                safe[i] = np.clip(safe[i], -limit, limit)
                changed = True
        if len(safe) == 5 and not 0.0 <= safe[4] <= 1.0:
            if not limits.clip:
                raise UnsafeCommand(f"action gripper = {safe[4]:.6g} is outside [0, 1]: {safe.tolist()}")
            safe[4] = np.clip(safe[4], 0.0, 1.0)
            changed = True
        changed |= self._keep_in_box(safe)
        return safe, changed

    def _keep_in_box(self, safe: np.ndarray) -> bool:
        """Clip the step ``safe`` in place so the target stays in the box; True if it changed."""
        axes = 2 if len(safe) == 2 else 3
        pose = self._current_pose()
        start = pose[:axes]
        target = start + safe[:axes]
        low, high = self.low[:axes], self.high[:axes]
        outside = (target < low) | (target > high)
        if not outside.any():
            return False
        if not self.limits.clip:
            i = int(np.flatnonzero(outside)[0])
            raise UnsafeCommand(
                f"action {_AXES[i]} = {safe[i]:.6g} takes the end effector from {start[i]:.4f} to {target[i]:.4f} m "
                f"on {'xyz'[i]}, outside the workspace [{low[i]:.4f}, {high[i]:.4f}]: {safe.tolist()}"
            )
        step = np.clip(target, low, high) - start
        # From outside the box, stepping back into it still respects the step limit.
        safe[:axes] = np.clip(step, -self.limits.max_translation, self.limits.max_translation)
        return True

    def _current_pose(self) -> np.ndarray:
        if self._pose is None:
            self.observe()
        assert self._pose is not None
        return self._pose

    def _keep_interval(self) -> None:
        interval = self.limits.min_command_interval
        if interval <= 0 or self._last_sent is None:
            return
        wait = self._last_sent + interval - time.monotonic()
        if wait <= 0:
            return
        if not self.limits.clip:
            raise UnsafeCommand(
                f"command {interval - wait:.3f} s after the previous one; min_command_interval is {interval:g} s"
            )
        time.sleep(wait)


def _well_formed(action: object) -> np.ndarray:
    """``action`` as a float64 copy if it is 2 or 5 finite numbers, else :class:`UnsafeCommand`."""
    try:
        safe = np.array(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise UnsafeCommand(f"an action must be 2 or 5 numbers, got {action!r:.120}") from None
    if safe.shape not in ((2,), (5,)):
        raise UnsafeCommand(
            f"an action is 2 (dx, dy) or 5 (dx, dy, dz, dyaw, gripper) values, got shape {list(safe.shape)}: {safe.tolist()!r:.120}"
        )
    bad = np.flatnonzero(~np.isfinite(safe))
    if len(bad):
        raise UnsafeCommand(f"action {_AXES[int(bad[0])]} = {safe[bad[0]]} is not finite: {safe.tolist()}")
    return safe


class SigintEmergencyStop:
    """The Ctrl-C handler :func:`install_sigint_emergency_stop` installed; :meth:`restore` (or
    leaving a ``with`` block) puts the previous handler back."""

    def __init__(self, driver: RobotDriver) -> None:
        self.driver = driver
        self.previous: Any = signal.getsignal(signal.SIGINT)
        self._installed = False

    def handle(self, signum: int, frame: FrameType | None) -> None:
        """Stop the arm (latching a :class:`SafeDriver`), then interrupt the program."""
        stop: Callable[[], None] = getattr(self.driver, "emergency_stop", self.driver.stop)
        try:
            stop()
        except Exception as exc:
            raise KeyboardInterrupt(f"Ctrl-C: stopping the arm failed ({type(exc).__name__}: {exc}); stop it by hand") from exc
        if callable(self.previous) and self.previous is not signal.default_int_handler:
            self.previous(signum, frame)
        raise KeyboardInterrupt("Ctrl-C: the arm was stopped")

    def install(self) -> "SigintEmergencyStop":
        if threading.current_thread() is not threading.main_thread():
            raise RuntimeError("install_sigint_emergency_stop must be called from the main thread (only it receives signals)")
        signal.signal(signal.SIGINT, self.handle)
        self._installed = True
        return self

    def restore(self) -> None:
        """Reinstate the handler that was there before; idempotent."""
        if self._installed:
            signal.signal(signal.SIGINT, self.previous if self.previous is not None else signal.SIG_DFL)
            self._installed = False

    def __enter__(self) -> "SigintEmergencyStop":
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None) -> None:
        self.restore()


def install_sigint_emergency_stop(driver: RobotDriver) -> SigintEmergencyStop:
    """Make Ctrl-C stop the arm first: ``driver.emergency_stop()`` (a :class:`SafeDriver`: latched)
    or else ``driver.stop()``, then a ``KeyboardInterrupt`` (after the previous handler, if it was a
    custom one). Call from the main thread; returns the handle to :meth:`SigintEmergencyStop.restore`
    the previous handler, also usable as ``with install_sigint_emergency_stop(driver): ...``."""
    return SigintEmergencyStop(driver).install()
