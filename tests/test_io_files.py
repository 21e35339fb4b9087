"""Output files get ordinary permissions; folder locks exclude, share and survive a killed holder."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from rac_core.data import ShardWriter, SyntheticEpisodes
from rac_core.io import atomic_write_text
from rac_core.locks import FolderLockedError, folder_lock


@contextmanager
def umask(mask: int) -> Iterator[None]:
    previous = os.umask(mask)
    try:
        yield
    finally:
        os.umask(previous)


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize(("mask", "expected"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_get_the_permissions_of_the_umask(tmp_path: Path, mask: int, expected: int) -> None:
    with umask(mask):
        atomic_write_text(tmp_path / "train_config.json", "{}\n")
        with ShardWriter(tmp_path / "shard-00000.h5") as writer:
            writer.add(SyntheticEpisodes(length=4, image_size=(8, 6))(0))
    assert {p.name: oct(mode(p)) for p in tmp_path.iterdir()} == {"train_config.json": oct(expected), "shard-00000.h5": oct(expected)}


def test_replacing_a_file_keeps_its_permissions(tmp_path: Path) -> None:
    path = tmp_path / "private.yaml"
    atomic_write_text(path, "a: 1\n")
    path.chmod(0o600)  # made private on purpose: rewriting it must not open it up
    with umask(0o022):
        atomic_write_text(path, "a: 2\n")
    assert mode(path) == 0o600 and path.read_text() == "a: 2\n"


def test_a_folder_lock_excludes_a_second_holder_and_is_removed_on_release(tmp_path: Path) -> None:
    with folder_lock(tmp_path, "training run") as lock:
        assert lock == tmp_path / ".rac.lock" and f'"pid": {os.getpid()}' in lock.read_text()
        with pytest.raises(FolderLockedError) as locked:
            with folder_lock(tmp_path, "collection"):
                pass
        assert (locked.value.pid, locked.value.holder, locked.value.folder) == (os.getpid(), "training run", tmp_path)
        assert str(locked.value).startswith(f"cannot start collection in {tmp_path}: it is in use by pid {os.getpid()} on ")
        with folder_lock(tmp_path, "other", name=".other.lock"):
            pass  # another name is another lock
    assert list(tmp_path.iterdir()) == []


def test_shared_holders_coexist_and_exclude_an_exclusive_one(tmp_path: Path) -> None:
    with folder_lock(tmp_path, "share 0/2", shared=True), folder_lock(tmp_path, "share 1/2", shared=True):
        with pytest.raises(FolderLockedError):
            with folder_lock(tmp_path, "collection"):
                pass
    with folder_lock(tmp_path, "collection"):
        with pytest.raises(FolderLockedError):
            with folder_lock(tmp_path, "share 0/2", shared=True):
                pass
    assert list(tmp_path.iterdir()) == []


def test_a_killed_holder_leaves_a_lock_that_blocks_nothing(tmp_path: Path) -> None:
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom rac_core.locks import folder_lock\n"
         "with folder_lock(sys.argv[1], 'collection'):\n    print('locked', flush=True)\n    time.sleep(120)\n", str(tmp_path)],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout.readline() == "locked\n"
        with pytest.raises(FolderLockedError, match=f"pid {holder.pid} "):
            with folder_lock(tmp_path, "collection"):
                pass
    finally:
        holder.kill()  # SIGKILL: no cleanup runs, the lock file stays
        holder.communicate(timeout=30)
    assert (tmp_path / ".rac.lock").exists()
    with folder_lock(tmp_path, "collection") as lock:
        assert f'"pid": {os.getpid()}' in lock.read_text()
    assert list(tmp_path.iterdir()) == []


def test_encode_png_round_trips_and_names_bad_images() -> None:
    import imageio.v3 as iio
    import numpy as np

    from rac_core.io import encode_png

    image = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    assert np.array_equal(iio.imread(encode_png(image), extension=".png"), image)
    with pytest.raises(ValueError, match=r"\[5, 7, 3\] float64"):
        encode_png(image.astype(np.float64))
    with pytest.raises(ValueError, match=r"\[5, 7, 4\]"):
        encode_png(np.zeros((5, 7, 4), np.uint8))
