"""Reconstruction losses: world pixels only (robot-aware models) or the whole image (VF baselines)."""

from __future__ import annotations

import torch

__all__ = ["world_l1", "image_l1"]


def world_l1(prediction: torch.Tensor, target: torch.Tensor, robot_mask: torch.Tensor) -> torch.Tensor:
    """Mean absolute error over world pixels, per image (the paper's L_w).

    Robot pixels of the target frame are left out and the sum is divided by the number of world
    pixel values, so images with a large robot are not down-weighted. An image with no world pixel
    contributes 0.

    Args:
        prediction, target: [..., 3, H, W].
        robot_mask: [..., H, W] bool, True on the target's robot pixels.

    Returns:
        [...] loss per image.
    """
    world = (~robot_mask).unsqueeze(-3).to(prediction.dtype)
    error = ((prediction - target).abs() * world).sum((-3, -2, -1))
    count = world.sum((-3, -2, -1)) * prediction.shape[-3]
    return error / count.clamp_min(1.0)


def image_l1(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean absolute error over every pixel, per image: [..., 3, H, W] -> [...]."""
    return (prediction - target).abs().mean((-3, -2, -1))
