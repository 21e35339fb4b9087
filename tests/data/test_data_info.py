from __future__ import annotations

import os
import shutil
from pathlib import Path

import h5py
import pytest
from rich.console import Console

from rac_core.data import SequenceDataset, SyntheticEpisodes, dataset_info, fingerprint


def test_dataset_info_counts_and_reports_problems(write_shard, tmp_path: Path) -> None:
    write_shard("a.h5", range(3))
    write_shard("b.h5", range(3, 5), make=SyntheticEpisodes(length=6, image_size=(8, 6), views=("front", "side"), variant="red", task="push"))
    broken = write_shard("c.h5", range(2))
    os.truncate(broken, 100)
    old = write_shard("d.h5", range(1))
    with h5py.File(old, "r+") as f:
        f.attrs["schema_version"] = 0
    (tmp_path / ".e.h5.abcd.tmp").write_bytes(b"partial")

    info = dataset_info(tmp_path)
    assert (info.shards, info.episodes, info.frames) == (2, 5, 30)
    assert info.robots == {"synthetic": 5}
    assert info.variants == {"synthetic/default": 3, "synthetic/red": 2}
    assert info.tasks == {"push": 2, "random": 3}
    assert info.image_sizes == ((8, 6),) and info.views == (("front", "side"),) and info.schema_versions == (1,)
    assert info.bytes_on_disk == sum(p.stat().st_size for p in tmp_path.glob("*.h5"))
    assert [p.name for p, _ in info.corrupt] == ["c.h5", "d.h5"]
    assert "schema version 0" in info.corrupt[1][1]
    assert [p.name for p in info.partial] == [".e.h5.abcd.tmp"]

    text = str(info)
    for line in ("episodes               5", "image size (W x H)     8x6", "corrupt shards         2", "unfinished temp files  1"):
        assert line in text
    assert str(broken) in text
    console = Console(record=True, width=200)
    console.print(info.to_table())
    assert "synthetic/red (2)" in console.export_text()


def test_verify_finds_damaged_data(write_shard, tmp_path: Path) -> None:
    path = write_shard("a.h5", range(4))
    with h5py.File(path) as f:
        offset = f["frames/masks"].id.get_chunk_info_by_coord((13, 1, 0, 0)).byte_offset
    with open(path, "r+b") as f:
        f.seek(offset)
        f.write(b"\x00\x01" * 8)
    assert dataset_info(tmp_path).shards == 1  # metadata alone looks fine
    info = dataset_info(tmp_path, verify=True)
    assert info.shards == 0 and "episode 2: cannot read frames/masks" in info.corrupt[0][1]


def test_fingerprint_is_stable_and_tracks_changes(write_shard, tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    write_shard("a.h5", range(3), folder=data)
    first = fingerprint(data)
    assert len(first) == 16 and fingerprint(data) == first
    moved = shutil.copytree(data, tmp_path / "elsewhere")
    assert fingerprint(moved) == first
    assert SequenceDataset(data, n_future=1, split="all").fingerprint() == first
    write_shard("b.h5", range(3, 4), folder=data)
    second = fingerprint(data)
    assert second != first
    (data / "b.h5").unlink()
    write_shard("b.h5", range(3, 5), folder=data)
    assert fingerprint(data) not in (first, second)
    os.truncate(data / "b.h5", 50)
    with pytest.warns(UserWarning, match="skipping unreadable shard"):
        assert fingerprint(data) == first
