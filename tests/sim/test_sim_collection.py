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
