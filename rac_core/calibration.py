"""Camera extrinsics from end-effector positions and the pixels where they appear.

This is how the paper calibrated RoboNet views: with the camera's factory intrinsics known, a few dozen
hand-annotated end-effector pixels and the matching 3D end-effector positions (robot/world frame) fix the
camera pose. :func:`calibrate_extrinsics` solves that PnP problem with OpenCV's SQPnP (a global solver that
handles planar and non-planar point sets alike) and refines the pose with Levenberg-Marquardt on the
reprojection error, the maximum-likelihood estimate under Gaussian pixel noise. There is no RANSAC: with
hand-picked points a bad click is better shown than silently dropped, so every pair's residual is reported.

Input checks (each raises :class:`CalibrationError` with a message fit for the command line):

* at least 6 pairs, as many 3D points as pixels, finite values only;
* pixels inside the image (``-1.5 <= u <= W + 0.5`` and likewise for v: one pixel of slack for annotation
  tools that count from pixel edges). Pixels further out mean the intrinsics are for another resolution,
  or u and v are swapped;
* 3D points not (nearly) collinear: their spread off the best-fit line must be at least 2 % of their spread
  along it, since a line leaves the rotation about it undetermined. Coplanar points are fine (e.g. pushing
  at a fixed height);
* no point behind the fitted camera, which means pixels and points do not correspond.

Files
-----
Correspondences, one pair per row or entry:

* CSV with a header containing ``x,y,z,u,v`` (extra columns, e.g. an image name, are ignored)::

      x,y,z,u,v
      0.12,-0.05,0.03,402.5,288.0

* JSON: a list of objects with ``position`` [x, y, z] in metres and ``pixel`` [u, v] (extra keys ignored)::

      [{"position": [0.12, -0.05, 0.03], "pixel": [402.5, 288.0]}, ...]

Intrinsics: a camera file (see :mod:`rac_core.camera`) or ``{"K": [[...], [...], [...]], "width": W,
"height": H}``, with ``K`` for images of exactly the size the pixels were annotated on.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import cv2
import numpy as np

from rac_core.camera import Camera, CameraFileError, Intrinsics, read_json

__all__ = [
    "CalibrationError",
    "CalibrationResult",
    "calibrate_extrinsics",
    "load_correspondences",
    "load_intrinsics",
    "run_calibration",
]

MIN_PAIRS = 6
# Smallest ratio of the 3D points' spread off their best-fit line to their spread along it.
MIN_LINE_SPREAD = 0.02
IMAGE_SLACK_PX = 1.0
_CSV_COLUMNS = ("x", "y", "z", "u", "v")
_LM_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-12)


class CalibrationError(ValueError):
    """Calibration input is missing, malformed or degenerate; the message says what and where."""


@dataclass(frozen=True)
class CalibrationResult:
    """A calibrated camera and how well it explains the annotations.

    Attributes:
        camera: the camera, with ``rmse_px``, ``max_residual_px``, ``pairs`` and ``method`` in its metadata.
        rmse_px: root-mean-square reprojection error in pixels.
        residuals_px: [N] reprojection error of each pair in pixels, in input order.
    """

    camera: Camera
    rmse_px: float
    residuals_px: np.ndarray


def calibrate_extrinsics(
    points_world: np.ndarray,
    pixels: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    name: str = "camera",
) -> CalibrationResult:
    """Estimate the world-to-camera pose of a camera with known intrinsics.

    Args:
        points_world: [N, 3] 3D points (end-effector positions) in the world/robot frame, metres.
        pixels: [N, 2] where each point appears, (u, v) = (column, row), pixel (0, 0) at the centre of the
            top-left pixel.
        K: [3, 3] intrinsics for ``width`` x ``height`` images, no distortion.
        width, height: size of the annotated images.
        name: name of the returned camera.

    Raises:
        CalibrationError: degenerate or inconsistent input (see the module docstring); rows counted from 0.
    """
    return _calibrate(points_world, pixels, K, width, height, name, labels=None)


def load_correspondences(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read 3D-2D pairs from a ``.csv`` or ``.json`` file (layouts in the module docstring).

    Returns:
        points [N, 3] and pixels [N, 2], float64.

    Raises:
        CalibrationError: naming the file and the line or entry at fault.
    """
    points, pixels, _ = _read_correspondences(Path(path))
    return points, pixels


