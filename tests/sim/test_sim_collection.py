"""A tiny random-policy collection through rac_core.data.collect round-trips through SequenceDataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rac_core.build import registered_spec
from rac_core.data import SequenceDataset, collect, episode_seed
from rac_core.sim.collection import RandomEpisodes, RandomPolicyConfig


def test_collection_round_trips(tmp_path: Path) -> None:
    spec, variant = registered_spec("so101")
    maker = RandomEpisodes(spec, policy=RandomPolicyConfig(length=6), variant=variant)
    result = collect(maker, episodes=2, out_dir=tmp_path, episodes_per_shard=2, workers=1, seed=5, progress=False)
    assert result.episodes == 2 and result.frames == 12 and len(result.written) == 1

    dataset = SequenceDataset(tmp_path, n_past=1, n_future=5, split="all")
    assert len(dataset) == 2  # one 6-frame window per episode
    expected = {episode_seed(5, i): maker(episode_seed(5, i)) for i in range(2)}
    for i in range(len(dataset)):
        sample = dataset[i]
        episode = next(e for e in expected.values() if np.array_equal(e.images[:, 0], sample["images"].numpy()))
        np.testing.assert_array_equal(sample["masks"].numpy(), episode.masks[:, 0])
        np.testing.assert_array_equal(sample["states"].numpy(), episode.ee_state)
        np.testing.assert_array_equal(sample["actions"].numpy(), episode.actions)
        assert sample["robot"] == "so101"


def test_start_yaw_spreads_the_start_and_keeps_it_through_the_episode() -> None:
    """``start_yaw`` draws each start's yaw from [-start_yaw, start_yaw]; (dx, dy) actions leave it
    there. At 0 no yaw is drawn: the starts are those of a policy without the field."""
    spec, variant = registered_spec("franka")
    spread = RandomEpisodes(spec, policy=RandomPolicyConfig(length=3, start_yaw=np.pi / 2), variant=variant)
    yaws = np.array([spread(seed).ee_pose[:, 3] for seed in range(6)])  # [episodes, frames]
    assert np.all(np.abs(yaws[:, 0]) <= np.pi / 2 + 0.02), yaws[:, 0]
    assert np.ptp(yaws[:, 0]) > 0.5, f"six starts should spread over the range, got yaws {yaws[:, 0]}"
    np.testing.assert_allclose(yaws, yaws[:, :1].repeat(3, axis=1), atol=0.05)

    plain = RandomEpisodes(spec, policy=RandomPolicyConfig(length=2), variant=variant)
    zero = RandomEpisodes(spec, policy=RandomPolicyConfig(length=2, start_yaw=0.0), variant=variant)
    first, second = plain(3), zero(3)
    np.testing.assert_array_equal(first.joints, second.joints)
    assert abs(float(first.ee_pose[0, 3])) < 0.02
