"""Image grids of rollouts: one row per sequence (truth, masks, predictions), one column per frame."""

from __future__ import annotations

from typing import Sequence

import torch

__all__ = ["mask_frames", "image_grid"]


def mask_frames(masks: torch.Tensor) -> torch.Tensor:
    """Bool masks [..., H, W] -> float images [..., 3, H, W] (robot white, world black)."""
    return masks.to(torch.float32).unsqueeze(-3).expand(*masks.shape[:-2], 3, *masks.shape[-2:])


def image_grid(rows: Sequence[torch.Tensor], pad: int = 1) -> torch.Tensor:
    """Tile rows of frames into one image.

    Args:
        rows: each [F_i, 3, H, W] float in [0, 1]; shorter rows are right-aligned so that frame
            columns line up when a row of predictions lacks the start frame.
        pad: pixels of grey between frames.

    Returns:
        [3, rows * (H + pad) + pad, columns * (W + pad) + pad] float in [0, 1].
    """
    if not rows:
        raise ValueError("image_grid needs at least one row")
    _, _, height, width = rows[0].shape
    columns = max(r.shape[0] for r in rows)
    grid = torch.full((3, len(rows) * (height + pad) + pad, columns * (width + pad) + pad), 0.5)
    for i, row in enumerate(rows):
        if tuple(row.shape[1:]) != (3, height, width):
            raise ValueError(f"row {i} has frames {tuple(row.shape[1:])}, expected {(3, height, width)}")
        offset = columns - row.shape[0]
        for j, frame in enumerate(row.detach().float().cpu().clamp(0, 1)):
            y = pad + i * (height + pad)
            x = pad + (offset + j) * (width + pad)
            grid[:, y : y + height, x : x + width] = frame
    return grid
