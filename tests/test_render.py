"""The star camera against independent geometry and photometry."""

import math

import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.random import stream
from citlalli.startracker.camera import (
    CameraGeometry,
    pointing_from_q_ic,
    q_ic_from_pointing,
)
from citlalli.startracker.catalog import CatalogConfig, build_catalog, unit_to_radec
from citlalli.startracker.reasons import Reason
from citlalli.startracker.render import StarRenderer
from citlalli.startracker.sensor import (
    OpticsConfig,
    SensorConfig,
    StarCameraConfig,
    star_camera_preset,
)

CAT = build_catalog(CatalogConfig(mag_limit=7.5))
QUIET_SENSOR = SensorConfig(prnu=0.0, dsnu_e_per_s=0.0, hot_pixel_fraction=0.0)


def renderer(cfg=None, seed=1):
    return StarRenderer(
        cfg or star_camera_preset("narrow-10deg"), CAT, stream(seed, "camera_noise")
    )


def test_star_on_the_boresight_lands_on_the_principal_point():
    cfg = star_camera_preset("narrow-10deg", principal_offset_px=(3.2, -4.7))
    r = renderer(cfg)
    k = CAT.index_of(27989)  # Betelgeuse
    ra, dec = (math.degrees(x) for x in unit_to_radec(CAT.u_i[k]))
    frame = r.render(q_ic_from_pointing(ra, dec, 33.0), noise=False)
    j = int(np.flatnonzero(frame.truth.hip == 27989)[0])
    g = r.geometry
    assert abs(frame.truth.u[j] - g.cx) < 0.01 and abs(frame.truth.v[j] - g.cy) < 0.01
    assert g.cx == pytest.approx(511.5 + 3.2) and g.cy == pytest.approx(511.5 - 4.7)


def gnomonic_uv(ra, dec, ra0, dec0, roll, fx, fy, cx, cy):
    """Standard coordinates (xi east, eta north) of the tangent-plane projection, turned into
    pixels for a camera with north up and east left at roll 0 (docs: roll convention)."""
    cosc = np.sin(dec0) * np.sin(dec) + np.cos(dec0) * np.cos(dec) * np.cos(ra - ra0)
    xi = np.cos(dec) * np.sin(ra - ra0) / cosc
    eta = (np.cos(dec0) * np.sin(dec) - np.sin(dec0) * np.cos(dec) * np.cos(ra - ra0)) / cosc
    x, y = -xi, -eta  # c-frame x (columns, west) and y (rows, south) at roll 0
    xr = x * np.cos(roll) + y * np.sin(roll)
    yr = -x * np.sin(roll) + y * np.cos(roll)
    return cx + fx * xr, cy + fy * yr


def test_truth_pixels_equal_an_independent_gnomonic_projection():
    cfg = star_camera_preset("wide-20deg", fov_v_deg=18.0, principal_offset_px=(1.5, -2.0))
    r = renderer(cfg)
    g = r.geometry
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(25):
        ra0, dec0, roll = (
            rng.uniform(0, 360),
            math.degrees(math.asin(rng.uniform(-0.99, 0.99))),
            rng.uniform(-180, 180),
        )
        frame = r.render(q_ic_from_pointing(ra0, dec0, roll), noise=False)
        t = frame.truth
        ra, dec = unit_to_radec(CAT.u_i[[CAT.index_of(h) for h in t.hip[t.in_image]]])
        u, v = gnomonic_uv(
            ra,
            dec,
            math.radians(ra0),
            math.radians(dec0),
            math.radians(roll),
            g.fx,
            g.fy,
            g.cx,
            g.cy,
        )
        np.testing.assert_allclose(t.u[t.in_image], u, atol=1e-6)
        np.testing.assert_allclose(t.v[t.in_image], v, atol=1e-6)
        checked += int(t.in_image.sum())
    assert checked > 500


