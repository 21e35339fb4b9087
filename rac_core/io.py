"""Atomic file writes (a reader sees the old file or the new one, never half of one), YAML settings files and GIF encoding."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Iterator

if TYPE_CHECKING:
    import numpy as np

__all__ = ["atomic_path", "atomic_write_text", "atomic_write_bytes", "encode_gif", "read_yaml_mapping"]


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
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


def read_yaml_mapping(path: str | Path, what: str) -> dict:
    """The top-level mapping of a YAML file (empty file: ``{}``).

    Raises:
        FileNotFoundError: no such file (named with ``what``, e.g. "experiment config").
        ValueError: the file holds something other than a mapping.
    """
    import yaml

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a {what} is a mapping of fields, got {type(data).__name__}")
    return data


def encode_gif(frames: np.ndarray, fps: float) -> bytes:
    """``frames [T, H, W, 3]`` uint8 as a looping GIF at ``fps`` frames per second.

    GIF keeps 256 colours per frame, and the encoder (Pillow's) merges identical consecutive frames
    into one shown for their total time, so decoding may give fewer than T frames.
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps!r}")
    import imageio.v3 as iio

    return iio.imwrite("<bytes>", frames, extension=".gif", duration=1000 / fps, loop=0)
