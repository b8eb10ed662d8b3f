"""The pointing modes' references against hand computations: nadir from r and v, the Sun
from the ephemeris, a ground site's elevation; their rates against differentiated attitudes."""

import math

import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.rotations import attitude_error, quat_to_matrix
from citlalli.scenarios.control.pointing import (
    NadirPointing,
    SunPointing,
    TargetPointing,
    nadir_reference,
    pointing_reference,
    sun_reference,
    target_reference,
)
from citlalli.sim.constants import AU_M, MU_EARTH_M3_S2, R_EARTH_M
from citlalli.sim.ephemeris import sun_position_i
from citlalli.sim.frames import itrs_from_gcrs
from citlalli.sim.orbit import KeplerElements, KeplerOrbit
from citlalli.timeutil import julian_date

EPOCH = "2026-03-20T00:00:00Z"


def numeric_rate_b(ref_at, t, h=0.5) -> np.ndarray:
    """``w_b`` from the references at ``t +- h``: ``q(t+h) = q(t-h) Exp(2 h w_b)``."""
    return attitude_error(ref_at(t + h).q_ib, ref_at(t - h).q_ib) / (2 * h)


def test_nadir_by_hand_on_a_circular_equatorial_orbit():
    R, V = R_EARTH_M + 500e3, math.sqrt(MU_EARTH_M3_S2 / (R_EARTH_M + 500e3))
    ref = nadir_reference(0.0, [R, 0.0, 0.0], [0.0, V, 0.0], None, NadirPointing())
    # Body +Z to nadir (-x), +X along the velocity (+y), +Y = Z x X = -z (the orbit's -normal).
    np.testing.assert_allclose(
        quat_to_matrix(ref.q_ib), [[0, 0, -1], [1, 0, 0], [0, -1, 0]], atol=1e-15
    )
    np.testing.assert_allclose(
        ref.w_b, [0.0, -V / R, 0.0], atol=1e-18
    )  # one turn a period about -Y


def test_nadir_rate_is_the_derivative_of_its_attitude_on_an_eccentric_orbit():
    orbit = KeplerOrbit(
        KeplerElements(altitude_km=600, eccentricity=0.05, inclination_deg=63.4, raan_deg=40,
                       arg_perigee_deg=30, j2=False)
    )  # fmt: skip
    params = NadirPointing(primary_axis_b=(0, 1, 0), secondary_axis_b=(1, 0, 1))

    def ref_at(t):
        return nadir_reference(t, *orbit.state_i(t), None, params)

    for t in (0.0, 1000.0, 2500.0):
        ref = ref_at(t)
        r, v = orbit.state_i(t)
        R = quat_to_matrix(ref.q_ib)
        np.testing.assert_allclose(R @ [0, 1, 0], -r / np.linalg.norm(r), atol=1e-14)
        assert (R @ np.array([1, 0, 1])) @ v > 0
        np.testing.assert_allclose(ref.w_b, numeric_rate_b(ref_at, t), atol=2e-9)


def test_sun_pointing_by_hand_with_north_constraint():
    r, v = np.array([7e6, 0.0, 0.0]), np.array([0.0, 7.5e3, 0.0])
    sun = np.array([AU_M + 7e6, 0.0, 0.0])  # the Sun exactly along +x from the spacecraft
    ref = sun_reference(0.0, r, v, sun, SunPointing(constraint="north"))
    # +Z_b to the Sun (+x), +X_b to the north (+z), +Y_b = Z x X = -y.
    np.testing.assert_allclose(
        quat_to_matrix(ref.q_ib), [[0, 0, 1], [0, -1, 0], [1, 0, 0]], atol=1e-15
    )
    # The Sun turns by -v / |sun - r| about +z_i as the spacecraft moves: +z_i is +X_b.
    np.testing.assert_allclose(ref.w_b, [-7.5e3 / AU_M, 0.0, 0.0], atol=1e-13)


@pytest.mark.parametrize("constraint", ["orbit_normal", "north", "nadir"])
def test_sun_pointing_from_the_ephemeris(constraint):
    orbit = KeplerOrbit(
        KeplerElements(altitude_km=500, inclination_deg=97.4, raan_deg=10, j2=False)
    )
    jd0 = julian_date(EPOCH)
    params = SunPointing(
        primary_axis_b=(0, 0, -1), secondary_axis_b=(0, 1, 0), constraint=constraint
    )

    def ref_at(t):
        return sun_reference(t, *orbit.state_i(t), sun_position_i(jd0 + t / 86400.0), params)

    t = 700.0
    r, v = orbit.state_i(t)
    s = sun_position_i(jd0 + t / 86400.0) - r
    s /= np.linalg.norm(s)
    c = {"orbit_normal": np.cross(r, v), "north": np.array([0, 0, 1.0]), "nadir": -r}[constraint]
    R = quat_to_matrix(ref_at(t).q_ib)
    np.testing.assert_allclose(R @ [0, 0, -1], s, atol=1e-14)
    second = R @ [0, 1, 0]
    # The secondary axis is the constraint's component across the Sun line, normalized.
    across = c - (c @ s) * s
    np.testing.assert_allclose(second, across / np.linalg.norm(across), atol=1e-12)
    # The rate with the Sun held where it is at t (what the reference assumes) ...
    sun_t = sun_position_i(jd0 + t / 86400.0)
    w_fixed_sun = numeric_rate_b(lambda u: sun_reference(u, *orbit.state_i(u), sun_t, params), t)
    np.testing.assert_allclose(ref_at(t).w_b, w_fixed_sun, atol=2e-9)
    # ... and the Sun's own apparent motion it neglects: ~1 deg a day, 2e-7 rad/s.
    assert np.linalg.norm(ref_at(t).w_b - numeric_rate_b(ref_at, t)) < 3e-7


