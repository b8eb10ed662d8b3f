"""Enumeration of star triangles with all sides below a bound, from KD-tree neighbourhoods
(the UNICAMP seed's neighbour search that avoids the O(n^3) loop over all triples)."""

from __future__ import annotations

import math

import numpy as np


def enumerate_triangles(u: np.ndarray, tree, max_side_rad: float) -> np.ndarray:
    """All index triples ``a < b < c`` of unit vectors ``u`` whose three angles are below
    ``max_side_rad``: shape (m, 3)."""
    chord = 2.0 * math.sin(max_side_rad / 2.0)
    out = []
    neigh = tree.query_ball_point(u, chord)
    for a, nb in enumerate(neigh):
        nb = np.asarray([x for x in nb if x > a], dtype=np.int64)
        if len(nb) < 2:
            continue
        ib, ic = np.triu_indices(len(nb), 1)
        b, c = nb[ib], nb[ic]
        ok = np.linalg.norm(u[b] - u[c], axis=1) <= chord
        if ok.any():
            out.append(np.stack([np.full(ok.sum(), a), b[ok], c[ok]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 3), np.int64)


def sides(u: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Angles (rad) opposite each vertex: column k is the side between the other two."""
    a, b, c = u[tri[:, 0]], u[tri[:, 1]], u[tri[:, 2]]

    def ang(x, y):
        return 2.0 * np.arcsin(np.clip(np.linalg.norm(x - y, axis=1) / 2.0, 0.0, 1.0))

    return np.stack([ang(b, c), ang(a, c), ang(a, b)], axis=1)
