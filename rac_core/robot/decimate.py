"""Mesh simplification by quadric-error edge collapse, for the torch mask renderer.

At 64 x 48 a robot link is a few dozen pixels across, while its meshes hold hundreds to thousands of
triangles; the mask renderer's cost grows with the number of mesh edges. :func:`decimate` merges the
two ends of an edge into one vertex, cheapest first, while the new vertex stays within ``tolerance``
of the planes of all the original triangles merged into it (Garland and Heckbert's quadric error: each
vertex carries the area-weighted sum of its planes' squared-distance forms, a 4 x 4 matrix, and a
collapse costs the area-weighted mean squared distance of the new vertex to them). Flat and gently curved
regions collapse to a few large triangles, sharp features and outlines stay. A collapse is refused when
it would flip a neighbouring triangle; open borders are held in place by planes through them
perpendicular to their triangle. Collapses may make the mesh non-manifold (the classic link-condition
test would refuse them): the mask rasteriser takes any triangle soup, and on the SO-101's vertex-clustered
meshes, full of non-manifold edges, that test stalls simplification at twice the triangles for the same
mask accuracy.

:func:`decimated` caches results in ``$RAC_CACHE_DIR/meshes`` (see :func:`~rac_core.robot.meshes.cache_dir`).
"""

from __future__ import annotations

import hashlib
import heapq
import io
import math

import numpy as np

from rac_core.io import atomic_write_bytes
from rac_core.robot.meshes import cache_dir

__all__ = ["decimate", "decimated"]

_BORDER_WEIGHT = 10.0  # border planes count this many times a triangle's plane: outlines keep their place
_MIN_COS = 0.2  # a collapse may turn a neighbouring triangle's normal by at most ~78 degrees
_MIN_FACES = 4  # a mesh keeps at least a tetrahedron's worth of triangles


def decimate(vertices: np.ndarray, faces: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Collapse edges of the mesh while the error stays within ``tolerance`` metres.

    Args:
        vertices: [V, 3] positions.
        faces: [T, 3] vertex indices (an indexed mesh, e.g. from :func:`~rac_core.robot.raster.weld`).
        tolerance: the largest root mean quadric error of a collapse, metres (>= 0): about how far a
            merged vertex may move off the original surface it stands for, on average.

    Returns:
        vertices [V', 3] float64 and faces [T', 3] int64 of the simplified mesh (unused vertices dropped).

    Raises:
        ValueError: bad shapes, indices out of range, or a negative or non-finite tolerance.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"need vertices [V, 3] and faces [T, 3], got {vertices.shape} and {faces.shape}")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"faces index vertices outside [0, {len(vertices)})")
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be finite and >= 0, got {tolerance}")
    if tolerance == 0 or len(faces) == 0:
        return vertices, faces
    return _Collapser(vertices, faces).run(tolerance**2)


