"""RoboNet trajectories (one HDF5 file each): read them, and convert them into rac episode shards.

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
The reader is strict: a missing group or attribute, a video that decodes to another frame count or size than
its attributes say, or lengths that disagree raise :class:`RobonetFormatError` naming the file and the field,
where RoboNet's loader would trim to the shortest array. See docs/data.md ("RoboNet") for the mapping to
rac's episodes and what it loses.
"""

from __future__ import annotations

import hashlib
import math
import re
import tempfile
import time
import warnings
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import h5py
import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from rac_core.camera import Camera
from rac_core.data.collect import LOCK_NAME, _prepare_out_dir
from rac_core.data.schema import ACTION_DIM, STATE_DIM, Episode
from rac_core.data.shards import SHARD_SUFFIX, ShardWriter
from rac_core.locks import folder_lock

__all__ = [
    "ROBONET_SUFFIX",
    "MaskProvider",
    "NpzMasks",
    "RobonetConversion",
    "RobonetFormatError",
    "RobonetTrajectory",
    "convert_robonet",
    "find_robonet_files",
    "fit_masks",
    "map_robonet_actions",
    "map_robonet_states",
    "read_robonet_trajectory",
    "robonet_episode",
]

ROBONET_SUFFIX = ".hdf5"
"""How RoboNet's trajectory files end (its loader globs ``*.hdf5``)."""

MaskProvider = Callable[["RobonetTrajectory"], np.ndarray]
"""``provider(trajectory) -> masks``: bool [T, H, W] robot pixels of ``trajectory.images`` (or of the native frames)."""

MasksMode = Literal["none", "npz", "provider"]

_ENCODINGS = {"mp4": "mp4", "jpeg": "jpeg", "jpg": "jpeg"}
_IMAGE_FORMATS = ("RGB", "BGR")
_BOUND_NAMES = ("low_bound", "high_bound")
# RoboNet's states hold x, y, z already normalised by the bounds; values far outside [0, 1] mean the file does
# not follow that convention (e.g. raw metres far from the workspace) and are refused rather than misread.
_NORMALISED_RANGE = (-0.5, 1.5)
_SHARD_PREFIX = "robonet-"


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


# ---------------------------------------------------------------------------------------------- reading


def read_robonet_trajectory(
    path: str | Path, camera: int = 0, image_size: tuple[int, int] | None = (64, 48)
) -> RobonetTrajectory:
    """Read one RoboNet file: camera ``camera``'s video, the actions, states, joints, bounds and metadata.

    Args:
        path: a RoboNet ``.hdf5`` trajectory.
        camera: camera index i, 0 <= i < ``/env`` attribute ``n_cams``.
        image_size: (W, H) to resize the frames to with ``cv2.INTER_AREA``; None keeps the stored size.

    Returns:
        a :class:`RobonetTrajectory` with ``images`` [T, H, W, 3], ``actions`` [T - 1, A], ``states`` [T, S].

    Raises:
        FileNotFoundError: ``path`` does not exist.
        RobonetFormatError: not an HDF5 file, a missing group, dataset or attribute, a video that cannot be
            decoded or decodes to other frames than its attributes say, or lengths that disagree.
    """
    path = Path(path)
    size = _checked_size(image_size)
    with _open(path) as f:
        try:
            return _read(path, f, camera, size)
        except (KeyError, OSError, TypeError) as exc:  # h5py: a damaged object or an unexpected layout
            raise RobonetFormatError(f"{path}: unreadable RoboNet data: {type(exc).__name__}: {exc}") from None


def _checked_size(image_size: tuple[int, int] | None) -> tuple[int, int] | None:
    if image_size is None:
        return None
    try:
        width, height = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"image_size must be (W, H) or None, got {image_size!r}") from None
    if width < 1 or height < 1:
        raise ValueError(f"image_size must be positive, got {width}x{height}")
    return width, height


def _open(path: Path) -> h5py.File:
    if not path.exists():
        raise FileNotFoundError(2, "No such file", str(path))
    if not path.is_file() or not h5py.is_hdf5(path):
        raise RobonetFormatError(f"{path}: not an HDF5 file (RoboNet stores each trajectory in one HDF5 file)")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise RobonetFormatError(f"{path}: unreadable HDF5 file (truncated or corrupt?): {exc}") from None


