"""Quasi-equilateral triangles with statistical voting (INAOE seed thesis, secs. 5.2.1-5.2.4).

* Catalogue: quasi-uniform (sec. 5.2.1): of any stars closer than ``phi_min`` (1 deg) only the
  brightest is kept (:func:`citlalli.startracker.catalog.quasi_uniform` on the star table).
* Database (sec. 5.2.3, Table 5.1): every triangle of that catalogue whose sides ``phi_c <= phi_m
  <= phi_g`` (smallest, middle, largest) are within the field and within +-50 % of the middle
  one, with the columns ``e1, e2, e3, phi_m, phi_p, dphi_mc, dphi_mg``: ``phi_p`` the mean side,
  ``dphi_mc = (phi_m - phi_c) / phi_m`` and ``dphi_mg = (phi_g - phi_m) / phi_m`` in per cent;
  ``e1`` is the star between ``phi_m`` and ``phi_g``, ``e2`` between ``phi_m`` and ``phi_c``,
  ``e3`` between ``phi_c`` and ``phi_g``. Sorted by ``phi_m`` (k-vector).
* Identification (sec. 5.2.4): image stars within ``phi_min`` of a brighter one are dropped;
  every quasi-equilateral triangle of the brightest stars is looked up (``phi_m`` range, then
  ``phi_p`` and the two differences); each match votes for its three (image star, catalogue
  star) roles. Each image star takes its most-voted catalogue star; the best-supported
  correspondences go to the shared confirmation. Needs the focal length.
"""

from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np
from scipy.spatial import cKDTree

from citlalli.cache import cached_arrays
from citlalli.startracker.camera import CameraGeometry
from citlalli.startracker.catalog import quasi_uniform, uniformity_eigenvalues
from citlalli.startracker.identify import Identification, LisConfig
from citlalli.startracker.identify.common import angle_matrix, confirm, sigmas, with_tried
from citlalli.startracker.identify.database import PatternDatabase, combos
from citlalli.startracker.identify.kvector import KVector
from citlalli.startracker.identify.triangles import enumerate_triangles, sides
from citlalli.startracker.reasons import Reason

PHI_MIN_DEG = 1.0
BAND = 0.5  # sides within +-50 % of the middle one


def qe_features(sd: np.ndarray, tri: np.ndarray):
    """From sides opposite each vertex (m, 3): the roles (e1, e2, e3) and the thesis' keys.

    Returns roles (m, 3) as vertex indices into ``tri``'s rows, phi_m, phi_p, dphi_mc, dphi_mg
    and a mask of the quasi-equilateral ones."""
    order = np.argsort(sd, axis=1, kind="stable")  # vertex opposite phi_c, phi_m, phi_g
    s = np.take_along_axis(sd, order, axis=1)
    phi_c, phi_m, phi_g = s[:, 0], s[:, 1], s[:, 2]
    # The vertex between two sides is the one opposite the third.
    e1 = np.take_along_axis(tri, order[:, 0:1], axis=1)[:, 0]  # between phi_m and phi_g
    e2 = np.take_along_axis(tri, order[:, 2:3], axis=1)[:, 0]  # between phi_m and phi_c
    e3 = np.take_along_axis(tri, order[:, 1:2], axis=1)[:, 0]  # between phi_c and phi_g
    dmc = 100.0 * (phi_m - phi_c) / phi_m
    dmg = 100.0 * (phi_g - phi_m) / phi_m
    ok = (dmc <= 100 * BAND) & (dmg <= 100 * BAND)
    return np.stack([e1, e2, e3], axis=1), phi_m, s.mean(axis=1), dmc, dmg, ok


class QEDatabase:
    def __init__(self, a: dict):
        self.roles = a["roles"]
        self.phi_m, self.phi_p, self.dmc, self.dmg = a["phi_m"], a["phi_p"], a["dmc"], a["dmg"]
        self.kvec = KVector(self.phi_m)
        self.uniform = a["uniform"]
        self.uniform_eigenvalues = a["uniform_eigenvalues"]
        self.build_s = float(a["build_s"])

    @property
    def size_bytes(self) -> int:
        return sum(
            x.nbytes for x in (self.roles, self.phi_m, self.phi_p, self.dmc, self.dmg, self.kvec.k)
        )


