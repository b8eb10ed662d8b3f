"""The inertial frame GCRS, the Sun, the Moon, TEME and the Earth-fixed frame against astropy
8.0's vectors (tests/data/frames_astropy.json, made by scripts/make_frame_vectors.py), and the
interpolated sky the closed loop reads against the exact one."""

import json
from pathlib import Path

import erfa
import numpy as np
import pytest

from citlalli.sim import ephemeris as eph
from citlalli.sim.frames import (
    cirs_from_gcrs,
    era_rad,
    gcrs_from_teme,
    itrs_from_cirs,
    itrs_from_gcrs,
    site_position_i,
    teme_from_gcrs,
)
from citlalli.sim.orbit import TLEOrbit
from citlalli.sim.timescales import tai_minus_utc_s, tt_jd, ut1_jd
from citlalli.startracker.apparent import C_M_S, apparent_directions
from citlalli.timeutil import julian_date

ARCSEC = np.pi / 648000.0
DATA = json.loads((Path(__file__).parent / "data" / "frames_astropy.json").read_text())
RECORDS = DATA["records"]


def angle_arcsec(a, b) -> np.ndarray:
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, 1))) * 3600


def jd_of(rec) -> float:
    return julian_date(rec["utc"])


def test_reference_vectors_span_2000_to_2050():
    years = sorted(int(r["utc"][:4]) for r in RECORDS)
    assert years[0] == 2000 and years[-1] == 2050 and len(RECORDS) > 100


def test_time_scales_leap_seconds_and_tt():
    assert tai_minus_utc_s(julian_date("2000-01-01T00:00:00Z")) == pytest.approx(32.0)
    assert tai_minus_utc_s(julian_date("2026-03-20T00:00:00Z")) == pytest.approx(37.0)
    jd = julian_date("2026-03-20T00:00:00Z")
    tt1, tt2 = tt_jd(jd)
    assert (tt1 - jd + tt2) * 86400.0 == pytest.approx(69.184, abs=1e-6)
    u1, u2 = ut1_jd(jd, 0.25)
    assert (u1 - jd + u2) * 86400.0 == pytest.approx(0.25, abs=1e-6)


def test_sun_geometric_and_apparent_against_astropy():
    jd = np.array([jd_of(r) for r in RECORDS])
    sun, _ = eph.sun_state_i(jd)
    ref = np.array([r["sun_geometric_i_m"] for r in RECORDS])
    assert angle_arcsec(sun, ref).max() < 0.05
    np.testing.assert_allclose(np.linalg.norm(sun, axis=1), np.linalg.norm(ref, axis=1), rtol=1e-7)
    # The apparent Sun seen from the geocentre (what astropy's GCRS holds): annual aberration.
    v = eph.earth_velocity_bcrs(jd)
    app = apparent_directions(sun, v)
    err = angle_arcsec(app, [r["sun_apparent_i"] for r in RECORDS])
    assert err.max() < 0.5  # the brief asks 10"; 0.25" is what it is (astropy: light time)
    assert angle_arcsec(sun, app).min() > 19.0  # the aberration astropy's GCRS carries


def test_moon_against_astropy():
    jd = np.array([jd_of(r) for r in RECORDS])
    moon, moon_v = eph.moon_state_i(jd)
    ref = [r["moon_apparent_i"] for r in RECORDS]
    # The Moon moves with the Earth: annual aberration and the Earth's motion during the light
    # time cancel, and its apparent geocentric place is the geometric one of 1.3 s before.
    assert angle_arcsec(moon, ref).max() < 1.0  # the brief asks 30"
    tau = np.linalg.norm(moon, axis=1, keepdims=True) / C_M_S
    assert angle_arcsec(moon - moon_v * tau, ref).max() < 0.01
    # Astropy's GCRS distance is the light-time one: shorter or longer by ~|v_earth| tau.
    np.testing.assert_allclose(
        np.linalg.norm(moon, axis=1), [r["moon_distance_m"] for r in RECORDS], rtol=1.5e-4
    )


def test_teme_to_gcrs_against_astropy():
    for r in RECORDS:
        M = gcrs_from_teme(jd_of(r))
        assert angle_arcsec(M @ r["teme_r_m"], r["gcrs_r_m"])[0] < 1.0
        # Astropy turns velocities through the Earth-fixed frame by finite differences of its
        # matrices: its GCRS velocity differs from the rotated one by up to ~0.05 m/s.
        np.testing.assert_allclose(M @ r["teme_v_m_s"], r["gcrs_v_m_s"], atol=0.1)
        np.testing.assert_allclose(M @ M.T, np.eye(3), atol=1e-14)
    # Not a small turn: TEME differs from GCRS by ~0.36 deg in 2026.
    jd = julian_date("2026-03-20T00:00:00Z")
    turn = np.degrees(np.arccos((np.trace(gcrs_from_teme(jd)) - 1) / 2))
    assert 0.3 < turn < 0.45


