"""Collection under stress, with real processes: Ctrl-C, a second run into the same folder, a killed
run, write errors (file size limit, full disk) and unusable output folders."""

from __future__ import annotations

import errno
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from slow_collect import BIG, LimitsFileSize

from rac_core.data import (
    CollectError,
    SyntheticEpisodes,
    collect,
    episode_seed,
    read_shard_info,
    shard_name,
    verify_shard,
)
from rac_core.data.collect import LOCK_NAME, WorkerTraceback
from rac_core.locks import FolderLockedError

SCRIPT = Path(__file__).with_name("slow_collect.py")
MAKE = SyntheticEpisodes(length=4, image_size=(8, 6), objects=1)  # what slow_collect.py writes, without the wait
EPISODES, PER_SHARD, SHARDS = 24, 3, 8


def start(out: Path, *args: str) -> subprocess.Popen[str]:
    """slow_collect.py in its own session (process group), as a terminal would run ``rac collect``."""
    return subprocess.Popen(
        [sys.executable, str(SCRIPT), str(out), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )


def wait_for(path: Path, proc: subprocess.Popen[str], timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"the collection ended before {path.name} appeared:\n{proc.stderr.read()[-3000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"{path.name} did not appear within {timeout} s")
        time.sleep(0.05)


def leftovers(folder: Path) -> list[str]:
    """Temporary and lock files: what a stopped collection must not leave behind."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def assert_complete_shards_only(folder: Path) -> list[Path]:
    shards = sorted(folder.glob("*.h5"))
    for path in shards:
        k = int(path.stem.split("-")[1])
        assert verify_shard(path) is None
        assert read_shard_info(path).seeds.tolist() == [episode_seed(0, i) for i in range(k * PER_SHARD, (k + 1) * PER_SHARD)]
    return shards


def finish_collection(out: Path, already: list[Path]) -> None:
    result = collect(MAKE, EPISODES, out, episodes_per_shard=PER_SHARD, workers=2, progress=False)
    assert sorted(result.skipped) == already
    assert len(result.written) + len(result.skipped) == SHARDS
    assert len(assert_complete_shards_only(out)) == SHARDS and leftovers(out) == []


def test_ctrl_c_stops_the_collection_promptly_and_a_rerun_completes_it(tmp_path: Path) -> None:
    proc = start(tmp_path, "--seconds", "0.3")
    wait_for(tmp_path / shard_name(0), proc)
    sent = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in a terminal reaches the workers too
    out, err = proc.communicate(timeout=60)
    assert time.monotonic() - sent < 20, "the workers must not run the queued shards after Ctrl-C"
    assert proc.returncode == 130, err[-3000:]
    shards = assert_complete_shards_only(tmp_path)
    assert f"{len(shards)} of {SHARDS} shards finished in {tmp_path}; rerun the same command to resume" in out
    assert f"[finished={len(shards)} total={SHARDS}]" in out and 1 <= len(shards) < SHARDS
    assert leftovers(tmp_path) == [], "shards being written are discarded, the lock is released"
    finish_collection(tmp_path, shards)


def test_ctrl_c_stops_a_worker_stuck_in_an_episode(tmp_path: Path) -> None:
    proc = start(tmp_path, "--seconds", "0.1", "--hang-after", "3")  # shard 0 finishes, then every episode hangs
    wait_for(tmp_path / shard_name(0), proc)
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)  # the parent alone, e.g. `kill -INT`: it must stop the workers itself
    out, err = proc.communicate(timeout=60)
    assert time.monotonic() - sent < 20, "a worker that does not stop by itself must be killed"
    assert proc.returncode == 130, err[-3000:]
    assert f"1 of {SHARDS} shards finished" in out
    assert [p.name for p in assert_complete_shards_only(tmp_path)] == [shard_name(0)] and leftovers(tmp_path) == []


def test_a_second_collection_into_the_folder_fails_at_once_and_a_killed_one_blocks_nothing(tmp_path: Path) -> None:
    proc = start(tmp_path, "--seconds", "0.3")
    try:
        wait_for(tmp_path / shard_name(0), proc)
        for shard in ((0, 1), (1, 2)):
            started = time.monotonic()
            with pytest.raises(FolderLockedError) as locked:
                collect(MAKE, EPISODES, tmp_path, episodes_per_shard=PER_SHARD, shard=shard, progress=False)
            assert time.monotonic() - started < 5
            assert (locked.value.pid, locked.value.holder) == (proc.pid, "collection")
            what = "collection" if shard == (0, 1) else "collection of shards 1/2"
            assert str(locked.value).startswith(f"cannot start {what} in {tmp_path}: it is in use by pid {proc.pid} on ")
        assert any(p.name.endswith(".tmp") for p in tmp_path.iterdir()), "the running collection's shards in progress are untouched"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # no cleanup at all: the lock file and temporary files stay
        proc.communicate(timeout=60)
    assert LOCK_NAME in leftovers(tmp_path)
    finish_collection(tmp_path, assert_complete_shards_only(tmp_path))


def test_machines_splitting_a_collection_may_run_at_once(tmp_path: Path) -> None:
    # Slow enough (12 episodes x 0.6 s) that the other half is written and the lock tested while
    # this one still runs, even on a machine busy with other work.
    proc = start(tmp_path, "--seconds", "0.6", "--shard", "0/2")
    try:
        wait_for(tmp_path / shard_name(0), proc)
        other = collect(MAKE, EPISODES, tmp_path, episodes_per_shard=PER_SHARD, shard=(1, 2), progress=False)
        assert [p.name for p in other.written] == [shard_name(k) for k in range(1, SHARDS, 2)]
        with pytest.raises(FolderLockedError, match=r"cannot start collection of shards 0/2 in .*\.rac-collect-0-of-2\.lock"):
            collect(MAKE, EPISODES, tmp_path, episodes_per_shard=PER_SHARD, shard=(0, 2), progress=False)
    finally:
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0 and "wrote 4" in out, err[-3000:]
    assert len(assert_complete_shards_only(tmp_path)) == SHARDS and leftovers(tmp_path) == []


def assert_write_error(error: CollectError, folder: Path, code: int) -> None:
    assert str(error) == f"writing {shard_name(0)} in {folder}: {os.strerror(code)}"
    assert "\n" not in str(error) and error.shard == folder / shard_name(0)
    cause = error.__cause__
    assert isinstance(cause, OSError) and cause.errno == code
    assert isinstance(cause.__cause__, WorkerTraceback) and "Traceback" in str(cause.__cause__)
    assert "Traceback" in error.details
    assert not any(p.name.endswith(".tmp") for p in folder.iterdir()), "the failed shard's temporary file is removed"


def test_a_write_error_is_one_line_naming_the_shard_and_the_os_error(tmp_path: Path) -> None:
    with pytest.raises(CollectError) as failed:
        collect(LimitsFileSize(60_000), 6, tmp_path, episodes_per_shard=6, workers=1, progress=False)
    assert_write_error(failed.value, tmp_path, errno.EFBIG)

    # The worker does not echo HDF5's error once per object it frees.
    command = [sys.executable, str(SCRIPT), str(tmp_path / "cli"), "--file-size-limit", "60000"]
    run = subprocess.run(command, capture_output=True, text=True)
    assert run.returncode == 1 and run.stdout == f"CollectError: writing {shard_name(0)} in {tmp_path / 'cli'}: File too large\n"
    assert "h5py" not in run.stderr and "errno" not in run.stderr, run.stderr[-3000:]


@pytest.fixture()
def full_disk(tmp_path: Path):
    """A 96 KiB tmpfs: a real file system that runs out of space. Needs mount rights (root)."""
    mount = tmp_path / "small"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=96k", "tmpfs", str(mount)], capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs to fill up here: {made.stderr.strip() or made.returncode}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=True)


def test_a_full_disk_is_one_line_naming_the_shard(full_disk: Path) -> None:
    with pytest.raises(CollectError) as failed:
        collect(BIG, 12, full_disk, episodes_per_shard=12, workers=1, progress=False)
    assert_write_error(failed.value, full_disk, errno.ENOSPC)


def test_an_output_folder_that_is_a_file_fails_before_any_work(tmp_path: Path) -> None:
    existing = tmp_path / "data.h5"
    existing.write_bytes(b"not a folder")
    with pytest.raises(ValueError, match=f"^output folder {existing} is an existing file, not a folder$"):
        collect(MAKE, 2, existing, progress=False)
    with pytest.raises(ValueError, match=f"^cannot create output folder {existing / 'x'}: {existing} is a file$"):
        collect(MAKE, 2, existing / "x", progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.h5"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders, so the check cannot fail here")
def test_a_read_only_output_folder_fails_before_any_work(tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        with pytest.raises(ValueError, match=f"^output folder {folder} is not writable: Permission denied$"):
            collect(MAKE, 2, folder, progress=False)
    finally:
        folder.chmod(stat.S_IRWXU)
    assert list(folder.iterdir()) == []


def test_shards_get_the_permissions_of_the_umask(tmp_path: Path) -> None:
    # In a fresh process: the workers inherit the umask of the process that starts them.
    code = (
        "import os, sys; os.umask(0o027)\n"
        "from pathlib import Path\n"
        "from rac_core.data import SyntheticEpisodes, collect\n"
        "if __name__ == '__main__':\n"
        "    collect(SyntheticEpisodes(length=4, image_size=(8, 6)), 2, Path(sys.argv[1]), episodes_per_shard=1, progress=False)\n"
    )
    script = tmp_path / "collect_027.py"
    script.write_text(code)
    run = subprocess.run([sys.executable, str(script), str(tmp_path / "out")], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-3000:]
    assert {oct(stat.S_IMODE(p.stat().st_mode)) for p in (tmp_path / "out").iterdir()} == {oct(0o640)}
