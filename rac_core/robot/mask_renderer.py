"""Batched robot masks from link poses in torch, for planning: surface-point splatting.

Each camera gets its own set of points sampled on the robot's surface, in link frames. The geometry is
MuJoCo's compiled geometry (``model.mesh_vert`` / ``mesh_face`` and primitive sizes, placed by the geom
poses relative to their bodies), so the masks show what :class:`~rac_core.robot.masks.MujocoMaskRenderer`
renders. Rendering B configurations for one camera is then

1. one small matmul per link: pixel-homogeneous coordinates of its points for all B poses;
2. a scatter of the points into a grid of *corner cells*: cell (i, j) is the square whose corners are
   the centres of pixels (i, j) and (i + 1, j + 1), so the grid is offset from the pixels by half a pixel;
3. hole filling (``fill_holes``): an empty cell with three or four occupied neighbours is occupied;
4. a pixel is robot when all four cells around its centre are occupied.

Step 4 keeps the masks unbiased: a pixel whose centre is outside the silhouette has at least one of its
four cells free of it (for a locally straight edge) and stays empty, while one whose centre is inside has
silhouette in all four. Splatting points straight into pixels would instead grow every silhouette by
about half a pixel, which costs ~0.1 IoU for 4 px wide arm links at 64 x 48. Gaps in the geometry
narrower than a pixel are not resolved (all four cells around them are occupied).

Point density follows each camera's pixel footprint: points are ``point_spacing_px`` pixels apart at the
robot's reference depth in that camera (the median depth of its geometry at the home pose), so nearer
parts are sampled more sparsely in pixels and farther ones more densely. Robots with fine gaps between
parts (SO-101) need denser points than smooth arms for the same accuracy.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Literal, overload

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from rac_core.camera import Camera  # noqa: E402
from rac_core.robot.kinematics import Kinematics  # noqa: E402
from rac_core.robot.mujoco_model import robot_mjspec  # noqa: E402
from rac_core.robot.spec import RobotSpec  # noqa: E402
from rac_core.robot.variants import RobotVariant  # noqa: E402

__all__ = ["TorchMaskRenderer", "link_triangles"]

_NEAR = 1e-9  # metres; depth floor that sends points behind the camera far out of view
_MARGIN = 3  # grid cells left of / above the image: one collects clamped points, two feed steps 3-4


def link_triangles(spec: RobotSpec, variant: RobotVariant | None = None) -> dict[str, np.ndarray]:
    """Surface triangles of every robot link with geometry, in that link's frame.

    Returns:
        URDF link name -> [T, 3, 3] float64 triangle corners, from MuJoCo's compiled model of the robot.

    Raises:
        ValueError: a geom type other than mesh, box, sphere or cylinder.
    """
    model = robot_mjspec(spec, variant, actuated=False).compile()
    out: dict[str, list[np.ndarray]] = {}
    for g in range(model.ngeom):
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, model.geom_quat[g])
        local = _geom_triangles(model, g) @ rotation.reshape(3, 3).T + model.geom_pos[g]
        out.setdefault(model.body(model.geom_bodyid[g]).name, []).append(local)
    return {link: np.concatenate(tris) for link, tris in out.items()}


class TorchMaskRenderer:
    """Robot masks (and depth) of B link-pose configurations in V cameras, batched in torch.

    Args:
        spec: the robot.
        cameras: the V cameras, all with the same resolution H x W.
        variant: morphology/colour variant (its lengthened links change the geometry).
        point_spacing_px: spacing of surface points, in pixels at the robot's reference depth in each
            camera; smaller is more accurate and slower.
        fill_holes: fill one-cell gaps between points before the 4-cell test (needed unless points
            are dense, about <= 0.5 px).
        device, dtype: where and in which float type (float32, float16, bfloat16, float64) to render.
            Half types give pixel coordinates to ~0.1-0.3 px, so slightly rougher edges.
        chunk_size: configurations per pass; on CPU a few hundred keeps the work in cache.
        seed: seed of the point sampling (the masks are deterministic given it).

    Raises:
        ValueError: no camera, cameras of different resolutions or repeated names, or a
            non-positive spacing.
    """

    def __init__(
        self,
        spec: RobotSpec,
        cameras: Sequence[Camera],
        variant: RobotVariant | None = None,
        *,
        point_spacing_px: float = 1.25,
        fill_holes: bool = True,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        chunk_size: int = 256,
        seed: int = 0,
    ) -> None:
        if not cameras:
            raise ValueError("at least one camera is needed")
        sizes = {(c.height, c.width) for c in cameras}
        if len(sizes) != 1:
            raise ValueError(f"all cameras must have one resolution, got (H, W) = {sorted(sizes)}")
        names = [c.name for c in cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"camera names must be unique, got {names}")
        if not (math.isfinite(point_spacing_px) and point_spacing_px > 0):
            raise ValueError(f"point_spacing_px must be finite and > 0, got {point_spacing_px}")
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        self.spec, self.variant = spec, variant
        self.cameras = tuple(cameras)
        (self.height, self.width), = sizes
        self.device, self.dtype = torch.device(device), dtype
        self.fill_holes, self.chunk_size = fill_holes, chunk_size
        self._grid = (self.height + 2 * _MARGIN - 1, self.width + 2 * _MARGIN - 1)  # corner-cell rows, cols
        self._kinematics: Kinematics | None = None

        triangles = link_triangles(spec, variant)
        self.link_names: tuple[str, ...] = tuple(triangles)
        depths = _reference_depths(spec, variant, triangles, self.cameras)
        rng = np.random.default_rng(seed)
        self._points: list[list[torch.Tensor]] = []  # [camera][link] -> [n, 4] homogeneous link-frame points
        self._projections: list[torch.Tensor] = []  # [camera] -> [3, 4] world -> corner-cell pixels
        for camera, depth in zip(self.cameras, depths):
            spacing = point_spacing_px * depth / float(min(camera.K[0, 0], camera.K[1, 1]))
            points = [_sample_surface(triangles[link], spacing, rng) for link in self.link_names]
            self._points.append([torch.as_tensor(np.c_[p, np.ones(len(p))], dtype=dtype, device=self.device) for p in points])
            K = camera.K.copy()
            K[:2, 2] += _MARGIN  # floor(u + _MARGIN) is the grid index of the corner cell holding u
            self._projections.append(torch.as_tensor(K @ camera.world_to_camera[:3], dtype=dtype, device=self.device))

    @property
    def num_points(self) -> dict[str, int]:
        """Number of surface points per camera."""
        return {c.name: sum(len(p) for p in pts) for c, pts in zip(self.cameras, self._points)}

    @overload
    def render(self, link_poses: Mapping[str, torch.Tensor], *, return_depth: Literal[False] = False) -> torch.Tensor: ...
    @overload
    def render(
        self, link_poses: Mapping[str, torch.Tensor], *, return_depth: Literal[True]
    ) -> tuple[torch.Tensor, torch.Tensor]: ...
    def render(
        self, link_poses: Mapping[str, torch.Tensor], *, return_depth: bool = False
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """Masks of B configurations.

        Args:
            link_poses: URDF link name -> [B, 4, 4] world-from-link pose, for every link in
                :attr:`link_names` (extra links are ignored), e.g. ``Kinematics.link_poses(...)``.
            return_depth: also return the robot's depth image.

        Returns:
            masks [B, V, H, W] bool; with ``return_depth`` also depth [B, V, H, W] in the renderer's
            dtype: camera z in metres of the nearest robot point within about a pixel of each robot
            pixel's centre, ``inf`` elsewhere. It is never behind the rendered surface and is nearer on
            slanted surfaces (median ~1 cm at 64 x 48 for an arm 1 m away), so occlusion refinement
            with it errs towards keeping robot pixels.

        Raises:
            ValueError: missing links, poses of the wrong shape or batch size, or non-finite poses.
        """
        poses = self._stack_poses(link_poses)
        batch, links = poses.shape[:2]
        masks = torch.empty(batch, len(self.cameras), self.height, self.width, dtype=torch.bool, device=self.device)
        depth = torch.empty(masks.shape, dtype=self.dtype, device=self.device) if return_depth else None
        # Links that stand still over the batch (the base) are splatted once and copied into every image.
        flat = poses.reshape(batch, links, 16)
        moving = (flat.amax(dim=0) != flat.amin(dim=0)).any(dim=1).tolist() if batch > 1 else [True] * links
        link_columns = poses.permute(2, 0, 1, 3).reshape(4, -1)  # [4, B * L * 4]: one GEMM per camera
        for v, (points, projection) in enumerate(zip(self._points, self._projections)):
            pixel_from_link = (projection @ link_columns).view(3, batch, links, 4).permute(2, 3, 0, 1)  # [L, 4, 3, B]
            self._render_camera(points, pixel_from_link, moving, masks[:, v], None if depth is None else depth[:, v])
        return (masks, depth) if depth is not None else masks

    def _render_camera(
        self,
        points: list[torch.Tensor],
        pixel_from_link: torch.Tensor,
        moving: list[bool],
        masks: torch.Tensor,
        depth: torch.Tensor | None,
    ) -> None:
        """Fill ``masks`` [B, H, W] (and ``depth``) of one camera, chunk by chunk."""
        batch = pixel_from_link.shape[-1]
        still = None
        if not all(moving):
            still = self._canvas(1, depth is not None)
            still_links = [i for i, m in enumerate(moving) if not m]
            self._splat([points[i] for i in still_links], pixel_from_link[still_links][..., :1].contiguous(), *still)
        moving_links = [i for i, m in enumerate(moving) if m]
        moving_points, moving_transforms = [points[i] for i in moving_links], pixel_from_link[moving_links]
        chunk = max(1, min(self.chunk_size, 2**20 // (self._grid[0] * self._grid[1])))  # float32 index: see _splat
        for start in range(0, batch, chunk):
            stop = min(batch, start + chunk)
            if still is None:
                cells, cell_depth = self._canvas(stop - start, depth is not None)
            else:
                cells = still[0].repeat(stop - start)
                cell_depth = None if still[1] is None else still[1].repeat(stop - start)
            self._splat(moving_points, moving_transforms[..., start:stop].contiguous(), cells, cell_depth)
            _cells_to_pixels(cells.view(stop - start, *self._grid), self.fill_holes, masks[start:stop])
            if depth is not None and cell_depth is not None:
                depth[start:stop] = _pixel_depth(cell_depth.view(stop - start, *self._grid), masks[start:stop])

    @overload
    def render_joints(
        self, q_arm: torch.Tensor, q_gripper: torch.Tensor | None = None, *, return_depth: Literal[False] = False
    ) -> torch.Tensor: ...
    @overload
    def render_joints(
        self, q_arm: torch.Tensor, q_gripper: torch.Tensor | None = None, *, return_depth: Literal[True]
    ) -> tuple[torch.Tensor, torch.Tensor]: ...
    def render_joints(
        self, q_arm: torch.Tensor, q_gripper: torch.Tensor | None = None, *, return_depth: bool = False
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """Masks of joint configurations ``q_arm`` [B, J] (and ``q_gripper`` [B, G], default open),
        through :class:`~rac_core.robot.kinematics.Kinematics`; see :meth:`render`."""
        if self._kinematics is None:
            self._kinematics = Kinematics.from_spec(self.spec, self.variant)
        q_arm = torch.as_tensor(q_arm)
        if not torch.is_floating_point(q_arm) or not torch.isfinite(q_arm).all():
            raise ValueError("q_arm must be a finite float tensor")
        dtype = torch.float64 if q_arm.dtype == torch.float64 else torch.float32
        q_arm = q_arm.to(device=self.device, dtype=dtype)
        if q_gripper is not None:
            q_gripper = torch.as_tensor(q_gripper).to(device=self.device, dtype=dtype)
            if not torch.isfinite(q_gripper).all():
                raise ValueError("q_gripper must be finite")
        poses = self._kinematics.link_poses(q_arm, q_gripper)
        return self.render(poses, return_depth=True) if return_depth else self.render(poses)

    def _stack_poses(self, link_poses: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """[B, L, 4, 4] poses of :attr:`link_names` in the renderer's dtype and device, checked."""
        missing = [link for link in self.link_names if link not in link_poses]
        if missing:
            raise ValueError(f"link_poses lacks links {missing}; needed: {list(self.link_names)}")
        poses = [torch.as_tensor(link_poses[link]) for link in self.link_names]
        batch = poses[0].shape[0] if poses[0].ndim == 3 else -1
        for link, pose in zip(self.link_names, poses):
            if pose.ndim != 3 or pose.shape[1:] != (4, 4) or pose.shape[0] != batch:
                raise ValueError(
                    f"pose of link {link!r} must have shape [B, 4, 4] with one B for all links, got {tuple(pose.shape)}"
                )
        stacked = torch.stack(poses, dim=1).to(device=self.device, dtype=self.dtype)
        if not torch.isfinite(stacked).all():
            bad = [link for link, pose in zip(self.link_names, poses) if not torch.isfinite(pose).all()]
            raise ValueError(f"poses of links {bad} have non-finite values")
        return stacked

    def _canvas(self, b: int, with_depth: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Empty corner-cell grids for b images: occupancy [b * rows * cols] uint8 and depth (``inf``)."""
        size = b * self._grid[0] * self._grid[1]
        cells = torch.zeros(size, dtype=torch.uint8, device=self.device)
        depth = torch.full((size,), math.inf, dtype=self.dtype, device=self.device) if with_depth else None
        return cells, depth

    def _splat(
        self, points: list[torch.Tensor], pixel_from_link: torch.Tensor, cells: torch.Tensor, cell_depth: torch.Tensor | None
    ) -> None:
        """Mark the corner cells [b * rows * cols] hit by ``points`` (per link, [n, 4]) under the b poses of
        ``pixel_from_link`` [L, 4, 3, b], and lower ``cell_depth`` to the nearest point's depth."""
        b = pixel_from_link.shape[-1]
        rows, cols = self._grid
        # Cell index = offset of configuration + floor(v) * cols + floor(u). Folding the offset into u
        # (x += offset * z) saves a pass; in float32 below 2**20 u keeps its fraction to 1/16, so only points
        # within 1/32 px of a cell edge may change cell. Half types cannot hold it and add it afterwards.
        offset = torch.arange(0, b * rows * cols, rows * cols, dtype=torch.float32, device=self.device)
        fold = self.dtype.itemsize >= 4
        if fold:
            pixel_from_link[:, :, 0] += offset.to(self.dtype) * pixel_from_link[:, :, 2]
        n = sum(len(p) for p in points)
        uvw = torch.empty(n, 3, b, dtype=self.dtype, device=self.device)
        start = 0
        for link_points, transform in zip(points, pixel_from_link):
            stop = start + len(link_points)
            torch.matmul(link_points, transform.reshape(4, 3 * b), out=uvw[start:stop].view(stop - start, 3 * b))
            start = stop
        # Points behind the camera end far outside the image and are clamped into the spare cells.
        z = uvw[:, 2].clamp_(min=_NEAR)
        u, v = torch.div(uvw[:, 0], z), torch.div(uvw[:, 1], z)
        if not fold:
            u, v = u.float().add_(offset), v.float()
        u.clamp_(offset, offset + (cols - 1))
        v.clamp_(0, rows - 1).trunc_()
        index = u.add_(v, alpha=cols).view(-1).to(torch.int64)  # truncation = floor: all values >= 0
        cells.index_fill_(0, index, 1)
        if cell_depth is not None:
            cell_depth.scatter_reduce_(0, index, z.reshape(-1), reduce="amin")


def _cells_to_pixels(cells: torch.Tensor, fill_holes: bool, out: torch.Tensor) -> None:
    """[b, H + 2m - 1, W + 2m - 1] uint8 corner-cell grid -> ``out`` [b, H, W] bool: pixels whose four
    surrounding cells are set.

    Grid index c holds corner cell k = c - m (the cell right of / below pixel centre k); index 0 and the last
    index collect clamped out-of-view points and are not read. Pixel j needs cells j - 1 and j. With
    ``fill_holes`` an empty cell with at least three of its four neighbours set counts as set: that fills
    gaps between sampled points, dents along edges included, but not slots or notches of the geometry.
    Everything stays uint8 arithmetic (0/1 products for AND): comparisons to bool are several times slower
    on CPU.
    """
    m, (H, W) = _MARGIN, out.shape[1:]
    if fill_holes:
        x = cells[:, m - 2 : H + m + 1, m - 2 : W + m + 1]  # cells -2 .. H, -2 .. W
        count = x[:, :-2, 1:-1] + x[:, 2:, 1:-1]
        count += x[:, 1:-1, :-2]
        count += x[:, 1:-1, 2:]
        # cells -1 .. H - 1, -1 .. W - 1: set when 3 * self + neighbours >= 3, i.e. (that + 1) >> 2 > 0
        x = count.add_(x[:, 1:-1, 1:-1], alpha=3).add_(1).bitwise_right_shift_(2).clamp_(max=1)
    else:
        x = cells[:, m - 1 : H + m, m - 1 : W + m]
    x = x[:, :-1] * x[:, 1:]
    torch.mul(x[:, :, :-1], x[:, :, 1:], out=out.view(torch.uint8))


def _pixel_depth(cell_depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """[b, rows, cols] corner-cell depths -> [b, H, W] depth of the nearest of each pixel's four cells,
    restricted to ``mask``; mask pixels whose cells hold no point (filled holes) take the nearest depth of
    their 3 x 3 neighbourhood."""
    H, W = mask.shape[1:]
    cells = cell_depth[:, _MARGIN - 1 : H + _MARGIN, _MARGIN - 1 : W + _MARGIN]
    depth = -F.max_pool2d(-cells[:, None], kernel_size=2, stride=1)[:, 0]
    holes = mask & torch.isinf(depth)
    if holes.any():
        nearest = -F.max_pool2d(-depth[:, None], kernel_size=3, stride=1, padding=1)[:, 0]
        depth = torch.where(holes, nearest, depth)
    return torch.where(mask, depth, torch.full_like(depth, math.inf))


def _sample_surface(triangles: np.ndarray, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """About evenly spread points on a triangle soup, ``spacing`` apart: area-weighted random samples
    thinned to the one nearest each voxel centre of a ``spacing`` grid. Returns [n, 3]."""
    edge1, edge2 = triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
    area = 0.5 * np.linalg.norm(np.cross(edge1, edge2), axis=1)
    count = int(np.ceil(16.0 * area.sum() / spacing**2)) + 16
    tri = rng.choice(len(triangles), size=count, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
    points = triangles[tri, 0] + (r1 * (1 - r2))[:, None] * edge1[tri] + (r1 * r2)[:, None] * edge2[tri]
    voxel = np.floor(points / spacing).astype(np.int64)
    offset = np.linalg.norm(points - (voxel + 0.5) * spacing, axis=1)
    order = np.lexsort((offset, voxel[:, 2], voxel[:, 1], voxel[:, 0]))
    first = np.ones(count, dtype=bool)
    first[1:] = np.any(voxel[order[1:]] != voxel[order[:-1]], axis=1)
    return points[order[first]]


def _reference_depths(
    spec: RobotSpec, variant: RobotVariant | None, triangles: dict[str, np.ndarray], cameras: Sequence[Camera]
) -> list[float]:
    """Median camera depth of the robot's geometry at its home pose, per camera (metres)."""
    kinematics = Kinematics.from_spec(spec, variant)
    q_gripper = torch.tensor([spec.gripper_open], dtype=torch.float64) if spec.gripper_joints else None
    poses = kinematics.link_poses(torch.tensor([spec.home], dtype=torch.float64), q_gripper)
    corners = np.concatenate(
        [tris.reshape(-1, 3) @ poses[link][0, :3, :3].numpy().T + poses[link][0, :3, 3].numpy() for link, tris in triangles.items()]
    )
    depths = []
    for camera in cameras:
        z = corners @ camera.world_to_camera[2, :3] + camera.world_to_camera[2, 3]
        z = z[z > _NEAR]
        depths.append(float(np.median(z)) if len(z) else float(np.linalg.norm(camera.center - np.asarray(spec.base_position))))
    return depths


def _geom_triangles(model: mujoco.MjModel, g: int) -> np.ndarray:
    """[T, 3, 3] triangles of geom ``g`` in the geom's own frame."""
    kind, size = int(model.geom_type[g]), model.geom_size[g]
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[g]
        vert = model.mesh_vert[model.mesh_vertadr[mesh] : model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
        face = model.mesh_face[model.mesh_faceadr[mesh] : model.mesh_faceadr[mesh] + model.mesh_facenum[mesh]]
        return vert[face].astype(np.float64)
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64) * size
        quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
        return corners[[tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))]]
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        angle = np.linspace(0.0, 2.0 * np.pi, 33)[:-1]
        ring = np.c_[np.cos(angle), np.sin(angle)] * size[0]
        top, bottom = np.c_[ring, np.full(32, size[1])], np.c_[ring, np.full(32, -size[1])]
        nxt = np.roll(np.arange(32), -1)
        sides = np.concatenate([np.stack([top, bottom, bottom[nxt]], 1), np.stack([top, bottom[nxt], top[nxt]], 1)])
        caps = np.concatenate(
            [np.stack([np.tile([0, 0, z], (32, 1)), rim, rim[nxt]], 1) for z, rim in ((size[1], top), (-size[1], bottom))]
        )
        return np.concatenate([sides, caps])
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        theta, phi = np.meshgrid(np.linspace(0, np.pi, 13), np.linspace(0, 2 * np.pi, 25), indexing="ij")
        grid = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1) * size[0]
        a, b, c, d = grid[:-1, :-1], grid[1:, :-1], grid[1:, 1:], grid[:-1, 1:]
        return np.concatenate([np.stack([a, b, c], -2).reshape(-1, 3, 3), np.stack([a, c, d], -2).reshape(-1, 3, 3)])
    raise ValueError(f"geom {model.geom(g).name!r}: type {kind} is not supported by the mask renderer")
