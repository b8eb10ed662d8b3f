"""Orbit, almanac, shadow and field models against independent computations."""

import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.sim.constants import MU_EARTH_M3_S2, R_EARTH_M, R_SUN_M
from citlalli.sim.eclipse import illumination_fraction
from citlalli.sim.environment import atmosphere_density_kg_m3, magnetic_field_i
from citlalli.sim.ephemeris import earth_velocity_i, moon_position_i, sun_position_i
from citlalli.sim.frames import cirs_from_gcrs
from citlalli.sim.orbit import KeplerElements, KeplerOrbit, TLEOrbit
from citlalli.startracker.apparent import apparent_directions
from citlalli.timeutil import julian_date


def test_kepler_two_body_energy_and_period():
    el = KeplerElements(
        altitude_km=600,
        eccentricity=0.01,
        inclination_deg=51.6,
        raan_deg=30,
        arg_perigee_deg=40,
        mean_anomaly_deg=10,
        j2=False,
    )
    orbit = KeplerOrbit(el)
    r0, v0 = orbit.state_i(0.0)
    energy = [
        0.5 * v @ v - MU_EARTH_M3_S2 / np.linalg.norm(r)
        for r, v in (orbit.state_i(t) for t in range(0, 6000, 500))
    ]
    np.testing.assert_allclose(energy, -MU_EARTH_M3_S2 / (2 * el.a_m), rtol=1e-12)
    r1, v1 = orbit.state_i(orbit.period_s)
    np.testing.assert_allclose(r1, r0, atol=1e-4)
    # velocity is the derivative of position
    h = 1e-3
    np.testing.assert_allclose(
        (orbit.state_i(h)[0] - orbit.state_i(-h)[0]) / (2 * h), v0, rtol=1e-7
    )


def test_j2_makes_a_sun_synchronous_orbit_precess_one_turn_a_year():
    orbit = KeplerOrbit(KeplerElements(altitude_km=700, inclination_deg=98.19))
    deg_per_day = np.degrees(orbit.raan_rate) * 86400
    assert deg_per_day == pytest.approx(360 / 365.2422, rel=0.01)
    # And the J2 orbit's velocity is still the derivative of its position.
    h = 1e-3
    np.testing.assert_allclose(
        (orbit.state_i(1000 + h)[0] - orbit.state_i(1000 - h)[0]) / (2 * h),
        orbit.state_i(1000)[1],
        rtol=1e-7,
    )


def test_tle_through_sgp4():
    line1 = "1 25544U 98067A   24001.50000000  .00016717  00000-0  10270-3 0  9001"
    line2 = "2 25544  51.6416 247.4627 0006703 130.5360 325.0288 15.50377579999999"
    orbit = TLEOrbit(line1, line2, "2024-01-01T12:00:00Z")
    r, v = orbit.state_i(0.0)
    alt_km = (np.linalg.norm(r) - R_EARTH_M) / 1e3
    assert 350 < alt_km < 450 and 7600 < np.linalg.norm(v) < 7700
    with pytest.raises(ConfigError, match="orbit.tle"):
        TLEOrbit("1 garbage", "2 garbage", "2024-01-01T12:00:00Z")


def test_sun_at_equinox_and_solstice():
    # The equinox and the solstice are in the true equator of date (CIRS: C r_gcrs); in GCRS
    # the equinox Sun is 0.146 deg south (26 years of precession in declination, 20"/yr).
    # The almanac's equinox is the apparent Sun's: annual aberration (20.5" along the ecliptic)
    # moves the geometric Sun's declination by 8" then.
    jd = julian_date("2026-03-20T14:46:00Z")  # March equinox 2026
    s = sun_position_i(jd)
    s = cirs_from_gcrs(jd) @ apparent_directions(s / np.linalg.norm(s), earth_velocity_i(jd))
    assert np.degrees(np.arcsin(s[2])) == pytest.approx(0.0, abs=0.0005)
    s = sun_position_i(jd)
    assert np.degrees(np.arcsin(s[2] / np.linalg.norm(s))) == pytest.approx(-0.146, abs=0.003)
    jd = julian_date("2026-06-21T08:24:00Z")  # June solstice 2026
    s = cirs_from_gcrs(jd) @ sun_position_i(jd)
    assert np.degrees(np.arcsin(s[2] / np.linalg.norm(s))) == pytest.approx(23.436, abs=0.002)
    assert np.linalg.norm(s) == pytest.approx(1.016 * 1.495978707e11, rel=0.001)  # near aphelion


def test_moon_distance_and_declination_bounds():
    jd0 = julian_date("2026-01-01T00:00:00Z")
    m = np.array([moon_position_i(jd0 + d) for d in np.arange(0, 60, 0.25)])
    dist = np.linalg.norm(m, axis=1) / 1e3
    assert 355000 < dist.min() < 370000 and 400000 < dist.max() < 407000
    dec = np.degrees(np.arcsin(m[:, 2] / np.linalg.norm(m, axis=1)))
    assert np.abs(dec).max() < 29.0  # 2026 is near a major lunar standstill (~28.5 deg)


