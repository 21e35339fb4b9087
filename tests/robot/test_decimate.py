"""Quadric edge-collapse simplification of the mask renderer's meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rac_core.robot.decimate import decimate, decimated
from rac_core.robot.raster import weld


def sphere(radius: float = 0.1, stacks: int = 24, slices: int = 48) -> tuple[np.ndarray, np.ndarray]:
    theta, phi = np.meshgrid(np.linspace(0, np.pi, stacks + 1), np.linspace(0, 2 * np.pi, slices + 1), indexing="ij")
    grid = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1) * radius
    a, b, c, d = grid[:-1, :-1], grid[1:, :-1], grid[1:, 1:], grid[:-1, 1:]
    return weld(np.concatenate([np.stack([a, b, c], -2).reshape(-1, 3, 3), np.stack([a, c, d], -2).reshape(-1, 3, 3)]))


def plate(n: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A flat square of 2 n^2 triangles (an open mesh with a border)."""
    x, y = np.meshgrid(np.linspace(0, 0.1, n + 1), np.linspace(0, 0.1, n + 1))
    grid = np.stack([x, y, np.zeros_like(x)], -1)
    a, b, c, d = grid[:-1, :-1], grid[1:, :-1], grid[1:, 1:], grid[:-1, 1:]
    return weld(np.concatenate([np.stack([a, c, b], -2).reshape(-1, 3, 3), np.stack([a, d, c], -2).reshape(-1, 3, 3)]))


def normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    corners = vertices[faces]
    return np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])


def test_a_sphere_keeps_its_shape_and_winding() -> None:
    vertices, faces = sphere()
    out_vertices, out_faces = decimate(vertices, faces, tolerance=0.002)
    assert len(out_faces) < 0.5 * len(faces)
    radius = np.linalg.norm(out_vertices, axis=1)
    assert np.abs(radius - 0.1).max() < 0.006  # within a few tolerances of the surface
    outward = (normals(out_vertices, out_faces) * out_vertices[out_faces].mean(1)).sum(1)
    assert (outward > 0).all(), "no triangle flips"
    assert out_faces.min() >= 0 and out_faces.max() < len(out_vertices)


def test_a_flat_plate_collapses_and_keeps_its_border() -> None:
    vertices, faces = plate()
    out_vertices, out_faces = decimate(vertices, faces, tolerance=1e-4)
    assert len(out_faces) < 0.25 * len(faces)
    assert np.abs(out_vertices[:, 2]).max() < 1e-12
    # the border stays where it was: the plate's area is unchanged
    area = 0.5 * np.abs(normals(out_vertices, out_faces)[:, 2]).sum()
    assert area == pytest.approx(0.01, rel=1e-6)


def test_zero_tolerance_and_small_meshes_are_kept() -> None:
    vertices, faces = sphere(stacks=4, slices=4)
    same_vertices, same_faces = decimate(vertices, faces, tolerance=0.0)
    assert np.array_equal(same_vertices, vertices) and np.array_equal(same_faces, faces)
    tetra = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float), np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    assert len(decimate(*tetra, tolerance=10.0)[1]) == 4  # never below a tetrahedron's worth


def test_bad_inputs_are_rejected() -> None:
    vertices, faces = sphere(stacks=4, slices=4)
    with pytest.raises(ValueError, match="tolerance"):
        decimate(vertices, faces, tolerance=-1.0)
    with pytest.raises(ValueError, match="tolerance"):
        decimate(vertices, faces, tolerance=float("nan"))
    with pytest.raises(ValueError, match=r"\[V, 3\]"):
        decimate(vertices[:, :2], faces, tolerance=0.01)
    with pytest.raises(ValueError, match="outside"):
        decimate(vertices, faces + len(vertices), tolerance=0.01)


def test_results_are_cached(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RAC_CACHE_DIR", str(tmp_path))
    vertices, faces = sphere(stacks=8, slices=16)
    first = decimated(vertices, faces, 0.003)
    assert len(list((tmp_path / "meshes").glob("decimated-*.npz"))) == 1
    second = decimated(vertices, faces, 0.003)
    assert all(np.array_equal(a, b) for a, b in zip(first, second))
    assert all(np.array_equal(a, b) for a, b in zip(first, decimate(vertices, faces, 0.003)))