def _read(path: Path, f: h5py.File, camera: int, size: tuple[int, int] | None) -> RobonetTrajectory:
    metadata = _read_metadata(path, f)
    states = _table(path, f, "env/state")
    actions = _table(path, f, "policy/actions")
    frames, video = _read_video(path, f, camera)
    if not states.shape[0] == actions.shape[0] + 1 == len(frames):
        raise RobonetFormatError(
            f"{path}: mismatched lengths: /env/state has {states.shape[0]} rows, /policy/actions {actions.shape[0]} "
            f"(expected one fewer than the frames) and {video['field']} {len(frames)} frames"
        )
    if states.shape[0] < 2:
        raise RobonetFormatError(f"{path}: /env/state has {states.shape[0]} row(s); a trajectory needs at least 2 frames")
    qpos = _table(path, f, "env/qpos") if "qpos" in f["env"] else None
    if qpos is not None and qpos.shape[0] != states.shape[0]:
        raise RobonetFormatError(f"{path}: mismatched lengths: /env/qpos has {qpos.shape[0]} rows, /env/state {states.shape[0]}")
    low, high = (_read_bound(path, f, metadata, name) for name in _BOUND_NAMES)
    if low.shape != high.shape:
        raise RobonetFormatError(f"{path}: low_bound has {low.shape[0]} values but high_bound {high.shape[0]}")
    metadata.update(
        ncam=video["ncam"], img_encoding=video["encoding"], image_format=video["image_format"],
        frame_dim=list(video["frame_dim"]), img_T=len(frames), state_T=int(states.shape[0]), sdim=int(states.shape[1]),
        action_T=int(actions.shape[0]), adim=int(actions.shape[1]),
    )
    return RobonetTrajectory(
        path=path, camera=camera, images=_resized(frames, size), actions=actions, states=states, qpos=qpos,
        low_bound=low, high_bound=high, robot=metadata["robot"], metadata=metadata,
    )


def _group(path: Path, f: h5py.File, name: str) -> h5py.Group:
    node = f.get(name)
    if not isinstance(node, h5py.Group):
        what = "missing" if node is None else "not a group:"
        raise RobonetFormatError(f"{path}: {what} /{name} (not a RoboNet trajectory?)")
    return node


def _dataset(path: Path, f: h5py.File | h5py.Group, name: str) -> h5py.Dataset:
    node = f.get(name)
    if not isinstance(node, h5py.Dataset):
        where = f"{f.name.rstrip('/')}/{name}"
        what = "missing" if node is None else "not a dataset:"
        raise RobonetFormatError(f"{path}: {what} {where} (not a RoboNet trajectory?)")
    return node


def _attr(path: Path, node: h5py.HLObject, key: str) -> Any:
    if key not in node.attrs:
        raise RobonetFormatError(f"{path}: {node.name} has no attribute {key!r}")
    return _plain(node.attrs[key])


def _plain(value: Any) -> Any:
    """An HDF5 attribute or scalar as plain Python: bytes decoded, numpy arrays as lists, numpy scalars as numbers."""
    if isinstance(value, (bytes, np.bytes_)):
        return bytes(value).decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()] if value.dtype.kind in "OSU" else value.tolist()
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value.item() if isinstance(value, np.generic) else value


def _read_metadata(path: Path, f: h5py.File) -> dict[str, Any]:
    """``/metadata`` attributes and ``/file_version``; ``robot`` must be a non-empty string."""
    group = _group(path, f, "metadata")
    metadata = {key: _plain(value) for key, value in group.attrs.items()}
    robot = metadata.get("robot")
    if not isinstance(robot, str) or not robot.strip():
        raise RobonetFormatError(f"{path}: /metadata attribute 'robot' must be a non-empty string, got {robot!r}")
    metadata["robot"] = robot.strip()
    metadata["file_version"] = _plain(_dataset(path, f, "file_version")[()])
    return metadata


def _table(path: Path, f: h5py.File, name: str) -> np.ndarray:
    """A numeric [rows, columns] dataset as float32; RobonetFormatError naming it when absent, odd or not finite."""
    dataset = _dataset(path, f, name)
    if dataset.ndim != 2 or dataset.shape[1] < 1 or dataset.dtype.kind not in "fiu":
        raise RobonetFormatError(
            f"{path}: /{name} must be a numeric [rows, columns] array, got shape {list(dataset.shape)} dtype {dataset.dtype}"
        )
    data = dataset[()].astype(np.float32)
    if not np.isfinite(data).all():
        row = int(np.flatnonzero(~np.isfinite(data).all(axis=1))[0])
        raise RobonetFormatError(f"{path}: /{name} contains NaN or infinite values (first in row {row})")
    return data


def _read_bound(path: Path, f: h5py.File, metadata: dict[str, Any], name: str) -> np.ndarray:
    """``low_bound`` / ``high_bound``: the ``/metadata`` attribute if present (RoboNet's loader prefers it),
    else ``/env/NAME``, whose rows are per-step copies and must agree."""
    if name in metadata:
        where, value = f"/metadata attribute {name!r}", np.asarray(metadata[name], dtype=np.float64)
    elif isinstance(f["env"].get(name), h5py.Dataset):
        where, rows = f"/env/{name}", np.asarray(f["env"][name][()], dtype=np.float64)
        if rows.ndim == 2 and rows.shape[0] >= 1:
            if not np.allclose(rows, rows[0], rtol=0.0, atol=1e-9, equal_nan=True):
                raise RobonetFormatError(f"{path}: {where} changes during the trajectory; rac needs one workspace per episode")
            rows = rows[0]
        value = rows
    else:
        raise RobonetFormatError(f"{path}: no {name}: neither a /metadata attribute nor /env/{name}")
    if value.ndim != 1 or value.shape[0] < 1 or not np.isfinite(value).all():
        raise RobonetFormatError(f"{path}: {where} must be a finite vector, got {value.tolist()}")
    return value


