"""The compiled closed loop: MuJoCo from compiled code, step independence, determinism."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.rotations import attitude_error
from citlalli.scenarios.engine.runner import Runner
from citlalli.scenarios.schema import load_scenario, parse_scenario, with_overrides
from citlalli.sim.mujoco_c import step_n
from citlalli.sim.world import World, WorldConfig


def test_compiled_mj_step_is_the_bindings_mj_step():
    worlds = [World(WorldConfig(), w_b=(0.01, -0.02, 0.03)) for _ in range(2)]
    for w in worlds:
        w.wheels.command(np.array([1e-4, -2e-4, 3e-4, 0.0]))
        w.wheels.apply_friction()
    for _ in range(50):
        mujoco.mj_step(worlds[0].model, worlds[0].data)
    step_n(worlds[1].model._address, worlds[1].data._address, 50)
    a, b = (np.concatenate([w.data.qpos, w.data.qvel, [w.data.time]]) for w in worlds)
    np.testing.assert_array_equal(a, b)


def test_wheel_friction_held_per_step_converges_with_the_step():
    """Wheels crossing zero speed under friction, the Coulomb torque held over each physics step
    (what the closed loop does): the motion converges to the 1 ms one as the step shrinks, but
    at the scenarios' 0.1 s step it is ~590 arcsec off after 60 s of fast crossings (2e-4 N m on
    the rotors; ~130 arcsec at 2e-5 N m), 54 arcsec at 0.01 s. The error is the held torque's:
    a rotor crosses the +-0.5 rad/s band within one 0.1 s step. (An earlier version of this test
    held the friction for 0.1 s at every step size and so compared two equal models.)"""
    finals = {}
    for dt in (0.001, 0.01, 0.1):
        from citlalli.sim.model import CubeSatConfig

        w = World(WorldConfig(spacecraft=CubeSatConfig(timestep_s=dt)))
        w.set_state([1, 0, 0, 0], [0.01, -0.02, 0.005], [100, -50, 20, 0])
        n = round(0.1 / dt)
        for k in range(600):
            tau = 2e-4 * np.array([np.sin(0.05 * k), np.cos(0.03 * k), np.sin(0.02 * k + 1), 0.3])
            w.wheels.command(tau, compensate_friction=True)
            w.step(n)
        finals[dt] = (w.q_ib, w.wheels.speeds_rad_s)

    def arcsec(dt):
        e = attitude_error(finals[0.001][0], finals[dt][0])
        return np.degrees(np.linalg.norm(e)) * 3600

    assert arcsec(0.01) < arcsec(0.1) / 5  # first order in the step
    assert arcsec(0.1) < 700
    np.testing.assert_allclose(finals[0.001][1], finals[0.1][1], atol=0.1)  # rad/s


def _run(sc, solver):
    return Runner(sc, solver=solver).run()


def test_closed_loop_does_not_depend_on_the_physics_step(solver):
    sc = with_overrides(load_scenario("lis-to-tracking"), duration_s=90.0, images=False)
    fine = replace(sc, spacecraft=replace(sc.spacecraft, timestep_s=0.01))
    a, b = _run(sc, solver), _run(fine, solver)
    assert a.mode_sequence == b.mode_sequence
    assert a.knowledge_rms_cross_arcsec == pytest.approx(b.knowledge_rms_cross_arcsec, rel=0.01)
    assert a.knowledge_rms_roll_arcsec == pytest.approx(b.knowledge_rms_roll_arcsec, rel=0.01)
    np.testing.assert_allclose(a.peak_wheel_speed_rpm, b.peak_wheel_speed_rpm, rtol=1e-3)


def test_same_scenario_and_seed_give_the_same_numbers(solver):
    sc = with_overrides(load_scenario("sun-blinding"), duration_s=60.0, images=False)
    a, b = _run(sc, solver).to_dict(), _run(sc, solver).to_dict()
    for d in (a, b):
        d.pop("wall_s"), d.pop("real_time_factor")
    assert a == b
    c = _run(with_overrides(sc, seed=sc.seed + 1), solver)
    assert c.knowledge_rms_cross_arcsec != a["knowledge_rms_cross_arcsec"]


def test_rates_that_are_not_whole_ticks_are_refused():
    base = {"name": "x", "star_tracker": {"rate_hz": 5.0}, "controller": {"rate_hz": 10.0}}
    with pytest.raises(ConfigError, match=r"spacecraft.timestep_s = 0.03.*whole fraction"):
        parse_scenario({**base, "spacecraft": {"timestep_s": 0.03}}, "x.toml")
    with pytest.raises(ConfigError, match=r"x.toml: star_tracker.rate_hz = 3.0.*whole number"):
        parse_scenario({**base, "star_tracker": {"rate_hz": 3.0}}, "x.toml")


def test_environment_in_the_loop_equals_the_environment_from_python(solver):
    """A Kepler orbit is propagated inside the compiled loop, any other orbit by Python every
    second: both give the same run for the same orbit."""
    sc = with_overrides(load_scenario("sun-blinding"), duration_s=120.0, images=False)
    inside = Runner(sc, solver=solver)
    outside = Runner(sc, solver=solver)
    loop = outside.loop
    loop.world_args = loop.world_args._replace(orbit=np.zeros(0))  # as for a TLE
    assert inside.loop.kepler and not outside.loop.kepler
    a, b = inside.run(), outside.run()
    assert a.mode_sequence == b.mode_sequence
    assert a.knowledge_rms_cross_arcsec == pytest.approx(b.knowledge_rms_cross_arcsec, rel=1e-6)
    np.testing.assert_allclose(inside.world.env_row, outside.world.env_row, rtol=1e-9)


def test_a_tle_orbit_runs(solver):
    """An SGP4 orbit: the position the run's environment (and the vector tracker) used at its
    last refresh is sgp4's own at that time, turned from TEME to GCRS; every frame is recorded;
    the tracker fixes at the first frame that can and tracks; the errors are the Kepler runs'
    (bounded)."""
    from sgp4.api import Satrec, jday

    from citlalli.sim.world import ENV_R

    tle = [
        "1 25544U 98067A   24001.50000000  .00016717  00000-0  10270-3 0  9001",
        "2 25544  51.6416 247.4627 0006703 130.5360 325.0288 15.50377579999999",
    ]
    d = {"name": "tle", "duration_s": 20.0, "epoch_utc": "2024-01-01T12:00:00Z"}
    d |= {"orbit": {"tle": tle}, "star_tracker": {"images": False}}
    d |= {"initial": {"ra_deg": 0.0, "dec_deg": 60.0}}
    r = Runner(parse_scenario(d, "tle.toml"), solver=solver)
    s = r.run()
    # The last environment refresh: the last multiple of environment_dt_s (1 s) before the end.
    sch = r.schedule
    t_last = max(range(0, sch.n_ticks, sch.env_every)) * sch.tick
    assert t_last == pytest.approx(19.0)
    jd, fr = jday(2024, 1, 1, 12, 0, 0.0)
    err, r_km, _ = Satrec.twoline2rv(*tle).sgp4(jd, fr + t_last / 86400.0)
    assert err == 0
    r_i = r.world.env_row[ENV_R : ENV_R + 3]
    from citlalli.sim.frames import gcrs_from_teme

    r_gcrs = gcrs_from_teme(jd + fr + t_last / 86400.0) @ (np.asarray(r_km) * 1e3)
    # the loop interpolates hourly nodes of the rotation: within 1 cm (0.3 mas) of ERFA at t
    np.testing.assert_allclose(r_i, r_gcrs, rtol=0, atol=0.01)  # m
    np.testing.assert_array_equal(r.parts.env[2], r_i)  # what the vector tracker sees
    assert 400e3 < np.linalg.norm(r_i) - 6378.137e3 < 430e3  # the ISS's altitude
    assert s.frames == 100  # 20 s at 5 Hz
    assert s.time_to_first_fix_s is not None and s.time_to_first_fix_s <= 0.25
    assert s.handoffs_lis_to_tracking == 1 and s.tracking_fraction > 0.95
    assert s.knowledge_rms_cross_arcsec < 15 and s.knowledge_rms_roll_arcsec < 60
    assert 0.3 < s.nees_mean < 10


def test_a_recording_does_not_change_the_numbers(solver, tmp_path):
    sc = with_overrides(load_scenario("lis-to-tracking"), duration_s=20.0)
    a = Runner(sc, solver=solver).run().to_dict()
    b = Runner(sc, solver=solver, recording=str(tmp_path / "r.rrd")).run().to_dict()
    for d in (a, b):
        for k in ("wall_s", "real_time_factor", "recording"):
            d.pop(k)
    assert a == b


def test_the_compiled_loops_state_is_checked_against_its_definition():
    """Every array the compiled loop takes is checked, once, against the one definition
    (``scenarios/engine/state.py``): the bad one is named with its shape, its dtype and what
    it should be."""
    from citlalli.scenarios.engine import state as S

    sizes = S.BufferSizes(n_pending=6, n_state=54, n_replay=100, n_frames=12, n_control=20,
                          n_wheels=4)  # fmt: skip
    b, rec = S.new_buffers(sizes), S.new_records(sizes, 0.0)
    dims = S.check(b)
    assert dims == {"n_gyro": S.GYRO_QUEUE, "n_pending": 6, "n_state": 54, "n_replay": 100}
    assert S.check(rec)["n_frames"] == 12 and rec.ls[S.LS_FIRST_FIX] == -1.0
    with pytest.raises(S.LoopStateError, match=r"Buffers\.pending .*float64\[6, 14\], expected "
                       r"float64\[n_pending=6, 15\]"):  # fmt: skip
        S.check(b._replace(pending=np.zeros((6, 14))))
    with pytest.raises(S.LoopStateError, match=r"Records\.frame_n .*int32\[1\], expected int64"):
        S.check(rec._replace(frame_n=np.zeros(1, np.int32)))
    # a dimension must agree across fields: the snapshots' rows are the pending outputs'
    with pytest.raises(S.LoopStateError, match=r"Buffers\.pending_state .*n_pending=6"):
        S.check(b._replace(pending_state=np.zeros((5, 54))))
    with pytest.raises(S.LoopStateError, match="not C-contiguous"):
        S.check(rec._replace(frames=np.zeros((S.FR_SIZE, 12)).T))
    with pytest.raises(S.LoopStateError, match=r"Records\.peak .*a NumPy array, got list"):
        S.check(rec._replace(peak=[0.0] * 4))


def test_a_run_builds_its_loop_from_checked_structures(solver):
    """The compiled backend's structures pass the check with the run's own sizes, and the
    loop is an object chosen once (no name dispatch)."""
    from citlalli.scenarios.engine import state as S
    from citlalli.scenarios.engine.backend import CompiledLoop

    sc = with_overrides(load_scenario("wheel-failure"), duration_s=2.0, images=False)
    r = Runner(sc, solver=solver)
    loop = r.loop
    assert isinstance(loop, CompiledLoop) and loop.name == "compiled"
    dims = S.check(loop.records)
    for s in (loop.buffers, loop.mats, loop.mekf, loop.faults, loop.tracker, loop.world_args):
        dims = S.check(s, dims)
    assert dims["n_wheels"] == 4 and dims["n_frames"] == loop.records.frames.shape[0]
    r.close()
