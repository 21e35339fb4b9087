"""The robot masks and the camera calibration a RoboNet conversion gives its episodes (RoboNet records neither)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from rac_core.camera import Camera
from rac_core.data.mask_files import binary_masks, mask_archive
from rac_core.data.robonet.format import RobonetFormatError, RobonetTrajectory

MaskProvider = Callable[["RobonetTrajectory"], np.ndarray]
"""``provider(trajectory) -> masks``: bool [T, H, W] robot pixels of ``trajectory.images`` (or of the native frames)."""

MasksMode = Literal["none", "npz", "provider"]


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
        with mask_archive(path, RobonetFormatError) as archive:
            keys = [f"cam{trajectory.camera}", "masks"]
            key = next((k for k in keys if k in archive.files), None)
            if key is None:
                raise RobonetFormatError(f"{path}: no array named {keys[0]!r} or 'masks'; it holds {sorted(archive.files)}")
            masks = archive[key]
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
    return binary_masks(masks, (W, H), where, RobonetFormatError)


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
