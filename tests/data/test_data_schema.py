from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rac_core.data import SyntheticEpisodes


@pytest.fixture
def replaced(small: SyntheticEpisodes):
    return lambda **changes: dataclasses.replace(small(0), **changes)


def test_synthetic_episode_is_valid_and_deterministic(small: SyntheticEpisodes) -> None:
    a, b = small(7), small(7)
    assert (a.length, a.num_views, a.image_size) == (6, 2, (8, 6))
    assert a.camera_names == ("front", "side")
    for name in ("images", "masks", "ee_state", "actions", "joints"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.images, small(8).images)
    assert a.masks.any() and not a.masks.all()


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"images": np.zeros((6, 2, 6, 8, 3), np.float32)}, "Episode.images: expected dtype uint8"),
        ({"images": np.zeros((6, 2, 6, 8), np.uint8)}, "Episode.images: expected [L, V, H, W, 3], got shape (6, 2, 6, 8)"),
        ({"masks": np.zeros((6, 2, 6, 9), bool)}, "Episode.masks: expected [L, V, H, W] = [6, 2, 6, 8], got shape [6, 2, 6, 9]"),
        ({"depth": np.zeros((6, 2, 6, 8), np.float64)}, "Episode.depth: expected dtype float32"),
        ({"actions": np.zeros((6, 5), np.float32)}, "Episode.actions: expected [L - 1, 5] = [5, 5], got shape [6, 5]"),
        ({"ee_state": np.full((6, 5), np.nan, np.float32)}, "Episode.ee_state: contains NaN"),
        ({"joints": np.zeros((6, 0), np.float32)}, "Episode.joints: expected [L, J] = [6, J >= 1]"),
        ({"object_poses": np.zeros((6, 2, 3), np.float32)}, "Episode.object_poses: expected [L, N, 7]"),
        ({"intrinsics": np.zeros((1, 3, 3))}, "Episode.intrinsics: expected [V, 3, 3] = [2, 3, 3], got shape [1, 3, 3]"),
        ({"gripper": [0.0] * 6}, "Episode.gripper: expected a numpy array float32 [L], got list"),
        ({"camera_names": ("front", "front")}, "Episode.camera_names: expected 2 unique non-empty names"),
        ({"robot": ""}, "Episode.robot: expected a non-empty string"),
        ({"seed": 2**70}, "Episode.seed: expected an integer that fits in int64"),
    ],
)
def test_invalid_fields_are_named(replaced, changes: dict, message: str) -> None:
    with pytest.raises(ValueError) as info:
        replaced(**changes)
    assert message in str(info.value)


def test_single_frame_episode_is_rejected(replaced, small: SyntheticEpisodes) -> None:
    with pytest.raises(ValueError, match="at least 2 frames"):
        replaced(images=small(0).images[:1])


def test_depth_is_optional_and_lists_become_tuples(replaced) -> None:
    ep = replaced(depth=None, camera_names=["a", "b"], seed=np.int64(3))
    assert ep.depth is None and ep.camera_names == ("a", "b") and type(ep.seed) is int
