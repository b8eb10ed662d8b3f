"""Davenport's q-method (Keat 1977; Markley & Crassidis 2014, sec. 5.3.1).

The loss ``L(A) = lambda_0 - tr(A B^T)`` is minimized by the quaternion that is the eigenvector
of ``K`` (:func:`~citlalli.startracker.attitude.davenport_k`) with the largest eigenvalue
(``q^T K q = tr(A B^T)``), solved here with ``numpy.linalg.eigh``.
"""

from __future__ import annotations

import numpy as np

from citlalli.startracker.attitude import (
    AttitudeSolution,
    _weights,
    attitude_profile,
    davenport_k,
    fisher_covariance,
    q_ic_from_markley,
    residuals,
)


def solve(b_c, r_i, sigma_rad=None) -> AttitudeSolution:
    b_c, r_i = np.asarray(b_c, float), np.asarray(r_i, float)
    w = _weights(sigma_rad, len(b_c))
    _, vecs = np.linalg.eigh(davenport_k(attitude_profile(b_c, r_i, w)))
    q_ic = q_ic_from_markley(vecs[:, -1])
    return AttitudeSolution(
        q_ic, fisher_covariance(b_c, np.sqrt(1 / w)), "qmethod", residuals(q_ic, b_c, r_i)
    )