def decimated(vertices: np.ndarray, faces: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`decimate`, cached on disk by the mesh's bytes and the tolerance."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    key = hashlib.sha1(vertices.tobytes() + faces.tobytes() + repr(float(tolerance)).encode() + b"qem4").hexdigest()[:20]
    path = cache_dir() / "meshes" / f"decimated-{key}.npz"
    if path.is_file():
        try:
            with np.load(path) as data:
                return data["vertices"], data["faces"]
        except (OSError, ValueError, KeyError):
            pass  # a damaged cache entry is recomputed
    out = decimate(vertices, faces, tolerance)
    buffer = io.BytesIO()
    np.savez(buffer, vertices=out[0], faces=out[1])
    atomic_write_bytes(path, buffer.getvalue())
    return out


class _Collapser:
    """The edge-collapse state: positions, quadrics, face lists per vertex, and a heap of candidates."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.position = [tuple(p) for p in vertices.tolist()]
        self.faces = [list(f) for f in faces.tolist()]
        self.face_alive = [True] * len(faces)
        self.face_count = len(faces)
        self.vertex_faces: list[set[int]] = [set() for _ in vertices]
        for f, corners in enumerate(self.faces):
            for c in corners:
                self.vertex_faces[c].add(f)
        corners = vertices[faces]
        normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        length = np.linalg.norm(normal, axis=1)
        normal = normal / np.maximum(length, 1e-300)[:, None]
        planes = np.c_[normal, -(normal * corners[:, 0]).sum(1)]
        planes[length <= 0] = 0.0
        # Area-weighted forms: a quadric's cost over the trace of its 3 x 3 part (the total area) is the
        # area-weighted mean squared distance to its planes, which does not grow as quadrics add up.
        area = 0.5 * length
        forms = area[:, None, None] * planes[:, :, None] * planes[:, None, :]  # [T, 4, 4]
        quadric = np.zeros((len(vertices), 4, 4))
        for k in range(3):
            np.add.at(quadric, faces[:, k], forms)
        # Border edges (one face) get a plane through them, perpendicular to that face.
        directed = np.stack([faces, np.roll(faces, -1, axis=1)], -1).reshape(-1, 2)
        key = np.sort(directed, axis=1)
        _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        border = np.flatnonzero(counts[inverse.reshape(-1)] == 1)
        if len(border):
            a, b = vertices[directed[border, 0]], vertices[directed[border, 1]]
            side = np.cross(b - a, normal[border // 3])
            side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-300)
            side_planes = np.c_[side, -(side * a).sum(1)]
            weight = _BORDER_WEIGHT * area[border // 3]
            side_forms = weight[:, None, None] * side_planes[:, :, None] * side_planes[:, None, :]
            np.add.at(quadric, directed[border, 0], side_forms)
            np.add.at(quadric, directed[border, 1], side_forms)
        self.quadric = [q for q in quadric]
        self.stamp = [0] * len(vertices)
        self.alive = [True] * len(vertices)
        self.heap: list[tuple[float, int, int, int, int, tuple[float, float, float]]] = []
        for i, j in np.unique(key, axis=0).tolist():
            self._push(i, j)

    def _push(self, i: int, j: int) -> None:
        cost, position = _best(self.quadric[i] + self.quadric[j], self.position[i], self.position[j])
        heapq.heappush(self.heap, (cost, i, j, self.stamp[i], self.stamp[j], position))

    def run(self, max_cost: float) -> tuple[np.ndarray, np.ndarray]:
        heap = self.heap
        while heap:
            cost, i, j, si, sj, position = heapq.heappop(heap)
            if cost > max_cost:
                break
            if not (self.alive[i] and self.alive[j]) or si != self.stamp[i] or sj != self.stamp[j]:
                continue  # stale: an end moved or went
            if self._collapse(i, j, position):
                neighbours = {c for f in self.vertex_faces[i] for c in self.faces[f]} - {i}
                for k in neighbours:
                    self._push(min(i, k), max(i, k))
        return self._result()

    def _collapse(self, i: int, j: int, position: tuple[float, float, float]) -> bool:
        """Merge j into i at ``position`` unless that flips a face."""
        fi, fj = self.vertex_faces[i], self.vertex_faces[j]
        shared = fi & fj
        if not shared or self.face_count - len(shared) < _MIN_FACES:
            return False
        for f in (fi | fj) - shared:
            corners = self.faces[f]
            old = [self.position[c] for c in corners]
            new = [position if c in (i, j) else self.position[c] for c in corners]
            n_old, n_new = _normal(*old), _normal(*new)
            norm = math.sqrt(_dot(n_old, n_old) * _dot(n_new, n_new))
            if norm == 0 or _dot(n_old, n_new) < _MIN_COS * norm:
                return False
        self.face_count -= len(shared)
        for f in shared:
            self.face_alive[f] = False
            for c in self.faces[f]:
                self.vertex_faces[c].discard(f)
        for f in fj - shared:
            self.faces[f] = [i if c == j else c for c in self.faces[f]]
        self.vertex_faces[i] = (fi | fj) - shared
        self.vertex_faces[j] = set()
        self.position[i] = position
        self.quadric[i] = self.quadric[i] + self.quadric[j]
        self.alive[j] = False
        self.stamp[i] += 1
        return True

    def _result(self) -> tuple[np.ndarray, np.ndarray]:
        faces = np.array([f for f, alive in zip(self.faces, self.face_alive) if alive], dtype=np.int64).reshape(-1, 3)
        used, inverse = np.unique(faces.reshape(-1), return_inverse=True)
        return np.array(self.position, dtype=np.float64)[used], inverse.reshape(-1, 3).astype(np.int64)


def _best(q: np.ndarray, a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, tuple[float, float, float]]:
    """Cost and position of the cheapest merge of a and b under quadric q: the quadric's minimum where it
    is well defined and not far from the edge, else the best of the ends and the midpoint."""
    candidates = [a, b, tuple((x + y) / 2 for x, y in zip(a, b))]
    A = q[:3, :3]
    det = np.linalg.det(A)
    scale = float(np.abs(A).max()) if A.size else 0.0
    if scale > 0 and abs(det) > 1e-9 * scale**3:
        x = tuple(np.linalg.solve(A, -q[:3, 3]).tolist())
        reach = math.dist(a, b)
        if math.dist(x, candidates[2]) <= 2.0 * reach:  # a far-off minimum means a near-singular quadric
            candidates.append(x)
    best_cost, best = math.inf, candidates[0]
    for p in candidates:
        v = np.array([p[0], p[1], p[2], 1.0])
        cost = float(v @ q @ v)
        if cost < best_cost:
            best_cost, best = cost, p
    total = float(q[0, 0] + q[1, 1] + q[2, 2])
    return max(best_cost, 0.0) / total if total > 0 else 0.0, best


def _normal(a: tuple[float, ...], b: tuple[float, ...], c: tuple[float, ...]) -> tuple[float, float, float]:
    u = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    v = (c[0] - a[0], c[1] - a[1], c[2] - a[2])
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def _dot(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