# ---------------------------------------------------------------------------------------------- video


def _read_video(path: Path, f: h5py.File, camera: int) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Camera ``camera``'s frames, RGB at the stored size, and what the file says about them."""
    env = _group(path, f, "env")
    ncam = _attr(path, env, "n_cams")
    if isinstance(ncam, bool) or not isinstance(ncam, int) or ncam < 1:
        raise RobonetFormatError(f"{path}: /env attribute 'n_cams' must be a positive integer, got {ncam!r}")
    if isinstance(camera, bool) or not isinstance(camera, (int, np.integer)) or not 0 <= camera < ncam:
        raise RobonetFormatError(f"{path}: camera {camera!r} out of range; the file has n_cams={ncam} (cameras 0..{ncam - 1})")
    encoding = _attr(path, env, "cam_encoding")
    if encoding not in _ENCODINGS:
        raise RobonetFormatError(f"{path}: /env attribute 'cam_encoding' is {encoding!r}; rac reads {sorted(_ENCODINGS)}")
    encoding = _ENCODINGS[encoding]
    group = _group(path, f, f"env/cam{camera}_video")
    if encoding == "mp4":
        frames, described = _mp4_frames(path, group)
    else:
        frames, described = _jpeg_frames(path, group)
    image_format = described.attrs.get("image_format")
    image_format = _plain(image_format) if image_format is not None else None
    if image_format not in _IMAGE_FORMATS:
        raise RobonetFormatError(f"{path}: {described.name} attribute 'image_format' is {image_format!r}, expected 'RGB' or 'BGR'")
    frame_dim = _frame_dim(path, described)
    for t, frame in enumerate(frames):
        if frame.shape[:2] != frame_dim:
            raise RobonetFormatError(
                f"{path}: {group.name} frame {t} decodes to {frame.shape[1]}x{frame.shape[0]} (W x H), "
                f"but attribute 'shape' says {frame_dim[1]}x{frame_dim[0]}"
            )
    # OpenCV decodes to BGR: reversing gives the pixels in the order they were stored, which is RGB
    # unless the file says it stored BGR.
    frames = [np.ascontiguousarray(frame[..., ::-1]) if image_format == "RGB" else frame for frame in frames]
    field_name = described.name if encoding == "mp4" else group.name
    return frames, {"ncam": ncam, "encoding": encoding, "image_format": image_format, "frame_dim": frame_dim, "field": field_name}


def _frame_dim(path: Path, dataset: h5py.Dataset) -> tuple[int, int]:
    shape = _attr(path, dataset, "shape")
    if not isinstance(shape, list) or len(shape) != 3 or shape[2] != 3 or min(shape) < 1:
        raise RobonetFormatError(f"{path}: {dataset.name} attribute 'shape' must be [H, W, 3], got {shape!r}")
    return int(shape[0]), int(shape[1])


def _encoded_bytes(path: Path, dataset: h5py.Dataset) -> bytes:
    """An encoded file stored as a uint8 [bytes] array (as RoboNet does) or as one opaque / bytes scalar."""
    data = dataset[()]
    if isinstance(data, np.ndarray) and data.dtype == np.uint8 and data.ndim == 1:
        return data.tobytes()
    if isinstance(data, (bytes, np.bytes_, np.void)):
        return bytes(data)
    shape = list(getattr(data, "shape", []))
    raise RobonetFormatError(f"{path}: {dataset.name} must hold encoded bytes (uint8 [N]), got dtype {dataset.dtype} shape {shape}")


def _mp4_frames(path: Path, group: h5py.Group) -> tuple[list[np.ndarray], h5py.Dataset]:
    dataset = _dataset(path, group, "frames")
    expected = _attr(path, dataset, "T")
    if isinstance(expected, bool) or not isinstance(expected, int) or expected < 1:
        raise RobonetFormatError(f"{path}: {dataset.name} attribute 'T' must be a positive integer, got {expected!r}")
    data = _encoded_bytes(path, dataset)
    frames = _decode_mp4(data, f"{path}: {dataset.name}")
    if len(frames) != expected:
        raise RobonetFormatError(
            f"{path}: {dataset.name} decodes to {len(frames)} frame(s), but its attribute T says {expected} (truncated video?)"
        )
    return frames, dataset


