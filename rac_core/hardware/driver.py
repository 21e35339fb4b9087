"""The robot-driver protocol: what a rac controller needs from a robot, simulated or real.

A driver reports what the robot's cameras see and where its arm is (:meth:`RobotDriver.observe`),
executes one end-effector displacement at a time (:meth:`RobotDriver.command`, rac's action
convention: ``(dx, dy)`` or ``(dx, dy, dz, dyaw, gripper)`` in metres and radians, world frame,
see :mod:`rac_core.protocols`) and halts the arm on request (:meth:`RobotDriver.stop`). It also
carries the :class:`~rac_core.robot.spec.RobotSpec` it drives and the calibrated cameras
(:class:`~rac_core.camera.Camera`) its images come from: the controller renders the robot's masks
from the joints through exactly those cameras.

The protocol is structural: any object with these members is a driver, no base class needed.
:class:`StopOnExit` adds the context manager (``with driver: ...`` stops and closes it on the way
out) to a class that inherits it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from rac_core.camera import Camera
from rac_core.protocols import ContractError, Observation, RobotState
from rac_core.robot.spec import RobotSpec

__all__ = ["DriverObservation", "RobotDriver", "StopOnExit", "DRIVER_MEMBERS", "protocol_gaps", "check_observation"]

DRIVER_MEMBERS = ("spec", "cameras", "observe", "command", "stop", "close", "__enter__", "__exit__")
"""Every member a :class:`RobotDriver` has."""


@dataclass(frozen=True)
class DriverObservation:
    """What a driver reports at one instant (numpy, V views).

    Construction checks types, shapes and finiteness, so a driver that reports nonsense fails where
    it reports it, naming the field.

    Attributes:
        images: [V, H, W, 3] uint8 RGB, one per camera, in the order of the driver's ``cameras``.
        joints: [J] float64 arm joint positions (radians / metres), in the spec's ``arm_joints`` order.
        gripper: gripper command in [0, 1] (0 open, 1 closed).
        ee_pose: [4] float64 end-effector (x, y, z, yaw), world frame, metres and radians.
        timestamp: seconds on the driver's clock when the observation was taken (wall-clock or
            simulated time; it only has to increase).
    """

    images: np.ndarray
    joints: np.ndarray
    gripper: float
    ee_pose: np.ndarray
    timestamp: float

    def __post_init__(self) -> None:
        images = self.images
        if not isinstance(images, np.ndarray) or images.dtype != np.uint8 or images.ndim != 4 or images.shape[-1] != 3 or 0 in images.shape:
            got = f"{images.dtype} array of shape {list(images.shape)}" if isinstance(images, np.ndarray) else f"a {type(images).__name__}"
            raise ValueError(f"images must be a uint8 array [V, H, W, 3] with V, H, W >= 1, got {got}")
        joints = _finite_vector(self.joints, "joints")
        ee_pose = _finite_vector(self.ee_pose, "ee_pose", 4)
        gripper = _finite_number(self.gripper, "gripper")
        if not 0.0 <= gripper <= 1.0:
            raise ValueError(f"gripper must be in [0, 1] (0 open, 1 closed), got {gripper}")
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "ee_pose", ee_pose)
        object.__setattr__(self, "gripper", gripper)
        object.__setattr__(self, "timestamp", _finite_number(self.timestamp, "timestamp"))

    def to_observation(self) -> Observation:
        """The controller's view of this instant: images and robot state as torch tensors (float32
        state, as :meth:`rac_core.sim.env.EnvObservation.to_observation` gives). No robot masks (the
        controller renders them from the joints) and no simulator state (a real scene has none)."""
        state = RobotState(
            joint_positions=torch.from_numpy(self.joints.astype(np.float32)),
            ee_pose=torch.from_numpy(self.ee_pose.astype(np.float32)),
            gripper=torch.tensor(float(self.gripper)),
        )
        images = torch.from_numpy(np.array(self.images, dtype=np.uint8, order="C", copy=True))
        return Observation(images=images, robot_state=state)


@runtime_checkable
class RobotDriver(Protocol):
    """A robot arm rac can control: observe, command an end-effector displacement, stop.

    Attributes:
        spec: the robot it drives (its ``name`` must be the controller's robot kind, its joints the
            order ``observe`` reports them in).
        cameras: the calibration of the cameras ``observe`` returns images from, in that order;
            each image is ``camera.height`` x ``camera.width``.
    """

    spec: RobotSpec
    cameras: list[Camera]

    def observe(self) -> DriverObservation:
        """The robot's cameras and state now."""
        ...

    def command(self, action: np.ndarray) -> None:
        """Execute one end-effector displacement ``[2]`` (dx, dy) or ``[5]`` (dx, dy, dz, dyaw,
        gripper), metres / radians, world frame; returns when the motion is done (or the driver's
        step time is up). Raises ValueError on an action it cannot execute."""
        ...

    def stop(self) -> None:
        """Halt motion now and hold the current pose. Safe to call at any time, repeatedly, after
        errors (a failed ``command`` included) and after ``close``; never raises for being early or
        late."""
        ...

    def close(self) -> None:
        """Release the hardware (connections, cameras); idempotent."""
        ...

    def __enter__(self) -> "RobotDriver":
        ...

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None) -> None:
        """Call ``stop`` then ``close`` (``close`` even when ``stop`` raised)."""
        ...