def test_pointing_round_trip():
    for ra, dec, roll in [(10, 20, 0), (100, -45, 30), (355, 80, -170), (200, 0, 179)]:
        np.testing.assert_allclose(
            pointing_from_q_ic(q_ic_from_pointing(ra, dec, roll)), (ra, dec, roll), atol=1e-9
        )


def test_distortion_round_trip_and_distorted_truth():
    g = CameraGeometry.from_fov(20.0, 1024, 768, distortion=(-0.25, 0.08, 5e-4, -3e-4, 0.01))
    rng = np.random.default_rng(3)
    uv = rng.uniform([0, 0], [1023, 767], (2000, 2))
    back, _ = g.project(g.pixels_to_vectors(uv))
    assert np.abs(back - uv).max() < 1e-3
    # OpenCV's model: x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
    v = g.pixels_to_vectors(uv[:5])
    x, y = v[:, 0] / v[:, 2], v[:, 1] / v[:, 2]
    k1, k2, p1, p2, k3 = g.distortion
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    np.testing.assert_allclose(g.fx * xd + g.cx, uv[:5, 0], atol=1e-6)
    np.testing.assert_allclose(g.fy * yd + g.cy, uv[:5, 1], atol=1e-6)


def test_compiled_pinhole_rays_equal_the_numpy_statement():
    g = CameraGeometry.from_fov(17.0, 1024, 768, fov_v_deg=13.0, principal_offset_px=(3, -2))
    uv = np.random.default_rng(4).uniform([-50, -50], [1100, 800], (500, 2))
    a, b = g.pixels_to_vectors(uv), g.pixels_to_vectors(uv, compiled=False)
    np.testing.assert_allclose(a, b, rtol=0, atol=4.5e-16)  # an ulp or two
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-15)
    assert g.pixels_to_vectors(uv[:0]).shape == (0, 3)
    np.testing.assert_array_equal(g.pixels_to_vectors(uv[:, ::-1][:, ::-1]), a)  # strided


def test_half_diagonal_in_closed_form_equals_the_corner_rays():
    """The pinhole's closed form against the angle of the corners' unprojected rays (which
    the distorted camera still uses), square and not, centred and not."""
    for g in (
        CameraGeometry.from_fov(15.0, 1024, 1024),
        CameraGeometry.from_fov(40.0, 1024, 768, fov_v_deg=29.0, principal_offset_px=(7, -3)),
    ):
        corners = np.array([[-0.5, -0.5], [g.width - 0.5, -0.5], [-0.5, g.height - 0.5],
                            [g.width - 0.5, g.height - 0.5]])  # fmt: skip
        rays = float(np.arccos(g.pixels_to_vectors(corners)[:, 2]).max()) * 1.02
        assert g.half_diagonal_rad == pytest.approx(rays, rel=1e-12)


def _isolated_bright_star(r, q_ic, min_sep_px=25):
    frame = r.render(q_ic, noise=False)
    t = frame.truth
    ok = (
        t.in_image
        & (t.u > 40)
        & (t.u < r.geometry.width - 40)
        & (t.v > 40)
        & (t.v < r.geometry.height - 40)
    )
    for j in np.flatnonzero(ok)[np.argsort(t.mag[ok])]:
        d = np.hypot(t.u - t.u[j], t.v - t.v[j])
        if np.sort(d)[1] > min_sep_px and t.electrons[j] < 0.3 * r.config.sensor.full_well_e * 10:
            return frame, j
    raise AssertionError("no isolated star")


def test_spot_sum_equals_photoelectrons_within_one_percent():
    cfg = star_camera_preset("narrow-10deg", sensor=QUIET_SENSOR)
    r = renderer(cfg)
    frame, j = _isolated_bright_star(r, q_ic_from_pointing(120.0, 30.0, 10.0))
    bg = r.render(q_ic_from_pointing(120.0, 30.0, 10.0), noise=False)  # same frame
    t = frame.truth
    u, v = int(round(t.u[j])), int(round(t.v[j]))
    s = cfg.sensor
    empty = np.floor(
        r.background_dn().astype(np.float64)
    )  # the noiseless background as read out, DN
    win = (slice(v - 8, v + 9), slice(u - 8, u + 9))
    total_e = ((bg.image[win].astype(float) - empty[win]) * s.gain_e_per_dn).sum()
    assert total_e == pytest.approx(t.electrons[j], rel=0.01)


