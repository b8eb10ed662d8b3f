"""Compiled inner loop of tracking's window search (:mod:`.tracking`, Numba).

* :func:`window_peaks`: each search window's median background, its brightest pixel and that
  pixel's second brightest neighbour.

Compiled once per machine and cached on disk (``cache=True``, in ``NUMBA_CACHE_DIR``); each is
tested against a plain NumPy statement of what it computes (``tests/test_kernels.py``).
"""

from __future__ import annotations

import numpy as np

from citlalli.jit import njit


@njit(cache=True)
def window_peaks(
    img: np.ndarray, cu0: np.ndarray, cv0: np.ndarray, radii: np.ndarray, R: int, limits: np.ndarray
):
    """For each search window (centre pixel ``(cu0, cv0)``, the pixels of the ``(2R + 1)^2``
    box within ``radii + 2`` of the centre and inside its ``limits`` ``(v0, v1, u0, u1)``: the
    image, or the read-out window that holds the prediction): the median of its pixels (the
    background), its brightest pixel ``(pu, pv)`` and that pixel's value above the
    background, and the second brightest of its four neighbours above the background (a star
    lights one along each axis; a hot pixel, even smeared by a lossy codec, one at the most).
    A window with no pixel gets ``peak = -inf``."""
    n = cu0.shape[0]
    pu = np.empty(n, np.int64)
    pv = np.empty(n, np.int64)
    bg = np.empty(n)
    peak = np.empty(n)
    nb = np.empty(n)
    vals = np.empty((2 * R + 1) ** 2)
    for k in range(n):
        v_lo, v_hi, u_lo, u_hi = limits[k, 0], limits[k, 1], limits[k, 2], limits[k, 3]
        lim = (radii[k] + 2.0) ** 2
        m = 0
        best = -np.inf
        bu, bv = cu0[k], cv0[k]
        for dv in range(-R, R + 1):
            v = cv0[k] + dv
            if v < v_lo or v >= v_hi:
                continue
            for du in range(-R, R + 1):
                u = cu0[k] + du
                if u < u_lo or u >= u_hi or du * du + dv * dv > lim:
                    continue
                x = float(img[v, u])
                vals[m] = x
                m += 1
                if x > best:
                    best, bu, bv = x, u, v
        if m == 0:
            pu[k], pv[k], bg[k], peak[k], nb[k] = cu0[k], cv0[k], 0.0, -np.inf, -np.inf
            continue
        b = np.median(vals[:m])
        top = second = -np.inf
        for dv, du in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            v = min(max(bv + dv, v_lo), v_hi - 1)
            u = min(max(bu + du, u_lo), u_hi - 1)
            x = float(img[v, u])
            if x > top:
                top, second = x, top
            elif x > second:
                second = x
        pu[k], pv[k], bg[k], peak[k], nb[k] = bu, bv, b, best - b, second - b
    return pu, pv, bg, peak, nb
