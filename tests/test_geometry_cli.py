"""``citlalli geometry``: a scenario's geometry, one JSON object a line, against the models it
reads and hand computations."""

import json

import numpy as np
import pytest

from citlalli.rotations import quat_to_matrix
from citlalli.scenarios.app.cli import main
from citlalli.scenarios.schema import load_scenario
from citlalli.sim.ephemeris import earth_velocity_bcrs, sun_state_i
from citlalli.sim.frames import itrs_from_gcrs
from citlalli.sim.orbit import KeplerOrbit
from citlalli.startracker.apparent import C_M_S
from citlalli.startracker.camera import q_ic_from_pointing
from citlalli.timeutil import julian_date


def run_json(capsys, *argv) -> list[dict]:
    assert main(["geometry", *argv, "--json"]) == 0
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def test_geometry_lines_against_the_models(capsys):
    rows = run_json(capsys, "eclipse-hold", "--t-s", "0", "--t-s", "188", "--star", "32349")
    assert [r["t_s"] for r in rows] == [0.0, 188.0]
    assert rows[1]["utc"] == "2026-03-20T00:03:08Z"
    sc = load_scenario("eclipse-hold")
    orbit = KeplerOrbit(sc.orbit)
    jd = julian_date(sc.epoch_utc) + 188.0 / 86400.0
    r, v = orbit.state_i(188.0)
    g = rows[1]
    np.testing.assert_allclose(g["r_i_m"], r)
    np.testing.assert_allclose(g["v_i_m_s"], v)
    np.testing.assert_allclose(g["sun_i_m"], sun_state_i(jd)[0])
    R = np.array(g["itrs_from_i"]).reshape(3, 3)
    np.testing.assert_allclose(R, itrs_from_gcrs(jd), atol=1e-15)
    # The boresight is the hold target (RA 197.1, Dec 66.2); the limb angle by hand.
    b = quat_to_matrix(q_ic_from_pointing(197.1, 66.2))[:, 2]
    np.testing.assert_allclose(g["boresight_i"], b, atol=1e-12)
    nadir = np.degrees(np.arccos(b @ (-r) / np.linalg.norm(r)))
    half = np.degrees(np.arcsin(6378137.0 / np.linalg.norm(r)))
    assert g["earth_limb_angle_deg"] == pytest.approx(nadir - half, abs=1e-9)
    assert 0.0 < g["illumination"] < 1.0  # in the penumbra (180.75-189.20 s with GCRS)
    assert rows[0]["illumination"] == 1.0
    # Sirius: apparent = catalogue moved towards the observer's velocity by |v| sin(theta) / c.
    s = g["stars"][0]
    assert s["hip"] == 32349
    u, a = np.array(s["catalog_i"]), np.array(s["apparent_i"])
    v_obs = earth_velocity_bcrs(jd) + v
    sin_theta = np.linalg.norm(np.cross(u, v_obs / np.linalg.norm(v_obs)))
    expected = np.degrees(np.linalg.norm(v_obs) / C_M_S * sin_theta) * 3600
    assert s["aberration_arcsec"] == pytest.approx(expected, rel=1e-3)
    assert (a - u) @ v_obs > 0


def test_geometry_text_and_bad_input(capsys):
    assert main(["geometry", "eclipse-hold", "--t-s", "10"]) == 0
    out = capsys.readouterr().out
    assert "t = 10 s" in out and "Earth limb" in out
    assert main(["geometry", "eclipse-hold", "--t-s", "601"]) == 2
    assert "--t-s" in capsys.readouterr().err
    assert main(["geometry", "eclipse-hold", "--star", "120400"]) == 2
    assert "HIP number" in capsys.readouterr().err


def test_geometry_field_and_density_are_the_flown_worlds(capsys):
    # The geometry's field and density (ERFA's exact Earth-fixed frame, MSIS evaluated at the
    # point) against the environment row the closed loop flies (the interpolated sky and the
    # MSIS track): the same models by two paths.
    from citlalli.sim.world import ENV_B, ENV_DENSITY, World, WorldConfig

    g = run_json(capsys, "eclipse-hold", "--t-s", "188")[0]
    sc = load_scenario("eclipse-hold")
    world = World(WorldConfig(epoch_utc=sc.epoch_utc, orbit=sc.orbit, environment=sc.environment))
    world.refresh_environment(188.0)
    b = world.env_row[ENV_B : ENV_B + 3]
    assert sc.environment.magnetic_field == "igrf" and sc.environment.atmosphere == "msis"
    np.testing.assert_allclose(g["b_i_t"], b, rtol=0, atol=1e-6 * np.linalg.norm(b))
    assert 20e-6 < np.linalg.norm(b) < 60e-6
    assert g["density_kg_m3"] == pytest.approx(world.env_row[ENV_DENSITY], rel=5e-4)