def test_ground_site_against_astropy_with_ut1_and_polar_motion():
    for r in RECORDS:
        p = site_position_i(
            r["site_lat_deg"], r["site_lon_deg"], r["site_alt_m"], jd_of(r), r["dut1_s"],
            r["xp_arcsec"], r["yp_arcsec"],
        )  # fmt: skip
        assert np.linalg.norm(p - r["site_gcrs_m"]) < 20.0
    # Without UT1 - UTC the site is off by the Earth's turn in that time (up to ~370 m at 0.8 s).
    r = max(RECORDS, key=lambda r: abs(r["dut1_s"]) * np.cos(np.radians(r["site_lat_deg"])))
    p0 = site_position_i(r["site_lat_deg"], r["site_lon_deg"], r["site_alt_m"], jd_of(r))
    assert np.linalg.norm(p0 - r["site_gcrs_m"]) > 200.0


def test_era_and_itrs_against_erfa():
    for jd in (2451545.0, 2461119.5, 2469807.25 + 0.123456):
        assert era_rad(jd) == pytest.approx(erfa.era00(*ut1_jd(jd)), abs=1e-10)
        M = itrs_from_gcrs(jd)
        np.testing.assert_allclose(itrs_from_cirs(era_rad(jd)) @ cirs_from_gcrs(jd), M, atol=1e-9)
        np.testing.assert_allclose(teme_from_gcrs(jd) @ gcrs_from_teme(jd), np.eye(3), atol=1e-14)


def test_interpolated_sky_equals_the_exact_one():
    rng = np.random.default_rng(3)
    jd = julian_date("2026-03-20T00:00:00Z") + np.sort(rng.uniform(0, 40, 200))
    rows = np.array([eph.sky_row(j) for j in jd])
    sun, sun_v = eph.sun_state_i(jd)
    moon, moon_v = eph.moon_state_i(jd)
    S, M = eph.SKY_SUN, eph.SKY_MOON
    assert angle_arcsec(rows[:, S : S + 3], sun).max() < 0.001
    assert angle_arcsec(rows[:, M : M + 3], moon).max() < 0.001
    np.testing.assert_allclose(rows[:, M : M + 3], moon, atol=2.0)  # m, of 384,000 km
    np.testing.assert_allclose(rows[:, M + 3 : M + 6], moon_v, atol=0.01)  # m/s, of 1 km/s
    np.testing.assert_allclose(rows[:, S + 3 : S + 6], sun_v, atol=1e-3)
    V = eph.SKY_V_EARTH
    np.testing.assert_allclose(rows[:, V : V + 3], eph.earth_velocity_bcrs(jd), atol=0.01)
    C, T = eph.SKY_C, eph.SKY_TEME
    np.testing.assert_allclose(rows[:, C : C + 9].reshape(-1, 3, 3), cirs_from_gcrs(jd), atol=1e-10)
    np.testing.assert_allclose(rows[:, T : T + 9].reshape(-1, 3, 3), teme_from_gcrs(jd), atol=1e-10)
    # The public compiled functions read the same rows.
    np.testing.assert_array_equal(eph.sun_position_i(jd[5]), rows[5, S : S + 3])
    np.testing.assert_array_equal(eph.moon_position_i(jd[5]), rows[5, M : M + 3])


def test_interpolation_does_not_depend_on_what_was_computed_before():
    jd = julian_date("2031-07-04T03:00:00Z") + 0.3
    eph._BLOCKS.clear(), eph._PAIRS.clear()
    first = eph.sky_row(jd)
    eph._BLOCKS.clear(), eph._PAIRS.clear()
    eph.sky_row(jd - 5.0), eph.sky_row(jd + 1.0)
    np.testing.assert_array_equal(eph.sky_row(jd), first)


def test_tle_state_is_turned_from_teme_to_gcrs():
    line1 = "1 25544U 98067A   24001.50000000  .00016717  00000-0  10270-3 0  9001"
    line2 = "2 25544  51.6416 247.4627 0006703 130.5360 325.0288 15.50377579999999"
    orbit = TLEOrbit(line1, line2, "2024-01-01T12:00:00Z")
    r, v = orbit.state_i(100.0)
    err, r_km, v_km_s = orbit._sat.sgp4(orbit._jd0, orbit._fr0 + 100.0 / 86400.0)
    M = gcrs_from_teme(julian_date("2024-01-01T12:00:00Z") + 100.0 / 86400.0)
    np.testing.assert_allclose(r, M @ np.array(r_km) * 1e3, atol=1e-3)
    np.testing.assert_allclose(v, M @ np.array(v_km_s) * 1e3, atol=1e-6)
    assert np.linalg.norm(r - np.array(r_km) * 1e3) > 10e3  # TEME is not GCRS: ~0.35 deg


@pytest.mark.parametrize(
    "name", ["citlalli.sim.frames", "citlalli.sim.timescales", "citlalli.startracker.apparent"]
)
def test_module_examples(name):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(name))
    assert result.attempted > 0 and result.failed == 0
