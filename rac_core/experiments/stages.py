"""Content-addressed experiment stages: a rerun with the same settings reuses finished work.

A stage's folder is named by its settings and the keys of the stages it reads
(``<stages>/<name>-<hash>``), so two experiments that collect the same data or train the same
model share it, and changing one setting reruns exactly the stages downstream of it. A stage
is finished when its ``stage.json`` exists (written last, atomically); an unfinished one is
called again in the same folder, where collection, training and control resume by themselves.

A stage's result may name files in its own folder (a checkpoint). ``stage.json`` records the folder
as it was written, and a reused stage's result names them under the folder as it is found now,
so a store can be reached through another path (another working directory, a relative or an
absolute ``--runs``, a moved folder).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from rich.console import Console
from rich.text import Text

from rac_core.io import atomic_write_text

__all__ = ["Stage", "StageRunner"]

MARKER = "stage.json"


@dataclass(frozen=True)
class Stage:
    """A finished stage.

    Attributes:
        name: what it is, e.g. ``collect-so101``.
        key: ``<name>-<hash>``, also its folder name.
        folder: where its outputs are.
        reused: True when it was finished before this run.
        seconds: how long it took when it ran (0 when reused).
        result: what the stage function returned (JSON-serialisable).
    """

    name: str
    key: str
    folder: Path
    reused: bool
    seconds: float
    result: Any


class StageRunner:
    """Runs stages under ``root``, skipping those already finished.

    Args:
        root: the stage store, shared between runs (e.g. ``runs/stages``).
        console: where progress lines go.
    """

    def __init__(self, root: Path, console: Console | None = None) -> None:
        self.root = Path(root)
        self.console = console or Console()
        self.stages: list[Stage] = []

    def key(self, name: str, settings: dict, inputs: Sequence[Stage] = ()) -> str:
        """``<name>-<hash>`` of the settings and the inputs' keys."""
        blob = json.dumps({"settings": settings, "inputs": [s.key for s in inputs]}, sort_keys=True, default=str)
        return f"{name}-{hashlib.sha256(blob.encode()).hexdigest()[:10]}"

    def run(self, name: str, settings: dict, function: Callable[[Path], Any], inputs: Sequence[Stage] = ()) -> Stage:
        """Run ``function(folder) -> result`` unless this stage is finished; either way return it."""
        key = self.key(name, settings, list(inputs))
        folder = self.root / key
        marker = folder / MARKER
        if marker.is_file():
            record = json.loads(marker.read_text())
            result = record.get("result")
            if "folder" in record:
                result = _moved(result, record["folder"], str(folder))
            stage = Stage(name, key, folder, True, 0.0, result)
            self.console.print(Text.assemble(("✓", "green"), f" {name}: reusing {folder}"))
        else:
            self.console.rule(Text(name, style="bold"))
            folder.mkdir(parents=True, exist_ok=True)
            start = time.perf_counter()
            result = function(folder)
            seconds = time.perf_counter() - start
            record = {"name": name, "settings": settings, "inputs": [s.key for s in inputs], "seconds": seconds, "result": result,
                      "folder": str(folder)}
            atomic_write_text(marker, json.dumps(record, indent=1, default=str))
            stage = Stage(name, key, folder, False, seconds, result)
            self.console.print(Text.assemble(("✓", "green"), f" {name}: done in {seconds / 60:.1f} min ({folder})"))
        self.stages.append(stage)
        return stage

    def summary(self) -> list[dict]:
        """One row per stage of this run: name, folder, reused, minutes."""
        return [{"stage": s.name, "folder": str(s.folder), "reused": s.reused, "minutes": round(s.seconds / 60, 2)} for s in self.stages]


def _moved(value: Any, old: str, new: str) -> Any:
    """``value`` (a JSON result) with every string naming ``old`` or a path under it renamed to ``new``."""
    if isinstance(value, str):
        if value == old or value.startswith(old.rstrip("/") + "/"):
            return new + value[len(old.rstrip("/")):]
        return value
    if isinstance(value, dict):
        return {k: _moved(v, old, new) for k, v in value.items()}
    if isinstance(value, list):
        return [_moved(v, old, new) for v in value]
    return value
