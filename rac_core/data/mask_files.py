"""Robot masks given to an import from outside (RoboNet, LeRobot): mask archives and their values.

Neither format records robot masks, so an import takes them as an explicit input; both importers
read the same ``.npz`` archives and accept the same values.
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

__all__ = ["binary_masks", "mask_archive"]


@contextmanager
def mask_archive(path: Path, error: type[Exception]) -> Iterator[np.lib.npyio.NpzFile]:
    """``path`` opened with ``np.load`` (no pickles); a file that cannot be read, there or while its
    arrays are read, raises ``error`` naming it (an ``error`` raised inside passes unchanged)."""
    try:
        with np.load(path, allow_pickle=False) as archive:
            yield archive
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        if isinstance(exc, error):
            raise
        raise error(f"{path}: unreadable mask archive: {exc}") from None


def binary_masks(masks: np.ndarray, size: tuple[int, int], where: str, error: type[Exception]) -> np.ndarray:
    """``masks [..., h, w]`` of bool or 0/1 integers as bool ``[..., H, W]`` at ``size`` (W, H),
    resized nearest-neighbour where (h, w) differs.

    Raises:
        error: naming ``where``, for any other dtype or values.
    """
    if masks.dtype != np.bool_:
        if masks.dtype.kind not in "iu" or not np.isin(masks, (0, 1)).all():
            raise error(f"{where}: robot masks must be bool or 0/1 integers, got dtype {masks.dtype}")
        masks = masks.astype(bool)
    W, H = size
    if masks.shape[-2:] == (H, W):
        return masks
    frames = masks.reshape(-1, *masks.shape[-2:]).astype(np.uint8)
    resized = np.stack([cv2.resize(m, (W, H), interpolation=cv2.INTER_NEAREST) for m in frames])
    return resized.reshape(*masks.shape[:-2], H, W).astype(bool)
