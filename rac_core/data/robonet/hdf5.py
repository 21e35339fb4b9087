"""Strict access to a RoboNet file's HDF5 objects: open it, get groups, datasets and attributes as plain Python.

Each missing or mistyped object raises :class:`~rac_core.data.robonet.format.RobonetFormatError` naming the
file and the object.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from rac_core.data.robonet.format import RobonetFormatError


def _open(path: Path) -> h5py.File:
    if not path.exists():
        raise FileNotFoundError(2, "No such file", str(path))
    if not path.is_file() or not h5py.is_hdf5(path):
        raise RobonetFormatError(f"{path}: not an HDF5 file (RoboNet stores each trajectory in one HDF5 file)")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise RobonetFormatError(f"{path}: unreadable HDF5 file (truncated or corrupt?): {exc}") from None


def _group(path: Path, f: h5py.File, name: str) -> h5py.Group:
    node = f.get(name)
    if not isinstance(node, h5py.Group):
        what = "missing" if node is None else "not a group:"
        raise RobonetFormatError(f"{path}: {what} /{name} (not a RoboNet trajectory?)")
    return node


def _dataset(path: Path, f: h5py.File | h5py.Group, name: str) -> h5py.Dataset:
    node = f.get(name)
    if not isinstance(node, h5py.Dataset):
        where = f"{f.name.rstrip('/')}/{name}"
        what = "missing" if node is None else "not a dataset:"
        raise RobonetFormatError(f"{path}: {what} {where} (not a RoboNet trajectory?)")
    return node


def _attr(path: Path, node: h5py.HLObject, key: str) -> Any:
    if key not in node.attrs:
        raise RobonetFormatError(f"{path}: {node.name} has no attribute {key!r}")
    return _plain(node.attrs[key])


def _plain(value: Any) -> Any:
    """An HDF5 attribute or scalar as plain Python: bytes decoded, numpy arrays as lists, numpy scalars as numbers."""
    if isinstance(value, (bytes, np.bytes_)):
        return bytes(value).decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()] if value.dtype.kind in "OSU" else value.tolist()
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value.item() if isinstance(value, np.generic) else value
