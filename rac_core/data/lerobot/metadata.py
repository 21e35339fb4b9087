"""A LeRobot dataset's metadata besides ``info.json``: the task table, the episode table and rac's ``meta/rac.json``.

v3.0 keeps tasks and episodes in parquet (``meta/tasks.parquet``, ``meta/episodes/chunk-XXX/file-XXX.parquet``),
v2.x in JSON lines (``meta/tasks.jsonl``, ``meta/episodes.jsonl``); both come out as the same records.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rac_core.data.lerobot.arrow import require_pyarrow
from rac_core.data.lerobot.format import (
    EPISODES_PATH,
    LEGACY_EPISODES_PATH,
    LEGACY_TASKS_PATH,
    RAC_META_FORMAT,
    RAC_META_PATH,
    RAC_META_VERSION,
    TASKS_PATH,
    LerobotFormatError,
    LerobotInfo,
)

__all__ = ["LerobotEpisodeMeta", "RacMeta", "read_episodes", "read_parquet", "read_rac_meta", "read_tasks"]


@dataclass(frozen=True)
class LerobotEpisodeMeta:
    """Where one episode lives, as the dataset's metadata says.

    Attributes:
        index: ``episode_index``.
        length: L frames.
        tasks: the episode's task strings (may be empty when the metadata lists none).
        data_file: the parquet file holding its frame rows.
        first_row: v3.0: ``dataset_from_index`` (the global ``index`` of its first frame); v2.x: None.
        videos: video key -> (mp4 file, ``from_timestamp`` of the episode's first frame in it, seconds).
        video_ends: video key -> ``to_timestamp`` (v3.0), to check against the length.
    """

    index: int
    length: int
    tasks: tuple[str, ...]
    data_file: Path
    first_row: int | None
    videos: dict[str, tuple[Path, float]] = field(default_factory=dict)
    video_ends: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class RacMeta:
    """``meta/rac.json`` of a dataset rac exported: what LeRobot's files have no place for.

    Attributes:
        robot: the robot name.
        views: V view names.
        num_objects: N (``observation.environment_state`` holds N object poses).
        episodes: ``episode_index`` -> {"seed", "variant", "intrinsics" [V, 3, 3], "extrinsics" [V, 4, 4], ...}.
        raw: the whole file.
    """

    robot: str
    views: tuple[str, ...]
    num_objects: int
    episodes: dict[int, dict[str, Any]]
    raw: dict[str, Any]


def read_tasks(info: LerobotInfo) -> dict[int, str]:
    """``task_index`` -> task string."""
    return _read_legacy_tasks(info) if info.is_legacy else _read_tasks(info)


def read_episodes(info: LerobotInfo) -> list[LerobotEpisodeMeta]:
    """Every episode, sorted by ``episode_index``, checked against ``info.json``'s totals."""
    return _read_legacy_episodes(info) if info.is_legacy else _read_episodes(info)


def read_parquet(path: Path, what: str) -> Any:
    """A whole parquet file as a pyarrow table; LerobotFormatError naming it when missing or unreadable."""
    pa, pq = require_pyarrow()
    if not path.is_file():
        raise LerobotFormatError(f"{path}: {what} file does not exist")
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise LerobotFormatError(f"{path}: not a readable parquet file ({what}): {exc}") from None


def _read_tasks(info: LerobotInfo) -> dict[int, str]:
    path = info.root / TASKS_PATH
    if not path.is_file() and info.total_tasks == 0:
        return {}
    table = read_parquet(path, "task table")
    # Written by pandas, the task strings are its index: a column named in the pandas metadata ("task" in
    # recent LeRobot, "__index_level_0__" when the index had no name).
    names = [c for c in _pandas_index_columns(table.schema) if c in table.column_names]
    names += [c for c in ("task", "__index_level_0__") if c in table.column_names]
    if "task_index" not in table.column_names or not names:
        raise LerobotFormatError(f"{path}: expected columns task_index and task (or a pandas index of task strings), got {table.column_names}")
    indices, strings = table.column("task_index").to_pylist(), table.column(names[0]).to_pylist()
    return _task_dict(path, zip(indices, strings))


def _read_legacy_tasks(info: LerobotInfo) -> dict[int, str]:
    path = info.root / LEGACY_TASKS_PATH
    if not path.is_file() and info.total_tasks == 0:
        return {}
    rows = _jsonl(path, "task list")
    try:
        pairs = [(row["task_index"], row["task"]) for row in rows]
    except (KeyError, TypeError):
        raise LerobotFormatError(f"{path}: every line needs task_index and task, e.g. {{\"task_index\": 0, \"task\": \"...\"}}") from None
    return _task_dict(path, pairs)


def _task_dict(path: Path, pairs: Iterable[tuple[Any, Any]]) -> dict[int, str]:
    tasks: dict[int, str] = {}
    for index, task in pairs:
        if isinstance(index, bool) or not isinstance(index, int) or not isinstance(task, str) or index in tasks:
            raise LerobotFormatError(f"{path}: task_index {index!r} with task {task!r}: expected unique integers and strings")
        tasks[index] = task
    return tasks


def _read_episodes(info: LerobotInfo) -> list[LerobotEpisodeMeta]:
    folder = info.root / EPISODES_PATH.split("/chunk-")[0]
    files = sorted(folder.glob("chunk-*/file-*.parquet"))
    if not files:
        raise LerobotFormatError(f"{folder}: no episode metadata (meta/episodes/chunk-XXX/file-XXX.parquet)")
    required = ["episode_index", "length", "data/chunk_index", "data/file_index", "dataset_from_index", "dataset_to_index"]
    for key in info.video_keys:
        required += [f"videos/{key}/{name}" for name in ("chunk_index", "file_index", "from_timestamp", "to_timestamp")]
    episodes: list[LerobotEpisodeMeta] = []
    for path in files:
        table = read_parquet(path, "episode metadata")
        missing = [c for c in required if c not in table.column_names]
        if missing:
            raise LerobotFormatError(f"{path}: missing column(s) {missing}")
        rows = table.select(required + (["tasks"] if "tasks" in table.column_names else [])).to_pylist()
        for row in rows:
            episodes.append(_episode_meta(info, path, row))
    return _checked_episodes(info, files[0].parent.parent, episodes)


def _episode_meta(info: LerobotInfo, path: Path, row: dict[str, Any]) -> LerobotEpisodeMeta:
    index = _int(path, row, "episode_index")
    where = f"{path}: episode {index}"
    length, first, last = (_int(where, row, k) for k in ("length", "dataset_from_index", "dataset_to_index"))
    if last - first != length:
        raise LerobotFormatError(f"{where}: dataset_from_index {first} to dataset_to_index {last} is {last - first} frames, but length says {length}")
    data_file = info.root / info.data_path.format(chunk_index=_int(where, row, "data/chunk_index"), file_index=_int(where, row, "data/file_index"))
    videos, ends = {}, {}
    for key in info.video_keys:
        chunk, file = (_int(where, row, f"videos/{key}/{k}") for k in ("chunk_index", "file_index"))
        start, end = (_float(where, row, f"videos/{key}/{k}") for k in ("from_timestamp", "to_timestamp"))
        assert info.video_path is not None
        videos[key] = (info.root / info.video_path.format(video_key=key, chunk_index=chunk, file_index=file), start)
        ends[key] = end
    return LerobotEpisodeMeta(index=index, length=length, tasks=_tasks(where, row.get("tasks")), data_file=data_file,
                              first_row=first, videos=videos, video_ends=ends)


def _read_legacy_episodes(info: LerobotInfo) -> list[LerobotEpisodeMeta]:
    path = info.root / LEGACY_EPISODES_PATH
    episodes = []
    for row in _jsonl(path, "episode list"):
        if not isinstance(row, dict):
            raise LerobotFormatError(f"{path}: every line must be an object with episode_index, tasks and length")
        index = _int(path, row, "episode_index")
        where = f"{path}: episode {index}"
        chunk = index // info.chunks_size
        videos = {}
        for key in info.video_keys:
            assert info.video_path is not None
            videos[key] = (info.root / info.video_path.format(episode_chunk=chunk, video_key=key, episode_index=index), 0.0)
        data_file = info.root / info.data_path.format(episode_chunk=chunk, episode_index=index)
        episodes.append(LerobotEpisodeMeta(index=index, length=_int(where, row, "length"), tasks=_tasks(where, row.get("tasks")),
                                           data_file=data_file, first_row=None, videos=videos))
    return _checked_episodes(info, path, episodes)


def _checked_episodes(info: LerobotInfo, where: Path, episodes: list[LerobotEpisodeMeta]) -> list[LerobotEpisodeMeta]:
    episodes.sort(key=lambda e: e.index)
    indices = [e.index for e in episodes]
    if len(set(indices)) != len(indices):
        raise LerobotFormatError(f"{where}: episode_index values repeat: {sorted(i for i in set(indices) if indices.count(i) > 1)}")
    for episode in episodes:
        if episode.length < 1:
            raise LerobotFormatError(f"{where}: episode {episode.index} has length {episode.length}")
    if len(episodes) != info.total_episodes:
        raise LerobotFormatError(f"{info.path}: total_episodes is {info.total_episodes}, but {where} lists {len(episodes)} episode(s)")
    frames = sum(e.length for e in episodes)
    if frames != info.total_frames:
        raise LerobotFormatError(f"{info.path}: total_frames is {info.total_frames}, but the episodes' lengths add up to {frames}")
    return episodes


def read_rac_meta(info: LerobotInfo, listed: list[LerobotEpisodeMeta]) -> RacMeta | None:
    """``meta/rac.json`` when the dataset has one (rac exported it), checked against the episode list."""
    path = info.root / RAC_META_PATH
    if not path.is_file():
        return None
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise LerobotFormatError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(raw, dict) or raw.get("format") != RAC_META_FORMAT:
        raise LerobotFormatError(f"{path}: 'format' must be {RAC_META_FORMAT!r}, got {raw.get('format') if isinstance(raw, dict) else raw!r}")
    if raw.get("version") != RAC_META_VERSION:
        raise LerobotFormatError(f"{path}: version {raw.get('version')!r}; this rac-core reads version {RAC_META_VERSION}")
    try:
        robot, views, objects = str(raw["robot"]), tuple(str(v) for v in raw["views"]), int(raw["num_objects"])
        episodes = {int(e["episode_index"]): e for e in raw["episodes"]}
        for e in episodes.values():
            V = len(views)
            for key, shape in (("intrinsics", (V, 3, 3)), ("extrinsics", (V, 4, 4))):
                e[key] = np.asarray(e[key], np.float64)
                if e[key].shape != shape:
                    raise LerobotFormatError(f"{path}: episode {e['episode_index']}: {key} has shape {list(e[key].shape)}, expected {list(shape)}")
            e["seed"], e["variant"] = int(e["seed"]), str(e["variant"])
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, LerobotFormatError):
            raise
        raise LerobotFormatError(f"{path}: damaged rac metadata: {type(exc).__name__}: {exc}") from None
    missing = [e.index for e in listed if e.index not in episodes]
    if missing:
        raise LerobotFormatError(f"{path}: no entry for episode(s) {missing[:10]}")
    return RacMeta(robot=robot, views=views, num_objects=objects, episodes=episodes, raw=raw)


def _pandas_index_columns(schema: Any) -> list[str]:
    metadata = schema.metadata or {}
    try:
        pandas = json.loads(metadata.get(b"pandas", b"{}"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return []
    return [c for c in pandas.get("index_columns", []) if isinstance(c, str)]


def _jsonl(path: Path, what: str) -> list[Any]:
    if not path.is_file():
        raise LerobotFormatError(f"{path}: {what} file does not exist")
    rows = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise LerobotFormatError(f"{path}: line {number} is not valid JSON ({exc.msg})") from None
    return rows


def _int(where: Any, row: dict[str, Any], key: str) -> int:
    value = row.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise LerobotFormatError(f"{where}: {key} must be a non-negative integer, got {value!r}")
    return value


def _float(where: Any, row: dict[str, Any], key: str) -> float:
    value = row.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
        raise LerobotFormatError(f"{where}: {key} must be a non-negative number of seconds, got {value!r}")
    return float(value)


def _tasks(where: Any, value: Any) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)) or not all(isinstance(t, str) for t in value):
        raise LerobotFormatError(f"{where}: tasks must be a list of strings, got {value!r}")
    return tuple(value)