def _site_frame(lat_deg, lon_deg, jd):
    R = itrs_from_gcrs(jd)
    la, lo = np.radians(lat_deg), np.radians(lon_deg)
    up = np.array([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)])
    east = np.array([-np.sin(lo), np.cos(lo), 0.0])
    return R.T @ up, R.T @ east


def test_target_elevation_by_hand_at_an_equatorial_site():
    jd = julian_date(EPOCH)
    params = TargetPointing(lat_deg=0.0, lon_deg=0.0, epoch_utc=EPOCH, min_elevation_deg=10.0)
    up, east = _site_frame(0.0, 0.0, jd)
    site = R_EARTH_M * up  # on the equator the WGS-84 site is at the equatorial radius
    v = 7.6e3 * np.cross(up, east)
    for el_deg in (90.0, 30.0, 5.0):
        el = np.radians(el_deg)
        r = site + 1.0e6 * (np.cos(el) * east + np.sin(el) * up)
        ref = target_reference(0.0, r, v, None, params)
        assert ref.elevation_deg == pytest.approx(el_deg, abs=1e-6)
        assert ref.tracking == (el_deg >= 10.0)
        los = (site - r) / np.linalg.norm(site - r)
        np.testing.assert_allclose(quat_to_matrix(ref.q_ib) @ [0, 0, 1], los, atol=1e-6)


def test_target_rate_through_a_pass():
    # A 500 km polar orbit over a site at its sub-satellite point at t = 0.
    orbit = KeplerOrbit(KeplerElements(altitude_km=500, inclination_deg=90.0, j2=False))
    jd = julian_date(EPOCH)
    r0, _ = orbit.state_i(0.0)
    site_itrs = itrs_from_gcrs(jd) @ r0
    lat = np.degrees(np.arcsin(site_itrs[2] / np.linalg.norm(site_itrs)))
    lon = np.degrees(np.arctan2(site_itrs[1], site_itrs[0]))
    params = TargetPointing(lat_deg=lat, lon_deg=lon, epoch_utc=EPOCH)

    def ref_at(t):
        return target_reference(t, *orbit.state_i(t), None, params)

    assert ref_at(0.0).elevation_deg > 85.0
    for t in (-120.0, 0.0, 150.0):
        ref = ref_at(t)
        assert ref.tracking
        # The test's own difference (h = 0.5 s) errs by ~h^2 |w|^3 / 6 near the zenith.
        np.testing.assert_allclose(ref.w_b, numeric_rate_b(ref_at, t), rtol=2e-4, atol=1e-7)
    assert np.linalg.norm(ref_at(0.0).w_b) > 0.01  # ~0.9 deg/s overhead at 500 km
    assert not ref_at(900.0).tracking


def test_pointing_modes_and_bad_parameters():
    R, V = R_EARTH_M + 500e3, 7.6e3
    a = pointing_reference("nadir", 0.0, [R, 0, 0], [0, V, 0], None, NadirPointing())
    np.testing.assert_array_equal(
        a.q_ib, nadir_reference(0.0, [R, 0, 0], [0, V, 0], None, NadirPointing()).q_ib
    )
    with pytest.raises(ConfigError, match="timeline.mode"):
        pointing_reference("lvlh", 0.0, [R, 0, 0], [0, V, 0], None, NadirPointing())
    with pytest.raises(ConfigError, match="secondary_axis_b.*not parallel"):
        NadirPointing(primary_axis_b=(0, 0, 1), secondary_axis_b=(0, 0, -2))
    with pytest.raises(ConfigError, match="constraint"):
        SunPointing(constraint="moon")
    with pytest.raises(ConfigError, match="timeline.lat_deg"):
        TargetPointing(lat_deg=95.0, lon_deg=0.0, epoch_utc=EPOCH)


# The compiled kernels (scenarios/control/pointing_kernels.py) against these plain references
def _orbit_states():
    orbit = KeplerOrbit(
        KeplerElements(altitude_km=500, eccentricity=0.01, inclination_deg=97.4, raan_deg=120,
                       arg_perigee_deg=10, j2=False)
    )  # fmt: skip
    return [(t, *orbit.state_i(t)) for t in (0.0, 700.0, 2900.0, 5100.0)]


