"""The gyro model against the Allan variance of its own output, and its other error terms."""

import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.random import stream
from citlalli.sim.imu import (
    DEG,
    GYRO_PRESETS,
    AccelConfig,
    Accelerometer,
    Gyro,
    GyroConfig,
    gyro_preset,
)
from tests.allan import allan_deviation

IDEAL = dict(
    bias_instability_deg_per_h=0.0,
    rrw_deg_per_h_per_rt_h=0.0,
    turn_on_bias_deg_per_h=0.0,
    scale_factor_ppm=0.0,
    misalignment_mrad=0.0,
    resolution_deg_per_s=0.0,
)


def test_allan_deviation_recovers_arw_at_one_second():
    cfg = GyroConfig(rate_hz=100.0, arw_deg_per_rt_h=0.15, **IDEAL)
    gyro = Gyro(cfg, stream(1, "gyro"))
    out = gyro.measure_series(np.zeros((100 * 1800, 3)))
    adev = np.mean([allan_deviation(out[:, k], cfg.dt_s, [1.0])[0] for k in range(3)])
    # ARW N: sigma(tau = 1 s) = N (rad/sqrt(s))
    assert adev == pytest.approx(cfg.arw_rad_per_rt_s, rel=0.10)
    assert adev == pytest.approx(cfg.arw_rad_per_rt_s, rel=0.03)  # and in fact much closer


@pytest.mark.parametrize("seed", [2, 12])
def test_allan_deviation_recovers_rate_random_walk_slope_and_level(seed):
    # 100 h at 1 Hz: long enough that the Allan variance at tau <= 3000 s is well averaged.
    cfg = GyroConfig(
        rate_hz=1.0, arw_deg_per_rt_h=0.15, **{**IDEAL, "rrw_deg_per_h_per_rt_h": 20.0}
    )
    gyro = Gyro(cfg, stream(seed, "gyro"))
    out = gyro.measure_series(np.zeros((360000, 3)))
    taus = np.logspace(np.log10(300.0), np.log10(3000.0), 6)
    avar = np.mean([allan_deviation(out[:, k], cfg.dt_s, taus) ** 2 for k in range(3)], axis=0)
    # Remove the known ARW part, then the rest is K^2 tau / 3.
    rrw_avar = avar - cfg.arw_rad_per_rt_s**2 / taus
    slope = np.polyfit(np.log(taus), 0.5 * np.log(rrw_avar), 1)[0]
    assert slope == pytest.approx(0.5, rel=0.10)
    k_est = np.sqrt(np.mean(rrw_avar * 3.0 / taus))
    assert k_est == pytest.approx(cfg.rrw_rad_per_s_per_rt_s, rel=0.10)


def test_bias_instability_gauss_markov_peak_matches_datasheet_floor():
    cfg = GyroConfig(
        rate_hz=10.0,
        arw_deg_per_rt_h=0.0,
        **{**IDEAL, "bias_instability_deg_per_h": 0.5},
        bias_correlation_time_s=20.0,
    )
    gyro = Gyro(cfg, stream(3, "gyro"))
    out = gyro.measure_series(np.zeros((10 * 20000, 3)))
    tau_peak = 1.89 * cfg.bias_correlation_time_s
    adev = np.mean([allan_deviation(out[:, k], cfg.dt_s, [tau_peak])[0] for k in range(3)])
    assert adev == pytest.approx(0.664 * 0.5 * DEG / 3600.0, rel=0.10)


def test_scale_factor_misalignment_bias_quantization_saturation():
    cfg = GyroConfig(
        arw_deg_per_rt_h=0.0,
        **{
            **IDEAL,
            "scale_factor_ppm": 1000.0,
            "misalignment_mrad": 2.0,
            "turn_on_bias_deg_per_h": 10.0,
            "resolution_deg_per_s": 0.01,
            "range_deg_per_s": 100.0,
        },
    )
    gyro = Gyro(cfg, stream(4, "gyro"))
    w = np.array([0.1, -0.2, 0.3])
    y = gyro.measure(w)
    expected = gyro.error_matrix @ w + gyro.turn_on_bias_rad_s
    lsb = 0.01 * DEG
    assert np.all(np.abs(y - expected) <= 0.5 * lsb + 1e-15)
    np.testing.assert_allclose(np.round(y / lsb), y / lsb, atol=1e-9)
    assert not np.allclose(gyro.error_matrix, np.eye(3))
    sat = gyro.measure(np.array([10.0, -10.0, 0.0]))
    assert abs(sat[0]) == pytest.approx(100 * DEG, abs=lsb) and abs(sat[1]) == pytest.approx(
        100 * DEG, abs=lsb
    )


