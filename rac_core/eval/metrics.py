"""Prediction metrics: PSNR and SSIM over world pixels only, and the paper's zeroed-robot variant.

Two ways to keep the robot out of an image metric:

* **world** (:func:`psnr` / :func:`ssim` with ``robot_mask``): only world pixels count. PSNR comes
  from the mean squared error over world pixels; SSIM's local statistics are computed with windows
  restricted to world pixels (a normalised, masked Gaussian filter) and the SSIM map is averaged
  over world pixels. Nothing inside the robot mask can change the score.
* **zeroed** (:func:`zeroed_psnr` / :func:`zeroed_ssim`, what the paper reports): robot pixels are
  set to black in both images and the ordinary metric is taken over the whole image. The robot
  region then matches perfectly and counts as error-free pixels, which inflates the score the more
  of the image the robot covers.

All functions take float images ``[..., 3, H, W]`` in [0, 1] and bool robot masks ``[..., H, W]``,
and return one value per image ``[...]``. They compute in float64.
"""

from __future__ import annotations

import math

import torch

__all__ = [
    "PSNR_CAP_DB",
    "psnr",
    "ssim",
    "ssim_map",
    "zero_robot",
    "zeroed_psnr",
    "zeroed_ssim",
    "prediction_metrics",
    "METRICS",
]

PSNR_CAP_DB = 100.0
"""PSNR of identical images (an MSE of 0 would give infinity)."""

METRICS = ("world_psnr", "world_ssim", "zeroed_psnr", "zeroed_ssim")
"""Names returned by :func:`prediction_metrics`; higher is better for all."""

_SSIM_SIGMA = 1.5
_SSIM_RADIUS = 5  # 11-tap window, as in Wang et al. (2004)
_C1 = 0.01**2
_C2 = 0.03**2


def _world(robot_mask: torch.Tensor | None, like: torch.Tensor) -> torch.Tensor:
    """[..., 1, H, W] float64 weight: 1 on counted pixels."""
    if robot_mask is None:
        return torch.ones(*like.shape[:-3], 1, *like.shape[-2:], dtype=torch.float64, device=like.device)
    if tuple(robot_mask.shape) != tuple(like.shape[:-3]) + tuple(like.shape[-2:]):
        raise ValueError(f"robot_mask must be [..., H, W] matching images {tuple(like.shape)}, got {tuple(robot_mask.shape)}")
    return (~robot_mask.bool()).unsqueeze(-3).to(torch.float64)


def _check(prediction: torch.Tensor, target: torch.Tensor) -> None:
    if prediction.shape != target.shape or prediction.ndim < 3 or prediction.shape[-3] != 3:
        raise ValueError(f"prediction and target must both be [..., 3, H, W], got {tuple(prediction.shape)} and {tuple(target.shape)}")


def psnr(prediction: torch.Tensor, target: torch.Tensor, robot_mask: torch.Tensor | None = None, cap_db: float = PSNR_CAP_DB) -> torch.Tensor:
    """Peak signal-to-noise ratio in dB (peak 1.0) over the pixels outside ``robot_mask`` (all if None).

    Identical images give ``cap_db``; an image without a world pixel gives nan.
    """
    _check(prediction, target)
    weight = _world(robot_mask, prediction)
    error = ((prediction.double() - target.double()) ** 2 * weight).sum((-3, -2, -1))
    count = weight.sum((-3, -2, -1)) * 3
    mse = error / count
    value = -10.0 * torch.log10(mse)
    return value.clamp(max=cap_db).where(count > 0, torch.full_like(value, math.nan))


def _gaussian_kernel(device: torch.device) -> torch.Tensor:
    x = torch.arange(-_SSIM_RADIUS, _SSIM_RADIUS + 1, dtype=torch.float64, device=device)
    kernel = torch.exp(-(x**2) / (2 * _SSIM_SIGMA**2))
    return kernel / kernel.sum()


def _band(size: int, kernel: torch.Tensor) -> torch.Tensor:
    """[size, size] matrix applying the symmetric 1-D ``kernel`` with zeros outside the image."""
    radius = kernel.numel() // 2
    index = torch.arange(size, device=kernel.device)
    offset = index[None, :] - index[:, None]
    inside = offset.abs() <= radius
    band = torch.zeros(size, size, dtype=kernel.dtype, device=kernel.device)
    band[inside] = kernel[(offset + radius)[inside]]
    return band


