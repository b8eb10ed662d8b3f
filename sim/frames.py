"""The inertial frame ``i`` (GCRS) and the frames it is turned into: the Earth-fixed ITRS and
SGP4's TEME.

``i`` is the Geocentric Celestial Reference System: origin at the Earth's centre, axes those of
the ICRS (the star catalogue's), no rotation. The Earth-fixed frame is the ITRS, reached by the
IAU 2006/2000A CIO-based transformation of the IERS Conventions (2010), ch. 5, eq. 5.1:

    r_itrs = W(xp, yp) R3(ERA) C(X, Y, s) r_gcrs

with ``C`` the celestial-to-intermediate matrix (precession-nutation, ERFA ``c2i06a``), ERA the
Earth rotation angle of UT1 (IERS eq. 5.15, ERFA ``era00``) and ``W`` polar motion (ERFA
``pom00``; the TIO locator s' is ~47 uas/century and included). UT1 - UTC and the pole
coordinates ``xp``, ``yp`` are inputs, 0 by default (:mod:`.timescales`; |xp|, |yp| < 0.6",
i.e. < 20 m at the surface). SGP4's TEME (true equator, mean equinox of date) is turned to
GCRS through the Earth-fixed frame as Vallado et al. (AIAA 2006-6753) define it:
``r_pef = R3(GMST82) r_teme`` and ``r_pef = R3(ERA) C r_gcrs`` (polar motion and UT1 - UTC
cancel), so ``r_teme = R3(ERA - GMST82) C r_gcrs``. Velocities turn with the same matrices
(TEME and CIRS turn from GCRS at < 1e-11 rad/s: < 1e-4 m/s in LEO).

>>> import numpy as np
>>> M = itrs_from_gcrs(2451545.0)
>>> bool(np.allclose(M @ M.T, np.eye(3)))
True
"""

from __future__ import annotations

import math

import erfa
import numpy as np

from citlalli.jit import njit
from citlalli.sim.timescales import tt_jd, ut1_jd
from citlalli.timeutil import JD_J2000

ARCSEC = math.pi / 648000.0
#: d(ERA)/dt, rad per SI second of UT1 (IERS Conventions 2010, eq. 5.15: 1.00273781191135448
#: turns per UT1 day).
ERA_RATE_RAD_S = 2.0 * math.pi * 1.00273781191135448 / 86400.0


def cirs_from_gcrs(jd_utc: float | np.ndarray) -> np.ndarray:
    """The celestial-to-intermediate matrix ``C`` (GCRS -> CIRS, IAU 2006/2000A, ERFA
    ``c2i06a``) at UTC Julian date ``jd_utc``; (..., 3, 3)."""
    return erfa.c2i06a(*tt_jd(jd_utc))


def itrs_from_gcrs(
    jd_utc: float | np.ndarray, dut1_s: float = 0.0, xp_arcsec: float = 0.0, yp_arcsec: float = 0.0
) -> np.ndarray:
    """``R_itrs_i``: GCRS -> ITRS at UTC Julian date ``jd_utc`` with UT1 - UTC ``dut1_s`` (s)
    and polar motion ``xp_arcsec``, ``yp_arcsec`` (module docstring; ERFA ``c2t06a``)."""
    return erfa.c2t06a(
        *tt_jd(jd_utc), *ut1_jd(jd_utc, dut1_s), xp_arcsec * ARCSEC, yp_arcsec * ARCSEC
    )


def teme_from_gcrs(jd_utc: float | np.ndarray) -> np.ndarray:
    """``R_teme_i``: GCRS -> SGP4's TEME at UTC Julian date ``jd_utc``, ``R3(ERA - GMST82) C``
    (module docstring)."""
    ut1 = ut1_jd(jd_utc)
    angle = erfa.era00(*ut1) - erfa.gmst82(*ut1)
    return erfa.rz(angle, cirs_from_gcrs(jd_utc))


def gcrs_from_teme(jd_utc: float | np.ndarray) -> np.ndarray:
    """``R_i_teme``: SGP4's TEME -> GCRS (the transpose of :func:`teme_from_gcrs`)."""
    return np.swapaxes(teme_from_gcrs(jd_utc), -1, -2)


@njit(cache=True)
def era_rad(jd_ut1: float) -> float:
    """The Earth rotation angle (rad, in [0, 2 pi)) at UT1 Julian date ``jd_ut1``, IERS
    Conventions (2010) eq. 5.15 (ERFA ``era00``; one float64 date resolves ~40 us, 3 mas)."""
    d = jd_ut1 - JD_J2000
    f = d % 1.0
    turns = f + 0.7790572732640 + 0.00273781191135448 * d
    return 2.0 * math.pi * (turns % 1.0)


@njit(cache=True)
def itrs_from_cirs(era: float) -> np.ndarray:
    """``R3(era)``: CIRS -> TIRS (the ITRS without polar motion)."""
    c, s = math.cos(era), math.sin(era)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def geodetic_to_itrs(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    """A site's Earth-fixed (ITRS) position, m, from WGS-84 geodetic latitude, longitude and
    height (ERFA ``gd2gc``)."""
    return erfa.gd2gc(1, math.radians(lon_deg), math.radians(lat_deg), alt_m)


def site_position_i(
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    jd_utc: float,
    dut1_s: float = 0.0,
    xp_arcsec: float = 0.0,
    yp_arcsec: float = 0.0,
) -> np.ndarray:
    """A ground site's geocentric position in ``i`` (GCRS), m, at UTC Julian date ``jd_utc``
    (WGS-84 geodetic coordinates; the Earth orientation inputs as :func:`itrs_from_gcrs`)."""
    R = itrs_from_gcrs(jd_utc, dut1_s, xp_arcsec, yp_arcsec)
    return R.T @ geodetic_to_itrs(lat_deg, lon_deg, alt_m)


#: WGS-84's equatorial radius (m) and flattening (ERFA ``eform(1)``).
WGS84_A_M, WGS84_F = 6378137.0, 1.0 / 298.257223563


@njit(cache=True)
def geodetic_height_m(r_e: np.ndarray) -> float:
    """The height (m) above the WGS-84 ellipsoid of the Earth-fixed position ``r_e`` (m):
    the geodetic latitude by fixed-point iteration of ``tan lat = (z + e^2 N sin lat) / p``
    (Bowring's form, 1976; six steps reach < 1e-12 rad from the ground to GEO), then
    ``h = p cos lat + z sin lat - a sqrt(1 - e^2 sin^2 lat)``, well posed at the poles
    (ERFA ``gc2gd`` is the reference, tests/test_atmosphere.py)."""
    e2 = WGS84_F * (2.0 - WGS84_F)
    x, y, z = r_e[0], r_e[1], r_e[2]
    p = math.sqrt(x * x + y * y)
    lat = math.atan2(z, p * (1.0 - e2))
    for _ in range(6):
        s = math.sin(lat)
        n = WGS84_A_M / math.sqrt(1.0 - e2 * s * s)
        lat = math.atan2(z + e2 * n * s, p)
    s, c = math.sin(lat), math.cos(lat)
    return p * c + z * s - WGS84_A_M * math.sqrt(1.0 - e2 * s * s)
