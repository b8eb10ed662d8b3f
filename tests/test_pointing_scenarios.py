"""The pointing modes flown in the closed loop (the built-in scenarios nadir-pointing,
ground-pass and sun-safe, shortened, vector tracker): the true attitude against each mode's
reference from the plain functions of scenarios/control/pointing.py at the run's end, the summary's
pointing error, and the target mode's hold below its minimum elevation."""

import math

import numpy as np

from citlalli.rotations import attitude_error, quat_to_matrix
from citlalli.scenarios.control.controller import CS_QREF, CS_SLEW
from citlalli.scenarios.control.pointing import pointing_reference
from citlalli.scenarios.engine.runner import Runner
from citlalli.scenarios.schema import load_scenario, with_overrides
from citlalli.sim.ephemeris import sun_position_i
from citlalli.timeutil import julian_date


def _fly(name, duration_s, solver):
    sc = with_overrides(load_scenario(name), duration_s=duration_s, images=False)
    r = Runner(sc, solver=solver, loop="compiled")
    return sc, r, r.run()


def _reference_now(sc, r):
    """The mode's reference at the run's end from the plain functions, and the true q_ib."""
    t = r.world.t
    e = sc.timeline[-1]
    rr, vv = r.world.orbit.state_i(t)
    sun = sun_position_i(julian_date(sc.epoch_utc) + t / 86400.0)
    return pointing_reference(e.mode, t, rr, vv, sun, e.pointing), r.world.q_ib


def test_nadir_pointing_holds_the_lvlh_attitude(solver):
    sc, r, s = _fly("nadir-pointing", 200.0, solver)
    ref, q = _reference_now(sc, r)
    err_deg = math.degrees(np.linalg.norm(attitude_error(q, ref.q_ib)))
    # the closed loop's own level (wheel friction; eclipse-hold's inertial hold: 0.033 deg RMS)
    assert err_deg < 0.06, err_deg
    assert s.pointing_rms_deg is not None and s.pointing_rms_deg < 0.1
    # body +Y (primary) at nadir
    rr, _ = r.world.orbit.state_i(r.world.t)
    y_i = quat_to_matrix(q) @ [0.0, 1.0, 0.0]
    assert math.degrees(math.acos(y_i @ (-rr / np.linalg.norm(rr)))) < 0.06


def test_ground_target_is_held_below_the_horizon_then_tracked(solver):
    sc, r, s = _fly("ground-pass", 80.0, solver)  # the site rises at ~90 s
    cs = r.parts.controller.cs
    assert cs[CS_SLEW] == 0.0 and cs[CS_SLEW + 1] < 0.0  # not tracking, elevation < 0
    # held: the reference is the estimate at the start (= the initial attitude), no pointing
    # error recorded while not tracking
    q0 = np.asarray(sc.initial.q_ib, float)
    q0 = q0 / np.linalg.norm(q0)
    assert np.linalg.norm(attitude_error(cs[CS_QREF : CS_QREF + 4], q0)) < 1e-3
    assert s.pointing_rms_deg is None
    sc, r, s = _fly("ground-pass", 200.0, solver)
    cs = r.parts.controller.cs
    assert cs[CS_SLEW] == 1.0 and cs[CS_SLEW + 1] > 0.0
    ref, q = _reference_now(sc, r)
    # the controller's elevation is the last control tick's (0.1 s before; ~0.1 deg/s)
    assert ref.tracking and abs(ref.elevation_deg - cs[CS_SLEW + 1]) < 0.02
    err_deg = math.degrees(np.linalg.norm(attitude_error(q, ref.q_ib)))
    assert err_deg < 0.1, err_deg
    assert s.pointing_rms_deg < 0.3


def test_sun_safe_turns_the_panels_to_the_sun_after_detumble(solver):
    sc, r, s = _fly("sun-safe", 400.0, solver)
    ref, q = _reference_now(sc, r)
    err_deg = math.degrees(np.linalg.norm(attitude_error(q, ref.q_ib)))
    assert err_deg < 0.1, err_deg
    rr, _ = r.world.orbit.state_i(r.world.t)
    sun = sun_position_i(julian_date(sc.epoch_utc) + r.world.t / 86400.0) - rr
    x_i = quat_to_matrix(q) @ [1.0, 0.0, 0.0]
    assert math.degrees(math.acos(x_i @ sun / np.linalg.norm(sun))) < 0.1