def test_same_seed_same_samples_and_streams_are_independent():
    w = np.tile([0.01, 0.02, -0.03], (500, 1))
    cfg = GYRO_PRESETS["bmi088"]
    a = Gyro(cfg, stream(42, "gyro")).measure_series(w)
    b = Gyro(cfg, stream(42, "gyro")).measure_series(w)
    np.testing.assert_array_equal(a, b)
    c = Gyro(cfg, stream(43, "gyro")).measure_series(w)
    assert not np.array_equal(a, c)
    # Adding an accelerometer (its own stream) leaves the gyro's numbers unchanged.
    acc = Accelerometer(AccelConfig(), 100.0, stream(42, "accel"))
    g2 = Gyro(cfg, stream(42, "gyro"))
    d = []
    for row in w:
        acc.measure(np.zeros(3))
        d.append(g2.measure(row))
    np.testing.assert_array_equal(a, np.array(d))


def test_presets_are_the_datasheet_classes():
    stim = gyro_preset("stim210")
    assert 0.10 <= stim.arw_deg_per_rt_h <= 0.15 and 0.3 <= stim.bias_instability_deg_per_h <= 0.5
    bmi = gyro_preset("bmi088")
    assert bmi.arw_deg_per_rt_h == pytest.approx(0.014 * 60)


def test_bad_gyro_input_names_field_and_range():
    with pytest.raises(ConfigError, match=r"gyro.preset = 'mpu9999'.*one of bmi088, stim210"):
        gyro_preset("mpu9999")
    with pytest.raises(ConfigError, match=r"gyro.arw_deg_per_rt_h = -1.*>= 0"):
        GyroConfig(arw_deg_per_rt_h=-1)
    with pytest.raises(ConfigError, match=r"gyro.rate_hz"):
        GyroConfig(rate_hz=0)


def test_series_equals_one_sample_at_a_time():
    """The vectorized series gives the samples (and leaves the bias state) that sample-by-sample
    calls give, from the same stream, across buffer refills and with every error on."""
    cfg = gyro_preset("stim210")
    a, b = Gyro(cfg, stream(4, "gyro")), Gyro(cfg, stream(4, "gyro"))
    w = np.random.default_rng(2).standard_normal((5000, 3)) * 0.02
    one = np.array([a.measure(x) for x in w])
    batches = np.concatenate([b.measure_series(w[i : i + 13]) for i in range(0, 5000, 13)])
    np.testing.assert_allclose(batches, one, rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.bias_rad_s, a.bias_rad_s, rtol=1e-12, atol=1e-18)


def test_compiled_samples_equal_the_model_equation():
    """gyro_series against the module docstring's equation, written out in NumPy."""
    cfg = gyro_preset("bmi088")
    g = Gyro(cfg, stream(8, "gyro"))
    rng = np.random.default_rng(1)
    w = rng.standard_normal((400, 3)) * 0.5
    z = rng.standard_normal((400, 9))
    b_gm, b_rrw = g.bias_gm_rad_s.copy(), g.bias_rrw_rad_s.copy()
    ref = []
    for k in range(400):
        y = g.error_matrix @ w[k] + g.turn_on_bias_rad_s + b_gm + b_rrw + g._arw_std * z[k, :3]
        b_gm = g._phi * b_gm + g._gm_drive * z[k, 3:6]
        b_rrw = b_rrw + g._rrw_std * z[k, 6:9]
        y = np.clip(y, -g._range, g._range)
        ref.append(np.round(y / g._lsb) * g._lsb)
    out = g.measure_with(w, z)
    np.testing.assert_allclose(out, np.array(ref), rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.bias_gm_rad_s, b_gm, rtol=1e-13)
    np.testing.assert_allclose(g.bias_rrw_rad_s, b_rrw, rtol=1e-13)
