"""Running an experiment into ``runs/``: stages in ``runs/stages`` (shared, reused), the report of
each run in ``runs/<timestamp>/``, one line per figure appended to ``runs/RESULTS.md``."""

from __future__ import annotations

import time
from datetime import datetime
from pathlib import Path
from typing import Any

import yaml
from rich.console import Console
from rich.text import Text

from rac_core.experiments.transfer import run_transfer
from rac_core.experiments.transfer_config import TransferConfig
from rac_core.experiments.transfer_report import summary_lines, write_transfer_report
from rac_core.io import atomic_write_text
from rac_core.validation import validate_model
from rac_core.yaml_files import read_yaml_mapping

__all__ = ["run_experiment", "load_transfer_config"]


def load_transfer_config(path: Path | None, **overrides: Any) -> TransferConfig:
    """A :class:`TransferConfig` from a YAML file (or the defaults), validated with the overrides.

    Args:
        path: the experiment YAML (None: the embedded defaults).
        overrides: top-level fields set over the file's (None values keep the file's); a mapping given
            for a section (e.g. ``train={"device": "cuda"}``) updates that section's fields.

    Raises:
        FileNotFoundError: no such file.
        ConfigError: the file cannot be read or a field (overrides included) is invalid, naming the file.
    """
    fields = read_yaml_mapping(path, "experiment config") if path is not None else {}
    for name, value in overrides.items():
        if isinstance(value, dict):
            value = {k: v for k, v in value.items() if v is not None}
            section = fields.get(name)
            if isinstance(section, dict):
                value = {**section, **value}
        if value is not None:
            fields[name] = value
    return validate_model(TransferConfig, fields, str(path) if path is not None else "<defaults>")


def _append(path: Path, lines: list[str]) -> None:
    """Add ``lines`` to the runs' results file (rewritten atomically, earlier lines kept)."""
    before = path.read_text() if path.is_file() else "# Experiment results (one line per figure)\n\n"
    atomic_write_text(path, before + "\n".join(lines) + "\n")


def run_experiment(config: TransferConfig, runs: Path, title: str, console: Console | None = None) -> Path:
    """Run ``config`` (reusing finished stages under ``runs/stages``) and write its report into a new
    ``runs/<timestamp>/``; returns that folder."""
    console = console or Console()
    start = time.perf_counter()
    results = run_transfer(config, runs / "stages", console)
    folder = runs / datetime.now().strftime("%Y%m%d-%H%M%S")
    while folder.exists():  # two runs within a second
        folder = folder.with_name(folder.name + "-1")
    folder.mkdir(parents=True)
    atomic_write_text(folder / "config.yaml", yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False))
    md, html = write_transfer_report(results, folder, title, (time.perf_counter() - start) / 60)
    _append(runs / "RESULTS.md", summary_lines(results, title))
    console.print(Text(f"report: {md} and {html}"), soft_wrap=True)
    return folder
