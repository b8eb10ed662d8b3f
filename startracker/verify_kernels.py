"""Compiled inner loops of verification (Numba): projection of the catalogue and matching.

A verification is ~20 NumPy calls of ~2 us each on arrays of a few dozen elements; these loops
do the same work in one compiled call each:

* :func:`match_greedy`: one-to-one nearest matches of two point sets within a radius, greedy
  by distance (what :func:`citlalli.startracker.verify.match_points` documents).
* :func:`pinhole_view`: the catalogue stars in a pinhole camera's image, and their pixels,
  from the stars listed for the boresight's cell of a cube-face sky grid (:func:`cube_cell`,
  :func:`cube_cells`).
* :func:`verify_pinhole`: the two above in one call, a verification's projection and match.
* :func:`span_without_one2`: the spread of the matched stars that survives losing any one of
  them (the confirmation's guard against a cluster plus one chance match).

Compiled once per machine and cached on disk (``cache=True``, in ``NUMBA_CACHE_DIR``); each is
tested against a plain NumPy statement of what it computes (``tests/test_kernels.py``).
"""

from __future__ import annotations

import numpy as np

from citlalli.jit import njit
from citlalli.qkernels import qmatrix_scaled


@njit(cache=True)
def match_greedy(uv_a: np.ndarray, uv_b: np.ndarray, radius: float):
    """Index pairs ``(ia, ib)`` of one-to-one matches within ``radius``, closest pair first."""
    na, nb = uv_a.shape[0], uv_b.shape[0]
    r2 = radius * radius
    ia = np.empty(na * nb, np.intp)
    ib = np.empty(na * nb, np.intp)
    dd = np.empty(na * nb)
    n = 0
    for i in range(na):
        ua, va = uv_a[i, 0], uv_a[i, 1]
        for j in range(nb):
            dx = ua - uv_b[j, 0]
            dy = va - uv_b[j, 1]
            d = dx * dx + dy * dy
            if d <= r2:
                ia[n] = i
                ib[n] = j
                dd[n] = d
                n += 1
    order = np.argsort(dd[:n], kind="mergesort")  # stable, as the NumPy version
    used_a = np.zeros(na, np.bool_)
    used_b = np.zeros(nb, np.bool_)
    oa = np.empty(n, np.intp)
    ob = np.empty(n, np.intp)
    m = 0
    for k in order:
        a, b = ia[k], ib[k]
        if not used_a[a] and not used_b[b]:
            used_a[a] = True
            used_b[b] = True
            oa[m] = a
            ob[m] = b
            m += 1
    return oa[:m], ob[:m]


@njit(cache=True)
def verify_pinhole(
    q_ic: np.ndarray,
    uv_c: np.ndarray,
    u_i: np.ndarray,
    cell_start: np.ndarray,
    cell_stars: np.ndarray,
    cells_per_edge: int,
    cos_limit: float,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    width: int,
    height: int,
    max_stars: int,
    radius: float,
):
    """A verification's projection and matching in one call: the stars :func:`pinhole_view`
    finds for the attitude ``q_ic`` (its matrix as ``quat_to_matrix`` computes it) matched to
    the centroids ``uv_c`` by :func:`match_greedy`. Returns the matched centroids, their
    star-table rows and the number of stars predicted (the plain statement:
    :func:`citlalli.startracker.verify.verify` with ``compiled=False``)."""
    R_ic = qmatrix_scaled(q_ic)
    idx, uv = pinhole_view(
        u_i, cell_start, cell_stars, cells_per_edge, R_ic, cos_limit, fx, fy, cx, cy, width,
        height, max_stars,
    )  # fmt: skip
    if uv_c.shape[0] == 0 or idx.shape[0] == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp), idx.shape[0]
    ca, cb = match_greedy(uv_c, uv, radius)
    return ca, idx[cb], idx.shape[0]


@njit(cache=True)
def cube_cell(x: float, y: float, z: float, n: int) -> int:
    """Cell of the direction ``(x, y, z)`` on a cube-face grid, ``n x n`` cells a face
    (``6 n^2`` in all): the face of the largest component, then the other two components over
    it, each in [-1, 1], in ``n`` equal steps (gnomonic, so cell edges are great circles)."""
    ax, bx, cx = abs(x), abs(y), abs(z)
    if ax >= bx and ax >= cx:
        face, m, a, b = (0 if x > 0 else 1), ax, y, z
    elif bx >= cx:
        face, m, a, b = (2 if y > 0 else 3), bx, x, z
    else:
        face, m, a, b = (4 if z > 0 else 5), cx, x, y
    i = min(n - 1, max(0, int((a / m + 1.0) * 0.5 * n)))
    j = min(n - 1, max(0, int((b / m + 1.0) * 0.5 * n)))
    return (face * n + i) * n + j