def _decode_mp4(data: bytes, where: str) -> list[np.ndarray]:
    """Every frame of an mp4 file's bytes (BGR, as OpenCV decodes), with OpenCV's FFmpeg backend.

    OpenCV reads videos from files, so the bytes go to a temporary file first.
    """
    if not data:
        raise RobonetFormatError(f"{where}: empty video (0 bytes)")
    with tempfile.TemporaryDirectory(prefix="rac-robonet-") as folder:
        video = Path(folder) / "video.mp4"
        video.write_bytes(data)
        capture = cv2.VideoCapture(str(video), cv2.CAP_FFMPEG)
        try:
            if not capture.isOpened():
                raise RobonetFormatError(
                    f"{where}: {len(data)} bytes that OpenCV's FFmpeg cannot decode as an mp4 video (truncated or corrupt?)"
                )
            frames = []
            while True:
                ok, frame = capture.read()
                if not ok:
                    break
                frames.append(frame)
        finally:
            capture.release()
    return frames


def _jpeg_frames(path: Path, group: h5py.Group) -> tuple[list[np.ndarray], h5py.Dataset]:
    count = sum(1 for name in group if re.fullmatch(r"frame\d+", name))
    if count == 0:
        raise RobonetFormatError(f"{path}: {group.name} has no frame0, frame1, ... datasets (cam_encoding says jpeg)")
    frames = []
    for t in range(count):
        dataset = _dataset(path, group, f"frame{t}")
        encoded = np.frombuffer(_encoded_bytes(path, dataset), dtype=np.uint8)
        image = cv2.imdecode(encoded, cv2.IMREAD_COLOR) if encoded.size else None
        if image is None:
            raise RobonetFormatError(f"{path}: {dataset.name} is not a decodable JPEG ({encoded.size} bytes)")
        frames.append(image)
    return frames, _dataset(path, group, "frame0")


def _resized(frames: list[np.ndarray], size: tuple[int, int] | None) -> np.ndarray:
    """uint8 [T, H, W, 3]: the frames, resized to ``size`` (W, H) with ``cv2.INTER_AREA`` when it differs."""
    if size is not None and frames[0].shape[:2] != (size[1], size[0]):
        frames = [cv2.resize(frame, size, interpolation=cv2.INTER_AREA) for frame in frames]
    return np.stack(frames).astype(np.uint8, copy=False)


# ---------------------------------------------------------------------------------------------- mapping


def map_robonet_states(states: np.ndarray, low: np.ndarray, high: np.ndarray, where: str = "states") -> dict[str, np.ndarray]:
    """RoboNet ``env/state`` [T, 5] (x, y, z normalised by the bounds, yaw, gripper in [low, high]) -> rac arrays.

    Returns:
        ``ee_pose`` float32 [T, 4] (x, y, z in the robot's frame = low + state (high - low), yaw as recorded),
        ``ee_state`` float32 [T, 5] (x, y, z as recorded, yaw, gripper normalised to [0, 1]) and
        ``gripper`` float32 [T] (that normalised gripper).

    Raises:
        RobonetFormatError: ``where`` named, when S or the bounds are not 5-D, a bound range is not positive,
            or x, y, z lie far outside [0, 1] (not normalised as RoboNet normalises them).
    """
    low, high = _checked_bounds(low, high, where)
    if states.ndim != 2 or states.shape[1] != STATE_DIM:
        raise RobonetFormatError(
            f"{where}: /env/state has {states.shape[-1]} columns; rac maps exactly {STATE_DIM} (x, y, z, yaw, gripper)"
        )
    xyz = states[:, :3].astype(np.float64)
    lo, hi = _NORMALISED_RANGE
    if xyz.min() < lo or xyz.max() > hi:
        raise RobonetFormatError(
            f"{where}: /env/state x, y, z span [{xyz.min():.3g}, {xyz.max():.3g}]; RoboNet stores them normalised to "
            f"[0, 1] by low_bound/high_bound, so this file follows another convention"
        )
    gripper = np.clip((states[:, 4] - low[4]) / (high[4] - low[4]), 0.0, 1.0)
    ee_pose = np.concatenate([low[:3] + xyz * (high[:3] - low[:3]), states[:, 3:4]], axis=1)
    ee_state = np.concatenate([xyz, states[:, 3:4], gripper[:, None]], axis=1)
    return {"ee_pose": ee_pose.astype(np.float32), "ee_state": ee_state.astype(np.float32), "gripper": gripper.astype(np.float32)}


