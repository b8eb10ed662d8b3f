"""The constant-body-rate timeline mode (``[[timeline]] mode = "rate"``): its reference.

From the entry's start at ``t0`` the reference body rate goes from the estimated rate then,
``w_0``, to the commanded one, ``w_cmd`` (rad/s, body axes ``b``), in a straight line at the
controller's ``max_accel`` (rad/s^2), and stays there:

    ``w_ref(t) = w_0 + (w_cmd - w_0) min(1, a (t - t0) / |w_cmd - w_0|)``.

The reference attitude starts at the estimate, ``q_ref(t0) = q_est(t0)``, and is propagated
with the kinematics ``dq_ib/dt = 0.5 q_ib ⊗ [0, w_b]`` (docs/conventions.md) at every control
tick by the exact step of a constant rate over the tick, taken at the tick's midpoint,

    ``q_ref(t + dt) = q_ref(t) ⊗ Exp(w_ref(t + dt / 2) dt)``

(Markley & Crassidis, *Fundamentals of Spacecraft Attitude Determination and Control*, 2014,
sec. 3.3.5): exact once the rate is constant, second order in ``dt`` during the ramp. The
quaternion feedback of :func:`~citlalli.scenarios.control.controller.hold_torque` holds it, with the
ramp's acceleration fed forward (``I dw_ref/dt``, :func:`rate_accel`, so that the body does not
fall behind the reference during the ramp and overshoot after it); at zero error the torque is
the gyroscopic term ``w x (I w + h)`` that keeps the body rate constant.

The mode's state (in the controller's ``cs`` vector, the slew's slots, unused by a rate entry)
is ``[w_0 (3), w_cmd (3), t0, a, t_last]`` (:func:`rate_params`); :func:`rate_step` advances
the reference (compiled, also inside the closed loop), and :func:`rate_reference_numpy` is its
plain statement with :mod:`citlalli.rotations`.
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.jit import njit
from citlalli.qkernels import qexp, qmul
from citlalli.rotations import quat_exp, quat_multiply, quat_normalize

#: Length of the mode's parameter block (:func:`rate_params`).
RATE_PARAMS_SIZE = 9


@njit(cache=True)
def rate_params(w_start_b: np.ndarray, w_cmd_b: np.ndarray, t0: float, accel: float) -> np.ndarray:
    """The rate entry's state ``[w_start_b, w_cmd_b (rad/s), t0 (s), accel (rad/s^2), t_last
    (s)]``."""
    p = np.empty(RATE_PARAMS_SIZE)
    p[0:3] = w_start_b
    p[3:6] = w_cmd_b
    p[6], p[7], p[8] = t0, accel, t0
    return p


@njit(cache=True)
def rate_of(p: np.ndarray, t: float) -> np.ndarray:
    """The reference body rate ``w_ref`` (rad/s) at ``t`` (module docstring)."""
    d = p[3:6] - p[0:3]
    dw = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    s = max(t - p[6], 0.0)
    f = 1.0 if dw <= 0.0 or p[7] * s >= dw else p[7] * s / dw
    return p[0:3] + f * d


@njit(cache=True)
def rate_accel(p: np.ndarray, t: float) -> np.ndarray:
    """The reference's angular acceleration ``dw_ref/dt`` (rad/s^2) at ``t``: ``a`` along
    ``w_cmd - w_0`` during the ramp, zero after (and before) it."""
    d = p[3:6] - p[0:3]
    dw = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    s = t - p[6]
    if dw <= 0.0 or s < 0.0 or p[7] * s >= dw:
        return np.zeros(3)
    return p[7] / dw * d


@njit(cache=True)
def rate_step(p: np.ndarray, q_ref: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """The reference attitude and rate at ``t`` from ``q_ref`` at ``p[8]`` (which becomes
    ``t``): one midpoint step of the kinematics."""
    dt = t - p[8]
    if dt <= 0.0:
        return q_ref.copy(), rate_of(p, t)
    q = qmul(q_ref, qexp(rate_of(p, p[8] + 0.5 * dt) * dt))
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    p[8] = t
    return q / n, rate_of(p, t)


def rate_reference_numpy(
    q_start_ib, w_start_b, w_cmd_b, t0: float, accel: float, ticks
) -> tuple[np.ndarray, np.ndarray]:
    """The reference attitude and rate after stepping through the times ``ticks`` (s) from
    ``t0``: :func:`rate_step`'s plain statement."""
    w0, w1 = np.asarray(w_start_b, float), np.asarray(w_cmd_b, float)
    dw = float(np.linalg.norm(w1 - w0))

    def w_ref(t):
        s = max(t - t0, 0.0)
        return w1 if dw <= 0.0 or accel * s >= dw else w0 + accel * s / dw * (w1 - w0)

    q, t_last = np.asarray(q_start_ib, float), t0
    for t in ticks:
        if t > t_last:
            q = quat_normalize(quat_multiply(q, quat_exp(w_ref(0.5 * (t + t_last)) * (t - t_last))))
            t_last = t
    return q, w_ref(t_last)
