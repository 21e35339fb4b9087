"""OpenCVCamera on a short video the test writes itself (never a real device)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from rac_core.camera import Camera
from rac_core.hardware import CameraError, OpenCVCamera

# RGB colours of the test video's frames: red, green, blue.
COLOURS = [(220, 30, 30), (30, 220, 30), (30, 30, 220)]


def calibration(width: int = 160, height: int = 120) -> Camera:
    return Camera.look_at("front", (0.32, 0.22, 0.38), (-0.04, 0.0, 0.03), 55.0, width, height)


def write_video(path: Path, width: int = 160, height: int = 120) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (width, height))
    assert writer.isOpened(), "this OpenCV build cannot write MJPG"
    for rgb in COLOURS:
        frame = np.zeros((height, width, 3), np.uint8)
        frame[:] = rgb[::-1]  # OpenCV writes BGR
        frame[: height // 2, : width // 2] = 0  # a dark quadrant, to see the image is not flipped
        writer.write(frame)
    writer.release()
    return path


def test_reads_rgb_frames_resized_to_the_planning_size(tmp_path: Path) -> None:
    video = write_video(tmp_path / "clip.avi")
    with OpenCVCamera(video, 64, 48, calibration()) as camera:
        assert (camera.calibration.width, camera.calibration.height) == (64, 48)
        np.testing.assert_allclose(camera.calibration.K, calibration().with_resolution(64, 48).K)
        for rgb in COLOURS:
            frame = camera.read()
            assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
            np.testing.assert_allclose(frame[36, 48], rgb, atol=12)  # RGB order, after MJPG
            assert frame[6, 8].max() < 20  # the dark quadrant is top left
        with pytest.raises(CameraError, match=r"clip.avi'?: no frame could be read"):
            camera.read()
    with pytest.raises(CameraError, match="is closed"):
        camera.read()
    camera.close()  # idempotent


def test_missing_and_unreadable_sources_are_named(tmp_path: Path) -> None:
    with pytest.raises(CameraError, match=r"nothing.avi'?: no such file"):
        OpenCVCamera(tmp_path / "nothing.avi", 64, 48, calibration())
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"not a video at all")
    with pytest.raises(CameraError, match=r"junk.avi'? cannot be opened"):
        OpenCVCamera(junk, 64, 48, calibration())
    with pytest.raises(ValueError, match="width must be a positive integer"):
        OpenCVCamera(junk, 0, 48, calibration())
    with pytest.raises(ValueError, match="source must be a device index >= 0"):
        OpenCVCamera(-1, 64, 48, calibration())


def test_a_calibration_of_another_aspect_ratio_is_refused(tmp_path: Path) -> None:
    video = write_video(tmp_path / "wide.avi", width=192, height=108)
    with OpenCVCamera(video, 64, 48, calibration()) as camera:
        with pytest.raises(CameraError, match=r"delivers 192x108 frames but its calibration 'front' is for 160x120 images"):
            camera.read()
