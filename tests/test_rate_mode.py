"""The constant-rate timeline mode: its reference against the kinematics integrated
independently, the schema's checks, and the closed loop holding the commanded body rate."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from citlalli.errors import ConfigError
from citlalli.rotations import quat_exp, quat_multiply
from citlalli.scenarios.control.rate_mode import (
    rate_accel,
    rate_of,
    rate_params,
    rate_reference_numpy,
    rate_step,
)
from citlalli.scenarios.engine.runner import Runner
from citlalli.scenarios.schema import TimelineEntry, load_scenario, parse_scenario, with_overrides


def _ode(q0, w_of, t0, t1):
    """dq/dt = 0.5 q ⊗ [0, w(t)] (docs/conventions.md), integrated by SciPy."""

    def f(t, q):
        return 0.5 * quat_multiply(q, np.concatenate(([0.0], w_of(t))))

    sol = solve_ivp(f, (t0, t1), q0, rtol=1e-12, atol=1e-13)
    return sol.y[:, -1] / np.linalg.norm(sol.y[:, -1])


def _step_to(p, q, ticks):
    for t in ticks:
        q, w = rate_step(p, q, float(t))
    return q, w


def test_a_constant_rate_reference_is_the_kinematics_exactly():
    q0 = quat_exp([0.3, -0.2, 0.5])
    w = np.radians([0.7, -1.3, 2.1])
    ticks = 5.0 + 0.1 * np.arange(1, 601)  # a minute of 10 Hz control ticks
    q, w_ref = _step_to(rate_params(w, w, 5.0, 0.01), q0.copy(), ticks)
    np.testing.assert_allclose(q, _ode(q0, lambda t: w, 5.0, 65.0), atol=1e-9)
    np.testing.assert_array_equal(w_ref, w)
    q_np, _ = rate_reference_numpy(q0, w, w, 5.0, 0.01, ticks)
    np.testing.assert_allclose(q, q_np, atol=1e-14)  # compiled and plain agree


def test_the_rate_ramps_at_the_acceleration_limit_then_holds():
    q0 = quat_exp([0.1, 0.2, -0.3])
    w0, w1, a = np.radians([0.0, 0.2, 0.0]), np.radians([2.0, 0.0, -1.0]), np.radians(0.5)
    t_ramp = np.linalg.norm(w1 - w0) / a

    def w_of(t):
        return w0 + min(1.0, a * t / np.linalg.norm(w1 - w0)) * (w1 - w0)

    p = rate_params(w0, w1, 0.0, a)
    np.testing.assert_allclose(rate_of(p, 0.5 * t_ramp), 0.5 * (w0 + w1), atol=1e-15)
    np.testing.assert_array_equal(rate_of(p, t_ramp + 1.0), w1)
    h = 1e-3  # the fed-forward acceleration is the rate's derivative
    np.testing.assert_allclose(
        rate_accel(p, 0.5 * t_ramp),
        (rate_of(p, 0.5 * t_ramp + h) - rate_of(p, 0.5 * t_ramp)) / h,
        atol=1e-12,
    )
    np.testing.assert_array_equal(rate_accel(p, t_ramp + 1.0), np.zeros(3))
    ticks = 0.1 * np.arange(1, 201)
    q, w_ref = _step_to(p, q0.copy(), ticks)
    # second order in the tick during the ramp (the midpoint rule), exact after it
    np.testing.assert_allclose(q, _ode(q0, w_of, 0.0, 20.0), atol=1e-6)
    np.testing.assert_array_equal(w_ref, w1)
    q_np, w_np = rate_reference_numpy(q0, w0, w1, 0.0, a, ticks)
    np.testing.assert_allclose(q, q_np, atol=1e-14)
    np.testing.assert_allclose(w_np, w1, atol=1e-15)


def _data(**entry):
    return {
        "name": "rate",
        "duration_s": 10.0,
        "star_tracker": {"camera": "narrow-10deg"},
        "timeline": [{"t_s": 0.0, **entry}],
    }


def test_schema_takes_a_rate_entry_and_refuses_bad_ones():
    sc = parse_scenario(_data(mode="rate", rate_deg_s=[0.5, 0, -1]))
    assert sc.timeline[0] == TimelineEntry(0.0, "rate", None, (0.5, 0.0, -1.0))
    bad = [
        (dict(mode="rate"), "rate_deg_s"),
        (dict(mode="rate", rate_deg_s=[1, 2]), "rate_deg_s"),
        (dict(mode="rate", rate_deg_s=[0, 0, 45]), "rate_deg_s"),
        (dict(mode="hold", rate_deg_s=[0, 0, 1]), "rate_deg_s"),
        (dict(mode="rate", rate_deg_s=[0, 0, 1], ra_deg=1.0, dec_deg=2.0), "ra_deg"),
    ]
    for entry, name in bad:
        with pytest.raises(ConfigError, match=rf"timeline\[0\]\.{name}"):
            parse_scenario(_data(**entry))


@pytest.mark.parametrize("loop", ["compiled", "reference"])
def test_the_closed_loop_holds_the_commanded_body_rate(loop, solver):
    base = with_overrides(load_scenario("lis-to-tracking"), duration_s=60.0, images=False)
    w_cmd_deg_s = (0.4, 0.0, -0.3)
    sc = replace(base, timeline=(TimelineEntry(0.0, "rate", None, w_cmd_deg_s),))
    r = Runner(sc, solver=solver, loop=loop)
    s = r.run()
    assert s.time_to_first_fix_s is not None and s.time_to_first_fix_s < 5.0
    # to the estimator's rate error a minute in (its gyro bias: a few deg/h, ~1e-3 deg/s)
    np.testing.assert_allclose(np.degrees(r.world.w_b), w_cmd_deg_s, atol=5e-3)