def test_smear_length_equals_rate_times_exposure_over_ifov():
    cfg = star_camera_preset("narrow-10deg", sensor=QUIET_SENSOR)
    r = renderer(cfg)
    q = q_ic_from_pointing(120.0, 30.0, 10.0)
    _, j = _isolated_bright_star(r, q, min_sep_px=60)
    w_c = np.array([0.004, -0.012, 0.0003])
    frame = r.render(q, w_c=w_c, noise=False)
    t = frame.truth
    expected = (
        np.linalg.norm(np.cross(w_c, [0, 0, 1])) * cfg.optics.exposure_s / r.geometry.ifov_rad
    )
    assert frame.smear_px[j] == pytest.approx(expected, rel=0.02)
    # And measured from the image: along-track variance = L^2/12 + across-track variance.
    u, v = int(round(t.u[j])), int(round(t.v[j]))
    h = 20
    win = frame.image[v - h : v + h + 1, u - h : u + h + 1].astype(float) - np.floor(
        r.background_dn()[v - h : v + h + 1, u - h : u + h + 1]
    )
    yy, xx = np.mgrid[-h : h + 1, -h : h + 1]
    wsum = win.sum()
    mx, my = (win * xx).sum() / wsum, (win * yy).sum() / wsum
    cov = (
        np.array(
            [
                [(win * (xx - mx) ** 2).sum(), (win * (xx - mx) * (yy - my)).sum()],
                [(win * (xx - mx) * (yy - my)).sum(), (win * (yy - my) ** 2).sum()],
            ]
        )
        / wsum
    )
    ev = np.linalg.eigvalsh(cov)
    measured = math.sqrt(12.0 * (ev[1] - ev[0]))
    assert measured == pytest.approx(expected, rel=0.02)


def test_snr_at_the_magnitude_limit_matches_shot_plus_read_noise():
    # A small detector with the narrow camera's pixel scale; a lone mag-6.5 star at its centre.
    base = star_camera_preset("narrow-10deg")
    fov = math.degrees(2 * math.atan(64 / base.geometry().fx))
    cfg = base.with_(width=128, height=128, fov_deg=fov, sensor=QUIET_SENSOR, render_mag_limit=7.5)
    r = renderer(cfg, seed=5)
    # Find a pointing with a star of mag 6.3-6.7 near the centre and nothing else nearby.
    target = np.flatnonzero((CAT.mag > 6.3) & (CAT.mag < 6.7))
    for k in target:
        ra, dec = (math.degrees(x) for x in unit_to_radec(CAT.u_i[k]))
        f0 = r.render(q_ic_from_pointing(ra, dec, 0.0), noise=False)
        if f0.truth.in_image.sum() == 1:
            break
    mag = CAT.mag[k]
    j = int(np.flatnonzero(f0.truth.in_image)[0])
    assert f0.truth.hip[j] == CAT.hip[k]
    s, o = cfg.sensor, cfg.optics
    c = 63.5
    ap = (slice(60, 68), slice(60, 68))  # 8 x 8 aperture around the star
    n_pix = 64
    mean_bg = r.background_dn()[ap].astype(float) - 0.5
    sums = []
    for _ in range(400):
        f = r.render(q_ic_from_pointing(ra, dec, 0.0))
        sums.append(((f.image[ap].astype(float) - mean_bg) * s.gain_e_per_dn).sum())
    sums = np.array(sums)
    snr_measured = sums.mean() / sums.std()
    signal = cfg.electrons(mag) * _fraction_in_aperture(
        f0.truth.u[j] - c, f0.truth.v[j] - c, o.psf_sigma_px
    )
    b = (s.dark_current_e_per_s + cfg.sky_e_per_px_s()) * o.exposure_s
    var = signal + n_pix * (b + s.read_noise_e**2 + s.gain_e_per_dn**2 / 12.0)
    snr_analytic = signal / math.sqrt(var)
    print(f"SNR measured {snr_measured:.3f} analytic {snr_analytic:.3f} mag {mag:.2f}")
    assert snr_measured == pytest.approx(snr_analytic, rel=0.10)
    assert sums.mean() == pytest.approx(signal, rel=0.05)


