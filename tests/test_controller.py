"""Controller, slews and allocation: the compiled cores against their defining equations."""

import math

import numpy as np
import pytest

from citlalli.rotations import attitude_error, quat_exp, quat_multiply
from citlalli.scenarios.control.controller import (
    AttitudeController,
    ControllerConfig,
    Slew,
    WheelAllocator,
)
from citlalli.sim.model import CubeSatConfig, build_model


def test_slew_profile_respects_limits_and_ends_on_target():
    q0 = quat_exp([0.1, -0.2, 0.3])
    q1 = quat_multiply(q0, quat_exp(np.radians([20.0, 10.0, -15.0])))
    rate, accel = math.radians(1.0), math.radians(0.1)
    s = Slew(q0, q1, 10.0, rate, accel)
    ts = np.linspace(9.0, 10.0 + s.duration + 5.0, 2000)
    refs = [s.reference(t) for t in ts]
    w = np.array([np.linalg.norm(r[1]) for r in refs])
    assert w.max() <= rate * (1 + 1e-12)
    assert np.abs(np.diff(w) / np.diff(ts)).max() <= accel * 1.01
    # The reference rate is the derivative of the reference attitude (body axes).
    k = 1000
    dq = attitude_error(refs[k + 1][0], refs[k][0]) / (ts[k + 1] - ts[k])
    np.testing.assert_allclose(dq, refs[k][1], atol=1e-6)
    assert np.linalg.norm(attitude_error(q1, refs[-1][0])) < 1e-12
    assert np.linalg.norm(refs[-1][1]) == 0.0
    np.testing.assert_allclose(refs[0][0], q0)


def test_hold_torque_is_pd_plus_gyroscopic_term():
    inertia = np.diag([0.03, 0.031, 0.006])
    ctl = AttitudeController(ControllerConfig(), inertia)
    q_ref = quat_exp([0.2, 0.1, -0.3])
    err = np.radians([0.01, -0.02, 0.015])
    q_est = quat_multiply(q_ref, quat_exp(err))
    w, h = np.array([1e-3, -2e-3, 5e-4]), np.array([1e-3, 2e-3, -1e-3])
    tau = ctl.hold(q_est, w, q_ref, np.zeros(3), h)
    dq_v = quat_multiply(quat_exp(-np.zeros(3)), quat_exp(err))[1:]
    expected = -2.0 * ctl.Kp @ dq_v - ctl.Kd @ w + np.cross(w, inertia @ w + h)
    np.testing.assert_allclose(tau, expected, rtol=1e-12)
    # The error sign: a positive error about x gives a negative torque about x.
    assert ctl.hold(quat_multiply(q_ref, quat_exp([1e-3, 0, 0])), np.zeros(3), q_ref)[0] < 0


@pytest.mark.parametrize("layout", ["pyramid4", "orthogonal3"])
def test_allocation_reaction_is_the_commanded_torque(layout):
    model = build_model(CubeSatConfig(wheel_layout=layout))
    A = model.wheel_axes_b
    alloc = WheelAllocator(A, 1e-3, null_gain=0.02)
    tau = np.array([1e-4, -2e-4, 5e-5])
    h = np.array([1e-3, -4e-3, 2e-3, 0.0])[: A.shape[1]]
    u = alloc.allocate(tau, h)
    np.testing.assert_allclose(-A @ u, tau, atol=1e-15)  # the null-space term adds no torque
    assert not alloc.saturated
    big = alloc.allocate(tau * 100, h)
    assert alloc.saturated and np.abs(big).max() == pytest.approx(1e-3)
    # Scaled down together: the direction of the bus torque is kept.
    t_big = -A @ big
    assert np.dot(t_big, tau) / np.linalg.norm(t_big) / np.linalg.norm(tau) > 0.999
