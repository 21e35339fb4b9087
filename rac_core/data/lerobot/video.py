"""Encoding and decoding a LeRobot dataset's mp4 videos and PNG images, with OpenCV's FFmpeg backend.

Writing uses MPEG-4 Part 2 (``mpeg4``, yuv420p): the OpenCV wheels rac depends on carry no AV1 or H.264
encoder, and every FFmpeg (so LeRobot's torchcodec and PyAV decoders) decodes ``mpeg4``. Reading decodes what
that FFmpeg decodes, LeRobot's default AV1 and H.264 included.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rac_core.data.lerobot.format import LerobotFormatError

__all__ = ["Mp4Reader", "Mp4Writer", "decode_png", "encode_png", "video_info"]

CODEC = "mpeg4"
PIX_FMT = "yuv420p"
_FOURCC = "mp4v"


def video_info(fps: int, width: int, height: int) -> dict[str, Any]:
    """The ``info`` LeRobot records for a video feature, for the files :class:`Mp4Writer` writes."""
    return {
        "video.height": height,
        "video.width": width,
        "video.codec": CODEC,
        "video.pix_fmt": PIX_FMT,
        "video.is_depth_map": False,
        "video.fps": fps,
        "video.channels": 3,
        "has_audio": False,
    }


class Mp4Writer:
    """Appends RGB frames to one mp4 file at ``fps``; frame k is shown at k / fps seconds.

    Args:
        path: the file to write (its folder must exist).
        fps: frames per second.
        size: (W, H); both even, as yuv420p needs (OpenCV's FFmpeg would silently crop odd sizes).

    Raises:
        ValueError: an odd width or height.
        OSError: FFmpeg cannot open the file for writing.
    """

    def __init__(self, path: str | Path, fps: int, size: tuple[int, int]) -> None:
        width, height = size
        if width % 2 or height % 2:
            raise ValueError(f"{path}: mp4 videos (yuv420p) need an even width and height, got {width}x{height}")
        self.path = Path(path)
        self.size = (int(width), int(height))
        self.frames = 0
        self._writer = cv2.VideoWriter(str(self.path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*_FOURCC), float(fps), self.size)
        if not self._writer.isOpened():
            raise OSError(f"{self.path}: OpenCV's FFmpeg cannot open an {CODEC} mp4 for writing")

    def write(self, frames: np.ndarray) -> None:
        """Append ``frames`` uint8 [T, H, W, 3] RGB."""
        width, height = self.size
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[1:] != (height, width, 3):
            raise ValueError(f"{self.path}: frames must be uint8 [T, {height}, {width}, 3], got {frames.dtype} {list(frames.shape)}")
        for frame in frames:
            self._writer.write(np.ascontiguousarray(frame[..., ::-1]))  # OpenCV writes BGR
        self.frames += len(frames)

    def close(self) -> None:
        self._writer.release()


class Mp4Reader:
    """Reads frames of one mp4 file by index, decoding forward (episodes are read in file order).

    Asking for frames before the current position reopens the file.

    Args:
        path: the mp4 file.
        where: how errors name the file and the feature.
    """

    def __init__(self, path: Path, where: str) -> None:
        self.path = path
        self.where = where
        self._capture: Any = None
        self._position = 0  # frames decoded since the file was opened
        self._last: np.ndarray | None = None  # the frame at _position - 1

    def read(self, indices: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """uint8 [T, H, W, 3] RGB: the frames at ``indices`` (int [T], non-decreasing), each of ``size`` (W, H).

        Raises:
            LerobotFormatError: the file is missing or undecodable, has fewer frames than asked for, or frames of
                another size.
        """
        width, height = size
        out = np.empty((len(indices), height, width, 3), np.uint8)
        if len(indices) and (np.diff(indices) < 0).any():
            raise LerobotFormatError(f"{self.where}: timestamps go backwards, frames {indices.tolist()}")
        for t, index in enumerate(indices):
            frame = self._frame(int(index))
            if frame.shape[:2] != (height, width):
                raise LerobotFormatError(
                    f"{self.where}: frame {index} of {self.path} is {frame.shape[1]}x{frame.shape[0]} (W x H), "
                    f"but the feature's shape says {width}x{height}"
                )
            out[t] = frame[..., ::-1]  # OpenCV decodes to BGR
        return out

    def count(self) -> int:
        """Frames in the whole file (decodes to the end)."""
        while self._next() is not None:
            pass
        return self._position

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    def _frame(self, index: int) -> np.ndarray:
        if index < self._position - 1 or self._capture is None:
            self._open()
        if index == self._position - 1 and self._last is not None:
            return self._last  # the same frame twice (a repeated timestamp)
        while self._position <= index:
            if self._next() is None:
                raise LerobotFormatError(
                    f"{self.where}: {self.path} has only {self._position} frame(s), but frame {index} is needed "
                    f"(video shorter than the episodes' frames: truncated, or timestamps that do not match the fps?)"
                )
        assert self._last is not None
        return self._last

    def _open(self) -> None:
        self.close()
        if not self.path.is_file():
            raise LerobotFormatError(f"{self.where}: video file {self.path} does not exist")
        capture = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG)
        if not capture.isOpened():
            capture.release()
            raise LerobotFormatError(f"{self.where}: OpenCV's FFmpeg cannot decode {self.path} (corrupt, or an unsupported codec?)")
        self._capture, self._position, self._last = capture, 0, None

    def _next(self) -> np.ndarray | None:
        if self._capture is None:
            self._open()
        ok, frame = self._capture.read()
        if not ok:
            return None
        self._position += 1
        self._last = frame
        return frame


def encode_png(image: np.ndarray) -> bytes:
    """``image`` uint8 [H, W] (grey) or [H, W, 3] (RGB) as PNG bytes."""
    if image.ndim == 3:
        image = image[..., ::-1]  # OpenCV encodes BGR
    ok, data = cv2.imencode(".png", np.ascontiguousarray(image))
    if not ok:
        raise ValueError(f"cannot encode an image of shape {list(image.shape)} as PNG")
    return data.tobytes()


def decode_png(data: bytes, channels: int, where: str) -> np.ndarray:
    """PNG (or JPEG) bytes as uint8 [H, W, channels] (1: grey, 3: RGB).

    Raises:
        LerobotFormatError: naming ``where``, when the bytes are not a decodable image.
    """
    encoded = np.frombuffer(data, np.uint8)
    flag = cv2.IMREAD_GRAYSCALE if channels == 1 else cv2.IMREAD_COLOR
    image = cv2.imdecode(encoded, flag) if encoded.size else None
    if image is None:
        raise LerobotFormatError(f"{where}: {encoded.size} bytes that are not a decodable PNG or JPEG image")
    return image[..., None] if channels == 1 else image[..., ::-1]
