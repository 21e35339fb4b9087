from __future__ import annotations

import math

import pytest
import torch

from rac_core.training.schedule import teacher_mask, teacher_probability


def test_probability_follows_k_over_k_plus_exp() -> None:
    assert teacher_probability(0, 4000) == pytest.approx(4000 / 4001)
    assert teacher_probability(int(4000 * math.log(4000)), 4000) == pytest.approx(0.5, abs=1e-3)
    assert teacher_probability(150_000, 4000) < 1e-12
    assert teacher_probability(10**9, 4000) == 0.0
    values = [teacher_probability(s, 100) for s in range(0, 2000, 100)]
    assert values == sorted(values, reverse=True)
    with pytest.raises(ValueError, match="must be positive"):
        teacher_probability(0, 0)


def test_mask_keeps_the_first_input_and_draws_the_rest() -> None:
    mask = teacher_mask(2000, 5, 0.3, torch.Generator().manual_seed(0))
    assert mask.shape == (2000, 5) and bool(mask[:, 0].all())
    assert abs(float(mask[:, 1:].float().mean()) - 0.3) < 0.02
    assert not bool(teacher_mask(10, 5, 0.0, torch.Generator())[:, 1:].any())
