"""Outlier-robust attitude: QUEST with iterative rejection of matches that do not fit.

A blend, a mismatched faint star or a hot pixel next to a predicted star leaves a residual
far beyond its predicted centroid error. Each pass solves with the kept matches and keeps
those whose residual is within ``gate`` sigmas (a 3.5-sigma gate drops a genuine star with
probability ~ exp(-3.5^2 / 2) = 0.2 % for 2-D residuals).
"""

from __future__ import annotations

import numpy as np

from citlalli.startracker.attitude import AttitudeSolution, fisher_covariance_w, quest, residuals


def robust_solve(
    b_c: np.ndarray, r_i: np.ndarray, sigma: np.ndarray, gate: float = 3.5, min_stars: int = 4
) -> tuple[AttitudeSolution, np.ndarray]:
    """QUEST, then drop the matches whose residual exceeds ``gate`` times their sigma (a blend,
    a mismatched faint star) and solve again, until the kept set settles.

    Returns the solution from the kept matches and the kept mask.
    """
    if not (isinstance(sigma, np.ndarray) and sigma.shape == (len(b_c),)):
        sigma = np.broadcast_to(np.asarray(sigma, dtype=float), (len(b_c),))
    w = 1.0 / sigma**2
    keep = np.ones(len(b_c), dtype=bool)
    q = quest.quaternion(b_c, r_i, w)
    resid = residuals(q, b_c, r_i)
    for _ in range(3):
        z = resid / sigma
        new = z <= gate
        if new.sum() < min_stars:  # never below min_stars: keep the best ones
            new = np.zeros(len(z), dtype=bool)
            new[np.argsort(z)[:min_stars]] = True
        if (new == keep).all():
            break
        keep = new
        q = quest.quaternion(b_c[keep], r_i[keep], w[keep])
        resid = residuals(q, b_c, r_i)
    # The covariance once, for the kept set (Shuster's, as quest.solve gives).
    P_c = fisher_covariance_w(b_c[keep], w[keep])
    return AttitudeSolution(q, P_c, "quest", resid[keep]), keep
