"""What a folder of shards holds (``rac dataset info``) and a fingerprint of it for checkpoints."""

from __future__ import annotations

import hashlib
import math
import os
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from rich.table import Table

from rac_core.data.shards import (
    SHARD_SUFFIX,
    SchemaVersionError,
    ShardError,
    ShardInfo,
    find_shards,
    read_shard_info,
    read_shard_infos,
    verify_shard,
)

__all__ = ["DatasetInfo", "dataset_info", "fingerprint"]


@dataclass(frozen=True)
class DatasetInfo:
    """Summary of the shards under a folder.

    Attributes:
        root: the folder (or file) summarised; for several, their common folder.
        shards: readable shards.
        episodes: episodes in readable shards.
        frames: frames in readable shards.
        robots: episodes per robot.
        variants: episodes per ``robot/variant``.
        tasks: episodes per task.
        image_sizes: distinct (W, H) sizes (one for a consistent dataset).
        views: distinct view-name tuples.
        schema_versions: distinct schema versions of readable shards.
        bytes_on_disk: size of all shard files, readable or not.
        corrupt: (file, problem) for each shard that cannot be read, including unsupported schema versions.
        partial: temporary files of unfinished shards (a collection is running or was killed).
    """

    root: Path
    shards: int
    episodes: int
    frames: int
    robots: dict[str, int]
    variants: dict[str, int]
    tasks: dict[str, int]
    image_sizes: tuple[tuple[int, int], ...]
    views: tuple[tuple[str, ...], ...]
    schema_versions: tuple[int, ...]
    bytes_on_disk: int
    corrupt: tuple[tuple[Path, str], ...]
    partial: tuple[Path, ...]

    def rows(self) -> list[tuple[str, str]]:
        """(field, value) pairs in display order; the unreadable shards are in :attr:`corrupt`."""

        def counts(c: dict[str, int]) -> str:
            return ", ".join(f"{k} ({v})" for k, v in c.items()) or "-"

        return [
            ("root", str(self.root)),
            ("shards", str(self.shards)),
            ("episodes", str(self.episodes)),
            ("frames", str(self.frames)),
            ("robots", counts(self.robots)),
            ("variants", counts(self.variants)),
            ("tasks", counts(self.tasks)),
            ("image size (W x H)", ", ".join(f"{w}x{h}" for w, h in self.image_sizes) or "-"),
            ("views", "; ".join(", ".join(v) for v in self.views) or "-"),
            ("schema version", ", ".join(map(str, self.schema_versions)) or "-"),
            ("size on disk", _bytes(self.bytes_on_disk)),
            ("unfinished temp files", str(len(self.partial))),
            ("corrupt shards", str(len(self.corrupt))),
        ]

    def to_table(self) -> Table:
        """A rich table for the terminal; unreadable shards follow in red."""
        table = Table(title="rac dataset", show_header=False)
        table.add_column("field", style="bold")
        table.add_column("value")
        for key, value in self.rows():
            table.add_row(key, value)
        for path, problem in self.corrupt:
            table.add_row(str(path), problem, style="red")
        return table

    def __str__(self) -> str:
        rows = self.rows()
        width = max(len(k) for k, _ in rows)
        lines = [f"{k:<{width}}  {v}" for k, v in rows]
        return "\n".join(lines + [f"  {problem}" for _, problem in self.corrupt])


def dataset_info(paths_or_dir: str | Path | Iterable[str | Path], verify: bool = False) -> DatasetInfo:
    """Summarise shards from metadata; ``verify=True`` also reads every byte through the checksums (slow).

    Unreadable shards are listed in ``corrupt`` rather than raised, so the summary always comes back.
    """
    roots = [Path(paths_or_dir)] if isinstance(paths_or_dir, (str, Path)) else [Path(p) for p in paths_or_dir]
    paths = find_shards(roots)
    infos: list[ShardInfo] = []
    corrupt: list[tuple[Path, str]] = []
    for path in paths:
        try:
            info = read_shard_info(path)
        except (ShardError, SchemaVersionError) as exc:
            corrupt.append((path, str(exc)))
            continue
        problem = verify_shard(path) if verify else None
        if problem is None:
            infos.append(info)
        else:
            corrupt.append((path, problem))
    robots: Counter[str] = Counter()
    variants: Counter[str] = Counter()
    tasks: Counter[str] = Counter()
    for info in infos:
        robots[info.robot] += info.episodes
        variants.update(f"{info.robot}/{v}" for v in info.variants)
        tasks.update(info.tasks)
    partial = sorted(p for r in roots if r.is_dir() for p in r.rglob(f".*{SHARD_SUFFIX}.*.tmp"))
    return DatasetInfo(
        root=Path(os.path.commonpath(roots)) if roots else Path(),
        shards=len(infos),
        episodes=sum(i.episodes for i in infos),
        frames=sum(i.frames for i in infos),
        robots=dict(sorted(robots.items())),
        variants=dict(sorted(variants.items())),
        tasks=dict(sorted(tasks.items())),
        image_sizes=tuple(sorted({i.image_size for i in infos})),
        views=tuple(sorted({i.views for i in infos})),
        schema_versions=tuple(sorted({i.schema_version for i in infos})),
        bytes_on_disk=sum(p.stat().st_size for p in paths),
        corrupt=tuple(corrupt),
        partial=tuple(partial),
    )


def fingerprint(paths_or_dir: str | Path | Iterable[str | Path]) -> str:
    """A stable 16-hex-digit hash of the readable shards' file names, sizes and episode counts.

    Folders do not enter the hash, so moving a dataset keeps its fingerprint; adding, removing, rewriting
    or damaging a shard (one that no longer opens is skipped with a warning) changes it.
    """
    entries = sorted(f"{info.path.name}:{info.path.stat().st_size}:{info.episodes}" for info in read_shard_infos(paths_or_dir))
    return hashlib.sha256("\n".join(entries).encode()).hexdigest()[:16]


def _bytes(n: int) -> str:
    exponent = min(int(math.log(max(n, 1), 1024)), 4)
    return f"{n} B" if exponent == 0 else f"{n / 1024**exponent:.1f} {('B', 'KiB', 'MiB', 'GiB', 'TiB')[exponent]}"
