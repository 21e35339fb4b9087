"""Advisory folder locks: one process at a time writes into a collection or run folder."""

from __future__ import annotations

import json
import os
import socket
import time
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

__all__ = ["folder_lock", "FolderLockedError"]


class FolderLockedError(OSError):
    """Another process holds the lock :func:`folder_lock` takes on a folder.

    An ``OSError`` (the folder is busy), so handlers of unavailable files cover it; it carries no
    errno or filename, and its message names the folder and the holder.

    Attributes:
        folder: the locked folder.
        lock_file: the lock file in it.
        pid: process id of the holder as it recorded itself (None if unknown).
        host: host name of the holder (None if unknown).
        holder: what the holder is doing, e.g. ``"collection"`` (None if unknown).
    """

    def __init__(self, folder: Path, lock_file: Path, what: str, record: dict[str, Any]) -> None:
        self.folder, self.lock_file = folder, lock_file
        pid, host, holder = record.get("pid"), record.get("host"), record.get("what")
        self.pid = pid if isinstance(pid, int) else None
        self.host = host if isinstance(host, str) else None
        self.holder = holder if isinstance(holder, str) else None
        by = "another process"
        if self.pid is not None:
            since = f", since {record['since']}" if isinstance(record.get("since"), str) else ""
            by = f"pid {self.pid} on {self.host or 'an unknown host'} ({self.holder or 'unknown work'}{since})"
        super().__init__(
            f"cannot start {what} in {folder}: it is in use by {by}, which holds {lock_file.name}; "
            "wait for it to finish or use another folder"
        )


@contextmanager
def folder_lock(folder: str | Path, what: str, *, name: str = ".rac.lock", shared: bool = False) -> Iterator[Path]:
    """Hold an advisory lock on ``folder`` while the block runs, or fail at once if another process has it.

    The lock is ``flock`` on ``folder / name``, so the kernel drops it when the holder exits, however it
    exits: a killed run never blocks the next one. The file records the holder (pid, host, ``what``,
    start time) for the error of whoever finds it locked, and is removed on release by the last holder.
    Where the file system has no ``flock`` the block runs unlocked, with a warning.

    Args:
        folder: an existing folder.
        what: what takes the lock, for messages, e.g. ``"collection"`` or ``"training run"``.
        name: the lock file's name; different names are independent locks.
        shared: take a shared lock: any number of shared holders exclude every exclusive one.

    Raises:
        FolderLockedError: another holder excludes this one (the message names its pid and host).
        OSError: the lock file cannot be created, e.g. the folder is not writable.
    """
    import fcntl

    folder = Path(folder)
    path = folder / name
    fd = _locked_fd(path, fcntl.LOCK_SH if shared else fcntl.LOCK_EX, folder, what)
    if fd is None:
        yield path
        return
    try:
        _record_holder(fd, what)
        yield path
    finally:
        _release_lock(fd, path)


def _locked_fd(path: Path, mode: int, folder: Path, what: str) -> int | None:
    """An open descriptor of ``path`` holding the lock (None where flock is unsupported)."""
    import errno
    import fcntl

    while True:
        fd = _open_lock_file(path)
        try:
            fcntl.flock(fd, mode | fcntl.LOCK_NB)
        except BlockingIOError:
            record = _read_holder(fd)
            os.close(fd)
            raise FolderLockedError(folder, path, what, record) from None
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                raise
            warnings.warn(
                f"cannot lock {folder} ({exc.strerror}): {what} runs without protection against a concurrent one", stacklevel=4
            )
            return None
        # The previous holder removes the file on release: if it did so between our open and our lock,
        # we locked a file nobody else will ever open, so start over on the current one.
        try:
            current = os.stat(path)
        except FileNotFoundError:
            current = None
        held = os.fstat(fd)
        if current is not None and (current.st_dev, current.st_ino) == (held.st_dev, held.st_ino):
            return fd
        os.close(fd)


def _open_lock_file(path: Path) -> int:
    try:
        return os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except PermissionError:
        if not path.exists():
            raise
        return os.open(path, os.O_RDONLY)  # another user's lock file: flock works on it read-only too


def _record_holder(fd: int, what: str) -> None:
    record = {"pid": os.getpid(), "host": socket.gethostname(), "what": what, "since": time.strftime("%Y-%m-%d %H:%M:%S")}
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
    except OSError:
        pass  # opened read-only: holding the lock matters, the note is a courtesy


def _read_holder(fd: int) -> dict[str, Any]:
    try:
        record = json.loads(os.pread(fd, 4096, 0) or b"{}")
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def _release_lock(fd: int, path: Path) -> None:
    import fcntl

    try:
        # Only a holder that is alone may remove the file; shared holders leave it to the last one.
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        path.unlink(missing_ok=True)
    except OSError:
        pass
    finally:
        os.close(fd)
