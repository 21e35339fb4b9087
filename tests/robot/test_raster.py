"""The triangle rasteriser behind the torch robot masks: exact against a brute-force reference and the
simulator's data masks, its compiled and torch scans alike, and the shipped robots' planning masks against
the data masks."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from rac_core.build import registered_spec
from rac_core.config import CameraConfig
from rac_core.robot.arm import ArmRobot
from rac_core.robot.mask_renderer import TorchMaskRenderer
from rac_core.robot.raster import SilhouetteRasteriser, weld, wind_outward
from rac_core.sim.scene import SceneConfig, build_scene
from rac_core.testing.robots import contract_views, data_masks, mask_iou, random_joints

NEAR = 0.05
SCANS = ["compiled", "torch"]


def camera_frame_inputs(K: np.ndarray, b: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    """pixel_from_link [1, 4, 3, b] and eye_in_link [1, 4, b] for one link whose frame is the camera's."""
    P = np.c_[K, np.zeros(3)]  # [3, 4]: camera frame -> homogeneous pixels
    pixel_from_link = torch.tensor(P.T, dtype=torch.float64)[None, :, :, None].expand(1, 4, 3, b).contiguous()
    eye = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)[None, :, None].expand(1, 4, b).contiguous()
    return pixel_from_link, eye


def brute_force(triangles: np.ndarray, K: np.ndarray, H: int, W: int, near: float) -> tuple[np.ndarray, np.ndarray]:
    """Covered pixel centres of camera-frame triangles [T, 3, 3] seen from the front (ray casting, clipped
    at z = near), and which pixels are clear-cut: not within 1e-6 (relative) of a drawn triangle's edge
    or of the near plane."""
    c, r = np.meshgrid(np.arange(W), np.arange(H))
    rays = np.stack([c, r, np.ones_like(c)], -1).reshape(-1, 3) @ np.linalg.inv(K).T  # z = 1
    covered = np.zeros(len(rays), dtype=bool)
    clear = np.ones(len(rays), dtype=bool)
    for a, b, d in triangles:
        n = np.cross(b - a, d - a)
        if a @ n >= 0:  # the camera, at the origin, sees it from behind (or edge-on): culled
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            z = (a @ n) / (rays @ n)  # the ray's depth where it meets the triangle's plane
        hit = np.isfinite(z)
        points = rays * np.where(hit, z, 0.0)[:, None]
        sides = np.stack([np.cross(q - p, points - p) @ n for p, q in ((a, b), (b, d), (d, a))], 1)
        eps = 1e-6 * np.linalg.norm(n) * max(1.0, float(np.abs(triangles).max())) ** 2
        inside = hit & (sides > 0).all(1)
        covered |= inside & (z >= near)
        on_edge = hit & (sides > -eps).all(1) & (np.abs(sides) < eps).any(1)
        on_plane = inside & (np.abs(z - near) < 1e-6)
        clear &= ~(on_edge | on_plane)
    return covered.reshape(H, W), clear.reshape(H, W)


