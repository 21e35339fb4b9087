"""rac shards -> a LeRobot v3.0 dataset (:func:`export_lerobot`), and a LeRobot dataset -> rac shards
(:func:`import_lerobot`), which is how rac trains on LeRobot data: ``rac train`` reads shards."""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rac_core.camera import resized_intrinsics
from rac_core.data.collect import LOCK_NAME, prepare_out_dir
from rac_core.data.lerobot.episode import episode_seed, rac_episode
from rac_core.data.lerobot.format import (
    CHUNKS_SIZE,
    DATA_FILES_SIZE_IN_MB,
    VIDEO_FILES_SIZE_IN_MB,
    LerobotFormatError,
)
from rac_core.data.lerobot.mapping import LerobotMapping
from rac_core.data.lerobot.masks import (
    MaskProvider,
    MasksMode,
    calibration_source,
    fit_masks,
    mask_source,
)
from rac_core.data.lerobot.reader import LerobotReader
from rac_core.data.lerobot.writer import LerobotWriter
from rac_core.data.schema import Episode
from rac_core.data.shards import (
    SHARD_SUFFIX,
    ShardWriter,
    find_shards,
    open_shard,
    read_shard_info,
)
from rac_core.locks import folder_lock
from rac_core.progress import count_bar

__all__ = ["LerobotExport", "LerobotImport", "export_lerobot", "import_lerobot"]

_SHARD_PREFIX = "lerobot-"


@dataclass(frozen=True)
class LerobotExport:
    """What one :func:`export_lerobot` call wrote.

    Attributes:
        root: the LeRobot dataset folder.
        episodes, frames: written.
        robot: ``robot_type``.
        views: the exported views (``observation.images.<view>``).
        fps: frames per second.
        shards: the rac shards read.
        seconds: wall time.
    """

    root: Path
    episodes: int
    frames: int
    robot: str
    views: tuple[str, ...]
    fps: int
    shards: tuple[Path, ...]
    seconds: float


def export_lerobot(
    sources: str | Path | Iterable[str | Path],
    out: str | Path,
    *,
    fps: int = 10,
    data_files_size_in_mb: float = DATA_FILES_SIZE_IN_MB,
    video_files_size_in_mb: float = VIDEO_FILES_SIZE_IN_MB,
    chunks_size: int = CHUNKS_SIZE,
    progress: bool = True,
) -> LerobotExport:
    """Write the episodes of rac shards as one LeRobot v3.0 dataset folder ``out`` (see docs/data.md).

    Args:
        sources: a shard folder (every ``*.h5`` below it), one shard, or a list of them. All shards must share
            the robot, views, image size (even W and H), J, N and whether depth is recorded.
        out: the dataset folder to create (must not exist, or be empty); it appears only when complete.
        fps: the frame rate the episodes were recorded at (rac's shards do not store it).
        data_files_size_in_mb, video_files_size_in_mb, chunks_size: LeRobot's file packing limits.
        progress: show a progress bar on stderr.

    Raises:
        FileNotFoundError: a source does not exist.
        ShardError, SchemaVersionError: an unreadable shard (export stops; nothing is written).
        ValueError: no shards, shards that differ in robot / views / size / J / N / depth, an odd image size,
            or ``out`` already holds something.
        MissingExtraError: pyarrow is not installed.
    """
    start = time.monotonic()
    paths = find_shards(sources)
    if not paths:
        raise ValueError(f"no rac shards (*{SHARD_SUFFIX}) in {sources}")
    infos = [read_shard_info(path) for path in paths]
    first = infos[0]
    for info in infos[1:]:
        for what, want, got in (("robot", first.robot, info.robot), ("views", first.views, info.views),
                                ("image size", first.image_size, info.image_size), ("joints J", first.num_joints, info.num_joints),
                                ("objects N", first.num_objects, info.num_objects), ("depth", first.has_depth, info.has_depth)):
            if want != got:
                raise ValueError(f"{info.path}: {what} {got!r}, but {first.path.name} has {want!r}; a LeRobot dataset holds one robot and camera setup")
    total = sum(info.episodes for info in infos)
    writer = LerobotWriter(
        out, fps=fps, robot=first.robot, views=first.views, image_size=first.image_size, num_joints=first.num_joints,
        num_objects=first.num_objects, has_depth=first.has_depth, data_files_size_in_mb=data_files_size_in_mb,
        video_files_size_in_mb=video_files_size_in_mb, chunks_size=chunks_size,
    )
    with writer, count_bar("exporting to LeRobot", "episodes", progress) as bar:
        task = bar.add_task("export", total=total)
        for info in infos:
            with open_shard(info.path) as shard:
                for index in range(len(shard)):
                    writer.add(shard.read_episode(index), source={"shard": info.path.name, "shard_episode": index})
                    bar.advance(task)
    return LerobotExport(
        root=Path(out), episodes=writer.episodes, frames=writer.frames, robot=first.robot, views=first.views, fps=fps,
        shards=tuple(paths), seconds=time.monotonic() - start,
    )


