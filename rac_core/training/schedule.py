"""Scheduled sampling: move training from 1-step to T-step prediction.

At optimizer step ``s`` each input frame after the first is the ground truth with probability
``k / (k + exp(s / k))`` and the model's own previous prediction otherwise. The probability starts
at k / (k + 1) (almost pure teacher forcing), is 1/2 at ``s = k ln k`` (33 000 steps for k = 4000)
and tends to 0 (pure T-step rollouts).
"""

from __future__ import annotations

import math

import torch

__all__ = ["teacher_probability", "teacher_mask"]


def teacher_probability(step: int, k: float) -> float:
    """Probability of feeding the ground-truth frame at optimizer step ``step``."""
    if k <= 0:
        raise ValueError(f"scheduled sampling k must be positive, got {k}")
    exponent = step / k
    if exponent > 700:  # exp would overflow; the probability is 0 to double precision anyway
        return 0.0
    return k / (k + math.exp(exponent))


def teacher_mask(batch: int, steps: int, probability: float, generator: torch.Generator, device: torch.device | str = "cpu") -> torch.Tensor:
    """[batch, steps] bool: True where step t's input is ground truth; column 0 is always True."""
    mask = torch.rand(batch, steps, generator=generator, device=device) < probability
    mask[:, 0] = True
    return mask
