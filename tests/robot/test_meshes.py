"""Rendering meshes: STL reading and vertex clustering."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rac_core.robot.meshes import cluster_vertices, read_stl, render_mesh


def box_stl(path: Path, subdivisions: int) -> None:
    """A unit-ish box whose faces are split into a fine grid (many tiny triangles)."""
    from rac_core.robot.meshes import _write_stl

    s = np.linspace(-0.05, 0.05, subdivisions + 1)
    vertices, faces = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, v = np.meshgrid(s, s, indexing="ij")
            grid = np.zeros(u.shape + (3,))
            grid[..., axis] = sign * 0.05
            grid[..., (axis + 1) % 3], grid[..., (axis + 2) % 3] = u, v
            base = sum(len(x) for x in vertices)
            vertices.append(grid.reshape(-1, 3))
            n = subdivisions + 1
            for i in range(subdivisions):
                for j in range(subdivisions):
                    a, b, c, d = base + i * n + j, base + (i + 1) * n + j, base + i * n + j + 1, base + (i + 1) * n + j + 1
                    faces += [(a, b, c), (b, d, c)] if sign > 0 else [(a, c, b), (b, c, d)]
    _write_stl(path, np.concatenate(vertices), np.array(faces))


def test_read_stl_round_trip(tmp_path: Path) -> None:
    box_stl(tmp_path / "box.stl", 4)
    vertices, faces = read_stl(tmp_path / "box.stl")
    assert faces.shape == (6 * 4 * 4 * 2, 3)
    np.testing.assert_allclose(vertices.min(0), -0.05, atol=1e-7)
    np.testing.assert_allclose(vertices.max(0), 0.05, atol=1e-7)


def test_dense_mesh_is_simplified_and_keeps_its_extent(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RAC_CACHE_DIR", str(tmp_path / "cache"))
    box_stl(tmp_path / "dense.stl", 60)  # 43,200 triangles
    out = render_mesh(tmp_path / "dense.stl", max_faces=2000, cell=0.01)
    assert out != tmp_path / "dense.stl" and out.is_relative_to(tmp_path / "cache")
    vertices, faces = read_stl(out)
    assert len(faces) < 2000
    np.testing.assert_allclose(vertices.min(0), -0.05, atol=0.006)
    np.testing.assert_allclose(vertices.max(0), 0.05, atol=0.006)
    assert render_mesh(tmp_path / "dense.stl", max_faces=2000, cell=0.01) == out, "cached"


def test_small_mesh_is_used_as_is(tmp_path: Path) -> None:
    box_stl(tmp_path / "small.stl", 2)
    assert render_mesh(tmp_path / "small.stl", max_faces=2000) == tmp_path / "small.stl"


def test_clustering_drops_collapsed_triangles_and_keeps_winding() -> None:
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.001, 0, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 3, 2]])  # the second collapses when 0 and 3 merge
    merged, kept = cluster_vertices(vertices, faces, cell=0.5)
    assert len(kept) == 1
    normal = np.cross(merged[kept[0, 1]] - merged[kept[0, 0]], merged[kept[0, 2]] - merged[kept[0, 0]])
    assert normal[2] > 0


def test_not_an_stl(tmp_path: Path) -> None:
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"\xff\xfe garbage")
    with pytest.raises(ValueError, match="neither a binary nor an ASCII STL"):
        read_stl(bad)
