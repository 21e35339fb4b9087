"""One recorded episode, validated on construction.

Shape letters: L frames, V views (cameras), H height, W width, J arm joints, N objects.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["ACTION_DIM", "STATE_DIM", "Episode"]

STATE_DIM = 5
"""``ee_state`` columns: x, y, z normalised to [0, 1] by the robot's workspace, yaw (rad), gripper."""

ACTION_DIM = 5
"""``actions`` columns: dx, dy, dz (m), dyaw (rad), gripper command in [0, 1]."""

_INT64 = np.iinfo(np.int64)


@dataclass(frozen=True, eq=False)
class Episode:
    """A recorded episode of L frames seen by V cameras.

    Attributes:
        images: uint8 [L, V, H, W, 3] RGB.
        masks: bool [L, V, H, W], True on robot pixels.
        depth: float32 [L, V, H, W] camera z in metres, or None when not recorded.
        ee_pose: float32 [L, 4] raw end-effector (x, y, z, yaw) in the world frame (m, rad).
        ee_state: float32 [L, 5] normalised state (x, y, z in [0, 1] by the workspace, yaw, gripper).
        joints: float32 [L, J] arm joint positions in the robot's ``arm_joints`` order.
        gripper: float32 [L] gripper command in [0, 1] (0 open, 1 closed).
        actions: float32 [L - 1, 5] (dx, dy, dz, dyaw, gripper); action t takes frame t to frame t + 1.
        object_poses: float32 [L, N, 7] object position (m) and quaternion (w, x, y, z); evaluation only.
        robot: robot name, e.g. ``"widowx200"``.
        variant: robot variant name (appearance/dynamics changes), e.g. ``"default"``.
        seed: the seed the episode was generated from (fits in int64).
        camera_names: V view names, unique and in the order of the V axis.
        intrinsics: float64 [V, 3, 3] pinhole K per view, for W x H images.
        extrinsics: float64 [V, 4, 4] world-to-camera transforms (OpenCV convention).
        task: what the episode does, e.g. ``"random"`` or ``"push"``.

    Raises:
        ValueError: on construction, naming the field, its expected and its actual shape or dtype.
    """

    images: np.ndarray
    masks: np.ndarray
    depth: np.ndarray | None
    ee_pose: np.ndarray
    ee_state: np.ndarray
    joints: np.ndarray
    gripper: np.ndarray
    actions: np.ndarray
    object_poses: np.ndarray
    robot: str
    variant: str
    seed: int
    camera_names: tuple[str, ...]
    intrinsics: np.ndarray
    extrinsics: np.ndarray
    task: str

    def __post_init__(self) -> None:
        images = _array(self, "images", np.uint8, "[L, V, H, W, 3]")
        if images.ndim != 5 or images.shape[-1] != 3:
            raise ValueError(f"Episode.images: expected [L, V, H, W, 3], got shape {images.shape}")
        L, V, H, W = images.shape[:4]
        if L < 2 or V < 1 or H < 1 or W < 1:
            raise ValueError(f"Episode.images: need at least 2 frames, 1 view and a non-empty image, got shape {images.shape}")
        _shape(self, "masks", np.bool_, (L, V, H, W), "[L, V, H, W]")
        if self.depth is not None:
            _shape(self, "depth", np.float32, (L, V, H, W), "[L, V, H, W]")
        _shape(self, "ee_pose", np.float32, (L, 4), "[L, 4]", finite=True)
        _shape(self, "ee_state", np.float32, (L, STATE_DIM), f"[L, {STATE_DIM}]", finite=True)
        joints = _array(self, "joints", np.float32, "[L, J]")
        if joints.ndim != 2 or joints.shape[0] != L or joints.shape[1] < 1:
            raise ValueError(f"Episode.joints: expected [L, J] = [{L}, J >= 1], got shape {joints.shape}")
        _shape(self, "gripper", np.float32, (L,), "[L]", finite=True)
        _shape(self, "actions", np.float32, (L - 1, ACTION_DIM), f"[L - 1, {ACTION_DIM}]", finite=True)
        poses = _array(self, "object_poses", np.float32, "[L, N, 7]")
        if poses.ndim != 3 or poses.shape[0] != L or poses.shape[2] != 7:
            raise ValueError(f"Episode.object_poses: expected [L, N, 7] with L = {L}, got shape {poses.shape}")
        _shape(self, "intrinsics", np.float64, (V, 3, 3), "[V, 3, 3]", finite=True)
        _shape(self, "extrinsics", np.float64, (V, 4, 4), "[V, 4, 4]", finite=True)
        for name in ("robot", "variant", "task"):
            value = getattr(self, name)
            if not isinstance(value, str) or (name == "robot" and not value):
                raise ValueError(f"Episode.{name}: expected a {'non-empty ' if name == 'robot' else ''}string, got {value!r}")
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not _INT64.min <= seed <= _INT64.max:
            raise ValueError(f"Episode.seed: expected an integer that fits in int64, got {seed!r}")
        object.__setattr__(self, "seed", int(seed))
        names = tuple(self.camera_names) if isinstance(self.camera_names, (list, tuple)) else None
        if names is None or len(names) != V or len(set(names)) != V or not all(isinstance(n, str) and n for n in names):
            raise ValueError(f"Episode.camera_names: expected {V} unique non-empty names (one per view), got {self.camera_names!r}")
        object.__setattr__(self, "camera_names", names)

    @property
    def length(self) -> int:
        """L, the number of frames."""
        return int(self.images.shape[0])

    @property
    def num_views(self) -> int:
        """V, the number of cameras."""
        return int(self.images.shape[1])

    @property
    def image_size(self) -> tuple[int, int]:
        """(W, H) in pixels."""
        return int(self.images.shape[3]), int(self.images.shape[2])


def _array(episode: Episode, name: str, dtype: type, layout: str) -> np.ndarray:
    value: Any = getattr(episode, name)
    if not isinstance(value, np.ndarray):
        raise ValueError(f"Episode.{name}: expected a numpy array {np.dtype(dtype).name} {layout}, got {type(value).__name__}")
    if value.dtype != dtype:
        raise ValueError(f"Episode.{name}: expected dtype {np.dtype(dtype).name} {layout}, got {value.dtype} with shape {value.shape}")
    return value


def _shape(episode: Episode, name: str, dtype: type, shape: tuple[int, ...], layout: str, finite: bool = False) -> None:
    value = _array(episode, name, dtype, layout)
    if value.shape != shape:
        raise ValueError(f"Episode.{name}: expected {layout} = {list(shape)}, got shape {list(value.shape)}")
    # A NaN in a state or action would silently poison every model trained on the shard.
    if finite and not np.isfinite(value).all():
        raise ValueError(f"Episode.{name}: contains NaN or infinite values")
