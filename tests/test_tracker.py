"""Tracking mode, the handoff between modes, and the validity reasons."""

import math

import numpy as np
import pytest

from citlalli.random import stream
from citlalli.rotations import attitude_error, quat_exp, quat_multiply
from citlalli.startracker.camera import q_ic_from_pointing
from citlalli.startracker.catalog import CatalogConfig, build_catalog
from citlalli.startracker.centroid import CentroidConfig
from citlalli.startracker.reasons import Reason
from citlalli.startracker.render import StarRenderer
from citlalli.startracker.sensor import star_camera_preset
from citlalli.startracker.tracker import Mode, StarTracker, TrackerConfig
from citlalli.startracker.tracking import TrackingConfig

CFG = star_camera_preset("lis-15deg")
CAT = build_catalog(CatalogConfig(mag_limit=7.0))
GAIN = CFG.sensor.gain_e_per_dn
TC = TrackerConfig(
    centroid=CentroidConfig(psf_sigma_px=0.8, gain_e_per_dn=GAIN),
    tracking=TrackingConfig(gain_e_per_dn=GAIN),
)


@pytest.fixture()
def setup(solver):
    r = StarRenderer(CFG, CAT, stream(1, "camera_noise"))
    return r, StarTracker(r.geometry, solver, config=TC)


def test_tracking_keeps_lock_at_1_deg_per_s_with_5_hz_frames(setup):
    r, st = setup
    q0 = q_ic_from_pointing(120.0, 30.0, 10.0)
    w_c = np.radians([0.9, 0.4, 0.1])  # ~1 deg/s
    chi2, outs = [], []
    for k in range(50):
        t = k * 0.2
        q = quat_multiply(q0, quat_exp(w_c * t))
        o = st.process(r.render(q, w_c=w_c).image, t, w_b=w_c + np.radians([2e-3, -1e-3, 0.0]))
        outs.append(o)
        if o.valid:
            e = attitude_error(q, o.q_ic)
            chi2.append(e @ np.linalg.solve(o.P_c, e))
            assert np.degrees(np.linalg.norm(e[:2])) * 3600 < 30  # cross-boresight
    assert outs[0].mode is Mode.LOST_IN_SPACE and outs[0].valid
    assert all(o.mode is Mode.TRACKING for o in outs[1:])
    assert sum(o.valid for o in outs) >= 49
    assert st.handoffs_lis_to_tracking == 1 and st.handoffs_tracking_to_lis == 0
    # Streaks of 1 deg/s: the covariance is conservative (the streak centroid's sigma,
    # STREAK_COM_SIGMA_PER_PX, is an upper envelope; mean chi2 0.61 measured), by a bounded
    # factor: not 2.5x optimistic (mean > 6), nor more than 15x pessimistic (mean < 0.2).
    print(f"mean chi2 {np.mean(chi2):.2f} over {len(chi2)} frames")
    assert 0.2 < np.mean(chi2) < 6.0
    lis_ms = outs[0].process_ms
    track_ms = np.median([o.process_ms for o in outs[1:]])
    print(f"LIS {lis_ms:.1f} ms, tracking median {track_ms:.1f} ms")


def test_tracking_covariance_of_a_still_camera_is_consistent(setup):
    """Without smear, the tracked attitudes' errors are chi-square with 3 degrees of freedom
    under their covariance: the mean of 40 lies in 2.0 .. 4.2 (mean 3; measured 2.8), so a
    covariance too small or too large by a factor 1.4 either way fails."""
    r, st = setup
    q = q_ic_from_pointing(120.0, 30.0, 10.0)
    chi2 = []
    for k in range(40):
        o = st.process(r.render(q).image, 0.2 * k, w_b=np.radians([2e-3, -1e-3, 0.0]))
        assert o.valid and (k == 0 or o.mode is Mode.TRACKING)
        e = attitude_error(q, o.q_ic)
        chi2.append(e @ np.linalg.solve(o.P_c, e))
    print(f"mean chi2 {np.mean(chi2):.2f} over {len(chi2)} still frames")
    assert 2.0 < np.mean(chi2) < 4.2


def test_lost_after_n_misses_then_reacquire(setup):
    r, st = setup
    q = q_ic_from_pointing(200.0, -40.0, 0.0)
    assert st.process(r.render(q).image, 0.0).valid
    blank = np.full((CFG.height, CFG.width), 40, np.uint16)
    for k in range(1, 4):
        o = st.process(blank, 0.2 * k)
        assert o.reason is Reason.BLANK_IMAGE and not o.valid
    assert st.mode is Mode.LOST_IN_SPACE and st.handoffs_tracking_to_lis == 1
    o = st.process(r.render(q).image, 1.0)
    assert o.valid and o.mode is Mode.LOST_IN_SPACE and st.mode is Mode.TRACKING


def test_reasons_sun_rate_saturated_too_few(setup):
    r, st = setup
    q = q_ic_from_pointing(10.0, 5.0, 0.0)
    z = np.array(
        [
            math.cos(math.radians(5)) * math.cos(math.radians(10)),
            math.cos(math.radians(5)) * math.sin(math.radians(10)),
            math.sin(math.radians(5)),
        ]
    )
    assert st.process(r.render(q).image, 0.0).valid
    img = r.render(q).image
    assert st.process(img, 0.2, sun_i=z).reason is Reason.SUN_IN_FOV
    assert st.process(img, 0.4, w_b=np.radians([5.0, 0.0, 0.0])).reason is Reason.RATE_TOO_HIGH
    full = np.full_like(img, 65535)
    assert st.process(full, 0.6).reason is Reason.SATURATED
    st.reset()
    few = np.full_like(img, 40)
    few[100:103, 100:103] = 2000
    assert st.process(few, 0.8).reason is Reason.TOO_FEW_STARS
    # Every output says why; no attitude without OK.
    o = st.process(few, 1.0)
    assert o.q_ic is None and o.reason is not Reason.OK


def test_body_attitude_goes_through_the_mount(solver):
    from citlalli.rotations import quat_canonical, quat_conj
    from citlalli.sim.model import build_model
    from citlalli.startracker.camera import CameraMount

    mount = CameraMount(build_model().star_tracker.R_bs)
    r = StarRenderer(CFG, CAT, stream(2, "camera_noise"), mount)
    st = StarTracker(r.geometry, solver, mount, TC)
    q_ib = quat_canonical([0.7, 0.2, -0.5, 0.4])
    o = st.process(r.render_body(q_ib).image, 0.0)
    assert o.valid
    assert np.degrees(np.linalg.norm(attitude_error(q_ib, o.q_ib))) * 3600 < 120
    np.testing.assert_allclose(
        quat_canonical(quat_multiply(o.q_ib, mount.q_bc)), quat_canonical(o.q_ic), atol=1e-12
    )
    del quat_conj
