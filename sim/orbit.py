"""Orbit propagation: Keplerian elements with J2 secular drift, or a TLE through SGP4.

Kepler + J2: the mean elements drift at the first-order secular rates of the node, the
argument of perigee and the mean anomaly (Vallado, *Fundamentals of Astrodynamics and
Applications*, 4th ed., eqs. 9-41, 9-42 and 9-43); Kepler's equation is solved by Newton
iteration and the position follows from the perifocal frame (Vallado Algorithm 10, COE2RV).
TLE: the ``sgp4`` package (Vallado et al., "Revisiting Spacetrack Report #3", AIAA 2006-6753);
its TEME state is turned to ``i`` (GCRS) by :func:`citlalli.sim.frames.gcrs_from_teme` (0.15-0.4 deg
of precession-nutation in 2025-2028), interpolated hourly (:func:`~.ephemeris.sky_row`). Kepler
elements are referred to ``i`` (J2000 / ICRS axes): RAAN from the ICRS X axis, inclination to
its XY plane.

>>> orbit = KeplerOrbit(KeplerElements(altitude_km=500.0, inclination_deg=97.4))
>>> r, v = orbit.state_i(0.0)
>>> round(float(np.linalg.norm(r)) / 1e3 - 6378.137, 3)
500.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from citlalli.bounds import Range, bounded, check_bounds
from citlalli.errors import ConfigError, check_finite_fields
from citlalli.jit import njit
from citlalli.qkernels import cross, mv
from citlalli.sim.constants import J2_EARTH, MU_EARTH_M3_S2, R_EARTH_M
from citlalli.sim.ephemeris import SKY_TEME, sky_row
from citlalli.timeutil import julian_date


class Orbit(Protocol):
    """Anything that gives the spacecraft's geocentric position and velocity."""

    def state_i(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (m) and velocity (m/s) in frame ``i`` at ``t`` s after the epoch."""
        ...


@dataclass(frozen=True)
class KeplerElements:
    """Mean Keplerian elements at the epoch.

    Give either ``semi_major_axis_km`` or ``altitude_km`` (above the equatorial radius).
    """

    # Scenario files: angles within a turn either way; sizes within the Moon's distance (a
    # float overflows).
    altitude_km: float | None = bounded(500.0, scenario=Range(100.0, 4e5))
    semi_major_axis_km: float | None = bounded(None, scenario=Range(0.0, 4e5, lo_open=True))
    eccentricity: float = bounded(0.0, 0.0, 1.0, hi_open=True)
    inclination_deg: float = bounded(97.4, 0.0, 180.0)
    raan_deg: float = bounded(0.0, scenario=Range(-360.0, 360.0))
    arg_perigee_deg: float = bounded(0.0, scenario=Range(-360.0, 360.0))
    mean_anomaly_deg: float = bounded(0.0, scenario=Range(-360.0, 360.0))
    j2: bool = True

    @property
    def a_m(self) -> float:
        if self.semi_major_axis_km is not None:
            return self.semi_major_axis_km * 1e3
        assert self.altitude_km is not None
        return R_EARTH_M + self.altitude_km * 1e3

    def __post_init__(self) -> None:
        check_finite_fields(self, "orbit")
        if self.semi_major_axis_km is None and self.altitude_km is None:
            raise ConfigError("orbit.altitude_km", None, "a number, or give semi_major_axis_km")
        check_bounds(self, "orbit")
        rp_km = self.a_m * (1.0 - self.eccentricity) / 1e3
        if rp_km < R_EARTH_M / 1e3 + 100.0:
            field = "orbit.semi_major_axis_km" if self.semi_major_axis_km else "orbit.altitude_km"
            raise ConfigError(
                field,
                self.semi_major_axis_km or self.altitude_km,
                "a perigee above 100 km altitude",
            )


class KeplerOrbit:
    """Two-body orbit with first-order J2 secular drift of the mean elements."""

    def __init__(self, elements: KeplerElements):
        self.elements = el = elements
        a, e, i = el.a_m, el.eccentricity, math.radians(el.inclination_deg)
        n = math.sqrt(MU_EARTH_M3_S2 / a**3)
        p = a * (1.0 - e * e)
        k = 1.5 * J2_EARTH * (R_EARTH_M / p) ** 2 * n if el.j2 else 0.0
        self._a, self._e, self._i = a, e, i
        self._n0 = n
        self.raan_rate = -k * math.cos(i)
        self.argp_rate = 0.5 * k * (5.0 * math.cos(i) ** 2 - 1.0)
        self.mean_motion = n + 0.5 * k * math.sqrt(1.0 - e * e) * (3.0 * math.cos(i) ** 2 - 1.0)
        self._raan0 = math.radians(el.raan_deg)
        self._argp0 = math.radians(el.arg_perigee_deg)
        self._m0 = math.radians(el.mean_anomaly_deg)

    @property
    def period_s(self) -> float:
        """Anomalistic period, seconds."""
        return 2.0 * math.pi / self.mean_motion

    def state_i(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return kepler_state(float(t), self.params)

    @property
    def params(self) -> np.ndarray:
        """What :func:`kepler_state` takes."""
        return np.array(
            [self._a, self._e, self._i, self._m0, self.mean_motion, self._n0, self._raan0,
             self.raan_rate, self._argp0, self.argp_rate]
        )  # fmt: skip


@njit(cache=True)
def kepler_state(t: float, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity (m, m/s, ``i``) at ``t`` (s) of the orbit with parameters ``p``
    (:attr:`KeplerOrbit.params`); compiled: the closed loop calls it every simulated second."""
    a, e, i, m0, mean_motion, n0, raan0, raan_rate, argp0, argp_rate = (
        p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9]
    )  # fmt: skip
    m = m0 + mean_motion * t
    big_e = m if e < 0.8 else math.pi
    for _ in range(20):
        f = big_e - e * math.sin(big_e) - m
        step = f / (1.0 - e * math.cos(big_e))
        big_e -= step
        if abs(step) < 1e-14:
            break
    ce, se = math.cos(big_e), math.sin(big_e)
    sq = math.sqrt(1.0 - e * e)
    r_norm = a * (1.0 - e * ce)
    r_pf = np.array([a * (ce - e), a * sq * se, 0.0])
    # d r_pf / dt at the drifting mean motion (so v is exactly the derivative of r).
    v_pf = mean_motion / n0 * math.sqrt(MU_EARTH_M3_S2 * a) / r_norm * np.array([-se, sq * ce, 0.0])
    rot = _perifocal_to_i(raan0 + raan_rate * t, i, argp0 + argp_rate * t)
    # The drift of the node and perigee moves the frame: add its velocity term.
    w_frame = np.array([0.0, 0.0, raan_rate]) + argp_rate * rot[:, 2]
    r = mv(rot, r_pf)
    v = mv(rot, v_pf) + cross(w_frame, r)
    return r, v


