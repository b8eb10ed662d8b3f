"""Low-precision Sun and Moon positions (geocentric, equatorial, metres).

Sun: Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed., Algorithm 29
(~0.01 deg, 1950-2050). Moon: Vallado Algorithm 31 (Astronomical Almanac low-precision
formulae, ~0.3 deg in longitude, ~0.2 deg in latitude). Both are referred to the mean equator
and equinox of date; the difference to J2000 (precession, ~0.014 deg per year since 2000) is
below their own accuracy for the directions an exclusion-angle check needs. Both are compiled
(numba): the closed loop evaluates them every simulated second.

>>> import numpy as np
>>> s = sun_position_i(2451545.0)  # 2000-01-01T12:00
>>> round(float(np.degrees(np.arctan2(s[1], s[0]))) % 360, 1)  # RA of the Sun
281.3
"""

from __future__ import annotations

import numpy as np

from citlalli.jit import njit
from citlalli.sim.constants import AU_M, R_EARTH_M
from citlalli.timeutil import JD_J2000


@njit(cache=True)
def _centuries(jd: float) -> float:
    return (jd - JD_J2000) / 36525.0


@njit(cache=True)
def sun_position_i(jd: float) -> np.ndarray:
    """Sun position from the Earth's centre, inertial frame ``i``, metres."""
    t = _centuries(jd)
    lam_m = 280.460 + 36000.771 * t
    m = np.radians(357.5291092 + 35999.05034 * t)
    lam = np.radians(lam_m + 1.914666471 * np.sin(m) + 0.019994643 * np.sin(2 * m))
    r_au = 1.000140612 - 0.016708617 * np.cos(m) - 0.000139589 * np.cos(2 * m)
    eps = np.radians(23.439291 - 0.0130042 * t)
    return (
        r_au * AU_M * np.array([np.cos(lam), np.cos(eps) * np.sin(lam), np.sin(eps) * np.sin(lam)])
    )


@njit(cache=True)
def moon_position_i(jd: float) -> np.ndarray:
    """Moon position from the Earth's centre, inertial frame ``i``, metres."""
    t = _centuries(jd)

    def s(a: float, b: float) -> float:
        return np.sin(np.radians(a + b * t))

    def c(a: float, b: float) -> float:
        return np.cos(np.radians(a + b * t))

    lam = (
        218.32
        + 481267.8813 * t
        + 6.29 * s(134.9, 477198.85)
        - 1.27 * s(259.2, -413335.38)
        + 0.66 * s(235.7, 890534.23)
        + 0.21 * s(269.9, 954397.70)
        - 0.19 * s(357.5, 35999.05)
        - 0.11 * s(186.6, 966404.05)
    )
    phi = (
        5.13 * s(93.3, 483202.03)
        + 0.28 * s(228.2, 960400.87)
        - 0.28 * s(318.3, 6003.18)
        - 0.17 * s(217.6, -407332.20)
    )
    parallax = (
        0.9508
        + 0.0518 * c(134.9, 477198.85)
        + 0.0095 * c(259.2, -413335.38)
        + 0.0078 * c(235.7, 890534.23)
        + 0.0028 * c(269.9, 954397.70)
    )
    eps = np.radians(23.439291 - 0.0130042 * t)
    lam, phi = np.radians(lam), np.radians(phi)
    r = R_EARTH_M / np.sin(np.radians(parallax))
    return r * np.array(
        [
            np.cos(phi) * np.cos(lam),
            np.cos(eps) * np.cos(phi) * np.sin(lam) - np.sin(eps) * np.sin(phi),
            np.sin(eps) * np.cos(phi) * np.sin(lam) + np.cos(eps) * np.sin(phi),
        ]
    )
