"""Episode shards: many episodes in one HDF5 file, written atomically, read by slices.

Layout (schema version 1), E episodes with F frames in total (frames of episode e are rows
``offset[e] : offset[e] + length[e]`` of every ``frames/`` dataset, ``offset = cumsum(length) - length``)::

    /                       attrs: format="rac-episodes", schema_version=1, image_size=[W, H], views=[V names],
                                   robot, created_by="rac-core X.Y.Z", episodes=E, frames=F, has_depth,
                                   caller attrs (e.g. collection_seed), complete=True (written last)
    /frames/images          uint8   [F, V, H, W, 3]   chunk [1, 1, H, W, 3]
    /frames/masks           bool    [F, V, H, W]      chunk [1, 1, H, W]
    /frames/depth           float32 [F, V, H, W]      chunk [1, 1, H, W]   (only when has_depth)
    /frames/ee_pose         float32 [F, 4]
    /frames/ee_state        float32 [F, 5]
    /frames/joints          float32 [F, J]
    /frames/gripper         float32 [F]
    /frames/actions         float32 [F, 5]            row t = action from frame t to t + 1; NaN on last frames
    /frames/object_poses    float32 [F, N, 7]
    /episodes/length        int64   [E]
    /episodes/seed          int64   [E]
    /episodes/variant       str     [E]
    /episodes/task          str     [E]
    /episodes/intrinsics    float64 [E, V, 3, 3]
    /episodes/extrinsics    float64 [E, V, 4, 4]

Every dataset is chunked along frames, compressed and checksummed (fletcher32), so a window of a few
frames of one view reads a few small chunks and a damaged chunk fails loudly instead of returning garbage.

Why one module: the writer, the reader and the verifier are the sides of the one layout above and
must change together.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Iterable, Mapping
from contextlib import ExitStack
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from rac_core.data.schema import ACTION_DIM, Episode
from rac_core.io import atomic_path

__all__ = [
    "SCHEMA_VERSION",
    "SHARD_SUFFIX",
    "ImageSizeError",
    "SchemaVersionError",
    "Shard",
    "ShardError",
    "ShardInfo",
    "ShardWriter",
    "find_shards",
    "open_shard",
    "read_episode",
    "read_shard_info",
    "read_shard_infos",
    "verify_shard",
]

SCHEMA_VERSION = 1
SHARD_SUFFIX = ".h5"
FORMAT = "rac-episodes"

# Measured with benchmarks/bench_dataset.py on rendered tabletop frames: gzip level 1 stores RGB + mask in
# 36 % of the raw bytes; higher levels save 2-6 % more and write 2-3 times slower. lzf reads faster but is
# 20 % bigger and only h5py ships its filter (see docs/data.md).
DEFAULT_COMPRESSION = "gzip"
DEFAULT_COMPRESSION_LEVEL = 1
_TABLE_CHUNK_ROWS = 512  # rows per chunk of the small per-frame and per-episode arrays
# Per open dataset. Random windows rarely revisit a chunk, and with HDF5's 1 MiB default every open shard
# grew to about 1 MB of cached chunks; 32 KiB keeps an open shard near 10 KB.
_CHUNK_CACHE_BYTES = 32 * 1024
_IMAGE_FIELDS = ("images", "masks", "depth")
_RESERVED_ATTRS = ("format", "schema_version", "complete", "image_size", "views", "robot", "created_by", "episodes", "frames", "has_depth")
_LOWDIM_FIELDS = ("ee_pose", "ee_state", "joints", "gripper", "actions", "object_poses")
_FRAME_FIELDS = _IMAGE_FIELDS + _LOWDIM_FIELDS


class ShardError(Exception):
    """A shard is unreadable: truncated, corrupt, unfinished or not a rac shard. The message names the file."""


class SchemaVersionError(ValueError):
    """A shard was written with a schema version this rac-core does not read."""


class ImageSizeError(ValueError):
    """A shard's image size differs from the requested (or the other shards') image size."""


@dataclass(frozen=True, eq=False)
class ShardInfo:
    """A finished shard's metadata, read without touching image data.

    Attributes:
        path: the shard file.
        schema_version: layout version the file was written with.
        image_size: (W, H) of every image in the shard.
        views: V view names, in the order of the V axis.
        robot: the robot every episode shows.
        created_by: ``"rac-core X.Y.Z"`` of the writer.
        has_depth: whether ``frames/depth`` exists.
        num_joints: J.
        num_objects: N.
        lengths: int64 [E] frames per episode.
        seeds: int64 [E] episode seeds.
        variants: E robot variant names.
        tasks: E task names.
        attrs: extra file attributes given to the writer (e.g. ``collection_seed``).
    """

    path: Path
    schema_version: int
    image_size: tuple[int, int]
    views: tuple[str, ...]
    robot: str
    created_by: str
    has_depth: bool
    num_joints: int
    num_objects: int
    lengths: np.ndarray
    seeds: np.ndarray
    variants: tuple[str, ...]
    tasks: tuple[str, ...]
    attrs: Mapping[str, Any] = field(default_factory=dict)

    @property
    def episodes(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def frames(self) -> int:
        return int(self.lengths.sum())

    @property
    def offsets(self) -> np.ndarray:
        """int64 [E] first frame row of each episode."""
        return np.cumsum(self.lengths) - self.lengths

    def view_index(self, view: int | str) -> int:
        """Position of ``view`` (an index or a name) on the V axis; ValueError naming the file if absent."""
        if isinstance(view, str):
            if view not in self.views:
                raise ValueError(f"{self.path}: no view named {view!r}; the shard has views {list(self.views)}")
            return self.views.index(view)
        if not 0 <= view < len(self.views):
            raise ValueError(f"{self.path}: view index {view} out of range; the shard has {len(self.views)} view(s) {list(self.views)}")
        return int(view)


# ---------------------------------------------------------------------------------------------- writing


class ShardWriter:
    """Writes episodes into one shard; the file appears under its final name only when the writer closes.

    Episodes go to a temporary file beside ``path`` (``.NAME.XXXX.tmp``); :meth:`close` marks the shard
    complete, syncs it to disk and renames it, so a crash never leaves a file that looks finished.
    Use it as a context manager: leaving the block by an exception removes the temporary file.

    All episodes of a shard must share the robot, the view names, the image size, J, N and whether
    depth is recorded.

    Args:
        path: the finished shard's path (conventionally ending in ``.h5``).
        compression: ``"gzip"``, ``"lzf"`` or None, for every dataset.
        compression_level: gzip level 1-9 (ignored for lzf).
        attrs: extra JSON-like file attributes (numbers, strings, lists of them).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        compression: str | None = DEFAULT_COMPRESSION,
        compression_level: int = DEFAULT_COMPRESSION_LEVEL,
        attrs: Mapping[str, Any] | None = None,
    ) -> None:
        if compression not in ("gzip", "lzf", None):
            raise ValueError(f"compression must be 'gzip', 'lzf' or None, got {compression!r}")
        self.path = Path(path)
        self._filters: dict[str, Any] = {"compression": compression, "fletcher32": True}
        if compression == "gzip":
            self._filters["compression_opts"] = compression_level
        self._attrs = dict(attrs or {})
        if reserved := sorted(set(self._attrs) & set(_RESERVED_ATTRS)):
            raise ValueError(f"{self.path}: attributes {reserved} are set by the writer itself")
        self._stack = ExitStack()
        self._tmp = self._stack.enter_context(atomic_path(self.path))
        try:
            # HDF5 1.10 structures (readable by HDF5 >= 1.10): a third less memory per open shard than the default.
            self._file = h5py.File(self._tmp, "w", libver=("v110", "v110"))
        except BaseException:
            self._stack.__exit__(*sys.exc_info())  # removes the temporary file
            raise
        self._stack.callback(self._file.close)  # runs before atomic_path renames or removes the file
        self._file.attrs.update(format=FORMAT, schema_version=SCHEMA_VERSION)  # a partial file reads as an unfinished shard
        self._first: Episode | None = None
        self._closed = False
        self._frames = 0
        self._meta: dict[str, list[Any]] = {k: [] for k in ("length", "seed", "variant", "task", "intrinsics", "extrinsics")}
        self._lowdim: dict[str, list[np.ndarray]] = {name: [] for name in _LOWDIM_FIELDS}

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        elif not self._closed:
            self._closed = True
            self._stack.__exit__(exc_type, exc, tb)  # closes and removes the temporary file

    @property
    def episodes(self) -> int:
        """Episodes added so far."""
        return len(self._meta["length"])

    def add(self, episode: Episode) -> None:
        """Append one episode: image arrays are written now, the small per-frame arrays on :meth:`close`."""
        if not isinstance(episode, Episode):
            raise TypeError(f"{self.path}: expected an Episode, got {type(episode).__name__}")
        if self._first is None:
            self._create_image_datasets(episode)
            self._first = episode
        else:
            self._check_compatible(episode)
        L, start = episode.length, self._frames
        for name in _IMAGE_FIELDS:
            array = getattr(episode, name)
            if array is not None:
                dataset = self._file["frames"][name]
                dataset.resize(start + L, axis=0)
                dataset[start:] = array
        self._frames += L
        actions = np.full((L, ACTION_DIM), np.nan, dtype=np.float32)
        actions[:-1] = episode.actions
        # Buffered: appending a few rows to a compressed chunk would rewrite that chunk for every episode.
        for name in _LOWDIM_FIELDS:
            self._lowdim[name].append(actions if name == "actions" else getattr(episode, name))
        for key, value in (("length", L), ("seed", episode.seed), ("variant", episode.variant), ("task", episode.task),
                           ("intrinsics", episode.intrinsics), ("extrinsics", episode.extrinsics)):
            self._meta[key].append(value)

    def close(self) -> Path:
        """Finish the shard: write the per-frame and episode tables, mark it complete, sync, rename. Returns ``path``."""
        if self._closed:
            raise ValueError(f"{self.path}: shard writer already closed")
        self._closed = True
        with self._stack:  # on leaving: rename, or remove the temporary file if finishing failed
            if self._first is None:
                raise ValueError(f"{self.path}: a shard needs at least one episode")
            self._finish(self._first)
        return self.path

    def _create_image_datasets(self, first: Episode) -> None:
        frames = self._file.create_group("frames")
        for name in _IMAGE_FIELDS:
            array = getattr(first, name)
            if array is not None:
                frames.create_dataset(
                    name, shape=(0,) + array.shape[1:], maxshape=(None,) + array.shape[1:], dtype=array.dtype,
                    chunks=(1, 1) + array.shape[2:], shuffle=array.dtype.itemsize > 1, track_times=False, **self._filters,
                )

    def _check_compatible(self, episode: Episode) -> None:
        first = self._first
        assert first is not None
        checks = {
            "robot": (first.robot, episode.robot),
            "camera_names": (first.camera_names, episode.camera_names),
            "image_size": (first.image_size, episode.image_size),
            "joints J": (first.joints.shape[1], episode.joints.shape[1]),
            "objects N": (first.object_poses.shape[1], episode.object_poses.shape[1]),
            "depth": (first.depth is not None, episode.depth is not None),
        }
        for what, (want, got) in checks.items():
            if want != got:
                raise ValueError(
                    f"{self.path}: episode {self.episodes} (seed {episode.seed}) has {what} {got!r}, "
                    f"but the shard's first episode has {want!r}; write it to another shard"
                )

    def _finish(self, first: Episode) -> None:
        frames = self._file["frames"]
        for name, parts in self._lowdim.items():
            self._table(frames, name, np.concatenate(parts))
        table = self._file.create_group("episodes")
        meta = self._meta
        self._table(table, "length", np.asarray(meta["length"], np.int64))
        self._table(table, "seed", np.asarray(meta["seed"], np.int64))
        for key in ("variant", "task"):
            table.create_dataset(key, data=np.asarray(meta[key], dtype=object), dtype=h5py.string_dtype(), track_times=False)
        for key in ("intrinsics", "extrinsics"):
            self._table(table, key, np.stack(meta[key]))
        attrs = self._file.attrs
        for key, value in self._attrs.items():
            attrs[key] = value
        attrs.update(
            image_size=np.asarray(first.image_size, np.int64),
            views=list(first.camera_names),
            robot=first.robot,
            created_by=_created_by(),
            episodes=self.episodes,
            frames=self._frames,
            has_depth=first.depth is not None,
        )
        attrs["complete"] = True  # last: a file without it was never finished
        self._file.close()
        with open(self._tmp, "rb") as f:
            os.fsync(f.fileno())

    def _table(self, group: h5py.Group, name: str, data: np.ndarray) -> None:
        if data.size == 0:  # e.g. no objects: HDF5 cannot chunk an axis of length 0
            group.create_dataset(name, data=data, track_times=False)
            return
        chunks = (min(_TABLE_CHUNK_ROWS, data.shape[0]),) + data.shape[1:]
        group.create_dataset(name, data=data, chunks=chunks, shuffle=True, track_times=False, **self._filters)