@pytest.mark.parametrize("scan", SCANS)
def test_triangles_match_a_brute_force_reference(scan: str) -> None:
    """Loose triangles (each its own outline, half of them seen from behind), some crossing the near
    plane, some behind the camera, some partly out of view: the covered pixel centres are exactly the
    ray-cast ones."""
    H, W = 24, 32
    K = np.array([[30.0, 0.0, (W - 1) / 2], [0.0, 30.0, (H - 1) / 2], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng(0)
    centres = np.c_[rng.uniform(-0.6, 0.6, (60, 2)), rng.uniform(-0.3, 1.5, 60)]
    triangles = centres[:, None] + rng.normal(0.0, 0.25, (60, 3, 3))
    vertices = triangles.reshape(-1, 3)
    faces = np.arange(len(vertices)).reshape(-1, 3)
    rasteriser = SilhouetteRasteriser([(vertices, faces)], dtype=torch.float64, scan=scan)
    masks = rasteriser.masks(*camera_frame_inputs(K), (H, W), NEAR)[0].numpy()
    truth, clear = brute_force(triangles, K, H, W, NEAR)
    assert (vertices[:, 2] < NEAR).any() and (vertices[:, 2] < 0).any(), "the test needs triangles crossing the plane"
    assert truth.sum() > 100 and clear.mean() > 0.97
    assert np.array_equal(masks[clear], truth[clear])


@pytest.mark.parametrize("scan", SCANS)
def test_closed_meshes_match_a_brute_force_reference(scan: str) -> None:
    """Welded closed meshes (shared edges whose steps cancel) and an open fan, seen from many sides."""
    H, W = 24, 32
    K = np.array([[28.0, 0.0, (W - 1) / 2], [0.0, 28.0, (H - 1) / 2], [0.0, 0.0, 1.0]])
    theta, phi = np.meshgrid(np.linspace(0, np.pi, 9), np.linspace(0, 2 * np.pi, 13), indexing="ij")
    grid = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1) * 0.3
    a, b, c, d = grid[:-1, :-1], grid[1:, :-1], grid[1:, 1:], grid[:-1, 1:]
    sphere = np.concatenate([np.stack([a, b, c], -2).reshape(-1, 3, 3), np.stack([a, c, d], -2).reshape(-1, 3, 3)])
    box = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float) * [0.4, 0.15, 0.1]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    cube = box[[t for p, q, r, s in quads for t in ((p, q, r), (p, r, s))]]
    sphere, cube = (wind_outward(shape) for shape in (sphere, cube))  # closed: wound counter-clockwise from outside
    fan = np.array([[[0.0, 0.0, 0.0], [0.5, 0.1, 0.0], [0.4, 0.4, 0.1]], [[0.0, 0.0, 0.0], [0.4, 0.4, 0.1], [0.0, 0.5, -0.1]]])
    rng = np.random.default_rng(1)
    for trial in range(6):
        soup = []
        for shape in (sphere, cube, fan):
            q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            soup.append(shape @ q.T + [rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4), rng.uniform(0.9, 1.6)])
        meshes = [weld(shape) for shape in soup]  # drops the sphere's collapsed triangles at its poles
        assert sum(len(f) for _, f in meshes) > 0.9 * sum(len(shape) for shape in soup)
        rasteriser = SilhouetteRasteriser(meshes, dtype=torch.float64, scan=scan)
        L = len(meshes)
        pixel_from_link, eye = camera_frame_inputs(K)
        masks = rasteriser.masks(pixel_from_link.expand(L, -1, -1, -1).contiguous(), eye.expand(L, -1, -1).contiguous(), (H, W), NEAR)
        truth, clear = brute_force(np.concatenate([v[f] for v, f in meshes]), K, H, W, NEAR)
        assert np.array_equal(masks[0].numpy()[clear], truth[clear]), f"trial {trial}"


def test_masks_are_the_data_masks_with_mujocos_meshes() -> None:
    """Unsimplified (``tolerance_px=0``) the masks are the simulator's, pixel for pixel but for
    samples within rounding of an edge."""
    spec, variant = registered_spec("franka")
    arm = ArmRobot(spec, variant)
    views = contract_views()
    q = random_joints(arm.kinematics, 40, seed=21)
    q_gripper = arm.gripper_joints(torch.rand(40, generator=torch.Generator().manual_seed(22), dtype=torch.float64))
    truth = data_masks(spec, variant, views, q.numpy(), q_gripper.numpy())
    renderer = TorchMaskRenderer(spec, [view.to_camera() for view in views], variant, tolerance_px=0)
    masks = renderer.render_joints(q, q_gripper).numpy()
    assert truth.any((-2, -1)).mean() > 0.5
    assert mask_iou(masks, truth).mean(0).min() >= 0.995
    assert (masks != truth).mean() < 2e-4


