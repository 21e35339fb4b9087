"""Progress bars of rac's long jobs: one look for the data jobs (collection, imports, exports) and
one for the training loops (world models, a learned P_r).

In a terminal they redraw as often as they like. Written to a file or a pipe (a log, CI) every
redraw is one more line, so there they redraw at most every ``_LOG_INTERVAL`` seconds.
"""

from __future__ import annotations

import sys

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from tqdm.auto import tqdm

__all__ = ["count_bar", "step_bar"]

_LOG_INTERVAL = 30.0  # seconds between a bar's lines in a log


def count_bar(label: str, unit: str, show: bool, *extra: TextColumn) -> Progress:
    """``label [bar] done/total unit <extra columns> elapsed remaining`` on stderr; ``show=False``
    disables it (tests, quiet runs)."""
    return Progress(
        TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn(unit), *extra,
        TimeElapsedColumn(), TimeRemainingColumn(), console=Console(stderr=True), disable=not show,
    )


def step_bar(total: int, show: bool, desc: str | None = None, initial: int = 0) -> tqdm:
    """A bar of ``total`` optimiser steps on stderr, from ``initial`` (a resumed run); ``show=False``
    disables it. Set its postfix (the loss) with ``bar.set_postfix(..., refresh=False)``: a refresh
    per postfix would put a line into a log each time."""
    interval = 0.1 if sys.stderr.isatty() else _LOG_INTERVAL
    # maxinterval too: tqdm's monitor thread otherwise redraws a bar every 10 s however slow it is asked to be
    return tqdm(total=total, initial=initial, disable=not show, unit="step", dynamic_ncols=True, desc=desc,
                mininterval=interval, maxinterval=max(interval, 10.0), file=sys.stderr)
