"""The masks of :class:`~rac_core.robot.raster.SilhouetteRasteriser` as one compiled loop per pose, for CPU.

The torch form spends most of its time on tensor bookkeeping (gathers, nonzero, scatters, one add per
sample row) whose per-element cost is several times the arithmetic. Here numba compiles the whole
algorithm for one pose at a time: project the vertices, find the faces seen from the front, clip those
cut by the near plane, step each silhouette edge's crossings with the sample columns, sum the steps down
the columns and set a pixel where at least half of its samples are covered. The rules are the torch
form's, in the rasteriser's float type, so the masks agree with it up to rounding at samples on an edge.

A call allocates its own buffers and releases the GIL, so calls on different threads run in parallel;
:class:`~rac_core.robot.raster.SilhouetteRasteriser` splits a batch over as many threads as torch may use.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["render_masks"]


@njit(cache=True, nogil=True, inline="always")
def _add_crossings(
    diff: np.ndarray, box: np.ndarray, ua: np.float32, va: np.float32, uc: np.float32, vc: np.float32, step: int, rows: int, cols: int
) -> None:
    """Add ``step`` into ``diff`` [rows + 1, cols] at the crossing of edge (ua, va) -> (uc, vc) with every
    sample column c it spans (min(u) <= c < max(u)), at row ceil(v(c)) clamped to [0, rows]; widen
    ``box`` (first row, first column, last column + 1, last row) to the entries touched."""
    if not (ua == ua and uc == uc):  # NaN: a vertex at the camera centre; its faces are culled
        return
    lo, hi = min(ua, uc), max(ua, uc)
    c0 = int(min(max(np.ceil(lo), np.float32(0.0)), np.float32(cols)))
    c1 = int(min(max(np.ceil(hi), np.float32(0.0)), np.float32(cols)))
    if c1 <= c0:
        return
    slope = (vc - va) / (uc - ua)
    top, bottom = np.float32(0.0), np.float32(rows)
    for c in range(c0, c1):
        v = (np.float32(c) - ua) * slope + va
        r = int(min(max(np.ceil(v), top), bottom))
        diff[r, c] += step
    # v is linear in c, so the first and the last row crossed are at the two ends.
    v0 = (np.float32(c0) - ua) * slope + va
    v1 = (np.float32(c1 - 1) - ua) * slope + va
    box[0] = min(box[0], int(min(max(np.ceil(min(v0, v1)), top), bottom)))
    box[1] = min(box[1], c0)
    box[2] = max(box[2], c1)
    box[3] = max(box[3], int(min(max(np.ceil(max(v0, v1)), top), bottom)))


@njit(cache=True, nogil=True)
def _pixels(diff: np.ndarray, box: np.ndarray, g: int, count: np.ndarray, covered: np.ndarray, out: np.ndarray) -> None:
    """Sum ``diff`` [rows + 1, cols] down the columns within ``box`` and set ``out`` [H, W] where at least
    half of a pixel's g x g samples are covered (a nonzero count); ``diff`` is left all zero.

    Only the columns an edge crossed can be covered, from the first crossing's row down, and below the
    last crossing's row every column's count stays as it is. The loops run over slices from 0 so that
    the compiler knows no index is negative and vectorises them.
    """
    rows, cols = diff.shape[0] - 1, diff.shape[1]
    H = out.shape[0]
    c0 = box[1] // g * g
    c1 = min(-(-box[2] // g) * g, cols)
    n = c1 - c0
    if n <= 0:
        return
    cnt, cov = count[c0:c1], covered[c0:c1]
    for c in range(n):
        cnt[c] = 0
    below = min(H, box[3] // g + 1)  # the first pixel row wholly below the last crossing
    for y in range(box[0] // g, below):
        for c in range(n):
            cov[c] = 0
        for r in range(y * g, y * g + g):
            d = diff[r, c0:c1]
            for c in range(n):
                k = cnt[c] + d[c]
                cnt[c] = k
                d[c] = 0
                cov[c] += k != 0  # -1, which rounding can leave on a sliver, counts as covered
        _set_pixels(cov, g, out[y, c0 // g : c1 // g])
    if below < H:
        for c in range(n):
            cov[c] = g * (cnt[c] != 0)
        _set_pixels(cov, g, out[below, c0 // g : c1 // g])
        for y in range(below + 1, H):
            out[y, c0 // g : c1 // g] = out[below, c0 // g : c1 // g]
    d = diff[rows, c0:c1]
    for c in range(n):
        d[c] = 0


@njit(cache=True, nogil=True, inline="always")
def _set_pixels(covered: np.ndarray, g: int, out: np.ndarray) -> None:
    """out[x] = at least half of the g x g samples of pixel x are covered, ``covered`` [g W] counting the
    covered samples of each sample column."""
    if g == 2:  # the data renderer's supersampling, unrolled
        for x in range(len(out)):
            out[x] = covered[2 * x] + covered[2 * x + 1] >= 2
    else:
        for x in range(len(out)):
            m = 0
            for i in range(g):
                m += covered[x * g + i]
            out[x] = 2 * m >= g * g


@njit(cache=True, nogil=True, inline="always")
def _near_point(
    ax: np.floating, ay: np.floating, aw: np.floating, ia: int, cx: np.floating, cy: np.floating, cw: np.floating, ic: int,
    near: np.floating,
) -> tuple[np.floating, np.floating]:
    """(u, v) where segment a -> c (homogeneous sample coordinates, vertex ids ia, ic) crosses w = near,
    computed from the lower id's end so that both triangles sharing the edge get the same point."""
    if ia > ic:
        ax, ay, aw, cx, cy, cw = cx, cy, cw, ax, ay, aw
    t = (aw - near) / (aw - cw)
    x, y, w = ax + t * (cx - ax), ay + t * (cy - ay), aw + t * (cw - aw)
    return x / w, y / w


