"""The MEKF against its own covariance (NEES), Farrenkopf's steady state, bias truth, outages."""

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are
from scipy.stats import chi2

from citlalli.estimators.mekf import MEKF, MekfConfig
from citlalli.random import stream
from citlalli.rotations import (
    attitude_error,
    quat_exp,
    quat_integrate,
    quat_multiply,
    quat_normalize,
)
from citlalli.sim.imu import Gyro, GyroConfig

GYRO = GyroConfig(
    rate_hz=10.0,
    arw_deg_per_rt_h=0.15,
    bias_instability_deg_per_h=0.0,
    rrw_deg_per_h_per_rt_h=2.0,
    turn_on_bias_deg_per_h=20.0,
    scale_factor_ppm=0.0,
    misalignment_mrad=0.0,
    resolution_deg_per_s=0.0,
)
SIGMA_ST = math.radians(10.0 / 3600.0)  # 10 arcsec per axis
R_ST = np.eye(3) * SIGMA_ST**2


def run(seed, duration_s=200.0, st_period_s=1.0, outage=None, gyro=GYRO):
    """One run: truth at 1 kHz substeps of the gyro period, MEKF on the gyro and a noisy tracker."""
    rng = np.random.default_rng(seed)
    g = Gyro(gyro, stream(seed, "gyro"))
    cfg = MekfConfig.from_gyro(
        gyro, bias_sigma_rad_s=gyro.turn_on_bias_deg_per_h * math.pi / 180 / 3600
    )
    f = MEKF(cfg)
    q = quat_normalize(rng.standard_normal(4))
    dt = gyro.dt_s
    n = int(round(duration_s / dt))
    every = int(round(st_period_s / dt))
    rows = []
    phase = rng.uniform(0, 2 * np.pi, 3)
    for k in range(n + 1):
        t = k * dt
        w = np.radians(0.5) * np.sin(0.05 * t + phase)  # slow manoeuvre
        if k % every == 0 and not (outage and outage[0] <= t < outage[1]):
            meas = quat_multiply(q, quat_exp(rng.standard_normal(3) * SIGMA_ST))
            f.update_attitude(meas, R_ST)
        if f.initialized:
            e = np.concatenate([attitude_error(q, f.q_ib), g.bias_rad_s - f.bias_b])
            rows.append((t, e, f.P.copy()))
        y = g.measure(w)  # gyro frame = body frame here
        q = quat_integrate(q, w, dt)
        f.propagate(y, dt)
    return rows


def nees(rows):
    return np.array([e @ np.linalg.solve(P, e) for _, e, P in rows])


