"""Multiplicative extended Kalman filter (MEKF) for attitude and gyro bias.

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
  ``G = [[-I, 0], [0, I]]``, ``Q_c = diag(sigma_v^2 I, sigma_u^2 I)`` discretized by van Loan's
  method (``filterpy.common.van_loan_discretization``).
* Attitude update (a star tracker's ``q_ib`` with covariance ``R`` about body axes): the
  innovation is ``z = Log(q_est^-1 ⊗ q_meas)`` with ``H = [I, 0]``; vector updates use
  ``b_k = A r_k`` with ``H_k = [[A r_k x], 0]``. The linear error-state core is filterpy's
  ``KalmanFilter`` (Joseph-form update). Innovations whose normalized squared size (NIS) exceeds
  the chi-square gate are rejected. After an update the error is folded into the global state
  (multiplicative reset) and zeroed.
* Initialisation from the first verified lost-in-space attitude and its covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from filterpy.common import van_loan_discretization
from filterpy.kalman import KalmanFilter
from numba import njit
from scipy.stats import chi2

from citlalli.errors import check_range
from citlalli.rotations import (
    quat_conj,
    quat_exp,
    quat_log,
    quat_multiply,
    quat_normalize,
    quat_to_matrix,
    skew,
)


@dataclass(frozen=True)
class MekfConfig:
    """Noise model of the gyro the filter assumes, and its gates."""

    arw_rad_per_rt_s: float
    rrw_rad_per_s_per_rt_s: float
    initial_bias_sigma_rad_s: float = math.radians(0.05)
    nis_gate_probability: float = 0.9999
    #: Covariance propagation interval (s): 0 propagates it at every gyro sample; larger values
    #: accumulate samples (the mean rate over the interval) and are flushed before any update.
    covariance_dt_s: float = 0.0

    def __post_init__(self) -> None:
        check_range("mekf.arw_rad_per_rt_s", self.arw_rad_per_rt_s, 0.0, None, lo_open=True)
        check_range("mekf.rrw_rad_per_s_per_rt_s", self.rrw_rad_per_s_per_rt_s, 0.0, None)
        check_range(
            "mekf.initial_bias_sigma_rad_s", self.initial_bias_sigma_rad_s, 0.0, None, lo_open=True
        )
        check_range("mekf.nis_gate_probability", self.nis_gate_probability, 0.5, 1.0, hi_open=True)
        check_range("mekf.covariance_dt_s", self.covariance_dt_s, 0.0, 10.0)

    @classmethod
    def from_gyro(cls, gyro, bias_sigma_rad_s: float | None = None, **kw) -> MekfConfig:
        """From a :class:`citlalli.sim.imu.GyroConfig` (its datasheet ARW, RRW and bias
        instability).

        The filter's bias is a random walk; a Gauss-Markov bias instability (stationary sigma
        ``s``, correlation time ``tau``) is driven by white noise of density ``s sqrt(2 / tau)``,
        which the filter takes as extra rate random walk, in quadrature: the same growth for
        intervals well below ``tau``, and conservative beyond (Maybeck, *Stochastic Models,
        Estimation and Control* vol. 1, 1979, sec. 4.11; without it the closed-loop NEES was 30 %
        above its expectation for a STIM210).
        """
        b0 = bias_sigma_rad_s
        if b0 is None:
            b0 = max(gyro.turn_on_bias_deg_per_h * 3.0, 1.0) * math.pi / 180.0 / 3600.0
        rrw = gyro.rrw_rad_per_s_per_rt_s
        tau = gyro.bias_correlation_time_s
        if gyro.bias_instability_deg_per_h > 0 and tau > 0:
            rrw = math.hypot(rrw, gyro.gauss_markov_sigma_rad_s * math.sqrt(2.0 / tau))
        return cls(gyro.arw_rad_per_rt_s, max(rrw, 1e-12), b0, **kw)


@dataclass(frozen=True)
class UpdateResult:
    accepted: bool
    nis: float
    gate: float


class MEKF:
    """The filter. Call :meth:`initialize`, then :meth:`propagate` per gyro sample and
    :meth:`update_attitude` (or :meth:`update_vectors`) per star-tracker output."""

    def __init__(self, config: MekfConfig):
        self.config = config
        self.kf = KalmanFilter(dim_x=6, dim_z=3)
        self.kf.x = np.zeros((6, 1))
        self.q_ib = np.array([1.0, 0.0, 0.0, 0.0])
        self.bias_b = np.zeros(3)
        self.initialized = False
        self.t = 0.0
        self._G = np.zeros((6, 6))
        self._G[:3, :3] = -config.arw_rad_per_rt_s * np.eye(3)
        self._G[3:, 3:] = config.rrw_rad_per_s_per_rt_s * np.eye(3)
        self._H = np.hstack([np.eye(3), np.zeros((3, 3))])
        self.n_rejected = 0
        self._acc_dt = 0.0
        self._acc_wdt = np.zeros(3)

    # ------------------------------------------------------------------------------------
    def initialize(
        self,
        q_ib: np.ndarray,
        P_att_b: np.ndarray,
        t: float = 0.0,
        bias_b: np.ndarray | None = None,
    ) -> None:
        """Start from an attitude and its covariance (body axes, rad^2)."""
        self.q_ib = quat_normalize(np.asarray(q_ib, float))
        self.bias_b = np.zeros(3) if bias_b is None else np.asarray(bias_b, float).copy()
        P = np.zeros((6, 6))
        P[:3, :3] = np.asarray(P_att_b, float)
        P[3:, 3:] = np.eye(3) * self.config.initial_bias_sigma_rad_s**2
        self.kf.P = P
        self.kf.x = np.zeros((6, 1))
        self.t = t
        self.initialized = True

    def snapshot(self) -> tuple:
        """The filter's whole state, for :meth:`restore` (a delayed measurement is applied at
        its own time and the gyro samples since are replayed)."""
        return (
            self.q_ib.copy(),
            self.bias_b.copy(),
            self.kf.P.copy(),
            self.initialized,
            self.t,
            self._acc_dt,
            self._acc_wdt.copy(),
        )

    def restore(self, state: tuple) -> None:
        """Go back to a :meth:`snapshot`."""
        q, b, P, init, t, acc_dt, acc_wdt = state
        self.q_ib, self.bias_b, self.kf.P = q.copy(), b.copy(), P.copy()
        self.kf.x = np.zeros((6, 1))
        self.initialized, self.t, self._acc_dt, self._acc_wdt = init, t, acc_dt, acc_wdt.copy()

    @property
    def P(self) -> np.ndarray:
        """Error covariance now (propagating any accumulated interval first)."""
        self._propagate_covariance()
        return self.kf.P

    @property
    def sigma_att_rad(self) -> np.ndarray:
        return np.sqrt(np.diag(self.kf.P)[:3])

    @property
    def sigma_bias_rad_s(self) -> np.ndarray:
        return np.sqrt(np.diag(self.kf.P)[3:])

    def rate_b(self, w_meas_b: np.ndarray) -> np.ndarray:
        """Bias-corrected body rate, rad/s."""
        return np.asarray(w_meas_b, float) - self.bias_b

    def propagate(self, w_meas_b: np.ndarray, dt: float) -> None:
        """Advance over one gyro sample of ``dt`` seconds with the measured body rate."""
        if not self.initialized or dt <= 0:
            self.t += max(dt, 0.0)
            return
        w = self.rate_b(w_meas_b)
        self.q_ib = quat_normalize(quat_multiply(self.q_ib, quat_exp(w * dt)))
        self._acc_dt += dt
        self._acc_wdt += w * dt
        if self._acc_dt >= self.config.covariance_dt_s:
            self._propagate_covariance()
        self.t += dt

    def propagate_series(self, w_meas_b: np.ndarray, dt: float) -> None:
        """:meth:`propagate` over consecutive gyro samples ``(n, 3)`` (rad/s, ``b``) of ``dt``
        seconds each, the quaternion chain in one compiled pass; the covariance is still
        propagated whenever ``covariance_dt_s`` has accumulated."""
        w_all = np.asarray(w_meas_b, dtype=float).reshape(-1, 3)
        if not self.initialized or dt <= 0:
            self.t += len(w_all) * max(dt, 0.0)
            return
        w_all = w_all - self.bias_b
        start = 0
        while start < len(w_all):
            # Samples until the covariance interval is full (at least one).
            need = self.config.covariance_dt_s - self._acc_dt
            k = len(w_all) - start if need <= 0 else int(math.ceil(need / dt - 1e-9))
            k = max(1, min(k, len(w_all) - start))
            w = w_all[start : start + k]
            self.q_ib = _integrate_chain(self.q_ib, np.ascontiguousarray(w), dt)
            self._acc_dt += k * dt
            self._acc_wdt += w.sum(axis=0) * dt
            if self._acc_dt >= self.config.covariance_dt_s:
                self._propagate_covariance()
            self.t += k * dt
            start += k

    def _propagate_covariance(self) -> None:
        """Discretize (van Loan) and apply the error dynamics over the accumulated interval."""
        dt = self._acc_dt
        if dt <= 0.0:
            return
        w = self._acc_wdt / dt
        F = np.zeros((6, 6))
        F[:3, :3] = -skew(w)
        F[:3, 3:] = -np.eye(3)
        phi, Qd = van_loan_discretization(F, self._G, dt)
        self.kf.predict(F=phi, Q=0.5 * (Qd + Qd.T))
        self._acc_dt = 0.0
        self._acc_wdt = np.zeros(3)

    def _gate(self, dof: int) -> float:
        return _chi2_gate(self.config.nis_gate_probability, dof)

    def _apply(self, z: np.ndarray, R: np.ndarray, H: np.ndarray) -> UpdateResult:
        self._propagate_covariance()  # flush what has accumulated
        S = H @ self.kf.P @ H.T + R
        nis = float(z @ np.linalg.solve(S, z))
        gate = self._gate(len(z))
        if nis > gate:
            self.n_rejected += 1
            return UpdateResult(False, nis, gate)
        self.kf.dim_z = len(z)
        self.kf._I = np.eye(6)
        self.kf.update(z.reshape(-1, 1), R=R, H=H)
        dx = self.kf.x.ravel()
        # Multiplicative reset: fold the error into the global state and zero it.
        self.q_ib = quat_normalize(quat_multiply(self.q_ib, quat_exp(dx[:3])))
        self.bias_b = self.bias_b + dx[3:]
        self.kf.x = np.zeros((6, 1))
        self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)
        return UpdateResult(True, nis, gate)

    def update_attitude(self, q_meas_ib: np.ndarray, R_b: np.ndarray) -> UpdateResult:
        """Update with a measured attitude and its covariance (body axes, rad^2)."""
        if not self.initialized:
            self.initialize(q_meas_ib, R_b, self.t)
            return UpdateResult(True, 0.0, self._gate(3))
        z = quat_log(quat_multiply(quat_conj(self.q_ib), np.asarray(q_meas_ib, float)))
        return self._apply(z, np.asarray(R_b, float), self._H)

    def update_vectors(self, b_b: np.ndarray, r_i: np.ndarray, sigma_rad) -> UpdateResult:
        """Update with star directions measured in the body frame and their catalogue vectors."""
        b_b, r_i = np.asarray(b_b, float), np.asarray(r_i, float)
        A = quat_to_matrix(self.q_ib).T  # R_bi
        pred = r_i @ A.T
        n = len(b_b)
        z = (b_b - pred).ravel()
        H = np.zeros((3 * n, 6))
        for k in range(n):
            H[3 * k : 3 * k + 3, :3] = skew(pred[k])
        sig = np.broadcast_to(np.asarray(sigma_rad, float), (n,))
        R = np.kron(np.diag(sig**2), np.eye(3))
        # Each unit vector's noise lies in the plane perpendicular to it: regularize R.
        R = R + np.eye(3 * n) * 1e-3 * float(np.min(sig)) ** 2
        return self._apply(z, R, H)


@njit(cache=True)
def _integrate_chain(q0: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """``q <- normalize(q ⊗ Exp(w_k dt))`` for each row ``w_k`` (rad/s): the exact integration
    of ``dq/dt = 0.5 q ⊗ [0, w]`` over each sample (the arithmetic of
    :func:`citlalli.rotations.quat_integrate`, compiled)."""
    a, b, c, d = q0[0], q0[1], q0[2], q0[3]
    for k in range(w.shape[0]):
        x, y, z = w[k, 0] * dt, w[k, 1] * dt, w[k, 2] * dt
        ang = math.sqrt(x * x + y * y + z * z)
        f = 0.5 - ang * ang / 48.0 if ang < 1e-8 else math.sin(0.5 * ang) / ang
        ew, ex, ey, ez = math.cos(0.5 * ang), f * x, f * y, f * z
        a, b, c, d = (
            a * ew - b * ex - c * ey - d * ez,
            a * ex + b * ew + c * ez - d * ey,
            a * ey - b * ez + c * ew + d * ex,
            a * ez + b * ey - c * ex + d * ew,
        )
        n = math.sqrt(a * a + b * b + c * c + d * d)
        a, b, c, d = a / n, b / n, c / n, d / n
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = a, b, c, d
    return out


@lru_cache(maxsize=64)
def _chi2_gate(probability: float, dof: int) -> float:
    """The NIS gate: the chi-square quantile (``scipy.stats`` costs ~0.1 ms a call)."""
    return float(chi2.ppf(probability, dof))
