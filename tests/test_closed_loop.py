"""The closed loop: mode sequences and their timing, knowledge bounds, recordings, validation."""

import math
from dataclasses import replace

import pytest

from citlalli.errors import ConfigError
from citlalli.scenarios.engine.runner import Runner
from citlalli.scenarios.schema import load_scenario, parse_scenario, with_overrides


def modes(summary):
    return [(m, r) for _, m, r in summary.mode_sequence]


def test_lis_to_tracking_short_with_images(solver, tmp_path):
    sc = with_overrides(load_scenario("lis-to-tracking"), duration_s=30.0)
    rec = tmp_path / "run.rrd"
    s = Runner(sc, recording=str(rec), solver=solver).run()
    # First frame: lost in space, a verified fix; from then on tracking.
    assert s.mode_sequence[0][0] == 0.0 and modes(s)[0] == ("TRACKING", "OK")
    assert s.time_to_first_fix_s is not None and s.time_to_first_fix_s <= 0.2 + 1e-9
    assert s.handoffs_lis_to_tracking == 1 and s.handoffs_tracking_to_lis == 0
    assert s.tracking_fraction > 0.95
    # Windowed read-out in tracking: a full frame first (lost in space) and at 10 and 20 s.
    assert s.readout == "windowed" and s.windowed_frames == s.frames - 3
    # The bound from the camera: 10 deg over 1024 px is 35"/px; the tracker's centroids are good
    # to ~0.1 px with 20+ stars, so one frame gives ~1-2" across the boresight and ~10x that
    # in roll (the stars' lever arm is ~0.1 rad). The MEKF must do no worse than 10" / 60".
    assert s.knowledge_rms_cross_arcsec < 10.0
    assert s.knowledge_rms_roll_arcsec < 60.0
    # The recording reads back with the star images, errors and modes.
    from rerun.chunk import RrdReader

    paths = {c.entity_path for c in RrdReader(str(rec)).stream()}
    assert {
        "/camera/image",
        "/camera/windows",
        "/camera/identified",
        "/error/cross",
        "/error/cross_3sigma",
        "/tracker",
        "/world/bus",
        "/world/bus/wheel_1",
        "/world/bus/wheel_1/rotor",
        "/wheels/speed_rpm_1",
        "/bias/est_x",
    } <= paths


def test_sun_blinding_mode_sequence_and_reacquisition(solver):
    sc = with_overrides(load_scenario("sun-blinding"), images=False)
    s = Runner(sc, solver=solver).run()
    seq = s.mode_sequence
    blinded = [t for t, _, r in seq if r == "SUN_IN_FOV"]
    assert blinded, seq
    t_blind = blinded[0]
    assert 40.0 < t_blind < 200.0  # during the slew
    # Gyro-only, then lost in space after 3 misses, then a fix and tracking again.
    after = [(m, r) for t, m, r in seq if t > t_blind]
    assert ("LIS", "SUN_IN_FOV") in after
    assert after[-1] == ("TRACKING", "OK")
    assert s.handoffs_lis_to_tracking == 2 and s.handoffs_tracking_to_lis == 1
    assert s.knowledge_by_mode["TRACKING"]["rms_cross_arcsec"] < 15.0
    # While blind, the gyro-only error stays within what the MEKF's covariance allows.
    assert s.nees_mean < 8.0


def test_tumble_recovery_detumbles_before_a_fix(solver):
    sc = with_overrides(load_scenario("tumble-recovery"), duration_s=120.0, images=False)
    s = Runner(sc, solver=solver).run()
    assert modes(s)[0] == ("LIS", "RATE_TOO_HIGH")
    assert s.time_to_first_fix_s is not None and s.time_to_first_fix_s > 1.0
    assert ("TRACKING", "OK") in modes(s)


def test_wheel_failure_keeps_holding_on_three_wheels(solver):
    sc = with_overrides(load_scenario("wheel-failure"), duration_s=120.0, images=False)
    r = Runner(sc, solver=solver)
    s = r.run()
    assert abs(r.world.wheels.speeds_rad_s[1]) < 1e-2  # seized
    assert s.pointing_rms_deg is not None and s.pointing_rms_deg < 0.5


def test_same_seed_same_numbers(solver):
    sc = with_overrides(load_scenario("lis-to-tracking"), duration_s=15.0, images=False)
    a = Runner(sc, solver=solver).run()
    b = Runner(sc, solver=solver).run()
    assert a.knowledge_rms_cross_arcsec == b.knowledge_rms_cross_arcsec
    assert a.peak_wheel_speed_rpm == b.peak_wheel_speed_rpm
    c = Runner(replace(sc, seed=sc.seed + 1), solver=solver).run()
    assert c.knowledge_rms_cross_arcsec != a.knowledge_rms_cross_arcsec