def map_robonet_actions(
    actions: np.ndarray, states: np.ndarray, low: np.ndarray, high: np.ndarray, primitives: Any = None, where: str = "actions"
) -> tuple[np.ndarray, Literal["recorded", "imputed"]]:
    """RoboNet ``policy/actions`` [T - 1, A] -> rac actions float32 [T - 1, 5] (dx, dy, dz, dyaw, gripper in [0, 1]).

    dx, dy, dz and dyaw are copied as recorded. With A = 5 the gripper column (an absolute command in
    [low, high], above the midpoint closes) is normalised to [0, 1]. With A = 4 and ``primitives ==
    "autograsp"`` the gripper was commanded by the autograsp primitive and is imputed as RoboNet's loader does:
    1 where the next state's gripper is above the bounds' midpoint, else 0.

    Returns:
        the actions and ``"recorded"`` or ``"imputed"`` (where the gripper column came from).

    Raises:
        RobonetFormatError: ``where`` named, for any other A or bounds that are not 5-D.
    """
    low, high = _checked_bounds(low, high, where)
    if actions.ndim != 2 or actions.shape[0] != states.shape[0] - 1:
        raise RobonetFormatError(f"{where}: /policy/actions has shape {list(actions.shape)}, expected [{states.shape[0] - 1}, A]")
    A = actions.shape[1]
    out = np.zeros((actions.shape[0], ACTION_DIM), np.float32)
    if A == ACTION_DIM:
        out[:, 4] = np.clip((actions[:, 4] - low[4]) / (high[4] - low[4]), 0.0, 1.0)
        source: Literal["recorded", "imputed"] = "recorded"
    elif A == 4 and primitives == "autograsp":
        out[:, 4] = states[1:, 4] > (low[4] + high[4]) / 2.0
        source = "imputed"
    else:
        raise RobonetFormatError(
            f"{where}: /policy/actions has {A} columns with primitives {primitives!r}; rac maps 5 (x, y, z, theta, gripper) "
            f"or 4 (x, y, z, theta) with primitives 'autograsp', whose gripper it imputes as RoboNet's loader does"
        )
    out[:, :4] = actions[:, :4]
    return out, source


