"""Robot-mask augmentation for the robot-aware kinds: random static occluders.

A world model trained on one small robot only ever sees small robot regions; a larger target robot
(the Franka seen by a camera placed for the SO-101) hides far more of the image. Adding random
rectangles to a training sequence's robot masks, the same in every frame, shows the model robot
regions of other shapes and sizes: their pixels are zeroed in its input like robot pixels and left
out of the world-pixel loss, so it learns to predict the world around any silhouette.
"""

from __future__ import annotations

import torch

__all__ = ["add_occluders"]


def add_occluders(
    masks: torch.Tensor,
    probability: float,
    generator: torch.Generator,
    max_occluders: int = 2,
    max_size: float = 0.5,
) -> torch.Tensor:
    """Robot masks ``[N, T, H, W]`` bool with, for a ``probability`` share of the sequences, 1 to
    ``max_occluders`` random axis-aligned rectangles (sides up to ``max_size`` of the image) added to
    every frame."""
    if not 0.0 <= probability <= 1.0:
        raise ValueError(f"probability must be in [0, 1], got {probability}")
    if probability == 0.0:
        return masks
    n, _, height, width = masks.shape
    device = masks.device
    draw = lambda *shape: torch.rand(*shape, generator=generator, device=generator.device).to(device)  # noqa: E731
    size = (0.1 + (max_size - 0.1) * draw(n, max_occluders, 2)) * torch.tensor([width, height], device=device)
    corner = draw(n, max_occluders, 2) * (torch.tensor([width, height], device=device) - size)
    count = 1 + (draw(n) * max_occluders).long().clamp(max=max_occluders - 1)  # occluders per sequence
    used = torch.arange(max_occluders, device=device)[None] < count[:, None]  # [N, K]
    x = torch.arange(width, device=device) + 0.5
    y = torch.arange(height, device=device) + 0.5
    inside_x = (x >= corner[..., :1]) & (x < corner[..., :1] + size[..., :1])  # [N, K, W]
    inside_y = (y >= corner[..., 1:]) & (y < corner[..., 1:] + size[..., 1:])  # [N, K, H]
    boxes = (inside_y[..., :, None] & inside_x[..., None, :] & used[..., None, None]).any(1)  # [N, H, W]
    chosen = draw(n) < probability
    return masks | (boxes & chosen[:, None, None])[:, None]