def _fraction_in_aperture(du, dv, sigma):
    from scipy.special import erf

    def frac(d):
        lo, hi = -4.0 - 0.5 - d + 0.5, 4.0 - 0.5 - d + 0.5  # pixels 60..67 around 63.5
        return 0.5 * (erf(hi / (sigma * math.sqrt(2))) - erf(lo / (sigma * math.sqrt(2))))

    return frac(du) * frac(dv)


def test_same_seed_same_frame_and_noise_differs_between_seeds():
    q = q_ic_from_pointing(50.0, 10.0, 5.0)
    a = renderer(seed=3).render(q, w_c=(0.001, 0, 0)).image
    b = renderer(seed=3).render(q, w_c=(0.001, 0, 0)).image
    c = renderer(seed=4).render(q, w_c=(0.001, 0, 0)).image
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.dtype == np.uint16


def test_eight_bit_sensor_gives_uint8():
    cfg = star_camera_preset("narrow-10deg", sensor=SensorConfig(adc_bits=8, gain_e_per_dn=53.0))
    assert renderer(cfg).render(q_ic_from_pointing(0, 0, 0)).image.dtype == np.uint8


def test_sun_in_the_exclusion_cone_blinds_and_earth_hides_stars():
    r = renderer()
    q = q_ic_from_pointing(80.0, 20.0, 0.0)
    boresight = np.array(
        [
            math.cos(math.radians(20)) * math.cos(math.radians(80)),
            math.cos(math.radians(20)) * math.sin(math.radians(80)),
            math.sin(math.radians(20)),
        ]
    )
    side = np.cross(boresight, [0, 0, 1.0])
    side /= np.linalg.norm(side)
    sun = math.cos(math.radians(30)) * boresight + math.sin(math.radians(30)) * side  # 30 deg off
    f = r.render(q, sun_i=sun)
    assert Reason.SUN_IN_FOV in f.blinded_by
    assert np.median(f.image) > 0.5 * r.config.sensor.max_dn  # washed out
    far = math.cos(math.radians(100)) * boresight + math.sin(math.radians(100)) * side
    f2 = r.render(q, sun_i=far)
    assert f2.blinded_by == () and f2.stray_light_e_per_px_s < 1e-3
    # Earth straight ahead, 500 km below: the stars behind its disc are occluded.
    r_i = -(6378137.0 + 500e3) * boresight
    f3 = r.render(q, r_i=r_i)
    assert Reason.EARTH_IN_FOV in f3.blinded_by
    assert f3.truth.occluded.all() and len(f3.truth) > 0


def test_bad_camera_input_names_the_parameter():
    with pytest.raises(ConfigError, match="fov_deg"):
        CameraGeometry.from_fov(0.0, 1024, 1024)
    with pytest.raises(ConfigError, match="fov_deg"):
        CameraGeometry.from_fov(180.0, 1024, 1024)
    with pytest.raises(ConfigError, match="width"):
        CameraGeometry.from_fov(10.0, 0, 1024)
    with pytest.raises(ConfigError, match="camera.fov_deg"):
        StarCameraConfig(fov_deg=-3)
    with pytest.raises(ConfigError, match="camera.height"):
        StarCameraConfig(height=0)
    with pytest.raises(
        ConfigError, match=r"camera.preset.*one of lis-15deg, narrow-10deg, wide-20deg"
    ):
        star_camera_preset("st-999")
    with pytest.raises(ConfigError, match="optics.exposure_s"):
        OpticsConfig(exposure_s=0)
