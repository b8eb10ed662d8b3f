"""Windowed read-out: the camera's limits, the windows' pixels against a full frame's, the
tracker on windows against the tracker on full frames, and the loop's wiring."""

from dataclasses import replace

import numpy as np
import pytest

from citlalli.errors import ConfigError, PluginError
from citlalli.rotations import quat_to_matrix
from citlalli.scenarios.engine.runner import Runner
from citlalli.scenarios.schema import load_scenario, parse_scenario, with_overrides
from citlalli.startracker.camera import q_ic_from_pointing
from citlalli.startracker.catalog import CatalogConfig, build_catalog
from citlalli.startracker.modes import Mode
from citlalli.startracker.readout import (
    ReadoutConfig,
    WindowedImage,
    WindowRequest,
    choose_readout,
    limit_windows,
)
from citlalli.startracker.render import StarRenderer
from citlalli.startracker.sensor import star_camera_preset
from citlalli.startracker.tracker import StarTracker, TrackerConfig
from citlalli.startracker.tracking import TrackingConfig, track

WINDOWED = ReadoutConfig(mode="windowed")


# -- the camera's limits ---------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw, field",
    [
        ({"mode": "partial"}, "readout.mode"),
        ({"max_windows": 0}, "readout.max_windows"),
        ({"max_windows": True}, "readout.max_windows"),
        ({"max_window_px": 2}, "readout.max_window_px"),
        ({"full_frame_every_s": -1.0}, "readout.full_frame_every_s"),
        ({"full_frame_every_s": float("nan")}, "readout.full_frame_every_s"),
    ],
)
def test_readout_config_refuses_bad_values(kw, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        ReadoutConfig(**kw)


def test_limit_windows_clips_shrinks_drops_and_keeps_the_first():
    cfg = ReadoutConfig(mode="windowed", max_windows=3, max_window_px=10)
    boxes = np.array(
        [
            [-5, 5, -5, 5],  # clipped at the corner
            [100, 140, 200, 204],  # 40 rows: shrunk about its centre to 10
            [300, 310, 2000, 2010],  # off the detector: dropped
            [50, 60, 50, 60],
            [70, 80, 70, 80],  # the fourth that fits: over max_windows
        ]
    )
    out = limit_windows(boxes, cfg, (512, 1024))
    np.testing.assert_array_equal(out, [[0, 5, 0, 5], [115, 125, 200, 204], [50, 60, 50, 60]])
    assert out.dtype == np.int64


def test_choose_readout_reads_full_frames_when_it_must():
    req = WindowRequest(np.array([[10, 20, 10, 20]]))
    shape = (100, 100)
    assert choose_readout(ReadoutConfig(), req, 5.0, 0.0, shape) is None  # mode full
    assert choose_readout(WINDOWED, None, 5.0, 0.0, shape) is None  # the tracker asks
    assert choose_readout(WINDOWED, req, 5.0, None, shape) is None  # no full frame yet
    assert choose_readout(WINDOWED, req, 10.0, 0.0, shape) is None  # the full-frame cadence
    np.testing.assert_array_equal(choose_readout(WINDOWED, req, 9.8, 0.0, shape), req.boxes)
    never = replace(WINDOWED, full_frame_every_s=0.0)
    assert choose_readout(never, req, 1e4, 0.0, shape) is not None
    off = WindowRequest(np.array([[200, 210, 10, 20]]))  # nothing left on the detector
    assert choose_readout(WINDOWED, off, 1.0, 0.0, shape) is None


def test_window_request_refuses_what_is_not_boxes():
    with pytest.raises(ConfigError, match="an \\(n, 4\\) integer array"):
        WindowRequest(np.zeros((3, 4)))


# -- the windowed image ----------------------------------------------------------------------
def test_windowed_image_round_trip_and_the_compiled_paste_equals_numpy():
    rng = np.random.default_rng(3)
    full = rng.integers(0, 4000, (60, 80)).astype(np.uint16)
    boxes = np.array([[0, 9, 0, 12], [20, 31, 30, 41], [25, 36, 35, 46], [50, 60, 70, 80]])
    w = WindowedImage.cut(full, boxes)
    assert w.n_pixels == sum((b[1] - b[0]) * (b[3] - b[2]) for b in boxes)
    for (v0, v1, u0, u1), p in zip(boxes, w.pixels, strict=True):
        np.testing.assert_array_equal(p, full[v0:v1, u0:u1])
    for pad in (0, 4):
        ref = w.to_full(fill=7, pad=pad, compiled=False)
        np.testing.assert_array_equal(w.to_full(fill=7, pad=pad), ref)
        inside = ref != 7
        np.testing.assert_array_equal(w.canvas(pad)[inside], ref[inside])
    back = w.to_full(fill=0)
    mask = np.zeros(full.shape, bool)
    for v0, v1, u0, u1 in boxes:
        mask[v0:v1, u0:u1] = True
    np.testing.assert_array_equal(back[mask], full[mask])
    assert (back[~mask] == 0).all()
    # The edges repeated past a window, as at the detector's border.
    padded = w.to_full(fill=0, pad=2)
    np.testing.assert_array_equal(padded[52, 68:70], [full[52, 70]] * 2)
    which = w.window_containing(np.array([[5.0, 4.0], [32.0, 22.0], [39.4, 33.2], [0.0, 45.0]]))
    np.testing.assert_array_equal(which, [0, 1, 2, -1])  # the widest margin wins in overlaps


def test_the_compiled_cut_and_rings_equal_numpy_and_the_noise_level_is_exact():
    rng = np.random.default_rng(4)
    full = rng.integers(80, 140, (60, 80)).astype(np.uint16)
    boxes = np.array([[0, 9, 0, 12], [20, 31, 30, 41], [25, 29, 35, 46], [50, 60, 70, 80]])
    w = WindowedImage.cut(full, boxes)
    ref = WindowedImage.cut(full, boxes, compiled=False)
    assert ref.flat is None and w.flat is not None
    for p, q in zip(w.pixels, ref.pixels, strict=True):
        np.testing.assert_array_equal(p, q)
    np.testing.assert_array_equal(w.values(), ref.values())
    assert not w.values().flags.writeable  # the read-out's own buffer is not handed out
    for width in (1, 2, 3, 6):  # 3 and 6: the 4-row window is taken whole
        np.testing.assert_array_equal(
            w.border_values(width), ref.border_values(width, compiled=False)
        )
    # The integer counting MAD equals the float32 sorting one, odd and even counts alike.
    from citlalli.startracker.background import robust_sigma

    for n in (1, 2, 7, 500, 501):
        x = rng.integers(0, 3000, (1, n)).astype(np.uint16)
        assert robust_sigma(x, step=1) == robust_sigma(x.astype(np.float32), step=1)
    uv = rng.uniform(-3.0, 83.0, (400, 2))
    uv[:40] = np.rint(uv[:40])  # on pixel centres: margins tie between overlapping boxes
    np.testing.assert_array_equal(w.window_containing(uv), w.window_containing(uv, compiled=False))
    b = w.border_values()
    assert robust_sigma(b[None, :], step=1) == robust_sigma(b[None, :].astype(np.float32), step=1)


# -- windows against full frames -------------------------------------------------------------
@pytest.fixture(scope="module")
def camera():
    cam = star_camera_preset("narrow-10deg")
    catalog = build_catalog(CatalogConfig(mag_limit=cam.render_mag_limit))
    return cam, catalog


Q_IC = q_ic_from_pointing(40.0, 50.0, 10.0)


def _star_boxes(renderer, q_ic, half=10):
    frame = renderer.render(q_ic, noise=False)
    vis = frame.truth.visible() & (frame.truth.mag < 6.5)
    uv = np.stack([frame.truth.u[vis], frame.truth.v[vis]], axis=1)
    g = renderer.geometry
    return limit_windows(
        WindowRequest.around(uv, np.full(len(uv), half)).boxes,
        WINDOWED,
        (g.height, g.width),
    )


def test_noiseless_windows_equal_the_full_frame(camera):
    cam, catalog = camera
    r = StarRenderer(cam, catalog, np.random.default_rng(1))
    boxes = _star_boxes(r, Q_IC)
    assert len(boxes) >= 8
    w_c = np.radians([0.05, -0.03, 0.1])  # with smear
    full = r.render(Q_IC, w_c=w_c, noise=False)
    win = r.render(Q_IC, w_c=w_c, noise=False, windows=boxes)
    assert isinstance(win.image, WindowedImage)
    for (v0, v1, u0, u1), p in zip(boxes, win.image.pixels, strict=True):
        np.testing.assert_array_equal(p, full.image[v0:v1, u0:u1])
    np.testing.assert_array_equal(win.truth.u, full.truth.u)


def test_the_windows_read_out_equals_the_full_frame_read_out_given_the_same_draws(camera):
    """:func:`read_out_boxes` against :func:`read_out`, noise and stray light included: the
    same unit draws at the same pixels give the same DN, bit for bit (overlapping boxes too)."""
    from citlalli.startracker.detector import read_out, read_out_boxes

    cam, catalog = camera
    r = StarRenderer(cam, catalog, np.random.default_rng(5))
    s, g = cam.sensor, r.geometry
    boxes = _star_boxes(r, Q_IC)
    boxes = np.ascontiguousarray(np.concatenate([boxes, boxes[:2] + [3, 3, 5, 5]]))  # overlaps
    rng = np.random.default_rng(6)
    z_full = rng.standard_normal((g.height, g.width)).astype(np.float32)
    z_win = WindowedImage.cut(z_full, boxes).values().copy()
    cols = rng.uniform(0.0, 50.0, (2, g.height)).astype(np.float32)  # two stray-light terms
    rows = rng.uniform(0.0, 2.0, (2, g.width)).astype(np.float32)
    top = min(s.full_well_e / s.gain_e_per_dn + s.black_level_dn, s.max_dn)
    args = (r.dark_map_e_per_s, cols, rows, r.sky_e_per_px_s, cam.optics.exposure_s,
            s.full_well_e, s.gain_e_per_dn, s.black_level_dn, s.read_noise_e, top)  # fmt: skip
    for noise in (True, False):
        full = np.zeros((g.height, g.width), np.uint16)
        read_out(z_full, *args, noise, full)
        win = np.zeros_like(full)
        read_out_boxes(z_win, *args, noise, boxes, win)
        for v0, v1, u0, u1 in boxes:
            np.testing.assert_array_equal(win[v0:v1, u0:u1], full[v0:v1, u0:u1])


def test_windows_have_the_statistics_of_the_same_pixels_of_full_frames(camera):
    """Mean, variance, hot pixels and star flux of the windows, over 40 frames of each kind."""
    cam, catalog = camera
    cam = replace(cam, sensor=replace(cam.sensor, hot_pixel_fraction=2e-3))
    r = StarRenderer(cam, catalog, np.random.default_rng(2))
    boxes = _star_boxes(r, Q_IC)
    n = 40
    full = np.stack(
        [WindowedImage.cut(r.render(Q_IC).image, boxes).values() for _ in range(n)]
    ).astype(float)
    win = np.stack([r.render(Q_IC, windows=boxes).image.values() for _ in range(n)]).astype(float)
    expected = WindowedImage.cut(r.render(Q_IC, noise=False).image, boxes).values().astype(float)
    bg = float(np.median(expected))
    background = np.abs(expected - bg) < 3.0
    hot = WindowedImage.cut(
        np.isin(np.arange(r.dark_map_e_per_s.size), np.ravel_multi_index(r.hot_pixels.T,
                r.dark_map_e_per_s.shape)).reshape(r.dark_map_e_per_s.shape).astype(np.uint8),
        boxes,
    ).values().astype(bool)  # fmt: skip
    assert background.sum() > 1000 and hot.sum() >= 3
    # Background pixels: per-pixel means and variances over the frames agree.
    for stat in (np.mean, np.var):
        a = stat(full[:, background], axis=0).mean()
        b = stat(win[:, background], axis=0).mean()
        assert abs(a - b) < 0.03 * max(a, 1.0), (stat.__name__, a, b)
    # Hot pixels: the same fixed pattern, the same level.
    np.testing.assert_allclose(full[:, hot].mean(axis=0), win[:, hot].mean(axis=0), rtol=0.05)
    # Star flux: each window's total above the background, within 4 sigma of each other.
    sizes = (boxes[:, 1] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 2])
    edges = np.concatenate([[0], np.cumsum(sizes)])
    for k in range(len(boxes)):
        sl = slice(edges[k], edges[k + 1])
        fa = (full[:, sl] - bg).sum(axis=1)
        fb = (win[:, sl] - bg).sum(axis=1)
        sigma = np.sqrt((fa.var() + fb.var()) / n)
        assert abs(fa.mean() - fb.mean()) < 4.0 * sigma + 1.0, k


