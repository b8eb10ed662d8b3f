"""The run profile of ``citlalli bench run`` (scenarios/app/bench/profile.py): the timing loops do
what n calls of their kernels do, and the parts timed as the run flies add up to its wall time
without changing its numbers."""

import numpy as np
import pytest

from citlalli.estimators.mekf_kernels import propagate_rate
from citlalli.scenarios.app.bench import profile
from citlalli.scenarios.control.controller import allocate, timeline_control
from citlalli.scenarios.engine.runner import Runner
from citlalli.scenarios.schema import load_scenario, with_overrides
from citlalli.sim.imu import gyro_sample
from citlalli.sim.world import physics_step


@pytest.fixture(scope="module")
def vector_run():
    return with_overrides(load_scenario("lis-to-tracking"), images=False, duration_s=20.0)


def test_the_timing_loops_leave_the_state_n_kernel_calls_leave(vector_run):
    a, b = profile.kernel_args(vector_run), profile.kernel_args(vector_run)
    try:
        n = 7
        profile.physics_loop(n, *a["physics"])
        for _ in range(n):
            physics_step(*b["physics"])
        qpos_a, qvel_a = a["physics"][0][2], a["physics"][0][3]
        qpos_b, qvel_b = b["physics"][0][2], b["physics"][0][3]
        assert np.array_equal(qpos_a, qpos_b) and np.array_equal(qvel_a, qvel_b)
        assert not np.array_equal(qvel_a, a["runner"].parts.world.data.qvel * 0.0)

        profile.gyro_loop(n, *a["gyro"])
        w, z, M, b0, b_gm, b_rrw, g, out = b["gyro"]
        for i in range(n):
            gyro_sample(w[0], w[1], w[2], z, i % len(z), M, b0, b_gm, b_rrw, *g, out)
        assert np.array_equal(a["gyro"][-1], out) and np.array_equal(a["gyro"][4], b_gm)

        profile.propagate_loop(n, *a["mekf"])
        s, c, w, dt = b["mekf"]
        for _ in range(n):
            propagate_rate(s, c, w[0], w[1], w[2], dt)
        assert np.array_equal(a["mekf"][0], s)
        assert not np.array_equal(s, a["runner"].parts.estimator.state)  # it moved

        (q, bias, ctl, w_meas, h, A_pinv, null, k, tmax), tick = a["control"], a["control_dt"]
        w_meas[:] = (0.01, -0.02, 0.005)  # a body rate to damp: torques that are not zero
        u = profile.control_loop(n, 0.0, tick, q, bias, ctl, w_meas, h, A_pinv, null, k, tmax)
        (q, bias, ctl_b, w_meas, h, A_pinv, null, k, tmax) = b["control"]
        w_meas[:] = (0.01, -0.02, 0.005)
        for i in range(n):
            tau, _ = timeline_control(i * tick, True, q, bias, *ctl_b, w_meas, h)
            u_b, _ = allocate(tau, h, A_pinv, null, k, tmax)
        assert np.array_equal(u, u_b) and np.array_equal(ctl[0], ctl_b[0])  # torques, state
        assert np.any(u != 0.0)
    finally:
        a["runner"].close()
        b["runner"].close()


def test_the_profiled_run_gives_the_plain_runs_numbers_and_its_parts_add_up(vector_run):
    plain = Runner(vector_run).run()
    s, prof = profile.profile_run(vector_run)
    assert s.knowledge_rms_cross_arcsec == plain.knowledge_rms_cross_arcsec
    assert s.knowledge_rms_roll_arcsec == plain.knowledge_rms_roll_arcsec
    assert prof.calls["gyro draws"] > 0
    assert sum(prof.parts.values()) == pytest.approx(prof.wall_s, rel=1e-9)
    assert prof.parts["compiled ticks"] > 0.0
    kernels = {"physics": (1e-5, 10.0), "gyro": (1e-8, 125.0)}
    rows = profile.profile_table(prof, kernels)
    top = [r for r in rows if not r[0].startswith("  ")]
    assert sum(r[2] for r in top) == pytest.approx(1.0, rel=1e-9)
    assert rows[1][1] == pytest.approx(1e3 * 1e-5 * 10.0)  # ms per simulated second