@dataclass(frozen=True)
class LerobotImport:
    """What one :func:`import_lerobot` call wrote.

    Attributes:
        out_dir: the shard folder.
        shards: shards written, sorted.
        episodes, frames: written.
        robot: the robot name the shards record.
        codebase_version: the LeRobot version read.
        views: rac view names, from the camera features.
        masks: ``"dataset"``, ``"none"``, ``"npz"`` or ``"provider"``.
        calibration: ``"dataset"``, ``"none"`` or the camera files used.
        mapping: which features became which rac fields (as recorded in the shards).
        seconds: wall time.
    """

    out_dir: Path
    shards: tuple[Path, ...]
    episodes: int
    frames: int
    robot: str
    codebase_version: str
    views: tuple[str, ...]
    masks: MasksMode
    calibration: str
    mapping: dict[str, str]
    seconds: float


def import_lerobot(
    source: str | Path,
    out_dir: str | Path,
    *,
    mapping: LerobotMapping | None = None,
    image_size: tuple[int, int] | None = None,
    robot: str | None = None,
    masks: str | Path | MaskProvider = "auto",
    calibration: str | Path | Mapping[str, str | Path] = "auto",
    episodes_per_shard: int = 50,
    progress: bool = True,
) -> LerobotImport:
    """Convert a LeRobot dataset folder (v3.0, v2.1 or v2.0) into rac shards under ``out_dir``.

    Each LeRobot episode becomes one rac episode; shards are named ``lerobot-00000.h5``, ... and record, besides
    :class:`~rac_core.data.ShardWriter`'s attributes, ``source="lerobot"``, ``lerobot_dataset``,
    ``lerobot_codebase_version``, ``lerobot_fps``, ``lerobot_mapping`` (JSON), ``masks``, ``masks_source``,
    ``calibration`` and per episode ``lerobot_episode_index``. A dataset rac exported (with ``meta/rac.json``)
    comes back with its robot, seeds, variants, masks and calibration.

    Args:
        source: the LeRobot dataset folder.
        out_dir: the shard folder; it must not hold ``lerobot-*.h5`` shards yet.
        mapping: which features are rac's fields (default: rac's export layout, see :class:`LerobotMapping`).
        image_size: (W, H) to resize every view to (``cv2.INTER_AREA``; masks nearest-neighbour); None keeps
            the stored size.
        robot: the robot name; default rac's metadata, else ``info.json`` ``robot_type`` (one is required).
        masks: ``"auto"`` (the dataset's rac masks when every view has them, else all False), ``"dataset"``
            (require them), ``"none"`` (all False, recorded as ``masks="none"``: robot-aware training needs
            real masks), a folder of ``episode_XXXXXX.npz`` (see :class:`NpzMasks`) or a callable
            ``provider(episode, views) -> bool [L, V, H, W]``.
        calibration: ``"auto"`` (rac's metadata, else zeros), ``"none"`` (zero intrinsics and extrinsics), a
            camera JSON file (one view) or a mapping view -> camera JSON file (``rac calibrate``).
        episodes_per_shard: episodes per shard.
        progress: show a progress bar on stderr.

    Raises:
        LerobotFormatError: the dataset breaks the format or cannot be mapped, naming the file, field and value.
            Shards this call already wrote are deleted, so a failed import leaves ``out_dir`` as it was.
        FileNotFoundError, ValueError: bad arguments, or ``out_dir`` already holds LeRobot shards.
        MissingExtraError: pyarrow is not installed.
        FolderLockedError: a collection or another conversion is writing into ``out_dir``.
    """
    start = time.monotonic()
    if episodes_per_shard < 1:
        raise ValueError(f"episodes_per_shard must be >= 1, got {episodes_per_shard}")
    mapping = mapping or LerobotMapping()
    source = Path(source)
    with LerobotReader(source) as reader:
        info, rac = reader.info, reader.rac
        resolved = mapping.resolve(info, image_size, rac.num_objects if rac else None)
        name = robot or (rac.robot if rac else None) or info.robot_type
        if not name:
            raise LerobotFormatError(f"{info.path}: robot_type is null and there is no rac metadata; give the robot's name")
        mode, provider, masks_source = mask_source(masks, len(resolved.mask_keys) == len(resolved.views))
        has_calibration = rac is not None and set(resolved.views) <= set(rac.views)
        # rac's metadata lists every exported view; the import may take some of them, in another order.
        rows = [rac.views.index(view) for view in resolved.views] if rac is not None and has_calibration else []
        calibration_mode, cameras, calibration_text = calibration_source(calibration, resolved.views, has_calibration)
        W, H = resolved.image_size
        fixed = None
        if cameras is not None:
            scaled = [camera.with_resolution(W, H) for camera in cameras]
            fixed = (np.stack([c.K for c in scaled]).astype(np.float64), np.stack([c.world_to_camera for c in scaled]).astype(np.float64))
        V = len(resolved.views)
        keys = resolved.keys if mode == "dataset" else resolved.keys - set(resolved.mask_keys.values())
        described = resolved.describe()
        shared = {
            "source": "lerobot", "lerobot_dataset": str(source), "lerobot_codebase_version": info.codebase_version,
            "lerobot_fps": info.fps, "lerobot_mapping": json.dumps(described), "masks": mode, "masks_source": masks_source,
            "calibration": calibration_text,
        }
        out_dir = Path(out_dir)
        prepare_out_dir(out_dir)
        with folder_lock(out_dir, "LeRobot import", name=LOCK_NAME):
            existing = sorted(out_dir.glob(f"{_SHARD_PREFIX}*{SHARD_SUFFIX}"))
            if existing:
                raise ValueError(f"{out_dir} already holds {len(existing)} LeRobot shard(s) (e.g. {existing[0].name}); use another folder or delete them")
            written: list[Path] = []
            pending: list[tuple[int, Episode]] = []
            frames = 0

            def flush() -> None:
                path = out_dir / f"{_SHARD_PREFIX}{len(written):05d}{SHARD_SUFFIX}"
                with ShardWriter(path, attrs=dict(shared, lerobot_episode_index=[index for index, _ in pending])) as writer:
                    for _, episode in pending:
                        writer.add(episode)
                written.append(path)
                pending.clear()

            try:
                with count_bar("importing LeRobot", "episodes", progress) as bar:
                    task = bar.add_task("import", total=len(reader))
                    for position, meta in enumerate(reader.episodes):
                        record = reader.read_episode(position, keys)
                        where = f"{source}: episode {meta.index}"
                        given = None
                        if provider is not None:
                            stored = (info.features[resolved.cameras[0]].shape[1], info.features[resolved.cameras[0]].shape[0])
                            given = fit_masks(provider(record, resolved.views), meta.length, (W, H), stored, V, f"{where}: robot masks from {masks_source}")
                        elif mode == "none":
                            given = np.zeros((meta.length, V, H, W), bool)
                        extra = rac.episodes[meta.index] if rac is not None else None
                        if calibration_mode == "dataset" and extra is not None:
                            K = _scaled(extra["intrinsics"][rows], rac.raw.get("image_size"), (W, H))
                            E = extra["extrinsics"][rows]
                        elif fixed is not None:
                            K, E = fixed
                        else:
                            K, E = np.zeros((V, 3, 3)), np.zeros((V, 4, 4))
                        episode = rac_episode(
                            resolved, record.columns, record.frames, masks=given, intrinsics=K, extrinsics=E, robot=name,
                            variant=extra["variant"] if extra else "default",
                            seed=extra["seed"] if extra else episode_seed(source.name, meta.index),
                            task=record.task, where=where,
                        )
                        pending.append((meta.index, episode))
                        frames += episode.length
                        if len(pending) >= episodes_per_shard:
                            flush()
                        bar.advance(task)
                    if pending:
                        flush()
            except BaseException:
                for path in written:
                    path.unlink(missing_ok=True)
                raise
    return LerobotImport(
        out_dir=out_dir, shards=tuple(written), episodes=len(reader.episodes), frames=frames, robot=name,
        codebase_version=info.codebase_version, views=resolved.views, masks=mode, calibration=calibration_text,
        mapping=described, seconds=time.monotonic() - start,
    )


def _scaled(K: np.ndarray, stored: Any, size: tuple[int, int]) -> np.ndarray:
    """Intrinsics [V, 3, 3] for images resized from ``stored`` (W, H) to ``size``, as :meth:`Camera.with_resolution`
    scales them (pixel centres about the edges)."""
    if not stored or tuple(stored) == tuple(size):
        return K
    return resized_intrinsics(K, tuple(stored), size)
