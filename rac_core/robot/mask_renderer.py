"""Batched robot masks from link poses in torch, for planning: the robot's triangles rasterised.

The masks follow the data renderer's rule (:class:`~rac_core.sim.render.SceneRenderer` with
``SceneConfig.supersample``): each pixel holds ``supersample`` x ``supersample`` samples at the pixel
centres of an image ``supersample`` times larger, a sample is robot where its centre is inside a robot
triangle in front of the near plane, and a pixel is robot where at least half of its samples are. The
geometry is MuJoCo's compiled geometry (``model.mesh_vert`` / ``mesh_face`` and primitive sizes, placed
by the geom poses relative to their bodies), simplified by quadric edge collapse
(:mod:`~rac_core.robot.decimate`, ``tolerance_px``), and drawn by
:class:`~rac_core.robot.raster.SilhouetteRasteriser`, whose cost grows with the number of mesh edges and
the length of the silhouette rather than with the robot's area. With the meshes as they are
(``tolerance_px=0``) the masks are the data renderer's up to float rounding at samples on an
edge (the tests measure IoU 1.000); the simplification trades a little of that for speed (each robot's
``RobotSpec.mask_tolerance_px`` keeps the mean IoU against the data masks at about 0.95 or more).

Rendering B configurations for one camera is one batched matmul per link for its vertices and one for
its faces' facing, gathers over the mesh edges, a scatter of the silhouette edges' column crossings and
a running sum down the columns; on the CPU the same steps run as one compiled loop per configuration
(``scan="compiled"``, :mod:`~rac_core.robot.raster_scan`), about twice as fast.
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
from rac_core.robot.decimate import decimated  # noqa: E402
from rac_core.robot.kinematics import Kinematics  # noqa: E402
from rac_core.robot.mujoco_model import robot_mjspec  # noqa: E402
from rac_core.robot.raster import Scan, SilhouetteRasteriser, resolve_scan, weld, wind_outward  # noqa: E402
from rac_core.robot.spec import RobotSpec  # noqa: E402
from rac_core.robot.variants import RobotVariant  # noqa: E402

__all__ = ["DEFAULT_NEAR", "TorchMaskRenderer", "link_triangles"]

DEFAULT_NEAR = 0.014  # metres: MuJoCo's near plane in the tabletop scene (znear 0.01 x its 1.4-1.9 m extent)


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
        tolerance_px: how far the simplified meshes may stray from MuJoCo's, in pixels at the robot's
            reference depth in each camera (the median depth of its geometry at the home pose): the
            tolerance of :func:`~rac_core.robot.decimate.decimate`, the root mean square distance of a
            merged vertex to the surface it stands for. Larger is faster and rougher; 0 keeps MuJoCo's
            meshes; None (default) takes the robot's ``RobotSpec.mask_tolerance_px``.
        supersample: samples per pixel along each axis, as the data renderer's ``supersample``.
        near: near-plane depth in metres; nothing nearer to the camera is drawn (the default is the
            tabletop scene's).
        device, dtype: where and in which float type (float32, float64, float16, bfloat16) to render.
            Half types are computed in float32 (their ~0.1 px resolution would fray the edges) and only
            the depth is returned in them.
        chunk_size: configurations per pass: ~1000 amortise the per-call overhead of torch on CPU; the
            work buffers grow with it (about 25 MB per 1000 at 64 x 48).
        scan: the rasteriser's silhouette scan (:class:`~rac_core.robot.raster.SilhouetteRasteriser`):
            ``compiled`` (CPU only) or ``torch``; None picks ``compiled`` on the CPU.

    Raises:
        ValueError: no camera, cameras of different resolutions or repeated names, a negative
            tolerance, a non-positive supersample, near plane or chunk size, a compiled scan off the CPU.
    """

    def __init__(
        self,
        spec: RobotSpec,
        cameras: Sequence[Camera],
        variant: RobotVariant | None = None,
        *,
        tolerance_px: float | None = None,
        supersample: int = 2,
        near: float = DEFAULT_NEAR,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        chunk_size: int = 1024,
        scan: Scan | None = None,
    ) -> None:
        if not cameras:
            raise ValueError("at least one camera is needed")
        sizes = {(c.height, c.width) for c in cameras}
        if len(sizes) != 1:
            raise ValueError(f"all cameras must have one resolution, got (H, W) = {sorted(sizes)}")
        names = [c.name for c in cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"camera names must be unique, got {names}")
        if tolerance_px is None:
            tolerance_px = spec.mask_tolerance_px
        if not (math.isfinite(tolerance_px) and tolerance_px >= 0):
            raise ValueError(f"tolerance_px must be finite and >= 0 (or None), got {tolerance_px}")
        if isinstance(supersample, bool) or not isinstance(supersample, int) or supersample < 1:
            raise ValueError(f"supersample must be an integer >= 1, got {supersample!r}")
        if not (math.isfinite(near) and near > 0):
            raise ValueError(f"near must be finite and > 0, got {near}")
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        if dtype not in (torch.float32, torch.float64, torch.float16, torch.bfloat16):
            raise ValueError(f"dtype must be float32, float64, float16 or bfloat16, got {dtype}")
        self.spec, self.variant = spec, variant
        self.cameras = tuple(cameras)
        (self.height, self.width), = sizes
        self.supersample, self.near, self.chunk_size = supersample, near, chunk_size
        self.device, self.dtype = torch.device(device), dtype
        self.scan = resolve_scan(scan, self.device)
        self._work_dtype = torch.float64 if dtype == torch.float64 else torch.float32
        self._kinematics: Kinematics | None = None

        triangles = link_triangles(spec, variant)
        self.link_names: tuple[str, ...] = tuple(triangles)
        welded = [weld(triangles[link]) for link in self.link_names]
        depths = _reference_depths(spec, variant, triangles, self.cameras)
        s = supersample
        to_samples = np.array([[s, 0.0, (s - 1) / 2], [0.0, s, (s - 1) / 2], [0.0, 0.0, 1.0]])  # Camera.with_resolution
        # Each camera simplifies the meshes to its own tolerance (cameras at one distance share them), so
        # that a view's masks do not depend on which other views are rendered with it.
        self.tolerance_px = tolerance_px
        by_tolerance: dict[float, SilhouetteRasteriser] = {}
        self._rasterisers: list[SilhouetteRasteriser] = []
        self._projections: list[torch.Tensor] = []  # [camera] -> [3, 4] world -> homogeneous sample coordinates
        self._eyes: list[torch.Tensor] = []  # [camera] -> [3] camera centre in the world
        for camera, depth in zip(self.cameras, depths):
            tolerance = round(tolerance_px * depth / float(min(camera.K[0, 0], camera.K[1, 1])), 6)  # metres
            if tolerance not in by_tolerance:
                meshes = [decimated(*mesh, tolerance) for mesh in welded]
                by_tolerance[tolerance] = SilhouetteRasteriser(meshes, self.device, self._work_dtype, self.scan)
            self._rasterisers.append(by_tolerance[tolerance])
            projection = to_samples @ camera.K @ camera.world_to_camera[:3]
            self._projections.append(torch.as_tensor(projection, dtype=self._work_dtype, device=self.device))
            self._eyes.append(torch.as_tensor(camera.center, dtype=self._work_dtype, device=self.device))

    @property
    def num_triangles(self) -> dict[str, int]:
        """Number of triangles rasterised per camera (after simplification)."""
        return {c.name: r.num_faces for c, r in zip(self.cameras, self._rasterisers)}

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
            dtype: camera z in metres of the nearest robot surface over each robot pixel's samples
            (within ``0.5 / supersample`` px of its centre), ``inf`` elsewhere. It is never behind the
            surface at the pixel centre by more than the surface's slope over that distance, so
            occlusion refinement with it errs towards keeping robot pixels.

        Raises:
            ValueError: missing links, poses of the wrong shape or batch size, or non-finite poses.
        """
        poses = self._stack_poses(link_poses)
        batch, links = poses.shape[:2]
        masks = torch.empty(batch, len(self.cameras), self.height, self.width, dtype=torch.bool, device=self.device)
        depth = torch.empty(masks.shape, dtype=self.dtype, device=self.device) if return_depth else None
        link_columns = poses.permute(2, 0, 1, 3).reshape(4, -1)  # [4, B * L * 4]: one GEMM per camera
        rotation, translation = poses[..., :3, :3], poses[..., :3, 3]  # [B, L, 3, 3], [B, L, 3]
        s = self.supersample
        size = (self.height * s, self.width * s)
        for v, (rasteriser, projection, eye) in enumerate(zip(self._rasterisers, self._projections, self._eyes)):
            pixel_from_link = (projection @ link_columns).view(3, batch, links, 4).permute(2, 3, 0, 1)  # [L, 4, 3, B]
            eye_in_link = torch.ones(links, 4, batch, dtype=poses.dtype, device=self.device)
            # the camera centre in each link's frame: R^T (c - t)
            eye_in_link[:, :3] = torch.einsum("blji,blj->lib", rotation, eye - translation)
            for start in range(0, batch, self.chunk_size):
                stop = min(batch, start + self.chunk_size)
                transforms = pixel_from_link[..., start:stop].contiguous(), eye_in_link[..., start:stop].contiguous()
                rasteriser.masks(*transforms, (self.height, self.width), self.near, s, out=masks[start:stop, v])
                if depth is not None:
                    samples = rasteriser.depth(*transforms, size, self.near)
                    depth[start:stop, v] = _pixel_depth(samples, masks[start:stop, v], s).to(self.dtype)
        return (masks, depth) if depth is not None else masks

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
        """[B, L, 4, 4] poses of :attr:`link_names` in the working dtype and device, checked."""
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
        stacked = torch.stack(poses, dim=1).to(device=self.device, dtype=self._work_dtype)
        if not torch.isfinite(stacked).all():
            bad = [link for link, pose in zip(self.link_names, poses) if not torch.isfinite(pose).all()]
            raise ValueError(f"poses of links {bad} have non-finite values")
        return stacked


def _pixel_depth(samples: torch.Tensor, mask: torch.Tensor, s: int) -> torch.Tensor:
    """[b, H s, W s] sample depths and [b, H, W] masks -> [b, H, W]: the nearest sample of each pixel where ``mask``, else
    ``inf``; a mask pixel without any covered sample (edge-on triangles) takes its 3 x 3 neighbourhood's."""
    depth = -F.max_pool2d(-samples[:, None], kernel_size=s, stride=s)[:, 0] if s > 1 else samples
    holes = mask & torch.isinf(depth)
    if holes.any():
        nearest = -F.max_pool2d(-depth[:, None], kernel_size=3, stride=1, padding=1)[:, 0]
        depth = torch.where(holes, nearest, depth)
    return torch.where(mask, depth, torch.full_like(depth, math.inf))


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
        z = z[z > 1e-3]
        depths.append(float(np.median(z)) if len(z) else float(np.linalg.norm(camera.center - np.asarray(spec.base_position))))
    return depths


