"""The pyramid method (Mortari, Samaan, Bruccoleri & Junkins, "The Pyramid star identification
technique", Navigation 51(3), 2004; the IUST seed paper's identifier).

1. Image star triples ``(i, j, k)`` are taken in Mortari's order (``dj``, ``dk``, ``i`` loops), so
   a bad star (false, or not in the catalogue) is left behind quickly.
2. For each side, the catalogue pairs whose angle matches within the tolerance come from the
   pair k-vector (:mod:`.pairs`, :mod:`.kvector`). Triangles ``(a, b, c)`` with ``(a, b)``,
   ``(a, c)``, ``(b, c)`` among the three candidate sets (either orientation) are the candidate
   identities.
3. The pyramid: a fourth image star ``r`` must have a catalogue star ``d`` matching its three
   angles to ``i, j, k``. A triangle confirmed by a fourth star is all but certain; it still goes
   through the shared verification.

Needs the focal length (the angles have scale).
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.startracker.camera import CameraGeometry
from citlalli.startracker.identify import Identification, LisConfig
from citlalli.startracker.identify.common import angle_matrix, confirm, sigmas, with_tried
from citlalli.startracker.identify.pairs import PairDatabase
from citlalli.startracker.reasons import Reason


def mortari_triples(n: int):
    """Mortari's triple order over ``n`` stars."""
    for dj in range(1, n - 1):
        for dk in range(1, n - dj):
            for i in range(0, n - dj - dk):
                j = i + dj
                k = j + dk
                yield i, j, k


def _both(pi: np.ndarray, pj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pair list in both orientations, sorted by the first star."""
    a = np.concatenate([pi, pj]).astype(np.int64)
    b = np.concatenate([pj, pi]).astype(np.int64)
    o = np.argsort(a, kind="stable")
    return a[o], b[o]


def triangles(ij, ik, jk, n_stars: int) -> np.ndarray:
    """Catalogue triangles ``(a, b, c)`` with (a, b) in ``ij``, (a, c) in ``ik``, (b, c) in ``jk``
    (each a pair list in both orientations sorted by its first star): a vectorized join."""
    a1, b1 = ij
    a2, c2 = ik
    lo = np.searchsorted(a2, a1, side="left")
    hi = np.searchsorted(a2, a1, side="right")
    cnt = hi - lo
    if cnt.sum() == 0:
        return np.zeros((0, 3), np.int64)
    rep = np.repeat(np.arange(len(a1)), cnt)
    off = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    a, b, c = a1[rep], b1[rep], c2[lo[rep] + off]
    keep = b != c
    a, b, c = a[keep], b[keep], c[keep]
    jk_keys = jk[0] * n_stars + jk[1]
    ok = np.isin(b * n_stars + c, jk_keys)
    return np.stack([a[ok], b[ok], c[ok]], axis=1)


class PyramidIdentifier:
    name = "pyramid"
    #: Whether it needs the focal length (a calibrated FOV) to identify.
    needs_focal_length = True

    def __init__(
        self,
        u_i,
        tree,
        hip,
        pairs: PairDatabase,
        max_stars: int = 12,
        max_triangles: int = 50,
    ):
        self.u_i, self.tree, self.hip, self.pairs = u_i, tree, hip, pairs
        self.max_stars = max_stars
        self.max_triangles = max_triangles

    def identify(
        self,
        v_c,
        uv,
        geometry: CameraGeometry,
        config: LisConfig,
        focal_known: bool = True,
        sigma_px=None,
    ) -> Identification:
        n = min(len(v_c), self.max_stars)
        if n < 4:
            return Identification(Reason.TOO_FEW_STARS)
        sigma = sigmas(config, sigma_px, len(v_c), geometry)
        tol = pair_tolerance(config, geometry)
        ang = angle_matrix(v_c[:n])
        n_stars = len(self.u_i)
        cache: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

        def cand(x, y):
            key = (min(x, y), max(x, y))
            if key not in cache:
                cache[key] = _both(*self.pairs.within(ang[x, y] - tol, ang[x, y] + tol))
            return cache[key]

        tried = 0
        for i, j, k in mortari_triples(n):
            if tried >= config.max_candidates:
                break
            tri = triangles(cand(i, j), cand(i, k), cand(j, k), n_stars)[: self.max_triangles]
            if len(tri) == 0:
                continue
            # The pyramid's fourth star, for all candidate triangles at once.
            for r in range(n):
                if r in (i, j, k):
                    continue
                ra, rb = cand(i, r)
                for a, b, c in tri:
                    ds = rb[np.searchsorted(ra, a, "left") : np.searchsorted(ra, a, "right")]
                    if len(ds) == 0:
                        continue
                    jr, kr = cand(j, r), cand(k, r)
                    db_ = jr[1][
                        np.searchsorted(jr[0], b, "left") : np.searchsorted(jr[0], b, "right")
                    ]
                    dc_ = kr[1][
                        np.searchsorted(kr[0], c, "left") : np.searchsorted(kr[0], c, "right")
                    ]
                    d = np.intersect1d(np.intersect1d(ds, db_), dc_)
                    d = d[(d != a) & (d != b) & (d != c)]
                    if len(d) != 1:
                        continue
                    tried += 1
                    found = confirm(
                        [i, j, k, r],
                        [a, b, c, int(d[0])],
                        v_c,
                        uv,
                        geometry,
                        self.u_i,
                        self.tree,
                        self.hip,
                        config,
                        sigma,
                    )
                    if found is not None:
                        return with_tried(found, tried)
                break  # one fourth star decides for this triple (Mortari's pyramid)
        return Identification(Reason.NO_MATCH, candidates_tried=tried)


def pair_tolerance(config: LisConfig, geometry: CameraGeometry) -> float:
    """Angle tolerance: 4 sigma of a pair angle from two centroids of ``centroid_sigma_px``."""
    return 4.0 * math.sqrt(2.0) * config.centroid_sigma_px / geometry.fx + 2e-5
