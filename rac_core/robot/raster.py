"""Batched triangle-mesh silhouettes in torch: a scan-line rasteriser that only walks silhouette edges.

The silhouette of a set of triangles is where their *coverage count* is positive: how many triangles
seen from the front cover a sample (MuJoCo culls the ones seen from behind, which shows through open
meshes, meshes cut by the near plane and from a camera inside a mesh). Down a column of samples, each
such triangle adds +1 from its upper edge on and -1 from its lower edge on, so the count is the running
sum of these steps down the column. A mesh edge shared by two front-facing triangles is the upper edge
of one and the lower edge of the other: its steps cancel. Only edges between a front- and a back-facing
triangle (silhouette edges) and edges of a single triangle step the count. So rendering b poses is

1. every triangle's facing for all poses: whether its plane is positive at the camera centre (one small
   matmul per link, no projection needed);
2. every edge's step, the sum of its front-facing triangles, signed by their direction along the edge
   (gathers and adds on int64 words that hold 8 poses' bytes); the nonzero ones are the silhouette
   edges, a few percent of (edge, pose) pairs;
3. the silhouette edges' crossings with the sample columns, added as steps into difference images, and
   a running sum down the columns; then each pixel is set where at least half of its samples are.

The work grows with the number of edges and the silhouette's length, not with the triangles' area, and
the samples covered are the ones OpenGL covers for the same triangles, up to float rounding within about
1e-5 px of an edge: a sample is covered when its centre is inside a triangle, a centre on an edge counts
for the triangle right of or below it (OpenGL's top-left rule, but for ties on slanted edges), and
nothing nearer than the near plane is drawn: triangles crossing it are clipped, and the clipped
outlines' edges step the count as well. Links wholly outside the view are skipped.

On the CPU the masks are drawn by the same algorithm compiled, one loop per pose
(:mod:`~rac_core.robot.raster_scan`); the tensor form below is what runs on other devices.

:meth:`SilhouetteRasteriser.depth` rasterises every triangle's spans instead (slower, for depth images):
each covered sample gets the depth of the nearest triangle there.

Coordinates are *sample coordinates*: sample (row r, column c) has its centre at (u, v) = (c, r), and a
point with homogeneous sample coordinates (x, y, w) is at (x / w, y / w), w being its camera depth.

Why one module: edge set-up, scan-line coverage counting and the cache of simplified meshes are one
algorithm over shared tensors, with the invariants described above.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

__all__ = ["Scan", "SilhouetteRasteriser", "resolve_scan", "weld", "wind_outward"]


Scan = Literal["compiled", "torch"]


def resolve_scan(scan: Scan | None, device: torch.device) -> Scan:
    """The silhouette scan to use on ``device``: ``scan`` checked, or by default ``compiled`` on the CPU
    and ``torch`` elsewhere.

    Raises:
        ValueError: another name, or ``compiled`` off the CPU.
    """
    if scan is None:
        return "compiled" if device.type == "cpu" else "torch"
    if scan not in ("compiled", "torch") or (scan == "compiled" and device.type != "cpu"):
        raise ValueError(f"scan must be 'compiled' (CPU only) or 'torch', got {scan!r} on {device}")
    return scan


def weld(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An indexed mesh from a triangle soup ``[T, 3, 3]``: vertices ``[V, 3]`` (corners at exactly
    the same position merged) and faces ``[T', 3]`` int64, without the triangles that collapse.

    Raises:
        ValueError: ``triangles`` is not [T, 3, 3].
    """
    triangles = np.asarray(triangles, dtype=np.float64)
    if triangles.ndim != 3 or triangles.shape[1:] != (3, 3):
        raise ValueError(f"triangles must have shape [T, 3, 3], got {triangles.shape}")
    vertices, inverse = np.unique(triangles.reshape(-1, 3), axis=0, return_inverse=True)
    faces = inverse.reshape(-1, 3).astype(np.int64)
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return vertices, faces[keep]


def wind_outward(triangles: np.ndarray) -> np.ndarray:
    """Triangles [T, 3, 3] of a convex solid around the origin, each wound so its normal points outward
    (counter-clockwise seen from outside, the front faces the rasteriser draws)."""
    normal = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    inward = (normal * triangles.mean(1)).sum(1) < 0
    triangles = triangles.copy()
    triangles[inward] = triangles[inward][:, [0, 2, 1]]
    return triangles


@dataclass
class _Prepared:
    """One chunk's projected geometry (b poses), shared by masks and depth."""

    H: torch.Tensor  # [V, 3, b] homogeneous sample coordinates (x, y, w) of every vertex
    u: torch.Tensor  # [V, b] x / w
    v: torch.Tensor  # [V, b] y / w
    facing: torch.Tensor  # [T, b] int8: 1 for a face drawn (seen from the front), 0 if not
    clipped: torch.Tensor  # [K, 4, 3] homogeneous corners of the triangles cut by the near plane, clipped
    clipped_ids: torch.Tensor  # [K, 4] their corners' vertex ids, -1 for points on the near plane
    clipped_sign: torch.Tensor  # [K] int8 their facing
    clipped_pose: torch.Tensor  # [K] int64 their pose in the chunk