def _created_by() -> str:
    try:
        return f"rac-core {version('rac-core')}"
    except PackageNotFoundError:
        return "rac-core (not installed)"


# ---------------------------------------------------------------------------------------------- reading


def find_shards(paths_or_dir: str | Path | Iterable[str | Path]) -> list[Path]:
    """Shard files to read: every ``*.h5`` under a folder (recursively, sorted), or the given files.

    Temporary files of unfinished shards (``.NAME.XXXX.tmp``) never match.

    Raises:
        FileNotFoundError: naming a path that does not exist.
    """
    items = [paths_or_dir] if isinstance(paths_or_dir, (str, Path)) else list(paths_or_dir)
    shards: list[Path] = []
    for item in map(Path, items):
        if item.is_dir():
            shards.extend(sorted(p for p in item.rglob(f"*{SHARD_SUFFIX}") if p.is_file()))
        elif item.is_file():
            shards.append(item)
        else:
            raise FileNotFoundError(f"{item}: no such shard file or folder")
    return shards


def read_shard_info(path: str | Path) -> ShardInfo:
    """Read a shard's metadata (attributes and the episode table; no image data).

    Raises:
        ShardError: the file is truncated, corrupt, unfinished or not a rac shard.
        SchemaVersionError: the file has another schema version than :data:`SCHEMA_VERSION`.
    """
    path = Path(path)
    with _open_h5(path) as f:
        return _read_info(path, f)


