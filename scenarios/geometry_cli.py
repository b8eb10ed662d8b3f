"""``citlalli geometry SCENARIO``: a scenario's sky and orbit geometry at chosen times, checked
before flying it.

For each ``--t-s`` (s after the epoch; default 0): the UTC, the spacecraft's position and
velocity ``r_i_m``, ``v_i_m_s`` (``i`` = GCRS, docs/conventions.md), the Sun's and the Moon's
geocentric positions ``sun_i_m``, ``moon_i_m``, the rotation ``itrs_from_i`` (3x3 row-major,
``v_itrs = R v_i``; UT1 - UTC and polar motion from ``--dut1-s``, ``--xp-arcsec``,
``--yp-arcsec``, 0 by default), the angles from the star camera's boresight to the Sun, the
Earth's limb and the Moon (as seen from the spacecraft, apparent places) for the attitude the
scenario commands then (the last ``[[timeline]]`` target at or before ``t``, else
``[initial]``: a detumble's attitude is not known before flying), the illuminated fraction of
the Sun's disc, and for each ``--star HIP`` its ``catalog_i`` (proper motion to that time) and
``apparent_i`` (seen from the spacecraft: annual and orbital aberration). ``--json``: one JSON
object a line.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass
from datetime import timedelta

import numpy as np

from citlalli.errors import ConfigError, check_range
from citlalli.jsonio import dumps
from citlalli.scenarios.cli_args import integer, real
from citlalli.sim.eclipse import illumination_fraction
from citlalli.sim.ephemeris import earth_velocity_bcrs, moon_state_i, sun_state_i
from citlalli.sim.frames import itrs_from_gcrs
from citlalli.sim.model import build_model
from citlalli.sim.orbit import KeplerOrbit, Orbit, TLEOrbit
from citlalli.sim.world import TLE
from citlalli.startracker.apparent import apparent_directions, observer_velocity_i
from citlalli.startracker.camera import CameraMount, q_ic_from_pointing
from citlalli.startracker.catalog import hipparcos_directions
from citlalli.startracker.exclusion import earth_limb_deg, off_axis_deg
from citlalli.timeutil import julian_date, parse_epoch


@dataclass(frozen=True)
class StarGeometry:
    """One star at one time: unit vectors in ``i``."""

    hip: int
    catalog_i: list[float]
    apparent_i: list[float]
    aberration_arcsec: float


@dataclass(frozen=True)
class Geometry:
    """A scenario's geometry at ``t_s`` (metres, m/s, degrees; frame ``i`` = GCRS)."""

    t_s: float
    utc: str
    r_i_m: list[float]
    v_i_m_s: list[float]
    sun_i_m: list[float]
    moon_i_m: list[float]
    itrs_from_i: list[float]
    boresight_i: list[float]
    pointing_from: str
    sun_angle_deg: float
    earth_limb_angle_deg: float
    moon_angle_deg: float
    illumination: float
    stars: list[StarGeometry]


def add_parser(sub, func) -> None:
    p = sub.add_parser("geometry", help="a scenario's orbit, Sun, Moon, Earth and stars at times")
    p.add_argument("scenario", help="built-in scenario name or a .toml file")
    p.add_argument(
        "--t-s", type=real(0.0, 1e9), action="append", help="time after the epoch (s); repeatable"
    )
    p.add_argument(
        "--star", type=integer(1, 120404), action="append", help="a HIP number; repeatable"
    )
    p.add_argument("--dut1-s", type=real(-0.9, 0.9), default=0.0, help="UT1 - UTC (s)")
    p.add_argument("--xp-arcsec", type=real(-1.0, 1.0), default=0.0, help='polar motion x (")')
    p.add_argument("--yp-arcsec", type=real(-1.0, 1.0), default=0.0, help='polar motion y (")')
    p.add_argument("--json", action="store_true", help="one JSON object a line")
    p.set_defaults(func=func)


def scenario_orbit(sc) -> Orbit:
    """The scenario's orbit (Kepler + J2 or SGP4), states in ``i``."""
    if isinstance(sc.orbit, TLE):
        return TLEOrbit(sc.orbit.line1, sc.orbit.line2, sc.epoch_utc)
    return KeplerOrbit(sc.orbit)


def commanded_q_ic(sc, mount: CameraMount, t: float) -> tuple[np.ndarray, str]:
    """The camera attitude the scenario commands at ``t`` and where it comes from."""
    pointing, source = sc.initial, "initial"
    for entry in sc.timeline:
        if entry.t_s <= t and entry.target is not None:
            pointing, source = entry.target, f"timeline {entry.mode} at t_s = {entry.t_s:g}"
    if pointing.q_ib is not None:
        return mount.q_ic(np.asarray(pointing.q_ib, dtype=float)), source
    return q_ic_from_pointing(pointing.ra_deg, pointing.dec_deg, pointing.roll_deg), source


