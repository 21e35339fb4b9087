"""Converting RoboNet files into rac episode shards, one robot per shard, under a collection lock."""

from __future__ import annotations

import math
import re
import time
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rac_core.camera import Camera
from rac_core.data.collect import LOCK_NAME, prepare_out_dir
from rac_core.data.robonet.format import ROBONET_SUFFIX, RobonetTrajectory
from rac_core.data.robonet.mapping import _episode
from rac_core.data.robonet.masks import MaskProvider, MasksMode, NpzMasks, _calibration_source, _mask_source, fit_masks
from rac_core.data.robonet.reader import _checked_size, read_robonet_trajectory
from rac_core.data.schema import Episode
from rac_core.data.shards import SHARD_SUFFIX, ShardWriter
from rac_core.locks import folder_lock
from rac_core.progress import count_bar

_SHARD_PREFIX = "robonet-"


@dataclass(frozen=True)
class RobonetConversion:
    """What one :func:`convert_robonet` call did.

    Attributes:
        out_dir: the shard folder.
        shards: shards written, sorted.
        episodes: episodes written.
        frames: frames written.
        robots: episodes per robot.
        skipped: (file, problem) for each file left out (only with ``skip_bad``).
        masks: ``"none"``, ``"npz"`` or ``"provider"``.
        calibration: ``"none"`` or the camera file used.
        seconds: wall time.
    """

    out_dir: Path
    shards: tuple[Path, ...]
    episodes: int
    frames: int
    robots: dict[str, int]
    skipped: tuple[tuple[Path, str], ...]
    masks: MasksMode
    calibration: str
    seconds: float


def find_robonet_files(sources: str | Path | Iterable[str | Path]) -> list[Path]:
    """RoboNet files to convert: every ``*.hdf5`` below a folder (recursively, sorted), or the files given.

    Raises:
        FileNotFoundError: naming a path that does not exist.
        ValueError: no file found, or two files with the same name (their episodes would share a seed).
    """
    items = [sources] if isinstance(sources, (str, Path)) else list(sources)
    files: list[Path] = []
    for item in map(Path, items):
        if item.is_dir():
            files.extend(sorted(p for p in item.rglob(f"*{ROBONET_SUFFIX}") if p.is_file()))
        elif item.is_file():
            files.append(item)
        else:
            raise FileNotFoundError(2, "No such RoboNet file or folder", str(item))
    if not files:
        raise ValueError(f"no RoboNet *{ROBONET_SUFFIX} files in {', '.join(map(str, items)) or 'the empty list'}")
    seen: dict[str, Path] = {}
    for path in files:
        if path.name in seen and seen[path.name] != path:
            raise ValueError(f"two RoboNet files are named {path.name}: {seen[path.name]} and {path}; convert them separately")
        seen[path.name] = path
    return list(dict.fromkeys(files))


@dataclass
class _Pending:
    """Episodes waiting for one shard, with what the shard records about each."""

    episodes: list[Episode] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    gripper_actions: list[str] = field(default_factory=list)
    low: list[list[float]] = field(default_factory=list)
    high: list[list[float]] = field(default_factory=list)
    viewpoints: list[str] = field(default_factory=list)


def convert_robonet(
    sources: str | Path | Iterable[str | Path],
    out_dir: str | Path,
    *,
    camera: int = 0,
    image_size: tuple[int, int] = (64, 48),
    robot_masks: str | Path | MaskProvider = "none",
    calibration: str | Path | None = "none",
    episodes_per_shard: int = 50,
    skip_bad: bool = False,
    progress: bool = True,
) -> RobonetConversion:
    """Convert RoboNet files into rac shards under ``out_dir`` that :class:`~rac_core.data.SequenceDataset` reads.

    Each file becomes one episode of one view (``cam{camera}``). Shards hold one robot each, up to
    ``episodes_per_shard`` episodes, and are named ``robonet-<robot>-00000.h5``, ...; besides the shard
    attributes of :class:`~rac_core.data.ShardWriter` they record ``source="robonet"``, ``robonet_camera``,
    ``masks`` and ``masks_source``, ``calibration``, and per episode ``robonet_files``,
    ``robonet_gripper_action`` ("recorded" / "imputed"), ``robonet_low_bound``, ``robonet_high_bound``
    [E, 5] and ``robonet_camera_configuration``. A shard's episodes are held in memory until it is written
    (about 19 MB for 50 episodes of 31 frames at 64 x 48).

    Args:
        sources: a folder (every ``*.hdf5`` below it), one file, or a list of them.
        out_dir: the shard folder; it must not hold ``robonet-*.h5`` shards yet.
        camera: the camera index to convert.
        image_size: (W, H) of the converted images.
        robot_masks: ``"none"`` (all False, recorded as ``masks="none"``: robot-aware training needs real
            masks), a folder of ``<file stem>.npz`` archives (see :class:`NpzMasks`), or a callable
            ``provider(trajectory) -> bool [T, H, W]``.
        calibration: ``"none"`` (zero intrinsics and extrinsics, recorded as ``calibration="none"``) or a rac
            camera JSON file (``rac calibrate``) used for every file: convert one viewpoint per call.
        episodes_per_shard: episodes per shard.
        skip_bad: warn about and leave out files that cannot be read or mapped, instead of stopping.
        progress: show a progress bar on stderr.

    Raises:
        RobonetFormatError: a file cannot be read or mapped (without ``skip_bad``). Shards this call already
            wrote are deleted, so a failed conversion leaves ``out_dir`` as it found it.
        FileNotFoundError, ValueError: bad arguments, or ``out_dir`` already holds RoboNet shards.
        FolderLockedError: a collection or another conversion is writing into ``out_dir``.
    """
    start_time = time.monotonic()
    size = _checked_size(image_size)
    assert size is not None
    if episodes_per_shard < 1:
        raise ValueError(f"episodes_per_shard must be >= 1, got {episodes_per_shard}")
    files = find_robonet_files(sources)
    mode, provider, masks_source = _mask_source(robot_masks)
    camera_model, calibration_source = _calibration_source(calibration)
    out_dir = Path(out_dir)
    prepare_out_dir(out_dir)
    shared = {
        "source": "robonet", "robonet_camera": int(camera), "masks": mode, "masks_source": masks_source,
        "calibration": calibration_source,
    }
    with folder_lock(out_dir, "RoboNet import", name=LOCK_NAME):
        existing = sorted(out_dir.glob(f"{_SHARD_PREFIX}*{SHARD_SUFFIX}"))
        if existing:
            raise ValueError(
                f"{out_dir} already holds {len(existing)} RoboNet shard(s) (e.g. {existing[0].name}); use another folder or delete them"
            )
        written: list[Path] = []
        try:
            counts, skipped, frames = _convert(
                files, out_dir, camera, size, provider, camera_model, shared, episodes_per_shard, skip_bad, progress, written
            )
        except BaseException:
            for path in written:
                path.unlink(missing_ok=True)
            raise
    return RobonetConversion(
        out_dir=out_dir, shards=tuple(sorted(written)), episodes=sum(counts.values()), frames=frames, robots=counts,
        skipped=tuple(skipped), masks=mode, calibration=calibration_source, seconds=time.monotonic() - start_time,
    )


