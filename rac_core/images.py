"""The one place where images change convention: uint8 [..., H, W, 3] <-> float [..., 3, H, W] in [0, 1];
and robot masks grown by a margin."""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["MOTION_CHANGE", "MOTION_MARGIN", "to_model", "to_uint8", "goal_images_for", "grow_masks", "moving_world_pixels", "push_pull_inpaint"]


def to_model(images: torch.Tensor, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """uint8 ``[..., H, W, 3]`` -> float ``[..., 3, H, W]`` in [0, 1]."""
    if images.dtype != torch.uint8 or images.shape[-1] != 3:
        raise ValueError(f"expected uint8 images [..., H, W, 3], got {images.dtype} {tuple(images.shape)}")
    return images.movedim(-1, -3).to(dtype) / 255.0


def to_uint8(images: torch.Tensor) -> torch.Tensor:
    """float ``[..., 3, H, W]`` in [0, 1] -> uint8 ``[..., H, W, 3]`` (values are clamped)."""
    if images.shape[-3] != 3:
        raise ValueError(f"expected float images [..., 3, H, W], got {tuple(images.shape)}")
    return (images.detach().clamp(0, 1) * 255.0).round().to(torch.uint8).movedim(-3, -1)


def goal_images_for(predicted: torch.Tensor, goal_images: torch.Tensor) -> torch.Tensor:
    """Goal images uint8 ``[V, H, W, 3]`` as float ``[V, 3, H, W]`` matching predictions ``[B, T, V, 3, H, W]``.

    Raises:
        ValueError: the predictions are not ``[B, T, V, 3, H, W]`` or the goal does not match their
            views and size (the message gives both shapes).
    """
    if predicted.ndim != 6 or predicted.shape[3] != 3:
        raise ValueError(f"predicted images must be [B, T, V, 3, H, W], got {tuple(predicted.shape)}")
    V, _, H, W = predicted.shape[2:]
    if tuple(goal_images.shape) != (V, H, W, 3):
        raise ValueError(
            f"goal images have shape {tuple(goal_images.shape)} but predicted images {tuple(predicted.shape)} "
            f"need goal images [V, H, W, 3] = {[V, H, W, 3]}"
        )
    return to_model(goal_images, predicted.dtype).to(predicted.device)


def grow_masks(masks: torch.Tensor, pixels: int) -> torch.Tensor:
    """Bool masks ``[..., H, W]`` grown by ``pixels`` in every direction (a square neighbourhood); 0 returns them as bool."""
    if pixels < 0:
        raise ValueError(f"masks can only grow by >= 0 pixels, got {pixels}")
    if pixels == 0:
        return masks.bool()
    flat = masks.reshape(-1, 1, *masks.shape[-2:]).to(torch.float32)
    return F.max_pool2d(flat, 2 * pixels + 1, stride=1, padding=pixels).reshape(masks.shape) > 0


MOTION_CHANGE = 0.1
"""Colour change (in [0, 1] units, in some channel) that makes a world pixel one where the world moved."""

MOTION_MARGIN = 2
"""Pixels from the robot within which a change is not counted as the world's: a mask's anti-aliased
border blends the moving robot's colour into the world pixels next to it."""


def moving_world_pixels(
    before: torch.Tensor,
    after: torch.Tensor,
    robot_before: torch.Tensor,
    robot_after: torch.Tensor,
    margin: int = MOTION_MARGIN,
    change: float = MOTION_CHANGE,
) -> torch.Tensor:
    """Where the world itself changed between two true frames: an object moved, pushed or not.

    A pixel counts when its colour changed by more than ``change`` in some channel and it lies more
    than ``margin`` pixels from the robot in both frames (so neither the robot nor its border is in it).

    Args:
        before, after: [..., 3, H, W] float in [0, 1] (broadcastable against each other).
        robot_before, robot_after: [..., H, W] bool robot masks of the two frames.

    Returns:
        [..., H, W] bool.
    """
    changed = (after - before).abs().amax(-3) > change
    return changed & ~grow_masks(robot_before, margin) & ~grow_masks(robot_after, margin)


def push_pull_inpaint(image: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    """Hidden pixels replaced by a push-pull average of the visible pixels around them.

    The visible pixels are averaged down an image pyramid (2 x 2 per level) and the coarse
    averages pulled back up, each level keeping its own average where its cell is partly visible
    (weighted by the visible share), so a hole takes the colour of its nearest surroundings and a
    large hole a smooth blend of them. Visible pixels are returned unchanged.

    Args:
        image: [N, C, H, W].
        keep: [N, 1, H, W] float, 1 where visible, 0 where hidden.

    Returns:
        [N, C, H, W]; all zeros where nothing is visible at all.
    """
    weighted, weight = image * keep, keep
    levels = []
    while min(weight.shape[-2:]) > 1:
        levels.append((weighted, weight))
        weighted = F.avg_pool2d(weighted, 2, ceil_mode=True)
        weight = F.avg_pool2d(weight, 2, ceil_mode=True)
    # weighted / weight is the visible mean of a cell; the blend weighted + (1 - weight) * coarser
    # keeps that mean in proportion to the visible share and takes the rest from the coarser level.
    estimate = weighted / weight.clamp(min=1e-6)
    for weighted, weight in reversed(levels):
        coarse = F.interpolate(estimate, size=weight.shape[-2:], mode="nearest")
        estimate = weighted + (1.0 - weight) * coarse
    return estimate
