"""Robot masks and camera calibration for an import: from the dataset (rac's own exports carry both) or given.

LeRobot has no convention for either. Robot-aware training needs real masks, so where a dataset has none
they are an explicit input (a folder of ``.npz`` files or a callable), and all-False masks are recorded as such.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from rac_core.camera import Camera
from rac_core.data.lerobot.format import LerobotFormatError
from rac_core.data.lerobot.reader import LerobotEpisode
from rac_core.data.mask_files import binary_masks, mask_archive

__all__ = ["CalibrationMode", "MaskProvider", "MasksMode", "NpzMasks", "fit_masks"]

MaskProvider = Callable[[LerobotEpisode, tuple[str, ...]], np.ndarray]
"""``provider(episode, views) -> masks``: bool [L, V, H, W] robot pixels (at the converted or the stored size)."""

MasksMode = Literal["dataset", "none", "npz", "provider"]
CalibrationMode = Literal["dataset", "none", "files"]


@dataclass(frozen=True)
class NpzMasks:
    """Robot masks from a folder: ``FOLDER/episode_{episode_index:06d}.npz`` for every episode.

    Each archive holds one array per view, named by the view (``masks`` also works for a single view): bool
    or 0/1 integers [L, H, W] at the converted image size or at the stored size (resized nearest-neighbour).
    """

    folder: Path

    def __call__(self, episode: LerobotEpisode, views: tuple[str, ...]) -> np.ndarray:
        path = Path(self.folder) / f"episode_{episode.meta.index:06d}.npz"
        if not path.is_file():
            raise LerobotFormatError(f"{path}: no mask file for episode {episode.meta.index} (robot masks from a folder need one per episode)")
        with mask_archive(path, LerobotFormatError) as archive:
            arrays = []
            for view in views:
                key = view if view in archive.files else ("masks" if len(views) == 1 and "masks" in archive.files else None)
                if key is None:
                    raise LerobotFormatError(f"{path}: no array named {view!r}; it holds {sorted(archive.files)}")
                arrays.append(archive[key])
        shapes = {a.shape for a in arrays}
        if len(shapes) != 1:
            raise LerobotFormatError(f"{path}: the views' masks have different shapes {sorted(shapes)}")
        return np.stack(arrays, axis=1)


def fit_masks(masks: np.ndarray, length: int, size: tuple[int, int], stored: tuple[int, int], views: int, where: str) -> np.ndarray:
    """``masks`` checked and returned as bool [L, V, H, W] at ``size`` (W, H).

    Args:
        masks: [L, V, h, w] with (w, h) = ``size`` or ``stored`` (the dataset's own image size).

    Raises:
        LerobotFormatError: naming ``where``, for another frame count, view count, size or non-binary values.
    """
    masks = np.asarray(masks)
    W, H = size
    sizes = {(H, W), (stored[1], stored[0])}
    if masks.ndim != 4 or masks.shape[0] != length or masks.shape[1] != views or masks.shape[2:] not in sizes:
        wanted = " or ".join(f"[{length}, {views}, {h}, {w}]" for h, w in sorted(sizes))
        raise LerobotFormatError(f"{where}: robot masks must be {wanted} (L, V, H, W), got shape {list(masks.shape)}")
    return binary_masks(masks, size, where, LerobotFormatError)


def mask_source(masks: str | Path | MaskProvider, dataset_has_masks: bool) -> tuple[MasksMode, MaskProvider | None, str]:
    """(mode, provider, description) for ``"auto"``, ``"dataset"``, ``"none"``, a folder or a callable.

    Raises:
        ValueError: ``"dataset"`` for a dataset without rac mask features, or a path that is not a folder.
    """
    if callable(masks):
        return "provider", masks, getattr(masks, "__qualname__", type(masks).__name__)
    if isinstance(masks, str) and masks in ("auto", "dataset", "none"):
        if masks == "dataset" and not dataset_has_masks:
            raise ValueError("masks='dataset', but the dataset has no rac mask features (observation.masks.<view>) for every view")
        if masks == "none" or not dataset_has_masks:
            return "none", None, ""
        return "dataset", None, "observation.masks.*"
    folder = Path(masks)
    if not folder.is_dir():
        raise ValueError(f"robot masks must be 'auto', 'dataset', 'none', a folder of episode_XXXXXX.npz files or a callable; {folder} is not a folder")
    return "npz", NpzMasks(folder), str(folder)


def calibration_source(
    calibration: str | Path | Mapping[str, str | Path], views: tuple[str, ...], dataset_has_calibration: bool
) -> tuple[CalibrationMode, tuple[Camera, ...] | None, str]:
    """(mode, one camera per view or None, description).

    ``"auto"`` takes the dataset's calibration (rac's ``meta/rac.json``) when it has one, else zeros;
    ``"none"`` zeros (which no projection can mistake for a camera); one camera JSON file (one view only) or a
    mapping view -> camera JSON file uses those cameras, scaled to the image size, for every episode.

    Raises:
        ValueError: a single file for several views, or a mapping that misses or adds views.
        FileNotFoundError, CameraFileError: a camera file that is missing or not a camera.
    """
    if isinstance(calibration, str) and calibration in ("auto", "none"):
        if calibration == "auto" and dataset_has_calibration:
            return "dataset", None, "meta/rac.json"
        return "none", None, "none"
    if isinstance(calibration, Mapping):
        files = {str(k): Path(v) for k, v in calibration.items()}
    else:
        if len(views) != 1:
            raise ValueError(f"one camera file for {len(views)} views {list(views)}: give VIEW=CAMERA.json for each view")
        files = {views[0]: Path(calibration)}
    if set(files) != set(views):
        raise ValueError(f"calibration names views {sorted(files)}, but the converted views are {list(views)}")
    cameras = tuple(Camera.load(files[view]) for view in views)
    return "files", cameras, ", ".join(f"{view}={files[view]}" for view in views)
