"""pyarrow, imported on first use: it is an optional extra (``pip install 'rac-core[lerobot]'``)."""

from __future__ import annotations

from types import ModuleType

__all__ = ["EXTRA", "MissingExtraError", "require_pyarrow"]

EXTRA = "lerobot"
"""The rac-core extra that installs what LeRobot datasets need (pyarrow)."""


class MissingExtraError(ImportError):
    """pyarrow is not installed; the message says which extra installs it."""


def require_pyarrow() -> tuple[ModuleType, ModuleType]:
    """``(pyarrow, pyarrow.parquet)``.

    Raises:
        MissingExtraError: pyarrow is missing, naming the ``lerobot`` extra that installs it.
    """
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError as exc:
        raise MissingExtraError(
            f"LeRobot datasets need pyarrow, which is not installed ({exc}); "
            f"install rac-core's '{EXTRA}' extra: pip install 'rac-core[{EXTRA}]'"
        ) from None
    return pyarrow, pyarrow.parquet
