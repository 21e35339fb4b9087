"""Frames from a real camera (or a video file) through OpenCV, at the size a controller plans with.

The calibration (:class:`rac_core.camera.Camera`, e.g. written by ``rac calibrate``) describes the
camera's native images; :class:`OpenCVCamera` resizes every frame to ``width`` x ``height`` with
``cv2.INTER_AREA`` and scales the calibration the same way (:meth:`Camera.with_resolution`), so the
robot masks the controller renders line up with the pixels it reads.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

import cv2
import numpy as np

from rac_core.camera import Camera

__all__ = ["CameraError", "OpenCVCamera", "ASPECT_TOLERANCE"]

ASPECT_TOLERANCE = 0.01
"""Largest relative difference between a frame's and its calibration's width / height ratio."""


class CameraError(OSError):
    """A camera cannot be opened, or a frame cannot be read from it; the message names the source."""


class OpenCVCamera:
    """One camera read with ``cv2.VideoCapture``.

    Args:
        source: a device index (``0`` is the first camera), a video file, or a stream URL.
        width, height: the size of the frames :meth:`read` returns, pixels.
        calibration: the camera's calibration at its native resolution (the frames' aspect ratio
            must match it).

    Attributes:
        calibration: ``calibration`` at ``width`` x ``height``: the :class:`Camera` a driver lists.

    Raises:
        ValueError: a bad size or source.
        CameraError: the source cannot be opened (a missing file is named as such).
    """

    def __init__(self, source: int | str | Path, width: int, height: int, calibration: Camera) -> None:
        for name, value in (("width", width), ("height", height)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer (pixels), got {value!r}")
        if isinstance(source, bool) or not isinstance(source, (int, str, Path)) or (isinstance(source, int) and source < 0):
            raise ValueError(f"source must be a device index >= 0, a file path or a URL, got {source!r}")
        if not isinstance(calibration, Camera):
            raise ValueError(f"calibration must be a rac_core.camera.Camera, got a {type(calibration).__name__}")
        self.source = source
        self.width, self.height = int(width), int(height)
        self.native = calibration
        self.calibration = calibration.with_resolution(self.width, self.height)
        if _is_local_path(source) and not Path(source).exists():
            raise CameraError(f"camera {str(source)!r}: no such file")
        capture = cv2.VideoCapture(str(source) if isinstance(source, Path) else source)
        if not capture.isOpened():
            capture.release()
            raise CameraError(f"camera {str(source)!r} cannot be opened (no such device, unsupported format, or in use)")
        if isinstance(source, int):
            capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # a device's newest frame, not one queued seconds ago (where supported)
        self._capture: cv2.VideoCapture | None = capture

    def read(self) -> np.ndarray:
        """The next frame, ``[height, width, 3]`` uint8 RGB.

        Raises:
            CameraError: no frame (end of a file, a disconnected device), the camera is closed, or
                the frame's aspect ratio does not match the calibration's.
        """
        if self._capture is None:
            raise CameraError(f"camera {str(self.source)!r} is closed")
        ok, frame = self._capture.read()
        if not ok or frame is None:
            raise CameraError(f"camera {str(self.source)!r}: no frame could be read (end of the video, or the device stopped delivering)")
        rgb = _to_rgb(frame, self.source)
        h, w = rgb.shape[:2]
        cal = self.native
        if abs((w / h) / (cal.width / cal.height) - 1.0) > ASPECT_TOLERANCE:
            raise CameraError(
                f"camera {str(self.source)!r} delivers {w}x{h} frames but its calibration {cal.name!r} is for "
                f"{cal.width}x{cal.height} images (aspect {w / h:.3f} vs {cal.width / cal.height:.3f})"
            )
        if (w, h) != (self.width, self.height):
            rgb = cv2.resize(rgb, (self.width, self.height), interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(rgb, dtype=np.uint8)

    def close(self) -> None:
        """Release the device or file; idempotent."""
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    def __enter__(self) -> "OpenCVCamera":
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None) -> None:
        self.close()


def _is_local_path(source: int | str | Path) -> bool:
    """A file path (not a device index, a URL, or an image-sequence pattern like ``frame_%04d.png``)."""
    if isinstance(source, Path):
        return True
    return isinstance(source, str) and "://" not in source and "%" not in source


def _to_rgb(frame: np.ndarray, source: int | str | Path) -> np.ndarray:
    """A frame as OpenCV decodes it (BGR, BGRA or grey) -> RGB uint8."""
    if frame.dtype != np.uint8:
        raise CameraError(f"camera {str(source)!r} delivers {frame.dtype} frames; only 8-bit frames are supported")
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2RGB)
    if frame.ndim == 3 and frame.shape[2] == 3:
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    if frame.ndim == 3 and frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2RGB)
    raise CameraError(f"camera {str(source)!r} delivers frames of shape {list(frame.shape)}; expected grey, BGR or BGRA")
