"""Running a rac controller on a robot: the driver protocol, its safety layer, cameras, the loop.

* :mod:`~rac_core.hardware.driver`: :class:`RobotDriver` (observe / command / stop / close) and
  :class:`DriverObservation`.
* :mod:`~rac_core.hardware.safety`: :class:`SafeDriver`, :class:`SafetyLimits`, the emergency stop.
* :mod:`~rac_core.hardware.sim_driver`: :class:`SimulatedDriver`, the MuJoCo tabletop as a robot
  (imported on first use: importing MuJoCo fixes the GL backend).
* :mod:`~rac_core.hardware.camera`: :class:`OpenCVCamera`.
* :mod:`~rac_core.hardware.run`: :func:`run_on_driver`, :func:`load_goal_image`.
* :mod:`~rac_core.hardware.registry`: driver kinds (``sim`` and the ``rac.drivers`` entry points).
* :mod:`~rac_core.hardware.drive`: what ``rac drive`` does, from a config file to a finished run.

See docs/hardware.md.
"""

from __future__ import annotations

from typing import Any

from rac_core.hardware.camera import CameraError, OpenCVCamera
from rac_core.hardware.driver import DriverObservation, RobotDriver, StopOnExit, check_observation, protocol_gaps
from rac_core.hardware.registry import DriverKinds, DriverPluginWarning, UnknownDriverError, driver_kinds, make_driver
from rac_core.hardware.run import DriverRun, load_goal_image, run_on_driver
from rac_core.hardware.safety import (
    EmergencyStopped,
    SafeDriver,
    SafetyLimits,
    SigintEmergencyStop,
    UnsafeCommand,
    install_sigint_emergency_stop,
)

__all__ = [
    "CameraError",
    "DriverKinds",
    "DriverObservation",
    "DriverPluginWarning",
    "DriverRun",
    "EmergencyStopped",
    "OpenCVCamera",
    "RobotDriver",
    "SafeDriver",
    "SafetyLimits",
    "SigintEmergencyStop",
    "SimulatedDriver",
    "StopOnExit",
    "UnknownDriverError",
    "UnsafeCommand",
    "check_observation",
    "driver_kinds",
    "install_sigint_emergency_stop",
    "load_goal_image",
    "make_driver",
    "protocol_gaps",
    "run_on_driver",
]


def __getattr__(name: str) -> Any:
    if name == "SimulatedDriver":
        from rac_core.hardware.sim_driver import SimulatedDriver

        return SimulatedDriver
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
