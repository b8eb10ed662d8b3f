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
* Pointing modes (``nadir``, ``sun``, ``target``): the reference attitude and rate of
  :mod:`~citlalli.scenarios.control.pointing_kernels` at every control tick, from the orbit
  state and the Sun of the environment row (orbit knowledge is taken as the truth's, as from a GNSS
  receiver), tracked by the feedback above with the reference rate fed forward. The attitude
  error is saturated at ``max_rate K_d / K_p`` (the rate the feedback settles to is then
  ``max_rate``; Wie, Bailey & Heiberg, "Rapid multitarget acquisition and pointing control of
  agile spacecraft", JGCD 25(1), 2002): the feedback aims at
  ``q_est ⊗ Exp(clip(Log(q_est^-1 ⊗ q_ref)))``. A ``target`` below its minimum elevation
  holds the last tracking attitude (the estimate at the entry's start if none) at zero rate.
* Allocation: body torque ``tau`` -> wheel motor torques ``u = -A^+ tau`` for the wheel axes
  ``A`` (3 x n; the reaction on the bus is ``-A u``), plus for four wheels a null-space term
  ``-k n n^T h`` that spreads the wheel momentum (``n`` spans the null space of ``A``)
  (Markley & Crassidis 2014, sec. 7.6). Commands beyond the wheels' torque limit are scaled
  down together (direction kept) and the saturation is reported.

The controller acts on the estimate (``q_est``, ``w_est``), never on truth.

:class:`TimelineController` is the built-in controller of the closed loop (the
:class:`~citlalli.scenarios.interfaces.Controller` interface): it follows the scenario's
timeline with the laws above, through one compiled function, :func:`timeline_control`, which
the compiled loop calls too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citlalli.bounds import Range, bounded, check_bounds
from citlalli.errors import check_finite_fields
from citlalli.jit import njit
from citlalli.messages import AttitudeEstimate, TorqueCommand
from citlalli.qkernels import mv, qexp, qlog, qmul
from citlalli.scenarios.control.pointing_kernels import (
    PP_MIN_EL,
    PP_SIZE,
    nadir_kernel,
    orbit_at,
    pointing_row,
    sun_kernel,
    target_kernel,
)
from citlalli.scenarios.control.rate_mode import rate_accel, rate_params, rate_step
from citlalli.sim.world import ENV_R, ENV_SIZE, ENV_SUN, ENV_V

#: Layout of the timeline controller's state (``cs``): the timeline entry in force (-2: none
#: seen yet), started (0/1), has a reference, slewing, the reference attitude (4) and rate (3),
#: the slew's parameters (14, :attr:`Slew.params`; a pointing mode's ``[tracking (0/1),
#: elevation (deg)]`` in its first two slots).
CS_ENTRY, CS_STARTED, CS_HAS_REF, CS_SLEWING, CS_QREF, CS_WREF, CS_SLEW, CS_SIZE = (
    0, 1, 2, 3, 4, 8, 11, 25,
)  # fmt: skip
#: Timeline modes.
TL_DETUMBLE, TL_HOLD, TL_SLEW, TL_RATE, TL_NADIR, TL_SUN, TL_TARGET = 0, 1, 2, 3, 4, 5, 6
TIMELINE_MODES = {
    "detumble": TL_DETUMBLE, "hold": TL_HOLD, "slew": TL_SLEW, "rate": TL_RATE,
    "nadir": TL_NADIR, "sun": TL_SUN, "target": TL_TARGET,
}  # fmt: skip


@dataclass(frozen=True)
class ControllerConfig:
    natural_frequency_rad_s: float = bounded(0.15, 0.0, 10.0, lo_open=True)
    damping_ratio: float = bounded(0.9, 0.0, 5.0, lo_open=True)
    max_rate_deg_s: float = bounded(1.0, 0.0, 30.0, lo_open=True)
    max_accel_deg_s2: float = bounded(0.1, 0.0, 10.0, lo_open=True)
    #: N m s per (rad/s), scaled by inertia in use.
    detumble_gain: float = bounded(0.02, scenario=Range(0.0, 10.0, lo_open=True))
    null_space_gain: float = bounded(0.02, scenario=Range(0.0, 10.0))
    rate_hz: float = bounded(10.0, 0.0, 1000.0, lo_open=True)
    #: Momentum dumping with the magnetorquers (scenarios/control/magnetic.py): on or off, its
    #: gain (1/s) and the wheels' target momentum (N m s, ``b``).
    momentum_dumping: bool = False
    dumping_gain_per_s: float = bounded(0.001, 0.0, 1.0, lo_open=True)
    target_wheel_momentum_n_m_s: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), -10.0, 10.0)

    def __post_init__(self) -> None:
        check_finite_fields(self, "controller")
        check_bounds(self, "controller")


