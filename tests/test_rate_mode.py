"""The constant-rate timeline mode: its reference against the kinematics integrated
independently, the schema's checks, and the closed loop holding the commanded body rate."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from citlalli.errors import ConfigError
from citlalli.rotations import quat_exp, quat_multiply
from citlalli.scenarios.rate_mode import rate_params, rate_reference, rate_reference_numpy
from citlalli.scenarios.runner import Runner
from citlalli.scenarios.schema import TimelineEntry, load_scenario, parse_scenario, with_overrides


def test_rate_reference_integrates_the_kinematics():
    q0 = quat_exp([0.3, -0.2, 0.5])
    w = np.radians([0.7, -1.3, 2.1])

    def f(_t, q):  # dq/dt = 0.5 q ⊗ [0, w] (docs/conventions.md)
        return 0.5 * quat_multiply(q, np.concatenate(([0.0], w)))

    sol = solve_ivp(f, (5.0, 65.0), q0, t_eval=[5.0, 20.0, 65.0], rtol=1e-11, atol=1e-12)
    p = rate_params(q0, w, 5.0)
    for t, q_ode in zip(sol.t, sol.y.T, strict=True):
        q, w_ref = rate_reference(p, float(t))
        q_np, _ = rate_reference_numpy(q0, w, 5.0, float(t))
        np.testing.assert_allclose(q, q_ode / np.linalg.norm(q_ode), atol=1e-9)
        np.testing.assert_allclose(q, q_np, atol=1e-15)  # compiled and plain agree
        np.testing.assert_array_equal(w_ref, w)
    np.testing.assert_allclose(rate_reference(p, 1.0)[0], q0)  # before t0: the start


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
