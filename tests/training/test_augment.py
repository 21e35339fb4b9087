"""Random static occluders added to robot masks (robot-aware training augmentation)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from push_scenes import TINY, PushScenes

from rac_core.training import TrainConfig, train
from rac_core.training.augment import add_occluders


def masks(n: int = 64) -> torch.Tensor:
    m = torch.zeros(n, 6, 48, 64, dtype=torch.bool)
    m[:, :, 30:40, 10:20] = True  # the robot
    return m


def test_occluders_are_static_rectangles_added_to_the_robot() -> None:
    original = masks()
    out = add_occluders(original, 1.0, torch.Generator().manual_seed(0))
    assert out.shape == original.shape and out.dtype == torch.bool
    assert bool((out | original).eq(out).all()), "the robot's own pixels stay robot"
    assert bool((out == out[:, :1]).all()), "an occluder is the same in every frame"
    added = (out & ~original).flatten(1).any(1)
    assert bool(added.all())
    share = out[:, 0].float().mean((1, 2))
    assert float(share.max()) <= 2 * 0.5 * 0.5 + 10 * 10 / (48 * 64) + 1e-6


def test_probability_picks_a_share_of_the_sequences() -> None:
    original = masks(2000)
    assert add_occluders(original, 0.0, torch.Generator()) is original
    out = add_occluders(original, 0.3, torch.Generator().manual_seed(1))
    share = float((out != original).flatten(1).any(1).float().mean())
    assert share == pytest.approx(0.3, abs=0.04)


def test_same_generator_state_gives_the_same_occluders() -> None:
    a = add_occluders(masks(), 0.5, torch.Generator().manual_seed(3))
    b = add_occluders(masks(), 0.5, torch.Generator().manual_seed(3))
    assert torch.equal(a, b)


def test_bad_probability_is_rejected() -> None:
    with pytest.raises(ValueError, match="probability"):
        add_occluders(masks(2), 1.5, torch.Generator())


def test_training_with_occluders_changes_what_the_loss_counts(tmp_path: Path) -> None:
    scenes = PushScenes(size=8, seed=0)
    settings = dict(TINY, kind="ra", steps=2, batch_size=4, log_every=1, checkpoint_every=10, image_every=10)
    plain = train(TrainConfig(**settings), [scenes], tmp_path / "plain", progress=False)
    again = train(TrainConfig(**settings), [scenes], tmp_path / "again", progress=False)
    occluded = train(TrainConfig(**settings, occluder_probability=1.0), [scenes], tmp_path / "occluded", progress=False)
    assert [h["l1"] for h in plain.history] == [h["l1"] for h in again.history]
    assert [h["l1"] for h in occluded.history] != [h["l1"] for h in plain.history]