@njit(cache=True, nogil=True)
def _add_clipped(
    diff: np.ndarray, box: np.ndarray, X: np.ndarray, Y: np.ndarray, Wh: np.ndarray, u: np.ndarray, v: np.ndarray,
    corner: tuple[int, int, int], near: float, rows: int, cols: int,
) -> None:
    """Step ``diff`` along the outline of a front-facing triangle (vertex ids ``corner``) with one or two
    corners in front of the near plane, clipped to it: corner 0 and the two crossings if only corner 0 is
    in front, else the two crossings and corners 1, 2, corner 0 being the odd one out. An edge is anchored
    at its vertex of lower id, or at its original vertex, so that a triangle sharing it crosses the
    columns at the same rows; the near plane's points come last."""
    big = 1 << 62
    inside = (Wh[corner[0]] >= near, Wh[corner[1]] >= near, Wh[corner[2]] >= near)
    two = inside[0] + inside[1] + inside[2] == 2
    shift = 1 if inside[1] ^ two else (2 if inside[2] ^ two else 0)
    q0, q1, q2 = corner[shift], corner[(shift + 1) % 3], corner[(shift + 2) % 3]
    u01, v01 = _near_point(X[q0], Y[q0], Wh[q0], q0, X[q1], Y[q1], Wh[q1], q1, near)
    u20, v20 = _near_point(X[q2], Y[q2], Wh[q2], q2, X[q0], Y[q0], Wh[q0], q0, near)
    if Wh[q0] >= near:
        us = (u[q0], u01, u20, u[q0])
        vs = (v[q0], v01, v20, v[q0])
        keys = (q0, big, big, q0)
    else:
        us = (u01, u[q1], u[q2], u20)
        vs = (v01, v[q1], v[q2], v20)
        keys = (big, q1, q2, big)
    for k in range(4):
        n = (k + 1) % 4
        step = 1 if us[k] > us[n] else (-1 if us[k] < us[n] else 0)  # -sgn(u_end - u_start)
        if step == 0:
            continue
        if keys[n] < keys[k]:
            _add_crossings(diff, box, us[n], vs[n], us[k], vs[k], step, rows, cols)
        else:
            _add_crossings(diff, box, us[k], vs[k], us[n], vs[n], step, rows, cols)


@njit(cache=True, nogil=True)
def _side_slopes(pixel_from_link: np.ndarray, rows: int, cols: int) -> tuple[float, float, float, float]:
    """How fast each of the four side planes' values changes per metre (see ``_outside`` in raster.py): the
    norms of a . G for G the 3 x 3 part of a link's map, the same for every link and pose."""
    out = [0.0, 0.0, 0.0, 0.0]
    for axis in range(3):
        gx, gy, gw = pixel_from_link[0, axis, 0, 0], pixel_from_link[0, axis, 1, 0], pixel_from_link[0, axis, 2, 0]
        out[0] += (gx + 0.5 * gw) ** 2
        out[1] += ((cols - 0.5) * gw - gx) ** 2
        out[2] += (gy + 0.5 * gw) ** 2
        out[3] += ((rows - 0.5) * gw - gy) ** 2
    return np.sqrt(out[0]), np.sqrt(out[1]), np.sqrt(out[2]), np.sqrt(out[3])


