"""The pointing modes' references (nadir, Sun, ground target) as compiled kernels, for the
timeline controller's compiled call at every control tick.

The construction, the rates and their sources are those of
:mod:`citlalli.scenarios.control.pointing` (the TRIAD of Markley and Crassidis 2014, sec.
5.1.1; the LVLH rate ``(r x v) / |r|^2``; the central-difference rate of the triad over the
two-body motion), which is their plain statement: tests/test_pointing.py holds them together.
Two things differ by construction:

* The orbit state at the tick comes from the environment row (refreshed every
  ``environment_dt_s``, ``r``, ``v`` at ``t_env``), carried to the tick by the same two-body
  Taylor series to the jerk ``j = da/dt`` (``r + dt v + dt^2 a / 2 + dt^3 j / 6``,
  ``v + dt a + dt^2 j / 2``; the next terms, ~ ``|a| n^2 dt^4 / 24`` and ``|a| n^2 dt^3 / 6``,
  are < 1e-6 m and < 2e-6 m/s for ``dt`` <= 1 s in LEO): :func:`orbit_at`.
* A ground site's ``i`` position uses the ephemeris' interpolated celestial-to-intermediate
  matrix ``C`` (:func:`~citlalli.sim.ephemeris.sky_row`) and the Earth rotation angle at UT1
  (:func:`~citlalli.sim.frames.era_rad`), polar motion zero: ``site_i = C^T R3(-ERA) site_t``,
  as ERFA's ``c2t06a`` without polar motion (the TIO locator s' < 1e-4" is neglected).

A mode's parameters are one row of :data:`PP_SIZE` numbers (:func:`pointing_row` builds it from
the mode's dataclass).
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.jit import njit
from citlalli.qkernels import cross, mtv
from citlalli.scenarios.control.pointing import (
    RATE_STEP_S,
    SUN_CONSTRAINTS,
    NadirPointing,
    SunPointing,
    TargetPointing,
)
from citlalli.sim.constants import MU_EARTH_M3_S2
from citlalli.sim.ephemeris import SKY_C, sky_row
from citlalli.sim.frames import ERA_RATE_RAD_S, era_rad, geodetic_to_itrs, itrs_from_cirs
from citlalli.timeutil import julian_date

#: Layout of a mode's parameter row: primary and secondary body axes (unit), the Sun mode's
#: constraint (index in SUN_CONSTRAINTS), the site's ITRS position (m) and geodetic vertical
#: (unit), its minimum elevation (deg), UT1 - UTC (s) and the epoch's UTC Julian date.
PP_PRIMARY, PP_SECONDARY, PP_CONSTRAINT, PP_SITE, PP_UP, PP_MIN_EL, PP_DUT1, PP_JD0, PP_SIZE = (
    0, 3, 6, 7, 10, 13, 14, 15, 16,
)  # fmt: skip


def pointing_row(params: NadirPointing | SunPointing | TargetPointing) -> np.ndarray:
    """The parameter row (layout ``PP_*``) of a mode's dataclass."""
    row = np.zeros(PP_SIZE)
    p = np.asarray(params.primary_axis_b, float)
    s = np.asarray(params.secondary_axis_b, float)
    row[PP_PRIMARY : PP_PRIMARY + 3] = p / np.linalg.norm(p)
    row[PP_SECONDARY : PP_SECONDARY + 3] = s / np.linalg.norm(s)
    if isinstance(params, SunPointing):
        row[PP_CONSTRAINT] = SUN_CONSTRAINTS.index(params.constraint)
    if isinstance(params, TargetPointing):
        lat, lon = math.radians(params.lat_deg), math.radians(params.lon_deg)
        row[PP_SITE : PP_SITE + 3] = geodetic_to_itrs(params.lat_deg, params.lon_deg, params.alt_m)
        row[PP_UP : PP_UP + 3] = (
            math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat),
        )  # fmt: skip
        row[PP_MIN_EL] = params.min_elevation_deg
        row[PP_DUT1] = params.dut1_s
        row[PP_JD0] = julian_date(params.epoch_utc)
    return row


