"""Overlapping Allan deviation (IEEE Std 952-1997, eq. C.11), for the tests."""

import numpy as np


def allan_deviation(rate: np.ndarray, dt: float, taus_s: np.ndarray) -> np.ndarray:
    """Overlapping Allan deviation of a rate series ``(n,)`` sampled every ``dt`` s."""
    theta = np.concatenate([[0.0], np.cumsum(rate) * dt])
    out = []
    for tau in taus_s:
        m = int(round(tau / dt))
        d = theta[2 * m :] - 2.0 * theta[m:-m] + theta[: -2 * m]
        out.append(np.sqrt(np.mean(d**2) / (2.0 * (m * dt) ** 2)))
    return np.array(out)