@njit(cache=True, nogil=True, inline="always")
def _outside(
    pixel_from_link: np.ndarray, link: int, p: int, centres: np.ndarray, radius: np.floating,
    slopes: tuple[float, float, float, float], rows: int, cols: int,
) -> bool:
    """Whether the link's bounding sphere lies wholly beyond one of the four planes through the camera
    centre and the image's borders (half a sample outside the outermost sample centres) in pose ``p``."""
    a0, a1, a2 = centres[link, 0], centres[link, 1], centres[link, 2]
    M = pixel_from_link
    x = a0 * M[link, 0, 0, p] + a1 * M[link, 1, 0, p] + a2 * M[link, 2, 0, p] + M[link, 3, 0, p]
    y = a0 * M[link, 0, 1, p] + a1 * M[link, 1, 1, p] + a2 * M[link, 2, 1, p] + M[link, 3, 1, p]
    w = a0 * M[link, 0, 2, p] + a1 * M[link, 1, 2, p] + a2 * M[link, 2, 2, p] + M[link, 3, 2, p]
    left, right, top, bottom = slopes
    return (
        x + 0.5 * w < -left * radius
        or (cols - 0.5) * w - x < -right * radius
        or y + 0.5 * w < -top * radius
        or (rows - 0.5) * w - y < -bottom * radius
    )


@njit(cache=True, nogil=True, inline="always")
def _project(
    pixel_from_link: np.ndarray, link: int, p: int, vertices: np.ndarray, first: int, stop: int,
    X: np.ndarray, Y: np.ndarray, Wh: np.ndarray, u: np.ndarray, v: np.ndarray,
) -> tuple[np.floating, np.floating]:
    """Homogeneous sample coordinates (X, Y, Wh) and (u, v) = (X, Y) / Wh of vertices ``first:stop`` in
    pose ``p``; returns their least and greatest depth."""
    # The map's entries as scalars: loaded once, not once per vertex (the stores could alias them).
    M = pixel_from_link
    m00, m01, m02 = M[link, 0, 0, p], M[link, 0, 1, p], M[link, 0, 2, p]
    m10, m11, m12 = M[link, 1, 0, p], M[link, 1, 1, p], M[link, 1, 2, p]
    m20, m21, m22 = M[link, 2, 0, p], M[link, 2, 1, p], M[link, 2, 2, p]
    m30, m31, m32 = M[link, 3, 0, p], M[link, 3, 1, p], M[link, 3, 2, p]
    lowest, highest = np.inf, -np.inf
    for i in range(first, stop):
        a0, a1, a2 = vertices[i, 0], vertices[i, 1], vertices[i, 2]
        x = a0 * m00 + a1 * m10 + a2 * m20 + m30
        y = a0 * m01 + a1 * m11 + a2 * m21 + m31
        w = a0 * m02 + a1 * m12 + a2 * m22 + m32
        X[i], Y[i], Wh[i], u[i], v[i] = x, y, w, x / w, y / w
        lowest, highest = min(lowest, w), max(highest, w)
    return lowest, highest


