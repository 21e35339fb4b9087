"""Subsequences of recorded episodes for world-model training, streamed from shards."""

from __future__ import annotations

import hashlib
import os
import resource
import warnings
from collections import OrderedDict
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from rac_core.data.info import fingerprint
from rac_core.data.schema import ACTION_DIM
from rac_core.data.shards import ImageSizeError, Shard, ShardInfo, read_shard_infos
from rac_core.world_memory import WorldMemory

__all__ = ["SequenceDataset", "Split", "in_validation"]

Split = Literal["train", "val", "all"]




def in_validation(shard_name: str, episode: int, seed: int, val_fraction: float) -> bool:
    """Whether episode ``episode`` of the shard file named ``shard_name`` belongs to the validation split.

    A hash of (shard file name, episode index, seed), so the assignment of an episode never changes when
    shards are added, removed or moved to another folder.
    """
    digest = hashlib.blake2b(f"{shard_name}\0{episode}\0{seed}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") / 2.0**64 < val_fraction


class SequenceDataset(Dataset[dict[str, Any]]):
    """Windows of ``n_past + n_future`` consecutive frames of one view, read from episode shards on demand.

    The index holds a few integers per episode and is built from shard metadata only; image data is read
    in ``__getitem__``. Shards are opened lazily in the process that reads them, so the dataset is safe to
    use with ``DataLoader(num_workers > 0)`` under fork, spawn or forkserver.

    Each sample (T = ``n_past + n_future``)::

        images   uint8   [T, H, W, 3]
        masks    bool    [T, H, W]          robot pixels
        states   float32 [T, 5]             ee_state: x, y, z in [0, 1] by the workspace, yaw, gripper
        actions  float32 [T - 1, A]         the first A = action_dims columns of (dx, dy, dz, dyaw, gripper)
        robot    str

    and with ``world_memory`` the :class:`~rac_core.world_memory.WorldMemory` of the episode's frames
    up to the window's first one::

        memory_colours  float32 [3, H, W]
        memory_known    bool    [H, W]

    Args:
        paths_or_dir: a folder (every ``*.h5`` below it), one shard file, or a list of them.
        n_past: conditioning frames (>= 1).
        n_future: frames to predict (>= 0).
        view: camera index or name.
        action_dims: A, how many leading action columns to return (1..5; 2 for pushing).
        split: ``"train"``, ``"val"`` or ``"all"`` episodes (see :func:`in_validation`).
        val_fraction: share of episodes in the validation split.
        seed: split seed.
        image_size: required (W, H); None accepts the size of the first shard (all must agree).
        world_memory: add the episode's world memory up to each window (evaluation; it reads the
            episode's earlier frames too).
        max_open_shards: shards each process keeps open (about 1 MB and a file descriptor each); past it
            the least recently used is closed. Reopening costs about 1.5 ms, a few times a window's read.
            None: 256, or a quarter of the process's file descriptor limit if that is lower.

    Raises:
        ValueError: invalid arguments, or no window of T frames in the split.
        ImageSizeError: a shard has another image size, naming the file and both sizes.
        SchemaVersionError: a shard has another schema version.

    Truncated or corrupt shards are named in a warning and skipped.
    """

    def __init__(
        self,
        paths_or_dir: str | Path | Iterable[str | Path],
        n_past: int = 1,
        n_future: int = 5,
        view: int | str = 0,
        action_dims: int = ACTION_DIM,
        split: Split = "train",
        val_fraction: float = 0.1,
        seed: int = 0,
        image_size: tuple[int, int] | None = None,
        world_memory: bool = False,
        max_open_shards: int | None = None,
    ) -> None:
        if n_past < 1 or n_future < 0:
            raise ValueError(f"need n_past >= 1 and n_future >= 0, got n_past={n_past}, n_future={n_future}")
        if not 1 <= action_dims <= ACTION_DIM:
            raise ValueError(f"action_dims must be in 1..{ACTION_DIM}, got {action_dims}")
        if split not in ("train", "val", "all"):
            raise ValueError(f"split must be 'train', 'val' or 'all', got {split!r}")
        if not 0.0 <= val_fraction <= 1.0:
            raise ValueError(f"val_fraction must be in [0, 1], got {val_fraction}")
        if max_open_shards is None:
            max_open_shards = max(1, min(256, resource.getrlimit(resource.RLIMIT_NOFILE)[0] // 4))
        if max_open_shards < 1:
            raise ValueError(f"max_open_shards must be >= 1, got {max_open_shards}")
        self.sequence_length = n_past + n_future
        self.action_dims = action_dims
        self.split = split
        self.world_memory = world_memory
        self.shards: tuple[ShardInfo, ...] = tuple(read_shard_infos(paths_or_dir))
        if not self.shards:
            raise ValueError(f"{paths_or_dir}: no readable shards")
        self.image_size = _common_image_size(self.shards, image_size)
        self._views = [info.view_index(view) for info in self.shards]
        self._robots = [info.robot for info in self.shards]
        self._index_episodes(val_fraction, seed)
        self._max_open = max_open_shards
        self._open: OrderedDict[int, Shard] = OrderedDict()
        self._pid = os.getpid()

    def _index_episodes(self, val_fraction: float, seed: int) -> None:
        T = self.sequence_length
        shard_ids, episodes, windows = [], [], []
        too_short = 0
        for k, info in enumerate(self.shards):
            chosen = np.ones(info.episodes, bool)
            if self.split != "all":
                val = np.array([in_validation(info.path.name, e, seed, val_fraction) for e in range(info.episodes)], bool)
                chosen = val if self.split == "val" else ~val
            count = np.maximum(info.lengths - T + 1, 0)
            too_short += int((chosen & (count == 0)).sum())
            keep = np.flatnonzero(chosen & (count > 0))
            shard_ids.append(np.full(keep.shape, k, np.int32))
            episodes.append(keep.astype(np.int32))
            windows.append(count[keep])
        if too_short:
            warnings.warn(f"{too_short} episode(s) in split {self.split!r} have fewer than {T} frames and are left out", stacklevel=3)
        # Window i lives in episode e with cum[e] <= i < cum[e + 1], at start frame i - cum[e].
        self._shard_of = np.concatenate(shard_ids)
        self._episode_of = np.concatenate(episodes)
        self._cum = np.concatenate([[0], np.cumsum(np.concatenate(windows))]).astype(np.int64)
        if len(self) == 0:
            raise ValueError(f"no window of {T} frames in split {self.split!r} of {len(self.shards)} shard(s)")

    @property
    def num_episodes(self) -> int:
        """Episodes that contribute windows."""
        return int(self._episode_of.shape[0])

    @property
    def episode_ids(self) -> list[tuple[str, int]]:
        """(shard file name, episode index) of every episode that contributes windows, in index order."""
        return [(self.shards[k].path.name, int(e)) for k, e in zip(self._shard_of, self._episode_of)]

    def fingerprint(self) -> str:
        """:func:`rac_core.data.fingerprint` of the shards this dataset reads (for training checkpoints)."""
        return fingerprint([info.path for info in self.shards])

    def __len__(self) -> int:
        return int(self._cum[-1])

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not 0 <= index < len(self):
            raise IndexError(f"window {index} out of range for a dataset of {len(self)}")
        e = int(np.searchsorted(self._cum, index, side="right")) - 1
        k, episode, start = int(self._shard_of[e]), int(self._episode_of[e]), index - int(self._cum[e])
        shard = self._shard(k)
        window = shard.read_window(episode, start, self.sequence_length, self._views[k], self.action_dims)
        sample: dict[str, Any] = {name: torch.from_numpy(array) for name, array in window.items()}
        sample["robot"] = self._robots[k]
        if self.world_memory:
            seen = shard.read_window(episode, 0, start + 1, self._views[k], 1)
            memory = WorldMemory.from_frames(torch.from_numpy(seen["images"])[:, None], torch.from_numpy(seen["masks"])[:, None])
            sample["memory_colours"], sample["memory_known"] = memory.colours[0], memory.known[0]
        return sample

    def _shard(self, k: int) -> Shard:
        if os.getpid() != self._pid:  # a forked worker must not share the parent's HDF5 handles
            self._open = OrderedDict()
            self._pid = os.getpid()
        shard = self._open.get(k)
        if shard is None:
            if len(self._open) >= self._max_open:
                self._open.popitem(last=False)[1].close()
            shard = self._open[k] = Shard(self.shards[k].path, self.shards[k])
        self._open.move_to_end(k)
        return shard

    def close(self) -> None:
        """Close the shards this process opened (they reopen on the next read)."""
        for shard in self._open.values():
            shard.close()
        self._open.clear()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_open"] = OrderedDict()  # open HDF5 files cannot travel to another process
        return state


def _common_image_size(shards: tuple[ShardInfo, ...], requested: tuple[int, int] | None) -> tuple[int, int]:
    reference = shards[0]
    want = tuple(requested) if requested is not None else reference.image_size
    for info in shards:
        if info.image_size != want:
            source = f"image_size={want[0]}x{want[1]} was requested" if requested is not None else f"{reference.path} has {want[0]}x{want[1]}"
            got = f"{info.image_size[0]}x{info.image_size[1]}"
            raise ImageSizeError(f"{info.path}: images are {got} (W x H), but {source}")
    return (int(want[0]), int(want[1]))