def load_intrinsics(path: str | Path) -> Intrinsics:
    """Read ``K``, ``width`` and ``height`` from a camera file or a small intrinsics JSON file.

    Raises:
        CalibrationError: naming the file and the missing or invalid field.
    """
    try:
        intrinsics = Intrinsics.from_dict(read_json(path), str(path))
    except CameraFileError as exc:
        raise CalibrationError(str(exc)) from None
    try:
        _checked_intrinsics(*intrinsics)
    except CalibrationError as exc:
        raise CalibrationError(f"{path}: {exc}") from None
    return intrinsics


def run_calibration(
    correspondences: str | Path, intrinsics: str | Path, out: str | Path, name: str | None = None
) -> CalibrationResult:
    """Calibrate from files and write the camera file that a config's ``cameras[].file`` can point to.

    Args:
        correspondences: ``.csv`` or ``.json`` file of end-effector positions and pixels.
        intrinsics: camera or intrinsics JSON file.
        out: camera file to write (atomically; parent folders are created).
        name: camera name (default: the stem of ``out``, e.g. ``front`` for ``cameras/front.json``).

    Raises:
        CalibrationError: with a message naming the file, and the line, entry or field at fault.
    """
    correspondences, intrinsics, out = Path(correspondences), Path(intrinsics), Path(out)
    points, pixels, labels = _read_correspondences(correspondences)
    K, width, height = load_intrinsics(intrinsics)
    try:
        result = _calibrate(points, pixels, K, width, height, name or out.stem, labels)
    except CalibrationError as exc:
        raise CalibrationError(f"{correspondences}: {exc}") from None
    source = {"correspondences": str(correspondences), "intrinsics": str(intrinsics)}
    camera = dataclasses.replace(result.camera, metadata={**result.camera.metadata, "source": source})
    try:
        camera.save(out)
    except OSError as exc:
        raise CalibrationError(f"{out}: cannot write the camera file: {exc.strerror or exc}") from None
    return dataclasses.replace(result, camera=camera)


# ---------------------------------------------------------------------------- solving


