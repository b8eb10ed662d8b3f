"""TRIAD (Black 1964; Markley & Crassidis 2014, sec. 5.2.1), with Shuster & Oh's covariance.

Two frames are built from the first (most accurate) pair and the cross product:
``t1 = b1``, ``t2 = b1 x b2 / |b1 x b2|``, ``t3 = t1 x t2`` (and likewise from ``r``), and
``A = [t_b] [t_r]^T``. Covariance (Shuster & Oh 1981, eq. 76):
``P = s1^2 I + [ (s2^2 - s1^2) b1 b1^T + s1^2 (b1 . b2)(b1 b2^T + b2 b1^T) ] / |b1 x b2|^2``.
Only the first two vectors are used.
"""

from __future__ import annotations

import numpy as np

from citlalli.rotations import matrix_to_quat, quat_conj
from citlalli.startracker.attitude import AttitudeSolution, residuals


def _frame(v1: np.ndarray, v2: np.ndarray) -> np.ndarray:
    t2 = np.cross(v1, v2)
    t2 /= np.linalg.norm(t2)
    return np.stack([v1, t2, np.cross(v1, t2)], axis=1)


def solve(b_c, r_i, sigma_rad=None) -> AttitudeSolution:
    b_c, r_i = np.asarray(b_c, float), np.asarray(r_i, float)
    if len(b_c) < 2:
        raise ValueError("TRIAD needs two vectors")
    s = (
        np.ones(2)
        if sigma_rad is None
        else np.broadcast_to(np.asarray(sigma_rad, float), (len(b_c),))[:2]
    )
    A = _frame(b_c[0], b_c[1]) @ _frame(r_i[0], r_i[1]).T  # R_ci
    q_ic = quat_conj(matrix_to_quat(A))
    q_ic = q_ic if q_ic[0] >= 0 else -q_ic
    b1, b2 = b_c[0], b_c[1]
    cross2 = float(np.linalg.norm(np.cross(b1, b2)) ** 2)
    P = (
        s[0] ** 2 * np.eye(3)
        + (
            (s[1] ** 2 - s[0] ** 2) * np.outer(b1, b1)
            + s[0] ** 2 * (b1 @ b2) * (np.outer(b1, b2) + np.outer(b2, b1))
        )
        / cross2
    )
    return AttitudeSolution(q_ic, P, "triad", residuals(q_ic, b_c[:2], r_i[:2]))