def _geom_triangles(model: mujoco.MjModel, g: int) -> np.ndarray:
    """[T, 3, 3] triangles of geom ``g`` in the geom's own frame, wound counter-clockwise seen from
    outside: the rasteriser draws only the faces the camera sees from the front, as MuJoCo does."""
    kind, size = int(model.geom_type[g]), model.geom_size[g]
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[g]
        vert = model.mesh_vert[model.mesh_vertadr[mesh] : model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
        face = model.mesh_face[model.mesh_faceadr[mesh] : model.mesh_faceadr[mesh] + model.mesh_facenum[mesh]]
        return vert[face].astype(np.float64)
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64) * size
        quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
        return wind_outward(corners[[tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))]])
    # The round primitives as MuJoCo tessellates them: ``numslices`` facets around, ``numstacks`` bands.
    slices, stacks = int(model.vis.quality.numslices), int(model.vis.quality.numstacks)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        angle = 2.0 * np.pi * np.arange(slices) / slices
        ring = np.c_[np.cos(angle), np.sin(angle)] * size[0]
        top, bottom = np.c_[ring, np.full(slices, size[1])], np.c_[ring, np.full(slices, -size[1])]
        nxt = np.roll(np.arange(slices), -1)
        sides = np.concatenate([np.stack([top, bottom, bottom[nxt]], 1), np.stack([top, bottom[nxt], top[nxt]], 1)])
        caps = np.concatenate(
            [np.stack([np.tile([0, 0, z], (slices, 1)), rim, rim[nxt]], 1) for z, rim in ((size[1], top), (-size[1], bottom))]
        )
        return wind_outward(np.concatenate([sides, caps]))
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        theta, phi = np.meshgrid(np.linspace(0, np.pi, stacks + 1), np.linspace(0, 2 * np.pi, slices + 1), indexing="ij")
        grid = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1) * size[0]
        a, b, c, d = grid[:-1, :-1], grid[1:, :-1], grid[1:, 1:], grid[:-1, 1:]
        return wind_outward(np.concatenate([np.stack([a, b, c], -2).reshape(-1, 3, 3), np.stack([a, c, d], -2).reshape(-1, 3, 3)]))
    raise ValueError(f"geom {model.geom(g).name!r}: type {kind} is not supported by the mask renderer")
