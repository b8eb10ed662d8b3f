"""Centroiding against the renderer's truth and the Cramer-Rao bound."""

import math

import numpy as np
import pytest
from scipy.special import erf

from citlalli.errors import ConfigError
from citlalli.random import stream
from citlalli.rotations import quat_normalize
from citlalli.startracker.catalog import CatalogConfig, build_catalog
from citlalli.startracker.centroid import CentroidConfig, find_centroids
from citlalli.startracker.render import StarRenderer
from citlalli.startracker.sensor import star_camera_preset

CAT = build_catalog(CatalogConfig(mag_limit=7.0))


def _pixel_integrated(first: int, stop: int, mu: np.ndarray, sigma: float) -> np.ndarray:
    """Fraction of a 1-D gaussian (means ``mu`` (k,), std ``sigma``) in pixels
    ``first .. stop - 1`` (pixel ``j`` spans ``[j - 1/2, j + 1/2]``): shape (k, n)."""
    edges = np.arange(first, stop + 1, dtype=float) - 0.5
    cdf = erf((edges[None, :] - mu[:, None]) / (sigma * math.sqrt(2.0)))
    return 0.5 * (cdf[:, 1:] - cdf[:, :-1])


def crb_px(electrons, bg_e, read_e, sigma, u0=0.3, v0=-0.2, r=6):
    """Cramer-Rao bound of the x centre of a pixel-integrated gaussian with Poisson + read
    noise, from the Fisher information summed over the pixels (independent of the code)."""
    cols = np.arange(-r, r + 1, dtype=float)
    ex = _pixel_integrated(-r, r + 1, np.array([u0]), sigma)[0]
    ey = _pixel_integrated(-r, r + 1, np.array([v0]), sigma)[0]
    h = 1e-5
    ex2 = _pixel_integrated(-r, r + 1, np.array([u0 + h]), sigma)[0]
    mu = electrons * np.outer(ey, ex) + bg_e
    dmu = electrons * np.outer(ey, (ex2 - ex) / h)
    fisher = np.sum(dmu**2 / (mu + read_e**2))
    del cols
    return 1.0 / math.sqrt(fisher)


def test_centroid_error_at_snr_20_is_within_0_1_px_and_near_the_bound():
    cfg = star_camera_preset("lis-15deg")
    r = StarRenderer(cfg, CAT, stream(4, "camera_noise"))
    s, o = cfg.sensor, cfg.optics
    bg_e = (s.dark_current_e_per_s + cfg.sky_e_per_px_s()) * o.exposure_s
    rng = np.random.default_rng(0)
    errs, bounds = [], []
    for _ in range(40):
        f = r.render(quat_normalize(rng.standard_normal(4)))
        c = find_centroids(f.image, CentroidConfig(psf_sigma_px=0.8, gain_e_per_dn=s.gain_e_per_dn))
        t = f.truth
        vis = t.visible()
        tuv = np.stack([t.u[vis], t.v[vis]], axis=1)
        e_vis = t.electrons[vis]
        snr = e_vis / np.sqrt(e_vis + 9 * (bg_e + s.read_noise_e**2))
        for k in range(len(c)):
            d = np.linalg.norm(tuv - c.uv[k], axis=1)
            j = int(np.argmin(d))
            others = np.sort(d)[1] if len(d) > 1 else np.inf
            near_other = (
                np.sort(np.linalg.norm(tuv - tuv[j], axis=1))[1] if len(tuv) > 1 else np.inf
            )
            if d[j] < 1.5 and snr[j] >= 20 and near_other > 8 and others > 3 and not c.merged[k]:
                errs.append(c.uv[k] - tuv[j])
                bounds.append(crb_px(e_vis[j], bg_e, s.read_noise_e, o.psf_sigma_px))
    errs = np.array(errs)
    rms = float(np.sqrt(np.mean(errs**2)))  # per axis
    bound = float(np.sqrt(np.mean(np.square(bounds))))
    print(f"centroid RMS {rms:.3f} px per axis, {len(errs)} stars at SNR >= 20; CRB {bound:.3f} px")
    assert len(errs) > 300
    assert rms <= 0.1
    assert rms <= 3.0 * bound  # within a small factor of the bound (PRNU, fitted width, blends)


