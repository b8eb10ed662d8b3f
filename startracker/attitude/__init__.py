"""Attitude from matched star vectors: Wahba's problem, four ways, with covariance.

Given unit vectors ``b_k`` measured in the camera frame ``c`` and their catalogue directions
``r_k`` in ``i``, find the rotation ``A = R_ci`` minimizing ``sum_k w_k |b_k - A r_k|^2``
(Wahba 1965) with ``w_k = 1 / sigma_k^2``. One module per algorithm:

* :mod:`.triad`: TRIAD (Black 1964), two vectors.
* :mod:`.qmethod`: Davenport's q-method, the largest eigenvector of the 4x4 ``K`` matrix.
* :mod:`.quest`: QUEST (Shuster & Oh 1981) with the method of sequential rotations.
* :mod:`.svd`: Markley's SVD method (1988), the reference.

Conventions (``docs/conventions.md``): every solver returns ``q_ic`` (scalar first). Markley
and Crassidis write ``A``'s quaternion scalar-last with their reversed multiplication; for
``A = R_ci`` that quaternion ``[q_vec, q4]`` reordered to ``[q4, q_vec]`` *is* ``q_ic`` in ours
(:func:`q_ic_from_markley`, the one place the conversion happens).

Covariance: with measurement noise of ``sigma_k`` (rad, per axis, perpendicular to ``b_k``) the
Fisher information of the body-frame error ``dtheta`` (``q_true = q_est ⊗ Exp(dtheta)``) is
``F = sum_k (I - b_k b_k^T) / sigma_k^2`` and ``P = F^-1`` (Shuster 1989; Markley & Crassidis,
*Fundamentals of Spacecraft Attitude Determination and Control*, 2014, eq. 5.67), in ``c``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from citlalli.rotations import quat_canonical, quat_to_matrix


@dataclass(frozen=True)
class AttitudeSolution:
    """A solved attitude: ``q_ic``, its covariance (rad^2, about ``c`` axes), the residuals."""

    q_ic: np.ndarray
    P_c: np.ndarray
    method: str
    residuals_rad: np.ndarray

    @property
    def sigma_arcsec(self) -> np.ndarray:
        """1-sigma errors about the camera X, Y (cross-boresight) and Z (roll) axes, arcsec."""
        return np.degrees(np.sqrt(np.diag(self.P_c))) * 3600.0

    @property
    def rms_arcsec(self) -> float:
        return (
            float(np.degrees(np.sqrt(np.mean(self.residuals_rad**2))) * 3600.0)
            if len(self.residuals_rad)
            else 0.0
        )


def q_ic_from_markley(q_markley: np.ndarray) -> np.ndarray:
    """Markley-Crassidis ``[q1, q2, q3, q4]`` of ``A = R_ci`` -> our ``q_ic`` ``[w, x, y, z]``."""
    q = np.asarray(q_markley, dtype=float)
    return quat_canonical(np.array([q[3], q[0], q[1], q[2]]))


def attitude_profile(b_c: np.ndarray, r_i: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``B = sum_k w_k b_k r_k^T`` (Markley & Crassidis eq. 5.9)."""
    return (np.asarray(w)[:, None] * np.asarray(b_c)).T @ np.asarray(r_i)


def davenport_k(B: np.ndarray) -> np.ndarray:
    """Davenport's ``K`` (scalar-last), eq. 5.17."""
    S = B + B.T
    z = np.array([B[1, 2] - B[2, 1], B[2, 0] - B[0, 2], B[0, 1] - B[1, 0]])
    sigma = np.trace(B)
    K = np.empty((4, 4))
    K[:3, :3] = S - sigma * np.eye(3)
    K[:3, 3] = z
    K[3, :3] = z
    K[3, 3] = sigma
    return K


def fisher_covariance(b_c: np.ndarray, sigma_rad: np.ndarray) -> np.ndarray:
    """``P = [sum (I - b b^T) / sigma^2]^-1`` (rad^2, ``c``)."""
    b = np.asarray(b_c, dtype=float)
    w = 1.0 / np.asarray(sigma_rad, dtype=float) ** 2
    F = np.eye(3) * w.sum() - (w[:, None] * b).T @ b
    return np.linalg.inv(F)


def residuals(q_ic: np.ndarray, b_c: np.ndarray, r_i: np.ndarray) -> np.ndarray:
    """Angles (rad) between measured and predicted directions."""
    pred = np.asarray(r_i) @ quat_to_matrix(q_ic)  # rows: R_ci r
    dots = np.clip(np.sum(pred * np.asarray(b_c), axis=1), -1.0, 1.0)
    return np.arccos(dots)


def _weights(sigma_rad, n: int) -> np.ndarray:
    if sigma_rad is None:
        return np.ones(n)
    s = np.broadcast_to(np.asarray(sigma_rad, dtype=float), (n,))
    return 1.0 / s**2


def solve(b_c, r_i, sigma_rad=None, method: str = "quest") -> AttitudeSolution:
    """Solve with a named method (``triad``, ``qmethod``, ``quest``, ``svd``)."""
    from citlalli.startracker.attitude import qmethod, quest, svd, triad

    fn = {"triad": triad.solve, "qmethod": qmethod.solve, "quest": quest.solve, "svd": svd.solve}
    if method not in fn:
        from citlalli.errors import ConfigError

        raise ConfigError("attitude.method", method, "one of " + ", ".join(fn))
    return fn[method](b_c, r_i, sigma_rad)