def _disc_fraction_by_ray_casting(r_sat, r_sun, n=40000, seed=0):
    """Independent shadow: the share of points on the solar disc visible past the Earth."""
    rng = np.random.default_rng(seed)
    d = r_sun - r_sat
    dn = np.linalg.norm(d)
    u = d / dn
    e1 = np.cross(u, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    rad = R_SUN_M * np.sqrt(rng.uniform(0, 1, n))
    ang = rng.uniform(0, 2 * np.pi, n)
    pts = r_sun + rad[:, None] * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
    ray = pts - r_sat
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    b = ray @ r_sat
    c = r_sat @ r_sat - R_EARTH_M**2
    disc = b * b - c
    hit = (disc > 0) & (-b - np.sqrt(np.maximum(disc, 0)) > 0)
    return 1.0 - hit.mean()


def test_conical_shadow_matches_ray_casting_through_penumbra():
    r_sun = np.array([1.496e11, 0.0, 0.0])
    r = R_EARTH_M + 500e3
    # Walk through the penumbra at the shadow boundary.
    for ang_deg in np.linspace(108.0, 111.0, 13):
        a = np.radians(ang_deg)
        r_sat = r * np.array([np.cos(a), np.sin(a), 0.0])
        nu = illumination_fraction(r_sat, r_sun, "conical")
        assert nu == pytest.approx(_disc_fraction_by_ray_casting(r_sat, r_sun), abs=0.01)


def test_eclipse_fraction_of_orbit_matches_geometry():
    # Circular orbit with beta angle beta: in cylindrical shadow for a fraction
    # acos(sqrt(h^2 + 2 R h) / (r cos beta)) / pi of the period (Wertz 1978, eq. 3-21).
    for beta_deg in (0.0, 30.0, 60.0):
        h, r = 500e3, R_EARTH_M + 500e3
        beta = np.radians(beta_deg)
        r_sun = 1.496e11 * np.array([np.cos(beta), 0.0, np.sin(beta)])
        orbit = KeplerOrbit(
            KeplerElements(altitude_km=500, inclination_deg=90.0, raan_deg=90.0, j2=False)
        )
        # raan 90 and i 90: the orbit plane is the x-z plane rotated so its normal is -x...
        ts = np.linspace(0, orbit.period_s, 20001)[:-1]
        pos = np.array([orbit.state_i(t)[0] for t in ts])
        normal = np.cross(pos[0], pos[1])
        normal /= np.linalg.norm(normal)
        # Put the Sun at beta out of this plane.
        in_plane = (
            np.cross(normal, [0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([1.0, 0, 0])
        )
        in_plane /= np.linalg.norm(in_plane)
        r_sun = 1.496e11 * (np.cos(beta) * in_plane + np.sin(beta) * normal)
        shadow = np.array([illumination_fraction(p, r_sun, "cylindrical") == 0.0 for p in pos])
        arg = np.sqrt(h * h + 2 * R_EARTH_M * h) / (r * np.cos(beta))
        expected = np.arccos(arg) / np.pi if arg < 1 else 0.0
        assert shadow.mean() == pytest.approx(expected, abs=2e-4)


def test_density_and_dipole_field_magnitudes():
    assert atmosphere_density_kg_m3(400e3) == pytest.approx(3.725e-12, rel=1e-9)
    assert atmosphere_density_kg_m3(450e3) < atmosphere_density_kg_m3(400e3)
    jd = julian_date("2026-01-01T00:00:00Z")
    b_pole = np.linalg.norm(magnetic_field_i([0, 0, R_EARTH_M], jd, "dipole"))
    b_eq = np.linalg.norm(magnetic_field_i([R_EARTH_M, 0, 0], jd, "dipole"))
    assert 2 * 29000e-9 < b_pole + b_eq < 3.3 * 29800e-9  # dipole: pole ~ 2x equator
    assert 25e-6 < b_eq < 40e-6
    # Field at 500 km falls as (R/r)^3
    b_high = np.linalg.norm(magnetic_field_i([0, 0, R_EARTH_M + 500e3], jd, "dipole"))
    b_low = np.linalg.norm(magnetic_field_i([0, 0, R_EARTH_M], jd, "dipole"))
    assert b_high / b_low == pytest.approx((R_EARTH_M / (R_EARTH_M + 500e3)) ** 3, rel=0.05)


def test_bad_orbit_input():
    with pytest.raises(ConfigError, match="orbit.eccentricity"):
        KeplerElements(eccentricity=1.2)
    with pytest.raises(ConfigError, match="orbit.altitude_km.*perigee above 100 km"):
        KeplerElements(altitude_km=50)
    with pytest.raises(ConfigError, match="epoch_utc.*ISO-8601"):
        julian_date("yesterday")


@pytest.mark.parametrize("field", ["igrf", "dipole"])
def test_environment_row_field_sun_and_moon_are_the_exact_ones(field):
    from citlalli.sim.environment import EnvironmentConfig, environment_model
    from citlalli.sim.world import ENV_B, ENV_MOON, ENV_SUN, environment_row

    jd = julian_date("2026-03-20T00:00:00Z") + 0.37
    r, v = np.array([7.0e6, 1.0e5, 3.0e5]), np.array([0.0, 7.5e3, 0.0])
    model = environment_model(EnvironmentConfig(magnetic_field=field, atmosphere="exponential"))
    e = environment_row(r, v, jd, model, True)
    b = magnetic_field_i(r, jd, field)  # through ERFA's exact ITRS
    np.testing.assert_allclose(e[ENV_B : ENV_B + 3], b, rtol=0, atol=1e-9 * np.linalg.norm(b))
    np.testing.assert_allclose(e[ENV_SUN : ENV_SUN + 3] + r, sun_position_i(jd))
    np.testing.assert_allclose(e[ENV_MOON : ENV_MOON + 3] + r, moon_position_i(jd))
    # The field turns with the Earth: after one sidereal day (ERA +2 pi) it repeats.
    jd2 = jd + 86164.0989 / 86400.0
    np.testing.assert_allclose(magnetic_field_i(r, jd2, field), b, rtol=2e-4)