def _tracker(solver, cam):
    g = cam.geometry()
    tcfg = TrackerConfig(
        tracking=TrackingConfig(psf_sigma_px=cam.optics.psf_sigma_px),
        saturation_dn=float(cam.sensor.max_dn),
    )
    return StarTracker(g, solver, config=tcfg)


def test_tracking_on_windows_finds_what_it_finds_on_the_full_frame(camera, solver):
    """Noiseless: the same centroids and attitude, to the last bit."""
    cam, catalog = camera
    r = StarRenderer(cam, catalog, np.random.default_rng(4))
    trk = _tracker(solver, cam)
    full = r.render(Q_IC, noise=False).image
    P = np.diag(np.radians([5.0, 5.0, 30.0]) / 3600.0) ** 2
    trk.process(r.render(Q_IC).image, 0.0)
    assert trk.mode is Mode.TRACKING
    req = trk.readout_request(0.2, WINDOWED, prior_q_ib=trk.mount.q_ib(Q_IC), prior_P_b=P)
    boxes = limit_windows(req.boxes, WINDOWED, full.shape)
    assert 10 <= len(boxes) <= WINDOWED.max_windows
    win = r.render(Q_IC, noise=False, windows=boxes).image
    kw = dict(noise_dn=4.0, config=trk.config.tracking)
    a = track(Q_IC, P, trk.geometry, solver.db.u_i, solver.db.tree, image=full, **kw)
    b = track(Q_IC, P, trk.geometry, solver.db.u_i, solver.db.tree, image=win, **kw)
    assert a.ok and b.ok
    np.testing.assert_array_equal(a.matched_stars, b.matched_stars)
    np.testing.assert_array_equal(a.uv, b.uv)
    np.testing.assert_array_equal(a.solution.q_ic, b.solution.q_ic)


