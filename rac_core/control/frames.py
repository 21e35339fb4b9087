"""An episode's pictures: the frames and goals kept as ``.npz`` and drawn into the episode GIF."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rac_core.io import atomic_path, atomic_write_bytes, encode_gif

__all__ = ["EpisodeFrames", "episode_gif_frames", "write_gif", "save_frames", "load_frames"]


@dataclass
class EpisodeFrames:
    """The pictures of one episode.

    Attributes:
        frames: [T + 1, V, H, W, 3] uint8 observations, the start included.
        goals: [G, V, H, W, 3] uint8 goal images.
        goal_index: [T + 1] which goal each frame was pursuing (the last frame: the last goal).
    """

    frames: np.ndarray
    goals: np.ndarray
    goal_index: list[int]


def episode_gif_frames(pictures: EpisodeFrames, scale: int = 4, goal_alpha: float = 0.35) -> np.ndarray:
    """GIF frames ``[T + 1, H * scale, 2 * W' * scale, 3]``: each observation with its goal blended in
    (left) beside the goal image itself (right); views are placed side by side (W' = V * W)."""
    frames = pictures.frames.astype(np.float32)  # [T+1, V, H, W, 3]
    goals = pictures.goals[pictures.goal_index].astype(np.float32)
    blended = (1 - goal_alpha) * frames + goal_alpha * goals
    row = np.concatenate([blended, goals], axis=1)  # [T+1, 2V, H, W, 3]
    tiles = np.concatenate(list(row.transpose(1, 0, 2, 3, 4)), axis=2)  # [T+1, H, 2V*W, 3]
    tiles = tiles.round().clip(0, 255).astype(np.uint8)
    return tiles.repeat(scale, axis=1).repeat(scale, axis=2)


def write_gif(path: Path, frames: np.ndarray, fps: float = 3.0) -> None:
    """Write ``frames [T, H, W, 3]`` uint8 as a looping GIF, atomically."""
    atomic_write_bytes(path, encode_gif(frames, fps))


def save_frames(path: Path, pictures: EpisodeFrames) -> None:
    """Keep an episode's frames and goals (compressed ``.npz``) for reports."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, frames=pictures.frames, goals=pictures.goals, goal_index=np.asarray(pictures.goal_index))


def load_frames(path: Path) -> EpisodeFrames:
    """The :class:`EpisodeFrames` written by :func:`save_frames`."""
    with np.load(path) as data:
        return EpisodeFrames(frames=data["frames"], goals=data["goals"], goal_index=data["goal_index"].tolist())
