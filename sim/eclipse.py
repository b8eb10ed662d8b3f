"""Earth shadow: the fraction of the solar disc a spacecraft sees.

Conical model: Montenbruck & Gill, *Satellite Orbits* (2000), sec. 3.4.2, eqs. 3.85-3.89
(apparent radii of Sun and Earth and their separation give umbra, penumbra and annular
phases). Cylindrical model: shadow where the spacecraft is behind the Earth within one
Earth radius of the Sun-Earth line (Vallado Algorithm 34, without penumbra).

>>> import numpy as np
>>> sun = np.array([1.496e11, 0.0, 0.0])
>>> illumination_fraction(np.array([-7.0e6, 0.0, 0.0]), sun)
0.0
>>> illumination_fraction(np.array([7.0e6, 0.0, 0.0]), sun)
1.0
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.errors import check_choice
from citlalli.jit import njit
from citlalli.sim.constants import R_EARTH_M, R_SUN_M

SHADOW_MODELS = ("conical", "cylindrical")


def illumination_fraction(
    r_sat_i: np.ndarray, r_sun_i: np.ndarray, model: str = "conical"
) -> float:
    """Fraction of the Sun's light reaching the spacecraft (1 sunlit, 0 umbra).

    Parameters
    ----------
    r_sat_i, r_sun_i
        Geocentric positions of the spacecraft and the Sun, frame ``i``, metres.
    model
        ``"conical"`` (umbra and penumbra) or ``"cylindrical"`` (0 or 1).
    """
    check_choice("shadow_model", model, SHADOW_MODELS)
    return illumination(
        np.asarray(r_sat_i, dtype=float), np.asarray(r_sun_i, dtype=float), model == "conical"
    )


@njit(cache=True)
def illumination(r: np.ndarray, r_sun: np.ndarray, conical: bool) -> float:
    """:func:`illumination_fraction`, compiled (the closed loop calls it every second)."""
    if not conical:
        un = math.sqrt(r_sun[0] ** 2 + r_sun[1] ** 2 + r_sun[2] ** 2)
        u = r_sun / un
        along = r[0] * u[0] + r[1] * u[1] + r[2] * u[2]
        if along >= 0.0:
            return 1.0
        p = r - along * u
        perp = math.sqrt(p[0] ** 2 + p[1] ** 2 + p[2] ** 2)
        return 0.0 if perp < R_EARTH_M else 1.0
    d = r_sun - r
    dn = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    rn = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    a = math.asin(min(1.0, R_SUN_M / dn))  # apparent radius of the Sun
    b = math.asin(min(1.0, R_EARTH_M / rn))  # apparent radius of the Earth
    c = math.acos(max(-1.0, min(1.0, -(r[0] * d[0] + r[1] * d[1] + r[2] * d[2]) / (rn * dn))))
    if c >= a + b:
        return 1.0
    if c <= b - a:
        return 0.0
    if c < a - b:  # annular: Earth wholly inside the solar disc
        return 1.0 - (b * b) / (a * a)
    x = (c * c + a * a - b * b) / (2.0 * c)
    y = math.sqrt(max(0.0, a * a - x * x))
    area = (
        a * a * math.acos(max(-1.0, min(1.0, x / a)))
        + b * b * math.acos(max(-1.0, min(1.0, (c - x) / b)))
        - c * y
    )
    return 1.0 - area / (math.pi * a * a)