def geometry_at(
    sc, t: float, stars=(), dut1_s: float = 0.0, xp_arcsec: float = 0.0, yp_arcsec: float = 0.0,
    orbit: Orbit | None = None, mount: CameraMount | None = None,
) -> Geometry:  # fmt: skip
    """The :class:`Geometry` of scenario ``sc`` at ``t`` s after its epoch."""
    from citlalli.rotations import quat_to_matrix

    check_range("--t-s", t, 0.0, sc.duration_s)
    orbit = orbit or scenario_orbit(sc)
    mount = mount or CameraMount(build_model(sc.spacecraft).star_tracker.R_bs)
    jd = julian_date(sc.epoch_utc) + t / 86400.0
    utc = parse_epoch(sc.epoch_utc) + timedelta(seconds=t)
    r, v = orbit.state_i(t)
    sun, _ = sun_state_i(jd)
    moon, _ = moon_state_i(jd)
    v_obs = observer_velocity_i(earth_velocity_bcrs(jd), v)
    q_ic, source = commanded_q_ic(sc, mount, t)
    boresight = quat_to_matrix(q_ic)[:, 2]
    sun_seen = apparent_directions((sun - r)[None] / np.linalg.norm(sun - r), v_obs)[0]
    # The Moon moves with the Earth: only the spacecraft's velocity aberrates it (ephemeris).
    moon_seen = apparent_directions((moon - r)[None] / np.linalg.norm(moon - r), v)[0]
    rows = []
    if len(stars):
        u = hipparcos_directions(np.asarray(stars), utc.isoformat())
        a = apparent_directions(u, v_obs)
        for hip, ui, ai in zip(stars, u, a, strict=True):
            sep = math.atan2(np.linalg.norm(np.cross(ui, ai)), float(ui @ ai))
            rows.append(StarGeometry(int(hip), ui.tolist(), ai.tolist(), math.degrees(sep) * 3600))
    return Geometry(
        t_s=float(t),
        utc=utc.isoformat().replace("+00:00", "Z"),
        r_i_m=r.tolist(),
        v_i_m_s=v.tolist(),
        sun_i_m=sun.tolist(),
        moon_i_m=moon.tolist(),
        itrs_from_i=itrs_from_gcrs(jd, dut1_s, xp_arcsec, yp_arcsec).reshape(9).tolist(),
        boresight_i=boresight.tolist(),
        pointing_from=source,
        sun_angle_deg=off_axis_deg(boresight, sun_seen),
        earth_limb_angle_deg=earth_limb_deg(boresight, r),
        moon_angle_deg=off_axis_deg(boresight, moon_seen),
        illumination=float(illumination_fraction(r, sun)),
        stars=rows,
    )


def geometry_command(args: argparse.Namespace) -> int:
    from citlalli.scenarios.schema import load_scenario

    sc = load_scenario(args.scenario)
    times = args.t_s or [0.0]
    for t in times:
        if t > sc.duration_s:
            raise ConfigError("--t-s", t, f"0 to the scenario's duration_s ({sc.duration_s:g} s)")
    orbit = scenario_orbit(sc)
    mount = CameraMount(build_model(sc.spacecraft).star_tracker.R_bs)
    stars = tuple(args.star or ())
    for t in times:
        g = geometry_at(
            sc, t, stars, args.dut1_s, args.xp_arcsec, args.yp_arcsec, orbit=orbit, mount=mount
        )
        if args.json:
            print(dumps(asdict(g)))
            continue
        km = np.asarray(g.r_i_m) / 1e3
        print(f"t = {g.t_s:g} s  {g.utc}  ({sc.name})")
        print(f"  r_i  {km[0]:12.3f} {km[1]:12.3f} {km[2]:12.3f} km   |r| - R_E "
              f"{np.linalg.norm(km) - 6378.137:.1f} km")  # fmt: skip
        print(f"  boresight from {g.pointing_from}: Sun {g.sun_angle_deg:.3f} deg, Earth limb "
              f"{g.earth_limb_angle_deg:.3f} deg, Moon {g.moon_angle_deg:.3f} deg")  # fmt: skip
        print(f"  illumination {g.illumination:.4f}")
        for s in g.stars:
            print(f"  HIP {s.hip}: aberration {s.aberration_arcsec:.2f} arcsec")
    return 0
