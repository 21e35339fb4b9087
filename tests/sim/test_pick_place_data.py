"""Grasping episodes: the noisy script lifts blocks, random episodes rarely do, both round-trip through collection."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rac_core.build import registered_spec
from rac_core.data import SequenceDataset, collect
from rac_core.sim.pick_place_data import PickPlaceEpisodes, PickPlacePolicyConfig
from rac_core.sim.scene import FRONT_VIEW, SIDE_VIEW, SceneConfig

LIFTED = 0.05  # block centre above the platform's top: it was carried


def _lifted(maker: PickPlaceEpisodes, seeds: range) -> int:
    return sum(int(maker(seed).object_poses[:, 0, 2].max() > LIFTED) for seed in seeds)


def test_scripted_episodes_lift_the_block_and_random_ones_do_not() -> None:
    spec, _ = registered_spec("so101")
    scripted = PickPlaceEpisodes(spec, policy=PickPlacePolicyConfig(length=16, scripted_share=1.0, flip=0.0))
    random = PickPlaceEpisodes(spec, policy=PickPlacePolicyConfig(length=16, scripted_share=0.0))
    assert _lifted(scripted, range(4)) >= 3
    assert _lifted(random, range(4)) <= 1


def test_episodes_are_5d_seeded_and_start_like_the_task() -> None:
    spec, _ = registered_spec("franka")
    maker = PickPlaceEpisodes(spec, policy=PickPlacePolicyConfig(length=6))
    first, again, other = maker(3), maker(3), maker(4)
    assert first.actions.shape == (5, 5) and first.task == "pick_place_random"
    np.testing.assert_array_equal(first.images, again.images)
    assert not np.array_equal(first.object_poses[0], other.object_poses[0])
    assert first.gripper[0] == 0.0  # the task's start: open gripper above the block
    assert np.all((first.actions[:, 4] >= 0.0) & (first.actions[:, 4] <= 1.0))


@pytest.mark.parametrize("bad", [{"scripted_share": 1.5}, {"flip": -0.1}, {"xyz_sigma": 0.0}])
def test_bad_policy_fields_are_named(bad: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        PickPlacePolicyConfig(**bad)


def test_two_view_collection_gives_one_dataset_per_view(tmp_path: Path) -> None:
    spec, _ = registered_spec("so101")
    maker = PickPlaceEpisodes(spec, policy=PickPlacePolicyConfig(length=6), scene=SceneConfig(cameras=[FRONT_VIEW, SIDE_VIEW]))
    collect(maker, episodes=2, out_dir=tmp_path, workers=1, seed=1, progress=False)
    front = SequenceDataset(tmp_path, n_past=1, n_future=5, action_dims=5, split="all", view="front")
    side = SequenceDataset(tmp_path, n_past=1, n_future=5, action_dims=5, split="all", view=1)
    assert len(front) == len(side) == 2
    assert front[0]["actions"].shape == (5, 5)
    assert not np.array_equal(front[0]["images"].numpy(), side[0]["images"].numpy())
