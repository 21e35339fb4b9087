"""Extrinsic calibration from 3D end-effector positions and annotated pixels."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from rac_core.calibration import (
    CalibrationError,
    calibrate_extrinsics,
    load_correspondences,
    load_intrinsics,
    run_calibration,
)
from rac_core.camera import Camera

WIDTH, HEIGHT = 640, 480
WORKSPACE_LOW = np.array([-0.15, -0.15, 0.0])
WORKSPACE_HIGH = np.array([0.15, 0.15, 0.15])
# About 0.6 m from the workspace centre, looking down at it.
TRUE_CAMERA = Camera.look_at("front", (0.45, -0.3, 0.35), (0.0, 0.0, 0.075), fovy_deg=50.0, width=WIDTH, height=HEIGHT)
SEEDS = range(20)


def rotation_error_deg(a: Camera, b: Camera) -> float:
    R = a.world_to_camera[:3, :3] @ b.world_to_camera[:3, :3].T
    return math.degrees(math.acos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def synthetic_pairs(seed: int, n: int, noise_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    points = rng.uniform(WORKSPACE_LOW, WORKSPACE_HIGH, size=(n, 3))
    pixels, _ = TRUE_CAMERA.project(points)
    return points, pixels + rng.normal(0.0, noise_px, size=pixels.shape)


def calibrate(points: np.ndarray, pixels: np.ndarray):
    return calibrate_extrinsics(points, pixels, TRUE_CAMERA.K, WIDTH, HEIGHT, name="front")


# ---------------------------------------------------------------- accuracy


@pytest.mark.parametrize("n", [6, 10, 30])
def test_recovers_the_camera_from_noisy_annotations(n: int) -> None:
    centre_cm, rotation_deg, squared_rmse = [], [], []
    for seed in SEEDS:
        result = calibrate(*synthetic_pairs(seed, n))
        centre_cm.append(100 * np.linalg.norm(result.camera.center - TRUE_CAMERA.center))
        rotation_deg.append(rotation_error_deg(result.camera, TRUE_CAMERA))
        squared_rmse.append(result.rmse_px**2)
        assert result.residuals_px.shape == (n,)
        assert result.camera.metadata["pairs"] == n
    # Typical accuracy: within 1 cm and 1 degree ...
    assert np.median(centre_cm) < 1.0 and np.median(rotation_deg) < 1.0
    # ... at every seed with a few dozen pairs; with 6 to 10 pairs and 1 px noise an unlucky draw of points
    # is only good to a few centimetres (about 5 % of draws exceed 1 cm at N = 6).
    worst = 1.0 if n >= 30 else 3.0
    assert max(centre_cm) < worst and max(rotation_deg) < worst
    # Residuals match the noise: least squares over 2N residuals with 6 pose parameters leaves
    # E[N * rmse^2] = (2N - 6) sigma^2; the mean over seeds must lie within 3 standard deviations.
    dof = 2 * n - 6
    assert abs(np.mean(squared_rmse) - dof / n) < 3 * math.sqrt(2 * dof) / n / math.sqrt(len(SEEDS))


@pytest.mark.parametrize("n", [6, 30])
def test_pose_minimises_the_reprojection_error(n: int) -> None:
    points, pixels = synthetic_pairs(seed=2, n=n)
    result = calibrate(points, pixels)
    rvec = cv2.Rodrigues(result.camera.world_to_camera[:3, :3])[0].ravel()
    pose = np.concatenate([rvec, result.camera.world_to_camera[:3, 3]])

    def squared_error(x: np.ndarray) -> float:
        world_to_camera = np.eye(4)
        world_to_camera[:3, :3] = cv2.Rodrigues(x[:3])[0]
        world_to_camera[:3, 3] = x[3:]
        projected, _ = dataclasses.replace(result.camera, world_to_camera=world_to_camera).project(points)
        return float(((projected - pixels) ** 2).sum())

    step = 1e-7
    gradient = [(squared_error(pose + e) - squared_error(pose - e)) / (2 * step) for e in np.eye(6) * step]
    # The PnP solution alone (before Levenberg-Marquardt) has gradients of a few hundred px^2 per unit.
    assert np.linalg.norm(gradient) < 1.0
    assert squared_error(pose) == pytest.approx(n * result.rmse_px**2)


@pytest.mark.parametrize("planar", [False, True])
def test_noise_free_pairs_give_the_exact_camera(planar: bool) -> None:
    points, _ = synthetic_pairs(seed=1, n=6)
    if planar:  # e.g. pushing at a fixed height: coplanar points are fine for PnP
        points[:, 2] = 0.02
    pixels, _ = TRUE_CAMERA.project(points)
    result = calibrate(points, pixels)
    np.testing.assert_allclose(result.camera.world_to_camera, TRUE_CAMERA.world_to_camera, atol=1e-9)
    assert result.rmse_px < 1e-6
    assert result.camera.name == "front" and np.array_equal(result.camera.K, TRUE_CAMERA.K)


# ---------------------------------------------------------------- degenerate input


def _clean_pairs(n: int = 10) -> tuple[np.ndarray, np.ndarray]:
    return synthetic_pairs(seed=3, n=n, noise_px=0.0)


def test_too_few_pairs() -> None:
    with pytest.raises(CalibrationError, match="need at least 6 point/pixel pairs, got 5"):
        calibrate(*_clean_pairs(5))


def test_mismatched_lengths() -> None:
    points, pixels = _clean_pairs()
    with pytest.raises(CalibrationError, match="got 10 3D points but 9 pixels"):
        calibrate(points, pixels[:9])
    with pytest.raises(CalibrationError, match=r"pixels must be an \[N, 2\] array, got shape \(10, 3\)"):
        calibrate(points, points)


@pytest.mark.parametrize(("array", "row", "value"), [("points", 4, np.nan), ("pixels", 7, np.inf)])
def test_non_finite_values_name_the_row(array: str, row: int, value: float) -> None:
    points, pixels = _clean_pairs()
    (points if array == "points" else pixels)[row, 1] = value
    what = "3D point" if array == "points" else "pixel"
    with pytest.raises(CalibrationError, match=rf"^row {row}: {what} \[.*{value}.*\] is not finite"):
        calibrate(points, pixels)


def test_collinear_and_nearly_collinear_points() -> None:
    rng = np.random.default_rng(0)
    t = rng.uniform(-1.0, 1.0, size=(12, 1))
    line = np.array([0.0, 0.0, 0.05]) + t * np.array([0.15, 0.1, 0.05])
    for points in (line, line + rng.normal(0.0, 0.0005, size=line.shape)):
        pixels, _ = TRUE_CAMERA.project(points)
        with pytest.raises(CalibrationError, match="nearly\\) collinear"):
            calibrate(points, pixels)
    with pytest.raises(CalibrationError, match="all 3D points coincide"):
        calibrate(np.zeros((8, 3)), np.full((8, 2), 100.0))
    # A 2 cm wide band along the same line is enough.
    band = line + rng.normal(0.0, 0.02, size=line.shape)
    assert calibrate(band, TRUE_CAMERA.project(band)[0]).rmse_px < 1e-6


def test_pixels_outside_the_image() -> None:
    points, pixels = _clean_pairs()
    # Annotated at twice the resolution the intrinsics are for.
    with pytest.raises(CalibrationError, match=r"row \d: pixel \(u=.*\) lies outside the 640x480 image"):
        calibrate(points, pixels * 2)
    # Up to a pixel beyond the edges is accepted (tools that count from pixel edges).
    pixels[0] = [-1.4, HEIGHT + 0.4]
    calibrate(points, pixels)


def test_points_behind_the_camera() -> None:
    # Two points behind the true camera (their naive projection still lands inside the image), as happens
    # when points and pixels come from mismatched frames.
    points, _ = _clean_pairs(8)
    eye = TRUE_CAMERA.center
    backwards = eye - TRUE_CAMERA.world_to_camera[2, :3] * 0.3
    points = np.vstack([points, backwards + [0.02, 0.01, 0.0], backwards - [0.01, 0.03, 0.02]])
    camera_points = points @ TRUE_CAMERA.world_to_camera[:3, :3].T + TRUE_CAMERA.world_to_camera[:3, 3]
    uv = camera_points @ TRUE_CAMERA.K.T
    pixels = uv[:, :2] / uv[:, 2:]
    assert (camera_points[8:, 2] < 0).all()
    with pytest.raises(CalibrationError, match=r"has 2 of the 10 points behind it \(row 8, row 9\)"):
        calibrate(points, pixels)


def test_invalid_intrinsics() -> None:
    points, pixels = _clean_pairs()
    with pytest.raises(CalibrationError, match="skew"):
        calibrate_extrinsics(points, pixels, TRUE_CAMERA.K + [[0, 1, 0], [0, 0, 0], [0, 0, 0]], WIDTH, HEIGHT)
    with pytest.raises(CalibrationError, match="fx, fy > 0"):
        calibrate_extrinsics(points, pixels, np.diag([-500.0, 500.0, 1.0]), WIDTH, HEIGHT)
    with pytest.raises(CalibrationError, match="image width must be a positive integer"):
        calibrate_extrinsics(points, pixels, TRUE_CAMERA.K, 0, HEIGHT)


# ---------------------------------------------------------------- files


def write_csv(path: Path, points: np.ndarray, pixels: np.ndarray) -> None:
    rows = [",".join([f"f{i}"] + [repr(float(v)) for v in (*p, *q)]) for i, (p, q) in enumerate(zip(points, pixels))]
    lines = ["frame,x,y,z,u,v"] + rows
    path.write_text("\n".join(lines) + "\n")


def write_json(path: Path, points: np.ndarray, pixels: np.ndarray) -> None:
    pairs = enumerate(zip(points, pixels))
    entries = [{"position": p.tolist(), "pixel": q.tolist(), "image": f"f{i}.png"} for i, (p, q) in pairs]
    path.write_text(json.dumps(entries))


@pytest.fixture
def intrinsics_file(tmp_path: Path) -> Path:
    path = tmp_path / "intrinsics.json"
    path.write_text(json.dumps({"K": TRUE_CAMERA.K.tolist(), "width": WIDTH, "height": HEIGHT}))
    return path


@pytest.mark.parametrize("write", [write_csv, write_json])
def test_run_calibration_round_trip(tmp_path: Path, intrinsics_file: Path, write) -> None:
    points, pixels = synthetic_pairs(seed=5, n=30)
    correspondences = tmp_path / ("pairs.csv" if write is write_csv else "pairs.json")
    write(correspondences, points, pixels)
    loaded_points, loaded_pixels = load_correspondences(correspondences)
    assert np.array_equal(loaded_points, points) and np.array_equal(loaded_pixels, pixels)

    out = tmp_path / "cameras" / "front.json"
    result = run_calibration(correspondences, intrinsics_file, out)
    camera = Camera.load(out)
    assert camera.name == "front" and (camera.width, camera.height) == (WIDTH, HEIGHT)
    np.testing.assert_array_equal(camera.world_to_camera, result.camera.world_to_camera)
    assert np.linalg.norm(camera.center - TRUE_CAMERA.center) < 0.01
    assert camera.metadata["rmse_px"] == pytest.approx(result.rmse_px)
    assert camera.metadata["source"] == {"correspondences": str(correspondences), "intrinsics": str(intrinsics_file)}

    # A camera file serves as intrinsics too, and the name can be given.
    again = run_calibration(correspondences, out, tmp_path / "other.json", name="side")
    assert Camera.load(tmp_path / "other.json").name == "side"
    np.testing.assert_allclose(again.camera.world_to_camera, camera.world_to_camera, atol=1e-9)


def test_run_calibration_errors_name_the_file_and_line(tmp_path: Path, intrinsics_file: Path) -> None:
    points, pixels = _clean_pairs()
    pixels[3] = [2000.0, 10.0]
    csv_path = tmp_path / "pairs.csv"
    write_csv(csv_path, points, pixels)
    with pytest.raises(CalibrationError, match=rf"^{csv_path}: line 5: pixel \(u=2000, v=10\) lies outside"):
        run_calibration(csv_path, intrinsics_file, tmp_path / "front.json")
    write_csv(csv_path, points[:4], pixels[:4])
    with pytest.raises(CalibrationError, match=rf"^{csv_path}: need at least 6"):
        run_calibration(csv_path, intrinsics_file, tmp_path / "front.json")
    assert not (tmp_path / "front.json").exists()
    write_csv(csv_path, points, _clean_pairs()[1])
    blocked = tmp_path / "pairs.csv" / "front.json"  # its folder is a file
    with pytest.raises(CalibrationError, match=rf"^{blocked}: cannot write the camera file"):
        run_calibration(csv_path, intrinsics_file, blocked)


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("a.csv", "x,y,z,u\n0,0,0,1\n", "header must contain columns x,y,z,u,v; missing v"),
        ("a.csv", "x,y,z,u,v\n0,0,0,1,2\n0,0,abc,1,2\n", "line 3: column 'z': 'abc' is not a number"),
        ("a.csv", "x,y,z,u,v\n0,0,0,1\n", "line 2: column 'v' has no number"),
        ("a.csv", "x,y,z,u,v\n0,0,0,1,nan\n", "line 2: column 'v': 'nan' is not finite"),
        ("a.json", '{"position": [0, 0, 0]}', "expected a JSON list"),
        ("a.json", '[{"position": [0, 0], "pixel": [1, 2]}]', "entry 0: field 'position' must be a list of 3 numbers"),
        ("a.json", '[{"position": [0, 0, 0], "pixel": [1, "x"]}]', "entry 0: field 'pixel': 'x' is not a number"),
        ("a.json", '[{"position": [0, 0, 0], "pixel": [1, NaN]}]', "entry 0: field 'pixel': nan is not finite"),
        ("a.json", "[{]", "invalid JSON at line 1"),
        ("a.txt", "", "unsupported correspondences format '.txt'; use .csv or .json"),
    ],
)
def test_correspondence_file_errors(tmp_path: Path, name: str, text: str, message: str) -> None:
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(CalibrationError) as error:
        load_correspondences(path)
    assert str(error.value).startswith(str(path)) and message in str(error.value), str(error.value)


def test_missing_files(tmp_path: Path, intrinsics_file: Path) -> None:
    with pytest.raises(CalibrationError, match="absent.csv: no such file"):
        load_correspondences(tmp_path / "absent.csv")
    with pytest.raises(CalibrationError, match="absent.json: no such file"):
        load_intrinsics(tmp_path / "absent.json")


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"K": [[500, 0, 320], [0, 500, 240]], "width": 640, "height": 480}, "field 'K' must be a 3x3 matrix, got 2x3"),
        ({"K": np.eye(3).tolist(), "height": 480}, "missing field 'width'"),
        ([1, 2], "expected a JSON object"),
        ({"K": [[500, 0, 320], [0, 500, 240], [0, 0, 2]], "width": 640, "height": 480}, "K must look like"),
        ({"K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]], "width": 0, "height": 480}, "must be a positive integer"),
    ],
)
def test_intrinsics_file_errors(tmp_path: Path, data, message: str) -> None:
    path = tmp_path / "intrinsics.json"
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationError) as error:
        load_intrinsics(path)
    assert str(error.value).startswith(f"{path}: ") and message in str(error.value), str(error.value)


def test_load_intrinsics_reads_both_layouts(tmp_path: Path, intrinsics_file: Path) -> None:
    K, width, height = load_intrinsics(intrinsics_file)
    assert np.array_equal(K, TRUE_CAMERA.K) and (width, height) == (WIDTH, HEIGHT)
    TRUE_CAMERA.save(tmp_path / "front.json")
    assert np.array_equal(load_intrinsics(tmp_path / "front.json").K, TRUE_CAMERA.K)
