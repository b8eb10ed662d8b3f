"""Compiled inner loop of the focal-length refit (:mod:`.calibration`, Numba).

* :func:`focal_gauss_newton`: the Gauss-Newton iterations of the focal-length refit of an
  approximate-FOV solve (:func:`citlalli.startracker.calibration.refine_focal`).

Compiled once per machine and cached on disk (``cache=True``, in ``NUMBA_CACHE_DIR``); each is
tested against a plain NumPy statement of what it computes (``tests/test_kernels.py``).
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.jit import njit
from citlalli.qkernels import qexp, qmatrix, qmul, qnormalize


@njit(cache=True)
def focal_gauss_newton(uv, r_i, q, fx, fy, cx, cy, iterations):
    """The Gauss-Newton iterations of :func:`citlalli.startracker.calibration.refine_focal`
    (its NumPy statement with ``compiled=False``): attitude ``q`` (scalar first) and the
    focal lengths of a pinhole camera fitted to the pixels ``uv`` of the stars ``r_i``
    (frame ``i``). Returns ``(q, fx, fy)``."""
    n = uv.shape[0]
    for _ in range(iterations):
        R = qmatrix(q)
        JtJ = np.zeros((4, 4))
        Jtr = np.zeros(4)
        row = np.empty(4)
        for k in range(n):
            c0 = r_i[k, 0] * R[0, 0] + r_i[k, 1] * R[1, 0] + r_i[k, 2] * R[2, 0]
            c1 = r_i[k, 0] * R[0, 1] + r_i[k, 1] * R[1, 1] + r_i[k, 2] * R[2, 1]
            c2 = r_i[k, 0] * R[0, 2] + r_i[k, 1] * R[1, 2] + r_i[k, 2] * R[2, 2]
            iz = 1.0 / c2
            a, b = c0 * iz, c1 * iz
            for axis in range(2):
                if axis == 0:  # d u / d c = fx (iz, 0, -a iz), times [c x]
                    d0, d1, d2 = fx * iz, 0.0, -fx * a * iz
                    res = uv[k, 0] - (fx * a + cx)
                    row[3] = fx * a
                else:  # d v / d c = fy (0, iz, -b iz)
                    d0, d1, d2 = 0.0, fy * iz, -fy * b * iz
                    res = uv[k, 1] - (fy * b + cy)
                    row[3] = fy * b
                # d . [c x] with [c x] rows (0, -c2, c1), (c2, 0, -c0), (-c1, c0, 0)
                row[0] = d1 * c2 - d2 * c1
                row[1] = -d0 * c2 + d2 * c0
                row[2] = d0 * c1 - d1 * c0
                for i in range(4):
                    Jtr[i] += row[i] * res
                    for j in range(4):
                        JtJ[i, j] += row[i] * row[j]
        step = np.linalg.solve(JtJ, Jtr)
        q = qnormalize(qmul(q, qexp(step[:3].copy())))
        fx, fy = fx * (1.0 + step[3]), fy * (1.0 + step[3])
        if np.abs(step).max() < 1e-11:
            break
    # The fit's pixel RMS, for the last attitude and focal lengths.
    R = qmatrix(q)
    ss = 0.0
    for k in range(n):
        c0 = r_i[k, 0] * R[0, 0] + r_i[k, 1] * R[1, 0] + r_i[k, 2] * R[2, 0]
        c1 = r_i[k, 0] * R[0, 1] + r_i[k, 1] * R[1, 1] + r_i[k, 2] * R[2, 1]
        c2 = r_i[k, 0] * R[0, 2] + r_i[k, 1] * R[1, 2] + r_i[k, 2] * R[2, 2]
        du = uv[k, 0] - (fx * c0 / c2 + cx)
        dv = uv[k, 1] - (fy * c1 / c2 + cy)
        ss += du * du + dv * dv
    rms = math.sqrt(ss / n) if n > 0 else 0.0
    return q, fx, fy, rms
