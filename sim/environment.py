"""The space environment at the spacecraft: atmospheric density and the geomagnetic field.

Density: the exponential atmosphere of Vallado, *Fundamentals of Astrodynamics and
Applications*, 4th ed., Table 8-4 (piecewise scale heights, CIRA-72 based), valid 0-1000+ km.
Magnetic field: a tilted dipole from the first-degree IGRF-14 coefficients for 2025
(g10, g11, h11), B = (R_E / r)^3 [3 (m . r_hat) r_hat - m] in the Earth-fixed frame, with
m = (g11, h11, g10) (Wertz, *Spacecraft Attitude Determination and Control*, 1978, App. H).
The Earth-fixed frame is the ITRS of :mod:`.frames` (ERA and precession-nutation).

>>> round(atmosphere_density_kg_m3(500e3) * 1e13, 2)
6.97
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.jit import njit
from citlalli.qkernels import dot, mtv, mv
from citlalli.sim.constants import R_EARTH_M
from citlalli.sim.frames import itrs_from_gcrs

# base altitude km, base density kg/m^3, scale height km (Vallado Table 8-4)
ATMOSPHERE = np.array(
    [
        (0, 1.225, 7.249),
        (25, 3.899e-2, 6.349),
        (30, 1.774e-2, 6.682),
        (40, 3.972e-3, 7.554),
        (50, 1.057e-3, 8.382),
        (60, 3.206e-4, 7.714),
        (70, 8.770e-5, 6.549),
        (80, 1.905e-5, 5.799),
        (90, 3.396e-6, 5.382),
        (100, 5.297e-7, 5.877),
        (110, 9.661e-8, 7.263),
        (120, 2.438e-8, 9.473),
        (130, 8.484e-9, 12.636),
        (140, 3.845e-9, 16.149),
        (150, 2.070e-9, 22.523),
        (180, 5.464e-10, 29.740),
        (200, 2.789e-10, 37.105),
        (250, 7.248e-11, 45.546),
        (300, 2.418e-11, 53.628),
        (350, 9.518e-12, 53.298),
        (400, 3.725e-12, 58.515),
        (450, 1.585e-12, 60.828),
        (500, 6.967e-13, 63.822),
        (600, 1.454e-13, 71.835),
        (700, 3.614e-14, 88.667),
        (800, 1.170e-14, 124.64),
        (900, 5.245e-15, 181.05),
        (1000, 3.019e-15, 268.00),
    ]
)

#: IGRF-14 first-degree Gauss coefficients for 2025.0, nT.
IGRF_G10_NT = -29350.0
IGRF_G11_NT = -1410.3
IGRF_H11_NT = 4545.5


def atmosphere_density_kg_m3(altitude_m: float) -> float:
    """Density of the exponential atmosphere at a geometric altitude (m above R_E)."""
    return density_from_table(float(altitude_m), ATMOSPHERE)


@njit(cache=True)
def density_from_table(altitude_m: float, table: np.ndarray) -> float:
    """The exponential atmosphere of ``table`` rows ``(base km, density, scale height km)``."""
    h_km = max(0.0, altitude_m / 1e3)
    k = np.searchsorted(table[:, 0], h_km, side="right") - 1
    h0, rho0, scale = table[k, 0], table[k, 1], table[k, 2]
    return rho0 * math.exp(-(h_km - h0) / scale)


def magnetic_field_i(r_i: np.ndarray, jd: float) -> np.ndarray:
    """Tilted-dipole geomagnetic field at geocentric position ``r_i`` (m, ``i``) at UTC Julian
    date ``jd``, frame ``i``, tesla (the Earth-fixed frame of :func:`~.frames.itrs_from_gcrs`)."""
    return dipole_field_i(np.asarray(r_i, dtype=float), itrs_from_gcrs(jd))


_DIPOLE_T = np.array([IGRF_G11_NT, IGRF_H11_NT, IGRF_G10_NT]) * 1e-9


@njit(cache=True)
def dipole_field_i(r_i: np.ndarray, R_ti: np.ndarray) -> np.ndarray:
    """The dipole field at ``r_i`` (m, ``i``), the Earth-fixed frame being ``R_ti`` (``i`` ->
    ITRS, 3x3)."""
    r_ie = np.ascontiguousarray(R_ti.T)  # Earth-fixed -> i
    r_e = mtv(r_ie, r_i)
    rn = math.sqrt(r_e[0] ** 2 + r_e[1] ** 2 + r_e[2] ** 2)
    u = r_e / rn
    m = _DIPOLE_T
    b_e = (R_EARTH_M / rn) ** 3 * (3.0 * dot(m, u) * u - m)
    return mv(r_ie, b_e)