@dataclass
class Slew:
    """An eigenaxis slew from ``q_start`` to ``q_target`` beginning at ``t0``."""

    q_start: np.ndarray
    q_target: np.ndarray
    t0: float
    max_rate: float
    max_accel: float

    def __post_init__(self) -> None:
        p = slew_params(
            np.asarray(self.q_start, float),
            np.asarray(self.q_target, float),
            float(self.t0),
            float(self.max_rate),
            float(self.max_accel),
        )
        #: ``[q_start(4), axis(3), angle, t0, t_acc, t_coast, v_peak, max_accel, duration]``:
        #: what :func:`slew_reference` takes.
        self.params = p
        self.axis, self.angle = p[4:7], float(p[7])
        self.t_acc, self.t_coast, self.v_peak = float(p[9]), float(p[10]), float(p[11])
        self.duration = float(p[13])

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference attitude and body rate (rad/s) at time ``t``."""
        return slew_reference(self.params, t)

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
            self.null = np.ascontiguousarray(vt[3:].T)  # (n, n - 3)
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
        h = np.zeros(self.A.shape[1]) if wheel_momentum is None else wheel_momentum
        u, self.saturated = allocate(
            np.asarray(tau_b, float),
            np.asarray(h, float),
            self.A_pinv,
            self.null,
            self.null_gain if wheel_momentum is not None else 0.0,
            self.max_torque,
        )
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
        return hold_torque(
            np.asarray(q_est, float),
            np.asarray(w_est, float),
            np.asarray(q_ref, float),
            np.zeros(3) if w_ref is None else np.asarray(w_ref, float),
            np.zeros(3) if h_wheels_b is None else np.asarray(h_wheels_b, float),
            self.inertia,
            self.Kp,
            self.Kd,
        )

    def detumble(self, w_gyro: np.ndarray) -> np.ndarray:
        """Rate damping on the gyro alone."""
        return -self.config.detumble_gain * np.asarray(w_gyro, float)


class TimelineController:
    """The built-in closed-loop controller: the scenario's timeline of holds, slews and
    detumble (module docstring), on the estimate.

    Parameters
    ----------
    context
        :class:`~citlalli.scenarios.interfaces.ControllerContext`: gains, inertia, wheels and
        the timeline with its targets as body attitudes.
    """

    def __init__(self, context):
        cfg = context.config
        self.law = AttitudeController(cfg, context.inertia_b)
        self.axes_b = np.ascontiguousarray(context.wheel_axes_b, dtype=float)
        tl = context.timeline
        self.timeline = (
            np.array([e.t_s for e in tl], float),
            np.array([TIMELINE_MODES[e.mode] for e in tl], np.int64),
            np.array([e.q_target_ib is not None for e in tl], np.bool_),
            # a rate entry's row is the pure quaternion [0, w_cmd_b] (rad/s): scenarios/rate_mode
            np.array([_timeline_row(e) for e in tl], float).reshape(-1, 4),
            # a pointing mode's parameters (scenarios/control/pointing_kernels.py, PP_*)
            np.array(
                [pointing_row(e.pointing) if e.pointing is not None else np.zeros(PP_SIZE)
                 for e in tl], float,
            ).reshape(-1, PP_SIZE),
        )  # fmt: skip
        pointing = any(e.mode in ("nadir", "sun", "target") for e in tl)
        env = getattr(context, "env_row", None)
        if pointing and env is None:
            raise ValueError("the pointing modes need the environment row (ControllerContext)")
        #: The environment row the pointing modes read (the world's, refreshed in place) and
        #: its refresh period (s).
        self.env_row = np.zeros(ENV_SIZE) if env is None else env
        self.env_dt_s = float(getattr(context, "environment_dt_s", 1.0))
        #: ``[max rate (rad/s), max acceleration (rad/s^2), detumble gain]``.
        self.gains = np.array(
            [math.radians(cfg.max_rate_deg_s), math.radians(cfg.max_accel_deg_s2),
             cfg.detumble_gain]
        )  # fmt: skip
        self.cs = np.zeros(CS_SIZE)
        self.cs[CS_ENTRY] = -2.0

    def kernel_args(self) -> tuple:
        """The arguments of :func:`timeline_control` after the estimate (arrays it owns)."""
        L = self.law
        t = self.timeline
        return (
            self.cs, *t[:4], self.gains, L.inertia, L.Kp, L.Kd, self.axes_b, t[4], self.env_row,
            self.env_dt_s,
        )  # fmt: skip

    def command(
        self,
        t: float,
        estimate: AttitudeEstimate,
        w_meas_b: np.ndarray,
        wheel_momentum_n_m_s: np.ndarray,
    ) -> TorqueCommand:
        """The torque for the entry of the timeline in force at ``t`` (s)."""
        tau, point = timeline_control(
            float(t), estimate.initialized, np.asarray(estimate.q_ib, float),
            np.asarray(estimate.bias_b, float), *self.kernel_args(),
            np.asarray(w_meas_b, float), np.asarray(wheel_momentum_n_m_s, float),
        )  # fmt: skip
        q_ref = self.cs[CS_QREF : CS_QREF + 4].copy() if point >= 0.0 else None
        return TorqueCommand(float(t), tau, q_ref)


def _timeline_row(e) -> np.ndarray:
    """A timeline entry's row of the targets array: its target, a rate entry's ``[0, w_b]``."""
    if getattr(e, "w_cmd_b", None) is not None:
        return np.concatenate(([0.0], np.asarray(e.w_cmd_b, float)))
    return e.q_target_ib if e.q_target_ib is not None else np.zeros(4)


# compiled core (also called from the compiled closed loop) ------------------------------------
@njit(cache=True)
def timeline_control(
    t, init, q_est, bias, cs, tl_t, tl_mode, tl_target, tl_q, gains, inertia, Kp, Kd, axes_b,
    tl_pp, env_row, env_dt_s, w_meas, h_wheel,
):  # fmt: skip
    """Body torque command of :class:`TimelineController` at ``t``; ``cs`` is updated. The
    timeline entry in force is (re)started when it changes or when the first fix arrives
    (``init``): a hold on the target or on the estimate, or an eigenaxis slew from the
    estimate; quaternion feedback on the estimate, or detumble on the gyro. ``h_wheel``: rotor
    momenta (N m s); ``tl_pp`` the pointing modes' parameter rows, ``env_row`` the environment
    row they read (refreshed every ``env_dt_s`` s). Returns the torque and 0 if the entry
    holds a target or follows a pointing mode's reference (a target's while tracking: the
    caller measures the pointing error against ``cs[CS_QREF]``), else -1."""
    entry = -1
    for i in range(tl_t.shape[0]):
        if tl_t[i] <= t + 1e-9:
            entry = i
    if entry != cs[CS_ENTRY] or (cs[CS_STARTED] == 0.0 and init):
        cs[CS_ENTRY] = entry
        cs[CS_STARTED] = 0.0
        cs[CS_HAS_REF] = 0.0
        cs[CS_SLEWING] = 0.0
        cs[CS_WREF : CS_WREF + 3] = 0.0
        if entry >= 0 and tl_mode[entry] != TL_DETUMBLE and init:
            target = tl_q[entry].copy() if tl_target[entry] else q_est.copy()
            if tl_mode[entry] == TL_RATE:  # from the estimate and its rate (rate_mode.py)
                w_0 = w_meas - bias
                cs[CS_SLEW : CS_SLEW + 9] = rate_params(w_0, tl_q[entry][1:].copy(), t, gains[1])
                cs[CS_QREF : CS_QREF + 4] = q_est
                cs[CS_HAS_REF] = 1.0
            elif tl_mode[entry] == TL_SLEW:
                cs[CS_SLEW : CS_SLEW + 14] = slew_params(q_est, target, t, gains[0], gains[1])
                cs[CS_SLEWING] = 1.0
                cs[CS_HAS_REF] = 1.0
            else:
                cs[CS_QREF : CS_QREF + 4] = target
                cs[CS_HAS_REF] = 1.0
                if tl_mode[entry] >= TL_NADIR:  # a pointing mode: not tracking yet
                    cs[CS_SLEW : CS_SLEW + 2] = 0.0
        cs[CS_STARTED] = 1.0 if init else 0.0
    mode = tl_mode[entry] if entry >= 0 else TL_DETUMBLE
    pointing_mode = mode == TL_NADIR or mode == TL_SUN or mode == TL_TARGET
    if pointing_mode and cs[CS_HAS_REF] != 0.0:
        pointing_reference_step(t, cs, mode, tl_pp[entry], env_row, env_dt_s)
    w_est = w_meas - bias if init else w_meas.copy()
    if cs[CS_SLEWING] != 0.0:
        q_ref, w_ref = slew_reference(cs[CS_SLEW : CS_SLEW + 14], t)
        cs[CS_QREF : CS_QREF + 4] = q_ref
        cs[CS_WREF : CS_WREF + 3] = w_ref
    elif entry >= 0 and tl_mode[entry] == TL_RATE and cs[CS_HAS_REF] != 0.0:
        q_ref, w_ref = rate_step(cs[CS_SLEW : CS_SLEW + 9], cs[CS_QREF : CS_QREF + 4].copy(), t)
        cs[CS_QREF : CS_QREF + 4] = q_ref
        cs[CS_WREF : CS_WREF + 3] = w_ref
    pointing = -1.0
    if cs[CS_HAS_REF] != 0.0 and init and entry >= 0 and tl_mode[entry] != TL_DETUMBLE:
        h_w = mv(axes_b, h_wheel)
        tau = hold_torque(
            q_est, w_est, cs[CS_QREF : CS_QREF + 4].copy(), cs[CS_WREF : CS_WREF + 3].copy(),
            h_w, inertia, Kp, Kd,
        )  # fmt: skip
        if tl_mode[entry] == TL_RATE:  # the ramp's acceleration fed forward, I dw_ref/dt
            tau = tau + mv(inertia, rate_accel(cs[CS_SLEW : CS_SLEW + 9], t))
        if tl_mode[entry] == TL_HOLD and tl_target[entry]:
            pointing = 0.0
        if pointing_mode:
            q_cmd = saturated_reference(
                q_est, cs[CS_QREF : CS_QREF + 4].copy(), gains[0] * Kd[0, 0] / Kp[0, 0]
            )
            tau = hold_torque(
                q_est, w_est, q_cmd, cs[CS_WREF : CS_WREF + 3].copy(), h_w, inertia, Kp, Kd
            )
            if mode != TL_TARGET or cs[CS_SLEW] != 0.0:
                pointing = 0.0
    else:
        tau = -gains[2] * w_meas
    return tau, pointing


@njit(cache=True)
def pointing_reference_step(t, cs, mode, pp, env_row, env_dt_s) -> None:
    """The pointing mode's reference at ``t`` into ``cs`` (``CS_QREF``, ``CS_WREF``; a target's
    tracking flag and elevation in ``CS_SLEW``, ``CS_SLEW + 1``): nadir and Sun always, a
    target while at or above its minimum elevation (below, the reference in ``cs`` is held at
    zero rate)."""
    r_env, v_env = env_row[ENV_R : ENV_R + 3].copy(), env_row[ENV_V : ENV_V + 3].copy()
    r, v = orbit_at(t, env_dt_s, r_env, v_env)
    if mode == TL_NADIR:
        q, w = nadir_kernel(r, v, pp)
    elif mode == TL_SUN:
        sun = env_row[ENV_SUN : ENV_SUN + 3] + env_row[ENV_R : ENV_R + 3]  # geocentric
        q, w = sun_kernel(r, v, sun, pp)
    else:
        q, w, el = target_kernel(t, r, v, pp)
        cs[CS_SLEW + 1] = el
        if el < pp[PP_MIN_EL]:
            cs[CS_SLEW] = 0.0
            cs[CS_WREF : CS_WREF + 3] = 0.0
            return
        cs[CS_SLEW] = 1.0
    cs[CS_QREF : CS_QREF + 4] = q
    cs[CS_WREF : CS_WREF + 3] = w


@njit(cache=True)
def saturated_reference(q_est: np.ndarray, q_ref: np.ndarray, max_angle: float) -> np.ndarray:
    """``q_ref``, or the attitude ``max_angle`` (rad) from ``q_est`` towards it when it is
    farther (module docstring: the saturated attitude error)."""
    q = q_est.copy()
    q[1:] = -q[1:]
    rv = qlog(qmul(q, q_ref))
    angle = math.sqrt(rv[0] ** 2 + rv[1] ** 2 + rv[2] ** 2)
    if angle <= max_angle:
        return q_ref
    return qmul(q_est, qexp(rv * (max_angle / angle)))


@njit(cache=True)
def slew_profile(angle: float, max_rate: float, max_accel: float) -> tuple[float, float, float]:
    """Trapezoidal (or triangular) angle profile: ``t_acc``, ``t_coast`` (s), peak rate."""
    a, v = max_accel, max_rate
    t_acc = v / a
    if a * t_acc**2 >= angle:  # triangular profile
        t_acc = math.sqrt(angle / a)
        return t_acc, 0.0, a * t_acc
    return t_acc, (angle - a * t_acc**2) / v, v


@njit(cache=True)
def slew_reference(p: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference attitude and body rate of the slew with parameters ``p`` (:attr:`Slew.params`)."""
    axis = p[4:7]
    angle, t0, ta, tc, v, a = p[7], p[8], p[9], p[10], p[11], p[12]
    s = t - t0
    if s <= 0:
        ang, rate = 0.0, 0.0
    elif s < ta:
        ang, rate = 0.5 * a * s * s, a * s
    elif s < ta + tc:
        ang, rate = 0.5 * a * ta * ta + v * (s - ta), v
    elif s < 2 * ta + tc:
        d = 2 * ta + tc - s
        ang, rate = angle - 0.5 * a * d * d, a * d
    else:
        ang, rate = angle, 0.0
    return qmul(p[0:4], qexp(axis * ang)), axis * rate


