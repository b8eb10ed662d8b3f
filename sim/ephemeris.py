"""The Sun, the Moon and the Earth's barycentric velocity in the inertial frame ``i`` (GCRS),
exact from ERFA and interpolated from hourly nodes for the closed loop.

Sun: the Earth's heliocentric position from ERFA ``epv00`` (VSOP2000 fitted to DE405; 4.6 km,
i.e. 0.006", over 1900-2100), negated. It is the geometric direction; the Sun's light time
moves it by < 0.01" (the Sun moves ~12 m/s about the barycentre), so it is the astrometric one
too. The apparent Sun (what a camera sees) is ~20.5" further along the observer's velocity
(:mod:`citlalli.startracker.apparent`). Moon: ERFA ``moon98`` (Meeus' truncated ELP2000-82B,
~10" in longitude, GCRS), geometric. The Moon moves with the Earth, so annual aberration and
the Earth's motion in the Moon's 1.3 s light time cancel: its apparent geocentric place is its
geometric place of 1.3 s before, < 0.8" from this one (astropy 8.0.3, 2000-2050). Seen from a
spacecraft only the spacecraft's geocentric velocity aberrates it (< 5.2"). Earth's barycentric
velocity: ``epv00`` (for annual aberration; ~30 km/s, good to 1e-4 m/s). All in metres and m/s.

Interpolation (:func:`sky_row`, compiled): nodes every :data:`NODE_S` of UTC, computed by ERFA
on first use, a day's block at a time, and kept (a pure function of the node's time, so the
order of use never changes a number). The Sun's and the Moon's positions are cubic Hermite in
position and velocity (error < 1e-9 of the distance, < 0.001"); the Earth's velocity and the
frame matrices of :mod:`.frames` (GCRS -> CIRS, GCRS -> TEME) are linear (nutation's shortest
terms, days, leave < 1e-5"). The compiled loop calls :func:`sky_row` (through
:func:`sun_position_i` and friends) once per environment refresh.

>>> import numpy as np
>>> s = sun_position_i(2451545.0)  # 2000-01-01T12:00 UTC
>>> round(float(np.degrees(np.arctan2(s[1], s[0]))) % 360, 2)  # RA of the Sun in GCRS
281.29
"""

from __future__ import annotations

import math

import erfa
import numpy as np

from citlalli.jit import ENABLED, njit
from citlalli.sim.constants import AU_M
from citlalli.sim.frames import cirs_from_gcrs, teme_from_gcrs
from citlalli.sim.timescales import tt_jd
from citlalli.timeutil import JD_J2000, SECONDS_PER_DAY

AU_PER_DAY_M_S = AU_M / SECONDS_PER_DAY

#: Node spacing of the interpolated sky, s of UTC.
NODE_S = 3600.0
NODES_PER_DAY = int(SECONDS_PER_DAY / NODE_S)
# Layout of a node row / an interpolated row: Sun and Moon position (m) and velocity (m/s),
# the Earth's barycentric velocity (m/s), GCRS -> CIRS (3x3 row-major), GCRS -> TEME.
SKY_SUN, SKY_SUN_V, SKY_MOON, SKY_MOON_V, SKY_V_EARTH, SKY_C, SKY_TEME, SKY_SIZE = (
    0, 3, 6, 9, 12, 15, 24, 33
)  # fmt: skip


