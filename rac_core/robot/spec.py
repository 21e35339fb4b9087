"""What a robot plugin declares: its URDF, the joints and links that matter, and where it stands.

A robot plugin is one small module of data: a :class:`RobotSpec`. Everything else (kinematics, IK,
masks, the MuJoCo model, workspace normalisation) is machinery in :mod:`rac_core.robot` that reads it.

Frames: the *world* frame is the shared tabletop frame, z up, origin at the table top centre of the
workspace. Every robot's base is placed in that frame by ``base_position`` / ``base_yaw`` so that one
workspace, one set of objects and one set of cameras serve every robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import torch

__all__ = ["Workspace", "RobotSpec", "example_robot_data_dir"]


def example_robot_data_dir() -> Path:
    """Folder holding example-robot-data's ``robots/`` tree (URDFs and STL meshes).

    Raises:
        FileNotFoundError: example-robot-data is not installed in this environment.
    """
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError as exc:
        raise FileNotFoundError(
            "example-robot-data is not installed; `pip install example-robot-data`"
        ) from exc
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    if not path.is_dir():
        raise FileNotFoundError(f"example-robot-data robots folder not found at {path}")
    return path


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box of end-effector positions, in metres, world frame.

    Attributes:
        low: (x, y, z) lower corner.
        high: (x, y, z) upper corner.
    """

    low: tuple[float, float, float]
    high: tuple[float, float, float]

    def __post_init__(self) -> None:
        if len(self.low) != 3 or len(self.high) != 3:
            raise ValueError(f"workspace corners need 3 values, got low={self.low} high={self.high}")
        if any(lo >= hi for lo, hi in zip(self.low, self.high)):
            raise ValueError(f"workspace low must be below high on every axis: low={self.low} high={self.high}")

    @property
    def centre(self) -> tuple[float, float, float]:
        return tuple((lo + hi) / 2 for lo, hi in zip(self.low, self.high))  # type: ignore[return-value]

    def _bounds(self, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        low = torch.tensor(self.low, dtype=like.dtype, device=like.device)
        high = torch.tensor(self.high, dtype=like.dtype, device=like.device)
        return low, high

    def clip(self, xyz: torch.Tensor) -> torch.Tensor:
        """Clamp positions ``[..., 3]`` into the box."""
        low, high = self._bounds(xyz)
        return torch.maximum(torch.minimum(xyz, high), low)

    def normalise(self, xyz: torch.Tensor) -> torch.Tensor:
        """Positions ``[..., 3]`` in metres -> [0, 1] per axis (RoboNet convention)."""
        low, high = self._bounds(xyz)
        return (xyz - low) / (high - low)

    def denormalise(self, unit: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`normalise`: ``[..., 3]`` in [0, 1] -> metres."""
        low, high = self._bounds(unit)
        return low + unit * (high - low)


@dataclass(frozen=True)
class RobotSpec:
    """Static description of a robot arm, enough for rac_core to build everything else.

    Attributes:
        name: registry name, e.g. ``"franka"``.
        urdf: path of the URDF; ``package://example-robot-data/robots`` URIs inside it are resolved
            against :func:`example_robot_data_dir`.
        ee_link: link whose frame is the tool frame; the tool point is ``ee_offset`` in it.
        arm_joints: names of the J actuated arm joints, base to tip; the order of every joint vector.
        gripper_joints: names of the finger joints (may be empty).
        gripper_open: finger joint positions when fully open, one per gripper joint.
        gripper_closed: finger joint positions when fully closed, one per gripper joint.
        home: arm joint positions of the rest pose (J values); IK warm starts from here.
        base_position: robot base origin in the world frame, metres.
        base_yaw: robot base rotation about world z, radians.
        workspace: end-effector box used for clipping and [0, 1] normalisation (RoboNet convention).
        ee_down_rpy: roll, pitch, yaw (radians, extrinsic xyz) of the ee_link frame in the world frame
            when the gripper points straight down with yaw 0; IK targets are this rotation followed
            by a rotation of ``yaw`` about world z.
        push_height: end-effector z (world) used for pushing at a fixed height.
        yaw_limits: range of commanded yaw (radians); targets are clipped into it.
        ee_offset: the tool point (between the fingers, or the tip of a tool) in the ``ee_link``
            frame, metres, for a robot without a link there: the end-effector position that actions
            move, IK reaches and workspaces bound is this point; its orientation is ``ee_link``'s.
        unfreeze_joints: URDF joints declared ``fixed`` that move on the real robot (example-robot-data
            freezes the Kinova's fingers): each becomes a revolute joint about its ``<axis>`` within
            its ``<limit>``, for every consumer of the URDF (kinematics, MuJoCo, masks), so it can be
            a gripper joint.
        mask_tolerance_px: how far, in pixels at the robot's distance from the camera, the meshes
            its torch masks are drawn from may be simplified away from MuJoCo's (see
            :class:`rac_core.robot.mask_renderer.TorchMaskRenderer`; 0 keeps them): larger is faster
            and rougher.
        max_grip_force: newtons the gripper squeezes with at most, whatever a scene asks (None: no
            limit of its own). For a gripper that holds only gently: the Z1's one jaw wedges the
            block out of the hand above about 10 N.
    """

    name: str
    urdf: Path
    ee_link: str
    arm_joints: tuple[str, ...]
    home: tuple[float, ...]
    base_position: tuple[float, float, float]
    workspace: Workspace
    gripper_joints: tuple[str, ...] = ()
    gripper_open: tuple[float, ...] = ()
    gripper_closed: tuple[float, ...] = ()
    base_yaw: float = 0.0
    ee_down_rpy: tuple[float, float, float] = (3.141592653589793, 0.0, 0.0)
    push_height: float = 0.02
    yaw_limits: tuple[float, float] = (-1.5707963267948966, 1.5707963267948966)
    ee_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    unfreeze_joints: tuple[str, ...] = ()
    mask_tolerance_px: float = 0.5
    max_grip_force: float | None = None
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if len(self.home) != len(self.arm_joints):
            raise ValueError(
                f"robot {self.name!r}: home has {len(self.home)} values for {len(self.arm_joints)} arm joints"
            )
        if len(self.ee_offset) != 3 or not all(math.isfinite(v) for v in self.ee_offset):
            raise ValueError(f"robot {self.name!r}: ee_offset must be 3 finite numbers (metres), got {self.ee_offset}")
        if self.max_grip_force is not None and not (math.isfinite(self.max_grip_force) and self.max_grip_force > 0):
            raise ValueError(f"robot {self.name!r}: max_grip_force must be a positive number of newtons or None, got {self.max_grip_force}")
        if not (len(self.gripper_joints) == len(self.gripper_open) == len(self.gripper_closed)):
            raise ValueError(
                f"robot {self.name!r}: gripper_joints, gripper_open and gripper_closed must have equal lengths"
            )

    @property
    def dof(self) -> int:
        """Number of arm joints J."""
        return len(self.arm_joints)

    def resolve_urdf(self) -> Path:
        """The URDF path, checked to exist."""
        path = Path(self.urdf)
        if not path.is_file():
            raise FileNotFoundError(f"robot {self.name!r}: URDF not found: {path}")
        return path