@njit(cache=True)
def slew_params(
    q_start: np.ndarray, q_target: np.ndarray, t0: float, max_rate: float, max_accel: float
) -> np.ndarray:
    """:attr:`Slew.params` of the eigenaxis slew from ``q_start`` to ``q_target`` at ``t0``."""
    q = q_start.copy()
    q[1:] = -q[1:]
    rv = qlog(qmul(q, q_target))
    angle = math.sqrt(rv[0] ** 2 + rv[1] ** 2 + rv[2] ** 2)
    p = np.empty(14)
    p[0:4] = q_start
    if angle > 1e-12:
        p[4:7] = rv / angle
    else:
        p[4], p[5], p[6] = 1.0, 0.0, 0.0
    ta, tc, v = slew_profile(angle, max_rate, max_accel)
    p[7], p[8], p[9], p[10], p[11], p[12] = angle, t0, ta, tc, v, max_accel
    p[13] = 2 * ta + tc
    return p


@njit(cache=True)
def hold_torque(q_est, w_est, q_ref, w_ref, h_wheels_b, inertia, Kp, Kd) -> np.ndarray:
    """Quaternion feedback with rate damping and gyroscopic compensation (module docstring):
    ``-2 Kp dq_v - Kd (w - w_ref) + w x (I w + h)`` with ``dq = q_ref^-1 ⊗ q_est`` (its
    scalar made positive). Allocation-free but for the result (this runs at the control
    rate): the arithmetic of ``qmul``, ``mv`` and ``cross`` of :mod:`citlalli.qkernels`, in
    their order."""
    r0, r1, r2, r3 = q_ref[0], -q_ref[1], -q_ref[2], -q_ref[3]
    e0, e1, e2, e3 = q_est[0], q_est[1], q_est[2], q_est[3]
    d0 = r0 * e0 - r1 * e1 - r2 * e2 - r3 * e3
    d1 = r0 * e1 + r1 * e0 + r2 * e3 - r3 * e2
    d2 = r0 * e2 - r1 * e3 + r2 * e0 + r3 * e1
    d3 = r0 * e3 + r1 * e2 - r2 * e1 + r3 * e0
    if d0 < 0:
        d1, d2, d3 = -d1, -d2, -d3
    h0 = h1 = h2 = 0.0
    out = np.empty(3)
    for i in range(3):
        a = 0.0
        a += inertia[i, 0] * w_est[0]
        a += inertia[i, 1] * w_est[1]
        a += inertia[i, 2] * w_est[2]
        a += h_wheels_b[i]
        if i == 0:
            h0 = a
        elif i == 1:
            h1 = a
        else:
            h2 = a
    c0 = w_est[1] * h2 - w_est[2] * h1
    c1 = w_est[2] * h0 - w_est[0] * h2
    c2 = w_est[0] * h1 - w_est[1] * h0
    for i in range(3):
        kp = 0.0
        kp += Kp[i, 0] * d1
        kp += Kp[i, 1] * d2
        kp += Kp[i, 2] * d3
        kd = 0.0
        kd += Kd[i, 0] * (w_est[0] - w_ref[0])
        kd += Kd[i, 1] * (w_est[1] - w_ref[1])
        kd += Kd[i, 2] * (w_est[2] - w_ref[2])
        out[i] = -2.0 * kp - kd + (c0 if i == 0 else (c1 if i == 1 else c2))
    return out