class SilhouetteRasteriser:
    """Masks (and depth images) of L rigid triangle meshes under b poses, one camera at a time.

    Args:
        meshes: per link, vertices ``[V_l, 3]`` (link frame, metres) and faces ``[T_l, 3]`` indexing them.
            Any triangle soup works; shared edges (welded vertices) make it fast.
        device: where the tables live and the work happens.
        dtype: float32 or float64.
        scan: how the silhouette edges are scanned: ``compiled``, one compiled loop per pose
            (:mod:`~rac_core.robot.raster_scan`, CPU only, about twice as fast there), or ``torch``, batched
            tensor operations on any device. None picks ``compiled`` on the CPU, else ``torch``. Both give
            the same masks up to rounding at samples on an edge; :meth:`depth` is torch's either way.

    It keeps its work buffers between calls (fresh ones of these sizes cost more in page faults than the
    work on them), so one instance must not be used by two threads at once.

    Raises:
        ValueError: no mesh, faces out of range, another dtype, or a compiled scan off the CPU.
    """

    def __init__(
        self,
        meshes: Sequence[tuple[np.ndarray, np.ndarray]],
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        scan: Scan | None = None,
    ) -> None:
        if not meshes:
            raise ValueError("at least one mesh is needed")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        self.device, self.dtype = torch.device(device), dtype
        self.scan = resolve_scan(scan, self.device)
        meshes = [
            (np.asarray(vertices, dtype=np.float64).reshape(-1, 3), np.asarray(faces, dtype=np.int64).reshape(-1, 3))
            for vertices, faces in meshes
        ]
        self._vertices: list[torch.Tensor] = []  # [V_l, 4] homogeneous
        self._planes: list[torch.Tensor] = []  # [T_l, 4]: unit normal n and -n . corner
        self._vertex_slices: list[slice] = []
        self._face_slices: list[slice] = []
        faces_all, edges = [], []
        vertex_start = face_start = 0
        for link, (vertices, faces) in enumerate(meshes):
            if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
                raise ValueError(f"mesh {link}: faces index vertices outside [0, {len(vertices)})")
            corners = vertices[faces]
            normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
            normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
            planes = np.c_[normal, -(normal * corners[:, 0]).sum(1)]
            self._vertices.append(torch.as_tensor(np.c_[vertices, np.ones(len(vertices))], dtype=dtype, device=self.device))
            self._planes.append(torch.as_tensor(planes, dtype=dtype, device=self.device))
            self._vertex_slices.append(slice(vertex_start, vertex_start + len(vertices)))
            self._face_slices.append(slice(face_start, face_start + len(faces)))
            faces_all.append(faces + vertex_start)
            edges.append(_edge_table(faces, vertex_start, face_start))
            vertex_start += len(vertices)
            face_start += len(faces)
        self.num_vertices, self.num_faces = vertex_start, face_start
        lows = [mesh[0].min(0) if len(mesh[0]) else np.zeros(3) for mesh in meshes]
        highs = [mesh[0].max(0) if len(mesh[0]) else np.zeros(3) for mesh in meshes]
        centres = [(lo + hi) / 2 for lo, hi in zip(lows, highs)]
        radii = [np.linalg.norm(mesh[0] - c, axis=1).max(initial=0.0) for mesh, c in zip(meshes, centres)]
        self._centres = torch.as_tensor(np.c_[np.array(centres), np.ones(len(centres))], dtype=dtype, device=self.device)  # [L, 4]
        self._radii = torch.as_tensor(np.array(radii) * (1 + 1e-6) + 1e-9, dtype=dtype, device=self.device)  # [L]
        self._face_starts = torch.tensor([f.start for f in self._face_slices], dtype=torch.int64, device=self.device)
        self._face_link = torch.repeat_interleave(torch.arange(len(meshes)), torch.tensor([f.stop - f.start for f in self._face_slices])).to(self.device)
        self._face_counts = torch.tensor([f.stop - f.start for f in self._face_slices], dtype=torch.int64, device=self.device)
        i, j = (np.concatenate([e[k] for e in edges]) for k in (0, 1))
        width = max(e[2].shape[1] for e in edges)
        refs = np.concatenate([np.pad(e[2], ((0, 0), (0, width - e[2].shape[1])), constant_values=_NO_FACE) for e in edges])
        # Face references -> rows of the biased facing table (see masks): f (runs i -> j), T + f (j -> i), 2T (none).
        T = self.num_faces
        rows = np.where(refs >= 0, refs, np.where(refs == _NO_FACE, 2 * T, T - refs - 1))
        # Edges on one or two faces first (the steps of most), then those on more, summed over all of them:
        # split into pairs, two sheets meeting at an edge would step the count without cancelling.
        multi = (refs != _NO_FACE).sum(1) > 2
        order = np.r_[np.flatnonzero(~multi), np.flatnonzero(multi)]

        def as_long(a: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(a, dtype=torch.int64, device=self.device)

        self._faces = as_long(np.concatenate(faces_all))
        self._edge_i, self._edge_j = as_long(i[order]), as_long(j[order])
        self._pair_rows = as_long(rows[~multi][:, :2].T.copy())  # [2, E2]
        self._multi_rows = as_long(rows[multi].T.copy())  # [K, E_m]
        self.num_edges, self.num_pair_edges = len(i), int((~multi).sum())
        # The compiled scan's tables: the same geometry as arrays, the edges' faces as ids with +1 / -1 for
        # a face running i -> j / j -> i (pads: face T, never drawn, with 0).
        ordered = refs[order]
        np_dtype = np.float32 if dtype == torch.float32 else np.float64
        self._scan_tables = (
            np.concatenate([mesh[0] for mesh in meshes]).astype(np_dtype),
            np.array([0] + [sl.stop for sl in self._vertex_slices], dtype=np.int64),
            torch.cat(self._planes).cpu().numpy(),
            np.concatenate(faces_all).astype(np.int64).reshape(-1, 3),
            np.array([0] + [sl.stop for sl in self._face_slices], dtype=np.int64),
            self._centres.cpu().numpy(),
            self._radii.cpu().numpy(),
            i[order].astype(np.int64),
            j[order].astype(np.int64),
            np.where(ordered >= 0, ordered, np.where(ordered == _NO_FACE, T, -ordered - 1)).astype(np.int64),
            np.where(ordered == _NO_FACE, 0, np.where(ordered >= 0, 1, -1)).astype(np.int8),
            self.num_pair_edges,
        )
        self._buffers: dict[str, torch.Tensor] = {}
        self._clean = False  # whether the kept difference buffer is all zero

    # ------------------------------------------------------------------ public
    def masks(
        self,
        pixel_from_link: torch.Tensor,
        eye_in_link: torch.Tensor,
        size: tuple[int, int],
        near: float,
        supersample: int = 1,
        out: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Masks of b poses: a pixel is set where at least half of its s x s samples are covered.

        Args:
            pixel_from_link: [L, 4, 3, b] per link and pose, the transposed 3 x 4 map from link-frame
                homogeneous points to homogeneous sample coordinates (x, y, w) of the (H s) x (W s) grid.
            eye_in_link: [L, 4, b] the camera centre in each link's frame, homogeneous (last entry 1).
            size: (H, W) pixels.
            near: near-plane depth, metres (> 0): nothing nearer is drawn.
            supersample: s, samples per pixel along each axis.
            out: optional [b, H, W] bool tensor to write into (any strides).

        Returns:
            [b, H, W] bool (``out`` if given).

        Raises:
            ValueError: tensors of the wrong shape, a bad ``near`` or ``supersample``.
        """
        if isinstance(supersample, bool) or not isinstance(supersample, int) or supersample < 1:
            raise ValueError(f"supersample must be an integer >= 1, got {supersample!r}")
        self._check(pixel_from_link, eye_in_link, near)
        H, W = size
        g = supersample
        rows, cols = H * g, W * g
        b = pixel_from_link.shape[-1]
        if out is None:
            out = torch.empty(b, H, W, dtype=torch.bool, device=self.device)
        if self.scan == "compiled":
            self._compiled_masks(pixel_from_link.numpy(), eye_in_link.numpy(), near, g, out.numpy())
            return out
        # Poses padded to a power of two (at least 8, a word of bytes): flat indices split into (edge, pose)
        # by shifts.
        bits = max(b - 1, 7).bit_length()
        if b < 1 << bits:
            pad = (1 << bits) - b
            pixel_from_link = torch.cat([pixel_from_link, pixel_from_link[..., -1:].expand(*pixel_from_link.shape[:-1], pad)], -1)
            eye_in_link = torch.cat([eye_in_link, eye_in_link[..., -1:].expand(*eye_in_link.shape[:-1], pad)], -1)
        bp = 1 << bits
        prepared = self._prepare(pixel_from_link, eye_in_link, near, (rows, cols))
        # Facings (1 drawn, 0 not) signed by the face's direction along an edge and biased by one, so that 8
        # poses' sums fit the bytes of one int64 without carries: row f holds facing + 1 (face f runs
        # i -> j along edge (i, j)), row T + f 1 - facing (j -> i), row 2T 1 (no face). An edge's step is the sum of its K rows minus K; xor with K makes it 0 exactly
        # where the step is, and the words are an eighth of the gathers and adds.
        T, facing = self.num_faces, prepared.facing
        biased = self._scratch("biased", (2 * T + 1) * bp, torch.int8).view(2 * T + 1, bp)
        torch.add(facing, 1, out=biased[:T])
        torch.sub(1, facing, out=biased[T : 2 * T])
        biased[2 * T] = 1
        words = biased.view(torch.int64)
        E2 = self.num_pair_edges
        steps = self._scratch("steps", self.num_edges * bp // 8, torch.int64).view(self.num_edges, bp // 8)
        torch.index_select(words, 0, self._pair_rows[0], out=steps[:E2])
        steps[:E2] += words.index_select(0, self._pair_rows[1])
        steps[:E2].bitwise_xor_(2 * _ONES)
        K = len(self._multi_rows)
        if self.num_edges > E2:
            multi = steps[E2:]
            torch.index_select(words, 0, self._multi_rows[0], out=multi)
            for face_rows in self._multi_rows[1:]:
                multi += words.index_select(0, face_rows)
            multi.bitwise_xor_(K * _ONES)
        flat = steps.view(torch.int8).view(-1)  # [E * bp]: (edge, pose) -> (step + K) ^ K
        index = flat.nonzero().squeeze(1)  # the silhouette edges' (edge, pose) pairs: the costliest step
        step = flat.index_select(0, index)
        pairs = int((index < E2 * bp).sum()) if self.num_edges > E2 else len(index)  # index is sorted
        step[:pairs].bitwise_xor_(2).sub_(2)
        step[pairs:].bitwise_xor_(K).sub_(K)
        edge = index >> bits
        pose = index.bitwise_and_(bp - 1)
        a = self._edge_i.index_select(0, edge).bitwise_left_shift_(bits).add_(pose)
        c = self._edge_j.index_select(0, edge).bitwise_left_shift_(bits).add_(pose)
        u, v = prepared.u.view(-1), prepared.v.view(-1)
        # The edges' ends (u, v of the anchor, u, v of the other end), then the clipped outlines' edges.
        n_mesh, n_outline = len(index), 4 * len(prepared.clipped)
        n = n_mesh + n_outline
        ends = self._scratch("ends", 4 * n, u.dtype).view(4, n)
        for row, (coordinate, at) in enumerate(((u, a), (v, a), (u, c), (v, c))):
            torch.index_select(coordinate, 0, at, out=ends[row, :n_mesh])
        steps_all = self._scratch("step", n, torch.int8)
        poses_all = self._scratch("pose", n, torch.int64)
        # Scanning down the columns, edge (i, j) steps the count by -sgn(u_j - u_i) * the sum over its
        # faces of facing * (+1 if the face runs i -> j, -1 if j -> i).
        torch.mul(step, torch.sign(ends[0, :n_mesh] - ends[2, :n_mesh]).to(torch.int8), out=steps_all[:n_mesh])
        poses_all[:n_mesh] = pose
        if n_outline:
            *outline_ends, outline_step, outline_pose = _outline_edges(prepared)
            ends[:, n_mesh:] = torch.stack(outline_ends)
            steps_all[n_mesh:], poses_all[n_mesh:] = outline_step, outline_pose
        # Difference images indexed (row, column % g, pose, column // g) with a spare row for the steps below
        # the image, summed down the columns: one add of contiguous blocks per row (cumsum along a dimension
        # is several times slower), and a pixel's samples and the output's rows are contiguous blocks too.
        # The buffer is kept zero between calls (the scattered entries are reset) so that it needs no fill.
        # int8 counts wrap beyond 127 layers of triangles over one sample.
        block = g * bp * W
        diff = self._zeros((rows + 1) * block)
        index = _scan(ends, steps_all, poses_all, bp, H, W, g, diff, self._scratch)
        diff = diff.view(rows + 1, block)
        count = self._scratch("count", rows * block, torch.int8).view(rows, block)
        count_rows, diff_rows = count.unbind(0), diff.unbind(0)  # the views made once, not per row
        count_rows[0].copy_(diff_rows[0])
        for row in range(1, rows):
            torch.add(count_rows[row - 1], diff_rows[row], out=count_rows[row])
        if index is not None and len(index) * 32 < diff.numel():
            diff.view(-1).index_fill_(0, index, 0)  # fewer writes than a fill of the whole buffer
        elif index is not None:
            diff.zero_()
        self._clean = True
        # Covered samples: count > 0 (int8 -> bool copies are several times faster than clamps); a count of
        # -1, which rounding can leave on a sliver, counts as covered there.
        covered = self._scratch("covered", rows * block, torch.bool).view(rows, block)
        covered.copy_(count)
        samples = covered.view(torch.uint8).view(H, g, g, bp, W)  # [pixel row, sample row, sample column, pose, W]
        pixels = torch.sum(samples, (1, 2), dtype=torch.uint8, out=self._scratch("pixels", H * bp * W, torch.uint8).view(H, bp, W))
        if g == 2:  # 0..4 samples: (n + 2) >> 2 is 1 exactly when n >= 2 (int8 shifts beat comparisons)
            inside = pixels.add_(2).bitwise_right_shift_(2)
        else:
            inside = (pixels.to(torch.int16).mul_(2) >= g * g).view(torch.uint8)
        out.view(torch.uint8).copy_(inside[:, :b].transpose(0, 1))  # [b, H, W] from [H, b, W]: contiguous W rows
        return out

    def _compiled_masks(self, pixel_from_link: np.ndarray, eye_in_link: np.ndarray, near: float, g: int, out: np.ndarray) -> None:
        """:meth:`masks` by :func:`~rac_core.robot.raster_scan.render_masks`, its poses split over as many
        threads as torch may use (the kernel releases the GIL and keeps its buffers to itself)."""
        from rac_core.robot.raster_scan import render_masks  # compiled on first use, cached on disk

        near_array = np.array([near], dtype=self._scan_tables[0].dtype)
        b = out.shape[0]
        workers = max(1, min(torch.get_num_threads(), b // _POSES_PER_THREAD))
        if workers == 1:
            render_masks(pixel_from_link, eye_in_link, *self._scan_tables, near_array, g, out)
            return
        bounds = np.linspace(0, b, workers + 1).astype(int)
        parts = [
            _thread_pool().submit(
                render_masks, pixel_from_link[..., lo:hi], eye_in_link[..., lo:hi], *self._scan_tables, near_array, g, out[lo:hi]
            )
            for lo, hi in zip(bounds[:-1], bounds[1:])
        ]
        for part in parts:
            part.result()

    def _zeros(self, numel: int) -> torch.Tensor:
        """The kept difference buffer's first ``numel`` entries, all zero (a fresh one if it is missing,
        too small or was left dirty by an exception)."""
        buffer = self._buffers.get("diff")
        if buffer is None or buffer.numel() < numel:
            buffer = torch.zeros(numel, dtype=torch.int8, device=self.device)
            self._buffers["diff"] = buffer
        elif not self._clean:
            buffer.zero_()
        self._clean = False
        return buffer[:numel]

    def _scratch(self, name: str, numel: int, dtype: torch.dtype) -> torch.Tensor:
        """A kept buffer of at least ``numel`` elements (its first ``numel``, contents undefined)."""
        buffer = self._buffers.get(name)
        if buffer is None or buffer.numel() < numel or buffer.dtype != dtype:
            buffer = torch.empty(numel, dtype=dtype, device=self.device)
            self._buffers[name] = buffer
        return buffer[:numel]

    def depth(
        self, pixel_from_link: torch.Tensor, eye_in_link: torch.Tensor, size: tuple[int, int], near: float
    ) -> torch.Tensor:
        """Camera depth (metres) of the nearest triangle at each sample of the (rows, columns) = ``size``
        grid, ``inf`` where there is none; the other arguments as in :meth:`masks`. Returns
        [b, rows, columns] in the rasteriser's dtype. The spans are computed per triangle (rows of
        samples), so the covered samples can differ from the masks' where a sample centre is within
        rounding of an edge."""
        rows, cols = size
        prepared = self._prepare(pixel_from_link, eye_in_link, near, size)
        b = pixel_from_link.shape[-1]
        index = prepared.facing.reshape(-1).nonzero().squeeze(1)  # culled and edge-on faces are 0
        face = torch.div(index, b, rounding_mode="floor")
        pose = index - face * b
        flat = self._faces.index_select(0, face).mul_(b).add_(pose[:, None])  # [K, 3] into [V * b]
        u, v, w = prepared.u.view(-1)[flat], prepared.v.view(-1)[flat], prepared.H[:, 2].reshape(-1)[flat]
        if len(prepared.clipped):  # the clipped outlines as fans (0, 1, 2), (0, 2, 3); the second is empty for a triangle
            fan = prepared.clipped[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 3, 3)
            u = torch.cat([u, fan[..., 0] / fan[..., 2]])
            v = torch.cat([v, fan[..., 1] / fan[..., 2]])
            w = torch.cat([w, fan[..., 2]])
            pose = torch.cat([pose, prepared.clipped_pose.repeat_interleave(2)])
        out = torch.full((b * rows * cols,), math.inf, dtype=self.dtype, device=self.device)
        _fill_spans(u, v, w, pose, rows, cols, out)
        return out.view(b, rows, cols)

    # ------------------------------------------------------------------ internals
    def _check(self, pixel_from_link: torch.Tensor, eye_in_link: torch.Tensor, near: float) -> None:
        L = len(self._vertices)
        b = pixel_from_link.shape[-1] if pixel_from_link.ndim else 0
        if pixel_from_link.shape != (L, 4, 3, b) or eye_in_link.shape != (L, 4, b) or b == 0:
            raise ValueError(
                f"expected pixel_from_link [{L}, 4, 3, b] and eye_in_link [{L}, 4, b] with b >= 1, got "
                f"{tuple(pixel_from_link.shape)} and {tuple(eye_in_link.shape)}"
            )
        if not (math.isfinite(near) and near > 0):
            raise ValueError(f"near must be finite and > 0, got {near}")

    def _prepare(self, pixel_from_link: torch.Tensor, eye_in_link: torch.Tensor, near: float, size: tuple[int, int]) -> _Prepared:
        self._check(pixel_from_link, eye_in_link, near)
        b = pixel_from_link.shape[-1]
        # Kept buffers throughout: on CPU a fresh tensor of a megabyte costs more in page faults than the
        # arithmetic on it.
        H = self._scratch("H", self.num_vertices * 3 * b, self.dtype).view(self.num_vertices, 3, b)
        plane = self._scratch("plane", self.num_faces * b, self.dtype).view(self.num_faces, b)
        for link, (vertices, planes) in enumerate(zip(self._vertices, self._planes)):
            torch.matmul(vertices, pixel_from_link[link].reshape(4, 3 * b), out=H[self._vertex_slices[link]].view(-1, 3 * b))
            torch.matmul(planes, eye_in_link[link], out=plane[self._face_slices[link]])
        w = H[:, 2]
        u = torch.div(H[:, 0], w, out=self._scratch("u", self.num_vertices * b, self.dtype).view(-1, b))
        v = torch.div(H[:, 1], w, out=self._scratch("v", self.num_vertices * b, self.dtype).view(-1, b))
        # The camera is in front of a face when its plane is positive there. Faces seen from behind are
        # not drawn (facing 0), as OpenGL culls them in MuJoCo: it shows through holes in open meshes, cut
        # ones at the near plane and from a camera inside a mesh.
        facing = self._scratch("facing", self.num_faces * b, torch.int8).view(self.num_faces, b)
        facing.copy_(plane.sign_().clamp_(min=0))
        clipped = torch.empty(0, 4, 3, dtype=self.dtype, device=self.device)
        clipped_ids = torch.empty(0, 4, dtype=torch.int64, device=self.device)
        clipped_sign = torch.empty(0, dtype=torch.int8, device=self.device)
        clipped_pose = torch.empty(0, dtype=torch.int64, device=self.device)
        # Links wholly outside one of the image's side planes, or nearer than the near plane, are not drawn.
        cull = self._outside(pixel_from_link, size)
        too_near = torch.stack([w[rows].amin(0) if rows.stop > rows.start else w.new_full((b,), math.inf) for rows in self._vertex_slices]) < near  # [L, b]
        if bool(too_near.any()):
            cull |= torch.stack([w[rows].amax(0) if rows.stop > rows.start else w.new_full((b,), -math.inf) for rows in self._vertex_slices]) < near
        if bool(cull.any()):
            facing *= (~cull).to(torch.int8).index_select(0, self._face_link)
        cut = too_near & ~cull
        if bool(cut.any()):
            clipped, clipped_ids, clipped_sign, clipped_pose = self._clip(cut, H, facing, near)
        return _Prepared(H, u, v, facing, clipped, clipped_ids, clipped_sign, clipped_pose)

    def _outside(self, pixel_from_link: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        """[L, b] bool: the link's bounding sphere lies wholly beyond one of the four planes through the
        camera centre and the image's borders (half a sample outside the outermost sample centres)."""
        rows, cols = size
        L, b = pixel_from_link.shape[0], pixel_from_link.shape[-1]
        centre = torch.bmm(self._centres[:, None], pixel_from_link.reshape(L, 4, 3 * b)).view(L, 3, b)
        x, y, w = centre.unbind(1)
        # A side plane's value a . (x, y, w) changes by |a . G| per metre, G the 3 x 3 part of the map:
        # a rotation times the same intrinsics for every link and pose, so one pose gives it.
        G = pixel_from_link[0, :3, :, 0]  # [3 (link axes), 3 (x, y, w)]
        gx, gy, gw = G.unbind(1)
        sides = (
            (x + 0.5 * w, gx + 0.5 * gw),  # left of u = -0.5
            ((cols - 0.5) * w - x, (cols - 0.5) * gw - gx),  # right of u = cols - 0.5
            (y + 0.5 * w, gy + 0.5 * gw),  # above v = -0.5
            ((rows - 0.5) * w - y, (rows - 0.5) * gw - gy),  # below v = rows - 0.5
        )
        outside = torch.zeros(L, b, dtype=torch.bool, device=self.device)
        for value, gradient in sides:
            outside |= value < -gradient.norm() * self._radii[:, None]
        return outside

    def _clip(
        self, too_near: torch.Tensor, H: torch.Tensor, facing: torch.Tensor, near: float
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Cull the faces that reach nearer than ``near`` (their ``facing`` [T, b] is set to 0) in the
        (link, pose) pairs flagged by ``too_near`` [L, b], and return those cut by the near plane, clipped
        (:func:`_clip_near`: outlines and their vertex ids), with their facing [K] int8 and pose [K]."""
        b = H.shape[-1]
        link, pose = too_near.nonzero(as_tuple=True)  # [P]
        sizes = self._face_counts.index_select(0, link)
        pair = torch.repeat_interleave(sizes)  # [M]: the faces of every flagged pair
        first = torch.cumsum(sizes, 0) - sizes
        face = (self._face_starts.index_select(0, link) - first).index_select(0, pair) + torch.arange(len(pair), device=self.device)
        pose = pose.index_select(0, pair)
        ids = self._faces.index_select(0, face)  # [M, 3]
        inside = H[:, 2].reshape(-1)[ids * b + pose[:, None]] >= near  # [M, 3]
        corners_in_front = inside.sum(1)
        culled = (corners_in_front < 3).nonzero().squeeze(1)
        flat = facing.view(-1)
        at = face.index_select(0, culled) * b + pose.index_select(0, culled)
        kept = flat.index_select(0, at)
        flat.index_fill_(0, at, 0)
        crossing = (corners_in_front.index_select(0, culled) > 0) & (kept != 0)  # cut and seen from the front
        cut = culled[crossing]
        kept = kept[crossing]
        ids, pose = ids.index_select(0, cut), pose.index_select(0, cut)  # [K, 3], [K]
        corners = H.view(-1)[(ids[:, :, None] * 3 + torch.arange(3, device=ids.device)) * b + pose[:, None, None]]
        outline, outline_ids = _clip_near(corners, ids, near)
        return outline, outline_ids, kept, pose


_POSES_PER_THREAD = 64  # a 2-way hand-off costs ~70 us here, 64 masks 0.3-1.6 ms
_pool: ThreadPoolExecutor | None = None


def _thread_pool() -> ThreadPoolExecutor:
    """The process's threads for the compiled scan, started on first use."""
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=os.cpu_count() or 1, thread_name_prefix="rac-raster")
    return _pool


