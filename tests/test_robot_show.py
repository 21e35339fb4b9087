"""`rac robot show`: the real command on installed robots, PNGs with the torch mask over MuJoCo's render."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from rac_core.cli import app
from rac_core.eval.robot_show import MUJOCO_EDGE, overlay

WIDTH, HEIGHT, SCALE = 64, 48, 6  # the default views' working size and upscaling
LINE = re.compile(r"^(\w+): IoU (\d+\.\d+) \(torch vs MuJoCo\), robot (\d+\.\d)% of pixels \(torch (\d+\.\d)%\)", re.MULTILINE)


def _read_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, f"{path} is not a readable image"
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


@pytest.mark.parametrize("kind", ["franka", "so101"])
def test_show_writes_overlays_and_prints_iou(kind: str, tmp_path: Path) -> None:
    out = tmp_path / "views"
    result = CliRunner().invoke(app, ["robot", "show", kind, "--out", str(out)])
    assert result.exit_code == 0, result.output

    lines = {m[1]: m for m in LINE.finditer(result.output)}
    assert sorted(lines) == ["front", "side"], f"expected one line per view, got:\n{result.output}"
    for view, match in lines.items():
        iou, share, torch_share = float(match[2]), float(match[3]), float(match[4])
        assert 0.0 <= iou <= 1.0, f"{view}: IoU {iou} outside [0, 1]"
        assert 0.0 < share < 100.0 and 0.0 < torch_share < 100.0, f"{view}: the robot should be partly in view: {match[0]}"

        image = _read_rgb(out / f"{view}.png")
        assert image.shape == (HEIGHT * SCALE, 2 * WIDTH * SCALE, 3), f"{view}.png has shape {image.shape}"
        plain, marked = image[:, : WIDTH * SCALE], image[:, WIDTH * SCALE :]
        assert plain.std() > 10, f"{view}.png: the MuJoCo render looks blank (std {plain.std():.1f})"
        outline = (marked == MUJOCO_EDGE).all(-1)
        assert outline.any(), f"{view}.png: no MuJoCo mask outline drawn"
        changed = (marked != plain).any(-1).mean()  # the torch fill and the outline
        assert 0.01 < changed < 0.9, f"{view}.png: {changed:.1%} of the overlay differs from the plain render"


def test_unknown_kind_is_one_line_error(tmp_path: Path) -> None:
    out = tmp_path / "views"
    result = CliRunner().invoke(app, ["robot", "show", "no_such_robot", "--out", str(out)])
    assert result.exit_code == 1, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "no_such_robot" in errors[0] and "franka" in errors[0], result.output
    assert "Traceback" not in result.output
    assert not out.exists()


def test_overlay_fills_torch_mask_and_outlines_mujoco_mask() -> None:
    image = np.full((4, 5, 3), 100, np.uint8)
    ours = np.zeros((4, 5), bool)
    ours[1:3, 1:3] = True
    truth = np.zeros((4, 5), bool)
    truth[1:3, 2:4] = True
    picture = overlay(image, ours, truth, scale=3)
    assert picture.shape == (12, 30, 3)
    plain, marked = picture[:, :15], picture[:, 15:]
    assert (plain == 100).all(), "the left panel is the image alone"
    outline = (marked == MUJOCO_EDGE).all(-1)
    assert outline[3:9, 6:12].any() and not outline[:, :6].any(), "the outline lies inside MuJoCo's mask only"
    assert (marked[4, 4] != 100).any() and not outline[4, 4], "a torch-only pixel is filled, not outlined"
    assert (marked[0, 0] == 100).all(), "pixels in neither mask are untouched"
