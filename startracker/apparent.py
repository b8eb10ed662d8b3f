"""Apparent places: where a star camera moving with the observer sees catalogue stars.

A star's catalogue direction ``u`` (unit vector in ``i``: ICRS axes, proper motion already
applied for the date, :mod:`.catalog`) is displaced towards the observer's velocity ``v`` (its
velocity relative to the solar-system barycentre: the Earth's ~30 km/s plus the spacecraft's
geocentric ~7.5 km/s in LEO) by stellar aberration, in its relativistic form (ERFA ``ab``:
the Explanatory Supplement to the Astronomical Almanac, 3rd ed., 2013, eq. 7.40, with the Sun's
gravitational-potential term of Klioner 2003, eq. 7; the observer's distance from the Sun is
taken as 1 au, which changes that term by < 1e-9 of the aberration):

    p = (bm1 u + (1 + u.V / (1 + bm1)) V) / (1 + u.V),    V = v / c,  bm1 = sqrt(1 - |V|^2)

normalized. The displacement is ``|V| sin(theta)``, theta from the apex: up to 20.5" (annual) +
5.2" (LEO orbital). Neglected (docs/conventions.md): annual parallax (< 0.77", Proxima; < 0.1"
for all but ~50 Hipparcos stars; geocentric or orbital parallax < 1e-5"), light deflection by
the Sun (4.07 mas cot(psi / 2) at angle psi from the Sun: 0.010" at 45 deg, 0.046" at 10 deg)
and by the planets (< 0.001" away from their limbs), and the finite exposure (aberration
changes by < 0.001" in a second). For the Sun the same formula with the same velocity holds
(it barely moves about the barycentre in its 8.3 min light time); the Moon, which moves with
the Earth, is aberrated by the spacecraft's geocentric velocity alone (its apparent geocentric
place is its geometric one to < 0.8": :mod:`citlalli.sim.ephemeris`).

>>> import numpy as np
>>> u = np.array([[1.0, 0.0, 0.0]])
>>> a = apparent_directions(u, [0.0, 30e3, 0.0])  # 90 deg from the apex
>>> round(float(np.degrees(np.arctan2(a[0, 1], a[0, 0])) * 3600.0), 2)
20.64
"""

from __future__ import annotations

import erfa
import numpy as np

#: Speed of light, m/s.
C_M_S = 299792458.0


def _velocity_c(v_m_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    V = np.asarray(v_m_s, dtype=float) / C_M_S
    if V.shape[-1:] != (3,) or not np.all(np.isfinite(V)) or np.any(np.sum(V * V, -1) >= 1e-6):
        raise ValueError(
            f"observer velocity {np.asarray(v_m_s).tolist()} m/s: 3 finite numbers below 300 km/s"
        )
    return V, np.sqrt(1.0 - np.sum(V * V, -1))


def apparent_directions(u_i: np.ndarray, v_obs_m_s: np.ndarray) -> np.ndarray:
    """Apparent unit vectors (``i`` axes) of catalogue unit vectors ``u_i`` (n, 3) seen by an
    observer moving at ``v_obs_m_s`` (m/s, barycentric, ``i`` axes; module docstring)."""
    V, bm1 = _velocity_c(v_obs_m_s)
    u = np.asarray(u_i, dtype=float)
    return erfa.ab(u / np.linalg.norm(u, axis=-1, keepdims=True), V, 1.0, bm1)


def catalog_directions(a_i: np.ndarray, v_obs_m_s: np.ndarray) -> np.ndarray:
    """The inverse of :func:`apparent_directions`: catalogue unit vectors whose apparent places
    are ``a_i`` (n, 3) for an observer at velocity ``v_obs_m_s``. Fixed-point iteration (each
    pass shrinks the error by ~|V| = 1e-4: three reach 1e-16 rad)."""
    a = np.asarray(a_i, dtype=float)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    u = a.copy()
    for _ in range(4):
        u = u + (a - apparent_directions(u, v_obs_m_s))
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return u


def observer_velocity_i(v_earth_bcrs_m_s: np.ndarray, v_i_m_s: np.ndarray) -> np.ndarray:
    """The observer's barycentric velocity (m/s, ``i`` axes): the Earth's barycentric velocity
    plus the spacecraft's geocentric one (their relativistic composition differs by ~|v|^2 / c^2
    of a velocity: < 1e-8 m/s of aberration, nothing)."""
    return np.asarray(v_earth_bcrs_m_s, dtype=float) + np.asarray(v_i_m_s, dtype=float)
