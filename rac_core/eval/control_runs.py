"""Compare finished control runs: success with its Wilson interval, and paired exact McNemar tests.

A control run is a folder written by :func:`rac_core.control.episodes.run_episodes` (``rac control
--out``, or a ``control-*`` stage of an experiment): one ``episode-<seed>.json`` per task instance
and a ``run.json`` naming the task. Runs are compared on the instances they share, so two
controllers are only tested against each other on the same instances, as the paper's tables are.

Beside the success rate each row has the object's *closest* distance to its goal over the episode
next to its final one: a controller that brings the object onto its goal and pushes it off again
shows a closest distance well below its final one.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from rac_core.control.episodes import EpisodeResult, summarise
from rac_core.stats import exact_mcnemar

__all__ = ["ControlRun", "PairedCounts", "read_control_run", "paired_counts", "compare_control_runs"]


@dataclass(frozen=True)
class ControlRun:
    """The finished episodes of one control run.

    Attributes:
        name: the row's label.
        folder: where the episodes are.
        task: the task's name (from ``run.json``; the episodes' own when it is missing).
        episodes: instance seed -> its result, in seed order.
    """

    name: str
    folder: Path
    task: str
    episodes: dict[int, EpisodeResult]

    def outcomes(self) -> dict[int, bool]:
        """Instance seed -> success."""
        return {seed: bool(result.success) for seed, result in self.episodes.items()}

    def instances(self) -> str:
        """``first-last`` seeds, with their count when some between are missing."""
        first, last = min(self.episodes), max(self.episodes)
        return f"{first}-{last}" + ("" if last - first + 1 == len(self.episodes) else f" ({len(self.episodes)} of them)")

    def summary_row(self) -> list[str]:
        """Cells of :data:`SUMMARY_HEADER`, from the run's :func:`~rac_core.control.episodes.summarise`."""
        summary = summarise(list(self.episodes.values()))
        low, high = summary["success_ci95"]
        seconds = summary["planning_seconds_per_action"]
        return [
            self.name,
            self.instances(),
            f"{summary['successes']}/{summary['episodes']}",
            f"{summary['success_rate']:.0%} [{low:.0%}, {high:.0%}]",
            f"{100 * summary['final_distance_mean']:.1f} (from {100 * summary['start_distance_mean']:.1f})",
            f"{100 * summary['closest_distance_mean']:.1f}",
            "-" if math.isnan(seconds) else f"{seconds:.1f}",  # NaN: no planning time recorded
        ]


SUMMARY_HEADER = ["run", "instances", "successes", "rate [95% CI]", "final distance, cm (start)", "closest, cm", "planning s/action"]
PAIRED_HEADER = ["first", "other", "shared instances", "both", "first only", "other only", "neither", "exact McNemar p"]


@dataclass(frozen=True)
class PairedCounts:
    """Two controllers on the instances both ran: the 2 x 2 table and its exact McNemar p."""

    instances: int
    both: int
    only_first: int
    only_second: int
    neither: int
    p: float


def paired_counts(first: dict[int, bool], second: dict[int, bool]) -> PairedCounts:
    """:class:`PairedCounts` of two ``seed -> success`` maps over their shared seeds."""
    seeds = sorted(set(first) & set(second))
    both = sum(first[s] and second[s] for s in seeds)
    only_first = sum(first[s] and not second[s] for s in seeds)
    only_second = sum(second[s] and not first[s] for s in seeds)
    neither = len(seeds) - both - only_first - only_second
    return PairedCounts(len(seeds), both, only_first, only_second, neither, exact_mcnemar(only_first, only_second))


def read_control_run(folder: Path, name: str | None = None) -> ControlRun:
    """The episodes in ``folder``.

    Raises:
        ValueError: the folder does not exist, holds no episode JSON, or an episode file is not
            one (each names its file).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"control run {folder}: no such folder")
    files = sorted(folder.glob("episode-*.json"))
    if not files:
        raise ValueError(f"control run {folder}: no episode-*.json files (is it a `rac control --out` folder?)")
    results = [EpisodeResult.from_json(f) for f in files]
    episodes = {int(r.seed): r for r in sorted(results, key=lambda r: r.seed)}
    task = results[0].task
    run_file = folder / "run.json"
    if run_file.is_file():
        try:
            task = str(json.loads(run_file.read_text())["task"])
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ValueError(f"{run_file}: not a control run description ({exc})") from exc
    return ControlRun(name or folder.name, folder, task, episodes)


def compare_control_runs(runs: dict[str, Path]) -> str:
    """Markdown: one summary row per run, then the first run against each other one on the
    instances both ran (exact McNemar; ``-`` where they share none).

    Raises:
        ValueError: no run, an unreadable run (see :func:`read_control_run`), or runs of different tasks.
    """
    if not runs:
        raise ValueError("give at least one control run")
    read = [read_control_run(folder, name) for name, folder in runs.items()]
    tasks = {run.task for run in read}
    if len(tasks) > 1:
        raise ValueError("the runs are of different tasks: " + ", ".join(f"{r.name} ({r.folder}): {r.task}" for r in read))
    lines = [_table(SUMMARY_HEADER, [run.summary_row() for run in read])]
    first, others = read[0], read[1:]
    paired = []
    for other in others:
        c = paired_counts(first.outcomes(), other.outcomes())
        cells = [str(c.both), str(c.only_first), str(c.only_second), str(c.neither), f"{c.p:.3g}"] if c.instances else ["-"] * 5
        paired.append([first.name, other.name, str(c.instances), *cells])
    if paired:
        lines += ["", _table(PAIRED_HEADER, paired)]
    return "\n".join(lines)


def _table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(out + ["| " + " | ".join(row) + " |" for row in rows])
