"""Camera geometry, camera files, and agreement with what MuJoCo actually renders."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless rendering

import mujoco
import numpy as np
import pytest
import torch

from rac_core.camera import Camera, CameraFileError

SPHERE_RADIUS = 0.012
FLOOR_Z = -0.03
# Sphere centres spread over a tabletop workspace, metres.
SPHERES = np.array(
    [
        [0.0, 0.0, 0.0],
        [0.12, 0.1, 0.02],
        [-0.12, 0.11, 0.1],
        [0.1, -0.12, 0.14],
        [-0.1, -0.1, 0.05],
        [0.02, 0.13, 0.12],
        [-0.14, 0.04, 0.0],
        [0.13, -0.02, 0.08],
    ]
)


def look_at_camera(width: int = 320, height: int = 240) -> Camera:
    return Camera.look_at("front", (0.55, -0.3, 0.42), (0.0, 0.0, 0.05), fovy_deg=45.0, width=width, height=height)


def off_centre_camera() -> Camera:
    """Non-square pixels and a principal point well away from the image centre (320 x 240)."""
    K = np.array([[300.0, 0.0, 171.3], [0.0, 318.4, 112.6], [0.0, 0.0, 1.0]])
    return dataclasses.replace(look_at_camera(), name="side", K=K)


def scene_xml(camera: Camera) -> str:
    attributes = " ".join(f'{k}="{v}"' for k, v in camera.mujoco_camera_attributes().items())
    spheres = "".join(
        f'<geom name="s{i}" type="sphere" size="{SPHERE_RADIUS}" pos="{x} {y} {z}" rgba="1 0.2 0.2 1"/>'
        for i, (x, y, z) in enumerate(SPHERES)
    )
    return f"""
    <mujoco>
      <visual><global offwidth="320" offheight="240"/><quality shadowsize="0"/></visual>
      <worldbody>
        <light pos="0 0 2" dir="0 0 -1"/>
        <geom name="floor" type="plane" size="2 2 0.1" pos="0 0 {FLOOR_Z}" rgba="0.3 0.3 0.3 1"/>
        {spheres}
        <camera {attributes}/>
      </worldbody>
    </mujoco>"""


def render(camera: Camera, width: int, height: int) -> tuple[np.ndarray, np.ndarray, mujoco.MjModel, mujoco.MjData]:
    """Segmentation (geom id per pixel, -1 for background) and depth images of the test scene."""
    model = mujoco.MjModel.from_xml_string(scene_xml(camera))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, height, width) as renderer:
        renderer.update_scene(data, camera.name)
        renderer.enable_segmentation_rendering()
        segmentation = renderer.render()[..., 0].copy()
        renderer.enable_depth_rendering()
        depth = renderer.render().copy()
    return segmentation, depth, model, data


def sphere_centroids(segmentation: np.ndarray, model: mujoco.MjModel) -> np.ndarray:
    """[S, 2] (u, v) centroid of each sphere's pixels."""
    centroids = []
    for i in range(len(SPHERES)):
        rows, cols = np.nonzero(segmentation == model.geom(f"s{i}").id)
        assert len(rows) > 0, f"sphere {i} is not visible"
        centroids.append((cols.mean(), rows.mean()))
    return np.array(centroids)


def sphere_image_centres(camera: Camera) -> np.ndarray:
    """[S, 2] exact centres of the ellipses the spheres project to (a sphere's image centre is not the
    projection of its centre under perspective)."""
    centres = []
    K_inv = np.linalg.inv(camera.K)
    for centre in SPHERES:
        c = camera.world_to_camera[:3, :3] @ centre + camera.world_to_camera[:3, 3]
        # Rays x inside the tangent cone satisfy (x.c)^2 >= |x|^2 (|c|^2 - r^2).
        cone = np.outer(c, c) - (c @ c - SPHERE_RADIUS**2) * np.eye(3)
        conic = K_inv.T @ cone @ K_inv
        centres.append(-np.linalg.solve(conic[:2, :2], conic[:2, 2]))
    return np.array(centres)


RENDERS = [(kind, size) for kind in ("look_at", "off_centre") for size in ((320, 240), (64, 48))]


