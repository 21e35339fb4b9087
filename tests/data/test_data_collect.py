from __future__ import annotations

import hashlib
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from rac_core.data import (
    CollectError,
    Episode,
    SyntheticEpisodes,
    collect,
    episode_seed,
    read_shard_info,
    shard_name,
)

MAKE = SyntheticEpisodes(length=4, image_size=(8, 6), objects=1)


@dataclass(frozen=True)
class FailsOnEpisode:
    """Module level, so spawned workers can unpickle it: raises for the episode with ``bad_seed``."""

    bad_seed: int

    def __call__(self, seed: int) -> Episode:
        if seed == self.bad_seed:
            raise RuntimeError("simulator diverged")
        return MAKE(seed)


@dataclass(frozen=True)
class KillsWorker:
    """Ends its worker process abruptly (as a simulator crash would) for the episode with ``bad_seed``."""

    bad_seed: int

    def __call__(self, seed: int) -> Episode:
        if seed == self.bad_seed:
            os._exit(3)
        return MAKE(seed)


class BreaksInWorker:
    """Pickles here but cannot be rebuilt in a worker (as a simulator holding a live handle would)."""

    def __init__(self) -> None:
        self.handle = 1

    def __call__(self, seed: int) -> Episode:
        return MAKE(seed)

    def __setstate__(self, state: dict) -> None:
        raise RuntimeError("cannot rebuild the simulator handle")


def digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def full(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """7 episodes, 3 per shard, seed 5: shards 0, 1, 2 (the last holds one episode)."""
    out = tmp_path_factory.mktemp("full")
    result = collect(MAKE, 7, out, episodes_per_shard=3, workers=2, seed=5, progress=True)
    assert [p.name for p in result.written] == [shard_name(k) for k in range(3)]
    assert (result.episodes, result.frames, result.skipped, result.removed) == (7, 28, (), ())
    return out


def test_layout_and_seeds(full: Path) -> None:
    infos = [read_shard_info(full / shard_name(k)) for k in range(3)]
    assert [i.episodes for i in infos] == [3, 3, 1]
    assert [s for i in infos for s in i.seeds.tolist()] == [episode_seed(5, n) for n in range(7)]
    assert infos[1].attrs == {"collection_seed": 5, "first_episode": 3}
    assert len({episode_seed(5, n) for n in range(1000)} | {episode_seed(6, 0)}) == 1001


def test_same_seed_gives_identical_files(full: Path, tmp_path: Path) -> None:
    collect(MAKE, 7, tmp_path, episodes_per_shard=3, workers=1, seed=5, progress=False)
    assert digests(tmp_path) == digests(full)


def test_resume_rewrites_only_missing_shards_and_cleans_temp_files(full: Path, tmp_path: Path) -> None:
    out = Path(shutil.copytree(full, tmp_path / "out"))
    (out / shard_name(1)).unlink()
    stale = out / f".{shard_name(1)}.x1y2z3.tmp"  # left by a killed run
    stale.write_bytes(b"half a shard")
    result = collect(MAKE, 7, out, episodes_per_shard=3, workers=2, seed=5, progress=False)
    assert result.written == (out / shard_name(1),)
    assert result.skipped == (out / shard_name(0), out / shard_name(2))
    assert result.removed == (stale,) and result.episodes == 3
    assert digests(out) == digests(full)
    again = collect(MAKE, 7, out, episodes_per_shard=3, workers=2, seed=5, progress=False)
    assert again.written == () and again.episodes == 0


def test_machines_splitting_shards_equal_the_full_collection(full: Path, tmp_path: Path) -> None:
    other = tmp_path / f".{shard_name(1)}.other.tmp"  # machine 1's shard in progress
    other.write_bytes(b"")
    first = collect(MAKE, 7, tmp_path, episodes_per_shard=3, workers=2, shard=(0, 2), seed=5, progress=False)
    assert [p.name for p in first.written] == [shard_name(0), shard_name(2)] and other.exists()
    second = collect(MAKE, 7, tmp_path, episodes_per_shard=3, workers=2, shard=(1, 2), seed=5, progress=False)
    assert [p.name for p in second.written] == [shard_name(1)] and not other.exists()
    assert digests(tmp_path) == digests(full)


def test_growing_a_collection_extends_the_last_shard(full: Path, tmp_path: Path) -> None:
    out = Path(shutil.copytree(full, tmp_path / "out"))
    result = collect(MAKE, 9, out, episodes_per_shard=3, workers=1, seed=5, progress=False)
    assert [p.name for p in result.written] == [shard_name(2)] and read_shard_info(out / shard_name(2)).episodes == 3
    with pytest.raises(ValueError, match=rf"{shard_name(0)} holds 3 episode\(s\) with other seeds"):
        collect(MAKE, 9, out, episodes_per_shard=3, workers=1, seed=6, progress=False)


def test_failing_episode_is_named_with_its_seed(tmp_path: Path) -> None:
    bad = episode_seed(0, 4)
    with pytest.raises(CollectError) as info:
        collect(FailsOnEpisode(bad), 6, tmp_path, episodes_per_shard=2, workers=1, progress=False)
    error = info.value
    assert f"episode 4 (seed {bad}) of {shard_name(2)} failed: RuntimeError: simulator diverged" in str(error)
    assert (error.episode, error.seed, error.shard) == (4, bad, tmp_path / shard_name(2))
    assert "simulator diverged" in error.details and "Traceback" in error.details
    assert sorted(p.name for p in tmp_path.iterdir()) == [shard_name(0), shard_name(1)]  # no partial file


def test_dead_worker_is_reported_and_the_run_resumes(tmp_path: Path) -> None:
    with pytest.raises(CollectError, match=rf"a worker process died .* writing {shard_name(1)} \(episodes 2..3\)"):
        collect(KillsWorker(episode_seed(0, 3)), 4, tmp_path, episodes_per_shard=2, workers=1, progress=False)
    result = collect(MAKE, 4, tmp_path, episodes_per_shard=2, workers=1, progress=False)
    assert result.written == (tmp_path / shard_name(1),) and result.skipped == (tmp_path / shard_name(0),)
    (removed,) = result.removed  # the killed worker's temporary file
    assert removed.name.startswith(f".{shard_name(1)}.") and removed.name.endswith(".tmp")


def test_make_episode_that_cannot_reach_a_worker_is_reported(tmp_path: Path) -> None:
    with pytest.raises(CollectError, match=rf"could not unpickle make_episode\) while writing {shard_name(0)}"):
        collect(BreaksInWorker(), 2, tmp_path, workers=1, progress=False)


def test_arguments_are_checked_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="make_episode must be picklable"):
        collect(lambda seed: MAKE(seed), 2, tmp_path, progress=False)
    with pytest.raises(ValueError, match=r"shard must be \(i, n\) with 0 <= i < n, got \(2, 2\)"):
        collect(MAKE, 2, tmp_path, shard=(2, 2), progress=False)
    assert list(tmp_path.iterdir()) == []
