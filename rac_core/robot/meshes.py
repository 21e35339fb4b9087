"""Rendering-resolution robot meshes: DAE files converted to STL, dense STL files decimated, once and cached.

Some URDFs ship scanned or CAD-exported meshes with hundreds of thousands of triangles (the SO-101
has 322k), which makes software rendering at 64 x 48 cost ~150 ms per frame for no visible gain.
Meshes above a face budget are simplified by vertex clustering (vertices merged on a 5 mm grid,
collapsed triangles dropped) into a cache folder; the MuJoCo
model, and therefore the torch mask renderer that reads MuJoCo's compiled meshes, use the result,
so images and masks stay consistent.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from rac_core.io import atomic_write_bytes

__all__ = ["MAX_RENDER_FACES", "CLUSTER_CELL", "CONVERTED", "cache_dir", "read_stl", "cluster_vertices", "converted_mesh", "render_mesh"]

MAX_RENDER_FACES = 2000  # meshes with more triangles are simplified
CLUSTER_CELL = 0.005  # metres; about one pixel of the 64 x 48 views at the robot


def cache_dir() -> Path:
    """``$RAC_CACHE_DIR`` or ``~/.cache/rac``."""
    return Path(os.environ.get("RAC_CACHE_DIR", Path.home() / ".cache" / "rac"))


_RECORD = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])  # one binary STL triangle


def _binary_face_count(data: bytes) -> int | None:
    """Triangle count of binary STL bytes, or None if they are not binary STL."""
    if len(data) < 84:
        return None
    count = int(np.frombuffer(data[80:84], dtype="<u4")[0])
    return count if len(data) == 84 + _RECORD.itemsize * count else None


def read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``[N, 3]`` float64 and faces ``[F, 3]`` int of a binary or ASCII STL file."""
    data = path.read_bytes()
    if _binary_face_count(data) is not None:
        records = np.frombuffer(data[84:], dtype=_RECORD)
        corners = records["v"].reshape(-1, 3).astype(np.float64)
    else:
        try:
            text = data.decode("ascii")
        except UnicodeDecodeError:
            raise ValueError(f"{path}: neither a binary nor an ASCII STL file") from None
        corners = np.array([line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")], dtype=np.float64)
        if len(corners) == 0 or len(corners) % 3:
            raise ValueError(f"{path}: ASCII STL without whole triangles")
    vertices, inverse = np.unique(corners, axis=0, return_inverse=True)
    return vertices, inverse.reshape(-1, 3)


def _write_stl(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    tri = vertices[faces].astype("<f4")  # [F, 3, 3]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    records = np.zeros(len(faces), dtype=_RECORD)
    records["n"], records["v"] = normals, tri
    header = b"rac decimated mesh".ljust(80, b"\0") + np.array([len(faces)], dtype="<u4").tobytes()
    atomic_write_bytes(path, header + records.tobytes())


def cluster_vertices(vertices: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices ``[N, 3]`` that share a ``cell``-sized grid cell into their mean; drop triangles
    ``[F, 3]`` that collapse and duplicates, keeping each survivor's winding."""
    _, cluster, counts = np.unique(np.floor(vertices / cell).astype(np.int64), axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.reshape(-1)
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, cluster, vertices)
    merged /= counts[:, None]
    tri = cluster[faces]
    tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])]
    _, first = np.unique(np.sort(tri, axis=1), axis=0, return_index=True)
    return merged, tri[np.sort(first)]


CONVERTED = (".dae",)
"""Mesh formats MuJoCo cannot read, converted to STL through trimesh (COLLADA via pycollada)."""


def converted_mesh(path: Path) -> Path:
    """``path`` as a binary STL MuJoCo reads: the file itself for STL and OBJ, else a cached
    conversion (scaled to metres by the file's own unit), keyed by the file's content.

    Raises:
        ValueError: the file cannot be read as a triangle mesh (naming it and why).
    """
    if path.suffix.lower() not in CONVERTED:
        return path
    data = path.read_bytes()
    out = cache_dir() / "meshes" / f"{path.stem}-{hashlib.sha1(data).hexdigest()[:16]}.stl"
    if out.is_file():
        return out
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # noqa: BLE001 - any parser failure means the same: this file is unusable
        raise ValueError(f"cannot read mesh {path}: {type(exc).__name__}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"cannot read mesh {path}: it holds no triangles")
    _write_stl(out, np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces))
    return out


def render_mesh(path: Path, max_faces: int = MAX_RENDER_FACES, cell: float = CLUSTER_CELL) -> Path:
    """The mesh MuJoCo renders for ``path``: converted to STL if MuJoCo cannot read its format
    (:func:`converted_mesh`), and if it has more than ``max_faces`` triangles, a cached copy simplified
    by :func:`cluster_vertices`. OBJ files are returned as they are."""
    path = converted_mesh(path)
    if path.suffix.lower() != ".stl":
        return path
    data = path.read_bytes()
    count = _binary_face_count(data)
    if count is not None and count <= max_faces:
        return path
    key = hashlib.sha1(data + f"{max_faces} {cell}".encode()).hexdigest()[:16]
    out = cache_dir() / "meshes" / f"{path.stem}-{key}.stl"
    if out.is_file():
        return out
    vertices, faces = read_stl(path)
    if len(faces) <= max_faces:
        return path
    _write_stl(out, *cluster_vertices(vertices, faces, cell))
    return out
