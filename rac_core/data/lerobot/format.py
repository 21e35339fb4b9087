"""The LeRobot dataset layout: path templates, ``meta/info.json`` as a checked model, and the format error.

LeRobot v3.0 (what this package writes and reads), E episodes packed into few files::

    meta/info.json                                   codebase_version "v3.0", fps, features, path templates, totals
    meta/stats.json                                  per-feature min / max / mean / std / count / quantiles
    meta/tasks.parquet                               task (the pandas index) -> task_index
    meta/episodes/chunk-XXX/file-XXX.parquet         one row per episode: length, tasks, data and video file
                                                     indices, dataset_from_index / dataset_to_index (frame rows),
                                                     videos/<key>/from_timestamp / to_timestamp (seconds in the mp4)
    data/chunk-XXX/file-XXX.parquet                  one row per frame: every non-video feature, plus timestamp,
                                                     frame_index, episode_index, index, task_index
    videos/<video key>/chunk-XXX/file-XXX.mp4        the frames of several episodes of one camera, back to back

LeRobot v2.1 (and v2.0, the same layout; read only), one file per episode, ``episode_chunk = episode_index //
chunks_size``::

    meta/info.json, meta/episodes.jsonl ({"episode_index", "tasks", "length"} per line),
    meta/tasks.jsonl ({"task_index", "task"} per line)
    data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet
    videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4

A feature is ``{"dtype", "shape", "names"}`` (video features add ``"info"``: codec, pixel format, fps, ...).
Shape ``[1]`` features are plain columns, 1-D features fixed-size lists, ``"image"`` features structs of
``{bytes, path}`` (PNG bytes), ``"video"`` features live in the mp4 files only.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "CODEBASE_VERSION",
    "INDEX_FEATURES",
    "LEGACY_VERSIONS",
    "Feature",
    "LerobotFormatError",
    "LerobotInfo",
    "load_info",
    "parse_info",
]

CODEBASE_VERSION = "v3.0"
"""The LeRobot dataset version written (and read)."""

LEGACY_VERSIONS = ("v2.0", "v2.1")
"""Older versions read: one parquet and one mp4 per episode (v2.0 differs from v2.1 only in its stats files)."""

INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
LEGACY_EPISODES_PATH = "meta/episodes.jsonl"
LEGACY_TASKS_PATH = "meta/tasks.jsonl"
LEGACY_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
LEGACY_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
RAC_META_PATH = "meta/rac.json"
"""rac's own file beside LeRobot's metadata: robot, views, calibration and per-episode seed and variant."""
RAC_META_FORMAT = "rac-lerobot"
RAC_META_VERSION = 1

# LeRobot's defaults: 1000 files per chunk folder, a new data file past 100 MB, a new video file past 200 MB.
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200

INDEX_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
"""The bookkeeping columns every frame table has (LeRobot adds them to every dataset's features)."""

VISUAL_DTYPES = ("video", "image")
NUMERIC_DTYPES = ("float16", "float32", "float64", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64", "bool")
_DTYPES = (*VISUAL_DTYPES, *NUMERIC_DTYPES, "string")
_REQUIRED = ("codebase_version", "fps", "features", "data_path")


class LerobotFormatError(ValueError):
    """A LeRobot dataset that rac cannot read or map: the message names the file, the field and the value."""


@dataclass(frozen=True)
class Feature:
    """One entry of ``info.json["features"]``.

    Attributes:
        key: the column (or video folder) name, e.g. ``"observation.state"``.
        dtype: ``"video"``, ``"image"``, ``"string"`` or a numpy dtype name.
        shape: per-frame shape, e.g. ``(5,)`` or ``(H, W, 3)`` for images and videos.
        names: the names of the columns of a 1-D feature (a list, or a dict of one list as older datasets
            write them), of the axes of an image (``["height", "width", "channels"]``), or None.
        info: a video feature's encoding (``video.codec``, ``video.pix_fmt``, ``video.fps``, ...), or None.
    """

    key: str
    dtype: str
    shape: tuple[int, ...]
    names: Any = None
    info: dict[str, Any] | None = None

    @property
    def is_visual(self) -> bool:
        return self.dtype in VISUAL_DTYPES

    @property
    def column_names(self) -> list[str] | None:
        """Names of a 1-D feature's columns, or None when the dataset gives none."""
        names = self.names
        if isinstance(names, dict) and len(names) == 1:
            names = next(iter(names.values()))
        if isinstance(names, list) and all(isinstance(n, str) for n in names) and len(names) == (self.shape[0] if self.shape else 0):
            return list(names)
        return None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"dtype": self.dtype, "shape": list(self.shape), "names": self.names}
        if self.info is not None:
            out["info"] = self.info
        return out


@dataclass(frozen=True)
class LerobotInfo:
    """``meta/info.json``, checked.

    Attributes:
        root: the dataset folder.
        codebase_version: ``"v3.0"``, or ``"v2.1"`` / ``"v2.0"`` (the per-episode layout).
        fps: frames per second of every episode and video.
        features: every feature, by key, in the file's order.
        robot_type: the robot, or None when the dataset does not say.
        total_episodes, total_frames, total_tasks: the totals the file claims.
        chunks_size: files (v3.0) or episodes (v2.x) per ``chunk-XXX`` folder.
        data_path, video_path: the path templates (video_path None when there is no video feature).
        raw: the whole parsed file (other keys such as ``splits`` are kept here).
    """

    root: Path
    codebase_version: str
    fps: int
    features: dict[str, Feature]
    robot_type: str | None
    total_episodes: int
    total_frames: int
    total_tasks: int
    chunks_size: int
    data_path: str
    video_path: str | None
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def path(self) -> Path:
        return self.root / INFO_PATH

    @property
    def is_legacy(self) -> bool:
        """True for the v2.x one-file-per-episode layout."""
        return self.codebase_version in LEGACY_VERSIONS

    @property
    def video_keys(self) -> list[str]:
        return [key for key, f in self.features.items() if f.dtype == "video"]

    @property
    def image_keys(self) -> list[str]:
        return [key for key, f in self.features.items() if f.dtype == "image"]

    def feature(self, key: str, what: str) -> Feature:
        """The feature ``key``; LerobotFormatError naming the file and what needed it when absent."""
        if key not in self.features:
            raise LerobotFormatError(
                f"{self.path}: no feature {key!r} (needed for {what}); the dataset has {sorted(self.features)}"
            )
        return self.features[key]


def load_info(root: str | Path) -> LerobotInfo:
    """Read and check ``ROOT/meta/info.json``.

    Raises:
        FileNotFoundError: ``root`` or its ``meta/info.json`` does not exist.
        LerobotFormatError: not JSON, a missing or ill-typed key, an unknown ``codebase_version``, or a feature
            with an unknown dtype or a bad shape; the message names the file, the key and the value.
    """
    root = Path(root)
    path = root / INFO_PATH
    if not root.is_dir():
        raise FileNotFoundError(2, "No such LeRobot dataset folder", str(root))
    if not path.is_file():
        raise FileNotFoundError(2, "No LeRobot meta/info.json (is this a LeRobot dataset folder?)", str(path))
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise LerobotFormatError(f"{path}: not UTF-8 text: {exc}") from None
    return parse_info(root, text)


def parse_info(root: Path, text: str) -> LerobotInfo:
    """:func:`load_info` on the text of ``ROOT/meta/info.json``."""
    path = root / INFO_PATH
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LerobotFormatError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})") from None
    if not isinstance(raw, dict):
        raise LerobotFormatError(f"{path}: expected a JSON object, got {type(raw).__name__}")
    missing = [key for key in _REQUIRED if key not in raw]
    if missing:
        raise LerobotFormatError(f"{path}: missing key(s) {missing}")
    version = raw["codebase_version"]
    if version not in (CODEBASE_VERSION, *LEGACY_VERSIONS):
        raise LerobotFormatError(
            f"{path}: codebase_version is {version!r}; rac reads LeRobot datasets {[CODEBASE_VERSION, *LEGACY_VERSIONS]}"
        )
    fps = raw["fps"]
    # LeRobot stores fps as an integer; a float that is one (30.0) is accepted.
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0 or fps != int(fps):
        raise LerobotFormatError(f"{path}: 'fps' must be a positive integer, got {fps!r}")
    features = raw["features"]
    if not isinstance(features, dict) or not features:
        raise LerobotFormatError(f"{path}: 'features' must be a non-empty object, got {_short(features)}")
    parsed = {key: _feature(path, key, value) for key, value in features.items()}
    robot = raw.get("robot_type")
    if robot is not None and not isinstance(robot, str):
        raise LerobotFormatError(f"{path}: 'robot_type' must be a string or null, got {_short(robot)}")
    data_path = _template(path, raw, "data_path", required=True)
    video_path = _template(path, raw, "video_path", required=any(f.dtype == "video" for f in parsed.values()))
    return LerobotInfo(
        root=root,
        codebase_version=version,
        fps=int(fps),
        features=parsed,
        robot_type=robot or None,
        total_episodes=_count(path, raw, "total_episodes"),
        total_frames=_count(path, raw, "total_frames"),
        total_tasks=_count(path, raw, "total_tasks", default=0),
        chunks_size=_count(path, raw, "chunks_size", default=CHUNKS_SIZE, minimum=1),
        data_path=data_path,
        video_path=video_path,
        raw=raw,
    )