def _open_h5(path: Path) -> h5py.File:
    try:
        return h5py.File(path, "r", rdcc_nbytes=_CHUNK_CACHE_BYTES)
    except OSError as exc:
        raise ShardError(f"{path}: not a readable HDF5 file (truncated or corrupt?): {exc}") from None


def _read_info(path: Path, f: h5py.File) -> ShardInfo:
    try:
        attrs = f.attrs
        if attrs.get("format") != FORMAT:
            raise ShardError(f"{path}: not a rac episode shard (format attribute {attrs.get('format')!r}, expected {FORMAT!r})")
        found = int(attrs["schema_version"])
        if found != SCHEMA_VERSION:
            raise SchemaVersionError(f"{path}: schema version {found}, but this rac-core reads schema version {SCHEMA_VERSION}")
        if not attrs.get("complete", False):
            raise ShardError(f"{path}: unfinished shard (no 'complete' mark)")
        table, frames = f["episodes"], f["frames"]
        lengths = table["length"][()].astype(np.int64)
        width, height = (int(v) for v in attrs["image_size"])
        views = tuple(str(v) for v in attrs["views"])
        has_depth = bool(attrs["has_depth"])
        missing = [name for name in _FRAME_FIELDS if name not in frames and (name != "depth" or has_depth)]
        if missing:
            raise ShardError(f"{path}: damaged shard: missing frames/{', frames/'.join(missing)}")
        total = int(lengths.sum())
        shapes = {name: frames[name].shape for name in frames}
        if shapes["images"] != (total, len(views), height, width, 3) or any(shape[0] != total for shape in shapes.values()):
            raise ShardError(
                f"{path}: damaged shard: frame array shapes {shapes} do not match the episode table "
                f"({total} frames of {len(views)} view(s) at {width}x{height})"
            )
        return ShardInfo(
            path=path,
            schema_version=found,
            image_size=(width, height),
            views=views,
            robot=str(attrs["robot"]),
            created_by=str(attrs["created_by"]),
            has_depth=has_depth,
            num_joints=int(frames["joints"].shape[1]),
            num_objects=int(frames["object_poses"].shape[1]),
            lengths=lengths,
            seeds=table["seed"][()].astype(np.int64),
            variants=tuple(table["variant"].asstr()[()]),
            tasks=tuple(table["task"].asstr()[()]),
            attrs={k: _plain(v) for k, v in attrs.items() if k not in _RESERVED_ATTRS},
        )
    except (KeyError, OSError, ValueError, TypeError) as exc:
        if isinstance(exc, SchemaVersionError):
            raise
        raise ShardError(f"{path}: damaged shard metadata: {type(exc).__name__}: {exc}") from None


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value.item() if isinstance(value, np.generic) else value


