"""Reading a LeRobot dataset folder (v3.0, or the v2.x one-file-per-episode layout) episode by episode.

The reader is strict where LeRobot's loader would trust the metadata: a missing file or column, a feature of
another shape than ``info.json`` says, frame rows or video frames that do not match an episode's length, or
frame indices and timestamps out of order raise
:class:`~rac_core.data.lerobot.format.LerobotFormatError` naming the file, the field and the value.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rac_core.data.lerobot.arrow import require_pyarrow
from rac_core.data.lerobot.columns import INDEX, image_column, numeric_column
from rac_core.data.lerobot.format import (
    NUMERIC_DTYPES,
    Feature,
    LerobotFormatError,
    LerobotInfo,
    load_info,
)
from rac_core.data.lerobot.metadata import (
    LerobotEpisodeMeta,
    RacMeta,
    read_episodes,
    read_parquet,
    read_rac_meta,
    read_tasks,
)
from rac_core.data.lerobot.video import Mp4Reader

__all__ = ["LerobotEpisode", "LerobotEpisodeMeta", "LerobotReader", "RacMeta"]


@dataclass(frozen=True, eq=False)
class LerobotEpisode:
    """One episode as stored.

    Attributes:
        meta: where it came from.
        columns: numeric feature -> array [L, *shape] in the stored dtype (shape-[1] features as [L, 1]).
        frames: video or image feature -> uint8 [L, H, W, C].
        timestamps: float64 [L] seconds from the episode's start.
        task_indices: int64 [L] per-frame ``task_index``.
        task: the first frame's task string (``""`` when the dataset has no tasks).
    """

    meta: LerobotEpisodeMeta
    columns: dict[str, np.ndarray]
    frames: dict[str, np.ndarray]
    timestamps: np.ndarray
    task_indices: np.ndarray
    task: str

    @property
    def length(self) -> int:
        return self.meta.length


class LerobotReader:
    """A LeRobot dataset folder opened for reading; use as a context manager (it holds video decoders).

    Args:
        root: the dataset folder (with ``meta/info.json``).

    Raises:
        FileNotFoundError: ``root`` or ``meta/info.json`` missing.
        MissingExtraError: pyarrow is not installed.
        LerobotFormatError: ``info.json``, the task or episode metadata or ``meta/rac.json`` break the format.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        require_pyarrow()
        self.info: LerobotInfo = load_info(self.root)
        self.tasks: dict[int, str] = read_tasks(self.info)
        self.episodes: list[LerobotEpisodeMeta] = read_episodes(self.info)
        self.rac: RacMeta | None = read_rac_meta(self.info, self.episodes)
        self._table: tuple[Path, Any] | None = None
        self._videos: dict[str, Mp4Reader] = {}

    def __enter__(self) -> LerobotReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __len__(self) -> int:
        return len(self.episodes)

    def close(self) -> None:
        for reader in self._videos.values():
            reader.close()
        self._videos.clear()
        self._table = None

    def read_episode(self, position: int, keys: Iterable[str] | None = None) -> LerobotEpisode:
        """Episode ``position`` (0-based, in ``episode_index`` order) with the features ``keys`` (None: all).

        Raises:
            LerobotFormatError: naming the file and the field: a missing file or column, a column whose shape is
                not the feature's, rows or video frames that do not match the length, or bad indices.
        """
        meta = self.episodes[position]
        wanted = list(self.info.features) if keys is None else list(dict.fromkeys(keys))
        features = [self.info.feature(key, "reading an episode") for key in wanted]
        table = self._episode_rows(meta)
        where = f"{meta.data_file}: episode {meta.index}"
        timestamps = numeric_column(table, INDEX["timestamp"], where).astype(np.float64)[:, 0]
        if not np.isfinite(timestamps).all() or (np.diff(timestamps) <= 0).any():
            raise LerobotFormatError(f"{where}: timestamp must be finite and increasing, got {timestamps[:8].tolist()}...")
        task_indices = (
            numeric_column(table, INDEX["task_index"], where)[:, 0].astype(np.int64)
            if "task_index" in table.column_names else np.zeros(meta.length, np.int64)
        )
        unknown = sorted(set(task_indices.tolist()) - set(self.tasks))
        if unknown and self.tasks:
            raise LerobotFormatError(f"{where}: task_index {unknown} not in the task table")
        columns: dict[str, np.ndarray] = {}
        frames: dict[str, np.ndarray] = {}
        for feature in features:
            if feature.dtype == "video":
                frames[feature.key] = self._video(meta, feature, timestamps)
            elif feature.dtype == "image":
                frames[feature.key] = image_column(table, feature, where, self.root)
            elif feature.dtype in NUMERIC_DTYPES:
                columns[feature.key] = numeric_column(table, feature, where)
        task = self.tasks.get(int(task_indices[0]), meta.tasks[0] if meta.tasks else "")
        return LerobotEpisode(meta=meta, columns=columns, frames=frames, timestamps=timestamps, task_indices=task_indices, task=task)

    def _episode_rows(self, meta: LerobotEpisodeMeta) -> Any:
        """The episode's rows of its data file, checked against its length and indices."""
        if self._table is None or self._table[0] != meta.data_file:
            self._table = (meta.data_file, read_parquet(meta.data_file, "frame data"))
        path, table = self._table
        where = f"{path}: episode {meta.index}"
        for name in ("episode_index", "frame_index", "timestamp"):
            if name not in table.column_names:
                raise LerobotFormatError(f"{path}: no column {name!r}; the columns are {table.column_names}")
        episode_column = numeric_column(table, INDEX["episode_index"], str(path))[:, 0]
        rows = np.flatnonzero(episode_column == meta.index)
        if len(rows) != meta.length:
            raise LerobotFormatError(f"{where}: {len(rows)} frame row(s), but the episode metadata says length {meta.length}")
        if len(rows) and rows[-1] - rows[0] + 1 != len(rows):
            raise LerobotFormatError(f"{where}: the episode's rows are not contiguous")
        rows_table = table.slice(int(rows[0]), len(rows))
        frame_index = numeric_column(rows_table, INDEX["frame_index"], where)[:, 0]
        if not np.array_equal(frame_index, np.arange(meta.length)):
            raise LerobotFormatError(f"{where}: frame_index must run 0..{meta.length - 1}, got {frame_index[:8].tolist()}...")
        if meta.first_row is not None and "index" in rows_table.column_names:
            index = numeric_column(rows_table, INDEX["index"], where)[:, 0]
            if not np.array_equal(index, np.arange(meta.first_row, meta.first_row + meta.length)):
                raise LerobotFormatError(
                    f"{where}: index runs {index[0]}..{index[-1]}, but dataset_from_index / dataset_to_index say "
                    f"{meta.first_row}..{meta.first_row + meta.length - 1}"
                )
        return rows_table

    def _video(self, meta: LerobotEpisodeMeta, feature: Feature, timestamps: np.ndarray) -> np.ndarray:
        path, start = meta.videos[feature.key]
        fps = self.info.fps
        where = f"{feature.key} of episode {meta.index}"
        if feature.key in meta.video_ends:
            span = round((meta.video_ends[feature.key] - start) * fps)
            if abs(span - meta.length) > 1:  # one frame of slack for rounded durations
                raise LerobotFormatError(
                    f"{path}: {where}: from_timestamp {start} to to_timestamp {meta.video_ends[feature.key]} is {span} frame(s) "
                    f"at {fps} fps, but the episode has {meta.length}"
                )
        reader = self._videos.get(feature.key)
        if reader is None or reader.path != path:
            if reader is not None:
                reader.close()
            reader = self._videos[feature.key] = Mp4Reader(path, f"{path}: {where}")
        indices = np.rint((start + timestamps) * fps).astype(np.int64)
        height, width = feature.shape[:2]
        frames = reader.read(indices, (width, height))
        if self.info.is_legacy:
            total = reader.count()
            if total != meta.length:
                raise LerobotFormatError(f"{path}: {where}: the video has {total} frame(s), but the episode has {meta.length}")
        return frames