@pytest.mark.parametrize("scan", SCANS)
def test_a_camera_inside_the_arms_reach_clips_at_the_near_plane(scan: str) -> None:
    """A view from within the arm's reach: links pass through the near plane and behind the camera; the
    clipped masks still match the simulator's at its near plane."""
    spec, variant = registered_spec("franka")
    arm = ArmRobot(spec, variant)
    view = CameraConfig(name="inside", eye=(-0.2, 0.05, 0.45), target=(-0.5, 0.0, 0.3), fovy_deg=80.0)
    scene = build_scene(spec, SceneConfig(cameras=[view]), variant)
    near = float(scene.model.vis.map.znear * scene.model.stat.extent)
    camera = view.to_camera()
    q = random_joints(arm.kinematics, 40, seed=23)
    q_gripper = arm.gripper_joints(torch.zeros(40, dtype=torch.float64))
    truth = data_masks(spec, variant, [view], q.numpy(), q_gripper.numpy())
    renderer = TorchMaskRenderer(spec, [camera], variant, tolerance_px=0, near=near, scan=scan)
    masks = renderer.render_joints(q, q_gripper).numpy()
    depth = {
        link: pose[:, :3, 3].numpy() @ camera.world_to_camera[2, :3] + camera.world_to_camera[2, 3]
        for link, pose in arm.kinematics.link_poses(q).items()
    }
    assert min(d.min() for d in depth.values()) < 0, "some link origin must be behind the camera"
    assert mask_iou(masks, truth).mean() >= 0.99


@pytest.mark.parametrize("robot", ["so101", "franka", "ur5", "kinova", "z1"])
def test_planning_masks_match_the_data_masks(robot: str) -> None:
    """Each shipped robot's masks at its defaults (simplified meshes) match the data masks at mean IoU
    >= 0.9 per view, on configurations the defaults were not tuned on."""
    spec, variant = registered_spec(robot)
    arm = ArmRobot(spec, variant)
    views = contract_views()
    q = random_joints(arm.kinematics, 60, seed=31)
    gripper = torch.rand(60, generator=torch.Generator().manual_seed(32), dtype=torch.float64)
    q_gripper = arm.gripper_joints(gripper) if spec.gripper_joints else None
    truth = data_masks(spec, variant, views, q.numpy(), None if q_gripper is None else q_gripper.numpy())
    masks = arm.masks(q, gripper, [view.to_camera() for view in views]).numpy()
    scores = mask_iou(masks, truth).mean(0)
    assert scores.min() >= 0.9, f"{robot}: mean IoU per view {scores.round(3).tolist()}"


