"""LeRobot datasets (Hugging Face's robot-learning format, v3.0; v2.1 read too) in and out of rac.

rac implements the on-disk format itself (parquet through pyarrow, the ``lerobot`` extra; mp4 through
OpenCV) instead of depending on the ``lerobot`` package, whose releases pin an older torch than rac's. See
docs/data.md ("LeRobot datasets") for the field mapping and what is lossy.

Modules, one job each (everything public is imported from here):

- :mod:`~rac_core.data.lerobot.format`: the layout, ``meta/info.json`` (:class:`LerobotInfo`), :class:`LerobotFormatError`.
- :mod:`~rac_core.data.lerobot.arrow`: the optional pyarrow import (:class:`MissingExtraError`).
- :mod:`~rac_core.data.lerobot.video`: mp4 encoding and decoding, PNG images.
- :mod:`~rac_core.data.lerobot.stats`: ``meta/stats.json`` statistics.
- :mod:`~rac_core.data.lerobot.mapping`: rac fields <-> LeRobot features (:class:`LerobotMapping`, :class:`ColumnSpec`).
- :mod:`~rac_core.data.lerobot.writer`: :class:`LerobotWriter`, rac episodes into a v3.0 folder.
- :mod:`~rac_core.data.lerobot.reader`: :class:`LerobotReader`, a v3.0 / v2.x folder episode by episode.
- :mod:`~rac_core.data.lerobot.masks`: robot masks and calibration an import takes from outside the dataset.
- :mod:`~rac_core.data.lerobot.convert`: :func:`export_lerobot` and :func:`import_lerobot`.
"""

from rac_core.data.lerobot.arrow import EXTRA, MissingExtraError, require_pyarrow
from rac_core.data.lerobot.convert import (
    LerobotExport,
    LerobotImport,
    export_lerobot,
    import_lerobot,
)
from rac_core.data.lerobot.format import (
    CODEBASE_VERSION,
    LEGACY_VERSIONS,
    Feature,
    LerobotFormatError,
    LerobotInfo,
    load_info,
)
from rac_core.data.lerobot.mapping import ColumnSpec, LerobotMapping
from rac_core.data.lerobot.masks import NpzMasks
from rac_core.data.lerobot.reader import LerobotEpisode, LerobotReader
from rac_core.data.lerobot.writer import LerobotWriter

__all__ = [
    "CODEBASE_VERSION",
    "EXTRA",
    "LEGACY_VERSIONS",
    "ColumnSpec",
    "Feature",
    "LerobotEpisode",
    "LerobotExport",
    "LerobotFormatError",
    "LerobotImport",
    "LerobotInfo",
    "LerobotMapping",
    "LerobotReader",
    "LerobotWriter",
    "MissingExtraError",
    "NpzMasks",
    "export_lerobot",
    "import_lerobot",
    "load_info",
    "require_pyarrow",
]
