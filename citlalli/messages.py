"""The messages between the closed loop's stages: gyro, estimator, controller, wheels.

Each is the one definition of what crosses a stage boundary, with its frame, units and time of
validity (``docs/conventions.md``; the star tracker's own messages, the frame and its output,
are in :mod:`citlalli.startracker.messages`). Plugins (``docs/plugins.md``) take and return
them; the recording logs them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GyroSample:
    """One gyro sample.

    ``t``: end of its interval (s); ``dt_s``: the interval (s); ``w_b``: the measured rate
    (rad/s) in body axes (the gyro axes turned by the nominal IMU mount), bias, noise, scale
    factor and misalignment included: the average rate over the interval as the gyro reports
    it.
    """

    t: float
    dt_s: float
    w_b: np.ndarray


@dataclass(frozen=True)
class AttitudeEstimate:
    """What an estimator knows at ``t`` (s).

    ``q_ib``: the attitude (body to inertial, scalar first); ``bias_b``: the gyro bias (rad/s,
    body axes); ``P_att_b``: the covariance (rad^2) of the attitude error ``dtheta`` about body
    axes, ``q_true = q_est ⊗ Exp(dtheta)``. Before ``initialized`` only ``t`` and ``bias_b``
    mean anything.
    """

    t: float
    initialized: bool
    q_ib: np.ndarray
    bias_b: np.ndarray
    P_att_b: np.ndarray

    def rate_b(self, w_meas_b: np.ndarray) -> np.ndarray:
        """The bias-corrected body rate (rad/s) for a measured one."""
        return np.asarray(w_meas_b, float) - self.bias_b if self.initialized else w_meas_b


@dataclass(frozen=True)
class TorqueCommand:
    """The controller's answer at ``t`` (s): the torque wanted on the bus (N m, body axes),
    which the loop allocates to the wheels.

    ``q_ref_ib``: the attitude it is holding when it holds a target of the timeline (the loop
    measures the true pointing error against it), else None.
    """

    t: float
    tau_b: np.ndarray
    q_ref_ib: np.ndarray | None = None


@dataclass(frozen=True)
class WheelCommand:
    """Motor torques (N m, on each rotor about its spin axis, in the model's wheel order) at
    ``t`` (s), for a controller that allocates itself; the drives add friction feed-forward and
    apply their limits."""

    t: float
    torque_n_m: np.ndarray


@dataclass(frozen=True)
class TruthState:
    """The true state at ``t`` (s), what a sensor model measures: ``q_ib``, ``w_b`` (rad/s),
    the position ``r_i`` and velocity ``v_i`` (m, m/s, ``i``), the Sun's direction from the
    spacecraft ``sun_i`` (m) and the geomagnetic field ``b_i`` (T, ``i``) of the world's model."""

    t: float
    q_ib: np.ndarray
    w_b: np.ndarray
    r_i: np.ndarray
    v_i: np.ndarray
    sun_i: np.ndarray
    b_i: np.ndarray


@dataclass(frozen=True)
class VectorMeasurement:
    """A direction measured in body axes and its reference in inertial axes, valid at ``t``
    (s): ``b_b`` and ``r_i`` (unit vectors), ``sigma_rad`` the 1-sigma angular error of
    ``b_b`` about ``r_i`` mapped into the body (reference error included), ``sensor`` a name."""

    t: float
    sensor: str
    b_b: np.ndarray
    r_i: np.ndarray
    sigma_rad: float
