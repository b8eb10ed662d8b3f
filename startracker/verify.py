"""Verification of a candidate attitude: do the catalogue stars it predicts fall on centroids?

From the candidate ``q_ic`` the catalogue stars in the field are projected through the lens
model and matched to the centroids (nearest within ``match_radius_px``, one to one). If the
attitude were wrong, each of the ``n`` centroids not used to form the candidate would land
within the radius of one of the ``m`` predicted stars by chance with probability
``p = m pi r^2 / (W H)``; the probability of ``k`` or more chance matches is the binomial tail
``P = sum_{j >= k} C(n, j) p^j (1 - p)^(n - j)`` (the mismatch probability of tetra3: G.
Pettersson, ESA tetra3 documentation, 2020). A candidate is accepted only if ``P`` is below
the threshold (default 1e-5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from citlalli import jit
from citlalli.cache import cached_arrays
from citlalli.jit import njit
from citlalli.rotations import quat_to_matrix
from citlalli.startracker.camera import CameraGeometry
from citlalli.startracker.verify_kernels import (
    cube_cells,
    match_greedy,
    pinhole_view,
    verify_pinhole,
)


@dataclass(frozen=True)
class Verification:
    """Result of checking a candidate attitude."""

    matched_centroids: np.ndarray  # indices into the centroid list
    matched_stars: np.ndarray  # indices into the star table
    mismatch_probability: float
    n_predicted: int
    accepted: bool


#: Cells per cube-face edge of the sky grid (6 * 16^2 cells of at most 3.8 deg radius).
CELLS_PER_EDGE = 16
#: Cone radii are rounded up to this step for the cell lists (rad).
CELL_RADIUS_STEP = math.radians(0.5)


def sky_cells(star_tree, radius_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """For each cell of the sky grid (:func:`citlalli.startracker.verify_kernels.cube_cell`), the
    stars (rows of the tree's table, ascending) within at least ``radius_steps * 0.5 deg`` of
    any point of the cell: ``stars[start[c]:start[c + 1]]``.

    Built once per table and radius class: the radius is rounded up to the next of a ladder
    of steps ``sqrt(2)`` apart, so the many focal lengths a solve with an unknown FOV tries
    share one or two builds (~50 ms each). A larger radius only lists more candidates: the
    views (:func:`~citlalli.startracker.verify_kernels.pinhole_view`) test each star's cone and
    pixel, so what they return does not change."""
    return _sky_cells(star_tree, radius_class(radius_steps))


def field_cells(star_tree, half_diagonal_rad: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The sky cells (:func:`sky_cells`) a pinhole view of a field of ``half_diagonal_rad``
    (rad) reads, and their radius (rad): any field up to that radius reads a subset of them
    (what a compiled confirmation is given)."""
    steps = radius_class(math.ceil(half_diagonal_rad / CELL_RADIUS_STEP))
    start, stars = _sky_cells(star_tree, steps)
    return start, stars, steps * CELL_RADIUS_STEP


@njit(cache=True)
def max_predicted(n_centroids: int) -> int:
    """How many catalogue stars a verification of ``n_centroids`` projects at most (the
    brightest): twice the centroids, and ten more than them for few."""
    return max(2 * n_centroids, n_centroids + 10)


@lru_cache(maxsize=256)
def radius_class(radius_steps: int) -> int:
    """The smallest ladder value ``ceil(4 * sqrt(2)^k)`` >= ``radius_steps`` (k >= 0)."""
    k = 0
    while math.ceil(4.0 * math.sqrt(2.0) ** k - 1e-9) < radius_steps:
        k += 1
    return math.ceil(4.0 * math.sqrt(2.0) ** k - 1e-9)


@lru_cache(maxsize=16)
def _sky_cells(star_tree, radius_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sky_cells` for an exact radius (the cache holds the tree, so its identity is not
    reused while cached), from the disk cache when the tree knows its table's ``digest``
    (:class:`~citlalli.startracker.startree.LazyTree`: then it is not even built)."""
    digest = getattr(star_tree, "digest", None)
    if digest is None:
        return _sky_cells_from_tree(star_tree, radius_steps)
    key = {"stars": digest, "radius_steps": radius_steps, "cells": CELLS_PER_EDGE, "version": 1}
    a = cached_arrays("sky-cells", key, lambda: dict(zip(("start", "stars"),
                      _sky_cells_from_tree(star_tree, radius_steps), strict=True)))  # fmt: skip
    return a["start"], a["stars"]


def _sky_cells_from_tree(star_tree, radius_steps: int) -> tuple[np.ndarray, np.ndarray]:
    centres, cell_r = cube_cells(CELLS_PER_EDGE)
    angle = np.minimum(radius_steps * CELL_RADIUS_STEP + cell_r, math.pi)
    # The tree's ball queries, a hair wider than the cone (the chord 2 sin(a / 2)): a superset
    # of the dense test's stars (a larger radius only lists more candidates); ~6x faster.
    lists = star_tree.query_ball_point(centres, 2.0 * np.sin(angle / 2.0) + 1e-12,
                                       return_sorted=True)  # fmt: skip
    lens = np.array([len(x) for x in lists], np.int64)
    start = np.zeros(len(centres) + 1, np.int64)
    np.cumsum(lens, out=start[1:])
    stars = np.concatenate([np.asarray(x, np.int64) for x in lists]) if start[-1] else lens[:0]
    return start, stars


def sky_cells_dense(star_tree, radius_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The plain statement of :func:`_sky_cells`: every cell centre against every star."""
    centres, cell_r = cube_cells(CELLS_PER_EDGE)
    angle = np.minimum(radius_steps * CELL_RADIUS_STEP + cell_r, math.pi)
    u_i = star_tree.data
    cells, stars = [], []
    for c0 in range(0, len(centres), 256):  # dot products in blocks, rows in cell order
        near = centres[c0 : c0 + 256] @ u_i.T >= np.cos(angle[c0 : c0 + 256])[:, None]
        c, s_ = np.nonzero(near)  # row-major: by cell, then ascending star
        cells.append(c + c0)
        stars.append(s_)
    cells, stars = np.concatenate(cells), np.concatenate(stars).astype(np.int64)
    start = np.searchsorted(cells, np.arange(len(centres) + 1)).astype(np.int64)
    return start, stars


def project_stars(
    q_ic: np.ndarray,
    u_i: np.ndarray,
    star_tree,
    geometry: CameraGeometry,
    max_stars: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Indices (brightest first, if the table is ordered so) and pixels of stars in the image."""
    R_ic = quat_to_matrix(q_ic)
    g = geometry
    if not g.has_distortion:  # pinhole: compiled (this runs for every candidate attitude)
        half = g.half_diagonal_rad
        start, stars, _ = field_cells(star_tree, half)
        n = -1 if max_stars is None else max_stars
        return pinhole_view(
            u_i, start, stars, CELLS_PER_EDGE, R_ic, math.cos(half), g.fx, g.fy, g.cx, g.cy,
            g.width, g.height, n,
        )  # fmt: skip
    chord = 2.0 * math.sin(g.half_diagonal_rad / 2.0)
    idx = np.asarray(star_tree.query_ball_point(R_ic[:, 2], chord, return_sorted=True), np.intp)
    if len(idx) == 0:
        return idx, np.zeros((0, 2))
    uv, front = g.project(u_i[idx] @ R_ic)
    ok = front & g.in_image(np.where(front[:, None], uv, -1e9))
    idx, uv = idx[ok], uv[ok]
    if max_stars is not None:
        idx, uv = idx[:max_stars], uv[:max_stars]
    return idx, uv


def match_points(
    uv_a: np.ndarray, uv_b: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one nearest matches within ``radius`` (greedy by distance): index pairs, closest
    pair first."""
    if len(uv_a) == 0 or len(uv_b) == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    a = np.ascontiguousarray(uv_a, dtype=float)
    b = np.ascontiguousarray(uv_b, dtype=float)
    if not jit.ENABLED:  # kernels as Python: the pairs from a grid, in NumPy
        return match_grid(a, b, radius)
    return match_greedy(a, b, radius)


def match_grid(uv_a: np.ndarray, uv_b: np.ndarray, radius: float):
    """:func:`~.verify_kernels.match_greedy` for kernels run as Python: the pairs
    within ``radius`` found through a grid of ``radius`` cells (each point of ``a`` against
    the 3 x 3 cells about it, in NumPy), then the same greedy pass over them, closest first
    (a test compares the two). A frame of 1,100 spots took 7.8 s of matching as a Python
    loop."""
    cell = max(float(radius), 1e-9)
    ka = np.floor(uv_a / cell).astype(np.int64)
    kb = np.floor(uv_b / cell).astype(np.int64)
    span = int(max(ka[:, 1].max(), kb[:, 1].max()) - min(ka[:, 1].min(), kb[:, 1].min())) + 3
    y0 = int(min(ka[:, 1].min(), kb[:, 1].min())) - 1
    key_b = kb[:, 0] * span + (kb[:, 1] - y0)
    order_b = np.argsort(key_b, kind="stable")
    sorted_b = key_b[order_b]
    ia_all, ib_all = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            key = (ka[:, 0] + dx) * span + (ka[:, 1] + dy - y0)
            lo = np.searchsorted(sorted_b, key, side="left")
            hi = np.searchsorted(sorted_b, key, side="right")
            n = hi - lo
            if not n.any():
                continue
            ia = np.repeat(np.arange(len(uv_a)), n)
            start = np.repeat(lo - np.cumsum(n) + n, n)
            ib_all.append(order_b[start + np.arange(len(ia))])
            ia_all.append(ia)
    if not ia_all:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    ia, ib = np.concatenate(ia_all), np.concatenate(ib_all)
    d = ((uv_a[ia] - uv_b[ib]) ** 2).sum(axis=1)
    near = d <= radius * radius
    ia, ib, d = ia[near], ib[near], d[near]
    # the kernel's order of equal distances: by a, then b (its pair list is a-major)
    pick = np.lexsort((ib, ia, d))
    used_a, used_b = set(), set()
    oa, ob = [], []
    for k in pick:
        x, y = int(ia[k]), int(ib[k])
        if x not in used_a and y not in used_b:
            used_a.add(x)
            used_b.add(y)
            oa.append(x)
            ob.append(y)
    return np.array(oa, np.intp), np.array(ob, np.intp)


@njit(cache=True)
def mismatch_probability(
    n_centroids: int,
    n_matched: int,
    n_predicted: int,
    radius_px: float,
    width: int,
    height: int,
    n_fitted: int = 4,
) -> float:
    """Binomial probability of ``n_matched`` chance matches (the ``n_fitted`` stars that formed
    the candidate match by construction and do not count)."""
    n = n_centroids - n_fitted
    k = n_matched - n_fitted
    if n <= 0 or k <= 0:
        return 1.0
    p = min(1.0, n_predicted * math.pi * radius_px**2 / (width * height))
    return binomial_tail_compiled(k, n, p)


def binomial_tail(k: int, n: int, p: float) -> float:
    """``P(X >= k)`` for ``X ~ Binomial(n, p)``: the first term in logs (``lgamma``), the
    others by the terms' ratio ``(n - j) / (j + 1) p / (1 - p)`` until they stop counting;
    to ~1e-13 relative of SciPy's ``bdtrc(k - 1, n, p)`` (tested) at ~1-3 us, without
    importing ``scipy.special`` (~0.1 s) on the solve path.

    >>> round(binomial_tail(2, 3, 0.5), 12), binomial_tail(0, 5, 0.3), binomial_tail(6, 5, 0.3)
    (0.5, 1.0, 0.0)
    """
    if k <= 0:
        return 1.0
    if k > n or p <= 0.0:
        return 0.0
    if p >= 1.0:
        return 1.0
    odds = p / (1.0 - p)
    if k - 1 < n * p:  # below the mean: one minus the (shorter) lower tail, summed downwards
        j = k - 1
        total, term = 1.0, 1.0
        for i in range(j, 0, -1):
            term *= i / ((n - i + 1) * odds)
            total += term
            if term < 1e-17 * total:
                break
        return max(0.0, 1.0 - math.exp(_log_term(j, n, p) + math.log(total)))
    total, term = 1.0, 1.0  # in units of the first term, upwards (terms fall past the mode)
    for j in range(k, n):
        term *= (n - j) / (j + 1) * odds
        total += term
        if term < 1e-17 * total:
            break
    log_tail = _log_term(k, n, p) + math.log(total)
    return 1.0 if log_tail >= 0.0 else math.exp(log_tail)


@njit(cache=True)
def _log_term(j: int, n: int, p: float) -> float:
    """``log(C(n, j) p^j (1 - p)^(n - j))``."""
    return (
        math.lgamma(n + 1) - math.lgamma(j + 1) - math.lgamma(n - j + 1)
        + j * math.log(p) + (n - j) * math.log1p(-p)
    )  # fmt: skip


#: :func:`binomial_tail` compiled (for :func:`mismatch_probability` and the compiled
#: confirmation; the same arithmetic).
binomial_tail_compiled = njit(cache=True)(binomial_tail)


def verify(
    q_ic: np.ndarray,
    uv_centroids: np.ndarray,
    u_i: np.ndarray,
    star_tree,
    geometry: CameraGeometry,
    match_radius_px: float,
    threshold: float = 1e-5,
    n_fitted: int = 4,
    compiled: bool = True,
) -> Verification:
    """Match the predicted stars to the centroids and accept if chance is implausible.

    For a pinhole camera the projection and the match run in one compiled call
    (:func:`~citlalli.startracker.verify_kernels.verify_pinhole`); ``compiled=False`` runs them
    step by step (:func:`project_stars`, :func:`match_points`; a test compares the two)."""
    n = len(uv_centroids)
    g = geometry
    max_stars = max_predicted(n)
    if compiled and jit.ENABLED and not g.has_distortion:
        half = g.half_diagonal_rad
        start, stars, _ = field_cells(star_tree, half)
        uv_c = np.ascontiguousarray(uv_centroids, dtype=float)  # no copy if it is already
        ca, stars_matched, n_pred = verify_pinhole(
            np.asarray(q_ic, dtype=float), uv_c, u_i, start, stars, CELLS_PER_EDGE, math.cos(half),
            g.fx, g.fy, g.cx, g.cy, g.width, g.height, max_stars, float(match_radius_px),
        )  # fmt: skip
    else:
        idx, uv = project_stars(q_ic, u_i, star_tree, geometry, max_stars=max_stars)
        ca, cb = match_points(uv_centroids, uv, match_radius_px)
        stars_matched, n_pred = idx[cb], len(idx)
    p = mismatch_probability(n, len(ca), n_pred, match_radius_px, g.width, g.height, n_fitted)
    return Verification(ca, stars_matched, p, n_pred, p < threshold)
