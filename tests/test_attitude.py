"""Wahba solvers against each other, against truth, and against their own covariance."""

import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.rotations import attitude_error, quat_from_axis_angle, quat_to_matrix
from citlalli.startracker.attitude import q_ic_from_markley, solve
from citlalli.startracker.attitude.robust import robust_solve

RNG = np.random.default_rng(11)


def observations(q_ic, n=10, sigma=1e-4, fov_rad=0.25):
    """Stars within a cone around the boresight, measured with perpendicular noise."""
    R_ic = quat_to_matrix(q_ic)
    v = np.column_stack([RNG.uniform(-fov_rad, fov_rad, (n, 2)), np.ones(n)])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    r_i = v @ R_ic.T
    noise = RNG.standard_normal((n, 3)) * sigma
    noise -= np.sum(noise * v, axis=1, keepdims=True) * v
    b = v + noise
    return b / np.linalg.norm(b, axis=1, keepdims=True), r_i


@pytest.mark.parametrize("angle", [0.1, 1.5, 3.0, np.pi - 1e-9, np.pi])
def test_methods_agree_and_find_the_truth_even_near_180_deg(angle):
    q = quat_from_axis_angle(RNG.standard_normal(3), angle)
    b, r = observations(q)
    sols = {m: solve(b, r, 1e-4, m) for m in ("qmethod", "quest", "svd", "triad")}
    for m in ("qmethod", "quest"):
        assert (
            np.degrees(np.linalg.norm(attitude_error(sols["svd"].q_ic, sols[m].q_ic))) * 3600 < 1e-3
        )
    for m, s in sols.items():
        err = np.linalg.norm(attitude_error(q, s.q_ic))
        assert err < 10 * np.sqrt(np.trace(s.P_c)), m


def test_covariance_is_consistent_chi_square():
    sigma = 5e-5
    chi = {m: [] for m in ("quest", "svd", "qmethod", "triad")}
    for _ in range(400):
        q = quat_from_axis_angle(RNG.standard_normal(3), RNG.uniform(0, np.pi))
        b, r = observations(q, n=int(RNG.integers(3, 20)), sigma=sigma)
        for m in chi:
            s = solve(b, r, sigma, m)
            e = attitude_error(q, s.q_ic)
            chi[m].append(e @ np.linalg.solve(s.P_c, e))
    for m, c in chi.items():
        # mean of chi^2(3) over 400 trials: 3 +- 3 sqrt(6 / 400)
        assert np.mean(c) == pytest.approx(3.0, abs=0.4), m


def test_markley_boundary_conversion():
    # Markley's quaternion of A = R_ci, [q_vec, q4], is our q_ic reordered.
    q_ic = quat_from_axis_angle([1, 2, 3], 0.7)
    A = quat_to_matrix(q_ic).T
    q4 = q_ic[0]
    qv = q_ic[1:]
    a_markley = (
        (q4**2 - qv @ qv) * np.eye(3)
        + 2 * np.outer(qv, qv)
        - 2 * q4 * np.array([[0, -qv[2], qv[1]], [qv[2], 0, -qv[0]], [-qv[1], qv[0], 0]])
    )
    np.testing.assert_allclose(a_markley, A, atol=1e-12)
    np.testing.assert_allclose(q_ic_from_markley(np.r_[qv, q4]), q_ic, atol=1e-12)


def test_robust_solve_drops_an_outlier():
    q = quat_from_axis_angle([0, 1, 0], 0.4)
    b, r = observations(q, n=12, sigma=1e-5)
    b[3] = quat_to_matrix(quat_from_axis_angle([1, 0, 0], 1e-3)) @ b[3]  # 200 arcsec off
    sol, keep = robust_solve(b, r, np.full(12, 1e-5))
    assert not keep[3] and keep.sum() == 11
    assert np.linalg.norm(attitude_error(q, sol.q_ic)) < 5e-5


@pytest.mark.parametrize("angle", [0.3, 2.0, np.pi - 1e-9, np.pi])
def test_compiled_quest_and_robust_passes_equal_their_numpy_statements(angle):
    """``quaternion_compiled`` against ``quaternion`` (the sequential rotations near 180 deg
    too) and the compiled robust passes against their NumPy statement: outliers dropped, the
    frame's scatter inflated, fewer than ``min_stars`` left."""
    from citlalli.startracker.attitude import quest
    from citlalli.startracker.attitude.quest import quaternion, quaternion_compiled

    q = quat_from_axis_angle(RNG.standard_normal(3), angle)
    for n, sigma, n_bad, scatter in ((12, 1e-5, 2, 1.0), (30, 1e-5, 0, 3.0), (6, 1e-5, 4, 1.0)):
        b, r = observations(q, n=n, sigma=sigma * scatter)
        for k in range(n_bad):
            b[k] = quat_to_matrix(quat_from_axis_angle(RNG.standard_normal(3), 1e-3)) @ b[k]
        w = np.full(n, 1.0 / sigma**2)
        qc, qp = quaternion_compiled(b, r, w), quaternion(b, r, w, compiled=False)
        assert np.abs(qc - qp).max() < 1e-12
        a, p = solve(b, r, sigma), quest.solve(b, r, sigma, compiled=False)
        assert np.abs(a.q_ic - p.q_ic).max() < 1e-12
        np.testing.assert_allclose(a.P_c, p.P_c, rtol=1e-12)
        np.testing.assert_allclose(a.residuals_rad, p.residuals_rad, rtol=1e-6, atol=1e-15)
        (a, ka), (p, kp) = (
            robust_solve(b, r, np.full(n, sigma)),
            robust_solve(b, r, np.full(n, sigma), compiled=False),
        )
        assert (ka == kp).all()
        assert np.abs(a.q_ic - p.q_ic).max() < 1e-12
        np.testing.assert_allclose(a.P_c, p.P_c, rtol=1e-9)
        np.testing.assert_allclose(a.residuals_rad, p.residuals_rad, rtol=1e-6, atol=1e-15)


def test_unknown_method_is_a_clear_error():
    with pytest.raises(ConfigError, match="attitude.method"):
        solve(np.eye(3), np.eye(3), None, "davenport2")
