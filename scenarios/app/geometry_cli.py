"""``citlalli geometry SCENARIO``: a scenario's sky and orbit geometry at chosen times, checked
before flying it.

For each ``--t-s`` (s after the epoch; default 0): the UTC, the spacecraft's position and
velocity ``r_i_m``, ``v_i_m_s`` (``i`` = GCRS, docs/conventions.md), the Sun's and the Moon's
geocentric positions ``sun_i_m``, ``moon_i_m``, the rotation ``itrs_from_i`` (3x3 row-major,
``v_itrs = R v_i``; UT1 - UTC and polar motion from ``--dut1-s``, ``--xp-arcsec``,
``--yp-arcsec``, 0 by default), the geomagnetic field ``b_i_t`` (tesla, ``i``) and the density
``density_kg_m3`` of the scenario's ``[environment]`` models, the angles from the star camera's
boresight to the Sun, the Earth's limb and the Moon (as seen from the spacecraft, apparent
places) for the attitude the scenario commands then (the last ``[[timeline]]`` target at or
before ``t``, else ``[initial]``: a detumble's attitude is not known before flying), the
illuminated fraction of the Sun's disc, and for each ``--star HIP`` its ``catalog_i`` (proper
motion to that time) and ``apparent_i`` (seen from the spacecraft: annual and orbital
aberration). ``--json``: one JSON object a line.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict

import numpy as np

from citlalli.errors import ConfigError
from citlalli.jsonio import dumps
from citlalli.scenarios.app.cli_args import integer, real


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


def geometry_command(args: argparse.Namespace) -> int:
    # the sky's modules (ERFA, MuJoCo's model, numba) only when the command runs
    from citlalli.scenarios.app.geometry import geometry_at, scenario_orbit
    from citlalli.scenarios.heads_entry import head_mount
    from citlalli.scenarios.schema import load_scenario
    from citlalli.sim.model import build_model

    sc = load_scenario(args.scenario)
    times = args.t_s or [0.0]
    for t in times:
        if t > sc.duration_s:
            raise ConfigError("--t-s", t, f"0 to the scenario's duration_s ({sc.duration_s:g} s)")
    orbit = scenario_orbit(sc)
    mount = head_mount(sc.star_tracker, build_model(sc.spacecraft))  # the first head's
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
        b_nt = np.asarray(g.b_i_t) * 1e9
        print(f"  B_i  {b_nt[0]:10.1f} {b_nt[1]:10.1f} {b_nt[2]:10.1f} nT   |B| "
              f"{np.linalg.norm(b_nt):.1f} nT ({sc.environment.magnetic_field})")  # fmt: skip
        print(f"  density {g.density_kg_m3:.4g} kg/m^3 ({sc.environment.atmosphere})")
        print(f"  illumination {g.illumination:.4f}")
        for s in g.stars:
            print(f"  HIP {s.hip}: aberration {s.aberration_arcsec:.2f} arcsec")
    return 0