_NO_FACE = -(2**62)  # face reference of a missing second face
_ONES = 0x0101010101010101  # the byte 1 in every lane of an int64


def _edge_table(faces: np.ndarray, vertex_start: int, face_start: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges of one mesh: endpoints i < j [E] (global vertex ids) and references to all their faces,
    [E, K] for K the most faces on one edge: f + face_start if the face runs i -> j, -(f + face_start) - 1
    if j -> i, _NO_FACE to pad."""
    T = len(faces)
    if T == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros((0, 2), dtype=np.int64)
    start, end = faces, np.roll(faces, -1, axis=1)  # directed edges start -> end, [T, 3]
    lo, hi = np.minimum(start, end).ravel(), np.maximum(start, end).ravel()
    face = np.repeat(np.arange(T) + face_start, 3)
    ref = np.where(start.ravel() == lo, face, -face - 1)
    order = np.lexsort((hi, lo))
    lo, hi, ref = lo[order], hi[order], ref[order]
    first = np.ones(len(lo), dtype=bool)
    first[1:] = (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])
    edge = np.cumsum(first) - 1
    rank = np.arange(len(lo)) - np.flatnonzero(first)[edge]
    refs = np.full((int(edge[-1]) + 1, max(2, int(rank.max()) + 1)), _NO_FACE, dtype=np.int64)
    refs[edge, rank] = ref
    return lo[first] + vertex_start, hi[first] + vertex_start, refs


def _crossing_point(a: torch.Tensor, c: torch.Tensor, ia: torch.Tensor, ic: torch.Tensor, near: float) -> torch.Tensor:
    """Where segments a -> c ([..., 3] homogeneous, vertex ids ia, ic) cross w = near, computed from the
    lower id's end so that both triangles sharing the edge get the same point, bit for bit."""
    swap = (ia > ic)[..., None]
    lo, hi = torch.where(swap, c, a), torch.where(swap, a, c)
    t = (lo[..., 2:] - near) / (lo[..., 2:] - hi[..., 2:])
    return lo + t * (hi - lo)


def _clip_near(corners: torch.Tensor, ids: torch.Tensor, near: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Triangles [K, 3, 3] (homogeneous corners, vertex ids [K, 3]) with one or two corners at w >= near,
    clipped to w >= near: outlines [K, 4, 3] in the triangle's winding (a triangle repeats its first
    corner) and their vertex ids [K, 4] (-1 for points on the near plane)."""
    inside = corners[..., 2] >= near
    # Roll each triangle so that corner 0 is the odd one out: the only one in front, or the only one behind.
    odd = inside ^ (inside.sum(1) == 2)[:, None]
    shift = (odd[:, 1].long() + 2 * odd[:, 2].long())[:, None]
    order = (shift + torch.arange(3, device=ids.device)) % 3
    p = torch.gather(corners, 1, order[..., None].expand(-1, -1, 3))
    i = torch.gather(ids, 1, order)
    x01 = _crossing_point(p[:, 0], p[:, 1], i[:, 0], i[:, 1], near)
    x20 = _crossing_point(p[:, 2], p[:, 0], i[:, 2], i[:, 0], near)
    one = inside.gather(1, shift)  # [K, 1]: corner 0 is the one in front
    none = torch.full_like(i[:, 0], -1)
    outline = torch.where(
        one[..., None],
        torch.stack([p[:, 0], x01, x20, p[:, 0]], 1),  # corner 0, then along the near plane
        torch.stack([x01, p[:, 1], p[:, 2], x20], 1),  # corner 0 cut off
    )
    outline_ids = torch.where(one, torch.stack([i[:, 0], none, none, i[:, 0]], 1), torch.stack([none, i[:, 1], i[:, 2], none], 1))
    return outline, outline_ids


def _outline_edges(prepared: _Prepared) -> tuple[torch.Tensor, ...]:
    """The clipped outlines' edges for :func:`_scan`: anchor u, v, other end u, v, step, pose ([4K] each).

    An edge is anchored at its lower vertex id (as the mesh edges are) or at its original vertex, so an
    edge shared with another triangle crosses the columns at bit-identical rows."""
    outline, ids = prepared.clipped, prepared.clipped_ids
    u, v = outline[..., 0] / outline[..., 2], outline[..., 1] / outline[..., 2]  # [K, 4]
    nxt = [1, 2, 3, 0]
    pu, pv, qu, qv = u, v, u[:, nxt], v[:, nxt]
    step = prepared.clipped_sign[:, None] * torch.sign(pu - qu).to(torch.int8)  # -facing * sgn(u_end - u_start)
    key = torch.where(ids < 0, torch.full_like(ids, 2**62), ids)
    flip = key[:, nxt] < key
    au, av = torch.where(flip, qu, pu), torch.where(flip, qv, pv)
    cu, cv = torch.where(flip, pu, qu), torch.where(flip, pv, qv)
    pose = prepared.clipped_pose[:, None].expand(-1, 4)
    return au.reshape(-1), av.reshape(-1), cu.reshape(-1), cv.reshape(-1), step.reshape(-1), pose.reshape(-1)


def _scan(
    ends: torch.Tensor, step: torch.Tensor, pose: torch.Tensor, b: int, H: int, W: int, g: int,
    diff: torch.Tensor, scratch: Callable[[str, int, torch.dtype], torch.Tensor],
) -> torch.Tensor | None:
    """Add each edge's ``step`` (int8) at its crossing with every sample column it spans into ``diff``, the
    flattened [H g + 1, g, b, W] int8 difference images (sample column c at [.., c % g, .., c // g], a
    spare last row); return the flat indices added at, or None if there were none.

    ``ends`` [4, S] holds (u, v) of each edge's anchor and (u, v) of its other end in sample coordinates,
    ``pose`` [S] its pose. Column c is spanned when min(u) <= c < max(u) (a column through a vertex counts
    for the edge right of it) and crossed at row ceil(v) (a sample on an edge counts as below it). The
    arithmetic is float, exact for indices below 2**24 (float64 beyond)."""
    ua, va, uc, vc = ends
    rows, cols = H * g, W * g
    dtype = ua.dtype if (rows + 1) * g * b * W < 2**24 else torch.float64
    c0 = torch.ceil(torch.minimum(ua, uc)).clamp_(0, cols)
    count = torch.ceil(torch.maximum(ua, uc)).clamp_(0, cols).sub_(c0).to(torch.int64)
    edge = torch.repeat_interleave(count)  # [N] the edge of each crossing
    n = len(edge)
    if n == 0:
        return None
    # Per edge: first column minus the edge's first crossing's rank, anchor, slope, pose offset.
    table = scratch("table", 5 * len(ua), dtype).view(5, -1)
    table[0] = c0.sub_(torch.cumsum(count, 0).sub_(count).to(c0.dtype))
    table[1], table[2] = ua, va
    torch.sub(vc, va, out=table[3]).div_(uc - ua)  # unused (never gathered) where no column is crossed
    torch.mul(pose, W, out=table[4])
    crossing = scratch("crossing", 5 * n, dtype).view(5, n)
    for row in range(5):
        torch.index_select(table[row], 0, edge, out=crossing[row])
    column = crossing[0].add_(torch.arange(n, dtype=dtype, device=edge.device))
    index = crossing[1].neg_().add_(column).mul_(crossing[3]).add_(crossing[2])  # v at the column
    index.ceil_().clamp_(0, rows).mul_(g * b * W).add_(crossing[4])  # row term + pose term
    half = torch.add(column, 0.5, out=crossing[3]).mul_(1.0 / g).floor_()  # c // g, exactly
    index.add_(half).add_(column.sub_(half, alpha=g), alpha=b * W)  # + c // g + (c % g) * b W
    flat = scratch("flat", n, torch.int64)
    flat.copy_(index)
    diff.index_add_(0, flat, step.index_select(0, edge))
    return flat


def _fill_spans(
    u: torch.Tensor, v: torch.Tensor, w: torch.Tensor, pose: torch.Tensor, rows: int, cols: int, out: torch.Tensor
) -> None:
    """Rasterise triangles with corners (u, v) [K, 3] in sample coordinates and depths w [K, 3] (all at or
    beyond the near plane) for poses ``pose`` [K]: lower ``out`` [b * rows * cols] to each covered
    sample's depth, with the coverage rules of :func:`_scan`."""
    v_sorted, order = torch.sort(v, dim=1, stable=True)
    u_sorted, w_sorted = torch.gather(u, 1, order), torch.gather(w, 1, order)
    (ut, um, ub), (vt, vm, vb) = u_sorted.unbind(1), v_sorted.unbind(1)
    r0 = torch.ceil(vt).clamp_(0, rows)
    count = (torch.ceil(vb).clamp_(0, rows) - r0).to(torch.int64)
    tri = torch.repeat_interleave(count)
    if len(tri) == 0:
        return
    first = torch.cumsum(count, 0) - count
    row = r0[tri] + (torch.arange(len(tri), device=tri.device) - first[tri]).to(r0.dtype)
    long = ut[tri] + (row - vt[tri]) * ((ub - ut) / (vb - vt))[tri]
    short = torch.where(
        row < vm[tri],
        ut[tri] + (row - vt[tri]) * ((um - ut) / (vm - vt))[tri],
        um[tri] + (row - vm[tri]) * ((ub - um) / (vb - vm))[tri],
    )
    c0 = torch.ceil(torch.minimum(long, short)).clamp_(0, cols)
    width = (torch.ceil(torch.maximum(long, short)).clamp_(0, cols) - c0).to(torch.int64)
    span = torch.repeat_interleave(width)
    if len(span) == 0:
        return
    first = torch.cumsum(width, 0) - width
    col = c0[span] + (torch.arange(len(span), device=span.device) - first[span]).to(c0.dtype)
    row, k = row[span], tri[span]
    # 1 / depth is affine in sample coordinates over a planar triangle
    q = 1.0 / w_sorted
    du1, dv1, dq1 = um - ut, vm - vt, q[:, 1] - q[:, 0]
    du2, dv2, dq2 = ub - ut, vb - vt, q[:, 2] - q[:, 0]
    det = du1 * dv2 - du2 * dv1
    det = torch.where(det == 0, torch.ones_like(det), det)
    a, c = (dq1 * dv2 - dq2 * dv1) / det, (du1 * dq2 - du2 * dq1) / det
    inv = q[k, 0] + a[k] * (col - ut[k]) + c[k] * (row - vt[k])
    inv = torch.minimum(torch.maximum(inv, q.amin(1)[k]), q.amax(1)[k])  # within the corners' depths
    index = (pose[k] * rows + row.to(torch.int64)) * cols + col.to(torch.int64)
    out.scatter_reduce_(0, index, 1.0 / inv, reduce="amin")
