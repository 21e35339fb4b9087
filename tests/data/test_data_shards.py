from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from rac_core.data import (
    SCHEMA_VERSION,
    SchemaVersionError,
    ShardError,
    ShardWriter,
    SyntheticEpisodes,
    find_shards,
    open_shard,
    read_episode,
    read_shard_info,
    verify_shard,
)

FIELDS = ("images", "masks", "depth", "ee_pose", "ee_state", "joints", "gripper", "actions", "object_poses", "intrinsics", "extrinsics")


def assert_same_episode(a, b) -> None:
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.dtype == y.dtype and np.array_equal(x, y), name
    for name in ("robot", "variant", "seed", "camera_names", "task"):
        assert getattr(a, name) == getattr(b, name), name


@pytest.mark.parametrize("compression", ["gzip", "lzf", None])
def test_round_trip_every_field(tmp_path: Path, compression: str | None) -> None:
    make = SyntheticEpisodes(length=5, image_size=(10, 7), views=("a", "b"), depth=True, objects=3, variant="red", task="push")
    with ShardWriter(tmp_path / "s.h5", compression=compression) as writer:
        for seed in (4, 9):
            writer.add(make(seed))
    for index, seed in enumerate((4, 9)):
        assert_same_episode(read_episode(tmp_path / "s.h5", index), make(seed))


def test_metadata_and_layout(write_shard, small) -> None:
    path = write_shard("s.h5", [3, 1, 2])
    info = read_shard_info(path)
    assert info.schema_version == SCHEMA_VERSION == 1
    assert (info.episodes, info.frames, info.image_size, info.views) == (3, 18, (8, 6), ("front", "side"))
    assert (info.robot, info.num_joints, info.num_objects, info.has_depth) == ("synthetic", 3, 2, False)
    assert info.seeds.tolist() == [3, 1, 2] and info.lengths.tolist() == [6, 6, 6]
    assert info.created_by.startswith("rac-core ")
    with h5py.File(path) as f:
        assert f["frames/images"].shape == (18, 2, 6, 8, 3)
        assert f["frames/images"].chunks == (1, 1, 6, 8, 3)  # one frame of one view per chunk
        assert f["frames/images"].compression == "gzip" and f["frames/images"].fletcher32
        assert f.attrs["complete"]
        # the action row of an episode's last frame has no action
        assert np.isnan(f["frames/actions"][5]).all() and np.isfinite(f["frames/actions"][:5]).all()
    with open_shard(path) as shard:
        window = shard.read_window(episode=1, start=2, length=3, view=1, action_dims=2)
    ep = small(1)
    assert np.array_equal(window["images"], ep.images[2:5, 1])
    assert np.array_equal(window["masks"], ep.masks[2:5, 1])
    assert np.array_equal(window["states"], ep.ee_state[2:5])
    assert np.array_equal(window["actions"], ep.actions[2:4, :2])


def test_no_objects_and_mixed_episodes_rejected(tmp_path: Path, small) -> None:
    empty = SyntheticEpisodes(length=4, image_size=(8, 6), objects=0)
    with ShardWriter(tmp_path / "n0.h5") as writer:
        writer.add(empty(0))
    assert read_episode(tmp_path / "n0.h5", 0).object_poses.shape == (4, 0, 7)
    mismatch = r"episode 1 \(seed 5\) has robot 'other', but the shard's first episode has 'synthetic'"
    with pytest.raises(ValueError, match=mismatch), ShardWriter(tmp_path / "mixed.h5") as writer:
        writer.add(small(0))
        writer.add(dataclasses.replace(small(5), robot="other"))
    assert list(tmp_path.iterdir()) == [tmp_path / "n0.h5"]  # the failed shard left nothing behind


def test_errors_leave_no_file_and_empty_shards_are_refused(tmp_path: Path, small) -> None:
    with pytest.raises(RuntimeError, match="boom"), ShardWriter(tmp_path / "s.h5") as writer:
        writer.add(small(0))
        raise RuntimeError("boom")
    with pytest.raises(ValueError, match="at least one episode"):
        ShardWriter(tmp_path / "e.h5").close()
    assert list(tmp_path.iterdir()) == []


def test_killed_writer_leaves_only_an_unfinished_temp_file(tmp_path: Path) -> None:
    script = textwrap.dedent(
        f"""
        import os
        from rac_core.data import ShardWriter, SyntheticEpisodes
        writer = ShardWriter({str(tmp_path / "s.h5")!r})
        writer.add(SyntheticEpisodes(length=4, image_size=(8, 6))(0))
        writer._file.flush()
        os._exit(1)  # killed before close
        """
    )
    assert subprocess.run([sys.executable, "-c", script], check=False).returncode == 1
    (temp,) = tmp_path.iterdir()
    assert temp.name.startswith(".s.h5.") and temp.name.endswith(".tmp")
    assert find_shards(tmp_path) == []
    with pytest.raises(ShardError, match=rf"{temp}: .*(unfinished shard|file is already open for write)"):
        read_shard_info(temp)


def test_truncated_and_garbage_shards_raise_shard_error(write_shard) -> None:
    truncated = write_shard("t.h5", range(3))
    os.truncate(truncated, truncated.stat().st_size // 2)
    header = write_shard("h.h5", range(3))
    with open(header, "r+b") as f:
        f.write(os.urandom(2048))
    for path in (truncated, header):
        with pytest.raises(ShardError, match=str(path)):
            read_shard_info(path)
        assert str(path) in verify_shard(path)


def test_damaged_image_bytes_fail_loudly(write_shard) -> None:
    path = write_shard("m.h5", range(20))
    with h5py.File(path) as f:  # where the image chunks of episode 10 lie in the file
        offset = f["frames/images"].id.get_chunk_info_by_coord((60, 0, 0, 0, 0)).byte_offset
    with open(path, "r+b") as f:
        f.seek(offset)
        f.write(b"\xff" * 64)
    read_shard_info(path)  # the metadata is intact
    assert verify_shard(write_shard("ok.h5", range(2))) is None
    problem = verify_shard(path)
    assert problem is not None and "episode 10" in problem and "frames/images" in problem
    with open_shard(path) as shard:
        shard.read_window(9, 0, 6, view=0)
        with pytest.raises(ShardError, match=r"m\.h5: episode 10: cannot read frames/images"):
            shard.read_window(10, 0, 6, view=0)


def test_schema_version_and_foreign_files(write_shard, tmp_path: Path) -> None:
    path = write_shard("s.h5", range(1))
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = 7
    with pytest.raises(SchemaVersionError, match=rf"{path}: schema version 7, but this rac-core reads schema version 1"):
        read_shard_info(path)
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = 1
    with pytest.raises(ShardError, match="not a rac episode shard"):
        read_shard_info(tmp_path / "other.h5")


def test_identical_inputs_give_identical_bytes(tmp_path: Path, small) -> None:
    for name in ("a.h5", "b.h5"):
        with ShardWriter(tmp_path / name) as writer:
            writer.add(small(1))
    assert (tmp_path / "a.h5").read_bytes() == (tmp_path / "b.h5").read_bytes()


def test_find_shards(tmp_path: Path, write_shard) -> None:
    (tmp_path / "sub").mkdir()
    b = write_shard("b.h5", [0], folder=tmp_path / "sub")
    a = write_shard("a.h5", [0])
    (tmp_path / "notes.txt").write_text("x")
    assert find_shards(tmp_path) == [a, b]
    assert find_shards([b, a]) == [b, a]
    with pytest.raises(FileNotFoundError, match="missing.h5: no such shard file or folder"):
        find_shards(tmp_path / "missing.h5")
