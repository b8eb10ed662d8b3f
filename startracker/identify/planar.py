"""Planar-triangle identification (Cole & Crassidis, "Fast star-pattern recognition using planar
triangles", JGCD 29(1), 2006; the UNICAMP seed's method).

Features of the planar triangle spanned by three unit vectors (chord sides ``a, b, c``):
the area by Heron's formula, ``A = sqrt(s (s - a)(s - b)(s - c))`` with ``s = (a + b + c) / 2``,
and the polar moment ``J = A (a^2 + b^2 + c^2) / 36``. The database holds every triangle of
bright stars (``mag <= 5.5``) with all sides within the field, built from KD-tree
neighbourhoods (:mod:`.triangles`), sorted by area with a k-vector (:mod:`.kvector`). A look-up
takes the area range, then filters on ``J``; each match's vertices are put in order of their
opposite side and go to the shared confirmation (3 correspondences). Needs the focal length.
"""

from __future__ import annotations

import time

import numpy as np

from citlalli.cache import cached_arrays
from citlalli.startracker.camera import CameraGeometry
from citlalli.startracker.identify import Identification, LisConfig
from citlalli.startracker.identify.common import confirm, sigmas, with_tried
from citlalli.startracker.identify.database import PatternDatabase, combos
from citlalli.startracker.identify.kvector import KVector
from citlalli.startracker.identify.triangles import enumerate_triangles
from citlalli.startracker.reasons import Reason

MAG_LIMIT = 5.5


def area_moment(chords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heron area and polar moment of planar triangles with chord sides ``(m, 3)``."""
    a, b, c = chords[:, 0], chords[:, 1], chords[:, 2]
    s = 0.5 * (a + b + c)
    area = np.sqrt(np.clip(s * (s - a) * (s - b) * (s - c), 0.0, None))
    return area, area * (a * a + b * b + c * c) / 36.0


def _chords(u: np.ndarray, tri: np.ndarray) -> np.ndarray:
    a, b, c = u[tri[:, 0]], u[tri[:, 1]], u[tri[:, 2]]
    return np.stack(
        [
            np.linalg.norm(b - c, axis=1),
            np.linalg.norm(a - c, axis=1),
            np.linalg.norm(a - b, axis=1),
        ],
        axis=1,
    )


def _canonical(tri: np.ndarray, chords: np.ndarray) -> np.ndarray:
    """Vertices ordered by their opposite side, smallest first."""
    order = np.argsort(chords, axis=1, kind="stable")
    return np.take_along_axis(tri, order, axis=1)


class TriangleDatabase:
    def __init__(self, arrays: dict):
        self.tri = arrays["tri"]
        self.area = arrays["area"]
        self.moment = arrays["moment"]
        self.kvec = KVector(self.area)  # area is stored sorted: order is the identity
        self.build_s = float(arrays["build_s"])

    @property
    def size_bytes(self) -> int:
        return self.tri.nbytes + self.area.nbytes + self.moment.nbytes + self.kvec.k.nbytes


def build_triangles(db: PatternDatabase, max_side_rad: float, key: dict) -> TriangleDatabase:
    def build():
        t0 = time.perf_counter()
        bright = np.flatnonzero(db.mag <= MAG_LIMIT)
        from scipy.spatial import cKDTree

        u = db.u_i[bright]
        tri = bright[enumerate_triangles(u, cKDTree(u), max_side_rad)]
        ch = _chords(db.u_i, tri)
        area, moment = area_moment(ch)
        tri = _canonical(tri, ch)
        o = np.argsort(area, kind="stable")
        return {
            "tri": tri[o].astype(np.int32),
            "area": area[o],
            "moment": moment[o],
            "build_s": np.float64(time.perf_counter() - t0),
        }

    return TriangleDatabase(
        cached_arrays(
            "planar", {**key, "max_side": max_side_rad, "mag": MAG_LIMIT, "version": 1}, build
        )
    )


class PlanarTriangleIdentifier:
    name = "planar-triangle"
    #: Whether it needs the focal length (a calibrated FOV) to identify.
    needs_focal_length = True

    def __init__(self, db: PatternDatabase, tdb: TriangleDatabase, max_stars: int = 10):
        self.db, self.tdb, self.max_stars = db, tdb, max_stars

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
        if n < 3:
            return Identification(Reason.TOO_FEW_STARS)
        sigma = sigmas(config, sigma_px, len(v_c), geometry)
        img = combos(n, 3)
        img = img[np.lexsort((img[:, 1], img[:, 0], img[:, 2]))]  # brightest triangles first
        ch = _chords(v_c, img)
        area, moment = area_moment(ch)
        # Error of A and J from a chord error ds = 4 sqrt(2) sigma (numerical derivatives).
        ds = 4.0 * np.sqrt(2.0) * config.centroid_sigma_px / geometry.fx + 1e-6
        dA = np.zeros(len(img))
        dJ = np.zeros(len(img))
        for k in range(3):
            bump = ch.copy()
            bump[:, k] += ds
            a2, j2 = area_moment(bump)
            dA += (a2 - area) ** 2
            dJ += (j2 - moment) ** 2
        dA, dJ = np.sqrt(dA), np.sqrt(dJ)
        img = _canonical(img, ch)
        t = self.tdb
        tried = 0
        for r in range(len(img)):
            idx = t.kvec.range(area[r] - dA[r], area[r] + dA[r])
            if len(idx) == 0:
                continue
            idx = idx[np.abs(t.moment[idx] - moment[r]) <= dJ[r]]
            # Closest features first; a few per image triangle, so more triangles get a turn.
            dist = ((t.area[idx] - area[r]) / dA[r]) ** 2 + (
                (t.moment[idx] - moment[r]) / dJ[r]
            ) ** 2
            for d in idx[np.argsort(dist)][:6]:
                if tried >= config.max_candidates:
                    return Identification(Reason.NO_MATCH, candidates_tried=tried)
                tried += 1
                found = confirm(
                    img[r],
                    t.tri[d],
                    v_c,
                    uv,
                    geometry,
                    self.db.u_i,
                    self.db.tree,
                    self.db.hip,
                    config,
                    sigma,
                )
                if found is not None:
                    return with_tried(found, tried)
        return Identification(Reason.NO_MATCH, candidates_tried=tried)
