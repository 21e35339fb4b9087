"""Reading one RoboNet file into a :class:`~rac_core.data.robonet.format.RobonetTrajectory`.

The reader is strict: a missing group or attribute, a video that decodes to another frame count or size than
its attributes say, or lengths that disagree raise :class:`~rac_core.data.robonet.format.RobonetFormatError`
naming the file and the field, where RoboNet's loader would trim to the shortest array.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from rac_core.data.robonet.format import RobonetFormatError, RobonetTrajectory
from rac_core.data.robonet.hdf5 import _dataset, _group, _open, _plain
from rac_core.data.robonet.video import _read_video, _resized

_BOUND_NAMES = ("low_bound", "high_bound")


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
