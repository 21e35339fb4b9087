"""One parquet column of a LeRobot frame table as a numpy array, checked against its feature in ``info.json``.

Shape-[1] features are plain columns, vectors fixed-size or variable lists, 2-D features nested lists (Hugging
Face's Array2D), image features structs of ``{bytes, path}``. A column whose values do not fit the feature's
shape raises :class:`~rac_core.data.lerobot.format.LerobotFormatError` naming the file, the column and both shapes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rac_core.data.lerobot.format import INDEX_FEATURES, Feature, LerobotFormatError
from rac_core.data.lerobot.video import decode_png

__all__ = ["INDEX", "image_column", "numeric_column"]

INDEX = {key: Feature(key, v["dtype"], tuple(v["shape"]), v["names"]) for key, v in INDEX_FEATURES.items()}
"""LeRobot's bookkeeping columns (timestamp, frame_index, episode_index, index, task_index) as features."""


def numeric_column(table: Any, feature: Feature, where: str) -> np.ndarray:
    """Column ``feature.key`` as an array [rows, *shape] (shape-[1] features as [rows, 1]).

    Scalar columns, (fixed-size) lists and nested lists are accepted; their lengths must match the shape.
    """
    if feature.key not in table.column_names:
        raise LerobotFormatError(f"{where}: no column {feature.key!r} (info.json lists the feature); the columns are {table.column_names}")
    import pyarrow as pa

    column = table.column(feature.key).combine_chunks()
    if column.null_count:
        raise LerobotFormatError(f"{where}: column {feature.key!r} has {column.null_count} null value(s)")
    rows = len(column)
    array = column
    depth = 0
    while pa.types.is_list(array.type) or pa.types.is_large_list(array.type) or pa.types.is_fixed_size_list(array.type):
        array = array.flatten()
        depth += 1
    if not (pa.types.is_integer(array.type) or pa.types.is_floating(array.type) or pa.types.is_boolean(array.type)):
        raise LerobotFormatError(f"{where}: column {feature.key!r} has type {column.type}; expected numbers")
    values = array.to_numpy(zero_copy_only=False)
    shape = tuple(feature.shape)
    if depth == 0 and shape != (1,) or values.size != rows * int(np.prod(shape)):
        got = f"{values.size // rows if rows else 0} value(s) per frame" if depth else "a scalar per frame"
        raise LerobotFormatError(
            f"{where}: column {feature.key!r} holds {got} (arrow type {column.type}), but info.json gives the feature "
            f"shape {list(shape)}"
        )
    if depth > 1 or (depth == 1 and len(shape) == 1):
        _check_list_lengths(column, shape, feature.key, where)
    return values.reshape((rows, *shape))


def _check_list_lengths(column: Any, shape: tuple[int, ...], key: str, where: str) -> None:
    """Variable-length lists must have the feature's length in every row (the total alone could hide a ragged row)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    array = column
    for size in shape:
        if not (pa.types.is_list(array.type) or pa.types.is_large_list(array.type) or pa.types.is_fixed_size_list(array.type)):
            break
        if not pa.types.is_fixed_size_list(array.type):
            lengths = pc.list_value_length(array).to_numpy(zero_copy_only=False)
            if (lengths != size).any():
                bad = int(np.flatnonzero(lengths != size)[0])
                raise LerobotFormatError(f"{where}: column {key!r} row {bad} has {lengths[bad]} values where the shape {list(shape)} needs {size}")
        elif array.type.list_size != size:
            raise LerobotFormatError(f"{where}: column {key!r} is a list of {array.type.list_size}, but the shape {list(shape)} needs {size}")
        array = array.flatten()


def image_column(table: Any, feature: Feature, where: str, root: Path) -> np.ndarray:
    """An image feature's column (structs of PNG/JPEG ``bytes`` and ``path``) as uint8 [rows, H, W, C]."""
    if feature.key not in table.column_names:
        raise LerobotFormatError(f"{where}: no column {feature.key!r} (info.json lists the image feature)")
    height, width, channels = feature.shape
    out = np.empty((table.num_rows, height, width, channels), np.uint8)
    for t, cell in enumerate(table.column(feature.key).to_pylist()):
        data = cell.get("bytes") if isinstance(cell, dict) else None
        if data is None and isinstance(cell, dict) and cell.get("path"):
            image_path = root / cell["path"]  # images stored beside the table instead of embedded
            if not image_path.is_file():
                raise LerobotFormatError(f"{where}: {feature.key} frame {t} points to {image_path}, which does not exist")
            data = image_path.read_bytes()
        if data is None:
            raise LerobotFormatError(f"{where}: {feature.key} frame {t} has no image bytes (got {type(cell).__name__})")
        image = decode_png(data, 1 if channels == 1 else 3, f"{where}: {feature.key} frame {t}")
        if image.shape != (height, width, channels):
            raise LerobotFormatError(
                f"{where}: {feature.key} frame {t} is {image.shape[1]}x{image.shape[0]} with {image.shape[2]} channel(s), "
                f"but the feature's shape is {list(feature.shape)}"
            )
        out[t] = image
    return out