@njit(cache=True, nogil=True)
def render_masks(
    pixel_from_link: np.ndarray,
    eye_in_link: np.ndarray,
    vertices: np.ndarray,
    vertex_start: np.ndarray,
    planes: np.ndarray,
    faces: np.ndarray,
    face_start: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    edge_i: np.ndarray,
    edge_j: np.ndarray,
    edge_faces: np.ndarray,
    edge_dirs: np.ndarray,
    pair_edges: int,
    near: np.ndarray,
    g: int,
    out: np.ndarray,
) -> None:
    """Masks of b poses into ``out`` [b, H, W] bool (any strides), one pose after the other.

    Args:
        pixel_from_link, eye_in_link: as :meth:`SilhouetteRasteriser.masks` takes them, [L, 4, 3, b] and
            [L, 4, b].
        vertices: [V, 3] every link's vertices in its frame, link after link from ``vertex_start`` [L + 1].
        planes: [T, 4] every face's unit normal and offset; ``faces`` [T, 3] their vertex ids, link after
            link from ``face_start`` [L + 1].
        centres, radii: [L, 4] homogeneous centres and [L] radii of the links' bounding spheres.
        edge_i, edge_j: [E] int64 vertex ids of every mesh edge.
        edge_faces, edge_dirs: [E, K] int64 face ids and int8 +1 / -1 for a face running i -> j / j -> i
            along the edge; pads are face T with 0.
        pair_edges: the first ``pair_edges`` edges lie on at most two faces (their pads after them).
        near: [1] the near-plane depth, in the vertices' float type (so that the clipped outlines are
            computed in it too); g: samples per pixel along each axis.
    """
    b, H, W = out.shape
    rows, cols = H * g, W * g
    L = len(radii)
    E, K = edge_faces.shape
    dtype = pixel_from_link.dtype
    X = np.empty(len(vertices), dtype=dtype)
    Y = np.empty(len(vertices), dtype=dtype)
    Wh = np.empty(len(vertices), dtype=dtype)
    u = np.empty(len(vertices), dtype=dtype)
    v = np.empty(len(vertices), dtype=dtype)
    facing = np.zeros(len(faces) + 1, dtype=np.int8)  # and the pads' face, never drawn
    steps = np.empty(E, dtype=np.int64)
    silhouette = np.empty(E, dtype=np.int64)
    diff = np.zeros((rows + 1, cols), dtype=np.int8)
    count = np.zeros(cols, dtype=np.int8)
    covered = np.zeros(cols, dtype=np.uint8)
    box = np.zeros(4, dtype=np.int64)
    slopes = _side_slopes(pixel_from_link, rows, cols)
    near = near[0]
    for p in range(b):
        box[0], box[1], box[2], box[3] = rows, cols, 0, 0
        for link in range(L):
            fs, fe = face_start[link], face_start[link + 1]
            if _outside(pixel_from_link, link, p, centres, radii[link], slopes, rows, cols):
                facing[fs:fe] = 0
                continue
            lowest, highest = _project(pixel_from_link, link, p, vertices, vertex_start[link], vertex_start[link + 1], X, Y, Wh, u, v)
            if highest < near:  # wholly nearer than the near plane
                facing[fs:fe] = 0
                continue
            e0, e1, e2, e3 = eye_in_link[link, 0, p], eye_in_link[link, 1, p], eye_in_link[link, 2, p], eye_in_link[link, 3, p]
            # Drawn when the camera is in front of the face's plane (back faces are culled, as OpenGL does).
            for f in range(fs, fe):
                facing[f] = planes[f, 0] * e0 + planes[f, 1] * e1 + planes[f, 2] * e2 + planes[f, 3] * e3 > 0
            if lowest < near:
                for f in range(fs, fe):
                    if facing[f]:
                        a, c, d = faces[f, 0], faces[f, 1], faces[f, 2]
                        in_front = (Wh[a] >= near) + (Wh[c] >= near) + (Wh[d] >= near)
                        if in_front < 3:
                            facing[f] = 0  # its part in front is drawn from its clipped outline
                            if in_front > 0:
                                _add_clipped(diff, box, X, Y, Wh, u, v, (a, c, d), near, rows, cols)
        # The edges' steps, without branches (most edges are not on the silhouette, unpredictably so):
        # edges on one or two faces first, then those on more; pads point at the never-drawn face T.
        n = 0
        for e in range(pair_edges):
            s = edge_dirs[e, 0] * facing[edge_faces[e, 0]] + edge_dirs[e, 1] * facing[edge_faces[e, 1]]
            steps[n], silhouette[n] = s, e
            n += s != 0
        for e in range(pair_edges, E):
            s = 0
            for k in range(K):
                s += edge_dirs[e, k] * facing[edge_faces[e, k]]
            steps[n], silhouette[n] = s, e
            n += s != 0
        for m in range(n):
            e = silhouette[m]
            i, j = edge_i[e], edge_j[e]
            # Scanning down the columns, the count steps by -sgn(u_j - u_i) times the faces' sum.
            sign = (u[i] > u[j]) - (u[i] < u[j])
            _add_crossings(diff, box, u[i], v[i], u[j], v[j], steps[m] * sign, rows, cols)
        o = out[p]
        o[:] = False
        _pixels(diff, box, g, count, covered, o)