def test_the_tracker_on_windowed_frames_is_as_good_as_on_full_frames(camera, solver):
    """With noise, 30 frames each: the attitude errors by their own covariance (NEES) and
    their RMS agree; windows read ~2 % of the detector."""
    cam, catalog = camera
    r = StarRenderer(cam, catalog, np.random.default_rng(5))
    out = {}
    for mode in ("full", "windowed"):
        trk = _tracker(solver, cam)
        trk.process(r.render(Q_IC).image, 0.0)
        errs, nees, frac = [], [], []
        for k in range(1, 31):
            t = 0.2 * k
            req = trk.readout_request(t, WINDOWED, w_b=np.zeros(3)) if mode == "windowed" else None
            boxes = None if req is None else limit_windows(req.boxes, WINDOWED, (1024, 1024))
            img = r.render(Q_IC, windows=boxes).image
            o = trk.process(img, t, w_b=np.zeros(3))
            assert o.valid, (mode, k, o.reason)
            e = _rotvec_c(Q_IC, o.q_ic)
            errs.append(e)
            nees.append(e @ np.linalg.solve(o.P_c, e))
            frac.append(img.n_pixels / 1024**2 if boxes is not None else 1.0)
        out[mode] = (np.array(errs), np.mean(nees), np.mean(frac))
    (ea, na, _), (eb, nb, fb) = out["full"], out["windowed"]
    assert fb < 0.05
    rms_a, rms_b = np.sqrt((ea**2).mean(axis=0)), np.sqrt((eb**2).mean(axis=0))
    np.testing.assert_allclose(rms_b, rms_a, rtol=0.5)  # 30 frames: ~13 % sampling error each
    assert 0.3 < na < 10 and 0.3 < nb < 10 and 0.5 < nb / na < 2.0


