"""The MEKF's compiled core: its state and config vectors' layout and the compiled functions
that propagate and update them (the closed loop calls them directly; :class:`~citlalli.
estimators.mekf.MEKF` wraps them for Python callers; the dense reference forms the tests
compare them with are in :mod:`~citlalli.estimators.mekf_reference`).

Multiplicative extended Kalman filter (MEKF) for attitude and gyro bias.

Lefferts, Markley & Shuster, "Kalman filtering for spacecraft attitude estimation", JGCD 5(5),
1982; Markley & Crassidis, *Fundamentals of Spacecraft Attitude Determination and Control*,
2014, sec. 6.2.

* Global state: ``q_ib`` and the gyro bias ``b`` (rad/s, body axes). Error state
  ``x = [dtheta, db]`` with ``q_true = q_est ⊗ Exp(dtheta)`` (body frame, as the whole project)
  and ``b_true = b_est + db``.
* Gyro model: ``w_meas = w + b + n_v`` (angle random walk, density ``sigma_v``),
  ``db/dt = n_u`` (rate random walk, ``sigma_u``).
* Propagation at each gyro sample: ``q <- q ⊗ Exp((w_meas - b) dt)`` (exact for a constant rate
  over the sample), and the error covariance with ``F = [[-[w x], -I], [0, 0]]``,
  ``G = [[-I, 0], [0, I]]``, ``Q_c = diag(sigma_v^2 I, sigma_u^2 I)`` discretized exactly
  (what van Loan's method computes, in closed form). With ``W = [w x]``, ``a = |w|`` and
  ``f_1 = sin(a s)/a``, ``f_2 = (1 - cos(a s))/a^2``, ``f_3 = (a s - sin(a s))/a^3``,
  ``f_4 = (a^2 s^2/2 - 1 + cos(a s))/a^4`` (each the integral of the one before):

      Phi_11 = I - f_1 W + f_2 W^2,   Phi_12 = -(s I - f_2 W + f_3 W^2),   Phi_22 = I
      Q_11 = (sigma_v^2 s + sigma_u^2 s^3/3) I + sigma_u^2 g W^2
      Q_12 = -sigma_u^2 (s^2/2 I - f_3 W + f_4 W^2),   Q_22 = sigma_u^2 s I

  with ``g = int_0^s (2 r f_3 - f_2^2 - a^2 f_3^2) dr`` (Gauss-Legendre; ``Phi_11`` is a
  rotation, so the angle-random-walk term is exactly ``sigma_v^2 s I``). ``tests/test_mekf.py``
  checks ``Phi`` and ``Q`` against ``filterpy.common.van_loan_discretization``.
* Attitude update (a star tracker's ``q_ib`` with covariance ``R`` about body axes): the
  innovation is ``z = Log(q_est^-1 ⊗ q_meas)`` with ``H = [I, 0]``; vector updates use
  ``b_k = A r_k`` with ``H_k = [[A r_k x], 0]``. Joseph-form update. Innovations whose
  normalized squared size (NIS) exceeds the chi-square gate are rejected. After an update the
  error is folded into the global state (multiplicative reset) and zeroed.
* Initialisation from the first verified lost-in-space attitude and its covariance.
* Re-anchoring: :data:`REANCHOR_AFTER` attitude measurements in a row that the gate rejects but
  that agree with each other (the difference of consecutive innovations within the same
  chi-square quantile of twice their covariance) restart the attitude from the last one, with
  its covariance and no correlation to the bias: the estimate, not the tracker, is what is wrong
  then (after a gyro spike the estimate was left ~1 deg off and every later fix was rejected).
* Re-initialization (``MekfConfig.reinitialize_after``, :data:`C_REINIT`): that many attitude
  measurements in a row rejected by the gate, whether or not they agree with each other,
  restart the filter from the last one as from a first fix: its attitude and covariance, the
  bias estimate kept but its covariance the prior's (``initial_bias_sigma``) and uncorrelated,
  the gyro calibration estimate kept with its own covariance, as flight filters' fault
  management re-initializes from the star tracker on persistent rejections. Re-anchoring
  misses it when the estimate's error turns with the body or a wrong bias makes it drift
  between fixes (consecutive innovations then differ by more than their noise).

Why not filterpy's ``KalmanFilter``: the closed loop runs this filter inside a compiled loop
(:mod:`citlalli.scenarios.engine.ticks`), where Python objects cannot be called, and one of its
``update`` calls costs more (~60 us) than a whole simulated tick. The filter is therefore a
state vector and a handful of compiled functions (layout below), which :class:`MEKF` wraps for
Python callers. ``filterpy`` stays the reference: the tests compare the update with its
Joseph-form ``KalmanFilter.update`` and the discretization with its van Loan.

State vector layout (``MEKF.state``, float64): ``[0:4]`` ``q_ib``, ``[4:7]`` bias (rad/s),
``[7:43]`` ``P`` (6 x 6, row-major), ``[43]`` ``t`` (s), ``[44]`` covariance interval accumulated
(s), ``[45:48]`` its ``sum (w - b) dt`` (rad), ``[48]`` initialized (0/1), ``[49]`` rejected
updates, ``[50]`` attitude updates rejected in a row that agree, ``[51:54]`` the last one's
innovation, ``[54]`` attitude updates rejected in a row (any), ``[55]`` re-initializations.
Config vector (``MEKF.cvec``): ``[arw, rrw, initial bias sigma, covariance_dt_s, NIS gate for
3 dof, calibration mode, scale sigma, misalignment sigma, reinitialize_after]``.
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.jit import njit
from citlalli.qkernels import mm, mmt, mv, qexp, qlog, qmul, qnormalize, spd_inv

#: The state vector's layout (module docstring): offsets of ``q_ib``, the bias, ``P``, ``t``, the
#: accumulated covariance interval and rotation, the initialized flag, the rejected updates.
S_Q, S_BIAS, S_P, S_T, S_ACC_DT, S_ACC_W, S_INIT, S_NREJ = 0, 4, 7, 43, 44, 45, 48, 49
#: The re-anchoring rule's memory (:func:`update_attitude_state`): attitude updates rejected in
#: a row that agree with each other, and the last one's innovation (rad, body axes).
S_REJ_RUN, S_REJ_Z = 50, 51
#: The re-initialization rule's memory: attitude updates rejected in a row (whatever they say),
#: and how many times the filter re-initialized.
S_REJ_ALL, S_NREINIT = 54, 55
STATE_SIZE = 56
#: Consistent attitude measurements in a row the gate rejects before the filter re-anchors on
#: the last one (:func:`update_attitude_state`).
REANCHOR_AFTER = 3
#: The agreement of two rejected measurements: the squared Mahalanobis distance of their
#: innovations' difference (0.9999 chi-square quantile, 3 degrees of freedom, as the gate).
REANCHOR_GATE = 21.108
#: With gyro calibration states (:data:`CALIBRATIONS`), appended after the plain layout: the
#: gyro error matrix estimate ``E`` (3 x 3, row-major: scale factors on the diagonal,
#: misalignments off it), ``(I + E)^-1``, and the 15 x 15 covariance of ``[dtheta, db, dE]``
#: (its top-left 6 x 6 is mirrored at ``S_P``, so every reader of the plain layout still works).
S_E, S_MINV, S_PA = 56, 65, 74
N_AUG = 15
STATE_SIZE_AUG = S_PA + N_AUG * N_AUG
#: The config vector's layout: ARW, RRW, initial bias sigma, covariance interval, NIS gate,
#: calibration mode (0 off, 1 consider, 2 estimate), prior sigma of the scale factors and of
#: the misalignments (rad/rad), attitude updates rejected in a row before the filter
#: re-initializes (0: never).
C_ARW, C_RRW, C_BIAS0, C_COV_DT, C_GATE, C_CAL, C_SIG_SCALE, C_SIG_MIS, C_REINIT = range(9)
CONFIG_SIZE = 9
#: What the filter does with the gyro's scale factors and misalignments relative to the
#: attitude reference: ignore them (the plain MEKF), carry them as Schmidt consider states
#: (their uncertainty enters the covariance, they are never estimated), or estimate them.
CALIBRATIONS = ("off", "consider", "estimate")


@njit(cache=True)
def covariance_now(s: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The 6 x 6 error covariance of state ``s`` now, flushed on a copy (``s`` unchanged)."""
    t = s.copy()
    flush_covariance(t, c)
    return t[S_P:S_T].reshape(6, 6).copy()