@pytest.mark.parametrize("robot", ["so101", "franka", "ur5", "kinova", "z1"])
def test_compiled_and_torch_scans_agree(robot: str) -> None:
    """The CPU's compiled scan and the batched torch scan (the GPU's) draw the same masks: every shipped
    robot in the task's views and in a view from within its own links (links clipped at the near plane),
    at 1, 2 and 3 samples per pixel, in float32 and float64."""
    spec, variant = registered_spec(robot)
    arm = ArmRobot(spec, variant)
    q = random_joints(arm.kinematics, 50, seed=41)
    home = {link: pose[0, :3, 3].numpy() for link, pose in arm.kinematics.link_poses(q[:1]).items()}
    links = list(home)
    eye, target = home[links[len(links) // 2]], home[links[-1]]
    inside = CameraConfig(name="inside", eye=tuple(eye), target=tuple(target + [0.0, 0.0, -0.05]), fovy_deg=80.0)
    cameras = [view.to_camera() for view in contract_views()] + [inside.to_camera()]
    depth = np.array([pose[:, :3, 3].numpy() @ cameras[-1].world_to_camera[2, :3] for pose in arm.kinematics.link_poses(q).values()])
    assert (depth + cameras[-1].world_to_camera[2, 3] < 0.02).any(), "links must reach the near plane of the inside view"
    for supersample, dtype in ((2, torch.float32), (1, torch.float32), (3, torch.float64)):
        masks = {
            scan: TorchMaskRenderer(spec, cameras, variant, supersample=supersample, dtype=dtype, scan=scan).render_joints(q.to(dtype))
            for scan in SCANS
        }
        assert masks["torch"].any((-2, -1)).sum(0).min() >= 5, "every view must show the robot in some configurations"
        differ = (masks["compiled"] != masks["torch"]).float().mean().item()
        assert differ <= 1e-4, f"{robot}, supersample {supersample}, {dtype}: {differ:.2e} of the pixels differ"
    arm.mask_scan = "torch"  # the robot model renders with the scan it is given
    closed = torch.zeros(len(q))
    assert arm.renderer(cameras).scan == "torch"
    differ = (arm.masks(q, closed, cameras) != ArmRobot(spec, variant).masks(q, closed, cameras)).float().mean().item()
    assert differ <= 1e-4, f"{robot}: the torch-scan robot model's masks differ in {differ:.2e} of the pixels"


def test_shapes_chunks_dtypes_and_empty_batches() -> None:
    spec, variant = registered_spec("ur5")
    views = [view.to_camera() for view in contract_views(32, 24)]
    q = random_joints(ArmRobot(spec, variant).kinematics, 11, seed=5)
    renderer = TorchMaskRenderer(spec, views, variant)
    masks = renderer.render_joints(q)
    assert masks.shape == (11, 2, 24, 32) and masks.dtype == torch.bool and masks.device.type == "cpu"
    chunked = TorchMaskRenderer(spec, views, variant, chunk_size=3).render_joints(q)
    assert torch.equal(masks, chunked), "chunks (padded to 4 and 8 poses) give the same masks"
    assert torch.equal(renderer.render_joints(q[:1]), masks[:1])
    doubles = TorchMaskRenderer(spec, views, variant, dtype=torch.float64).render_joints(q.double())
    assert (doubles != masks).sum() <= 3
    assert renderer.render_joints(q[:0]).shape == (0, 2, 24, 32)
    masks, depth = renderer.render_joints(q, return_depth=True)
    assert torch.isfinite(depth[masks]).all() and torch.isinf(depth[~masks]).all()
    assert torch.equal(masks, chunked)
    with pytest.raises(ValueError, match="supersample"):
        TorchMaskRenderer(spec, views, variant, supersample=0)
    with pytest.raises(ValueError, match="near"):
        TorchMaskRenderer(spec, views, variant, near=0.0)


def test_rasteriser_rejects_bad_inputs() -> None:
    vertices = np.eye(3)
    with pytest.raises(ValueError, match="at least one mesh"):
        SilhouetteRasteriser([])
    with pytest.raises(ValueError, match="outside"):
        SilhouetteRasteriser([(vertices, np.array([[0, 1, 3]]))])
    with pytest.raises(ValueError, match="dtype"):
        SilhouetteRasteriser([(vertices, np.array([[0, 1, 2]]))], dtype=torch.float16)
    with pytest.raises(ValueError, match="CPU only"):
        SilhouetteRasteriser([(vertices, np.array([[0, 1, 2]]))], device="meta", scan="compiled")
    with pytest.raises(ValueError, match="scan"):
        SilhouetteRasteriser([(vertices, np.array([[0, 1, 2]]))], scan="numba")  # type: ignore[arg-type]
    rasteriser = SilhouetteRasteriser([(vertices, np.array([[0, 1, 2]]))])
    pixel_from_link, eye = camera_frame_inputs(np.eye(3))
    with pytest.raises(ValueError, match=r"\[1, 4, 3, b\]"):
        rasteriser.masks(pixel_from_link[0], eye, (4, 4), NEAR)
    with pytest.raises(ValueError, match="near"):
        rasteriser.masks(pixel_from_link.float(), eye.float(), (4, 4), -1.0)
    with pytest.raises(ValueError, match="supersample"):
        rasteriser.masks(pixel_from_link.float(), eye.float(), (4, 4), NEAR, supersample=0)
    with pytest.raises(ValueError, match=r"\[T, 3, 3\]"):
        weld(np.zeros((2, 3)))