class Shard:
    """A finished shard opened for reading. Use :func:`open_shard`; close it (or use ``with``) when done.

    Args:
        path: the shard file.
        info: its metadata when already read (skips re-reading the episode table).

    Raises:
        ShardError, SchemaVersionError: as :func:`read_shard_info`.
    """

    def __init__(self, path: str | Path, info: ShardInfo | None = None) -> None:
        self.path = Path(path)
        self._file = _open_h5(self.path)
        try:
            self.info = info if info is not None else _read_info(self.path, self._file)
            # Looking a dataset up by name costs about as much as reading a window from it, so handles are
            # kept; opened on first use, since each open dataset costs memory for as long as the shard is open.
            self._datasets: dict[str, h5py.Dataset] = {}
            self._offsets = self.info.offsets
        except BaseException:
            self._file.close()
            raise

    def __enter__(self) -> Shard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __len__(self) -> int:
        return self.info.episodes

    def close(self) -> None:
        self._file.close()

    def read_episode(self, index: int) -> Episode:
        """Episode ``index`` (0-based) with all its arrays."""
        first, L = self._locate(index)
        rows = slice(first, first + L)
        fields = [name for name in _FRAME_FIELDS if name != "depth" or self.info.has_depth]
        arrays = {name: self._read(f"frames/{name}", rows, index) for name in fields}
        info = self.info
        return Episode(
            depth=arrays.pop("depth", None),
            actions=arrays.pop("actions")[:-1],
            **arrays,
            robot=info.robot,
            variant=info.variants[index],
            seed=int(info.seeds[index]),
            camera_names=info.views,
            intrinsics=self._read("episodes/intrinsics", index, index),
            extrinsics=self._read("episodes/extrinsics", index, index),
            task=info.tasks[index],
        )

    def read_window(self, episode: int, start: int, length: int, view: int, action_dims: int = ACTION_DIM) -> dict[str, np.ndarray]:
        """Frames ``start : start + length`` of one episode, one view.

        Returns:
            ``images`` uint8 [T, H, W, 3], ``masks`` bool [T, H, W], ``states`` float32 [T, 5] (ee_state) and
            ``actions`` float32 [T - 1, action_dims] (the actions between those frames), T = ``length``.
        """
        first, L = self._locate(episode)
        if not (0 <= start and length >= 1 and start + length <= L):
            raise IndexError(f"{self.path}: frames {start}:{start + length} are outside episode {episode} of {L} frames")
        if not 1 <= action_dims <= ACTION_DIM:
            raise ValueError(f"action_dims must be in 1..{ACTION_DIM}, got {action_dims}")
        rows = slice(first + start, first + start + length)
        return {
            "images": self._read("frames/images", (rows, view), episode),
            "masks": self._read("frames/masks", (rows, view), episode),
            "states": self._read("frames/ee_state", rows, episode),
            "actions": self._read("frames/actions", (slice(rows.start, rows.stop - 1), slice(0, action_dims)), episode),
        }

    def _locate(self, index: int) -> tuple[int, int]:
        if not 0 <= index < self.info.episodes:
            raise IndexError(f"{self.path}: episode {index} out of range; the shard has {self.info.episodes} episode(s)")
        return int(self._offsets[index]), int(self.info.lengths[index])

    def _read(self, name: str, selection: Any, episode: int) -> np.ndarray:
        dataset = self._datasets.get(name)
        if dataset is None:
            dataset = self._datasets[name] = self._file[name]
        try:
            return dataset[selection]
        except OSError as exc:  # a failed checksum or decompression: the bytes on disk are damaged
            raise ShardError(f"{self.path}: episode {episode}: cannot read {name} (damaged data?): {exc}") from None