@njit(cache=True)
def attitude_covariance_now(s: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The 3 x 3 attitude block of :func:`covariance_now` (the same numbers; without the
    calibration states only the plain layout is copied and flushed)."""
    if c[C_CAL] != 0.0:
        return covariance_now(s, c)[:3, :3].copy()
    t = s[: S_NREJ + 1].copy()
    flush_covariance(t, c)
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = t[S_P + 6 * i + j]
    return out


@njit(cache=True)
def covariance_full(s: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The whole error covariance of ``s`` now (15 x 15 with calibration states), on a copy."""
    t = s.copy()
    flush_covariance(t, c)
    if c[C_CAL] == 0.0:
        return t[S_P:S_T].reshape(6, 6).copy()
    return t[S_PA : S_PA + N_AUG * N_AUG].reshape(N_AUG, N_AUG).copy()


@njit(cache=True)
def corrected_rate(s: np.ndarray, c: np.ndarray, w_meas: np.ndarray) -> np.ndarray:
    """``(I + E)^-1 (w_meas - b)`` (rad/s): the rate the filter believes in."""
    w = w_meas - s[S_BIAS:S_P]
    if c[C_CAL] == 0.0:
        return w
    return mv(s[S_MINV : S_MINV + 9].reshape(3, 3), w)


@njit(cache=True)
def _mirror(s: np.ndarray, P: np.ndarray) -> None:
    """Store the 15 x 15 covariance, and its attitude and bias block where the plain layout
    keeps it."""
    P = 0.5 * (P + P.T)
    s[S_PA : S_PA + N_AUG * N_AUG] = P.ravel()
    s[S_P:S_T] = P[:6, :6].copy().ravel()


@njit(cache=True)
def _set_gyro_error(s: np.ndarray, E: np.ndarray) -> None:
    s[S_E : S_E + 9] = E.ravel()
    M = np.eye(3) + E
    s[S_MINV : S_MINV + 9] = np.linalg.inv(M).ravel()


@njit(cache=True)
def _initialize(s: np.ndarray, c: np.ndarray, q_ib: np.ndarray, P_att: np.ndarray) -> None:
    s[S_Q:S_BIAS] = q_ib
    s[S_BIAS:S_P] = 0.0
    P = np.zeros((6, 6))
    P[:3, :3] = P_att
    for k in range(3, 6):
        P[k, k] = c[2] * c[2]
    s[S_P:S_T] = P.ravel()
    s[S_ACC_DT] = 0.0
    s[S_ACC_W : S_ACC_W + 3] = 0.0
    s[S_INIT] = 1.0
    if c[C_CAL] != 0.0:
        _set_gyro_error(s, np.zeros((3, 3)))
        Pa = np.zeros((N_AUG, N_AUG))
        Pa[:6, :6] = P
        for i in range(3):
            for j in range(3):
                sig = c[C_SIG_SCALE] if i == j else c[C_SIG_MIS]
                Pa[6 + 3 * i + j, 6 + 3 * i + j] = sig * sig
        _mirror(s, Pa)


@njit(cache=True)
def _series(x: float, c0: float, c1: float, c2: float, c3: float, c4: float) -> float:
    x2 = x * x
    return c0 + x2 * (c1 + x2 * (c2 + x2 * (c3 + x2 * c4)))


@njit(cache=True)
def _f1234(a: float, s: float) -> tuple[float, float, float, float]:
    """``f_1 .. f_4`` of the module docstring at ``s`` for the rate magnitude ``a``."""
    x = a * s
    if x < 0.3:  # series (truncation < 1e-14 relative): the closed forms cancel
        f1 = s * _series(x, 1.0, -1 / 6, 1 / 120, -1 / 5040, 1 / 362880)
        f2 = s * s * _series(x, 1 / 2, -1 / 24, 1 / 720, -1 / 40320, 1 / 3628800)
        f3 = s**3 * _series(x, 1 / 6, -1 / 120, 1 / 5040, -1 / 362880, 1 / 39916800)
        f4 = s**4 * _series(x, 1 / 24, -1 / 720, 1 / 40320, -1 / 3628800, 1 / 479001600)
        return f1, f2, f3, f4
    sn, cs = math.sin(x), math.cos(x)
    return sn / a, (1 - cs) / a**2, (x - sn) / a**3, (0.5 * x * x - 1 + cs) / a**4


# 5-point Gauss-Legendre nodes and weights on [0, 1].
_GL_X = np.array([0.046910077030668, 0.230765344947158, 0.5, 0.769234655052842, 0.953089922969332])
_GL_W = np.array(
    [0.118463442528095, 0.239314335249683, 0.284444444444444, 0.239314335249683, 0.118463442528095]
)


@njit(cache=True)
def _g_integral(a: float, dt: float) -> float:
    """``g`` of the module docstring: ``int_0^dt (2 r f_3 - f_2^2 - a^2 f_3^2) dr``
    (5-point Gauss-Legendre)."""
    g = 0.0
    for k in range(5):
        r = _GL_X[k] * dt
        _, e2, e3, _ = _f1234(a, r)
        g += _GL_W[k] * (2.0 * r * e3 - e2 * e2 - a * a * e3 * e3)
    return g * dt


@njit(cache=True)
def flush_covariance(s: np.ndarray, c: np.ndarray) -> None:
    """Apply the error dynamics over the accumulated interval (mean rate over it)."""
    dt = s[S_ACC_DT]
    if dt <= 0.0:
        return
    w = s[S_ACC_W : S_ACC_W + 3] / dt
    if c[C_CAL] == 0.0:
        _flush_plain(s, w, dt, c[0], c[1])
    else:
        _flush_augmented_blocks(s, w, dt, c[0], c[1])
    s[S_ACC_DT] = 0.0
    s[S_ACC_W : S_ACC_W + 3] = 0.0


@njit(cache=True)
def _flush_plain(s: np.ndarray, w: np.ndarray, dt: float, arw: float, rrw: float) -> None:
    """``P <- Phi P Phi^T + Q`` for ``[dtheta, db]`` by blocks: with ``Phi = [[A, B], [0, I]]``
    (:func:`discretize`'s ``Phi_11``, ``Phi_12``), ``X = A P11 + B P21`` and
    ``Y = A P12 + B P22``, the result is ``[[X A^T + Y B^T, Y], [Y^T, P22]] + Q``, then
    symmetrized: :func:`discretize` and the full 6 x 6 products in a third of the work (the
    test compares them)."""
    blocks, q22 = _phi_q_blocks(w, dt, arw, rrw)
    A, B, Q11, Q12 = blocks[0], blocks[1], blocks[2], blocks[3]
    P = s[S_P:S_T]  # row-major 6 x 6: P[6 i + j]
    X = np.empty((3, 3))
    Y = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            x = 0.0
            y = 0.0
            for k in range(3):
                x += A[i, k] * P[6 * k + j] + B[i, k] * P[6 * (3 + k) + j]
                y += A[i, k] * P[6 * k + 3 + j] + B[i, k] * P[6 * (3 + k) + 3 + j]
            X[i, j] = x
            Y[i, j] = y
    out = np.empty(36)
    for i in range(3):
        for j in range(3):
            v = Q11[i, j]
            for k in range(3):
                v += X[i, k] * A[j, k] + Y[i, k] * B[j, k]
            out[6 * i + j] = v
            out[6 * i + 3 + j] = Y[i, j] + Q12[i, j]
            out[6 * (3 + j) + i] = Y[i, j] + Q12[i, j]
            out[6 * (3 + i) + 3 + j] = P[6 * (3 + i) + 3 + j] + (q22 if i == j else 0.0)
    for i in range(6):
        for j in range(6):
            P[6 * i + j] = 0.5 * (out[6 * i + j] + out[6 * j + i])


@njit(cache=True)
def _phi_q_blocks(w: np.ndarray, dt: float, arw: float, rrw: float):
    """:func:`discretize`'s nonzero blocks without the 6 x 6 arrays: ``Phi_11``, ``Phi_12``,
    ``Q_11``, ``Q_12`` (3 x 3 each) and ``Q_22``'s diagonal (the same closed forms)."""
    a = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    f1, f2, f3, f4 = _f1234(a, dt)
    g = _g_integral(a, dt)
    W = np.empty((3, 3))
    W[0, 0], W[0, 1], W[0, 2] = 0.0, -w[2], w[1]
    W[1, 0], W[1, 1], W[1, 2] = w[2], 0.0, -w[0]
    W[2, 0], W[2, 1], W[2, 2] = -w[1], w[0], 0.0
    blocks = np.empty((4, 3, 3))  # Phi_11, Phi_12, Q_11, Q_12
    v2, u2 = arw * arw, rrw * rrw
    q11d = v2 * dt + u2 * dt**3 / 3.0
    for i in range(3):
        for j in range(3):
            w2 = W[i, 0] * W[0, j] + W[i, 1] * W[1, j] + W[i, 2] * W[2, j]
            e = 1.0 if i == j else 0.0
            blocks[0, i, j] = e - f1 * W[i, j] + f2 * w2
            blocks[1, i, j] = -(dt * e - f2 * W[i, j] + f3 * w2)
            blocks[2, i, j] = q11d * e + u2 * g * w2
            blocks[3, i, j] = -u2 * (0.5 * dt * dt * e - f3 * W[i, j] + f4 * w2)
    return blocks, u2 * dt


@njit(cache=True)
def _flush_augmented_blocks(s: np.ndarray, w: np.ndarray, dt: float, arw: float, rrw: float):
    """:func:`_flush_augmented` in place, by blocks (the test compares them): ``Phi`` is the
    identity but for its first three rows ``T = [Phi_11, Phi_12, Phi_12 W_e]``, so with
    ``X = T P`` (3 x n) the result is ``X T^T + Q_11`` in the attitude block, ``X`` beside
    it (plus ``Q_12``) and ``P`` elsewhere (plus ``Q_22``), then symmetrized; the plain
    layout's 6 x 6 block mirrored, as :func:`_mirror` does."""
    n = N_AUG
    blocks, q22 = _phi_q_blocks(w, dt, arw, rrw)
    T = np.zeros((3, n))
    for i in range(3):
        for j in range(3):
            T[i, j] = blocks[0, i, j]
            T[i, 3 + j] = blocks[1, i, j]
        for r in range(3):
            for j in range(3):
                T[i, 6 + 3 * r + j] = blocks[1, i, r] * w[j]
    P = s[S_PA : S_PA + n * n]  # row-major n x n: P[n a + b]
    X = np.zeros((3, n))
    for i in range(3):
        for k in range(n):
            t = T[i, k]
            for j in range(n):
                X[i, j] += t * P[n * k + j]
    Y = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            v = 0.0
            for k in range(n):
                v += X[i, k] * T[j, k]
            Y[i, j] = v + blocks[2, i, j]
    for i in range(3):
        for j in range(3):
            P[n * i + j] = 0.5 * (Y[i, j] + Y[j, i])
        for j in range(3, n):
            x = X[i, j] + (blocks[3, i, j - 3] if j < 6 else 0.0)
            P[n * i + j] = x
            P[n * j + i] = x
    for i in range(3, 6):
        P[n * i + i] += q22
    for i in range(6):
        for j in range(6):
            s[S_P + 6 * i + j] = P[n * i + j]


@njit(cache=True)
def propagate_state(s: np.ndarray, c: np.ndarray, w_meas: np.ndarray, dt: float) -> None:
    """One gyro sample: the exact quaternion step, the covariance when its interval is full."""
    propagate_rate(s, c, w_meas[0], w_meas[1], w_meas[2], dt)


@njit(cache=True)
def propagate_rate(s: np.ndarray, c: np.ndarray, wx: float, wy: float, wz: float, dt: float):
    """:func:`propagate_state` with the measured rate ``(wx, wy, wz)`` (rad/s, ``b``) as
    numbers: the compiled loop's form (no array view per sample)."""
    if s[S_INIT] == 0.0 or dt <= 0.0:
        s[S_T] += max(dt, 0.0)
        return
    # Allocation-free (this runs at the gyro rate): the same arithmetic, in the same order, as
    # ``qnormalize(qmul(q, qexp(corrected_rate(s, c, w_meas) * dt)))``, so the same numbers.
    x0 = wx - s[S_BIAS]
    x1 = wy - s[S_BIAS + 1]
    x2 = wz - s[S_BIAS + 2]
    if c[C_CAL] != 0.0:
        m = S_MINV
        y0 = 0.0
        y0 += s[m] * x0
        y0 += s[m + 1] * x1
        y0 += s[m + 2] * x2
        y1 = 0.0
        y1 += s[m + 3] * x0
        y1 += s[m + 4] * x1
        y1 += s[m + 5] * x2
        y2 = 0.0
        y2 += s[m + 6] * x0
        y2 += s[m + 7] * x1
        y2 += s[m + 8] * x2
        x0, x1, x2 = y0, y1, y2
    v0, v1, v2 = x0 * dt, x1 * dt, x2 * dt
    ang = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    f = 0.5 - ang * ang / 48.0 if ang < 1e-8 else math.sin(0.5 * ang) / ang
    e0, e1, e2, e3 = math.cos(0.5 * ang), f * v0, f * v1, f * v2
    p0, p1, p2, p3 = s[S_Q], s[S_Q + 1], s[S_Q + 2], s[S_Q + 3]
    r0 = p0 * e0 - p1 * e1 - p2 * e2 - p3 * e3
    r1 = p0 * e1 + p1 * e0 + p2 * e3 - p3 * e2
    r2 = p0 * e2 - p1 * e3 + p2 * e0 + p3 * e1
    r3 = p0 * e3 + p1 * e2 - p2 * e1 + p3 * e0
    n = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
    s[S_Q], s[S_Q + 1], s[S_Q + 2], s[S_Q + 3] = r0 / n, r1 / n, r2 / n, r3 / n
    s[S_ACC_DT] += dt
    s[S_ACC_W] += v0
    s[S_ACC_W + 1] += v1
    s[S_ACC_W + 2] += v2
    if s[S_ACC_DT] >= c[3]:
        flush_covariance(s, c)
    s[S_T] += dt


@njit(cache=True)
def _propagate_series(s: np.ndarray, c: np.ndarray, w: np.ndarray, dt: float) -> None:
    for k in range(w.shape[0]):
        propagate_state(s, c, w[k], dt)


@njit(cache=True)
def _update(
    s: np.ndarray, c: np.ndarray, z: np.ndarray, H: np.ndarray, R: np.ndarray, gate: float
) -> tuple[bool, float]:
    """Gated Joseph-form update with innovation ``z``, then the multiplicative reset."""
    flush_covariance(s, c)  # flush what has accumulated
    if c[C_CAL] != 0.0:
        return _update_augmented(s, c, z, H, R, gate)
    P = s[S_P:S_T].reshape(6, 6).copy()
    PHt = mmt(P, H)
    S = mm(H, PHt) + R
    Sinv = spd_inv(S)
    nis = float((z * mv(Sinv, z)).sum())
    if not nis <= gate:  # NaN (an S that is not positive definite) is refused too
        s[S_NREJ] += 1.0
        return False, nis
    K = mm(PHt, Sinv)
    dx = mv(K, z)
    IKH = np.eye(6) - mm(K, H)
    P = mmt(mm(IKH, P), IKH) + mmt(mm(K, R), K)
    s[S_P:S_T] = (0.5 * (P + P.T)).ravel()
    s[S_Q:S_BIAS] = qnormalize(qmul(s[S_Q:S_BIAS], qexp(dx[:3])))
    s[S_BIAS:S_P] += dx[3:]
    return True, nis


@njit(cache=True)
def _update_augmented(
    s: np.ndarray, c: np.ndarray, z: np.ndarray, H: np.ndarray, R: np.ndarray, gate: float
) -> tuple[bool, float]:
    """:func:`_update` with calibration states (``H`` has 15 columns). As Schmidt consider
    states (mode 1) their gain rows are zero: they are never estimated, and the Joseph form,
    right for any gain, keeps the covariance honest about them (Schmidt 1966; Markley &
    Crassidis 2014, sec. 7.x)."""
    n = N_AUG
    P = s[S_PA : S_PA + n * n].reshape(n, n).copy()
    PHt = mmt(P, H)
    S = mm(H, PHt) + R
    Sinv = spd_inv(S)
    nis = float((z * mv(Sinv, z)).sum())
    if not nis <= gate:
        s[S_NREJ] += 1.0
        return False, nis
    K = mm(PHt, Sinv)
    if c[C_CAL] == 1.0:
        K[6:, :] = 0.0
    dx = mv(K, z)
    # The Joseph form (I - K H) P (I - K H)^T + K R K^T multiplied out: with HP = H P and
    # S = H P H^T + R it is P - K HP - (K HP)^T + K S K^T, the same for any gain (so for the
    # consider states' zero rows too), at a sixth of the cost for 15 states.
    HP = mm(H, P)
    KHP = mm(K, HP)
    P = P - KHP - KHP.T + mmt(mm(K, S), K)
    _mirror(s, P)
    s[S_Q:S_BIAS] = qnormalize(qmul(s[S_Q:S_BIAS], qexp(dx[:3])))
    s[S_BIAS:S_P] += dx[3:6]
    if c[C_CAL] == 2.0:
        _set_gyro_error(s, s[S_E : S_E + 9].reshape(3, 3) + dx[6:].reshape(3, 3))
    return True, nis


@njit(cache=True)
def update_attitude_state(
    s: np.ndarray, c: np.ndarray, q_meas: np.ndarray, R: np.ndarray
) -> tuple[bool, float]:
    """The star tracker's attitude (body axes covariance ``R``); initializes if need be."""
    if s[S_INIT] == 0.0:
        _initialize(s, c, qnormalize(q_meas), R)
        return True, 0.0
    q = s[S_Q:S_BIAS].copy()
    q[1:] = -q[1:]
    z = qlog(qmul(q, q_meas))
    if c[C_CAL] == 0.0:
        ok, nis = _update_attitude_plain(s, c, z, R, c[4])
    else:
        ok, nis = _update_attitude_blocks(s, c, z, R, c[4], S_PA, N_AUG)
    if ok:
        s[S_REJ_RUN] = 0.0
        s[S_REJ_ALL] = 0.0
        return ok, nis
    s[S_REJ_ALL] += 1.0
    # Re-anchoring (docs/reliability.md): measurements the gate rejects but that agree with each
    # other (their innovations' difference within REANCHOR_GATE of twice R) mean the estimate is
    # what is wrong (a gyro fault); after REANCHOR_AFTER in a row the filter restarts its
    # attitude from the last one, as flight software reinitializes on persistent rejections.
    run = s[S_REJ_RUN]
    if run > 0.0:
        d = np.empty(3)
        for i in range(3):
            d[i] = z[i] - s[S_REJ_Z + i]
        S2 = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                S2[i, j] = 2.0 * R[i, j]
        Sinv = spd_inv(S2)
        m = 0.0
        for i in range(3):
            for j in range(3):
                m += d[i] * Sinv[i, j] * d[j]
        run = run + 1.0 if m <= REANCHOR_GATE else 1.0
    else:
        run = 1.0
    s[S_REJ_Z : S_REJ_Z + 3] = z
    if run >= REANCHOR_AFTER:
        _reanchor(s, c, qnormalize(q_meas), R)
        run = 0.0
        s[S_REJ_ALL] = 0.0
    elif c[C_REINIT] > 0.0 and s[S_REJ_ALL] >= c[C_REINIT]:
        _reinitialize(s, c, qnormalize(q_meas), R)
        run = 0.0
    s[S_REJ_RUN] = run
    return ok, nis


@njit(cache=True)
def _reinitialize(s: np.ndarray, c: np.ndarray, q_ib: np.ndarray, R: np.ndarray) -> None:
    """The filter restarted from a measurement as from a first fix (module docstring): the
    attitude ``q_ib`` with covariance ``R``, the bias estimate kept with the prior's covariance
    ``initial_bias_sigma^2 I``, no correlations; calibration states keep their own block."""
    _reanchor(s, c, q_ib, R)
    n, off = (N_AUG, S_PA) if c[C_CAL] != 0.0 else (6, S_P)
    b2 = c[C_BIAS0] * c[C_BIAS0]
    for i in range(n):
        for j in range(n):
            if 3 <= i < 6 or 3 <= j < 6:
                s[off + n * i + j] = b2 if i == j else 0.0
    if n > 6:  # the plain layout's block, as _mirror keeps it
        for i in range(6):
            for j in range(6):
                s[S_P + 6 * i + j] = s[off + n * i + j]
    s[S_REJ_ALL] = 0.0
    s[S_NREINIT] += 1.0


@njit(cache=True)
def _reanchor(s: np.ndarray, c: np.ndarray, q_ib: np.ndarray, R: np.ndarray) -> None:
    """The attitude restarted from a measurement: ``q_ib`` and its covariance ``R``, no
    correlation with the other states (the bias, and the gyro calibration, are kept with their
    own covariances)."""
    flush_covariance(s, c)
    s[S_Q:S_BIAS] = q_ib
    n, off = (N_AUG, S_PA) if c[C_CAL] != 0.0 else (6, S_P)
    for i in range(n):
        for j in range(n):
            if i < 3 or j < 3:
                s[off + n * i + j] = R[i, j] if i < 3 and j < 3 else 0.0
    if n > 6:  # the plain layout's block, as _mirror keeps it
        for i in range(6):
            for j in range(6):
                s[S_P + 6 * i + j] = s[off + n * i + j]


@njit(cache=True)
def _update_attitude_plain(
    s: np.ndarray, c: np.ndarray, z: np.ndarray, R: np.ndarray, gate: float
) -> tuple[bool, float]:
    """:func:`_update` for ``H = [I, 0]`` without calibration states, by blocks
    (:func:`_update_attitude_blocks` on the plain layout). The test compares it with
    :func:`_update`."""
    return _update_attitude_blocks(s, c, z, R, gate, S_P, 6)


@njit(cache=True)
def _update_attitude_blocks(
    s: np.ndarray, c: np.ndarray, z: np.ndarray, R: np.ndarray, gate: float, off: int, n: int
) -> tuple[bool, float]:
    """The attitude update (``H = [I, 0]``) on the ``n x n`` covariance at ``s[off:]`` (the
    plain layout, ``n = 6``, or the calibration one, ``n = 15``), by blocks and in place:
    ``S = P11 + R``, ``K = P[:, :3] S^-1`` (zero rows for consider states), and the Joseph
    form multiplied out, ``P - K HP - (K HP)^T + K S K^T`` with ``HP = P[:3, :]`` (right for
    any gain, as in :func:`_update_augmented`). The tests compare it with :func:`_update`."""
    flush_covariance(s, c)
    P = s[off : off + n * n].reshape(n, n)
    S = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            S[i, j] = P[i, j] + R[i, j]
    Sinv = spd_inv(S)
    nis = 0.0
    for i in range(3):
        for j in range(3):
            nis += z[i] * Sinv[i, j] * z[j]
    if not nis <= gate:  # NaN (an S that is not positive definite) is refused too
        s[S_NREJ] += 1.0
        return False, nis
    gain_rows = 6 if c[C_CAL] == 1.0 and n > 6 else n  # consider states: zero gain rows
    K = np.zeros((n, 3))
    for i in range(gain_rows):
        for j in range(3):
            K[i, j] = P[i, 0] * Sinv[0, j] + P[i, 1] * Sinv[1, j] + P[i, 2] * Sinv[2, j]
    dx = np.empty(n)
    for i in range(n):
        dx[i] = K[i, 0] * z[0] + K[i, 1] * z[1] + K[i, 2] * z[2]
    KS = np.empty((n, 3))
    for i in range(n):
        for j in range(3):
            KS[i, j] = K[i, 0] * S[0, j] + K[i, 1] * S[1, j] + K[i, 2] * S[2, j]
    out = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            khp = K[i, 0] * P[0, j] + K[i, 1] * P[1, j] + K[i, 2] * P[2, j]
            khp_t = K[j, 0] * P[0, i] + K[j, 1] * P[1, i] + K[j, 2] * P[2, i]
            ksk = KS[i, 0] * K[j, 0] + KS[i, 1] * K[j, 1] + KS[i, 2] * K[j, 2]
            out[i, j] = P[i, j] - khp - khp_t + ksk
    for i in range(n):
        for j in range(n):
            s[off + n * i + j] = 0.5 * (out[i, j] + out[j, i])
    if n > 6:  # the plain layout's block, as _mirror keeps it
        for i in range(6):
            for j in range(6):
                s[S_P + 6 * i + j] = s[off + n * i + j]
    s[S_Q:S_BIAS] = qnormalize(qmul(s[S_Q:S_BIAS], qexp(dx[:3])))
    for i in range(3):
        s[S_BIAS + i] += dx[3 + i]
    if n > 6 and c[C_CAL] == 2.0:
        E = s[S_E : S_E + 9].copy()
        for i in range(9):
            E[i] += dx[6 + i]
        _set_gyro_error(s, E.reshape(3, 3))
    return True, nis
