from __future__ import annotations

import os
import shutil
import tracemalloc
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from rac_core.data import (
    ImageSizeError,
    MixedDataset,
    SchemaVersionError,
    SequenceDataset,
    ShardWriter,
    SyntheticEpisodes,
    in_validation,
)
from rac_core.world_memory import WorldMemory


def test_samples_are_windows_of_the_episodes(write_shard, small, tmp_path: Path) -> None:
    write_shard("s.h5", [10, 11, 12])
    ds = SequenceDataset(tmp_path, n_past=2, n_future=1, view="side", action_dims=2, split="all")
    assert len(ds) == 3 * 4 and ds.num_episodes == 3  # 6 frames hold 4 windows of 3
    sample = ds[6]  # episode 1 (seed 11), frames 2..4
    assert set(sample) == {"images", "masks", "states", "actions", "robot"}
    ep = small(11)
    expected = {
        "images": (ep.images[2:5, 1], torch.uint8, (3, 6, 8, 3)),
        "masks": (ep.masks[2:5, 1], torch.bool, (3, 6, 8)),
        "states": (ep.ee_state[2:5], torch.float32, (3, 5)),
        "actions": (ep.actions[2:4, :2], torch.float32, (2, 2)),
    }
    for name, (array, dtype, shape) in expected.items():
        assert sample[name].dtype == dtype and tuple(sample[name].shape) == shape, name
        assert np.array_equal(sample[name].numpy(), array), name
    assert sample["robot"] == "synthetic"
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_world_memory_samples_remember_the_episode_up_to_the_window(write_shard, small, tmp_path: Path) -> None:
    write_shard("s.h5", [10, 11, 12])
    ds = SequenceDataset(tmp_path, n_past=1, n_future=2, view="side", action_dims=2, split="all", world_memory=True)
    sample = ds[5]  # episode 1 (seed 11), frames 1..3
    ep = small(11)
    expected = WorldMemory.from_frames(torch.from_numpy(ep.images[:2, 1:2]), torch.from_numpy(ep.masks[:2, 1:2]))
    assert sample["memory_colours"].dtype == torch.float32 and sample["memory_known"].dtype == torch.bool
    assert torch.equal(sample["memory_colours"], expected.colours[0]) and torch.equal(sample["memory_known"], expected.known[0])
    assert "memory_colours" not in SequenceDataset(tmp_path, n_future=2, view="side", action_dims=2, split="all")[5]


def test_defaults_match_the_paper_setup(tmp_path: Path) -> None:
    make = SyntheticEpisodes(length=31, image_size=(16, 12))
    with ShardWriter(tmp_path / "s.h5") as writer:
        writer.add(make(0))
    ds = SequenceDataset(tmp_path, split="all")  # 1 conditioning frame, 5 predicted
    assert len(ds) == 26 and ds[0]["images"].shape == (6, 12, 16, 3) and ds[0]["actions"].shape == (5, 5)


