"""Attitude control on the estimate: quaternion feedback, eigenaxis slews, detumble, and
reaction-wheel torque allocation.

* Quaternion feedback with rate damping (Wie, Weiss & Arapostathis, "Quaternion feedback
  regulator for spacecraft eigenaxis rotations", JGCD 12(3), 1989):
  ``tau = -2 K_p sign(dq_w) dq_v - K_d (w - w_ref) + w x (I w + h_w)``, with the attitude error
  ``dq = q_ref^-1 ⊗ q_est`` and gains from a natural frequency and damping ratio,
  ``K_p = I wn^2`` (on ``2 dq_v ~ dtheta``), ``K_d = 2 zeta wn I`` (small-angle, per axis).
* Eigenaxis slews: the reference turns about the eigenaxis of ``q_start^-1 ⊗ q_target`` with a
  trapezoidal angle profile limited by ``max_rate`` and ``max_accel`` (so the commanded torque
  stays within the wheels'). The feedback above tracks it.
* Detumble: ``tau = -K_d w`` on the gyro alone (no attitude needed).
* Allocation: body torque ``tau`` -> wheel motor torques ``u = -A^+ tau`` for the wheel axes
  ``A`` (3 x n; the reaction on the bus is ``-A u``), plus for four wheels a null-space term
  ``-k n n^T h`` that spreads the wheel momentum (``n`` spans the null space of ``A``)
  (Markley & Crassidis 2014, sec. 7.6). Commands beyond the wheels' torque limit are scaled
  down together (direction kept) and the saturation is reported.

The controller acts on the estimate (``q_est``, ``w_est``), never on truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citlalli.errors import check_range
from citlalli.rotations import quat_conj, quat_exp, quat_log, quat_multiply


@dataclass(frozen=True)
class ControllerConfig:
    natural_frequency_rad_s: float = 0.15
    damping_ratio: float = 0.9
    max_rate_deg_s: float = 1.0
    max_accel_deg_s2: float = 0.1
    detumble_gain: float = 0.02  # N m s per (rad/s), scaled by inertia in use
    null_space_gain: float = 0.02
    rate_hz: float = 10.0

    def __post_init__(self) -> None:
        check_range(
            "controller.natural_frequency_rad_s",
            self.natural_frequency_rad_s,
            0.0,
            10.0,
            lo_open=True,
        )
        check_range("controller.damping_ratio", self.damping_ratio, 0.0, 5.0, lo_open=True)
        check_range("controller.max_rate_deg_s", self.max_rate_deg_s, 0.0, 30.0, lo_open=True)
        check_range("controller.max_accel_deg_s2", self.max_accel_deg_s2, 0.0, 10.0, lo_open=True)
        check_range("controller.rate_hz", self.rate_hz, 0.0, 1000.0, lo_open=True)


@dataclass
class Slew:
    """An eigenaxis slew from ``q_start`` to ``q_target`` beginning at ``t0``."""

    q_start: np.ndarray
    q_target: np.ndarray
    t0: float
    max_rate: float
    max_accel: float

    def __post_init__(self) -> None:
        rv = quat_log(quat_multiply(quat_conj(self.q_start), self.q_target))
        self.angle = float(np.linalg.norm(rv))
        self.axis = rv / self.angle if self.angle > 1e-12 else np.array([1.0, 0.0, 0.0])
        a, v = self.max_accel, self.max_rate
        t_acc = v / a
        if a * t_acc**2 >= self.angle:  # triangular profile
            t_acc = math.sqrt(self.angle / a)
            v = a * t_acc
            self.t_coast = 0.0
        else:
            self.t_coast = (self.angle - a * t_acc**2) / v
        self.t_acc, self.v_peak = t_acc, v
        self.duration = 2 * t_acc + self.t_coast

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference attitude and body rate (rad/s) at time ``t``."""
        s = t - self.t0
        a, ta, tc, v = self.max_accel, self.t_acc, self.t_coast, self.v_peak
        if s <= 0:
            ang, rate = 0.0, 0.0
        elif s < ta:
            ang, rate = 0.5 * a * s * s, a * s
        elif s < ta + tc:
            ang, rate = 0.5 * a * ta * ta + v * (s - ta), v
        elif s < 2 * ta + tc:
            d = 2 * ta + tc - s
            ang, rate = self.angle - 0.5 * a * d * d, a * d
        else:
            ang, rate = self.angle, 0.0
        return quat_multiply(self.q_start, quat_exp(self.axis * ang)), self.axis * rate

    def done(self, t: float) -> bool:
        return t - self.t0 >= self.duration


class WheelAllocator:
    """Body torque to wheel motor torques for wheel spin axes ``A`` (3 x n, body frame)."""

    def __init__(self, axes_b: np.ndarray, max_torque_n_m: float, null_gain: float = 0.0):
        self.A = np.asarray(axes_b, float)
        self.A_pinv = np.linalg.pinv(self.A)
        self.max_torque = max_torque_n_m
        n = self.A.shape[1]
        if n > 3:
            _, _, vt = np.linalg.svd(self.A)
            self.null = vt[3:].T  # (n, n - 3)
        else:
            self.null = np.zeros((n, 0))
        self.null_gain = null_gain
        self.saturated = False

    def disable(self, wheel: int) -> None:
        """Allocate without wheel ``wheel`` from now on (after a detected failure)."""
        A = self.A.copy()
        A[:, wheel] = 0.0
        self.A_pinv = np.linalg.pinv(A)
        if self.null.shape[1]:
            self.null = np.zeros((A.shape[1], 0))  # three healthy wheels: no null space left

    def allocate(self, tau_b: np.ndarray, wheel_momentum: np.ndarray | None = None) -> np.ndarray:
        """Motor torques (N m) whose reaction on the bus is ``tau_b``."""
        u = -self.A_pinv @ np.asarray(tau_b, float)
        if wheel_momentum is not None and self.null.shape[1] and self.null_gain > 0:
            u = u - self.null_gain * self.null @ (self.null.T @ wheel_momentum)
        peak = float(np.max(np.abs(u))) if len(u) else 0.0
        self.saturated = peak > self.max_torque
        if self.saturated:
            u = u * (self.max_torque / peak)
        return u


class AttitudeController:
    """Quaternion feedback on the estimate, with slews and detumble (see module docstring)."""

    def __init__(self, config: ControllerConfig, inertia_b: np.ndarray):
        self.config = config
        self.inertia = np.asarray(inertia_b, float)
        wn, z = config.natural_frequency_rad_s, config.damping_ratio
        self.Kp = wn**2 * self.inertia
        self.Kd = 2.0 * z * wn * self.inertia

    def hold(self, q_est, w_est, q_ref, w_ref=None, h_wheels_b=None) -> np.ndarray:
        """Torque (N m, body) to track ``q_ref`` (and ``w_ref``, rad/s)."""
        dq = quat_multiply(quat_conj(q_ref), q_est)
        if dq[0] < 0:
            dq = -dq
        w_ref = np.zeros(3) if w_ref is None else np.asarray(w_ref, float)
        w = np.asarray(w_est, float)
        h = self.inertia @ w + (np.zeros(3) if h_wheels_b is None else h_wheels_b)
        return -2.0 * self.Kp @ dq[1:] - self.Kd @ (w - w_ref) + np.cross(w, h)

    def detumble(self, w_gyro: np.ndarray) -> np.ndarray:
        """Rate damping on the gyro alone."""
        return -self.config.detumble_gain * np.asarray(w_gyro, float)
