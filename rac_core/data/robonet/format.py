"""The RoboNet file layout, the error for files that break it, and one trajectory as read.

RoboNet layout (``file_version`` "0.1.0"), as RoboNet's own loader reads it (``hdf5_loader.py``,
``metadata_helper.py``) and visual_foresight's ``file_2_hdf5.py`` wrote it; T frames, A action columns,
S state columns, J joints, i a camera index::

    /file_version                  str     "0.1.0"
    /env                           attrs: n_cams, cam_encoding ("mp4", or "jpeg" for per-frame JPEGs)
    /env/cam{i}_video/frames       uint8   [bytes]   a whole mp4 file (mp4); attrs shape=(H, W, 3), T, image_format
    /env/cam{i}_video/frame{t}     uint8   [bytes]   one JPEG per frame (jpeg); attrs shape, image_format
    /env/state                     float   [T, S]    x, y, z normalised to [0, 1] by the bounds, yaw, gripper
    /env/qpos                      float   [T, J]    arm joint angles
    /env/low_bound, /env/high_bound float  [T, 5]    the workspace bounds (x, y, z, yaw, gripper), one copy per step
    /policy/actions                float   [T - 1, A] dx, dy, dz, dyaw (+ gripper when A = 5)
    /misc/...                      agent data (not read)
    /metadata                      attrs: robot, camera_configuration, action_space, primitives, gripper,
                                   camera_type, policy_desc, bin_type, bin_insert, background,
                                   object_classes, contains_annotation, ... (low_bound / high_bound may be here)

``image_format`` says which channel order the stored pixels are in: "RGB" (what RoboNet wrote) or "BGR".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROBONET_SUFFIX = ".hdf5"
"""How RoboNet's trajectory files end (its loader globs ``*.hdf5``)."""


class RobonetFormatError(ValueError):
    """A file is not a readable RoboNet trajectory: the message names the file, the field and what is wrong."""


@dataclass(frozen=True, eq=False)
class RobonetTrajectory:
    """One RoboNet trajectory seen by one camera, as recorded (no unit changes).

    Attributes:
        path: the RoboNet file.
        camera: the camera index i (``/env/cam{i}_video``).
        images: uint8 [T, H, W, 3] RGB, decoded and resized to the requested size (``cv2.INTER_AREA``).
        actions: float32 [T - 1, A] ``/policy/actions``.
        states: float32 [T, S] ``/env/state``.
        qpos: float32 [T, J] ``/env/qpos``, or None when the file has none.
        low_bound: float64 [B] workspace lower bounds (x, y, z, yaw, gripper for B = 5).
        high_bound: float64 [B] workspace upper bounds.
        robot: ``/metadata`` attribute ``robot``, e.g. ``"sawyer"``.
        metadata: every ``/metadata`` attribute (strings decoded, arrays as lists) plus the per-file fields
            RoboNet's metadata table holds: ``file_version``, ``ncam``, ``img_encoding``, ``image_format``,
            ``frame_dim`` ([H, W] of the stored frames), ``img_T``, ``state_T``, ``sdim``, ``action_T``, ``adim``.
    """

    path: Path
    camera: int
    images: np.ndarray
    actions: np.ndarray
    states: np.ndarray
    qpos: np.ndarray | None
    low_bound: np.ndarray
    high_bound: np.ndarray
    robot: str
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> int:
        """T, the number of frames."""
        return int(self.images.shape[0])

    @property
    def image_size(self) -> tuple[int, int]:
        """(W, H) of ``images``."""
        return int(self.images.shape[2]), int(self.images.shape[1])

    @property
    def frame_size(self) -> tuple[int, int]:
        """(W, H) of the frames stored in the file."""
        height, width = self.metadata["frame_dim"]
        return int(width), int(height)
