"""Gyro calibration states of the MEKF (scale factors and misalignments: consider or
estimated), the attitude reference the filter can know, and consistency under dispersions.

* With zero prior sigmas the augmented filter is the plain MEKF (same estimates).
* Its structured covariance propagation and update equal the dense textbook formulas.
* In the calibration scenario the estimates converge to the truth within their sigmas.
* The default scenario's dispersed campaign has an NEES in the chi-square band.
"""

import dataclasses
import math

import numpy as np
import pytest

from citlalli.estimators.mekf import MEKF, MekfConfig
from citlalli.estimators.mekf_kernels import N_AUG, S_PA
from citlalli.estimators.mekf_reference import discretize
from citlalli.rotations import quat_exp, quat_multiply, quat_normalize
from citlalli.scenarios.app.montecarlo import nees_band
from citlalli.scenarios.engine.runner import Runner
from citlalli.scenarios.schema import EstimatorSettings, load_scenario, with_overrides

ARW, RRW = 2.5e-6, 1e-9


def _fly(calibration, scale_sigma=300.0, mis_sigma=0.5, E_true=None, seed=0, n=4000):
    """A synthetic flight: a tumbling body, a gyro with error matrix ``E_true``, and attitude
    measurements (10 arcsec) every 20 samples."""
    rng = np.random.default_rng(seed)
    f = MEKF(
        MekfConfig(ARW, RRW, covariance_dt_s=0.05, calibration=calibration,
                   gyro_scale_sigma_ppm=scale_sigma, gyro_misalignment_sigma_mrad=mis_sigma)
    )  # fmt: skip
    E = np.zeros((3, 3)) if E_true is None else E_true
    dt, q = 0.01, np.array([1.0, 0.0, 0.0, 0.0])
    sig = math.radians(10 / 3600)
    out = []
    for k in range(n):
        w = np.radians([2.0 * math.sin(k * 0.003), 1.5 * math.cos(k * 0.002), math.sin(k * 0.001)])
        w_meas = (np.eye(3) + E) @ w + 1e-5 + ARW / math.sqrt(dt) * rng.standard_normal(3)
        if k % 20 == 0:
            q_meas = quat_multiply(q, quat_exp(sig * rng.standard_normal(3)))
            f.update_attitude(q_meas, np.eye(3) * sig**2)
        f.propagate(w_meas, dt)
        q = quat_normalize(quat_multiply(q, quat_exp(w * dt)))
        out.append(np.concatenate((f.q_ib, f.bias_b)))
    assert f.n_rejected == 0
    return f, np.array(out)


@pytest.mark.parametrize("mode", ["consider", "estimate"])
def test_with_zero_prior_sigmas_the_augmented_filter_is_the_plain_mekf(mode):
    plain, a = _fly("off")
    aug, b = _fly(mode, 0.0, 0.0)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(aug.P, plain.P, rtol=1e-9, atol=1e-24)
    assert np.all(aug.gyro_error_matrix == 0.0)


def test_the_structured_propagation_equals_the_dense_one():
    """Phi differs from the identity only in its first three rows; the kernel multiplies only
    those out. Against ``Phi P Phi^T + Q`` with the whole 15 x 15 Phi (NumPy)."""
    f, _ = _fly("estimate", n=300)
    rng = np.random.default_rng(1)
    A = rng.standard_normal((N_AUG, N_AUG))
    P0 = A @ A.T * 1e-8
    f.state[S_PA:] = P0.ravel()
    w = np.radians([1.0, -2.0, 0.5])
    dt = 0.1
    f.state[45:48] = w * dt  # the accumulated rotation and interval (S_ACC_W, S_ACC_DT)
    f.state[44] = dt
    phi6, Q6 = discretize(w, dt, ARW, RRW)
    Phi = np.eye(N_AUG)
    Phi[:6, :6] = phi6
    W_e = np.zeros((3, 9))
    for i in range(3):
        W_e[i, 3 * i : 3 * i + 3] = w
    Phi[:3, 6:] = phi6[:3, 3:6] @ W_e
    Q = np.zeros((N_AUG, N_AUG))
    Q[:6, :6] = Q6
    want = Phi @ P0 @ Phi.T + Q
    np.testing.assert_allclose(f.P_full, want, rtol=1e-10, atol=1e-22)
    np.testing.assert_allclose(f.P, want[:6, :6], rtol=1e-10, atol=1e-22)  # the mirror


def test_the_multiplied_out_joseph_update_equals_the_textbook_one():
    f, _ = _fly("estimate", n=300)
    P0 = f.P_full
    sig = math.radians(8 / 3600)
    R = np.eye(3) * sig**2
    q_meas = quat_multiply(f.q_ib, quat_exp([1e-5, -2e-5, 3e-5]))
    f.update_attitude(q_meas, R)
    H = np.hstack((np.eye(3), np.zeros((3, N_AUG - 3))))
    K = P0 @ H.T @ np.linalg.inv(H @ P0 @ H.T + R)
    IKH = np.eye(N_AUG) - K @ H
    want = IKH @ P0 @ IKH.T + K @ R @ K.T
    np.testing.assert_allclose(f.P_full, want, rtol=1e-9, atol=1e-24)


