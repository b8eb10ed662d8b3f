"""QUEST (Shuster & Oh, "Three-axis attitude determination from vector observations",
J. Guid. Control 4(1), 1981; Markley & Crassidis 2014, sec. 5.3.2).

The largest eigenvalue of ``K`` solves the characteristic equation
``lambda^4 - (a + b) lambda^2 - c lambda + (a b + c sigma - d) = 0`` with ``a = sigma^2 - kappa``,
``b = sigma^2 + z^T z``, ``c = Delta + z^T S z``, ``d = z^T S^2 z``, ``kappa = tr adj S``,
``Delta = det S``; Newton's iteration from ``lambda_0 = sum w`` converges in a few steps. The
optimal quaternion is ``[X, gamma]`` with ``X = (alpha I + beta S + S^2) z``,
``alpha = lambda^2 - sigma^2 + kappa``, ``beta = lambda - sigma``,
``gamma = (lambda + sigma) alpha - Delta``.

``gamma`` vanishes for a rotation of 180 deg, where QUEST loses precision. The method of
sequential rotations (Shuster & Natanson 1993) solves instead for the reference vectors turned
by 180 deg about x, y or z (whichever gives the largest ``|gamma|``) and turns the answer back.
"""

from __future__ import annotations

import numpy as np

from citlalli.rotations import quat_multiply
from citlalli.startracker.attitude import (
    AttitudeSolution,
    _weights,
    attitude_profile,
    fisher_covariance,
    q_ic_from_markley,
    residuals,
)

_FLIPS = (np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0]))
_FLIP_Q = (
    np.array([0.0, 1.0, 0.0, 0.0]),
    np.array([0.0, 0.0, 1.0, 0.0]),
    np.array([0.0, 0.0, 0.0, 1.0]),
)


def _quest_markley(B: np.ndarray, lam0: float) -> tuple[np.ndarray, float]:
    S = B + B.T
    z = np.array([B[1, 2] - B[2, 1], B[2, 0] - B[0, 2], B[0, 1] - B[1, 0]])
    sigma = np.trace(B)
    # kappa = tr(adj S): the sum of the principal 2x2 minors.
    kappa = (
        S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
        + S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]
        + S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
    )  # fmt: skip
    delta = np.linalg.det(S)
    a = sigma**2 - kappa
    b = sigma**2 + z @ z
    c = delta + z @ S @ z
    d = z @ S @ S @ z
    lam = lam0
    for _ in range(50):
        f = lam**4 - (a + b) * lam**2 - c * lam + (a * b + c * sigma - d)
        fp = 4 * lam**3 - 2 * (a + b) * lam - c
        step = f / fp if fp != 0 else 0.0
        lam -= step
        if abs(step) < 1e-15 * max(1.0, lam0):
            break
    alpha = lam**2 - sigma**2 + kappa
    beta = lam - sigma
    gamma = (lam + sigma) * alpha - delta
    X = (alpha * np.eye(3) + beta * S + S @ S) @ z
    q = np.concatenate([X, [gamma]])
    return q / np.linalg.norm(q), abs(gamma) / np.linalg.norm(q)


def solve(b_c, r_i, sigma_rad=None) -> AttitudeSolution:
    b_c, r_i = np.asarray(b_c, float), np.asarray(r_i, float)
    w = _weights(sigma_rad, len(b_c))
    lam0 = float(w.sum())
    q_m, g = _quest_markley(attitude_profile(b_c, r_i, w), lam0)
    q_ic = q_ic_from_markley(q_m)
    if g < 0.1:  # near 180 deg: sequential rotations
        best = None
        for flip, fq in zip(_FLIPS, _FLIP_Q, strict=True):
            qf, gf = _quest_markley(attitude_profile(b_c, r_i @ flip.T, w), lam0)
            if best is None or gf > best[1]:
                best = (qf, gf, fq)
        qf, _, fq = best
        # Solved for r' = F r, i.e. R_ci' with R_ci = R_ci' F: q_ic = q_F ⊗ q_ic'.
        q_ic = quat_multiply(fq, q_ic_from_markley(qf))
        q_ic = q_ic if q_ic[0] >= 0 else -q_ic
    return AttitudeSolution(
        q_ic, fisher_covariance(b_c, np.sqrt(1 / w)), "quest", residuals(q_ic, b_c, r_i)
    )
