"""The motion-weighted loss: pixels where the world moved, away from the robot, count more."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from pydantic import ValidationError
from push_scenes import TINY, PushScenes

from rac_core.images import moving_world_pixels
from rac_core.training import TrainConfig, train
from rac_core.training.losses import image_l1, motion_weights, world_l1

H, W = 12, 16


def sliding_block() -> tuple[torch.Tensor, torch.Tensor]:
    """A grey world; a white 2 x 2 block moves 1 px right per frame at the top; the robot is the bottom-left corner."""
    images = torch.full((1, 4, 3, H, W), 0.5)
    for t in range(4):
        images[0, t, :, 1:3, 8 + t : 10 + t] = 1.0
    masks = torch.zeros(1, 4, H, W, dtype=torch.bool)
    masks[:, :, 8:, :4] = True
    images[0, :, :, 8:, :4] = 0.0
    return images, masks


def test_moving_pixels_are_the_block_s_trailing_and_leading_columns() -> None:
    images, masks = sliding_block()
    moving = moving_world_pixels(images[:, :-1], images[:, 1:], masks[:, :-1], masks[:, 1:])
    assert moving.shape == (1, 3, H, W)
    for t in range(3):
        assert moving[0, t].nonzero()[:, 1].unique().tolist() == [8 + t, 10 + t]  # left column vacated, right one entered
        assert int(moving[0, t].sum()) == 4


def test_changes_next_to_the_robot_are_not_the_world_s() -> None:
    images, masks = sliding_block()
    moved_robot = masks.clone()
    moved_robot[:, 1:, 8:, 4] = True  # the robot grows by a column: its border pixels change colour
    images[0, 1:, :, 8:, 4] = 0.0
    moving = moving_world_pixels(images[:, :-1], images[:, 1:], moved_robot[:, :-1], moved_robot[:, 1:])
    assert not moving[..., :, :7].any()
    assert int(moving.sum()) == 12  # the block only


def test_weights_raise_the_moving_pixels_in_both_losses() -> None:
    images, masks = sliding_block()
    weights = motion_weights(images, masks, 9.0)
    assert weights.shape == (1, 3, H, W) and set(weights.unique().tolist()) == {1.0, 10.0}
    target = images[:, 1:]
    prediction = images[:, :-1]  # each step predicts no motion: wrong exactly on the moving pixels
    plain, weighted = world_l1(prediction, target, masks[:, 1:]), world_l1(prediction, target, masks[:, 1:], weights)
    assert torch.allclose(weighted, 10.0 * plain)
    assert torch.allclose(image_l1(prediction, target, weights), 10.0 * image_l1(prediction, target))
    assert torch.equal(motion_weights(images, masks, 0.0), torch.ones(1, 3, H, W))


def test_training_with_a_motion_weight_changes_what_the_loss_counts(tmp_path: Path) -> None:
    scenes = PushScenes(size=8, seed=0)
    settings = dict(TINY, kind="ra", steps=2, batch_size=4, log_every=1, checkpoint_every=10, image_every=10)
    plain = train(TrainConfig(**settings), [scenes], tmp_path / "plain", progress=False)
    weighted = train(TrainConfig(**settings, motion_weight=20.0), [scenes], tmp_path / "weighted", progress=False)
    assert weighted.history[0]["l1"] > plain.history[0]["l1"]  # the same first step, the block's pixels counted 21 times
    with pytest.raises(ValidationError, match="motion_weight"):
        TrainConfig(**settings, motion_weight=-1.0)