def test_consider_states_are_never_estimated_but_widen_the_covariance():
    E = np.diag([400e-6, -300e-6, 200e-6])
    con, _ = _fly("consider", E_true=E)
    off, _ = _fly("off", E_true=E)
    est, _ = _fly("estimate", E_true=E, n=20000)
    assert np.all(con.gyro_error_matrix == 0.0)
    assert np.all(con.sigma_att_rad > off.sigma_att_rad)
    assert np.all(np.abs(np.diag(est.gyro_error_matrix) - np.diag(E)) < 3 * np.diag(
        est.sigma_gyro_error
    ))  # fmt: skip


def _calibration_runs(seeds, calibration="estimate"):
    sc = load_scenario("calibration")
    sc = dataclasses.replace(
        sc, estimator_settings=dataclasses.replace(sc.estimator_settings, calibration=calibration)
    )
    return [Runner(with_overrides(sc, None, s, False), dispersed=True).run() for s in seeds]


@pytest.fixture(scope="module")
def calibrated():
    return _calibration_runs([1, 2, 3])


def test_calibration_estimates_converge_to_the_truth_within_their_sigmas(calibrated):
    for r in calibrated:
        est, true, sig = (
            np.array(x)
            for x in (r.gyro_error_estimate_ppm, r.gyro_error_true_ppm, r.gyro_error_sigma_ppm)
        )
        assert np.all(np.abs(est - true) < 3 * sig), (r.seed, est - true, sig)
        assert r.gyro_calibration_nees < 3.0
        # Observed: the sigmas shrink well below the priors (600 ppm, 1.2 mrad).
        diag = [0, 4, 8]
        assert np.all(sig[diag] < 0.6 * 600) and np.all(np.delete(sig, diag) < 0.4 * 1200)
        assert r.gyro_scale_error_ppm < 400 and r.gyro_misalignment_error_mrad < 0.5


def test_calibration_improves_knowledge_and_keeps_the_filter_consistent(calibrated):
    plain = _calibration_runs([1, 2, 3], "off")
    for a, b in zip(calibrated, plain, strict=True):
        assert a.knowledge_rms_roll_arcsec < b.knowledge_rms_roll_arcsec
        assert a.nees_mean < b.nees_mean
    lo, hi = nees_band(3)
    assert lo <= np.mean([r.nees_mean for r in calibrated]) <= hi


def test_knowledge_is_taken_against_the_frame_the_tracker_realizes():
    """A mount error of 20/20/60 arcsec is unobservable with one tracker: the knowledge error
    excludes it (the filter can know it), the true body's error carries it, and its NEES uses
    the mount's calibration sigma."""
    sc = load_scenario("lis-to-tracking")
    sc = dataclasses.replace(sc, dispersions=tuple(
        d for d in sc.dispersions if d.name == "camera_misalignment_arcsec"
    ))  # fmt: skip
    nominal = Runner(with_overrides(sc, 120.0, 3, False)).run()
    mis = Runner(with_overrides(sc, 120.0, 3, False), dispersed=True).run()
    assert nominal.mount_error_arcsec == [0.0, 0.0, 0.0]
    assert nominal.body_knowledge_rms_roll_arcsec == nominal.knowledge_rms_roll_arcsec
    assert abs(mis.knowledge_rms_roll_arcsec - nominal.knowledge_rms_roll_arcsec) < 2.0
    roll = abs(mis.mount_error_arcsec[2])
    assert abs(mis.body_knowledge_rms_roll_arcsec - roll) < 3 * nominal.knowledge_rms_roll_arcsec
    assert 2.5 < mis.nees_mean < 3.5


def test_the_dispersed_campaign_is_consistent():
    """lis-to-tracking's own [dispersions] (gyro scale 300 ppm, IMU 0.5 mrad, mount 20/20/60
    arcsec, focal length 0.2 %, ...): the NEES averaged over 16 runs lies in the 95 % band,
    no run's above 9, and the true body's NEES with the mount's sigma averages near 3."""
    sc = load_scenario("lis-to-tracking")
    runs = [Runner(with_overrides(sc, None, s, False), dispersed=True).run() for s in range(16)]
    lo, hi = nees_band(16)
    nees = [r.nees_mean for r in runs]
    assert lo <= np.mean(nees) <= hi and max(nees) < 9.0, nees
    body = [r.body_nees_mean for r in runs]
    blo, bhi = nees_band(16, probability=0.99)
    assert blo <= np.mean(body) <= bhi, body


def test_calibration_settings_are_validated():
    from citlalli.errors import ConfigError

    with pytest.raises(ConfigError, match="estimator.calibration"):
        EstimatorSettings(calibration="sometimes")
    with pytest.raises(ConfigError, match="gyro_scale_sigma_ppm"):
        EstimatorSettings(gyro_scale_sigma_ppm=-1.0)
    with pytest.raises(ConfigError, match="estimator.calibration"):
        MekfConfig(ARW, RRW, calibration="yes")
