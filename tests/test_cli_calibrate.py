"""`rac calibrate` end to end on synthetic annotations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from rac_core.camera import Camera
from rac_core.cli import app


def test_calibrate_writes_camera_and_reports_errors(tmp_path: Path) -> None:
    truth = Camera.look_at("front", (0.6, 0.2, 0.45), (0.0, 0.0, 0.05), 50.0, 640, 480)
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.15, -0.15, 0.0], [0.15, 0.15, 0.15], size=(12, 3))
    pixels, _ = truth.project(points)
    pixels = pixels + rng.normal(0.0, 0.5, size=pixels.shape)
    csv = tmp_path / "points.csv"
    csv.write_text("x,y,z,u,v\n" + "".join(f"{p[0]},{p[1]},{p[2]},{u},{v}\n" for p, (u, v) in zip(points, pixels)))
    intr = tmp_path / "intrinsics.json"
    intr.write_text(json.dumps({"K": truth.K.tolist(), "width": 640, "height": 480}))
    out = tmp_path / "front.json"

    result = CliRunner().invoke(app, ["calibrate", str(csv), "--intrinsics", str(intr), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "reprojection RMSE" in result.output
    assert np.linalg.norm(Camera.load(out).center - truth.center) < 0.01

    csv.write_text("x,y,z,u,v\n" + "".join(f"{p[0]},{p[1]},{p[2]},{u},{v}\n" for p, (u, v) in zip(points[:4], pixels[:4])))
    result = CliRunner().invoke(app, ["calibrate", str(csv), "--intrinsics", str(intr), "--out", str(tmp_path / "x.json")])
    assert result.exit_code == 1
    assert "calibration failed" in result.output and "6" in result.output
    assert not (tmp_path / "x.json").exists()