def test_hot_pixels_are_rejected_and_saturation_and_merges_flagged():
    img = np.full((200, 200), 100.0, np.float32)
    rng = np.random.default_rng(1)
    img += rng.normal(0, 3, img.shape).astype(np.float32)
    ey = _pixel_integrated(0, 200, np.array([50.3]), 0.9)[0]
    ex = _pixel_integrated(0, 200, np.array([60.7]), 0.9)[0]
    img += 3000 * np.outer(ey, ex)  # a star
    img[150, 150] += 2000  # a hot pixel
    ey2 = _pixel_integrated(0, 200, np.array([120.0]), 0.9)[0]
    img += 3000 * np.outer(ey2, _pixel_integrated(0, 200, np.array([40.0]), 0.9)[0])
    img += 2500 * np.outer(ey2, _pixel_integrated(0, 200, np.array([44.5]), 0.9)[0])  # a close pair
    img16 = np.clip(img, 0, 65535).astype(np.uint16)
    img16[10:13, 180:183] = 65535  # a saturated spot
    c = find_centroids(img16, CentroidConfig(psf_sigma_px=0.9))
    assert not np.any(np.hypot(c.uv[:, 0] - 150, c.uv[:, 1] - 150) < 2)  # hot pixel gone
    k = int(np.argmin(np.hypot(c.uv[:, 0] - 60.7, c.uv[:, 1] - 50.3)))
    assert np.hypot(c.uv[k, 0] - 60.7, c.uv[k, 1] - 50.3) < 0.05
    sat = np.flatnonzero(np.hypot(c.uv[:, 0] - 181, c.uv[:, 1] - 11) < 2)
    assert len(sat) == 1 and c.saturated[sat[0]]
    pair = np.flatnonzero(np.abs(c.uv[:, 1] - 120) < 2)
    assert c.merged[pair].any()
    assert np.all(np.diff(c.flux_dn) <= 0)  # brightest first
    assert len(find_centroids(img16, CentroidConfig(psf_sigma_px=0.9, max_stars=2))) == 2


def test_global_background_and_other_methods_run_and_agree():
    img = np.full((128, 128), 50.0, np.float32) + np.random.default_rng(2).normal(
        0, 2, (128, 128)
    ).astype(np.float32)
    img += 4000 * np.outer(
        _pixel_integrated(0, 128, np.array([64.2]), 0.8)[0],
        _pixel_integrated(0, 128, np.array([70.6]), 0.8)[0],
    )
    for method in ("gauss", "iwc", "border_com"):
        for bg in ("local", "global"):
            c = find_centroids(img, CentroidConfig(method=method, background=bg))
            assert abs(c.uv[0, 0] - 70.6) < 0.1 and abs(c.uv[0, 1] - 64.2) < 0.1, (method, bg)


def test_bad_centroid_input():
    with pytest.raises(ConfigError, match="centroid.method"):
        CentroidConfig(method="magic")
    with pytest.raises(ConfigError, match="image"):
        find_centroids(np.zeros((4, 4)))
    with pytest.raises(ConfigError, match="image"):
        find_centroids(np.zeros((10, 10, 2)))


def test_taking_centroids_keeps_every_per_centroid_array():
    uv = np.array([[10.0, 20.0], [30.5, 40.0], [50.0, 60.25]])
    from citlalli.startracker.camera import CameraGeometry
    from citlalli.startracker.centroid import Centroids

    c = Centroids.from_pixels(uv, (100, 100))
    c = Centroids(**{**c.__dict__, "sigma_px": np.array([0.1, 0.2, 0.3])})
    g = CameraGeometry.from_fov(10.0, 100, 100)
    v = c.with_vectors(g)
    assert v.sigma_px is c.sigma_px and v.v_c.shape == (3, 3)
    t = v.take(np.array([2, 0]))
    np.testing.assert_array_equal(t.sigma_px, [0.3, 0.1])
    np.testing.assert_array_equal(t.uv, uv[[2, 0]])
    np.testing.assert_array_equal(t.v_c, v.v_c[[2, 0]])


def test_the_gauss_fits_cholesky_solve_equals_lapack():
    from citlalli.startracker.gaussfit import spd_solve5

    rng = np.random.default_rng(5)
    for _ in range(50):
        J = rng.normal(size=(49, 5)) * rng.uniform(0.1, 1e4, 5)
        A = J.T @ J + 1e-9 * np.eye(5)
        b = rng.normal(size=5)
        lower = np.tril(A)  # all the solve reads
        np.testing.assert_allclose(spd_solve5(lower, b), np.linalg.solve(A, b), rtol=1e-8)
    np.testing.assert_array_equal(spd_solve5(-np.eye(5), np.ones(5)), np.zeros(5))


