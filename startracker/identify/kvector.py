"""Mortari's k-vector range search (Mortari & Neta, "k-vector range searching techniques",
AAS 00-128, 2000).

For values ``y`` sorted ascending, a straight line ``z(i) = m i + q`` through (just outside) the
first and last values, and ``k[i]`` = the number of values ``<= z(i)``. The indices of all values
in ``[ya, yb]`` then lie in ``k[jb] .. k[jt]`` with ``jb = floor((ya - q) / m)`` and
``jt = ceil((yb - q) / m)``: a range query in O(1) plus the (few) values returned, with no
search. The few values at the ends of the returned range outside ``[ya, yb]`` are trimmed.
"""

from __future__ import annotations

import math

import numpy as np


class KVector:
    """k-vector over ``values``; :meth:`range` returns indices into the *sorted* order."""

    def __init__(self, values: np.ndarray):
        v = np.asarray(values, dtype=float)
        self.order = np.argsort(v, kind="stable")
        self.y = v[self.order]
        n = len(self.y)
        eps = 2.22e-16 * max(abs(self.y[0]), abs(self.y[-1]), 1.0) * 10 if n else 0.0
        lo, hi = (self.y[0] - eps, self.y[-1] + eps) if n else (0.0, 1.0)
        self.m = (hi - lo) / max(n - 1, 1)
        self.q = lo - self.m
        z = self.m * np.arange(n) + self.q
        self.k = np.searchsorted(self.y, z, side="right")  # built once

    def range(self, ya: float, yb: float) -> np.ndarray:
        """Sorted-order indices of the values within ``[ya, yb]``."""
        n = len(self.y)
        if n == 0 or yb < ya:
            return np.zeros(0, dtype=np.intp)
        jb = max(0, min(n - 1, math.floor((ya - self.q) / self.m)))
        jt = max(0, min(n - 1, math.ceil((yb - self.q) / self.m)))
        start, stop = int(self.k[jb]), int(self.k[jt])
        idx = np.arange(max(start - 1, 0), min(stop + 1, n))
        sel = idx[(self.y[idx] >= ya) & (self.y[idx] <= yb)]
        return sel