def _calibrate(
    points_world: Any, pixels: Any, K: Any, width: int, height: int, name: str, labels: Sequence[str] | None
) -> CalibrationResult:
    # OpenCV rejects strided views (e.g. columns sliced from one table): make contiguous copies.
    points = np.ascontiguousarray(points_world, dtype=np.float64)
    pixels = np.ascontiguousarray(pixels, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise CalibrationError(f"3D points must be an [N, 3] array, got shape {points.shape}")
    if pixels.ndim != 2 or pixels.shape[1] != 2:
        raise CalibrationError(f"pixels must be an [N, 2] array, got shape {pixels.shape}")
    if len(points) != len(pixels):
        raise CalibrationError(f"got {len(points)} 3D points but {len(pixels)} pixels; they must pair up")
    if len(points) < MIN_PAIRS:
        raise CalibrationError(f"need at least {MIN_PAIRS} point/pixel pairs, got {len(points)}")
    label: Callable[[int], str] = labels.__getitem__ if labels is not None else (lambda i: f"row {i}")
    for array, what in ((points, "3D point"), (pixels, "pixel")):
        bad = np.flatnonzero(~np.isfinite(array).all(axis=1))
        if bad.size:
            raise CalibrationError(f"{label(bad[0])}: {what} {array[bad[0]].tolist()} is not finite")
    K = _checked_intrinsics(K, width, height)
    _check_inside_image(pixels, width, height, label)
    _check_not_collinear(points)

    ok, rvec, tvec = cv2.solvePnP(points, pixels, K, None, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise CalibrationError("OpenCV's PnP solver found no camera pose for these pairs")
    rvec, tvec = cv2.solvePnPRefineLM(points, pixels, K, None, rvec, tvec, _LM_CRITERIA)
    world_to_camera = np.eye(4)
    world_to_camera[:3, :3] = cv2.Rodrigues(rvec)[0]
    world_to_camera[:3, 3] = tvec.ravel()
    camera = Camera(name, K, world_to_camera, width, height)

    projected, depth = camera.project(points)
    behind = np.flatnonzero(depth <= 0)
    if behind.size:
        where = ", ".join(label(i) for i in behind)
        raise CalibrationError(
            f"the best-fitting camera has {behind.size} of the {len(points)} points behind it ({where}); "
            "check that each pixel belongs to its 3D point and that all points use the same frame"
        )
    residuals = np.linalg.norm(projected - pixels, axis=1)
    rmse = float(math.sqrt(np.mean(residuals**2)))
    metadata = {
        "rmse_px": rmse,
        "max_residual_px": float(residuals.max()),
        "pairs": len(points),
        "method": "OpenCV SQPnP + Levenberg-Marquardt, known intrinsics",
    }
    return CalibrationResult(dataclasses.replace(camera, metadata=metadata), rmse, residuals)


def _checked_intrinsics(K: Any, width: int, height: int) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise CalibrationError(f"K must be a finite 3x3 matrix, got {K.tolist()}")
    if not np.array_equal(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0 or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CalibrationError(
            f"K must look like [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got {K.tolist()}"
        )
    if K[0, 1] != 0.0:
        raise CalibrationError(f"K has skew K[0, 1] = {K[0, 1]}, which OpenCV's PnP ignores; give a zero-skew K")
    for what, size in (("width", width), ("height", height)):
        if not isinstance(size, (int, np.integer)) or isinstance(size, bool) or size <= 0:
            raise CalibrationError(f"image {what} must be a positive integer, got {size!r}")
    return K


def _check_inside_image(pixels: np.ndarray, width: int, height: int, label: Callable[[int], str]) -> None:
    low = -0.5 - IMAGE_SLACK_PX
    outside = np.flatnonzero(
        (pixels[:, 0] < low) | (pixels[:, 0] > width - 0.5 + IMAGE_SLACK_PX)
        | (pixels[:, 1] < low) | (pixels[:, 1] > height - 0.5 + IMAGE_SLACK_PX)
    )
    if outside.size:
        i = outside[0]
        raise CalibrationError(
            f"{label(i)}: pixel (u={pixels[i, 0]:g}, v={pixels[i, 1]:g}) lies outside the {width}x{height} image "
            f"({outside.size} pixel(s) do); are the intrinsics for the annotated image size, and is u the column?"
        )


def _check_not_collinear(points: np.ndarray) -> None:
    spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False) / math.sqrt(len(points))
    if spread[0] < 1e-6:
        raise CalibrationError("all 3D points coincide; move the end effector between annotated frames")
    if spread[1] < MIN_LINE_SPREAD * spread[0]:
        raise CalibrationError(
            f"the 3D points are (nearly) collinear: they stray {spread[1] * 1000:.2g} mm (RMS) from their best-fit "
            f"line over {spread[0] * 1000:.3g} mm along it, which leaves the rotation about that line undetermined; "
            "annotate end-effector positions spread over the workspace"
        )


# ---------------------------------------------------------------------------- files


def _read_correspondences(path: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """points [N, 3], pixels [N, 2], and where each pair came from ("line 7", "entry 3")."""
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".json"):
        raise CalibrationError(f"{path}: unsupported correspondences format {path.suffix!r}; use .csv or .json")
    if not path.is_file():
        raise CalibrationError(f"{path}: no such file")
    rows, labels = _read_csv(path) if suffix == ".csv" else _read_json_pairs(path)
    table = np.array(rows, dtype=np.float64).reshape(-1, 5)
    return table[:, :3], table[:, 3:], labels


def _read_csv(path: Path) -> tuple[list[list[float]], list[str]]:
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f, skipinitialspace=True)
        header = [(column or "").strip() for column in (reader.fieldnames or [])]
        missing = [c for c in _CSV_COLUMNS if c not in header]
        if missing:
            raise CalibrationError(f"{path}: header must contain columns x,y,z,u,v; missing {','.join(missing)}")
        reader.fieldnames = header
        rows, labels = [], []
        for record in reader:
            where = f"line {reader.line_num}"
            rows.append([_number(record.get(c), f"{path}, {where}: column {c!r}") for c in _CSV_COLUMNS])
            labels.append(where)
    return rows, labels


def _read_json_pairs(path: Path) -> tuple[list[list[float]], list[str]]:
    try:
        data = read_json(path)
    except CameraFileError as exc:
        raise CalibrationError(str(exc)) from None
    if not isinstance(data, list):
        raise CalibrationError(f'{path}: expected a JSON list of {{"position": [x, y, z], "pixel": [u, v]}} objects')
    rows, labels = [], []
    for i, entry in enumerate(data):
        where = f"entry {i}"
        if not isinstance(entry, dict):
            raise CalibrationError(f'{path}, {where}: expected an object with "position" and "pixel", got {entry!r}')
        row = []
        for key, size in (("position", 3), ("pixel", 2)):
            value = entry.get(key)
            if not isinstance(value, list) or len(value) != size:
                raise CalibrationError(
                    f"{path}, {where}: field {key!r} must be a list of {size} numbers, got {value!r}"
                )
            row += [_number(v, f"{path}, {where}: field {key!r}") for v in value]
        rows.append(row)
        labels.append(where)
    return rows, labels


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or value is None or value == "":
        raise CalibrationError(f"{where} has no number")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: {value!r} is not a number") from None
    if not math.isfinite(number):
        raise CalibrationError(f"{where}: {value!r} is not finite")
    return number
