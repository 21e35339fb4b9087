"""One LeRobot episode's arrays, as read, into one rac :class:`~rac_core.data.Episode` along a resolved mapping."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping

import cv2
import numpy as np

from rac_core.data.lerobot.format import LerobotFormatError
from rac_core.data.lerobot.mapping import ResolvedMapping
from rac_core.data.schema import Episode

__all__ = ["episode_seed", "rac_episode"]


def rac_episode(
    resolved: ResolvedMapping,
    columns: Mapping[str, np.ndarray],
    frames: Mapping[str, np.ndarray],
    *,
    masks: np.ndarray | None,
    intrinsics: np.ndarray,
    extrinsics: np.ndarray,
    robot: str,
    variant: str,
    seed: int,
    task: str,
    where: str,
) -> Episode:
    """One rac :class:`Episode` from one LeRobot episode's arrays.

    Args:
        resolved: the checked mapping.
        columns: feature -> numeric array [L, *shape] (as read).
        frames: feature -> uint8 [L, h, w, C] (cameras and rac masks, as stored).
        masks: bool [L, V, H, W] robot masks when they come from outside the dataset; None: from the
            dataset's rac mask features, or all False for views without one.
        intrinsics: float64 [V, 3, 3]; extrinsics: float64 [V, 4, 4].
        robot, variant, seed, task: the episode's rac metadata.
        where: how errors name the episode (file and episode index).

    Raises:
        LerobotFormatError: naming ``where``: NaN in a mapped column, or the episode's own validation failing.
    """
    W, H = resolved.image_size
    picked: dict[str, np.ndarray] = {}
    for name, (feature, chosen) in resolved.columns.items():
        array = np.asarray(columns[feature.key])[:, chosen].astype(np.float32)
        if not np.isfinite(array).all():
            row = int(np.flatnonzero(~np.isfinite(array).all(axis=1))[0])
            raise LerobotFormatError(f"{where}: {feature.key} (rac's {name}) has NaN or infinite values (first in frame {row})")
        picked[name] = array
    state = picked["ee_state"]
    L = state.shape[0]
    images = np.stack([_resize(frames[key], (W, H), cv2.INTER_AREA) for key in resolved.cameras], axis=1)
    if masks is None:
        masks = np.zeros((L, len(resolved.views), H, W), bool)
        for v, view in enumerate(resolved.views):
            if view in resolved.mask_keys:
                stored = frames[resolved.mask_keys[view]][..., 0]
                masks[:, v] = _resize(stored, (W, H), cv2.INTER_NEAREST) > 127
    depth = None
    if resolved.depth_keys:
        depth = np.stack([_resize(np.asarray(columns[resolved.depth_keys[view]], np.float32), (W, H), cv2.INTER_NEAREST)
                          for view in resolved.views], axis=1)
    objects = picked["object_poses"].reshape(L, -1, 7) if "object_poses" in picked else np.zeros((L, 0, 7), np.float32)
    try:
        return Episode(
            images=images,
            masks=masks,
            depth=depth,
            ee_pose=picked["ee_pose"] if "ee_pose" in picked else state[:, :4].copy(),
            ee_state=state,
            joints=picked["joints"] if "joints" in picked else np.full((L, 1), np.nan, np.float32),
            gripper=picked["gripper"][:, 0] if "gripper" in picked else state[:, 4].copy(),
            actions=picked["actions"][:-1],
            object_poses=objects,
            robot=robot,
            variant=variant,
            seed=seed,
            camera_names=resolved.views,
            intrinsics=intrinsics,
            extrinsics=extrinsics,
            task=task,
        )
    except ValueError as exc:
        raise LerobotFormatError(f"{where}: {exc}") from None


def _resize(array: np.ndarray, size: tuple[int, int], interpolation: int) -> np.ndarray:
    """``array`` [L, h, w, ...] resized to ``size`` (W, H) frame by frame, or as it is when it has that size."""
    W, H = size
    if array.shape[1:3] == (H, W):
        return array
    out = np.stack([cv2.resize(frame, (W, H), interpolation=interpolation) for frame in array])
    return out.reshape((array.shape[0], H, W) + array.shape[3:])


def episode_seed(dataset: str, episode_index: int) -> int:
    """A stable seed for an episode of a dataset without rac metadata: 63 bits of a hash of its name and index."""
    digest = hashlib.blake2b(f"{dataset}\0{episode_index}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") & (2**63 - 1)
