"""Markley's SVD solution of Wahba's problem (J. Astronaut. Sci. 36(3), 1988).

``B = U S V^T``; the optimal ``A = U diag(1, 1, det U det V) V^T``. The reference solver: exact
and robust for any geometry, if slower than QUEST.
"""

from __future__ import annotations

import numpy as np

from citlalli.rotations import matrix_to_quat, quat_conj
from citlalli.startracker.attitude import (
    AttitudeSolution,
    _weights,
    attitude_profile,
    fisher_covariance,
    residuals,
)


def solve(b_c, r_i, sigma_rad=None) -> AttitudeSolution:
    b_c, r_i = np.asarray(b_c, float), np.asarray(r_i, float)
    w = _weights(sigma_rad, len(b_c))
    U, _, Vt = np.linalg.svd(attitude_profile(b_c, r_i, w))
    d = np.linalg.det(U) * np.linalg.det(Vt)
    A = U @ np.diag([1.0, 1.0, d]) @ Vt  # R_ci
    q_ic = quat_conj(matrix_to_quat(A))
    q_ic = q_ic if q_ic[0] >= 0 else -q_ic
    sig = np.sqrt(1.0 / w)
    return AttitudeSolution(q_ic, fisher_covariance(b_c, sig), "svd", residuals(q_ic, b_c, r_i))