class StopOnExit:
    """``with driver:`` for a driver class: leaving the block calls ``stop()`` then ``close()``.

    ``close()`` runs even when ``stop()`` raises; exceptions from the block propagate.
    """

    def __enter__(self):  # noqa: ANN204 - returns the driver's own type
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None) -> None:
        try:
            self.stop()  # type: ignore[attr-defined]
        finally:
            self.close()  # type: ignore[attr-defined]


def protocol_gaps(driver: object) -> list[str]:
    """The :data:`DRIVER_MEMBERS` ``driver`` lacks (empty: it is a :class:`RobotDriver`)."""
    return [name for name in DRIVER_MEMBERS if not hasattr(driver, name)]


def check_observation(observation: object, driver: RobotDriver) -> DriverObservation:
    """``observation`` if it is a :class:`DriverObservation` that fits ``driver`` (one image per
    camera at that camera's size, ``spec.dof`` joints); else :class:`ContractError` naming the driver
    and what is wrong."""
    name = type(driver).__name__
    if not isinstance(observation, DriverObservation):
        raise ContractError(f"driver {name}.observe() returned a {type(observation).__name__}, expected a DriverObservation")
    expected = [(camera.height, camera.width) for camera in driver.cameras]
    got = [tuple(image.shape[:2]) for image in observation.images]
    if got != expected:
        raise ContractError(
            f"driver {name}.observe() returned images of (H, W) {got}, expected {expected} for its {len(expected)} camera(s) "
            f"{[camera.name for camera in driver.cameras]}"
        )
    if observation.joints.shape != (driver.spec.dof,):
        raise ContractError(
            f"driver {name}.observe() returned {observation.joints.shape[0]} joints, expected {driver.spec.dof} "
            f"for robot {driver.spec.name!r} {list(driver.spec.arm_joints)}"
        )
    return observation


def _finite_vector(value: object, field: str, length: int | None = None) -> np.ndarray:
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be numbers, got {value!r:.80}") from None
    if array.ndim != 1 or (length is not None and array.shape[0] != length) or array.shape[0] == 0:
        want = f"{length} values" if length is not None else "a non-empty vector"
        raise ValueError(f"{field} must be {want}, got shape {list(array.shape)}")
    if not np.isfinite(array).all():
        raise ValueError(f"{field} must be finite, got {array.tolist()}")
    return array


def _finite_number(value: object, field: str) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a number, got {value!r:.80}") from None
    if not math.isfinite(number):
        raise ValueError(f"{field} must be finite, got {number}")
    return number
