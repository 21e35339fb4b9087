"""Writing rac episodes as a LeRobot v3.0 dataset folder, atomically.

The folder is filled under a temporary name beside the target (``.NAME.XXXXXXXX.tmp``) and renamed when the
writer closes, so a crash or an error never leaves a folder that looks like a finished dataset. Episodes are
packed into data and video files as LeRobot packs them: a new file when the current one would pass
``data_files_size_in_mb`` / ``video_files_size_in_mb``, 1000 files per ``chunk-XXX`` folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from rac_core.data.lerobot.arrow import require_pyarrow
from rac_core.data.lerobot.format import (
    CHUNKS_SIZE,
    CODEBASE_VERSION,
    DATA_FILES_SIZE_IN_MB,
    DATA_PATH,
    EPISODES_PATH,
    INDEX_FEATURES,
    INFO_PATH,
    RAC_META_FORMAT,
    RAC_META_PATH,
    RAC_META_VERSION,
    STATS_PATH,
    TASKS_PATH,
    VIDEO_FILES_SIZE_IN_MB,
    VIDEO_PATH,
    Feature,
)
from rac_core.data.lerobot.mapping import (
    IMAGE_PREFIX,
    MASK_PREFIX,
    episode_columns,
    export_features,
)
from rac_core.data.lerobot.stats import FeatureStats
from rac_core.data.lerobot.video import Mp4Writer, encode_png, video_info
from rac_core.data.schema import Episode

__all__ = ["LerobotWriter"]

_MB = 1024 * 1024


class LerobotWriter:
    """Writes episodes of one robot (same views, image size, J, N, depth) into a LeRobot v3.0 folder.

    Use it as a context manager: leaving the block by an exception removes the temporary folder, and
    :meth:`close` renames it to ``root``.

    Args:
        root: the dataset folder to create; it must not exist yet (or be an empty folder).
        fps: frames per second the episodes were recorded at (LeRobot stores timestamps, not just frames).
        robot: the robot name (``info.json`` ``robot_type``).
        views: V view names; image_size: (W, H), both even (mp4); num_joints: J; num_objects: N;
        has_depth: whether episodes carry depth.
        data_files_size_in_mb, video_files_size_in_mb: start a new data / video file past these sizes.
        chunks_size: files per ``chunk-XXX`` folder.

    Raises:
        ValueError: ``root`` exists and is not an empty folder, a bad fps or an odd image size.
    """

    def __init__(
        self,
        root: str | Path,
        *,
        fps: int,
        robot: str,
        views: tuple[str, ...],
        image_size: tuple[int, int],
        num_joints: int,
        num_objects: int,
        has_depth: bool,
        data_files_size_in_mb: float = DATA_FILES_SIZE_IN_MB,
        video_files_size_in_mb: float = VIDEO_FILES_SIZE_IN_MB,
        chunks_size: int = CHUNKS_SIZE,
    ) -> None:
        self._pa, self._pq = require_pyarrow()
        if isinstance(fps, bool) or not isinstance(fps, int) or fps < 1:
            raise ValueError(f"fps must be a positive integer (LeRobot stores it as one), got {fps!r}")
        width, height = image_size
        if width % 2 or height % 2:
            raise ValueError(f"LeRobot videos (mp4, yuv420p) need an even width and height; the episodes are {width}x{height}")
        if data_files_size_in_mb <= 0 or video_files_size_in_mb <= 0 or chunks_size < 1:
            raise ValueError("file sizes must be positive and chunks_size >= 1")
        self.root = Path(root)
        if self.root.exists() and (not self.root.is_dir() or any(self.root.iterdir())):
            raise ValueError(f"{self.root} already exists; export a LeRobot dataset into a new folder")
        self.fps = fps
        self.robot = robot
        self.views = tuple(views)
        self.image_size = (int(width), int(height))
        self.num_joints, self.num_objects, self.has_depth = num_joints, num_objects, has_depth
        self._limits = (data_files_size_in_mb * _MB, video_files_size_in_mb * _MB)
        self.chunks_size = chunks_size
        self.features: dict[str, Feature] = export_features(
            self.views, self.image_size, num_joints, num_objects, has_depth, video_info(fps, width, height)
        )
        self._columns = [key for key, f in self.features.items() if f.dtype != "video"] + list(INDEX_FEATURES)
        self._schema = self._arrow_schema()
        self.root.parent.mkdir(parents=True, exist_ok=True)
        # mkdir (not mkdtemp) so the folder gets the umask's permissions, like every file rac writes.
        self._tmp = self.root.parent / f".{self.root.name}.{secrets.token_hex(4)}.tmp"
        self._tmp.mkdir()
        self._closed = False
        self.episodes = 0
        self.frames = 0
        self._tasks: dict[str, int] = {}
        self._rows: list[dict[str, Any]] = []
        self._rac: list[dict[str, Any]] = []
        self._stats = {key: FeatureStats(image=f.dtype in ("video", "image")) for key, f in self.features.items() if len(f.shape) != 2}
        self._stats.update({key: FeatureStats() for key in INDEX_FEATURES})
        self._data: _File | None = None
        self._data_index = (0, 0)
        self._videos: dict[str, _File] = {}

    def __enter__(self) -> LerobotWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, *exc: object) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()

    def add(self, episode: Episode, source: dict[str, Any] | None = None) -> None:
        """Append one episode (task: ``episode.task``); ``source`` is extra per-episode metadata for ``meta/rac.json``.

        Raises:
            ValueError: the episode's robot, views, image size, J, N or depth differ from the writer's.
        """
        if self._closed:
            raise ValueError(f"{self.root}: LeRobot writer already closed")
        self._check(episode)
        index, L = self.episodes, episode.length
        task_index = self._tasks.setdefault(episode.task, len(self._tasks))
        arrays: dict[str, np.ndarray] = dict(episode_columns(episode))
        arrays.update(
            timestamp=(np.arange(L) / self.fps).astype(np.float32)[:, None],
            frame_index=np.arange(L, dtype=np.int64)[:, None],
            episode_index=np.full((L, 1), index, np.int64),
            index=np.arange(self.frames, self.frames + L, dtype=np.int64)[:, None],
            task_index=np.full((L, 1), task_index, np.int64),
        )
        masks = {MASK_PREFIX + view: episode.masks[:, v] for v, view in enumerate(self.views)}
        table = self._table(arrays, masks)
        data = self._next_data(table.nbytes)
        data.writer.write_table(table)  # one row group per episode, as LeRobot writes them
        data.bytes += table.nbytes
        row: dict[str, Any] = {
            "episode_index": index, "tasks": [episode.task], "length": L,
            "data/chunk_index": data.chunk, "data/file_index": data.file,
            "dataset_from_index": self.frames, "dataset_to_index": self.frames + L,
        }
        for v, view in enumerate(self.views):
            key = IMAGE_PREFIX + view
            video = self._next_video(key)
            first = video.frames
            video.writer.write(episode.images[:, v])
            video.frames += L
            row.update({  # from frame counts, not running sums of 1 / fps, so they stay exact multiples
                f"videos/{key}/chunk_index": video.chunk, f"videos/{key}/file_index": video.file,
                f"videos/{key}/from_timestamp": first / self.fps, f"videos/{key}/to_timestamp": (first + L) / self.fps,
            })
            self._stats[key].add(episode.images[:, v])
        row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        self._rows.append(row)
        for key, stats in self._stats.items():
            if key in masks:
                stats.add(masks[key][..., None].astype(np.uint8) * 255)
            elif key in arrays:
                stats.add(arrays[key])
        self._rac.append({
            "episode_index": index, "seed": episode.seed, "variant": episode.variant,
            "intrinsics": episode.intrinsics.tolist(), "extrinsics": episode.extrinsics.tolist(), **(source or {}),
        })
        self.episodes += 1
        self.frames += L

    def close(self) -> Path:
        """Write the metadata, sync every file and rename the folder to ``root``. Returns ``root``."""
        if self._closed:
            raise ValueError(f"{self.root}: LeRobot writer already closed")
        try:
            if not self.episodes:
                raise ValueError(f"{self.root}: a LeRobot dataset needs at least one episode")
            self._finish_files()
            self._write_metadata()
            _sync_tree(self._tmp)
            if self.root.is_dir():
                self.root.rmdir()  # the empty folder allowed at __init__; rmdir fails if something appeared since
            os.rename(self._tmp, self.root)
        except BaseException:
            self.abort()
            raise
        self._closed = True
        return self.root

    def abort(self) -> None:
        """Discard everything written (the temporary folder)."""
        self._closed = True
        for handle in [self._data, *self._videos.values()]:
            if handle is not None:
                with contextlib.suppress(Exception):  # the folder goes anyway
                    handle.writer.close()
        self._data, self._videos = None, {}
        shutil.rmtree(self._tmp, ignore_errors=True)

    # ------------------------------------------------------------------------------------------ internals

    def _check(self, episode: Episode) -> None:
        checks = {
            "robot": (self.robot, episode.robot), "camera_names": (self.views, episode.camera_names),
            "image_size": (self.image_size, episode.image_size), "joints J": (self.num_joints, episode.joints.shape[1]),
            "objects N": (self.num_objects, episode.object_poses.shape[1]), "depth": (self.has_depth, episode.depth is not None),
        }
        for what, (want, got) in checks.items():
            if want != got:
                raise ValueError(f"{self.root}: episode {self.episodes} (seed {episode.seed}) has {what} {got!r}, but the dataset has {want!r}")

    def _arrow_schema(self) -> Any:
        pa = self._pa
        fields = []
        features = {**self.features, **{k: Feature(k, v["dtype"], tuple(v["shape"]), v["names"]) for k, v in INDEX_FEATURES.items()}}
        for key in self._columns:
            feature = features[key]
            if feature.dtype == "image":
                kind = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
            else:
                value = pa.from_numpy_dtype(np.dtype(feature.dtype))
                if feature.shape == (1,):
                    kind = value
                elif len(feature.shape) == 1:
                    kind = pa.list_(value, feature.shape[0])  # what LeRobot's Sequence(length=D) features store
                else:
                    kind = pa.list_(pa.list_(value))  # the storage of Hugging Face's Array2D
            fields.append(pa.field(key, kind))
        return pa.schema(fields)

    def _table(self, arrays: dict[str, np.ndarray], masks: dict[str, np.ndarray]) -> Any:
        pa = self._pa
        columns = []
        for field in self._schema:
            key = field.name
            if key in masks:
                cells = [{"bytes": encode_png(m.astype(np.uint8) * 255), "path": None} for m in masks[key]]
                columns.append(pa.array(cells, type=field.type))
                continue
            values = np.ascontiguousarray(arrays[key])
            if pa.types.is_fixed_size_list(field.type):
                columns.append(pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), field.type.list_size))
            elif pa.types.is_list(field.type):
                L, H, W = values.shape
                inner = pa.ListArray.from_arrays(pa.array(np.arange(0, L * H * W + 1, W, dtype=np.int32)), pa.array(values.reshape(-1)))
                columns.append(pa.ListArray.from_arrays(pa.array(np.arange(0, L * H + 1, H, dtype=np.int32)), inner))
            else:
                columns.append(pa.array(values[:, 0], type=field.type))
        return pa.Table.from_arrays(columns, schema=self._schema)

    def _next_data(self, incoming: int) -> _File:
        """The data file to append ``incoming`` bytes to: the current one, or the next once it would pass the limit."""
        if self._data is not None and self._data.bytes and self._data.bytes + incoming >= self._limits[0]:
            self._data.writer.close()
            self._data = None
            self._data_index = _next_index(self._data_index, self.chunks_size)
        if self._data is None:
            chunk, file = self._data_index
            path = self._tmp / DATA_PATH.format(chunk_index=chunk, file_index=file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._data = _File(chunk, file, path, self._pq.ParquetWriter(path, self._schema, compression="snappy"))
        return self._data

    def _next_video(self, key: str) -> _File:
        video = self._videos.get(key)
        chunk, file = (0, 0) if video is None else (video.chunk, video.file)
        if video is not None and video.frames and video.path.stat().st_size >= self._limits[1]:
            video.writer.close()
            video = None
            chunk, file = _next_index((chunk, file), self.chunks_size)
        if video is None:
            path = self._tmp / VIDEO_PATH.format(video_key=key, chunk_index=chunk, file_index=file)
            path.parent.mkdir(parents=True, exist_ok=True)
            video = self._videos[key] = _File(chunk, file, path, Mp4Writer(path, self.fps, self.image_size))
        return video

    def _finish_files(self) -> None:
        for handle in [self._data, *self._videos.values()]:
            if handle is not None:
                handle.writer.close()
        self._data, self._videos = None, {}

    def _write_metadata(self) -> None:
        pa, pq = self._pa, self._pq
        features = {key: f.to_json() for key, f in self.features.items()}
        features.update({key: dict(value) for key, value in INDEX_FEATURES.items()})
        info = {
            "codebase_version": CODEBASE_VERSION, "robot_type": self.robot,
            "total_episodes": self.episodes, "total_frames": self.frames, "total_tasks": len(self._tasks),
            "chunks_size": self.chunks_size,
            "data_files_size_in_mb": _whole(self._limits[0] / _MB), "video_files_size_in_mb": _whole(self._limits[1] / _MB),
            "fps": self.fps, "splits": {"train": f"0:{self.episodes}"},
            "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": features,
        }
        _write_json(self._tmp / INFO_PATH, info)
        _write_json(self._tmp / STATS_PATH, {key: stats.result() for key, stats in self._stats.items()})
        # pandas metadata makes the task strings the table's index, as LeRobot (which reads it with pandas) expects.
        pandas_meta = {
            "index_columns": ["task"],
            "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
                {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
            ],
            "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3",
        }
        tasks = sorted(self._tasks.items(), key=lambda item: item[1])
        schema = pa.schema([("task_index", pa.int64()), ("task", pa.string())], metadata={b"pandas": json.dumps(pandas_meta).encode()})
        table = pa.table({"task_index": [i for _, i in tasks], "task": [t for t, _ in tasks]}, schema=schema)
        pq.write_table(table, self._tmp / TASKS_PATH)
        episodes = self._tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
        episodes.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(self._rows), episodes)
        _write_json(self._tmp / RAC_META_PATH, {
            "format": RAC_META_FORMAT, "version": RAC_META_VERSION, "created_by": _created_by(), "robot": self.robot,
            "views": list(self.views), "image_size": list(self.image_size), "num_joints": self.num_joints,
            "num_objects": self.num_objects, "has_depth": self.has_depth, "episodes": self._rac,
        })


class _File:
    """One data or video file being written: where it is, its chunk / file index and how full it is."""

    def __init__(self, chunk: int, file: int, path: Path, writer: Any) -> None:
        self.chunk, self.file, self.path, self.writer = chunk, file, path, writer
        self.bytes = 0
        self.frames = 0


def _next_index(index: tuple[int, int], chunks_size: int) -> tuple[int, int]:
    chunk, file = index
    return (chunk + 1, 0) if file + 1 >= chunks_size else (chunk, file + 1)


def _whole(value: float) -> int | float:
    return int(value) if float(value).is_integer() else value


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=4) + "\n", encoding="utf-8")


def _sync_tree(folder: Path) -> None:
    """fsync every file below ``folder`` so the rename never publishes data still in the page cache."""
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            with open(path, "rb") as f:
                os.fsync(f.fileno())


def _created_by() -> str:
    try:
        return f"rac-core {version('rac-core')}"
    except PackageNotFoundError:
        return "rac-core (not installed)"