@njit(cache=True)
def kepler_step(r: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and velocity (m/s) ``dt`` (s) on, by the two-body Taylor step
    ``r + dt v + dt^2 a / 2``, ``v + dt a`` with ``a = -mu r / |r|^3``."""
    rn = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    a = -MU_EARTH_M3_S2 * r / rn**3
    return r + dt * v + 0.5 * dt * dt * a, v + dt * a


@njit(cache=True)
def orbit_at(t: float, env_dt_s: float, r_env: np.ndarray, v_env: np.ndarray):
    """The orbit state at ``t`` (s) from the environment row's ``r_env`` (m), ``v_env`` (m/s),
    taken at the last refresh ``t_env = env_dt_s floor(t / env_dt_s)`` (module docstring)."""
    dt = t - env_dt_s * math.floor(t / env_dt_s + 1e-9)
    r, v = r_env, v_env
    r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    rn = math.sqrt(r2)
    a = -MU_EARTH_M3_S2 * r / (rn * r2)
    rv = r[0] * v[0] + r[1] * v[1] + r[2] * v[2]
    j = -MU_EARTH_M3_S2 / (rn * r2) * (v - 3.0 * rv / r2 * r)  # da/dt
    return r + dt * v + dt * dt / 2.0 * a + dt**3 / 6.0 * j, v + dt * a + dt * dt / 2.0 * j


@njit(cache=True)
def triad(p: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The triad ``[p, n, p x n]`` (columns), ``n = normalize(p x s)``; ``p`` normalized here.
    A zero matrix if the two directions are parallel."""
    pn = p / math.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
    n = cross(pn, s)
    nn = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    T = np.zeros((3, 3))
    if nn < 1e-12:
        return T
    n = n / nn
    m = cross(pn, n)
    for i in range(3):
        T[i, 0], T[i, 1], T[i, 2] = pn[i], n[i], m[i]
    return T


@njit(cache=True)
def matrix_quat(R: np.ndarray) -> np.ndarray:
    """Quaternion (scalar first, ``w >= 0``) of a rotation matrix, Shepperd's method
    (J. Guid. Control 1(3), 1978; :func:`citlalli.rotations.matrix_to_quat`'s branches)."""
    m00, m01, m02 = R[0, 0], R[0, 1], R[0, 2]
    m10, m11, m12 = R[1, 0], R[1, 1], R[1, 2]
    m20, m21, m22 = R[2, 0], R[2, 1], R[2, 2]
    tr = m00 + m11 + m22
    big = max(tr, m00, m11, m22)
    q = np.empty(4)
    if big == tr:
        w = 0.5 * math.sqrt(max(0.0, 1.0 + tr))
        f = 0.25 / w
        q[0], q[1], q[2], q[3] = w, (m21 - m12) * f, (m02 - m20) * f, (m10 - m01) * f
    elif big == m00:
        x = 0.5 * math.sqrt(max(0.0, 1.0 + m00 - m11 - m22))
        f = 0.25 / x
        q[0], q[1], q[2], q[3] = (m21 - m12) * f, x, (m01 + m10) * f, (m02 + m20) * f
    elif big == m11:
        y = 0.5 * math.sqrt(max(0.0, 1.0 - m00 + m11 - m22))
        f = 0.25 / y
        q[0], q[1], q[2], q[3] = (m02 - m20) * f, (m01 + m10) * f, y, (m12 + m21) * f
    else:
        z = 0.5 * math.sqrt(max(0.0, 1.0 - m00 - m11 + m22))
        f = 0.25 / z
        q[0], q[1], q[2], q[3] = (m10 - m01) * f, (m02 + m20) * f, (m12 + m21) * f, z
    q = q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        q = -q
    return q


@njit(cache=True)
def _reference(T0, Tp, Tm, pp) -> tuple[np.ndarray, np.ndarray]:
    """``q_ib`` of ``T0 T_b^T`` and its body rate from the triads at ``0, +h, -h``."""
    T_b = triad(pp[PP_PRIMARY : PP_PRIMARY + 3].copy(), pp[PP_SECONDARY : PP_SECONDARY + 3].copy())
    R_ib = T0 @ T_b.T
    h = RATE_STEP_S
    w_i = np.zeros(3)
    for k in range(3):
        w_i += cross(T0[:, k].copy(), (Tp[:, k] - Tm[:, k]) / (2.0 * h))
    return matrix_quat(R_ib), mtv(R_ib, 0.5 * w_i)


@njit(cache=True)
def nadir_kernel(r: np.ndarray, v: np.ndarray, pp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The LVLH reference ``q_ib`` and ``w_b`` (rad/s) at ``r`` (m), ``v`` (m/s) in ``i``
    (:func:`~citlalli.scenarios.control.pointing.nadir_reference`)."""
    T_b = triad(pp[PP_PRIMARY : PP_PRIMARY + 3].copy(), pp[PP_SECONDARY : PP_SECONDARY + 3].copy())
    R_ib = triad(-r, v) @ T_b.T
    w_i = cross(r, v) / (r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    return matrix_quat(R_ib), mtv(R_ib, w_i)


@njit(cache=True)
def _sun_triad(r, v, sun, code, dt):
    rr, vv = kepler_step(r, v, dt)
    if code == 0:
        s = cross(rr, vv)
    elif code == 1:
        s = np.array([0.0, 0.0, 1.0])
    else:
        s = -rr
    return triad(sun - rr, s)


@njit(cache=True)
def sun_kernel(r, v, sun, pp) -> tuple[np.ndarray, np.ndarray]:
    """The Sun-pointing reference; ``sun`` the Sun's geocentric position (m, ``i``)
    (:func:`~citlalli.scenarios.control.pointing.sun_reference`)."""
    code, h = int(pp[PP_CONSTRAINT]), RATE_STEP_S
    return _reference(
        _sun_triad(r, v, sun, code, 0.0), _sun_triad(r, v, sun, code, h),
        _sun_triad(r, v, sun, code, -h), pp,
    )  # fmt: skip


@njit(cache=True)
def site_at(t: float, pp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The site's position (m) and geodetic vertical in ``i`` at ``t`` s after the epoch, and
    the matrices ``C`` (GCRS -> CIRS) and ``R3(ERA)`` they were turned with (module docstring)."""
    jd = pp[PP_JD0] + t / 86400.0
    C = sky_row(jd)[SKY_C : SKY_C + 9].copy().reshape(3, 3)
    E = itrs_from_cirs(era_rad(jd + pp[PP_DUT1] / 86400.0))
    site = mtv(C, mtv(E, pp[PP_SITE : PP_SITE + 3].copy()))
    up = mtv(C, mtv(E, pp[PP_UP : PP_UP + 3].copy()))
    return site, up, C, E


@njit(cache=True)
def _target_triad(r, v, site_cirs, C, dt):
    rr, vv = kepler_step(r, v, dt)
    return triad(mtv(C, itrs_from_cirs(-ERA_RATE_RAD_S * dt) @ site_cirs) - rr, vv)


@njit(cache=True)
def target_kernel(t, r, v, pp) -> tuple[np.ndarray, np.ndarray, float]:
    """The ground-target reference ``q_ib``, ``w_b`` and the spacecraft's elevation (deg) from
    the site (:func:`~citlalli.scenarios.control.pointing.target_reference`); the caller
    compares the elevation with ``pp[PP_MIN_EL]``."""
    site, up, C, E = site_at(t, pp)
    site_cirs = C @ site
    los = r - site
    ln = math.sqrt(los[0] * los[0] + los[1] * los[1] + los[2] * los[2])
    sin_el = (los[0] * up[0] + los[1] * up[1] + los[2] * up[2]) / ln
    el = math.degrees(math.asin(min(1.0, max(-1.0, sin_el))))
    h = RATE_STEP_S
    q, w = _reference(
        _target_triad(r, v, site_cirs, C, 0.0), _target_triad(r, v, site_cirs, C, h),
        _target_triad(r, v, site_cirs, C, -h), pp,
    )  # fmt: skip
    return q, w, el