def _blur(x: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
    """Separable Gaussian filter of [..., H, W] with zeros outside the image.

    Two matrix products with banded matrices: on CPU float64 they are ~10x faster than grouped
    convolutions, which have no fast float64 kernel.
    """
    height, width = x.shape[-2:]
    return _band(height, kernel) @ (x @ _band(width, kernel))


def ssim_map(prediction: torch.Tensor, target: torch.Tensor, robot_mask: torch.Tensor | None = None) -> torch.Tensor:
    """Per-pixel SSIM [..., H, W] (Gaussian window, sigma 1.5, averaged over colour channels).

    Each local mean, variance and covariance is a Gaussian-weighted average over the pixels outside
    ``robot_mask`` only, renormalised by the weight the window keeps (at image borders and at the
    robot's edge). Values on robot pixels are meaningless; :func:`ssim` leaves them out.
    """
    _check(prediction, target)
    lead = prediction.shape[:-3]
    height, width = prediction.shape[-2:]
    x = prediction.double().reshape(-1, 3, height, width)
    y = target.double().reshape(-1, 3, height, width)
    weight = _world(robot_mask, prediction).reshape(-1, 1, height, width)
    moments = torch.cat([weight, x * weight, y * weight, x * x * weight, y * y * weight, x * y * weight], dim=1)
    blurred = _blur(moments, _gaussian_kernel(x.device))  # one pass over all 16 moment channels
    norm = blurred[:, :1].clamp_min(1e-12)
    mu_x, mu_y, xx, yy, xy = (blurred[:, 1 + 3 * i : 4 + 3 * i] / norm for i in range(5))
    var_x = xx - mu_x**2
    var_y = yy - mu_y**2
    cov = xy - mu_x * mu_y
    value = ((2 * mu_x * mu_y + _C1) * (2 * cov + _C2)) / ((mu_x**2 + mu_y**2 + _C1) * (var_x + var_y + _C2))
    return value.mean(1).reshape(*lead, height, width)


def ssim(prediction: torch.Tensor, target: torch.Tensor, robot_mask: torch.Tensor | None = None) -> torch.Tensor:
    """Structural similarity over the pixels outside ``robot_mask`` (all if None).

    The :func:`ssim_map` computed with windows restricted to those pixels, averaged over them.
    Identical images give 1; an image without a world pixel gives nan.
    """
    weight = _world(robot_mask, prediction).squeeze(-3)
    count = weight.sum((-2, -1))
    value = (ssim_map(prediction, target, robot_mask) * weight).sum((-2, -1)) / count.clamp_min(1.0)
    return value.where(count > 0, torch.full_like(value, math.nan))


def zero_robot(images: torch.Tensor, robot_mask: torch.Tensor) -> torch.Tensor:
    """Images [..., 3, H, W] with the pixels of ``robot_mask`` [..., H, W] set to 0."""
    return images * (~robot_mask.bool()).unsqueeze(-3).to(images.dtype)


def zeroed_psnr(prediction: torch.Tensor, target: torch.Tensor, robot_mask: torch.Tensor) -> torch.Tensor:
    """The paper's "world PSNR": robot pixels zeroed in both images, PSNR over the whole image."""
    return psnr(zero_robot(prediction, robot_mask), zero_robot(target, robot_mask))


def zeroed_ssim(prediction: torch.Tensor, target: torch.Tensor, robot_mask: torch.Tensor) -> torch.Tensor:
    """The paper's "world SSIM": robot pixels zeroed in both images, SSIM over the whole image."""
    return ssim(zero_robot(prediction, robot_mask), zero_robot(target, robot_mask))


def prediction_metrics(prediction: torch.Tensor, target: torch.Tensor, robot_masks: torch.Tensor) -> dict[str, torch.Tensor]:
    """Every metric of :data:`METRICS` per sequence, averaged over the predicted steps.

    Args:
        prediction, target: [N, T, 3, H, W] predicted and true frames 1..T.
        robot_masks: [N, T, H, W] bool robot masks of the true frames.

    Returns:
        name -> [N] float64 (steps without a world pixel are left out of the average).
    """
    if prediction.ndim != 5:
        raise ValueError(f"prediction must be [N, T, 3, H, W], got {tuple(prediction.shape)}")
    per_step = {
        "world_psnr": psnr(prediction, target, robot_masks),
        "world_ssim": ssim(prediction, target, robot_masks),
        "zeroed_psnr": zeroed_psnr(prediction, target, robot_masks),
        "zeroed_ssim": zeroed_ssim(prediction, target, robot_masks),
    }
    return {name: values.nanmean(1) for name, values in per_step.items()}
