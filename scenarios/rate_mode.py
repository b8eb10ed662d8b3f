"""The constant-body-rate timeline mode (``[[timeline]] mode = "rate"``): its reference.

From the entry's start at ``t0`` the controller tracks the reference attitude of a body turning
at the commanded rate ``w_cmd_b`` (rad/s, body axes ``b``), propagated from the estimate at the
start, ``q_ref(t0) = q_est(t0)``. For a constant body rate the kinematics
``dq_ib/dt = 0.5 q_ib ⊗ [0, w_b]`` (docs/conventions.md) integrate exactly to

    ``q_ref(t) = q_ref(t0) ⊗ Exp(w_cmd_b (t - t0))``,  ``w_ref(t) = w_cmd_b``

(Markley & Crassidis, *Fundamentals of Spacecraft Attitude Determination and Control*, 2014,
eq. 3.21 with a constant rate), and the quaternion feedback of
:func:`~citlalli.scenarios.controller.hold_torque` holds it: at zero error its torque is the
gyroscopic term ``w x (I w + h)`` that keeps the body rate constant.

The state this mode keeps in the controller's ``cs`` vector (the slew's slots, unused by a rate
entry) is ``[q_ref(t0) (4), w_cmd_b (3), t0 (1)]``; :func:`rate_params` builds it and
:func:`rate_reference` evaluates it (compiled, also inside the closed loop), with
:func:`rate_reference_numpy` its plain statement in :mod:`citlalli.rotations`.
"""

from __future__ import annotations

import numpy as np

from citlalli.jit import njit
from citlalli.qkernels import qexp, qmul
from citlalli.rotations import quat_exp, quat_multiply, quat_normalize

#: Length of the mode's parameter block (:func:`rate_params`).
RATE_PARAMS_SIZE = 8


@njit(cache=True)
def rate_params(q_start_ib: np.ndarray, w_cmd_b: np.ndarray, t0: float) -> np.ndarray:
    """The rate entry's parameter block ``[q_start_ib, w_cmd_b (rad/s), t0 (s)]``."""
    p = np.empty(RATE_PARAMS_SIZE)
    p[0:4] = q_start_ib
    p[4:7] = w_cmd_b
    p[7] = t0
    return p


@njit(cache=True)
def rate_reference(p: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference attitude ``q_ref_ib`` and body rate ``w_ref_b`` (rad/s) at ``t`` (s) of the
    rate entry with parameters ``p`` (:func:`rate_params`); before ``t0``, the start."""
    w = p[4:7].copy()
    s = max(t - p[7], 0.0)
    q = qmul(p[0:4].copy(), qexp(w * s))
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q / n, w


def rate_reference_numpy(
    q_start_ib: np.ndarray, w_cmd_b: np.ndarray, t0: float, t: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rate_reference` written with :mod:`citlalli.rotations` (its plain statement)."""
    w = np.asarray(w_cmd_b, float)
    q = quat_multiply(np.asarray(q_start_ib, float), quat_exp(w * max(t - t0, 0.0)))
    return quat_normalize(q), w.copy()