def test_nees_over_50_runs_lies_in_the_95_percent_band():
    runs = 50
    all_nees = np.array([nees(run(s, duration_s=120.0)) for s in range(runs)])  # (runs, steps)
    mean = all_nees.mean(axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], 6 * runs) / runs
    inside = np.mean((mean >= lo) & (mean <= hi))
    print(f"average NEES {mean.mean():.2f} (6 expected); in the 95 % band {100 * inside:.1f} %")
    assert inside >= 0.90
    assert 5.0 < mean[len(mean) // 2 :].mean() < 7.0


def farrenkopf_sigma(sigma_v, sigma_u, sigma_n, dt):
    """Steady-state single-axis attitude sigma after an update (Farrenkopf 1978): the closed
    form is the solution of this discrete Riccati equation, evaluated with SciPy."""
    phi = np.array([[1.0, -dt], [0.0, 1.0]])
    Q = np.array(
        [
            [sigma_v**2 * dt + sigma_u**2 * dt**3 / 3, -(sigma_u**2) * dt**2 / 2],
            [-(sigma_u**2) * dt**2 / 2, sigma_u**2 * dt],
        ]
    )
    H = np.array([[1.0, 0.0]])
    P_pre = solve_discrete_are(phi.T, H.T, Q, np.array([[sigma_n**2]]))
    K = P_pre @ H.T / (H @ P_pre @ H.T + sigma_n**2)
    P_post = (np.eye(2) - K @ H) @ P_pre
    return math.sqrt(P_pre[0, 0]), math.sqrt(P_post[0, 0])


def test_steady_state_sigma_matches_farrenkopf():
    rows = run(3, duration_s=600.0, st_period_s=1.0)
    pre, post = farrenkopf_sigma(GYRO.arw_rad_per_rt_s, GYRO.rrw_rad_per_s_per_rt_s, SIGMA_ST, 1.0)
    tail = [r for r in rows if r[0] > 300]
    sig = np.sqrt(np.mean([np.diag(P)[:3] for _, _, P in tail], axis=0))  # between pre and post
    assert np.all(sig >= post * 0.8) and np.all(sig <= pre * 1.2)
    # just after updates the filter's sigma equals Farrenkopf's post-update value
    just_after = [np.sqrt(np.diag(P)[:3]) for t, _, P in tail if abs(t - round(t)) < 1e-9]
    np.testing.assert_allclose(np.mean(just_after, axis=0), post, rtol=0.2)
    print(
        f"Farrenkopf post-update {math.degrees(post) * 3600:.2f} arcsec, filter "
        f"{math.degrees(np.mean(just_after)) * 3600:.2f} arcsec"
    )


def test_bias_converges_to_truth_within_3_sigma():
    rows = run(5, duration_s=300.0)
    _, e, P = rows[-1]
    assert np.all(np.abs(e[3:]) <= 3 * np.sqrt(np.diag(P)[3:]))
    assert np.sqrt(np.diag(P)[3:]).max() < math.radians(2.0 / 3600)  # < 2 deg/h


def test_ten_minute_outage_error_grows_as_the_covariance_predicts():
    runs = 20
    outage = (100.0, 701.0)  # no update at the end: the last row is 600 s into the outage
    ends, predicted = [], []
    for s in range(runs):
        rows = run(100 + s, duration_s=700.0, st_period_s=1.0, outage=outage)
        t, e, P = rows[-1]
        ends.append(e[:3] @ np.linalg.solve(P[:3, :3], e[:3]))
        predicted.append(np.sqrt(np.diag(P)[:3]))
        t0, _, P0 = min(rows, key=lambda r: abs(r[0] - outage[0]))
    mean_nees = np.mean(ends)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * runs) / runs
    assert lo <= mean_nees <= hi
    # and the covariance grew as the gyro model says: ARW, the bias uncertainty and RRW
    T = 600.0
    s0 = np.sqrt(np.diag(P0)[:3])
    sb = np.sqrt(np.diag(P0)[3:])
    expected = np.sqrt(
        s0**2
        + GYRO.arw_rad_per_rt_s**2 * T
        + sb**2 * T**2
        + GYRO.rrw_rad_per_s_per_rt_s**2 * T**3 / 3
    )
    np.testing.assert_allclose(np.mean(predicted, axis=0), expected, rtol=0.2)


def test_outlier_is_gated_and_vector_update_works():
    f = MEKF(MekfConfig.from_gyro(GYRO))
    q = quat_normalize([0.3, 0.2, -0.5, 0.7])
    f.initialize(q, R_ST)
    res = f.update_attitude(quat_multiply(q, quat_exp([0.01, 0, 0])), R_ST)  # 2000 arcsec off
    assert not res.accepted and f.n_rejected == 1
    rng = np.random.default_rng(0)
    r = rng.standard_normal((6, 3))
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    from citlalli.rotations import quat_to_matrix

    b = r @ quat_to_matrix(q)  # true directions in b
    res = f.update_vectors(b, r, SIGMA_ST)
    assert res.accepted
    assert np.linalg.norm(attitude_error(q, f.q_ib)) < 3 * SIGMA_ST


@pytest.mark.parametrize("calibration", ["off", "estimate"])
def test_persistent_rejections_reinitialize_the_filter_from_the_last_fix(calibration):
    # The estimate 2 deg off and confident; the fixes at the truth, alternately 60" either side
    # about y, so that consecutive ones disagree (their innovations differ by 120", 8.5 sigma
    # of twice R) and re-anchoring never applies: only the re-initialization rule can act.
    truth = quat_normalize([0.3, 0.2, -0.5, 0.7])
    off = quat_multiply(truth, quat_exp(np.radians([2.0, 0.0, 0.0])))
    fixes = [
        quat_multiply(truth, quat_exp([0.0, math.radians(60.0 / 3600) * (-1) ** k, 0.0]))
        for k in range(12)
    ]

    def filt(n):
        f = MEKF(MekfConfig.from_gyro(GYRO, calibration=calibration, reinitialize_after=n))
        f.initialize(off, np.eye(3) * SIGMA_ST**2, bias_b=np.array([1e-5, -2e-5, 3e-5]))
        return f

    def error_deg(f, q):
        return float(np.degrees(np.linalg.norm(attitude_error(q, f.q_ib))))

    f = filt(10)
    P_cal = f.P_full[6:, 6:].copy()
    for k in range(9):
        assert not f.update_attitude(fixes[k], R_ST).accepted
    assert error_deg(f, truth) == pytest.approx(2.0, abs=1e-6) and f.n_reinitialized == 0
    assert not f.update_attitude(fixes[9], R_ST).accepted  # the tenth in a row ...
    assert f.n_reinitialized == 1 and error_deg(f, fixes[9]) < 1e-9  # ... restarts it there
    P = f.P_full
    np.testing.assert_allclose(P[:3, :3], R_ST, rtol=1e-12)
    b0 = f.config.initial_bias_sigma_rad_s
    np.testing.assert_allclose(P[3:6, 3:6], np.eye(3) * b0**2, rtol=1e-12)
    assert not P[:6, :6][~np.eye(6, dtype=bool)].any()  # no correlations left
    if calibration != "off":
        assert not P[:6, 6:].any()
        np.testing.assert_allclose(P[6:, 6:], P_cal, rtol=1e-9)  # its own block kept
    np.testing.assert_array_equal(f.bias_b, [1e-5, -2e-5, 3e-5])  # the estimate kept
    assert f.update_attitude(truth, R_ST).accepted  # and the next fix is an update
    # Off (0), the filter stays where it was through every rejection.
    f = filt(0)
    assert not any(f.update_attitude(q, R_ST).accepted for q in fixes)
    assert f.n_reinitialized == 0 and error_deg(f, truth) == pytest.approx(2.0, abs=1e-6)
    # An accepted update restarts the count.
    f = filt(10)
    for q in [*fixes[:9], off, *fixes[:9]]:
        f.update_attitude(q, R_ST)
    assert f.n_reinitialized == 0


