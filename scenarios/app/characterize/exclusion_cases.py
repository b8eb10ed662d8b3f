"""Loss of track by the Sun, the Moon or the Earth entering its exclusion angle: the flights.

Each case turns the body so that one named body's exclusion cone takes the boresight at a time
the geometry fixes, holds it inside, and turns back out. The boresight starts
:data:`START_MARGIN_DEG` outside the cone (the stray light there is
``10^(-START_MARGIN_DEG / decade_deg)`` of a full well per exposure, :mod:`citlalli.startracker.
exclusion`), on the great circle through the body's direction ``u``; the camera's x axis is
the axis of that circle, so that a turn about it (a cross-boresight rate, as in the rate
flights) carries the boresight straight at ``u``:

* ``z_c = b0`` at ``eps + START_MARGIN_DEG`` from ``u`` (``eps``: the exclusion angle; for the
  Earth its angular radius ``asin(R_E / |r|)`` plus the limb's angle, so that the cone is the
  limb's), ``y_c = -(u - (u . b0) b0) / |...|``, ``x_c = y_c x z_c`` (a turn by ``+theta`` about
  ``x_c`` moves ``z_c`` to ``cos(theta) b0 - sin(theta) y_c``, towards ``u``);
* at :data:`TURN_S` the ``mode = "rate"`` timeline turns about ``x_c`` at :data:`TURN_RATE_DEG_S`
  for ``(START_MARGIN_DEG + DEPTH_DEG) / rate`` (the boresight ends :data:`DEPTH_DEG` inside the
  cone), holds :data:`DWELL_S`, turns back at :data:`OUT_RATE_DEG_S` to where it started (no
  tracker sees stars that near the body anyway) and stops there.

The baffle's stray light grows by ten every ``decade_deg`` (4 deg by default) towards the cone,
so a tracker may lose its stars before the geometric angle: the loss is looked for from the
start of the turn, and its margin (the true boresight's angle outside the cone at the loss,
deg) is reported with it.

Of the azimuths of ``b0`` about ``u`` (every :data:`AZIMUTH_STEP_DEG`), those whose arc stays
furthest outside the other two bodies' cones come first (the geometry at the middle of the
turn: the Earth's direction moves ~0.06 deg/s in a low orbit, the Sun's and the Moon's not
measurably in a minute). The flight starts where the scenario's orbit is at its epoch if an
arc there clears the other cones by :data:`CLEAR_DEG`; else (the Moon behind the Earth's
cone, say) at the orbit phase, every :data:`PHASE_STEP_DEG` of mean anomaly, where an arc
clears them by the most (:attr:`ExclusionCase.orbit_phase_deg`; the Sun and the Moon move
less than a degree in an orbit, so the flight is the epoch's sky at a later point of the orbit;
Kepler orbits only, a TLE's flights start at its epoch); and if no phase does either, on the
first later day (up to :data:`MAX_DAYS`) on which one does (:attr:`ExclusionCase.
epoch_offset_days`: the Moon within ~60 deg of the Sun, near a new moon, cannot enter its
cone without the boresight entering the Sun's). The turn in is slow (within the tracking
envelope of the built-in tracker), so that the loss is the body's, not the rate's; what the
geometry says is checked frame by frame on the flight itself
(:attr:`~.flights.FlightRecord.exclusion_margin_deg`, the true boresight's angles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citlalli.rotations import matrix_to_quat
from citlalli.sim.ephemeris import moon_position_i, sun_position_i
from citlalli.startracker.camera import pointing_from_q_ic
from citlalli.startracker.exclusion import R_EARTH_M

#: The bodies, in the report's order (causes ``sun_exclusion``, ``moon_exclusion``,
#: ``earth_exclusion``).
BODIES = ("sun", "moon", "earth")
#: When the turn starts (s), its rate in and out (deg/s, about the camera's x axis) and the
#: controller's acceleration limit of the ramps (deg/s^2).
TURN_S, TURN_RATE_DEG_S, OUT_RATE_DEG_S, ACCEL_DEG_S2 = 5.0, 0.25, 2.0, 1.0
#: Where the boresight starts outside the cone and how deep it goes (deg), and how long it
#: stays at the deepest point (s).
START_MARGIN_DEG, DEPTH_DEG, DWELL_S = 10.0, 1.0, 2.0
#: Flight time after the out-turn's command ends (s).
AFTER_S = 12.0
AZIMUTH_STEP_DEG = 10.0
#: An arc is clear when it stays this far outside the other bodies' cones (deg); the orbit
#: phases tried when none at the epoch is (deg of mean anomaly), and the days after the epoch
#: tried when no phase is (the Moon near the Sun: a new moon).
CLEAR_DEG, PHASE_STEP_DEG, MAX_DAYS = 10.0, 15.0, 15


@dataclass(frozen=True)
class ExclusionCase:
    """One flight's geometry: the body, the starting pointing (boresight RA, Dec, roll, deg),
    the timeline (``(t_s, mode, rate_deg_s in b or None)``), the predicted entry into and exit
    from the cone (s, from the ramps' mid-points), the flight's length (s), the smallest
    margin of the arc to the other two bodies' cones (deg), the orbit phase the flight starts
    at (deg of mean anomaly after the scenario's) and its epoch (days after the scenario's)."""

    body: str
    pointing_deg: tuple[float, float, float]
    timeline: tuple[tuple[float, str, tuple | None], ...]
    enter_s: float
    leave_s: float
    duration_s: float
    others_margin_deg: float
    orbit_phase_deg: float = 0.0
    epoch_offset_days: float = 0.0


def schedule() -> tuple[float, float, float, float, float]:
    """The turn's command times: end of the turn in, start and end of the turn out (s), and
    the predicted entry and exit times (s), for rate ramps at :data:`ACCEL_DEG_S2` (a ramp
    lags its command by ``rate / 2a``; the exit comes during the out-turn's ramp)."""
    r, a = TURN_RATE_DEG_S, ACCEL_DEG_S2
    t_in = TURN_S + (START_MARGIN_DEG + DEPTH_DEG) / r
    t_back = t_in + DWELL_S
    t_out = t_back + (DEPTH_DEG + START_MARGIN_DEG) / OUT_RATE_DEG_S
    enter = TURN_S + 0.5 * r / a + START_MARGIN_DEG / r
    ramp_deg = 0.5 * OUT_RATE_DEG_S**2 / a
    leave = t_back + (
        math.sqrt(2.0 * DEPTH_DEG / a)
        if DEPTH_DEG <= ramp_deg
        else 0.5 * OUT_RATE_DEG_S / a + DEPTH_DEG / OUT_RATE_DEG_S
    )
    return t_in, t_back, t_out, enter, leave


def body_directions(world, t_s: float, day: float = 0.0) -> dict[str, tuple[np.ndarray, float]]:
    """Each body's unit direction from the spacecraft (``i``) at ``t_s`` of the orbit and
    ``day`` days after the epoch for the Sun and the Moon (``sim.ephemeris``), and the
    half-angle of its cone (deg) before the exclusion angle is added: 0 for the Sun and the
    Moon, the Earth's angular radius for the Earth (its cone is the limb's)."""
    r = np.asarray(world.orbit.state_i(float(t_s))[0], float)
    jd = world.jd0 + day + t_s / 86400.0
    sun = sun_position_i(jd) - r
    moon = moon_position_i(jd) - r
    rn = float(np.linalg.norm(r))
    return {
        "sun": (sun / np.linalg.norm(sun), 0.0),
        "moon": (moon / np.linalg.norm(moon), 0.0),
        "earth": (-r / rn, math.degrees(math.asin(min(1.0, R_EARTH_M / rn)))),
    }


def exclusion_cases(session, body: str, n: int, exclusion=None) -> list[ExclusionCase]:
    """``n`` flights that bring ``body``'s cone onto the boresight (module docstring) for the
    scenario of ``session`` (a :class:`~.flights.LisSession`), the best azimuths first."""
    if body not in BODIES:
        raise ValueError(f"body {body!r}: one of {', '.join(BODIES)}")
    exc = exclusion or session.context.config.exclusion
    excl = {"sun": exc.sun_deg, "moon": exc.moon_deg, "earth": exc.earth_limb_deg}
    t_in, t_back, t_out, enter, leave = schedule()
    world = session.runner.world
    kepler = hasattr(session.scenario.orbit, "mean_anomaly_deg")
    period = orbital_period_s(world) if kepler else 0.0
    phases = np.arange(0.0, 360.0, PHASE_STEP_DEG) if kepler else np.zeros(1)
    best: list = []
    for day in range(MAX_DAYS + 1):
        for phase in phases:
            dirs = body_directions(world, 0.5 * (enter + leave) + phase / 360.0 * period, day)
            ranked = _ranked_arcs(body, dirs, excl)
            if not best or ranked[0][0] > best[0][0]:
                best = [(m, psi, b0, float(phase), float(day), dirs[body][0])
                        for m, psi, b0 in ranked]  # fmt: skip
            if best[0][0] >= CLEAR_DEG:
                break
        if best[0][0] >= CLEAR_DEG:
            break
    u = best[0][5]
    R_bc = np.asarray(session.context.mount.R_bc)
    w_in = tuple(float(x) for x in TURN_RATE_DEG_S * R_bc[:, 0])
    w_out = tuple(-x * OUT_RATE_DEG_S / TURN_RATE_DEG_S for x in w_in)
    zero = (0.0, 0.0, 0.0)
    timeline = ((0.0, "hold", None), (TURN_S, "rate", w_in), (t_in, "rate", zero),
                (t_back, "rate", w_out), (t_out, "rate", zero))  # fmt: skip
    out = []
    for j in range(n):
        margin, _, b0, phase, day, _ = best[j % len(best)]
        y_c = -(u - (u @ b0) * b0)
        y_c /= np.linalg.norm(y_c)
        R_ic = np.column_stack((np.cross(y_c, b0), y_c, b0))
        pointing = tuple(float(v) for v in pointing_from_q_ic(matrix_to_quat(R_ic)))
        out.append(ExclusionCase(body, pointing, timeline, enter, leave, t_out + AFTER_S,
                                 margin, phase, day))  # fmt: skip
    return out


def _ranked_arcs(body: str, dirs: dict, excl: dict) -> list[tuple[float, float, np.ndarray]]:
    """(margin to the other cones (deg), azimuth (rad), start ``b0``) of each azimuth's arc
    towards ``body``, the largest margin first."""
    u, radius = dirs[body]
    eps = radius + excl[body]
    a0 = math.radians(eps + START_MARGIN_DEG)
    e1 = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    # angles from u along the arc: from the start to the deepest point
    path = np.radians(np.linspace(eps - DEPTH_DEG, eps + START_MARGIN_DEG, 41))
    ranked = []
    for psi in np.radians(np.arange(0.0, 360.0, AZIMUTH_STEP_DEG)):
        side = math.cos(psi) * e1 + math.sin(psi) * e2
        arc = np.cos(path)[:, None] * u + np.sin(path)[:, None] * side
        margin = math.inf
        for other, (v, rad) in dirs.items():
            if other != body:
                ang = np.degrees(np.arccos(np.clip(arc @ v, -1.0, 1.0)))
                margin = min(margin, float(ang.min()) - rad - excl[other])
        ranked.append((margin, float(psi), math.cos(a0) * u + math.sin(a0) * side))
    ranked.sort(key=lambda m: (-m[0], m[1]))
    return ranked


def orbital_period_s(world) -> float:
    """The orbit's period (s), from its state at the epoch (vis-viva)."""
    from citlalli.scenarios.app.characterize.flights import MU_EARTH

    r, v = world.orbit.state_i(0.0)
    a = 1.0 / (2.0 / np.linalg.norm(r) - float(v @ v) / MU_EARTH)
    return 2.0 * math.pi * math.sqrt(a**3 / MU_EARTH)