@njit(cache=True)
def allocate(tau_b, wheel_momentum, A_pinv, null, null_gain, max_torque) -> tuple[np.ndarray, bool]:
    """Motor torques (N m) whose reaction on the bus is ``tau_b``, the null-space momentum
    term, and the common scaling at the torque limit (with its flag). Allocation-free but for
    the result: ``u = -A^+ tau - k N (N^T h)`` with the products of ``mv`` / ``mtv``."""
    n, m = A_pinv.shape[0], null.shape[1]
    u = np.empty(n)
    for i in range(n):
        a = 0.0
        for j in range(A_pinv.shape[1]):
            a += A_pinv[i, j] * tau_b[j]
        u[i] = -a
    if m > 0 and null_gain > 0:
        # N^T h accumulated as mtv does, then N (N^T h) as mv.
        for i in range(n):
            a = 0.0
            for j in range(m):
                y = 0.0
                for r in range(null.shape[0]):
                    y += null[r, j] * wheel_momentum[r]
                a += null[i, j] * y
            u[i] = u[i] - null_gain * a
    peak = 0.0
    for i in range(n):
        peak = max(peak, abs(u[i]))
    saturated = peak > max_torque
    if saturated:
        scale = max_torque / peak
        for i in range(n):
            u[i] = u[i] * scale
    return u, saturated
