"""Star-pair database for the pair-based strategies (pyramid, geometric voting): every pair of
table stars closer than the largest field diagonal, with its angle, searchable by k-vector.

Pairs come from a KD-tree neighbour query (``scipy.spatial.cKDTree.query_pairs``), not from an
O(n^2) scan. Cached as ``.npz`` keyed by the star table and the maximum angle.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from citlalli.cache import cached_arrays
from citlalli.startracker.identify.kvector import KVector


@dataclass
class PairDatabase:
    i: np.ndarray  # (m,) first star of each pair (table rows), sorted by angle
    j: np.ndarray
    angle: np.ndarray  # rad, ascending
    kvec: KVector
    build_s: float

    @property
    def size_bytes(self) -> int:
        return self.i.nbytes + self.j.nbytes + self.angle.nbytes + self.kvec.k.nbytes

    def within(self, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (both stars) whose angle lies in ``[lo, hi]``."""
        idx = self.kvec.range(lo, hi)
        return self.i[idx], self.j[idx]


def build_pairs(u_i: np.ndarray, tree, max_angle_rad: float, key: dict) -> PairDatabase:
    def build():
        t0 = time.perf_counter()
        pairs = tree.query_pairs(2.0 * math.sin(max_angle_rad / 2.0), output_type="ndarray")
        ang = 2.0 * np.arcsin(
            np.clip(np.linalg.norm(u_i[pairs[:, 0]] - u_i[pairs[:, 1]], axis=1) / 2, 0, 1)
        )
        order = np.argsort(ang, kind="stable")
        return {
            "i": pairs[order, 0].astype(np.int32),
            "j": pairs[order, 1].astype(np.int32),
            "angle": ang[order],
            "build_s": np.float64(time.perf_counter() - t0),
        }

    a = cached_arrays(
        "pairs", {**key, "max_angle_rad": max_angle_rad, "n": len(u_i), "version": 1}, build
    )
    return PairDatabase(a["i"], a["j"], a["angle"], KVector(a["angle"]), float(a["build_s"]))
