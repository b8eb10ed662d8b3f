"""Outlier-robust attitude: QUEST with iterative rejection of matches that do not fit.

A blend, a mismatched faint star or a hot pixel next to a predicted star leaves a residual
far beyond its predicted centroid error. Each pass solves with the kept matches and keeps
those whose residual is within ``gate`` sigmas (a 3.5-sigma gate drops a genuine star with
probability ~ exp(-3.5^2 / 2) = 0.2 % for 2-D residuals).
"""

from __future__ import annotations

import numpy as np

from citlalli.startracker.attitude import AttitudeSolution, quest, residuals


def robust_solve(
    b_c: np.ndarray, r_i: np.ndarray, sigma: np.ndarray, gate: float = 3.5, min_stars: int = 4
) -> tuple[AttitudeSolution, np.ndarray]:
    """QUEST, then drop the matches whose residual exceeds ``gate`` times their sigma (a blend,
    a mismatched faint star) and solve again, until the kept set settles.

    Returns the solution from the kept matches and the kept mask.
    """
    keep = np.ones(len(b_c), dtype=bool)
    sol = quest.solve(b_c, r_i, sigma)
    for _ in range(3):
        z = residuals(sol.q_ic, b_c, r_i) / sigma
        new = z <= gate
        if new.sum() < min_stars:  # never below min_stars: keep the best ones
            new = np.zeros(len(z), dtype=bool)
            new[np.argsort(z)[:min_stars]] = True
        if (new == keep).all():
            break
        keep = new
        sol = quest.solve(b_c[keep], r_i[keep], sigma[keep])
    return sol, keep
