"""Atomic file writes (a reader sees the old file or the new one, never half of one), bounded reads
of small text files, and GIF encoding."""

from __future__ import annotations

import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Iterator

if TYPE_CHECKING:
    import numpy as np
    from matplotlib.figure import Figure

__all__ = ["atomic_path", "atomic_write_text", "atomic_write_bytes", "read_small_text", "TextFileError", "encode_gif", "encode_png", "figure_png", "read_weights_file", "read_weights_only"]


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed.

    The file ends up with the permissions a plain ``open(path, "w")`` gives: those of the file it
    replaces, else ``0o666`` less the process umask (``mkstemp`` alone would make it private, 0600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, _open_mode(path))
    except OSError:
        pass  # a file system without Unix permissions (FAT, some network mounts): keep its default
    finally:
        os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def _open_mode(path: Path) -> int:
    """Permission bits ``open(path, "w")`` would leave: the existing file's, else 0o666 less the umask."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode) & 0o777
    except OSError:
        return 0o666 & ~_current_umask()


def _umask_from_proc() -> int | None:
    """The umask from ``/proc/self/status`` (Linux 4.7+), or None where that is unavailable."""
    try:
        with open("/proc/self/status", "rb") as f:
            for line in f:
                if line.startswith(b"Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return None


def _umask_by_setting() -> int:
    # os.umask can only be read by setting it, process-wide. Setting 0o077 for that instant means a
    # file another thread creates meanwhile comes out more private, never more open.
    mask = os.umask(0o077)
    os.umask(mask)
    return mask


_UMASK_AT_IMPORT = _umask_from_proc()
if _UMASK_AT_IMPORT is None:  # no /proc (e.g. macOS): read it once now, while importing, not later among threads
    _UMASK_AT_IMPORT = _umask_by_setting()


def _current_umask() -> int:
    """The process umask, read without changing it where the OS allows (else as it was at import)."""
    mask = _umask_from_proc()
    return _UMASK_AT_IMPORT if mask is None else mask



class TextFileError(ValueError):
    """A small text file cannot be read; ``problem`` says why without naming the file
    (e.g. ``"is a directory, not a file"``), so callers phrase the message their way."""

    def __init__(self, path: Path, problem: str) -> None:
        self.path, self.problem = path, problem
        super().__init__(f"{path}: {problem}")


def read_small_text(path: str | Path, max_bytes: int) -> str:
    """The UTF-8 text of a regular file of at most ``max_bytes`` bytes (settings, camera files).

    Raises:
        FileNotFoundError: no such file.
        TextFileError: a directory, a device or pipe (could be endless), unreadable, over
            ``max_bytes`` (read bounded even if the file grows meanwhile), or not UTF-8 (the byte,
            its offset and line are named).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if path.is_dir():
        raise TextFileError(path, "is a directory, not a file")
    if not path.is_file():
        raise TextFileError(path, "is not a regular file")
    try:
        size = path.stat().st_size
        if size <= max_bytes:
            with path.open("rb") as f:
                data = f.read(max_bytes + 1)
            size = max(size, len(data))
    except OSError as exc:
        raise TextFileError(path, f"cannot be read: {exc.strerror or exc}") from None
    if size > max_bytes:
        raise TextFileError(path, f"is {size:,} bytes, over the limit of {max_bytes:,} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise TextFileError(
            path, f"is not UTF-8 text: byte 0x{data[exc.start]:02x} at offset {exc.start} (line {line}) cannot be decoded"
        ) from None


def encode_gif(frames: np.ndarray, fps: float) -> bytes:
    """``frames [T, H, W, 3]`` uint8 as a looping GIF at ``fps`` frames per second.

    GIF keeps 256 colours per frame, and the encoder (Pillow's) merges identical consecutive frames
    into one shown for their total time, so decoding may give fewer than T frames.
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps!r}")
    import imageio.v3 as iio

    return iio.imwrite("<bytes>", frames, extension=".gif", duration=1000 / fps, loop=0)


def encode_png(image: np.ndarray) -> bytes:
    """``image [H, W, 3]`` (or ``[H, W]``) uint8 as PNG bytes: rac's one image encoder."""
    import numpy as np

    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise ValueError(f"a PNG is encoded from [H, W, 3] or [H, W] uint8, got {list(image.shape)} {image.dtype}")
    import imageio.v3 as iio

    return iio.imwrite("<bytes>", image, extension=".png")


def figure_png(figure: Figure) -> bytes:
    """A matplotlib figure as PNG bytes at dpi 100, rendered off-screen.

    ``backend="agg"`` renders without switching pyplot's backend, which would close every open
    figure (the caller's included)."""
    import io

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100, backend="agg")
    return buffer.getvalue()


def read_weights_only(path: str | Path, what: str, error: type[Exception], map_location: Any = "cpu") -> Any:
    """``torch.load(path, weights_only=True)``: tensors and plain containers only, so reading a file
    never runs code from it; every failure raises ``error`` naming ``what`` and the file.

    Shared by rac's weights files (world-model checkpoints, CycleGAN translators, robot dynamics).

    Raises:
        error: the file does not exist, is a directory, is truncated or corrupt, or holds pickled
            objects other than tensors and plain containers.
    """
    import pickle

    import torch

    path = Path(path)
    if path.is_dir():
        raise error(f"{what} {path} is a directory, not a {what} file")
    if not path.is_file():
        raise error(f"{what} not found: {path}")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        reason = [line.strip() for line in str(exc).splitlines()]
        unsafe = next((line for line in reason if "GLOBAL" in line), None)
        if unsafe is not None:
            raise error(
                f"refusing to load {what} {path}: it contains pickled Python objects other than tensors "
                f"and plain containers, which could run arbitrary code ({unsafe})"
            ) from None
        # Bytes that are no pickle stream at all (random or foreign data) end in "Unsupported operand".
        detail = next((line for line in reason if line.startswith("Unsupported")), reason[0] if reason else "")
        raise error(f"cannot read {what} {path}: the file is not a {what} file or is corrupt ({detail[:200]})") from None
    except Exception as exc:  # zip/EOF/runtime errors all mean the same thing to the caller
        raise error(f"cannot read {what} {path}: the file is truncated or corrupt ({type(exc).__name__}: {str(exc).strip()[:200]})") from None


def read_weights_file(path: str | Path, error: type[Exception], *, what: str, kind: str, format: str, required: Iterable[str],
                      map_location: Any = "cpu") -> dict:
    """:func:`read_weights_only`, then the checks every rac weights format shares: a dict whose
    ``format`` is ``format`` and that holds every ``required`` field.

    ``what`` names the file in messages ("checkpoint"), ``kind`` the format ("world-model checkpoint").

    Raises:
        error: as :func:`read_weights_only`, or another kind of file, or a missing field.
    """
    data = read_weights_only(path, what, error, map_location)
    if not isinstance(data, dict) or data.get("format") != format:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise error(f"{path} is not a rac {kind} (format {found!r}, expected {format!r})")
    missing = [k for k in required if k not in data]
    if missing:
        raise error(f"{what} {path} lacks field(s) {', '.join(missing)}")
    return data
