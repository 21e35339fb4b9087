"""Resuming work: one rule for every run that continues where it stopped.

A resumable run (training, an episode series, the cost study) continues only with the settings it
was started with, so finished work is never mixed with work done under other settings. The
settings that decide its results are compared with those it recorded; settings that only say how
much to do or how fast (steps, episode counts, threads) may change. On a difference the run stops
before it writes anything, naming every setting that differs with its old and new value.

:func:`changed_settings` is the comparison; :func:`claim_folder` records a run's settings in
``<folder>/run.json`` (atomically) and applies the rule to what an earlier run recorded there.
Experiment stages need no such check: their folders are named by their settings
(:mod:`rac_core.experiments.stages`).
"""

from __future__ import annotations

import json
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

from rac_core.io import atomic_write_text

__all__ = ["RUN_FILE", "ResumeError", "changed_settings", "claim_folder"]

RUN_FILE = "run.json"


class ResumeError(ValueError):
    """A folder holds a run with other settings: resuming there would mix their results."""


def changed_settings(
    previous: Mapping[str, Any], current: Mapping[str, Any], *, free: Collection[str] = (), open_keys: Collection[str] = ()
) -> list[str]:
    """``key: old -> new`` for every setting that differs between two runs.

    Args:
        previous, current: the recorded and the new settings (JSON-like mappings).
        free: keys that may change between the runs.
        open_keys: keys holding a mapping of named parts that a run may add to (e.g. the costs of a
            study): only the parts both runs have are compared, as ``key.name``.
    """
    changed = []
    for key in sorted(set(previous) | set(current)):
        if key in free:
            continue
        old, new = previous.get(key), current.get(key)
        if key in open_keys and isinstance(old, Mapping) and isinstance(new, Mapping):
            changed += [f"{key}.{name}: {old[name]!r} -> {new[name]!r}" for name in sorted(set(old) & set(new)) if old[name] != new[name]]
        elif old != new:
            changed.append(f"{key}: {old!r} -> {new!r}")
    return changed


def claim_folder(
    folder: Path,
    settings: Mapping[str, Any],
    what: str,
    *,
    free: Collection[str] = (),
    open_keys: Collection[str] = (),
    file: str = RUN_FILE,
) -> dict[str, Any]:
    """Record ``settings`` in ``folder/<file>``, or resume an earlier run recorded there with the same ones.

    Free keys take their new values; an open key keeps the parts only the earlier run had. Returns
    the settings recorded (as JSON reads them back).

    Raises:
        ResumeError: the earlier run's settings differ (every difference named).
    """
    path = Path(folder) / file
    record = json.loads(json.dumps(settings))  # tuples as lists, as the recorded ones read back
    if path.is_file():
        previous = json.loads(path.read_text())
        changed = changed_settings(previous, record, free=free, open_keys=open_keys)
        if changed:
            raise ResumeError(f"{folder} holds {what} with other settings ({'; '.join(changed)}); use another folder or delete it")
        for key in open_keys:
            if isinstance(previous.get(key), Mapping) and isinstance(record.get(key), Mapping):
                record[key] = {**previous[key], **record[key]}
    Path(folder).mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(record, indent=1))
    return record
