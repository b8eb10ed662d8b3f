"""Reference forms of the MEKF's covariance propagation: the whole 6 x 6 transition and
process noise (:func:`discretize`, the closed forms of :mod:`~citlalli.estimators.mekf_kernels`'
docstring) and the full matrix product of the augmented covariance (:func:`flush_augmented`).

The filter never calls them: it runs the block forms of :mod:`~citlalli.estimators.mekf_kernels`
(``_flush_plain``, ``_flush_augmented_blocks``), which multiply out only the blocks that are
not zero or the identity. ``tests/test_mekf.py`` requires the two to agree, and compares
:func:`discretize` with ``filterpy.common.van_loan_discretization``.
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.estimators.mekf_kernels import N_AUG, S_PA, _f1234, _g_integral, _mirror
from citlalli.jit import njit
from citlalli.qkernels import mm, mmt


@njit(cache=True)
def discretize(w: np.ndarray, dt: float, arw: float, rrw: float) -> tuple[np.ndarray, np.ndarray]:
    """``Phi`` and ``Q_d`` (6 x 6) of the error dynamics over ``dt`` at the constant rate ``w``
    (rad/s): the module docstring's closed forms."""
    a = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    W = np.zeros((3, 3))
    W[0, 1], W[0, 2], W[1, 0], W[1, 2], W[2, 0], W[2, 1] = -w[2], w[1], w[2], -w[0], -w[1], w[0]
    W2 = mm(W, W)
    f1, f2, f3, f4 = _f1234(a, dt)
    eye = np.eye(3)
    phi = np.eye(6)
    phi[:3, :3] = eye - f1 * W + f2 * W2
    phi[:3, 3:] = -(dt * eye - f2 * W + f3 * W2)
    g = _g_integral(a, dt)
    v2, u2 = arw * arw, rrw * rrw
    Q = np.zeros((6, 6))
    Q[:3, :3] = (v2 * dt + u2 * dt**3 / 3.0) * eye + u2 * g * W2
    Q12 = -u2 * (0.5 * dt * dt * eye - f3 * W + f4 * W2)
    Q[:3, 3:] = Q12
    Q[3:, :3] = Q12.T
    Q[3:, 3:] = u2 * dt * eye
    return phi, Q


@njit(cache=True)
def flush_augmented(s: np.ndarray, phi: np.ndarray, Q: np.ndarray, w: np.ndarray) -> None:
    """``P <- Phi P Phi^T + Q`` for ``[dtheta, db, dE]``. The attitude error obeys
    ``d(dtheta)/dt = -[w x] dtheta - db - dE w`` (Pittelkau 2001; Markley & Crassidis 2014,
    sec. 7.x), and ``db``, ``dE`` are constants apart from the bias's random walk, so ``Phi``
    differs from the identity only in its first three rows: ``[Phi_11, Phi_12, Phi_12 W_e]``
    with ``(W_e dE)_i = sum_j dE_ij w_j`` (``dE`` row-major; ``w`` the mean corrected rate
    over the interval). Only those rows and columns are multiplied out. The filter runs
    :func:`_flush_augmented_blocks`; this full-product statement is its reference (the
    test compares them)."""
    n = N_AUG
    P = s[S_PA : S_PA + n * n].reshape(n, n).copy()
    top = np.zeros((3, n))  # rows 0..2 of Phi
    top[:, :6] = phi[:3, :6]
    for i in range(3):
        for r in range(3):
            for j in range(3):
                top[i, 6 + 3 * r + j] = phi[i, 3 + r] * w[j]
    A = P.copy()  # Phi P
    A[:3, :] = mm(top, P)
    B = A.copy()  # (Phi P) Phi^T
    B[:, :3] = mmt(A, top)
    B[:6, :6] += Q
    _mirror(s, B)