def test_the_numpy_gauss_fit_equals_the_compiled_one():
    """The fit that runs without compiled kernels (``CITLALLI_JIT=0``) against the kernel:
    spots of three widths and SNRs, a flat window (no spot) and a window of one bright pixel
    (a degenerate fit), to 1e-6 px."""
    from citlalli.startracker.gaussfit import gauss_fit_numpy, gauss_fit_windows

    rng = np.random.default_rng(8)
    k = 11
    d = np.arange(k) - (k - 1) / 2.0
    wins, du, dv = [], [], []
    for _ in range(60):
        u0, v0, s = rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5), rng.choice([0.6, 1.0, 1.8])
        ex = np.diff(0.5 * (1 + erf((np.r_[d - 0.5, d[-1] + 0.5] - u0) / (s * np.sqrt(2)))))
        ey = np.diff(0.5 * (1 + erf((np.r_[d - 0.5, d[-1] + 0.5] - v0) / (s * np.sqrt(2)))))
        flux = rng.choice([200.0, 2000.0, 20000.0])
        wins.append(10.0 + flux * np.outer(ey, ex) + rng.normal(0, 3.0, (k, k)))
        du.append(u0 + rng.normal(0, 0.3))
        dv.append(v0 + rng.normal(0, 0.3))
    wins.append(np.full((k, k), 5.0))
    one = np.zeros((k, k))
    one[5, 5] = 1000.0
    wins.append(one)
    du, dv = np.array(du + [0.0, 0.0]), np.array(dv + [0.0, 0.0])
    win = np.array(wins)
    a = gauss_fit_windows(win, d, du, dv, 1.0, 5)
    b = gauss_fit_numpy(win, d, du, dv, 1.0, 5)
    ok = np.isfinite(a[0]) & np.isfinite(a[1])
    assert ok.sum() >= 60
    np.testing.assert_array_equal(np.isfinite(b[0]), np.isfinite(a[0]))
    np.testing.assert_allclose(b[0][ok], a[0][ok], atol=1e-6)
    np.testing.assert_allclose(b[1][ok], a[1][ok], atol=1e-6)


