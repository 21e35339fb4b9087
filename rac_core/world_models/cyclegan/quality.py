"""How well a translator does its two jobs, measured without paired images.

No image shows the Franka's scene with an SO-101 in its place, so a translation cannot be scored
against a truth. Two figures can be measured honestly instead:

* **world PSNR**: PSNR between translated and input images over the pixels outside the robot mask
  (in dB; inf when they are equal). The translator should restyle the robot and keep the scene:
  a low figure means it repaints the table and the objects too.
* **robot colour distance**: the Frechet distance between Gaussians fitted to the RGB values of
  the robot pixels, translated target-robot pixels against real source-robot pixels
  (``|mu_1 - mu_2|^2 + tr(S_1 + S_2 - 2 (S_1 S_2)^(1/2))``, RGB in [0, 1]), reported next to the same
  distance for the untranslated target-robot pixels. A translator that makes the robot look like
  the source robot brings it down; it says nothing about shape, only colour statistics.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import torch

__all__ = ["TranslationQuality", "colour_frechet_distance", "translation_quality", "world_psnr"]

Translate = Callable[[torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class TranslationQuality:
    """The figures of :func:`translation_quality` (see the module docstring).

    Attributes:
        world_psnr_db: PSNR of translated vs input images over world pixels, dB (inf: unchanged).
        robot_colour_distance: Frechet distance of translated target-robot vs source-robot RGB.
        robot_colour_distance_untranslated: the same for the untranslated target-robot pixels.
        frames: target frames scored.
        target_robot_pixels, source_robot_pixels: robot pixels the colour statistics came from.
    """

    world_psnr_db: float
    robot_colour_distance: float
    robot_colour_distance_untranslated: float
    frames: int
    target_robot_pixels: int
    source_robot_pixels: int

    def to_dict(self) -> dict[str, float | int | None]:
        """JSON-able (inf written as None)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}

    def describe(self) -> str:
        return (
            f"world PSNR {self.world_psnr_db:.2f} dB over {self.frames} frame(s); robot colour distance to the source robot "
            f"{self.robot_colour_distance:.4f} translated vs {self.robot_colour_distance_untranslated:.4f} untranslated"
        )


def world_psnr(a: torch.Tensor, b: torch.Tensor, robot_masks: torch.Tensor) -> float:
    """PSNR in dB of ``a`` vs ``b`` (``[N, 3, H, W]`` in [0, 1]) over pixels where ``robot_masks [N, H, W]`` is False."""
    world = ~robot_masks.bool().unsqueeze(1).expand_as(a)
    if not bool(world.any()):
        raise ValueError("no world pixels to score: every pixel is robot")
    mse = float(((a.double() - b.double()) ** 2)[world].mean())
    return math.inf if mse == 0.0 else 10.0 * math.log10(1.0 / mse)


def _robot_pixels(images: torch.Tensor, masks: torch.Tensor, what: str) -> torch.Tensor:
    """RGB values ``[P, 3]`` float64 of the pixels where ``masks [N, H, W]`` is True."""
    pixels = images.double().movedim(1, -1)[masks.bool()]
    if pixels.shape[0] < 2:
        raise ValueError(f"{what} has {pixels.shape[0]} robot pixel(s): colour statistics need at least 2")
    return pixels


def _sqrt_psd(matrix: torch.Tensor) -> torch.Tensor:
    values, vectors = torch.linalg.eigh(matrix)
    return vectors @ torch.diag(values.clamp(min=0).sqrt()) @ vectors.T


def colour_frechet_distance(x: torch.Tensor, y: torch.Tensor) -> float:
    """Frechet distance between Gaussians fitted to two sets of RGB values ``[P, 3]`` and ``[Q, 3]``."""
    mu_x, mu_y = x.mean(0), y.mean(0)
    cov_x, cov_y = torch.cov(x.T), torch.cov(y.T)
    root = _sqrt_psd(cov_x)
    # tr((S_x S_y)^(1/2)) = tr((S_x^(1/2) S_y S_x^(1/2))^(1/2)), whose argument is symmetric PSD.
    cross = torch.linalg.eigvalsh(root @ cov_y @ root).clamp(min=0).sqrt().sum()
    distance = float(((mu_x - mu_y) ** 2).sum() + torch.trace(cov_x) + torch.trace(cov_y) - 2 * cross)
    return max(distance, 0.0)  # rounding can leave -1e-17 for equal sets


def translation_quality(
    translate: Translate,
    target_frames: torch.Tensor,
    target_masks: torch.Tensor,
    source_frames: torch.Tensor,
    source_masks: torch.Tensor,
) -> TranslationQuality:
    """Score a translator A -> B on held-out frames.

    Args:
        translate: ``[N, 3, H, W] -> [N, 3, H, W]`` float in [0, 1], e.g. :meth:`Translator.translate`.
        target_frames: ``[N, 3, H, W]`` float in [0, 1], images of the target (test-time) robot, domain A.
        target_masks: ``[N, H, W]`` bool, its robot pixels.
        source_frames: ``[M, 3, H, W]`` float in [0, 1], images of the source (train-time) robot, domain B.
        source_masks: ``[M, H, W]`` bool, its robot pixels.

    Raises:
        ValueError: shapes disagree, or there are no world pixels or fewer than 2 robot pixels.
    """
    if target_frames.ndim != 4 or target_frames.shape[1] != 3 or tuple(target_masks.shape) != (target_frames.shape[0], *target_frames.shape[2:]):
        raise ValueError(f"target frames must be [N, 3, H, W] with masks [N, H, W], got {tuple(target_frames.shape)} and {tuple(target_masks.shape)}")
    if source_frames.ndim != 4 or source_frames.shape[1] != 3 or tuple(source_masks.shape) != (source_frames.shape[0], *source_frames.shape[2:]):
        raise ValueError(f"source frames must be [M, 3, H, W] with masks [M, H, W], got {tuple(source_frames.shape)} and {tuple(source_masks.shape)}")
    translated = translate(target_frames).to(target_frames.device)
    if translated.shape != target_frames.shape:
        raise ValueError(f"the translator returned {tuple(translated.shape)} for frames {tuple(target_frames.shape)}")
    source = _robot_pixels(source_frames, source_masks, "the source frames")
    return TranslationQuality(
        world_psnr_db=world_psnr(translated, target_frames, target_masks),
        robot_colour_distance=colour_frechet_distance(_robot_pixels(translated, target_masks, "the target frames"), source),
        robot_colour_distance_untranslated=colour_frechet_distance(_robot_pixels(target_frames, target_masks, "the target frames"), source),
        frames=int(target_frames.shape[0]),
        target_robot_pixels=int(target_masks.bool().sum()),
        source_robot_pixels=int(source_masks.bool().sum()),
    )