def sun_state_i(jd_utc: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Sun's geocentric position (m) and velocity (m/s) in ``i`` at UTC Julian date
    ``jd_utc`` (ERFA ``epv00``; module docstring)."""
    pvh, _ = erfa.epv00(*tt_jd(jd_utc))
    return -pvh["p"] * AU_M, -pvh["v"] * AU_PER_DAY_M_S


def moon_state_i(jd_utc: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Moon's geocentric position (m) and velocity (m/s) in ``i`` (ERFA ``moon98``)."""
    pv = erfa.moon98(*tt_jd(jd_utc))
    return pv["p"] * AU_M, pv["v"] * AU_PER_DAY_M_S


def earth_velocity_bcrs(jd_utc: float | np.ndarray) -> np.ndarray:
    """The Earth's velocity relative to the solar-system barycentre (m/s, ICRS axes: ``i``'s),
    ERFA ``epv00``: the annual part of an observer's aberration."""
    _, pvb = erfa.epv00(*tt_jd(jd_utc))
    return pvb["v"] * AU_PER_DAY_M_S


def node_rows(k0: int, n: int) -> np.ndarray:
    """The sky at nodes ``k0 .. k0 + n - 1`` (node ``k`` at UTC ``J2000 + k NODE_S``), rows of
    layout ``SKY_*``."""
    jd = JD_J2000 + (k0 + np.arange(n)) * (NODE_S / SECONDS_PER_DAY)
    rows = np.empty((n, SKY_SIZE))
    rows[:, SKY_SUN : SKY_SUN + 3], rows[:, SKY_SUN_V : SKY_SUN_V + 3] = sun_state_i(jd)
    rows[:, SKY_MOON : SKY_MOON + 3], rows[:, SKY_MOON_V : SKY_MOON_V + 3] = moon_state_i(jd)
    rows[:, SKY_V_EARTH : SKY_V_EARTH + 3] = earth_velocity_bcrs(jd)
    rows[:, SKY_C : SKY_C + 9] = cirs_from_gcrs(jd).reshape(n, 9)
    rows[:, SKY_TEME : SKY_TEME + 9] = teme_from_gcrs(jd).reshape(n, 9)
    return rows


_BLOCKS: dict[int, np.ndarray] = {}
_PAIRS: dict[int, np.ndarray] = {}
_MAX_BLOCKS = 4096  # days of nodes kept (~1 MB a hundred days)


def node_pair(k: int) -> np.ndarray:
    """Nodes ``k`` and ``k + 1``, (2, SKY_SIZE), from the day blocks kept (computed on first
    use; the pair is kept too, so that the compiled loop's call costs one lookup)."""
    pair = _PAIRS.get(k)
    if pair is not None:
        return pair
    if len(_BLOCKS) >= _MAX_BLOCKS:
        _BLOCKS.clear()
        _PAIRS.clear()
    pair = np.empty((2, SKY_SIZE))
    for j in range(2):
        day, m = divmod(int(k) + j, NODES_PER_DAY)
        block = _BLOCKS.get(day)
        if block is None:
            block = _BLOCKS[day] = node_rows(day * NODES_PER_DAY, NODES_PER_DAY)
        pair[j] = block[m]
    pair.flags.writeable = False
    _PAIRS[k] = pair
    return pair


if ENABLED:
    from numba import objmode

    @njit(cache=True)
    def _node_pair(k: int) -> np.ndarray:
        with objmode(out="float64[:, :]"):
            out = node_pair(k)
        return out

else:
    _node_pair = node_pair


@njit(cache=True)
def sky_row(jd: float) -> np.ndarray:
    """The interpolated sky (layout ``SKY_*``) at UTC Julian date ``jd`` (module docstring)."""
    x = (jd - JD_J2000) * (SECONDS_PER_DAY / NODE_S)
    k = math.floor(x)
    s = x - k
    nodes = _node_pair(int(k))
    a, b = nodes[0], nodes[1]
    out = a + s * (b - a)  # linear for all; Hermite for the positions below
    h00 = (1.0 + 2.0 * s) * (1.0 - s) ** 2
    h10 = s * (1.0 - s) ** 2
    h01 = s * s * (3.0 - 2.0 * s)
    h11 = s * s * (s - 1.0)
    d00 = 6.0 * s * (s - 1.0) / NODE_S
    d10 = (1.0 - s) * (1.0 - 3.0 * s)
    d11 = s * (3.0 * s - 2.0)
    for p in (SKY_SUN, SKY_MOON):
        for i in range(3):
            pa, pb, va, vb = a[p + i], b[p + i], a[p + 3 + i], b[p + 3 + i]
            out[p + i] = h00 * pa + h10 * NODE_S * va + h01 * pb + h11 * NODE_S * vb
            out[p + 3 + i] = d00 * (pa - pb) + d10 * va + d11 * vb
    return out


@njit(cache=True)
def sun_position_i(jd: float) -> np.ndarray:
    """The Sun's position from the Earth's centre, ``i`` (GCRS), m, at UTC Julian date ``jd``."""
    return sky_row(jd)[SKY_SUN : SKY_SUN + 3].copy()


@njit(cache=True)
def moon_position_i(jd: float) -> np.ndarray:
    """The Moon's position from the Earth's centre, ``i`` (GCRS), m, at UTC Julian date ``jd``."""
    return sky_row(jd)[SKY_MOON : SKY_MOON + 3].copy()


@njit(cache=True)
def earth_velocity_i(jd: float) -> np.ndarray:
    """The Earth's barycentric velocity, m/s, ``i`` axes, at UTC Julian date ``jd``."""
    return sky_row(jd)[SKY_V_EARTH : SKY_V_EARTH + 3].copy()