def test_scenario_errors_name_file_field_and_allowed_values(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[gyro]\npreset = "mpu6050"\n')
    with pytest.raises(ConfigError, match=r"bad.toml: gyro.preset = 'mpu6050'.*one of"):
        load_scenario(str(bad))
    bad.write_text('name = "x"\n[star_tracker]\nrate_hz = 500.0\n')
    with pytest.raises(ConfigError, match=r"bad.toml: star_tracker.rate_hz = 500.0.*<= 50"):
        load_scenario(str(bad))
    bad.write_text('name = "x"\n[initial]\nra_deg = 1.0\ndec_deg = 2.0\nspin = 3\n')
    with pytest.raises(ConfigError, match=r"initial.spin.*one of the keys"):
        load_scenario(str(bad))
    bad.write_text('name = "x"\n[[timeline]]\nt_s = 5.0\nmode = "slew"\n')
    with pytest.raises(ConfigError, match=r"timeline\[0\].ra_deg/dec_deg.*target"):
        load_scenario(str(bad))
    bad.write_text('name = "x"\n[[faults]]\nt_s = 5.0\nkind = "meteor"\n')
    with pytest.raises(ConfigError, match=r"faults\[0\].kind = 'meteor'.*tracker_blinded"):
        load_scenario(str(bad))
    bad.write_text("name = [")
    with pytest.raises(ConfigError, match="valid TOML"):
        load_scenario(str(bad))
    with pytest.raises(
        ConfigError, match="scenario.*one of bdot-detumble, calibration, eclipse-hold"
    ):
        load_scenario("no-such-scenario")
    with pytest.raises(ConfigError, match="duration_s"):
        parse_scenario({"name": "x", "duration_s": -1})
    assert math.isfinite(load_scenario("eclipse-hold").duration_s)


def test_every_builtin_scenario_loads():
    from citlalli.scenarios.schema import builtin_scenarios

    names = set(builtin_scenarios())
    assert {
        "lis-to-tracking",
        "sun-blinding",
        "tumble-recovery",
        "eclipse-hold",
        "wheel-failure",
    } <= names
    for n in names:
        sc = load_scenario(n)
        assert sc.duration_s > 0 and sc.timeline


def test_delayed_outputs_are_applied_at_their_frame_time(solver):
    """The tracker's output, applied ``latency_s`` later by going back to the filter's state at
    the frame and replaying the gyro since, leaves the filter as consistent as with no latency:
    the attitude NEES over a run is the same (it was 4.0 when the innovation was only rotated
    to the current time). Also with several outputs pending at once (0.5 s at 5 Hz)."""
    base = with_overrides(load_scenario("lis-to-tracking"), duration_s=120.0, images=False)
    nees = {}
    for lat in (0.0, 0.05, 0.5):
        sc = replace(base, star_tracker=replace(base.star_tracker, latency_s=lat))
        nees[lat] = Runner(sc, solver=solver).run().nees_mean
    print("NEES by latency", nees)
    assert abs(nees[0.05] - nees[0.0]) < 0.15
    assert 2.5 < nees[0.05] < 3.6 and 2.5 < nees[0.5] < 3.6


def test_eclipse_hold_keeps_the_tracker_clear_of_sun_and_earth_through_eclipse_entry(solver):
    """The scenario does what it says: a fix at once and every frame valid (no Sun, no Earth
    within their exclusion angles) while the spacecraft enters the shadow (penumbra
    180.8-189.2 s). Its first version pointed at the orbit normal, 22 deg from the Earth's
    limb: every frame was blinded."""
    sc = with_overrides(load_scenario("eclipse-hold"), duration_s=250.0, images=False)
    r = Runner(sc, solver=solver)
    assert r.world.env.illumination == 1.0
    s = r.run()
    assert r.world.env.illumination == 0.0
    assert s.reasons == {"OK": s.frames}
    assert s.time_to_first_fix_s is not None and s.time_to_first_fix_s < 0.5
    assert s.knowledge_rms_cross_arcsec < 20.0


def test_frames_show_aberration_and_the_tracker_corrects_it(solver):
    """The loop renders stars at their apparent places (annual + orbital aberration, ~20" here)
    and hands the tracker the observer's barycentric velocity with each frame; with
    ``aberration_correction`` on (the default) the knowledge error is the tracker's noise, off
    it carries the aberration (the measured 60 s runs: 5.8" against 20.3" cross-boresight)."""
    import numpy as np

    base = with_overrides(load_scenario("lis-to-tracking"), duration_s=6.0)
    seen = []
    r = Runner(base, solver=solver)
    inner = r.parts.tracker

    class Spy:
        def __getattr__(self, name):
            return getattr(inner, name)

        def process_frame(self, frame):
            seen.append(np.asarray(frame.v_obs_i_m_s, float))
            return inner.process_frame(frame)

    r.parts.tracker = Spy()
    on = r.run()
    speeds = np.linalg.norm(seen, axis=1)
    assert len(seen) == on.frames and np.all((speeds > 20e3) & (speeds < 40e3))  # Earth + LEO
    off_sc = replace(base, star_tracker=replace(base.star_tracker, aberration_correction=False))
    off = Runner(off_sc, solver=solver).run()
    assert on.knowledge_rms_cross_arcsec < 10.0
    assert off.knowledge_rms_cross_arcsec > on.knowledge_rms_cross_arcsec + 8.0
    with pytest.raises(ConfigError, match="aberration_correction"):
        Runner(with_overrides(off_sc, images=False), solver=solver)