def test_the_compiled_hot_pixel_cleaning_equals_numpy():
    from citlalli.startracker.centroid import clean_hot_pixels

    rng = np.random.default_rng(6)
    for _ in range(40):
        n, k = int(rng.integers(1, 30)), int(rng.choice([5, 7, 9]))
        win = rng.normal(0.0, 3.0, (n, k, k)).astype(np.float32)
        win += (
            200.0
            * np.exp(-((np.arange(k) - k // 2) ** 2) / 2.0)[:, None]
            * np.exp(-((np.arange(k) - k // 2) ** 2) / 2.0)[None, :]
        ).astype(np.float32)
        hot = rng.random((n, k, k)) < 0.03
        win[hot] += np.float32(500.0)
        before = win.copy()
        fast = clean_hot_pixels(win, 0.1, 6.0)
        slow = clean_hot_pixels(win, 0.1, 6.0, compiled=False)
        assert fast.dtype == slow.dtype == np.float32
        np.testing.assert_array_equal(fast, slow)
        np.testing.assert_array_equal(win, before)  # the input is not changed
    quiet = np.zeros((3, 7, 7), np.float32)
    np.testing.assert_array_equal(clean_hot_pixels(quiet, 0.1, 6.0), quiet)


def test_a_lossy_codecs_flat_background_does_not_collapse_the_noise_level():
    """JPEG flattens a quiet background to a few equal values: more than half the pixels at
    the median, so the MAD is 0 and every block edge would be a 5-sigma spot. Integer frames
    whose MAD falls below one DN take the clipped mean absolute deviation instead, never
    below the quantization's 1 / sqrt(12) DN."""
    import cv2

    from citlalli.startracker.background import quantized_sigma, robust_sigma

    rng = np.random.default_rng(9)
    frame = np.clip(12.0 + rng.normal(0.0, 1.5, (256, 256)), 0, 255).astype(np.uint8)
    ok, enc = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 70])
    jpeg = cv2.imdecode(enc, cv2.IMREAD_UNCHANGED).astype(np.float32)
    assert robust_sigma(jpeg) < 0.5  # the collapse
    level = quantized_sigma(jpeg - np.median(jpeg), robust_sigma(jpeg))
    assert 1.0 / np.sqrt(12.0) <= level <= 1.6
    flat = np.full((64, 64), 7.0, np.float32)
    assert quantized_sigma(flat, 0.0) == pytest.approx(1.0 / np.sqrt(12.0))


def test_a_diffuse_blob_is_not_taken_for_a_star():
    """A glow as bright in total as a star but ten times as wide (a cloud's or a roof's edge)
    is dropped; the star of the same flux next to it is kept. With a streak expected
    (``smear_px``), wide spots are kept."""
    from citlalli.startracker.centroid import CentroidConfig, find_centroids

    rng = np.random.default_rng(12)
    yy, xx = np.mgrid[0:200, 0:300]
    img = 100.0 + rng.normal(0.0, 2.0, (200, 300))
    for (u, v), s in (((80.3, 100.6), 0.8), ((220.0, 100.0), 8.0)):
        img += 4000.0 / (2 * np.pi * s**2) * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * s**2))
    frame = img.astype(np.float32)
    found = find_centroids(frame, CentroidConfig(block_px=64))
    assert len(found) == 1
    np.testing.assert_allclose(found.uv[0], [80.3, 100.6], atol=0.1)
    smeared = find_centroids(frame, CentroidConfig(block_px=64, smear_px=20.0))
    assert len(smeared) == 2


@pytest.mark.parametrize("colour", [False, True])
def test_a_background_clipped_at_zero_keeps_its_noise_level(colour):
    """A camera that subtracts its offset clips half its background at 0 (the openstartracker
    6 deg frames): the MAD collapses and the noise level with it; 1,400 "spots" came out of a
    frame with a handful of stars. The level now comes from the intact upper side: 20 stars
    on noise of sigma 4 DN clipped at 0 give the 20 stars, as 8-bit mono and as a colour
    frame whose channels carry their own noise."""
    from citlalli.startracker.background import clipped_sigma

    rng = np.random.default_rng(21)
    h, w = 480, 640
    yy, xx = np.mgrid[0:h, 0:w]
    stars = rng.uniform([30, 30], [w - 30, h - 30], (20, 2))
    sky = np.zeros((h, w))
    for u, v in stars:
        sky += 1500.0 / (2 * np.pi) * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / 2.0)
    channels = 3 if colour else 1
    frame = np.stack(
        [np.clip(sky + rng.normal(0.0, 4.0, (h, w)), 0, 255) for _ in range(channels)], axis=2
    ).astype(np.uint8)
    frame = frame if colour else frame[:, :, 0]
    assert np.mean(frame == 0) > 0.3  # clipped

    def grey(f):
        return f.astype(np.float32).mean(axis=2) if colour else f

    noise = np.clip(rng.normal(0.0, 4.0, frame.shape), 0, 255).astype(np.uint8)
    if not colour:
        assert clipped_sigma(noise) == pytest.approx(4.0, rel=0.05)
    assert clipped_sigma(grey(frame)) == pytest.approx(clipped_sigma(grey(noise)), rel=0.1)
    found = find_centroids(frame, CentroidConfig(block_px=64))
    d = np.linalg.norm(found.uv[:, None, :] - stars[None, :, :], axis=2)
    assert len(found) == 20 and (d.min(axis=1) < 0.5).all()


@pytest.mark.parametrize(
    "dtype", [np.uint8, np.int8, np.uint16, np.int16, np.int32, np.float32, np.float64, np.int64]
)
@pytest.mark.parametrize("channels", [3, 4])
def test_the_grey_of_a_colour_image_is_numpys_mean_of_three_channels(dtype, channels):
    """OpenCV's split-and-add gives NumPy's float32 values, for every dtype, with an alpha
    channel ignored and for a non-contiguous view."""
    from citlalli.startracker.background import to_gray
    from citlalli.startracker.imagecheck import channel_mean, check_image

    rng = np.random.default_rng(3)
    a = (rng.random((37, 53, channels)) * 120).astype(dtype)
    want = a[:, :, :3].astype(np.float32).mean(axis=2)
    for got in (channel_mean(a), to_gray(a), check_image(a)[0]):
        assert got.dtype == np.float32 and np.array_equal(got, want)
    view = a[::-1, ::2]
    assert np.array_equal(channel_mean(view), view[:, :, :3].astype(np.float32).mean(axis=2))


def test_a_hot_pixel_smeared_into_one_neighbour_is_not_a_star():
    """A hot pixel with one neighbour at 35 % of it (what JPEG leaves) is rejected; stars of
    the configured PSF (sigma 0.8 px) at any sub-pixel position, at 12 sigma and above, are
    kept."""
    rng = np.random.default_rng(2)
    frame = rng.normal(100.0, 2.0, (200, 200)).astype(np.float32)
    frame[50, 50] += 150.0
    frame[50, 51] += 52.0  # the codec's smear
    yy, xx = np.mgrid[0:200, 0:200]
    stars = [(120.0 + rng.uniform(-0.5, 0.5), 40.0 + 40.0 * k + rng.uniform(-0.5, 0.5))
             for k in range(4)]  # fmt: skip
    for k, (v, u) in enumerate(stars):
        flux = 2.0 * 2.0 * math.pi * 0.8**2 * (12.0 + 20.0 * k)  # peak ~12-72 sigma
        frame += (
            flux * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 0.8**2)) / (2 * math.pi * 0.8**2)
        )
    found = find_centroids(frame, CentroidConfig(psf_sigma_px=0.8))
    d_hot = np.hypot(found.uv[:, 0] - 50, found.uv[:, 1] - 50)
    assert (d_hot > 3).all()
    for v, u in stars:
        assert np.hypot(found.uv[:, 0] - u, found.uv[:, 1] - v).min() < 0.3
