"""Decoding one camera's frames from a RoboNet file: a whole mp4 video or one JPEG per frame, checked and resized."""

from __future__ import annotations

import re
import tempfile
from pathlib import Path
from typing import Any

import cv2
import h5py
import numpy as np

from rac_core.data.robonet.format import RobonetFormatError
from rac_core.data.robonet.hdf5 import _attr, _dataset, _group, _plain

_ENCODINGS = {"mp4": "mp4", "jpeg": "jpeg", "jpg": "jpeg"}
_IMAGE_FORMATS = ("RGB", "BGR")


def _read_video(path: Path, f: h5py.File, camera: int) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Camera ``camera``'s frames, RGB at the stored size, and what the file says about them."""
    env = _group(path, f, "env")
    ncam = _attr(path, env, "n_cams")
    if isinstance(ncam, bool) or not isinstance(ncam, int) or ncam < 1:
        raise RobonetFormatError(f"{path}: /env attribute 'n_cams' must be a positive integer, got {ncam!r}")
    if isinstance(camera, bool) or not isinstance(camera, (int, np.integer)) or not 0 <= camera < ncam:
        raise RobonetFormatError(f"{path}: camera {camera!r} out of range; the file has n_cams={ncam} (cameras 0..{ncam - 1})")
    encoding = _attr(path, env, "cam_encoding")
    if encoding not in _ENCODINGS:
        raise RobonetFormatError(f"{path}: /env attribute 'cam_encoding' is {encoding!r}; rac reads {sorted(_ENCODINGS)}")
    encoding = _ENCODINGS[encoding]
    group = _group(path, f, f"env/cam{camera}_video")
    if encoding == "mp4":
        frames, described = _mp4_frames(path, group)
    else:
        frames, described = _jpeg_frames(path, group)
    image_format = described.attrs.get("image_format")
    image_format = _plain(image_format) if image_format is not None else None
    if image_format not in _IMAGE_FORMATS:
        raise RobonetFormatError(f"{path}: {described.name} attribute 'image_format' is {image_format!r}, expected 'RGB' or 'BGR'")
    frame_dim = _frame_dim(path, described)
    for t, frame in enumerate(frames):
        if frame.shape[:2] != frame_dim:
            raise RobonetFormatError(
                f"{path}: {group.name} frame {t} decodes to {frame.shape[1]}x{frame.shape[0]} (W x H), "
                f"but attribute 'shape' says {frame_dim[1]}x{frame_dim[0]}"
            )
    # OpenCV decodes to BGR: reversing gives the pixels in the order they were stored, which is RGB
    # unless the file says it stored BGR.
    frames = [np.ascontiguousarray(frame[..., ::-1]) if image_format == "RGB" else frame for frame in frames]
    field_name = described.name if encoding == "mp4" else group.name
    return frames, {"ncam": ncam, "encoding": encoding, "image_format": image_format, "frame_dim": frame_dim, "field": field_name}


def _frame_dim(path: Path, dataset: h5py.Dataset) -> tuple[int, int]:
    shape = _attr(path, dataset, "shape")
    if not isinstance(shape, list) or len(shape) != 3 or shape[2] != 3 or min(shape) < 1:
        raise RobonetFormatError(f"{path}: {dataset.name} attribute 'shape' must be [H, W, 3], got {shape!r}")
    return int(shape[0]), int(shape[1])


def _encoded_bytes(path: Path, dataset: h5py.Dataset) -> bytes:
    """An encoded file stored as a uint8 [bytes] array (as RoboNet does) or as one opaque / bytes scalar."""
    data = dataset[()]
    if isinstance(data, np.ndarray) and data.dtype == np.uint8 and data.ndim == 1:
        return data.tobytes()
    if isinstance(data, (bytes, np.bytes_, np.void)):
        return bytes(data)
    shape = list(getattr(data, "shape", []))
    raise RobonetFormatError(f"{path}: {dataset.name} must hold encoded bytes (uint8 [N]), got dtype {dataset.dtype} shape {shape}")


def _mp4_frames(path: Path, group: h5py.Group) -> tuple[list[np.ndarray], h5py.Dataset]:
    dataset = _dataset(path, group, "frames")
    expected = _attr(path, dataset, "T")
    if isinstance(expected, bool) or not isinstance(expected, int) or expected < 1:
        raise RobonetFormatError(f"{path}: {dataset.name} attribute 'T' must be a positive integer, got {expected!r}")
    data = _encoded_bytes(path, dataset)
    frames = _decode_mp4(data, f"{path}: {dataset.name}")
    if len(frames) != expected:
        raise RobonetFormatError(
            f"{path}: {dataset.name} decodes to {len(frames)} frame(s), but its attribute T says {expected} (truncated video?)"
        )
    return frames, dataset


def _decode_mp4(data: bytes, where: str) -> list[np.ndarray]:
    """Every frame of an mp4 file's bytes (BGR, as OpenCV decodes), with OpenCV's FFmpeg backend.

    OpenCV reads videos from files, so the bytes go to a temporary file first.
    """
    if not data:
        raise RobonetFormatError(f"{where}: empty video (0 bytes)")
    with tempfile.TemporaryDirectory(prefix="rac-robonet-") as folder:
        video = Path(folder) / "video.mp4"
        video.write_bytes(data)
        capture = cv2.VideoCapture(str(video), cv2.CAP_FFMPEG)
        try:
            if not capture.isOpened():
                raise RobonetFormatError(
                    f"{where}: {len(data)} bytes that OpenCV's FFmpeg cannot decode as an mp4 video (truncated or corrupt?)"
                )
            frames = []
            while True:
                ok, frame = capture.read()
                if not ok:
                    break
                frames.append(frame)
        finally:
            capture.release()
    return frames


def _jpeg_frames(path: Path, group: h5py.Group) -> tuple[list[np.ndarray], h5py.Dataset]:
    count = sum(1 for name in group if re.fullmatch(r"frame\d+", name))
    if count == 0:
        raise RobonetFormatError(f"{path}: {group.name} has no frame0, frame1, ... datasets (cam_encoding says jpeg)")
    frames = []
    for t in range(count):
        dataset = _dataset(path, group, f"frame{t}")
        encoded = np.frombuffer(_encoded_bytes(path, dataset), dtype=np.uint8)
        image = cv2.imdecode(encoded, cv2.IMREAD_COLOR) if encoded.size else None
        if image is None:
            raise RobonetFormatError(f"{path}: {dataset.name} is not a decodable JPEG ({encoded.size} bytes)")
        frames.append(image)
    return frames, _dataset(path, group, "frame0")


def _resized(frames: list[np.ndarray], size: tuple[int, int] | None) -> np.ndarray:
    """uint8 [T, H, W, 3]: the frames, resized to ``size`` (W, H) with ``cv2.INTER_AREA`` when it differs."""
    if size is not None and frames[0].shape[:2] != (size[1], size[0]):
        frames = [cv2.resize(frame, size, interpolation=cv2.INTER_AREA) for frame in frames]
    return np.stack(frames).astype(np.uint8, copy=False)