@njit(cache=True)
def pinhole_view(
    u_i: np.ndarray,
    cell_start: np.ndarray,
    cell_stars: np.ndarray,
    cells_per_edge: int,
    R_ic: np.ndarray,
    cos_limit: float,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    width: int,
    height: int,
    max_stars: int,
):
    """Rows of the star table ``u_i`` (n, 3) within ``arccos(cos_limit)`` of the boresight that
    project inside the image (``-0.5 <= u <= W - 0.5``, same for ``v``), in table order (so
    brightest first for a table sorted so), at most ``max_stars`` (all if negative), and their
    pixels. Only the stars listed for the boresight's cell (:func:`cube_cell`) are looked at:
    ``cell_stars[cell_start[c]:cell_start[c + 1]]``, ascending, a superset of any cone of that
    radius centred in cell ``c``."""
    bx, by, bz = R_ic[0, 2], R_ic[1, 2], R_ic[2, 2]
    c = cube_cell(bx, by, bz, cells_per_edge)
    lo, hi = cell_start[c], cell_start[c + 1]
    cap = hi - lo if max_stars < 0 else min(hi - lo, max_stars)
    idx = np.empty(cap, np.intp)
    uv = np.empty((cap, 2))
    m = 0
    for k in range(lo, hi):
        if m == cap:
            break
        s = cell_stars[k]
        z = u_i[s, 0] * bx + u_i[s, 1] * by + u_i[s, 2] * bz
        if z < cos_limit or z <= 1e-9:
            continue
        x = u_i[s, 0] * R_ic[0, 0] + u_i[s, 1] * R_ic[1, 0] + u_i[s, 2] * R_ic[2, 0]
        y = u_i[s, 0] * R_ic[0, 1] + u_i[s, 1] * R_ic[1, 1] + u_i[s, 2] * R_ic[2, 1]
        u = fx * x / z + cx
        v = fy * y / z + cy
        if -0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5:
            idx[m] = s
            uv[m, 0] = u
            uv[m, 1] = v
            m += 1
    return idx[:m], uv[:m]


def cube_cells(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit centre ``(6 n^2, 3)`` of each :func:`cube_cell` cell and its angular radius (rad):
    the angle to its farthest corner (cells are bounded by great circles, so a corner is the
    farthest point)."""
    edges = -1.0 + 2.0 * np.arange(n + 1) / n
    mids = 0.5 * (edges[:-1] + edges[1:])
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    # (cell, point, 2): the centre, then the four corners, in face coordinates (a, b)
    pts = np.stack(
        [np.stack([mids[ii], mids[jj]], axis=1)]
        + [np.stack([edges[ii + di], edges[jj + dj]], axis=1) for di in (0, 1) for dj in (0, 1)],
        axis=1,
    )
    centres, radii = [], []
    for face in range(6):
        ax, sign = face // 2, 1.0 if face % 2 == 0 else -1.0
        v = np.insert(pts, ax, sign, axis=2)  # (cells, 5, 3)
        v /= np.linalg.norm(v, axis=2, keepdims=True)
        cos = np.clip(np.einsum("ck,cpk->cp", v[:, 0], v[:, 1:]), -1.0, 1.0)
        centres.append(v[:, 0])
        radii.append(np.arccos(cos).max(axis=1))
    return np.concatenate(centres), np.concatenate(radii)


@njit(cache=True)
def span_without_one2(uv: np.ndarray) -> float:
    """The squared span of the points ``uv`` (n, 2) that survives losing any one of them:
    ``min_k max_{i, j != k} |uv_i - uv_j|^2``. Only the diameter's two ends can lower it, so
    it is the smaller of the diameters without each end (0 for fewer than three points)."""
    n = uv.shape[0]
    if n < 3:
        return 0.0
    best, a, b = -1.0, 0, 1
    for i in range(n):
        for j in range(i + 1, n):
            dx = uv[i, 0] - uv[j, 0]
            dy = uv[i, 1] - uv[j, 1]
            d = dx * dx + dy * dy
            if d > best:
                best, a, b = d, i, j
    out = best
    for skip in (a, b):
        m = 0.0
        for i in range(n):
            if i == skip:
                continue
            for j in range(i + 1, n):
                if j == skip:
                    continue
                dx = uv[i, 0] - uv[j, 0]
                dy = uv[i, 1] - uv[j, 1]
                m = max(m, dx * dx + dy * dy)
        out = min(out, m)
    return out