def _convert(
    files: list[Path], out_dir: Path, camera: int, size: tuple[int, int], provider: MaskProvider | None, camera_model: Camera | None,
    shared: dict[str, Any], per_shard: int, skip_bad: bool, show: bool, written: list[Path],
) -> tuple[dict[str, int], list[tuple[Path, str]], int]:
    """Read, map and write every file; appends each finished shard to ``written`` as it appears."""
    pending: dict[tuple[str, int], _Pending] = {}
    numbers: dict[str, int] = {}
    counts: dict[str, int] = {}
    skipped: list[tuple[Path, str]] = []
    degrees_warned: set[str] = set()
    frames = 0

    def flush(key: tuple[str, int]) -> None:
        robot = key[0]
        index = numbers.get(robot, 0)
        numbers[robot] = index + 1
        path = out_dir / f"{_SHARD_PREFIX}{_safe_name(robot)}-{index:05d}{SHARD_SUFFIX}"
        _write_shard(path, pending.pop(key), shared)
        written.append(path)

    bar = count_bar("importing RoboNet", "files", show)
    with bar:
        task = bar.add_task("import", total=len(files))
        for path in files:
            try:
                trajectory = read_robonet_trajectory(path, camera, size)
                masks = provider(trajectory) if provider is not None else None
                if masks is not None and not isinstance(provider, NpzMasks):
                    masks = fit_masks(masks, trajectory, f"{path}: robot masks from {shared['masks_source']}")
                episode, gripper_action = _episode(trajectory, masks, camera_model)
            except (OSError, ValueError) as exc:
                if not skip_bad:
                    raise
                warnings.warn(f"skipping RoboNet file: {exc}", stacklevel=3)
                skipped.append((path, str(exc)))
                bar.advance(task)
                continue
            _warn_degrees(trajectory, degrees_warned)
            key = (episode.robot, int(episode.joints.shape[1]))
            batch = pending.setdefault(key, _Pending())
            batch.episodes.append(episode)
            batch.files.append(path.name)
            batch.gripper_actions.append(gripper_action)
            batch.low.append(trajectory.low_bound.tolist())
            batch.high.append(trajectory.high_bound.tolist())
            viewpoint = trajectory.metadata.get("camera_configuration", "")
            batch.viewpoints.append(viewpoint if isinstance(viewpoint, str) else str(viewpoint))
            counts[episode.robot] = counts.get(episode.robot, 0) + 1
            frames += episode.length
            if len(batch.episodes) >= per_shard:
                flush(key)
            bar.advance(task)
        for key in sorted(pending):
            flush(key)
    if not written:
        raise ValueError(f"no RoboNet file could be converted ({len(skipped)} skipped)")
    return counts, skipped, frames


def _write_shard(path: Path, batch: _Pending, shared: dict[str, Any]) -> None:
    attrs = dict(
        shared,
        robonet_files=batch.files,
        robonet_gripper_action=batch.gripper_actions,
        robonet_low_bound=np.asarray(batch.low, np.float64),
        robonet_high_bound=np.asarray(batch.high, np.float64),
        robonet_camera_configuration=batch.viewpoints,
    )
    with ShardWriter(path, attrs=attrs) as writer:
        for episode in batch.episodes:
            writer.add(episode)


def _safe_name(robot: str) -> str:
    """``robot`` as a file-name part: letters, digits, ``_`` and ``-`` only."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", robot) or "robot"


def _warn_degrees(trajectory: RobonetTrajectory, warned: set[str]) -> None:
    """Warn once per robot whose yaw bounds span more than a turn: its yaw is then likely in degrees."""
    span = float(trajectory.high_bound[3] - trajectory.low_bound[3]) if trajectory.low_bound.shape[0] > 3 else 0.0
    if span > 2 * math.pi + 1e-6 and trajectory.robot not in warned:
        warned.add(trajectory.robot)
        warnings.warn(
            f"{trajectory.robot}: the yaw bounds span {span:.4g} (more than 2 pi), so its yaw and dyaw are probably in "
            f"degrees; they are copied unconverted (first seen in {trajectory.path.name})",
            stacklevel=4,
        )
