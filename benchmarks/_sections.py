"""The header every RESULTS.md section of the benchmark scripts starts with, the CPU's name, and writing it out."""

from __future__ import annotations

import datetime
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]


def cpu_name() -> str:
    """The CPU model, e.g. ``Intel(R) Xeon(R) Processor @ 2.00GHz`` (from /proc/cpuinfo where there is one)."""
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def header(title: str, *details: str) -> str:
    """``## title`` and the date, commit, command and machine lines, then one line per detail."""
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%a %b %d %H:%M:%S UTC %Y")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=REPO).stdout.strip()
    machine = (
        f"{os.cpu_count()}-core CPU ({platform.processor() or platform.machine()}), torch {torch.__version__}, "
        f"{torch.get_num_threads()} torch thread(s)"
    )
    lines = [f"## {title}", "", f"- date: {date}, commit {commit or 'unknown'}", f"- command: `python {shlex.join(sys.argv)}`", f"- machine: {machine}"]
    return "\n".join(lines + [f"- {d}" for d in details]) + "\n"


def named_paths(items: list[str], what: str, bare_name: str | None = None) -> dict[str, Path]:
    """``NAME=PATH`` arguments as ``{name: path}``; a bare ``PATH`` is named ``bare_name`` where that is given.

    Raises:
        ValueError: an item without a name or a path (named, with ``what``, the option).
    """
    named = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep and bare_name is not None:
            name, path = bare_name, item
        if not name or not path:
            raise ValueError(f"{what} must be NAME=PATH, got {item!r}")
        named[name] = Path(path)
    return named


def emit(section: str, append: Path | None) -> None:
    """Print the section and, given a path, append it to that markdown file."""
    print(section)
    if append:
        with append.open("a") as f:
            f.write("\n" + section)
