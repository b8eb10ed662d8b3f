"""Write tests/data/frames_astropy.json: reference vectors from astropy (ERFA inside) for
tests/test_frames.py and tests/test_apparent.py, so that the tests need no astropy.

Run from the repository root with astropy installed (``pip install "citlalli[test]"``):

    python scripts/make_frame_vectors.py

Astropy makes no download: IERS auto-download is off, UT1 - UTC is given to each time and the
polar motion astropy takes (bundled IERS-B, or its 50-year mean past the table) is stored next
to each vector so the test gives citlalli the same inputs. Times: 2000-2050, a fixed list.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.coordinates import (
    GCRS,
    ICRS,
    TEME,
    CartesianDifferential,
    CartesianRepresentation,
    EarthLocation,
    SkyCoord,
    get_body,
    get_body_barycentric,
)
from astropy.coordinates.builtin_frames.utils import get_polar_motion
from astropy.time import Time
from astropy.utils import iers

iers.conf.auto_download = False
iers.conf.iers_degraded_accuracy = "warn"

OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "frames_astropy.json"


def times() -> list[str]:
    """Two times a year 2000-2050 at varied hours, and a few days of 2026 (the scenarios')."""
    out = []
    for k, year in enumerate(range(2000, 2051)):
        for month, day in ((2, 7 + k % 20), (9, 1 + (3 * k) % 27)):
            out.append(f"{year}-{month:02d}-{day:02d}T{(5 * k) % 24:02d}:{(7 * k) % 60:02d}:13Z")
    return out + ["2026-03-20T00:00:00Z", "2026-06-21T08:24:00Z", "2026-12-25T06:00:00Z"]


def unit(x: np.ndarray) -> list[float]:
    x = np.asarray(x, dtype=float)
    return (x / np.linalg.norm(x)).tolist()


def main() -> None:
    rng = np.random.default_rng(30)
    records = []
    for iso in times():
        t = Time(iso.rstrip("Z"), scale="utc")
        dut1_s = float(rng.uniform(-0.8, 0.8))
        t.delta_ut1_utc = dut1_s
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            xp, yp = (float(a) for a in get_polar_motion(t))
            sun_geometric = get_body_barycentric("sun", t) - get_body_barycentric("earth", t)
            sun_gcrs = get_body("sun", t).cartesian  # apparent: aberration and deflection
            moon_gcrs = get_body("moon", t).cartesian
            # A TEME state (7,000 km, 7.5 km/s) turned to GCRS.
            r_teme = rng.normal(size=3)
            r_teme = 7.0e6 * r_teme / np.linalg.norm(r_teme)
            v_teme = np.cross(r_teme, rng.normal(size=3))
            v_teme = 7.5e3 * v_teme / np.linalg.norm(v_teme)
            teme = TEME(
                CartesianRepresentation(r_teme * u.m).with_differentials(
                    CartesianDifferential(v_teme * u.m / u.s)
                ),
                obstime=t,
            )
            g = teme.transform_to(GCRS(obstime=t))
            # A ground site.
            lat, lon, alt = float(rng.uniform(-80, 80)), float(rng.uniform(-180, 180)), 1234.5
            site = EarthLocation.from_geodetic(lon * u.deg, lat * u.deg, alt * u.m)
            site_p, _ = site.get_gcrs_posvel(t)
            # Stars seen from a spacecraft at r_sc with velocity v_sc (GCRS), >= 20 deg from the
            # Sun (light deflection < 0.023" there; not modelled).
            r_sc = rng.normal(size=3)
            r_sc = 6.9e6 * r_sc / np.linalg.norm(r_sc)
            v_sc = np.cross(r_sc, rng.normal(size=3))
            v_sc = 7.6e3 * v_sc / np.linalg.norm(v_sc)
            s_hat = np.array(unit(sun_geometric.xyz.to_value(u.m)))
            stars = []
            while len(stars) < 6:
                d = rng.normal(size=3)
                d /= np.linalg.norm(d)
                if d @ s_hat < np.cos(np.radians(20.0)):
                    stars.append(d)
            stars = np.array(stars)
            sc = SkyCoord(
                CartesianRepresentation(stars.T), frame=ICRS, representation_type="unitspherical"
            )
            obs = GCRS(
                obstime=t,
                obsgeoloc=CartesianRepresentation(r_sc * u.m),
                obsgeovel=CartesianRepresentation(v_sc * u.m / u.s),
            )
            app = sc.transform_to(obs).cartesian.xyz.value.T
        records.append(
            {
                "utc": iso,
                "dut1_s": dut1_s,
                "xp_arcsec": np.degrees(xp) * 3600.0,
                "yp_arcsec": np.degrees(yp) * 3600.0,
                "sun_geometric_i_m": sun_geometric.xyz.to_value(u.m).tolist(),
                "sun_apparent_i": unit(sun_gcrs.xyz.to_value(u.m)),
                "moon_apparent_i": unit(moon_gcrs.xyz.to_value(u.m)),
                "moon_distance_m": float(moon_gcrs.norm().to_value(u.m)),
                "teme_r_m": r_teme.tolist(),
                "teme_v_m_s": v_teme.tolist(),
                "gcrs_r_m": g.cartesian.xyz.to_value(u.m).tolist(),
                "gcrs_v_m_s": g.velocity.d_xyz.to_value(u.m / u.s).tolist(),
                "site_lat_deg": lat,
                "site_lon_deg": lon,
                "site_alt_m": alt,
                "site_gcrs_m": site_p.xyz.to_value(u.m).tolist(),
                "observer_r_m": r_sc.tolist(),
                "observer_v_m_s": v_sc.tolist(),
                "stars_catalog_i": stars.tolist(),
                "stars_apparent_i": [unit(a) for a in app],
            }
        )
    import astropy

    OUT.write_text(
        json.dumps(
            {"made_by": "scripts/make_frame_vectors.py", "astropy": astropy.__version__,
             "records": records},
            separators=(",", ":"),
        )
        + "\n"
    )  # fmt: skip
    print(f"{len(records)} records -> {OUT}")


if __name__ == "__main__":
    main()