def test_bad_config():
    from citlalli.errors import ConfigError

    with pytest.raises(ConfigError, match="mekf.arw_rad_per_rt_s"):
        MekfConfig(arw_rad_per_rt_s=0.0, rrw_rad_per_s_per_rt_s=1e-9)
    for n in (-1, 2.5):
        with pytest.raises(ConfigError, match="mekf.reinitialize_after"):
            MekfConfig(4.4e-5, 1.5e-7, reinitialize_after=n)


def test_series_propagation_equals_sample_by_sample():
    """propagate_series (compiled quaternion chain) equals propagate sample by sample, covariance
    intervals included."""
    cfg = MekfConfig.from_gyro(GYRO, covariance_dt_s=0.04)
    a, b = MEKF(cfg), MEKF(cfg)
    for f in (a, b):
        f.initialize(quat_normalize(np.array([0.3, 0.1, -0.5, 0.8])), np.eye(3) * 1e-8)
    w = np.random.default_rng(2).standard_normal((997, 3)) * 0.01
    for x in w:
        a.propagate(x, 0.008)
    for i in range(0, len(w), 12):
        b.propagate_series(w[i : i + 12], 0.008)
    np.testing.assert_allclose(b.q_ib, a.q_ib, atol=1e-14)
    np.testing.assert_allclose(b.P, a.P, rtol=1e-9, atol=1e-30)
    assert b.t == pytest.approx(a.t)


def test_gauss_markov_bias_instability_enters_as_rate_random_walk():
    g = GyroConfig(bias_instability_deg_per_h=0.5, bias_correlation_time_s=300.0)
    c = MekfConfig.from_gyro(g)
    drive = g.gauss_markov_sigma_rad_s * math.sqrt(2.0 / 300.0)
    assert c.rrw_rad_per_s_per_rt_s == pytest.approx(math.hypot(g.rrw_rad_per_s_per_rt_s, drive))


def test_mekf_snapshot_restores_the_whole_state():
    from citlalli.sim.imu import gyro_preset

    f = MEKF(MekfConfig.from_gyro(gyro_preset("stim210"), covariance_dt_s=0.1))
    f.initialize(np.array([1.0, 0.0, 0.0, 0.0]), np.eye(3) * 1e-8)
    f.propagate_series(np.full((7, 3), 0.01), 0.008)  # leaves an interval accumulated
    snap = f.snapshot()
    q, b, P, t = f.q_ib.copy(), f.bias_b.copy(), f.P, f.t
    f.propagate_series(np.full((50, 3), -0.02), 0.008)
    f.update_attitude(np.array([0.0, 1.0, 0.0, 0.0]), np.eye(3))
    f.restore(snap)
    np.testing.assert_array_equal(f.q_ib, q)
    np.testing.assert_array_equal(f.bias_b, b)
    assert f.t == t
    np.testing.assert_array_equal(f.P, P)
    assert f.P.shape == (6, 6)  # the accumulated interval is still there to flush