@pytest.fixture(scope="module", params=RENDERS, ids=str)
def rendered(request: pytest.FixtureRequest) -> dict:
    """The scene rendered at 320 x 240 or 64 x 48 through a camera placed at 320 x 240, and the camera
    expected for the rendered size."""
    kind, (width, height) = request.param
    placed = look_at_camera() if kind == "look_at" else off_centre_camera()
    segmentation, depth, model, data = render(placed, width, height)
    return {
        "camera": placed.with_resolution(width, height),
        "segmentation": segmentation,
        "depth": depth,
        "model": model,
        "data": data,
    }


# ---------------------------------------------------------------- agreement with MuJoCo rendering


def test_rendered_sphere_centroids_land_on_projected_points(rendered: dict) -> None:
    camera = rendered["camera"]
    centroids = sphere_centroids(rendered["segmentation"], rendered["model"])
    projected, depth = camera.project(torch.as_tensor(SPHERES))
    assert (depth > 0).all()
    if camera.width == 320:
        assert np.abs(centroids - projected.numpy()).max() < 0.5
        # Against the exact image of each sphere only pixel sampling is left.
        assert np.abs(centroids - sphere_image_centres(camera)).max() < 0.15
    else:  # spheres cover 2 to 6 pixels here
        assert np.abs(centroids - projected.numpy()).max() < 0.4


def test_from_mujoco_matches_the_rendered_camera(rendered: dict) -> None:
    camera = rendered["camera"]
    recovered = Camera.from_mujoco(rendered["model"], rendered["data"], camera.name, camera.width, camera.height)
    assert recovered.name == camera.name
    np.testing.assert_allclose(recovered.world_to_camera, camera.world_to_camera, rtol=0, atol=1e-12)
    # fovy cameras are exact; sensor intrinsics pass through MuJoCo's float32 storage.
    np.testing.assert_allclose(recovered.K, camera.K, rtol=2e-7, atol=1e-9 if camera.name == "front" else 1e-5)


def test_rendered_depth_is_camera_z(rendered: dict) -> None:
    camera, depth, segmentation = rendered["camera"], rendered["depth"], rendered["segmentation"]
    rows, cols = np.nonzero(segmentation == rendered["model"].geom("floor").id)
    pixels = np.stack([cols, rows], axis=-1).astype(np.float64)
    points = camera.backproject(pixels, depth[rows, cols])
    # Every floor pixel lifted with its rendered depth lands on the floor plane (a principal point off by
    # half a pixel would miss it by millimetres) ...
    assert np.abs(points[:, 2] - FLOOR_Z).max() < 1e-5
    # ... and projecting it back gives the rendered depth.
    _, z = camera.project(points)
    np.testing.assert_allclose(z, depth[rows, cols], atol=1e-6)
    if camera.width == 320:
        # Each sphere's nearest rendered depth is its centre's camera z minus the radius (up to the
        # tessellation of MuJoCo's sphere mesh, about 0.1 mm here).
        _, centre_z = camera.project(SPHERES)
        for i, z_centre in enumerate(centre_z):
            nearest = depth[segmentation == rendered["model"].geom(f"s{i}").id].min()
            assert abs(nearest - (z_centre - SPHERE_RADIUS)) < 2e-4


# ---------------------------------------------------------------- MuJoCo round trips


@pytest.mark.parametrize("make_camera", [look_at_camera, off_centre_camera])
def test_mjcf_round_trip(make_camera) -> None:
    camera = make_camera()
    model = mujoco.MjModel.from_xml_string(scene_xml(camera))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    back = Camera.from_mujoco(model, data, 0, camera.width, camera.height)
    assert np.abs(back.world_to_camera - camera.world_to_camera).max() < 1e-9
    assert np.abs(back.center - camera.center).max() < 1e-9
    if make_camera is look_at_camera:
        assert "fovy" in camera.mujoco_camera_attributes()
        assert np.abs(back.K - camera.K).max() < 1e-9
    else:
        assert "focal" in camera.mujoco_camera_attributes()
        assert np.abs(back.K - camera.K).max() < 1e-7 * np.abs(camera.K).max()