@njit(cache=True)
def _perifocal_to_i(raan: float, inc: float, argp: float) -> np.ndarray:
    co, so = math.cos(raan), math.sin(raan)
    ci, si = math.cos(inc), math.sin(inc)
    cw, sw = math.cos(argp), math.sin(argp)
    return np.array(
        [
            [co * cw - so * sw * ci, -co * sw - so * cw * ci, so * si],
            [so * cw + co * sw * ci, -so * sw + co * cw * ci, -co * si],
            [sw * si, cw * si, ci],
        ]
    )


class TLEOrbit:
    """SGP4 propagation of a two-line element set, from the scenario's epoch; states in ``i``
    (GCRS; the module docstring)."""

    def __init__(self, line1: str, line2: str, epoch_utc: str):
        from sgp4.api import Satrec

        try:
            self._sat = Satrec.twoline2rv(line1.strip(), line2.strip())
        except Exception as exc:  # sgp4 raises bare ValueErrors with terse text
            raise ConfigError(
                "orbit.tle", [line1, line2], f"a valid two-line element set ({exc})"
            ) from None
        jd = julian_date(epoch_utc)
        self._jd0 = math.floor(jd - 0.5) + 0.5
        self._fr0 = jd - self._jd0
        err, _, _ = self._sat.sgp4(self._jd0, self._fr0)
        if err != 0:
            raise ConfigError(
                "orbit.tle", [line1, line2], f"a TLE SGP4 can propagate (error {err})"
            )

    def state_i(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        err, r_km, v_km_s = self._sat.sgp4(self._jd0, self._fr0 + t / 86400.0)
        if err != 0:
            raise RuntimeError(f"SGP4 failed at t = {t} s with error code {err} (decayed orbit?)")
        R = sky_row(self._jd0 + self._fr0 + t / 86400.0)[SKY_TEME : SKY_TEME + 9].reshape(3, 3)
        return R.T @ (np.asarray(r_km) * 1e3), R.T @ (np.asarray(v_km_s) * 1e3)