@pytest.mark.parametrize("rate_deg_s", [0.0, 0.05, 3.0, 40.0])
def test_discretization_equals_van_loan(rate_deg_s):
    """The closed-form Phi and Q equal filterpy's van Loan (matrix exponential)."""
    from filterpy.common import van_loan_discretization

    from citlalli.estimators.mekf_reference import discretize
    from citlalli.rotations import skew

    w = np.radians(rate_deg_s) * np.array([0.6, -0.48, 0.64])
    arw, rrw, dt = 1e-4, 3e-6, 0.1
    F = np.zeros((6, 6))
    F[:3, :3] = -skew(w)
    F[:3, 3:] = -np.eye(3)
    G = np.diag([-arw] * 3 + [rrw] * 3)
    phi_ref, Q_ref = van_loan_discretization(F, G, dt)
    phi, Q = discretize(w, dt, arw, rrw)
    np.testing.assert_allclose(phi, phi_ref, rtol=0, atol=1e-14)
    np.testing.assert_allclose(Q, 0.5 * (Q_ref + Q_ref.T), rtol=1e-9, atol=1e-24)


def test_update_equals_filterpy_joseph_update():
    """The compiled update is filterpy's KalmanFilter.update (Joseph form) on the error state,
    followed by the multiplicative reset."""
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(3)
    f = MEKF(MekfConfig(1e-4, 1e-6))
    A = rng.standard_normal((6, 6)) * 1e-4
    P0 = A @ A.T + np.eye(6) * 1e-10
    f.initialize(quat_exp([0.1, -0.2, 0.3]), np.eye(3) * 1e-8)
    f.state[7:43] = P0.ravel()
    q0 = f.q_ib
    dz = np.radians([20.0, -10.0, 30.0]) / 3600
    R = np.diag([5.0, 5.0, 40.0]) ** 2 * (np.pi / 180 / 3600) ** 2
    res = f.update_attitude(quat_multiply(q0, quat_exp(dz)), R)
    kf = KalmanFilter(dim_x=6, dim_z=3)
    kf.x, kf.P = np.zeros((6, 1)), P0.copy()
    H = np.hstack([np.eye(3), np.zeros((3, 3))])
    kf.update(dz.reshape(3, 1), R=R, H=H)
    assert res.accepted
    np.testing.assert_allclose(f.P, 0.5 * (kf.P + kf.P.T), rtol=1e-10, atol=1e-22)
    np.testing.assert_allclose(f.bias_b, kf.x[3:, 0], rtol=1e-10, atol=1e-18)
    np.testing.assert_allclose(
        f.q_ib, quat_normalize(quat_multiply(q0, quat_exp(kf.x[:3, 0]))), atol=1e-15
    )


def test_an_update_whose_innovation_covariance_is_not_positive_definite_is_refused():
    """``spd_inv`` gives NaN for an S that is not positive definite; a NaN NIS must not pass
    the gate (``nis > gate`` is False for NaN)."""
    f = MEKF(MekfConfig(1e-6, 1e-9))
    f.initialize(np.array([1.0, 0, 0, 0]), np.eye(3) * 1e-8)
    before = f.state.copy()
    R = -np.eye(3)  # S = P + R: negative definite
    res = f.update_attitude(quat_exp(np.array([1e-4, 0, 0])), R)
    assert not res.accepted and math.isnan(res.nis)
    np.testing.assert_array_equal(f.q_ib, before[:4])
    assert f.n_rejected == 1


def test_estimate_is_the_filter_state_now():
    f = MEKF(MekfConfig(1e-6, 1e-9, covariance_dt_s=0.1))
    assert not f.estimate().initialized
    f.initialize(np.array([1.0, 0, 0, 0]), np.eye(3) * 1e-8)
    f.propagate(np.array([1e-3, 0, 0]), 0.05)  # the covariance step is still pending
    e = f.estimate()
    assert e.initialized and e.t == pytest.approx(0.05)
    np.testing.assert_array_equal(e.q_ib, f.q_ib)
    np.testing.assert_array_equal(e.P_att_b, f.P[:3, :3])
    assert e.P_att_b[0, 0] > 1e-8  # propagated, on a copy