@pytest.mark.parametrize(
    "params",
    [
        NadirPointing(),
        NadirPointing(primary_axis_b=(0, 1, 0), secondary_axis_b=(1, 0, 1)),
        SunPointing(),
        SunPointing(primary_axis_b=(1, 0, 0), secondary_axis_b=(0, 0, 1), constraint="north"),
        SunPointing(primary_axis_b=(0, -1, 0), secondary_axis_b=(0, 0, 1), constraint="nadir"),
        TargetPointing(lat_deg=48.1, lon_deg=11.6, epoch_utc=EPOCH, alt_m=600.0),
        TargetPointing(
            lat_deg=-33.9,
            lon_deg=-70.7 + 360.0,
            epoch_utc=EPOCH,
            dut1_s=0.3,
            primary_axis_b=(0, 0, -1),
            secondary_axis_b=(0, 1, 0),
        ),
    ],
    ids=["nadir", "nadir-axes", "sun", "sun-north", "sun-nadir", "target", "target-axes"],
)
def test_compiled_kernels_agree_with_the_plain_references(params):
    from citlalli.scenarios.control.pointing_kernels import (
        nadir_kernel,
        pointing_row,
        sun_kernel,
        target_kernel,
    )

    pp = pointing_row(params)
    for t, r, v in _orbit_states():
        sun = sun_position_i(julian_date(EPOCH) + t / 86400.0)
        if isinstance(params, NadirPointing):
            ref, (q, w) = nadir_reference(t, r, v, sun, params), nadir_kernel(r, v, pp)
        elif isinstance(params, SunPointing):
            ref, (q, w) = sun_reference(t, r, v, sun, params), sun_kernel(r, v, sun, pp)
        else:
            ref = target_reference(t, r, v, sun, params)
            q, w, el = target_kernel(t, r, v, pp)
            # the site from the interpolated C and the ERA against ERFA's c2t06a: < 1 mas
            assert abs(el - ref.elevation_deg) < 1e-6
        assert q[0] >= 0.0 and abs(np.linalg.norm(q) - 1.0) < 1e-15
        # rad: 4 mas, the ERA of one float64 Julian date (~40 us of the Earth's turn: 3 mas)
        assert np.linalg.norm(attitude_error(q, ref.q_ib)) < 2e-8
        # rad/s; a target's: the 2e-8 rad of the attitude turn its ~5e-3 rad/s by 1e-10
        atol = 1e-10 if isinstance(params, TargetPointing) else 1e-12
        np.testing.assert_allclose(w, ref.w_b, rtol=0, atol=atol)


def test_orbit_at_carries_the_environment_state_to_the_tick():
    from citlalli.scenarios.control.pointing_kernels import orbit_at

    orbit = KeplerOrbit(KeplerElements(altitude_km=500, eccentricity=0.0, j2=False))
    r0, v0 = orbit.state_i(10.0)
    for dt in (0.0, 0.3, 0.9):
        r, v = orbit_at(10.0 + dt, 1.0, r0, v0)
        r_true, v_true = orbit.state_i(10.0 + dt)
        assert np.linalg.norm(r - r_true) < 1e-5  # m: the dt^4 term
        assert np.linalg.norm(v - v_true) < 1e-5  # m/s: the dt^3 term


@pytest.mark.parametrize(
    "entry, message",
    [
        ({"mode": "target", "lat_deg": 91.0, "lon_deg": 0.0}, "timeline[0].lat_deg = 91"),
        ({"mode": "target", "lon_deg": 0.0}, "timeline[0].lat_deg"),
        ({"mode": "nadir", "lat_deg": 10.0}, 'only with mode = "target"'),
        ({"mode": "hold", "primary_axis_b": [0, 0, 1]}, 'only with mode = "nadir" or "sun"'),
        ({"mode": "sun", "constraint": "moon"}, "orbit_normal, north, nadir"),
        (
            {"mode": "nadir", "primary_axis_b": [0, 0, 1], "secondary_axis_b": [0, 0, 2]},
            "not parallel",
        ),
        ({"mode": "sun", "ra_deg": 10.0, "dec_deg": 0.0}, "no inertial target"),
    ],
)
def test_timeline_pointing_entries_refused_with_field_and_range(entry, message):
    from citlalli.scenarios.schema import parse_timeline

    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_timeline([{"t_s": 0.0, **entry}], 100.0, EPOCH)


def test_timeline_pointing_entries_take_the_dataclasses_defaults():
    from citlalli.scenarios.schema import parse_timeline

    tl = parse_timeline(
        [{"t_s": 0.0, "mode": "nadir"}, {"t_s": 1.0, "mode": "sun"},
         {"t_s": 2.0, "mode": "target", "lat_deg": 10, "lon_deg": 20}], 100.0, EPOCH,
    )  # fmt: skip
    assert tl[0].pointing == NadirPointing()
    assert tl[1].pointing == SunPointing()
    assert tl[2].pointing == TargetPointing(lat_deg=10.0, lon_deg=20.0, epoch_utc=EPOCH)
