from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from rac_core.data import ShardWriter, SyntheticEpisodes

# Small frames keep the real HDF5 files in these tests to a few kilobytes.
SMALL = SyntheticEpisodes(length=6, image_size=(8, 6), views=("front", "side"), joints=3, objects=2)



@pytest.fixture
def small() -> SyntheticEpisodes:
    """``small(seed) -> Episode``: 6 frames, 2 views of 8 x 6 pixels, J = 3, N = 2."""
    return SMALL


@pytest.fixture
def write_shard(tmp_path: Path) -> Callable[..., Path]:
    """``write_shard(name, seeds, make=small, folder=tmp_path) -> path`` of a finished shard."""

    def write(name: str, seeds: range | list[int], make: SyntheticEpisodes = SMALL, folder: Path = tmp_path) -> Path:
        with ShardWriter(folder / name) as writer:
            for seed in seeds:
                writer.add(make(seed))
        return folder / name

    return write