def _checked_bounds(low: np.ndarray, high: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
    if low.shape != (STATE_DIM,) or high.shape != (STATE_DIM,):
        raise RobonetFormatError(
            f"{where}: low_bound / high_bound have {low.shape[-1] if low.ndim else 0} / {high.shape[-1] if high.ndim else 0} "
            f"values; rac maps {STATE_DIM} (x, y, z, yaw, gripper)"
        )
    span = high - low
    if (span[[0, 1, 2, 4]] <= 0).any():
        raise RobonetFormatError(
            f"{where}: high_bound must exceed low_bound in x, y, z and gripper, got low {low.tolist()} high {high.tolist()}"
        )
    return low, high


def robonet_episode(
    trajectory: RobonetTrajectory,
    masks: np.ndarray | None = None,
    calibration: Camera | None = None,
) -> Episode:
    """The rac :class:`Episode` (one view, named ``cam{i}``) for a RoboNet trajectory.

    Args:
        trajectory: from :func:`read_robonet_trajectory`.
        masks: bool [T, H, W] robot pixels of ``trajectory.images``; None: all False (RoboNet has no masks).
        calibration: the camera of this view (scaled to the image size here), or None: intrinsics and
            extrinsics are then all zeros, which no projection can mistake for a camera.

    The seed is a stable 63-bit hash of the file name, the variant the ``gripper`` metadata (or
    ``"default"``), the task ``"robonet"``. Joints are ``qpos``, or NaN [T, 1] when the file has none.

    Raises:
        RobonetFormatError: naming the file, when the mapping (see :func:`map_robonet_states`,
            :func:`map_robonet_actions`) or the episode's own validation fails.
    """
    return _episode(trajectory, masks, calibration)[0]


def _episode(
    trajectory: RobonetTrajectory, masks: np.ndarray | None, calibration: Camera | None
) -> tuple[Episode, Literal["recorded", "imputed"]]:
    """:func:`robonet_episode` and where its gripper actions came from."""
    where = str(trajectory.path)
    T = trajectory.length
    W, H = trajectory.image_size
    low, high = trajectory.low_bound, trajectory.high_bound
    state = map_robonet_states(trajectory.states, low, high, where)
    actions, gripper_action = map_robonet_actions(
        trajectory.actions, trajectory.states, low, high, trajectory.metadata.get("primitives"), where
    )
    if masks is None:
        masks = np.zeros((T, H, W), bool)
    if calibration is None:
        K, world_to_camera = np.zeros((1, 3, 3)), np.zeros((1, 4, 4))
    else:
        camera = calibration.with_resolution(W, H)
        K, world_to_camera = camera.K[None], camera.world_to_camera[None]
    joints = trajectory.qpos if trajectory.qpos is not None else np.full((T, 1), np.nan, np.float32)
    variant = trajectory.metadata.get("gripper")
    try:
        episode = Episode(
            images=trajectory.images[:, None],
            masks=np.asarray(masks)[:, None],
            depth=None,
            ee_pose=state["ee_pose"],
            ee_state=state["ee_state"],
            joints=joints.astype(np.float32),
            gripper=state["gripper"],
            actions=actions,
            object_poses=np.zeros((T, 0, 7), np.float32),
            robot=trajectory.robot,
            variant=variant if isinstance(variant, str) and variant else "default",
            seed=_file_seed(trajectory.path.name),
            camera_names=(f"cam{trajectory.camera}",),
            intrinsics=np.asarray(K, np.float64),
            extrinsics=np.asarray(world_to_camera, np.float64),
            task="robonet",
        )
    except ValueError as exc:
        raise RobonetFormatError(f"{where}: {exc}") from None
    return episode, gripper_action


def _file_seed(name: str) -> int:
    """A stable seed for a RoboNet file: 63 bits of a hash of its name (so it fits in int64)."""
    digest = hashlib.blake2b(name.encode("utf-8"), digest_size=8).digest()
    return int.from_bytes(digest, "little") & (2**63 - 1)


# ---------------------------------------------------------------------------------------------- masks


@dataclass(frozen=True)
class NpzMasks:
    """Robot masks from a folder: ``FOLDER/<RoboNet file stem>.npz`` for every trajectory.

    The archive holds key ``cam{i}`` (for camera i) or ``masks``: bool or 0/1 integers [T, h, w] at the
    converted image size or at the stored frame size (then resized with nearest-neighbour).
    """

    folder: Path

    def __call__(self, trajectory: RobonetTrajectory) -> np.ndarray:
        path = Path(self.folder) / f"{trajectory.path.stem}.npz"
        if not path.is_file():
            raise RobonetFormatError(
                f"{path}: no mask file for {trajectory.path.name} (robot masks from a folder need one <name>.npz per RoboNet file)"
            )
        try:
            with np.load(path, allow_pickle=False) as archive:
                keys = [f"cam{trajectory.camera}", "masks"]
                key = next((k for k in keys if k in archive.files), None)
                if key is None:
                    raise RobonetFormatError(f"{path}: no array named {keys[0]!r} or 'masks'; it holds {sorted(archive.files)}")
                masks = archive[key]
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            if isinstance(exc, RobonetFormatError):
                raise
            raise RobonetFormatError(f"{path}: unreadable mask archive: {exc}") from None
        return fit_masks(masks, trajectory, f"{path}[{key}]")


def fit_masks(masks: Any, trajectory: RobonetTrajectory, where: str) -> np.ndarray:
    """``masks`` checked against ``trajectory`` and returned as bool [T, H, W] at its image size.

    Raises:
        RobonetFormatError: naming ``where``, for another frame count, size or non-binary values.
    """
    masks = np.asarray(masks)
    T = trajectory.length
    W, H = trajectory.image_size
    sizes = {(H, W), trajectory.frame_size[::-1]}
    if masks.ndim != 3 or masks.shape[0] != T or masks.shape[1:] not in sizes:
        wanted = " or ".join(f"[{T}, {h}, {w}]" for h, w in sorted(sizes))
        raise RobonetFormatError(f"{where}: robot masks must be {wanted} (T, H, W), got shape {list(masks.shape)}")
    if masks.dtype != np.bool_:
        if masks.dtype.kind not in "iu" or not np.isin(masks, (0, 1)).all():
            raise RobonetFormatError(f"{where}: robot masks must be bool or 0/1 integers, got dtype {masks.dtype}")
        masks = masks.astype(bool)
    if masks.shape[1:] != (H, W):
        masks = np.stack([cv2.resize(m.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) for m in masks]).astype(bool)
    return masks


def _mask_source(robot_masks: str | Path | MaskProvider) -> tuple[MasksMode, MaskProvider | None, str]:
    """(mode, provider, description) for ``"none"``, a folder of ``.npz`` files or a callable."""
    if callable(robot_masks):
        return "provider", robot_masks, getattr(robot_masks, "__qualname__", type(robot_masks).__name__)
    if isinstance(robot_masks, str) and robot_masks == "none":
        return "none", None, ""
    folder = Path(robot_masks)
    if not folder.is_dir():
        raise ValueError(f"robot masks must be 'none', a folder of <name>.npz files or a callable; {folder} is not a folder")
    return "npz", NpzMasks(folder), str(folder)


def _calibration_source(calibration: str | Path | None) -> tuple[Camera | None, str]:
    """(camera or None, description) for ``"none"`` / None or a rac camera JSON file."""
    if calibration is None or (isinstance(calibration, str) and calibration == "none"):
        return None, "none"
    return Camera.load(calibration), str(calibration)


# ---------------------------------------------------------------------------------------------- conversion


@dataclass(frozen=True)
class RobonetConversion:
    """What one :func:`convert_robonet` call did.

    Attributes:
        out_dir: the shard folder.
        shards: shards written, sorted.
        episodes: episodes written.
        frames: frames written.
        robots: episodes per robot.
        skipped: (file, problem) for each file left out (only with ``skip_bad``).
        masks: ``"none"``, ``"npz"`` or ``"provider"``.
        calibration: ``"none"`` or the camera file used.
        seconds: wall time.
    """

    out_dir: Path
    shards: tuple[Path, ...]
    episodes: int
    frames: int
    robots: dict[str, int]
    skipped: tuple[tuple[Path, str], ...]
    masks: MasksMode
    calibration: str
    seconds: float


def find_robonet_files(sources: str | Path | Iterable[str | Path]) -> list[Path]:
    """RoboNet files to convert: every ``*.hdf5`` below a folder (recursively, sorted), or the files given.

    Raises:
        FileNotFoundError: naming a path that does not exist.
        ValueError: no file found, or two files with the same name (their episodes would share a seed).
    """
    items = [sources] if isinstance(sources, (str, Path)) else list(sources)
    files: list[Path] = []
    for item in map(Path, items):
        if item.is_dir():
            files.extend(sorted(p for p in item.rglob(f"*{ROBONET_SUFFIX}") if p.is_file()))
        elif item.is_file():
            files.append(item)
        else:
            raise FileNotFoundError(2, "No such RoboNet file or folder", str(item))
    if not files:
        raise ValueError(f"no RoboNet *{ROBONET_SUFFIX} files in {', '.join(map(str, items)) or 'the empty list'}")
    seen: dict[str, Path] = {}
    for path in files:
        if path.name in seen and seen[path.name] != path:
            raise ValueError(f"two RoboNet files are named {path.name}: {seen[path.name]} and {path}; convert them separately")
        seen[path.name] = path
    return list(dict.fromkeys(files))


@dataclass
class _Pending:
    """Episodes waiting for one shard, with what the shard records about each."""

    episodes: list[Episode] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    gripper_actions: list[str] = field(default_factory=list)
    low: list[list[float]] = field(default_factory=list)
    high: list[list[float]] = field(default_factory=list)
    viewpoints: list[str] = field(default_factory=list)


def convert_robonet(
    sources: str | Path | Iterable[str | Path],
    out_dir: str | Path,
    *,
    camera: int = 0,
    image_size: tuple[int, int] = (64, 48),
    robot_masks: str | Path | MaskProvider = "none",
    calibration: str | Path | None = "none",
    episodes_per_shard: int = 50,
    skip_bad: bool = False,
    progress: bool = True,
) -> RobonetConversion:
    """Convert RoboNet files into rac shards under ``out_dir`` that :class:`~rac_core.data.SequenceDataset` reads.

    Each file becomes one episode of one view (``cam{camera}``). Shards hold one robot each, up to
    ``episodes_per_shard`` episodes, and are named ``robonet-<robot>-00000.h5``, ...; besides the shard
    attributes of :class:`~rac_core.data.ShardWriter` they record ``source="robonet"``, ``robonet_camera``,
    ``masks`` and ``masks_source``, ``calibration``, and per episode ``robonet_files``,
    ``robonet_gripper_action`` ("recorded" / "imputed"), ``robonet_low_bound``, ``robonet_high_bound``
    [E, 5] and ``robonet_camera_configuration``. A shard's episodes are held in memory until it is written
    (about 19 MB for 50 episodes of 31 frames at 64 x 48).

    Args:
        sources: a folder (every ``*.hdf5`` below it), one file, or a list of them.
        out_dir: the shard folder; it must not hold ``robonet-*.h5`` shards yet.
        camera: the camera index to convert.
        image_size: (W, H) of the converted images.
        robot_masks: ``"none"`` (all False, recorded as ``masks="none"``: robot-aware training needs real
            masks), a folder of ``<file stem>.npz`` archives (see :class:`NpzMasks`), or a callable
            ``provider(trajectory) -> bool [T, H, W]``.
        calibration: ``"none"`` (zero intrinsics and extrinsics, recorded as ``calibration="none"``) or a rac
            camera JSON file (``rac calibrate``) used for every file: convert one viewpoint per call.
        episodes_per_shard: episodes per shard.
        skip_bad: warn about and leave out files that cannot be read or mapped, instead of stopping.
        progress: show a progress bar on stderr.

    Raises:
        RobonetFormatError: a file cannot be read or mapped (without ``skip_bad``). Shards this call already
            wrote are deleted, so a failed conversion leaves ``out_dir`` as it found it.
        FileNotFoundError, ValueError: bad arguments, or ``out_dir`` already holds RoboNet shards.
        FolderLockedError: a collection or another conversion is writing into ``out_dir``.
    """
    start_time = time.monotonic()
    size = _checked_size(image_size)
    assert size is not None
    if episodes_per_shard < 1:
        raise ValueError(f"episodes_per_shard must be >= 1, got {episodes_per_shard}")
    files = find_robonet_files(sources)
    mode, provider, masks_source = _mask_source(robot_masks)
    camera_model, calibration_source = _calibration_source(calibration)
    out_dir = Path(out_dir)
    _prepare_out_dir(out_dir)
    shared = {
        "source": "robonet", "robonet_camera": int(camera), "masks": mode, "masks_source": masks_source,
        "calibration": calibration_source,
    }
    with folder_lock(out_dir, "RoboNet import", name=LOCK_NAME):
        existing = sorted(out_dir.glob(f"{_SHARD_PREFIX}*{SHARD_SUFFIX}"))
        if existing:
            raise ValueError(
                f"{out_dir} already holds {len(existing)} RoboNet shard(s) (e.g. {existing[0].name}); use another folder or delete them"
            )
        written: list[Path] = []
        try:
            counts, skipped, frames = _convert(
                files, out_dir, camera, size, provider, camera_model, shared, episodes_per_shard, skip_bad, progress, written
            )
        except BaseException:
            for path in written:
                path.unlink(missing_ok=True)
            raise
    return RobonetConversion(
        out_dir=out_dir, shards=tuple(sorted(written)), episodes=sum(counts.values()), frames=frames, robots=counts,
        skipped=tuple(skipped), masks=mode, calibration=calibration_source, seconds=time.monotonic() - start_time,
    )


def _convert(
    files: list[Path], out_dir: Path, camera: int, size: tuple[int, int], provider: MaskProvider | None, camera_model: Camera | None,
    shared: dict[str, Any], per_shard: int, skip_bad: bool, show: bool, written: list[Path],
) -> tuple[dict[str, int], list[tuple[Path, str]], int]:
    """Read, map and write every file; appends each finished shard to ``written`` as it appears."""
    pending: dict[tuple[str, int], _Pending] = {}
    numbers: dict[str, int] = {}
    counts: dict[str, int] = {}
    skipped: list[tuple[Path, str]] = []
    degrees_warned: set[str] = set()
    frames = 0

    def flush(key: tuple[str, int]) -> None:
        robot = key[0]
        index = numbers.get(robot, 0)
        numbers[robot] = index + 1
        path = out_dir / f"{_SHARD_PREFIX}{_safe_name(robot)}-{index:05d}{SHARD_SUFFIX}"
        _write_shard(path, pending.pop(key), shared)
        written.append(path)

    bar = Progress(
        TextColumn("importing RoboNet"), BarColumn(), MofNCompleteColumn(), TextColumn("files"),
        TimeElapsedColumn(), TimeRemainingColumn(), console=Console(stderr=True), disable=not show,
    )
    with bar:
        task = bar.add_task("import", total=len(files))
        for path in files:
            try:
                trajectory = read_robonet_trajectory(path, camera, size)
                masks = provider(trajectory) if provider is not None else None
                if masks is not None and not isinstance(provider, NpzMasks):
                    masks = fit_masks(masks, trajectory, f"{path}: robot masks from {shared['masks_source']}")
                episode, gripper_action = _episode(trajectory, masks, camera_model)
            except (OSError, ValueError) as exc:
                if not skip_bad:
                    raise
                warnings.warn(f"skipping RoboNet file: {exc}", stacklevel=3)
                skipped.append((path, str(exc)))
                bar.advance(task)
                continue
            _warn_degrees(trajectory, degrees_warned)
            key = (episode.robot, int(episode.joints.shape[1]))
            batch = pending.setdefault(key, _Pending())
            batch.episodes.append(episode)
            batch.files.append(path.name)
            batch.gripper_actions.append(gripper_action)
            batch.low.append(trajectory.low_bound.tolist())
            batch.high.append(trajectory.high_bound.tolist())
            viewpoint = trajectory.metadata.get("camera_configuration", "")
            batch.viewpoints.append(viewpoint if isinstance(viewpoint, str) else str(viewpoint))
            counts[episode.robot] = counts.get(episode.robot, 0) + 1
            frames += episode.length
            if len(batch.episodes) >= per_shard:
                flush(key)
            bar.advance(task)
        for key in sorted(pending):
            flush(key)
    if not written:
        raise ValueError(f"no RoboNet file could be converted ({len(skipped)} skipped)")
    return counts, skipped, frames


def _write_shard(path: Path, batch: _Pending, shared: dict[str, Any]) -> None:
    attrs = dict(
        shared,
        robonet_files=batch.files,
        robonet_gripper_action=batch.gripper_actions,
        robonet_low_bound=np.asarray(batch.low, np.float64),
        robonet_high_bound=np.asarray(batch.high, np.float64),
        robonet_camera_configuration=batch.viewpoints,
    )
    with ShardWriter(path, attrs=attrs) as writer:
        for episode in batch.episodes:
            writer.add(episode)


def _safe_name(robot: str) -> str:
    """``robot`` as a file-name part: letters, digits, ``_`` and ``-`` only."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", robot) or "robot"


def _warn_degrees(trajectory: RobonetTrajectory, warned: set[str]) -> None:
    """Warn once per robot whose yaw bounds span more than a turn: its yaw is then likely in degrees."""
    span = float(trajectory.high_bound[3] - trajectory.low_bound[3]) if trajectory.low_bound.shape[0] > 3 else 0.0
    if span > 2 * math.pi + 1e-6 and trajectory.robot not in warned:
        warned.add(trajectory.robot)
        warnings.warn(
            f"{trajectory.robot}: the yaw bounds span {span:.4g} (more than 2 pi), so its yaw and dyaw are probably in "
            f"degrees; they are copied unconverted (first seen in {trajectory.path.name})",
            stacklevel=4,
        )