def test_block_kernels_equal_the_full_products():
    """The plain layout's covariance step and attitude update by blocks
    (``_flush_plain``, ``_update_attitude_plain``) against ``discretize`` with full 6 x 6
    products and the general ``_update`` with ``H = [I, 0]``."""
    from citlalli.estimators import mekf_kernels as M
    from citlalli.estimators import mekf_reference as MR

    rng = np.random.default_rng(7)
    c = np.array([1e-5, 1e-7, 1e-4, 0.1, 1e9, 0.0, 0.0, 0.0])
    for _ in range(100):
        s = np.zeros(M.S_PA + M.N_AUG**2)
        s[M.S_Q], s[M.S_INIT] = 1.0, 1.0
        L = rng.standard_normal((6, 6)) * 1e-4
        P = L @ L.T + np.eye(6) * 1e-10
        s[M.S_P : M.S_T] = P.ravel()
        w, dt = rng.standard_normal(3) * 0.05, rng.uniform(0.001, 0.5)
        phi, Q = MR.discretize(w, dt, c[0], c[1])
        ref = phi @ P @ phi.T + Q
        flushed = s.copy()
        M._flush_plain(flushed, w, dt, c[0], c[1])
        np.testing.assert_allclose(
            flushed[M.S_P : M.S_T].reshape(6, 6), 0.5 * (ref + ref.T), rtol=1e-12, atol=1e-24
        )
        Lr = rng.standard_normal((3, 3)) * 1e-5
        R = Lr @ Lr.T + np.eye(3) * 1e-12
        z = rng.standard_normal(3) * 1e-4
        a, b = s.copy(), s.copy()
        ok_a, nis_a = M._update(a, c, z, np.hstack((np.eye(3), np.zeros((3, 3)))), R, c[4])
        ok_b, nis_b = M._update_attitude_plain(b, c, z, R, c[4])
        assert ok_a and ok_b and nis_b == pytest.approx(nis_a, rel=1e-10)
        np.testing.assert_allclose(b[M.S_P : M.S_T], a[M.S_P : M.S_T], rtol=1e-9, atol=1e-22)
        np.testing.assert_allclose(b[: M.S_P], a[: M.S_P], rtol=0, atol=1e-15)
    covariance = M.attitude_covariance_now(s, c)
    np.testing.assert_array_equal(covariance, M.covariance_now(s, c)[:3, :3])


@pytest.mark.parametrize("mode", [1.0, 2.0])
def test_calibration_block_kernels_equal_the_full_products(mode):
    """With gyro calibration states (consider, estimate): the in-place covariance step and
    attitude update by blocks (``_flush_augmented_blocks``, ``_update_attitude_blocks``)
    against the full 15 x 15 products (``_flush_augmented`` with ``discretize``, and the
    general ``_update`` with ``H = [I, 0]``)."""
    from citlalli.estimators import mekf_kernels as M
    from citlalli.estimators import mekf_reference as MR

    rng = np.random.default_rng(8)
    c = np.array([1e-5, 1e-7, 1e-4, 0.1, 1e9, mode, 5e-4, 1e-3])
    n = M.N_AUG
    H = np.hstack((np.eye(3), np.zeros((3, n - 3))))
    for _ in range(60):
        s = np.zeros(M.STATE_SIZE_AUG)
        s[M.S_Q], s[M.S_INIT] = 1.0, 1.0
        E = rng.standard_normal((3, 3)) * 1e-4
        M._set_gyro_error(s, E)
        L = rng.standard_normal((n, n)) * 1e-4
        P = L @ L.T + np.eye(n) * 1e-10
        s[M.S_PA : M.S_PA + n * n] = P.ravel()
        s[M.S_P : M.S_T] = P[:6, :6].ravel()
        w, dt = rng.standard_normal(3) * 0.05, rng.uniform(0.001, 0.5)
        a, b = s.copy(), s.copy()
        MR.flush_augmented(a, *MR.discretize(w, dt, c[0], c[1]), w)
        M._flush_augmented_blocks(b, w, dt, c[0], c[1])
        for lo, hi in ((M.S_PA, M.S_PA + n * n), (M.S_P, M.S_T)):
            np.testing.assert_allclose(b[lo:hi], a[lo:hi], rtol=1e-12, atol=1e-24)
        Lr = rng.standard_normal((3, 3)) * 1e-5
        R = Lr @ Lr.T + np.eye(3) * 1e-12
        z = rng.standard_normal(3) * 1e-4
        a, b = s.copy(), s.copy()
        ok_a, nis_a = M._update(a, c, z, H, R, c[4])
        ok_b, nis_b = M._update_attitude_blocks(b, c, z, R, c[4], M.S_PA, n)
        assert ok_a and ok_b and nis_b == pytest.approx(nis_a, rel=1e-10)
        for lo, hi in ((M.S_PA, M.S_PA + n * n), (M.S_P, M.S_T)):
            np.testing.assert_allclose(b[lo:hi], a[lo:hi], rtol=1e-9, atol=1e-22)
        np.testing.assert_allclose(b[: M.S_P], a[: M.S_P], rtol=0, atol=1e-15)
        np.testing.assert_allclose(b[M.S_E : M.S_PA], a[M.S_E : M.S_PA], rtol=1e-12, atol=1e-18)
        if mode == 1.0:  # consider states: never estimated
            np.testing.assert_array_equal(b[M.S_E : M.S_E + 9], E.ravel())