def test_split_is_disjoint_deterministic_and_stable_when_shards_are_added(write_shard, tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    write_shard("a.h5", range(40), folder=data)
    write_shard("b.h5", range(40, 80), folder=data)

    def ids(split: str, folder: Path = data) -> set:
        return set(SequenceDataset(folder, n_future=2, split=split, val_fraction=0.25, seed=3).episode_ids)

    train, val = ids("train"), ids("val")
    assert not train & val and len(train | val) == 80 and 8 <= len(val) <= 35
    assert ids("val") == val
    assert ids("val", shutil.copytree(data, tmp_path / "moved" / "data")) == val
    write_shard("c.h5", range(80, 120), folder=data)
    assert {e for e in ids("val") if e[0] != "c.h5"} == val
    assert in_validation("a.h5", 0, 0, 1.0) and not in_validation("a.h5", 0, 0, 0.0)
    assert set(SequenceDataset(data, n_future=2, split="val", val_fraction=0.25, seed=4).episode_ids) != ids("val")


@pytest.mark.parametrize("context", ["fork", "spawn"])
def test_dataloader_workers_read_the_same_samples(write_shard, tmp_path: Path, context: str) -> None:
    write_shard("a.h5", range(5))
    write_shard("b.h5", range(5, 10))
    ds = SequenceDataset(tmp_path, n_future=2, split="all")
    direct = [ds[i] for i in range(len(ds))]  # opens HDF5 files in this process before the workers start
    loader = DataLoader(ds, batch_size=4, num_workers=2, multiprocessing_context=context)
    batches = list(loader)
    for name in ("images", "masks", "states", "actions"):
        assert torch.equal(torch.cat([b[name] for b in batches]), torch.stack([s[name] for s in direct])), name
    assert batches[0]["robot"] == ["synthetic"] * 4


def test_index_of_10k_episodes_is_small_and_loads_no_images(tmp_path: Path) -> None:
    make = SyntheticEpisodes(length=8, image_size=(16, 12), objects=1)
    episodes = [make(seed) for seed in range(50)]
    with ShardWriter(tmp_path / "shard-0.h5") as writer:
        for i in range(1000):
            writer.add(episodes[i % 50])
    for k in range(1, 10):  # ten shards of 1000 episodes, images 16 x 12
        shutil.copy(tmp_path / "shard-0.h5", tmp_path / f"shard-{k}.h5")
    image_bytes = 10_000 * 8 * 16 * 12 * 4  # RGB + mask, uncompressed
    tracemalloc.start()
    try:
        ds = SequenceDataset(tmp_path, n_future=5, split="all")
        held, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert ds.num_episodes == 10_000 and len(ds) == 30_000
    assert held / 10_000 < 1024, f"{held / 10_000:.0f} bytes per episode in the index"  # 10k episodes: < 10 MB
    assert peak < image_bytes / 10, f"peak {peak} bytes while indexing: image data was read"
    assert not ds._open  # no file stays open after indexing


def test_corrupt_shards_are_skipped_with_a_warning(write_shard, tmp_path: Path) -> None:
    write_shard("a.h5", range(4))
    bad = write_shard("b.h5", range(4, 8))
    os.truncate(bad, bad.stat().st_size // 3)
    write_shard("c.h5", range(8, 12))
    with pytest.warns(UserWarning, match=r"skipping unreadable shard: .*b\.h5"):
        ds = SequenceDataset(tmp_path, n_future=2, split="all")
    assert ds.num_episodes == 8 and [info.path.name for info in ds.shards] == ["a.h5", "c.h5"]


def test_schema_and_image_size_mismatches_raise(write_shard, tmp_path: Path) -> None:
    a = write_shard("a.h5", range(2))
    other = write_shard("z.h5", range(2), make=SyntheticEpisodes(length=6, image_size=(10, 6), views=("front", "side")))
    with pytest.raises(ImageSizeError, match=rf"{other}: images are 10x6 \(W x H\), but {a} has 8x6"):
        SequenceDataset(tmp_path, split="all")
    with pytest.raises(ImageSizeError, match=rf"{a}: images are 8x6 \(W x H\), but image_size=64x48 was requested"):
        SequenceDataset(a, split="all", image_size=(64, 48))
    with h5py.File(a, "r+") as f:
        f.attrs["schema_version"] = 2
    with pytest.raises(SchemaVersionError, match=rf"{a}: schema version 2, but this rac-core reads schema version 1"):
        SequenceDataset(a, split="all")


def test_bad_arguments(write_shard, tmp_path: Path) -> None:
    path = write_shard("a.h5", range(2))
    with pytest.raises(ValueError, match="no view named 'top'; the shard has views \\['front', 'side'\\]"):
        SequenceDataset(path, view="top")
    with pytest.raises(ValueError, match="action_dims must be in 1..5"):
        SequenceDataset(path, action_dims=6)
    with pytest.raises(ValueError, match="no window of 7 frames"), pytest.warns(UserWarning, match="fewer than 7 frames"):
        SequenceDataset(path, n_future=6, split="all")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no readable shards"):
        SequenceDataset(tmp_path / "empty")


def test_mixed_dataset_weights_and_collation(tmp_path: Path, write_shard) -> None:
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
    write_shard("a.h5", range(10), make=SyntheticEpisodes(length=6, image_size=(8, 6), robot="widowx"), folder=tmp_path / "a")
    write_shard("b.h5", range(2), make=SyntheticEpisodes(length=6, image_size=(8, 6), robot="franka"), folder=tmp_path / "b")
    a = SequenceDataset(tmp_path / "a", n_future=2, split="all")
    b = SequenceDataset(tmp_path / "b", n_future=2, split="all")
    mixed = MixedDataset([a, b], weights=[1.0, 3.0])
    assert len(mixed) == len(a) + len(b) and mixed.weights == (0.25, 0.75)
    sampler = mixed.sampler(num_samples=4000, seed=1)
    drawn = torch.tensor(list(sampler))
    assert abs((drawn >= len(a)).float().mean().item() - 0.75) < 0.03
    assert torch.equal(drawn, torch.tensor(list(sampler)))  # same epoch, same draws
    sampler.set_epoch(1)
    assert not torch.equal(drawn, torch.tensor(list(sampler)))
    assert MixedDataset([a, b]).weights == pytest.approx((len(a) / len(mixed), len(b) / len(mixed)))
    batch = next(iter(DataLoader(mixed, batch_size=8, sampler=mixed.sampler(num_samples=8))))
    assert batch["images"].shape == (8, 3, 6, 8, 3) and set(batch["robot"]) <= {"widowx", "franka"}
    with pytest.raises(ValueError, match="dataset 1 has sequence_length 4, but dataset 0 has 3"):
        MixedDataset([a, SequenceDataset(tmp_path / "b", n_future=3, split="all")])
    with pytest.raises(ValueError, match="one positive, finite weight per dataset"):
        MixedDataset([a, b], weights=[1.0, 0.0])