def build_qe(db: PatternDatabase, max_side_rad: float, key: dict) -> QEDatabase:
    def build():
        t0 = time.perf_counter()
        keep = np.flatnonzero(quasi_uniform(db.mag, db.u_i, math.radians(PHI_MIN_DEG)))
        eig = uniformity_eigenvalues(db.u_i[keep])  # the thesis' check: each near 1/3
        u = db.u_i[keep]
        tri = keep[enumerate_triangles(u, cKDTree(u), 0.95 * max_side_rad)]
        roles, pm, pp, dmc, dmg, ok = qe_features(sides(db.u_i, tri), tri)
        o = np.argsort(pm[ok], kind="stable")
        return {
            "roles": roles[ok][o].astype(np.int32),
            "phi_m": pm[ok][o],
            "phi_p": pp[ok][o],
            "dmc": dmc[ok][o],
            "dmg": dmg[ok][o],
            "uniform": keep.astype(np.int32),
            "uniform_eigenvalues": eig,
            "build_s": np.float64(time.perf_counter() - t0),
        }

    return QEDatabase(
        cached_arrays(
            "quasi-equilateral",
            {**key, "max_side": max_side_rad, "phi_min": PHI_MIN_DEG, "band": BAND, "version": 2},
            build,
        )
    )


class QuasiEquilateralIdentifier:
    name = "quasi-equilateral"
    #: Whether it needs the focal length (a calibrated FOV) to identify.
    needs_focal_length = True

    def __init__(
        self, db: PatternDatabase, qe: QEDatabase, max_stars: int = 12, votes_needed: int = 2
    ):
        self.db, self.qe = db, qe
        self.max_stars, self.votes_needed = max_stars, votes_needed

    def identify(
        self,
        v_c,
        uv,
        geometry: CameraGeometry,
        config: LisConfig,
        focal_known: bool = True,
        sigma_px=None,
    ) -> Identification:
        sigma = sigmas(config, sigma_px, len(v_c), geometry)
        # Image stars within phi_min of a brighter one are dropped (the catalogue's rule).
        ang_all = angle_matrix(v_c[: 3 * self.max_stars])
        chosen: list[int] = []
        for k in range(len(ang_all)):
            if all(ang_all[k, j] >= math.radians(PHI_MIN_DEG) for j in chosen):
                chosen.append(k)
            if len(chosen) == self.max_stars:
                break
        if len(chosen) < 3:
            return Identification(Reason.TOO_FEW_STARS)
        chosen = np.asarray(chosen)
        tri = chosen[combos(len(chosen), 3)]
        roles, pm, pp, dmc, dmg, ok = qe_features(sides(v_c, tri), tri)
        tol = 4.0 * math.sqrt(2.0) * config.centroid_sigma_px / geometry.fx + 1e-5
        q = self.qe
        votes: dict[int, Counter] = {}
        n_match = 0
        for r in np.flatnonzero(ok):
            idx = q.kvec.range(pm[r] - tol, pm[r] + tol)
            if len(idx) == 0:
                continue
            tol_pct = 100.0 * 3 * tol / pm[r]
            sel = idx[
                (np.abs(q.phi_p[idx] - pp[r]) <= tol)
                & (np.abs(q.dmc[idx] - dmc[r]) <= tol_pct)
                & (np.abs(q.dmg[idx] - dmg[r]) <= tol_pct)
            ]
            for d in sel[:20]:
                n_match += 1
                for img_star, cat_star in zip(roles[r], q.roles[d], strict=True):
                    votes.setdefault(int(img_star), Counter())[int(cat_star)] += 1
        # Statistical voting: each image star's most-voted catalogue star.
        best = sorted(
            ((c.most_common(1)[0][1], s, c.most_common(1)[0][0]) for s, c in votes.items()),
            reverse=True,
        )
        cand = [(s, cat) for n, s, cat in best if n >= self.votes_needed]
        if len(cand) < 3:
            return Identification(Reason.NO_MATCH, candidates_tried=n_match)
        ci = [s for s, _ in cand[:8]]
        si = [cat for _, cat in cand[:8]]
        found = confirm(
            ci, si, v_c, uv, geometry, self.db.u_i, self.db.tree, self.db.hip, config, sigma
        )
        if found is None and len(ci) > 3:
            # The best-voted three alone (a wrong vote among the rest would spoil the fit).
            found = confirm(
                ci[:3],
                si[:3],
                v_c,
                uv,
                geometry,
                self.db.u_i,
                self.db.tree,
                self.db.hip,
                config,
                sigma,
            )
        if found is None:
            return Identification(Reason.NO_MATCH, candidates_tried=n_match)
        return with_tried(found, n_match)