def _feature(path: Path, key: str, value: Any) -> Feature:
    where = f"{path}: features[{key!r}]"
    if not isinstance(value, dict):
        raise LerobotFormatError(f"{where} must be an object with dtype, shape and names, got {_short(value)}")
    dtype = value.get("dtype")
    if dtype not in _DTYPES:
        raise LerobotFormatError(f"{where}: dtype {dtype!r} is not a LeRobot dtype ({', '.join(_DTYPES)})")
    shape = value.get("shape")
    if (
        not isinstance(shape, list) or not shape
        or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)
    ):
        raise LerobotFormatError(f"{where}: shape must be a non-empty list of non-negative integers, got {_short(shape)}")
    if dtype in VISUAL_DTYPES and (len(shape) != 3 or min(shape) < 1):
        raise LerobotFormatError(f"{where}: a {dtype} feature has shape [height, width, channels], got {shape}")
    info = value.get("info")
    if info is not None and not isinstance(info, dict):
        raise LerobotFormatError(f"{where}: 'info' must be an object, got {_short(info)}")
    return Feature(key=key, dtype=dtype, shape=tuple(shape), names=value.get("names"), info=info)


def _template(path: Path, raw: dict[str, Any], key: str, required: bool) -> str | None:
    value = raw.get(key)
    if value is None and not required:
        return None
    if not isinstance(value, str) or not value:
        raise LerobotFormatError(f"{path}: {key!r} must be a path template string, got {_short(value)}")
    # Only the placeholders LeRobot defines, so a template can never reach outside the dataset folder.
    allowed = {"chunk_index", "file_index", "episode_chunk", "episode_index", "video_key"}
    used = {m.split(":")[0].split("!")[0] for m in re.findall(r"\{([^{}]*)\}", value)}
    if used - allowed or ".." in Path(value).parts or Path(value).is_absolute():
        raise LerobotFormatError(f"{path}: {key!r} {value!r} is not a LeRobot path template (placeholders {sorted(allowed)})")
    return value


def _count(path: Path, raw: dict[str, Any], key: str, default: int | None = None, minimum: int = 0) -> int:
    value = raw.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise LerobotFormatError(f"{path}: {key!r} must be an integer >= {minimum}, got {_short(value)}")
    return value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."