@pytest.mark.parametrize("make_camera", [look_at_camera, off_centre_camera])
def test_spec_round_trip(make_camera) -> None:
    camera = make_camera()
    spec = mujoco.MjSpec()
    camera.add_to_spec(spec.worldbody)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    back = Camera.from_mujoco(model, data, camera.name, camera.width, camera.height)
    assert np.abs(back.world_to_camera - camera.world_to_camera).max() < 1e-9
    tolerance = 1e-9 if make_camera is look_at_camera else 1e-7 * np.abs(camera.K).max()
    assert np.abs(back.K - camera.K).max() < tolerance


def test_mujoco_conversion_errors() -> None:
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><camera name="ortho" projection="orthographic" fovy="1"/></worldbody></mujoco>'
    )
    data = mujoco.MjData(model)
    with pytest.raises(ValueError, match="no camera named 'top'.*'ortho'"):
        Camera.from_mujoco(model, data, "top", 64, 48)
    with pytest.raises(ValueError, match="index 3 out of range"):
        Camera.from_mujoco(model, data, 3, 64, 48)
    with pytest.raises(ValueError, match="not a perspective camera"):
        Camera.from_mujoco(model, data, "ortho", 64, 48)
    skew = np.array([[300.0, 2.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])
    skewed = dataclasses.replace(look_at_camera(), K=skew)
    with pytest.raises(ValueError, match="skew"):
        skewed.mujoco_camera_attributes()


# ---------------------------------------------------------------- geometry


def test_project_backproject_inverse_torch_and_numpy() -> None:
    camera = off_centre_camera()
    points = torch.rand(4, 5, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) * 0.3 - 0.15
    pixels, depth = camera.project(points)
    assert pixels.shape == (4, 5, 2) and depth.shape == (4, 5) and pixels.dtype == torch.float64
    torch.testing.assert_close(camera.backproject(pixels, depth), points, rtol=0, atol=1e-12)

    pixels_np, depth_np = camera.project(points.numpy())
    assert isinstance(pixels_np, np.ndarray) and isinstance(depth_np, np.ndarray)
    np.testing.assert_allclose(pixels_np, pixels.numpy(), atol=1e-12)
    np.testing.assert_allclose(camera.backproject(pixels_np, depth_np), points.numpy(), atol=1e-12)

    pixels32, _ = camera.project(points.float())
    assert pixels32.dtype == torch.float32
    torch.testing.assert_close(pixels32.double(), pixels, rtol=0, atol=1e-3)


def test_project_is_differentiable() -> None:
    points = torch.tensor([[0.05, -0.02, 0.1]], dtype=torch.float64, requires_grad=True)
    pixels, _ = look_at_camera().project(points)
    pixels.sum().backward()
    assert points.grad is not None and torch.isfinite(points.grad).all()


def test_look_at_points_at_the_target_and_the_principal_point() -> None:
    camera = look_at_camera()
    pixel, depth = camera.project(np.array([0.0, 0.0, 0.05]))
    np.testing.assert_allclose(pixel, [159.5, 119.5], atol=1e-9)
    np.testing.assert_allclose(depth, np.linalg.norm(np.array([0.55, -0.3, 0.42]) - [0.0, 0.0, 0.05]))
    np.testing.assert_allclose(camera.center, [0.55, -0.3, 0.42], atol=1e-12)


def test_with_resolution_scales_about_pixel_edges() -> None:
    camera = off_centre_camera()
    small = camera.with_resolution(64, 60)
    points = torch.as_tensor(SPHERES)
    big_pixels, big_depth = camera.project(points)
    small_pixels, small_depth = small.project(points)
    scale = torch.tensor([64 / 320, 60 / 240], dtype=torch.float64)
    torch.testing.assert_close(small_pixels, (big_pixels + 0.5) * scale - 0.5)
    torch.testing.assert_close(small_depth, big_depth)
    assert camera.with_resolution(320, 240) is camera
    # A centred camera stays centred.
    np.testing.assert_allclose(look_at_camera().with_resolution(64, 48).K[:2, 2], [31.5, 23.5])


def test_constructor_rejects_invalid_cameras() -> None:
    camera = look_at_camera()
    with pytest.raises(ValueError, match="not a proper rotation"):
        dataclasses.replace(camera, world_to_camera=np.diag([1.0, 1.0, 2.0, 1.0]))
    with pytest.raises(ValueError, match="not a proper rotation"):
        dataclasses.replace(camera, world_to_camera=np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="fx, fy > 0"):
        dataclasses.replace(camera, K=np.diag([300.0, -300.0, 1.0]))
    with pytest.raises(ValueError, match="width must be a positive integer"):
        dataclasses.replace(camera, width=0)


# ---------------------------------------------------------------- camera files


def test_save_load_round_trip_is_exact(tmp_path) -> None:
    camera = dataclasses.replace(off_centre_camera(), metadata={"rmse_px": 0.71, "source": "front.csv"})
    path = tmp_path / "cameras" / "side.json"
    camera.save(path)
    loaded = Camera.load(path)
    assert (loaded.name, loaded.width, loaded.height) == ("side", 320, 240)
    assert np.array_equal(loaded.K, camera.K) and np.array_equal(loaded.world_to_camera, camera.world_to_camera)
    assert loaded.metadata == {"rmse_px": 0.71, "source": "front.csv"}
    # Overwriting leaves just the file, no temporary siblings.
    dataclasses.replace(camera, name="side2").save(path)
    assert Camera.load(path).name == "side2"
    assert [p.name for p in path.parent.iterdir()] == ["side.json"]


def test_save_rejects_unserialisable_metadata(tmp_path) -> None:
    camera = dataclasses.replace(look_at_camera(), metadata={"when": object()})
    with pytest.raises(ValueError, match="metadata must be JSON-serialisable"):
        camera.save(tmp_path / "front.json")
    assert not any(tmp_path.iterdir())


def _write_camera_file(tmp_path: Path, **changes) -> Path:
    data = look_at_camera().to_dict()
    data.update(changes)
    for key in [k for k, v in changes.items() if v is None]:
        del data[key]
    path = tmp_path / "cameras" / "front.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"K": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]}, "field 'K' must be a 3x3 matrix, got 2x3"),
        ({"K": None}, "missing field 'K'"),
        ({"K": [[1, 0, 0], [0, 1], [0, 0, 1]]}, "field 'K' must be a 3x3 matrix of numbers"),
        ({"K": "identity"}, "field 'K' must be a 3x3 matrix of numbers, got 'identity'"),
        ({"K": [1.0, 0.0, 0.0]}, "field 'K' must be a 3x3 matrix, got shape (3,)"),
        ({"world_to_camera": np.eye(3).tolist()}, "field 'world_to_camera' must be a 4x4 matrix, got 3x3"),
        ({"world_to_camera": np.diag([1.0, 2.0, 1.0, 1.0]).tolist()}, "proper rotation"),
        ({"width": 64.5}, "field 'width' must be a positive integer, got 64.5"),
        ({"height": None}, "missing field 'height'"),
        ({"name": ""}, "field 'name' must be a non-empty string"),
        ({"metadata": [1, 2]}, "field 'metadata' must be a JSON object"),
        ({"k": np.eye(3).tolist()}, "unknown field(s) ['k']"),
    ],
)
def test_load_names_the_file_and_the_bad_field(tmp_path, changes: dict, message: str) -> None:
    path = _write_camera_file(tmp_path, **changes)
    with pytest.raises(CameraFileError) as error:
        Camera.load(path)
    assert str(error.value).startswith(f"{path}: ")
    assert message in str(error.value), str(error.value)


def test_load_reports_missing_and_malformed_files(tmp_path) -> None:
    with pytest.raises(CameraFileError, match="no such file"):
        Camera.load(tmp_path / "absent.json")
    path = tmp_path / "broken.json"
    path.write_text('{"name": "front",\n "K": [1, 2,]}')
    with pytest.raises(CameraFileError, match=r"broken.json: invalid JSON at line 2"):
        Camera.load(path)
    path.write_text("[1, 2, 3]")
    with pytest.raises(CameraFileError, match="expected a JSON object"):
        Camera.load(path)
