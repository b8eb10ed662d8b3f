"""Reference attitudes and rates of the pointing modes a CubeSat flies: nadir (LVLH), Sun and
ground-target tracking, as pure functions of time and the orbit state.

Each mode names two body axes: a *primary* one pointed exactly at a direction in ``i`` and a
*secondary* one brought as close as it can be to a second direction (the constraint): the
TRIAD construction (Markley and Crassidis 2014, sec. 5.1.1), ``R_ib = T_i T_b^T`` with the
triads ``[p, n, p x n]``, ``n = normalize(p x s)``. The same triad in the three modes:

* ``nadir``: primary to nadir (``-r``), secondary towards the velocity: the LVLH frame of
  Basilisk's hillPoint / 42's "LVLH" (Wertz 1978, sec. 2.3). Its rate is fed forward:
  ``w_i = (r x v) / |r|^2`` for two-body motion, about the orbit normal (exact for a Kepler
  orbit: h is fixed and the radius turns at the true-anomaly rate).
* ``sun``: primary (e.g. the panels' normal) to the Sun seen from the spacecraft, secondary
  towards the orbit normal, the celestial north or nadir (``constraint``), as sunSafePoint.
* ``target``: primary (the payload's or the camera's boresight) along the line of sight to a
  ground site (WGS-84 geodetic latitude, longitude, height; as
  :func:`~citlalli.sim.frames.site_position_i`),
  secondary towards the velocity, while the site is at or above ``min_elevation_deg`` (its
  elevation from the site's geodetic horizon); below it the reference is flagged not tracking
  and the caller holds the last tracking attitude at zero rate (the pure function keeps no
  state), as locationPointing does.

Rates of the ``sun`` and ``target`` modes (``w_b``, rad/s, of the reference relative to ``i``,
in the reference's body axes) are
``w = 1/2 sum_k t_k x dt_k/dt`` over the inertial triad's unit vectors (exact for an orthonormal
frame), the derivatives by a central difference of +-1 s over the two-body motion
(``r(t +- h) = r +- h v + h^2 a / 2``, ``a = -mu r / |r|^3``), the Sun fixed (its 2e-7 rad/s
apparent motion neglected) and the site turning with the Earth at the ERA's rate:
error ~ h^2 w^3 < 1e-9 rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citlalli.errors import ConfigError, check_choice, check_range
from citlalli.rotations import matrix_to_quat, quat_canonical
from citlalli.sim.constants import MU_EARTH_M3_S2
from citlalli.sim.frames import (
    ERA_RATE_RAD_S,
    cirs_from_gcrs,
    geodetic_to_itrs,
    itrs_from_cirs,
    itrs_from_gcrs,
)
from citlalli.timeutil import julian_date

POINTING_MODES = ("nadir", "sun", "target")
SUN_CONSTRAINTS = ("orbit_normal", "north", "nadir")
#: The central difference's half step, s (module docstring).
RATE_STEP_S = 1.0


def _axis(v, where: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0:
        raise ConfigError(where, list(np.atleast_1d(v)), "a nonzero body axis [x, y, z]")
    return a / np.linalg.norm(a)


def _two_axes(primary_b, secondary_b, where: str) -> tuple[np.ndarray, np.ndarray]:
    p, s = (
        _axis(primary_b, f"{where}.primary_axis_b"),
        _axis(secondary_b, f"{where}.secondary_axis_b"),
    )
    if np.linalg.norm(np.cross(p, s)) < 1e-6:
        raise ConfigError(
            f"{where}.secondary_axis_b", list(secondary_b), "not parallel to the primary axis"
        )
    return p, s


@dataclass(frozen=True)
class NadirPointing:
    """``mode = "nadir"``: ``primary_axis_b`` to nadir, ``secondary_axis_b`` towards the
    velocity (unit-free body axes)."""

    primary_axis_b: tuple[float, float, float] = (0.0, 0.0, 1.0)
    secondary_axis_b: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _two_axes(self.primary_axis_b, self.secondary_axis_b, "timeline.nadir")


@dataclass(frozen=True)
class SunPointing:
    """``mode = "sun"``: ``primary_axis_b`` (e.g. the panels' normal) to the Sun,
    ``secondary_axis_b`` towards ``constraint`` (one of :data:`SUN_CONSTRAINTS`)."""

    primary_axis_b: tuple[float, float, float] = (0.0, 0.0, 1.0)
    secondary_axis_b: tuple[float, float, float] = (1.0, 0.0, 0.0)
    constraint: str = "orbit_normal"

    def __post_init__(self) -> None:
        _two_axes(self.primary_axis_b, self.secondary_axis_b, "timeline.sun")
        check_choice("timeline.sun.constraint", self.constraint, SUN_CONSTRAINTS)


@dataclass(frozen=True)
class TargetPointing:
    """``mode = "target"``: ``primary_axis_b`` at a ground site (WGS-84 ``lat_deg``,
    ``lon_deg``, ``alt_m``) while it is at or above ``min_elevation_deg``; ``secondary_axis_b``
    towards the velocity. ``epoch_utc`` is the scenario's (``t`` counts from it); ``dut1_s``
    UT1 - UTC (s)."""

    lat_deg: float
    lon_deg: float
    epoch_utc: str
    alt_m: float = 0.0
    min_elevation_deg: float = 10.0
    primary_axis_b: tuple[float, float, float] = (0.0, 0.0, 1.0)
    secondary_axis_b: tuple[float, float, float] = (1.0, 0.0, 0.0)
    dut1_s: float = 0.0

    def __post_init__(self) -> None:
        check_range("timeline.lat_deg", self.lat_deg, -90.0, 90.0)
        check_range("timeline.lon_deg", self.lon_deg, -180.0, 360.0)
        check_range("timeline.alt_m", self.alt_m, -500.0, 9000.0)
        check_range("timeline.min_elevation_deg", self.min_elevation_deg, -90.0, 90.0)
        check_range("timeline.dut1_s", self.dut1_s, -0.9, 0.9)
        julian_date(self.epoch_utc)
        _two_axes(self.primary_axis_b, self.secondary_axis_b, "timeline.target")


@dataclass(frozen=True)
class Reference:
    """A reference attitude ``q_ib`` (scalar first, ``w >= 0``) and rate ``w_b`` (rad/s, of the
    reference relative to ``i``, in its body axes). ``tracking`` is False for a target below
    its minimum elevation (``elevation_deg``; NaN for the other modes)."""

    q_ib: np.ndarray
    w_b: np.ndarray
    tracking: bool = True
    elevation_deg: float = math.nan


def triad_attitude(p_b, s_b, p_i, s_i) -> np.ndarray:
    """``R_ib`` taking body axis ``p_b`` exactly to ``p_i`` and ``s_b`` as close as it can be to
    ``s_i`` (module docstring)."""
    return _triad(p_i, s_i) @ _triad(p_b, s_b).T


def _triad(p, s) -> np.ndarray:
    p = np.asarray(p, dtype=float) / np.linalg.norm(p)
    n = np.cross(p, s)
    nn = np.linalg.norm(n)
    if nn < 1e-12:
        raise ValueError("the two directions of a pointing reference are parallel")
    n = n / nn
    return np.column_stack([p, n, np.cross(p, n)])


def _rate_i(triad_at) -> np.ndarray:
    """``1/2 sum_k t_k x dt_k/dt`` of the triad function of the time offset (s)."""
    h = RATE_STEP_S
    T0, Tp, Tm = triad_at(0.0), triad_at(h), triad_at(-h)
    dT = (Tp - Tm) / (2.0 * h)
    return 0.5 * sum(np.cross(T0[:, k], dT[:, k]) for k in range(3))


def _kepler_step(r, v, dt: float) -> tuple[np.ndarray, np.ndarray]:
    a = -MU_EARTH_M3_S2 * r / np.linalg.norm(r) ** 3
    return r + dt * v + 0.5 * dt * dt * a, v + dt * a


def _reference(triad_i_at, p_b, s_b, **flags) -> Reference:
    T_b = _triad(p_b, s_b)
    R_ib = triad_i_at(0.0) @ T_b.T
    w_b = R_ib.T @ _rate_i(triad_i_at)
    return Reference(quat_canonical(matrix_to_quat(R_ib)), w_b, **flags)


def nadir_reference(t, r_i, v_i, sun_i, params: NadirPointing) -> Reference:
    """The LVLH reference at ``t`` (s) from the spacecraft's geocentric ``r_i`` (m) and ``v_i``
    (m/s) in ``i``; ``sun_i`` is not used (module docstring)."""
    r, v = np.asarray(r_i, dtype=float), np.asarray(v_i, dtype=float)
    R_ib = triad_attitude(params.primary_axis_b, params.secondary_axis_b, -r, v)
    return Reference(quat_canonical(matrix_to_quat(R_ib)), R_ib.T @ (np.cross(r, v) / (r @ r)))


def sun_reference(t, r_i, v_i, sun_i, params: SunPointing) -> Reference:
    """The Sun-pointing reference; ``sun_i`` is the Sun's geocentric position (m, ``i``)."""
    r, v, sun = (np.asarray(x, dtype=float) for x in (r_i, v_i, sun_i))

    def triad_i(dt):
        rr, vv = _kepler_step(r, v, dt)
        if params.constraint == "orbit_normal":
            s = np.cross(rr, vv)
        elif params.constraint == "north":
            s = np.array([0.0, 0.0, 1.0])
        else:
            s = -rr
        return _triad(sun - rr, s)

    return _reference(triad_i, params.primary_axis_b, params.secondary_axis_b)


def site_elevation_deg(r_i, site_i, up_i) -> float:
    """Elevation (deg) of the spacecraft at ``r_i`` above the horizon of a site at ``site_i``
    whose geodetic vertical is ``up_i`` (unit, ``i``)."""
    los = np.asarray(r_i, dtype=float) - np.asarray(site_i, dtype=float)
    return math.degrees(math.asin(float(np.clip(los @ up_i / np.linalg.norm(los), -1.0, 1.0))))


def _site_i(params: TargetPointing, jd: float) -> tuple[np.ndarray, np.ndarray]:
    R = itrs_from_gcrs(jd, params.dut1_s)
    lat, lon = math.radians(params.lat_deg), math.radians(params.lon_deg)
    up = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
    return R.T @ geodetic_to_itrs(params.lat_deg, params.lon_deg, params.alt_m), R.T @ up


def target_reference(t, r_i, v_i, sun_i, params: TargetPointing) -> Reference:
    """The ground-target reference at ``t`` s after ``params.epoch_utc``; ``sun_i`` is not used.
    ``tracking`` is False below the minimum elevation (module docstring)."""
    r, v = np.asarray(r_i, dtype=float), np.asarray(v_i, dtype=float)
    jd0 = julian_date(params.epoch_utc) + float(t) / 86400.0

    site, up = _site_i(params, jd0)
    # The site dt later: turned by the Earth's rotation about the CIP (precession-nutation and
    # polar motion move < 1e-11 rad in a second): C^T R3(-ERA rate dt) C.
    C = cirs_from_gcrs(jd0)
    site_cirs = C @ site

    def triad_i(dt):
        rr, vv = _kepler_step(r, v, dt)
        return _triad(C.T @ (itrs_from_cirs(-ERA_RATE_RAD_S * dt) @ site_cirs) - rr, vv)

    el = site_elevation_deg(r, site, up)
    return _reference(
        triad_i, params.primary_axis_b, params.secondary_axis_b,
        tracking=el >= params.min_elevation_deg, elevation_deg=el,
    )  # fmt: skip


def pointing_reference(mode: str, t, r_i, v_i, sun_i, params) -> Reference:
    """The reference of ``mode`` (one of :data:`POINTING_MODES`) with its parameters."""
    fn = {"nadir": nadir_reference, "sun": sun_reference, "target": target_reference}
    return fn[check_choice("timeline.mode", mode, POINTING_MODES)](t, r_i, v_i, sun_i, params)