def open_shard(path: str | Path) -> Shard:
    """Open a finished shard for reading (see :class:`Shard`)."""
    return Shard(path)


def read_episode(path: str | Path, index: int) -> Episode:
    """Read episode ``index`` of the shard at ``path``."""
    with Shard(path) as shard:
        return shard.read_episode(index)


def verify_shard(path: str | Path) -> str | None:
    """Read every byte of a shard through its checksums; the problem found, or None when it is sound."""
    try:
        with Shard(path) as shard:
            for index in range(len(shard)):
                shard.read_episode(index)
    except (ShardError, SchemaVersionError, ValueError, KeyError, OSError) as exc:
        return str(exc) if isinstance(exc, (ShardError, SchemaVersionError)) else f"{path}: {type(exc).__name__}: {exc}"
    return None


def read_shard_infos(paths_or_dir: str | Path | Iterable[str | Path]) -> list[ShardInfo]:
    """Metadata of every readable shard under ``paths_or_dir`` (see :func:`find_shards`).

    A truncated, corrupt or unfinished shard is named in a warning and skipped, so one bad file does not
    stop the rest of a dataset from loading.

    Raises:
        SchemaVersionError: a shard has another schema version (rewrite or convert it; it is not skipped).
    """
    infos = []
    for path in find_shards(paths_or_dir):
        try:
            infos.append(read_shard_info(path))
        except ShardError as exc:
            warnings.warn(f"skipping unreadable shard: {exc}", stacklevel=2)
    return infos
