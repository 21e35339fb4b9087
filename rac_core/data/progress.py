"""The progress bar of rac's long data jobs (collection, imports, exports): one look for all."""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

__all__ = ["count_bar"]


def count_bar(label: str, unit: str, show: bool, *extra: TextColumn) -> Progress:
    """``label [bar] done/total unit <extra columns> elapsed remaining`` on stderr; ``show=False``
    disables it (tests, quiet runs)."""
    return Progress(
        TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn(unit), *extra,
        TimeElapsedColumn(), TimeRemainingColumn(), console=Console(stderr=True), disable=not show,
    )
