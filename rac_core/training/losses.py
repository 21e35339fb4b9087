"""Reconstruction losses: world pixels only (robot-aware models) or the whole image (VF baselines)."""

from __future__ import annotations

import torch

from rac_core.images import moving_world_pixels

__all__ = ["image_l1", "motion_weights", "world_l1"]


def world_l1(prediction: torch.Tensor, target: torch.Tensor, robot_mask: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Mean absolute error over world pixels, per image (the paper's L_w).

    Robot pixels of the target frame are left out and the sum is divided by the number of world
    pixel values, so images with a large robot are not down-weighted. An image with no world pixel
    contributes 0.

    Args:
        prediction, target: [..., 3, H, W].
        robot_mask: [..., H, W] bool, True on the target's robot pixels.
        weights: [..., H, W] per-pixel weight of the error (:func:`motion_weights`); None is 1.
            The divisor stays the number of world pixel values.

    Returns:
        [...] loss per image.
    """
    world = (~robot_mask).to(prediction.dtype)
    count = world.sum((-2, -1)) * prediction.shape[-3]
    if weights is not None:
        world = world * weights
    error = ((prediction - target).abs() * world.unsqueeze(-3)).sum((-3, -2, -1))
    return error / count.clamp_min(1.0)


def image_l1(prediction: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Mean absolute error over every pixel, per image: [..., 3, H, W] -> [...]; ``weights`` [..., H, W] as in :func:`world_l1`."""
    error = (prediction - target).abs()
    if weights is not None:
        error = error * weights.unsqueeze(-3)
    return error.mean((-3, -2, -1))


def motion_weights(images: torch.Tensor, robot_masks: torch.Tensor, weight: float) -> torch.Tensor:
    """Per-pixel loss weights that make the world's motion count: 1, and 1 + ``weight`` where it moved.

    A random-action data set moves its objects in a minority of its frames, and an object covers a
    few dozen of the image's pixels, so under the plain L1 a model that never moves anything loses
    almost nothing. These weights raise the pixels where the world changed from the previous true
    frame, away from the robot (:func:`rac_core.images.moving_world_pixels`), the same for every kind.

    Args:
        images: [N, T+1, 3, H, W] float in [0, 1], the true frames.
        robot_masks: [N, T+1, H, W] bool.
        weight: extra weight of a moving pixel (>= 0).

    Returns:
        [N, T, H, W] weights of the T target frames.
    """
    moving = moving_world_pixels(images[:, :-1], images[:, 1:], robot_masks[:, :-1], robot_masks[:, 1:])
    return 1.0 + weight * moving.to(images.dtype)