def _rotvec_c(q_true, q_meas):
    """The error rotation vector (rad, c) of ``q_meas`` against ``q_true``."""
    R = quat_to_matrix(q_true).T @ quat_to_matrix(q_meas)
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


# -- the loop --------------------------------------------------------------------------------
def test_a_windowed_run_reads_windows_in_tracking_and_full_frames_otherwise(solver):
    sc = with_overrides(load_scenario("lis-to-tracking"), duration_s=12.0)
    assert sc.star_tracker.camera.readout.mode == "windowed"
    sc = replace(
        sc,
        star_tracker=replace(
            sc.star_tracker,
            camera=replace(
                sc.star_tracker.camera,
                readout=replace(sc.star_tracker.camera.readout, full_frame_every_s=5.0),
            ),
        ),
    )
    s = Runner(sc, solver=solver).run()
    # Full frames: the first (lost in space), then at 5 and 10 s; every other is windowed.
    assert s.readout == "windowed" and s.frames == 60 and s.windowed_frames == 57
    assert s.pixels_read_fraction < 0.1
    assert s.tracking_fraction > 0.95 and s.knowledge_rms_roll_arcsec < 60.0
    full = Runner(with_overrides(sc, readout="full"), solver=solver).run()
    assert full.readout == "full" and full.windowed_frames == 0 and full.pixels_read_fraction == 1


def test_readout_settings_are_checked_where_they_are_read(tmp_path):
    base = {"name": "x", "duration_s": 1.0, "star_tracker": {"readout": {"mode": "windowed"}}}
    sc = parse_scenario(base, "x.toml")
    assert sc.star_tracker.camera.readout.windowed
    bad = {**base, "star_tracker": {"readout": {"windows": 3}}}
    with pytest.raises(ConfigError, match="star_tracker.readout.windows"):
        parse_scenario(bad, "x.toml")
    bad = {**base, "star_tracker": {"readout": {"max_window_px": 100000}}}
    with pytest.raises(ConfigError, match="readout.max_window_px"):
        parse_scenario(bad, "x.toml")
    with pytest.raises(ConfigError, match="--readout"):
        with_overrides(sc, readout="sometimes")


class _BadWindows(StarTracker):
    def readout_request(self, *a, **kw):
        return [[0, 10, 0, 10]]


def test_a_plugin_that_answers_windows_wrongly_is_named(solver):
    sc = with_overrides(load_scenario("lis-to-tracking"), duration_s=2.0)
    r = Runner(sc, solver=solver)
    r.tracker.__class__ = _BadWindows
    with pytest.raises(PluginError, match="readout_request returned list"):
        r.run()
