"""MEMS IMU error model: gyro (and an optional accelerometer) from datasheet parameters.

Gyro output on the gyro axes ``g`` at each sample ``k`` (IEEE Std 952-1997 terms):

    w_meas = Q(sat((I + S + M) w_g + b_0 + b_gm[k] + b_rrw[k] + n_arw[k]))

* ``n_arw``: angle random walk, white, std ``N / sqrt(dt)`` with ``N`` in rad/sqrt(s)
  (Allan deviation ``N / sqrt(tau)``).
* ``b_rrw``: rate random walk, ``b[k+1] = b[k] + K sqrt(dt) w`` (Allan deviation
  ``K sqrt(tau / 3)``).
* ``b_gm``: bias instability as a first-order Gauss-Markov process with correlation time
  ``T_c`` (``b[k+1] = phi b[k] + sigma sqrt(1 - phi^2) w``). Its Allan deviation peaks at
  0.6174 sigma at tau = 1.89 T_c; sigma is set so that the peak equals the IEEE flicker floor
  0.664 B of the datasheet's bias instability ``B`` (Allan-variance formulas: El-Sheimy, Hou
  and Niu, "Analysis and Modeling of Inertial Sensors Using Allan Variance", IEEE TIM 2008).
* ``b_0``: turn-on bias, drawn once per run.
* ``S``: scale-factor errors (diagonal, ppm); ``M``: misalignment and non-orthogonality
  (off-diagonal, small angles), drawn once per run.
* ``sat``: clipped to the measurement range; ``Q``: rounded to the resolution (LSB).

The true rate ``w_g = R_gb w_b`` comes from MuJoCo's ``gyro`` sensor at the IMU site.
All draws come from the generator handed in (one stream per component, CONVENTIONS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from citlalli.bounds import Range, bounded, check_bounds
from citlalli.errors import ConfigError, check_finite_fields, check_range
from citlalli.jit import njit

DEG = math.pi / 180.0
#: Allan-deviation peak of a unit first-order Gauss-Markov process (at tau = 1.89 T_c).
GM_ALLAN_PEAK = 0.6174
#: Allan-deviation floor of flicker noise per unit bias-instability coefficient (IEEE 952).
FLICKER_FLOOR = 0.664


@dataclass(frozen=True)
class GyroConfig:
    """Gyro parameters in datasheet units. 1-sigma values are per axis."""

    # Ranges: the model's (>= 0), and a scenario file's, wide of any MEMS or FOG gyro (ARW > 0:
    # the filter's noise).
    rate_hz: float = bounded(100.0, 0.0, 10000.0, lo_open=True)
    arw_deg_per_rt_h: float = bounded(0.15, 0.0, scenario=Range(0.0, 100.0, lo_open=True))
    bias_instability_deg_per_h: float = bounded(0.5, 0.0, scenario=Range(0.0, 1000.0))
    bias_correlation_time_s: float = bounded(
        100.0, 0.0, lo_open=True, scenario=Range(0.0, 1e6, lo_open=True)
    )
    rrw_deg_per_h_per_rt_h: float = bounded(0.5, 0.0, scenario=Range(0.0, 1000.0))
    turn_on_bias_deg_per_h: float = bounded(4.0, 0.0, scenario=Range(0.0, 36000.0))
    scale_factor_ppm: float = bounded(500.0, 0.0, scenario=Range(0.0, 1e5))
    misalignment_mrad: float = bounded(1.0, 0.0, scenario=Range(0.0, 100.0))
    resolution_deg_per_s: float = bounded(0.22 / 3600.0, 0.0, scenario=Range(0.0, 1.0))
    range_deg_per_s: float = bounded(
        400.0, 0.0, lo_open=True, scenario=Range(0.0, 1e4, lo_open=True)
    )

    def __post_init__(self) -> None:
        check_finite_fields(self, "gyro")
        check_bounds(self, "gyro")

    # SI views -----------------------------------------------------------------------------
    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def arw_rad_per_rt_s(self) -> float:
        """Angle random walk N, rad/sqrt(s) (deg/sqrt(h) * pi/180 / 60)."""
        return self.arw_deg_per_rt_h * DEG / 60.0

    @property
    def rrw_rad_per_s_per_rt_s(self) -> float:
        """Rate random walk K, rad/s/sqrt(s) (deg/h/sqrt(h) * pi/180 / 3600 / 60)."""
        return self.rrw_deg_per_h_per_rt_h * DEG / 3600.0 / 60.0

    @property
    def gauss_markov_sigma_rad_s(self) -> float:
        """Stationary std of the Gauss-Markov bias, rad/s (see module docstring)."""
        return self.bias_instability_deg_per_h * DEG / 3600.0 * FLICKER_FLOOR / GM_ALLAN_PEAK


#: Datasheet presets. Sources: Bosch BMI088 datasheet BST-BMI088-DS001 (noise density
#: 0.014 deg/s/sqrt(Hz) -> ARW 0.84 deg/sqrt(h); zero-rate offset +-1 deg/s; sensitivity
#: tolerance +-1 %; cross-axis 0.5 %; 16 bit at +-250 deg/s); Safran STIM210 datasheet
#: TS1545 (ARW 0.15 deg/sqrt(h), bias instability 0.5 deg/h, range +-400 deg/s, resolution
#: 0.22 deg/h, scale-factor accuracy +-500 ppm, misalignment 1 mrad). Neither datasheet gives
#: bias instability (BMI088) or rate random walk: those values are typical of published Allan
#: plots of the class and marked as assumptions.
GYRO_PRESETS: dict[str, GyroConfig] = {
    "bmi088": GyroConfig(
        rate_hz=100.0,
        arw_deg_per_rt_h=0.84,
        bias_instability_deg_per_h=3.0,  # assumed (typical consumer MEMS Allan floor)
        bias_correlation_time_s=50.0,
        rrw_deg_per_h_per_rt_h=10.0,  # assumed
        turn_on_bias_deg_per_h=0.3 * 3600.0,  # +-1 deg/s as ~3 sigma
        scale_factor_ppm=3300.0,  # +-1 % as ~3 sigma
        misalignment_mrad=5.0,
        resolution_deg_per_s=250.0 / 32768.0,
        range_deg_per_s=250.0,
    ),
    "stim210": GyroConfig(
        rate_hz=125.0,
        arw_deg_per_rt_h=0.15,
        bias_instability_deg_per_h=0.5,
        bias_correlation_time_s=300.0,
        rrw_deg_per_h_per_rt_h=0.5,  # assumed
        turn_on_bias_deg_per_h=4.0,
        scale_factor_ppm=500.0,
        misalignment_mrad=1.0,
        resolution_deg_per_s=0.22 / 3600.0,
        range_deg_per_s=400.0,
    ),
}


def gyro_preset(name: str, **overrides: float) -> GyroConfig:
    """A datasheet preset, optionally with fields overridden."""
    if name not in GYRO_PRESETS:
        raise ConfigError("gyro.preset", name, "one of " + ", ".join(sorted(GYRO_PRESETS)))
    return replace(GYRO_PRESETS[name], **overrides)


class Gyro:
    """A three-axis gyro sampled at ``config.rate_hz``.

    Parameters
    ----------
    config
        Error parameters.
    rng
        This component's own random stream.
    """

    _CHUNK = 2048

    def __init__(self, config: GyroConfig, rng: np.random.Generator):
        self.config = c = config
        self._rng = rng
        dt = c.dt_s
        # Fixed errors drawn once per run (order of draws is part of the reproducibility contract).
        self.turn_on_bias_rad_s = rng.standard_normal(3) * c.turn_on_bias_deg_per_h * DEG / 3600.0
        scale = rng.standard_normal(3) * c.scale_factor_ppm * 1e-6
        off = rng.standard_normal(6) * c.misalignment_mrad * 1e-3
        m = np.diag(1.0 + scale)
        m[[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]] = off
        self.error_matrix = m
        self._phi = math.exp(-dt / c.bias_correlation_time_s)
        sigma_gm = c.gauss_markov_sigma_rad_s
        self._gm_drive = sigma_gm * math.sqrt(1.0 - self._phi**2)
        self.bias_gm_rad_s = rng.standard_normal(3) * sigma_gm
        self.bias_rrw_rad_s = np.zeros(3)
        self._arw_std = c.arw_rad_per_rt_s / math.sqrt(dt)
        self._rrw_std = c.rrw_rad_per_s_per_rt_s * math.sqrt(dt)
        self._lsb = c.resolution_deg_per_s * DEG
        self._range = c.range_deg_per_s * DEG
        self._noise = np.empty((0, 9))
        self._k = 0

    @property
    def bias_rad_s(self) -> np.ndarray:
        """True total additive bias now (turn-on + Gauss-Markov + rate random walk), rad/s."""
        return self.turn_on_bias_rad_s + self.bias_gm_rad_s + self.bias_rrw_rad_s

    def _draws(self) -> np.ndarray:
        if self._k >= len(self._noise):
            self._noise = self._rng.standard_normal((self._CHUNK, 9))
            self._k = 0
        row = self._noise[self._k]
        self._k += 1
        return row

    def measure(self, w_g_true: np.ndarray) -> np.ndarray:
        """One sample (rad/s, gyro axes) from the true rate of the gyro frame (rad/s)."""
        return self.measure_with(np.asarray(w_g_true, float).reshape(1, 3), self._draws()[None, :])[
            0
        ]

    def draws(self, n: int) -> np.ndarray:
        """The next ``n`` rows of draws (the same numbers ``n`` calls of :meth:`_draws` give)."""
        rows = []
        while n > 0:
            if self._k >= len(self._noise):
                self._noise = self._rng.standard_normal((self._CHUNK, 9))
                self._k = 0
            take = min(n, len(self._noise) - self._k)
            rows.append(self._noise[self._k : self._k + take])
            self._k += take
            n -= take
        return rows[0] if len(rows) == 1 else np.concatenate(rows)

    def measure_series(self, w_g_true: np.ndarray) -> np.ndarray:
        """Consecutive samples for a ``(n, 3)`` array of true rates, one per sample period:
        what ``n`` calls of :meth:`measure` return, in one vectorized pass."""
        w = np.asarray(w_g_true, dtype=float).reshape(-1, 3)
        n = len(w)
        if n == 0:
            return np.zeros((0, 3))
        z = self.draws(n)
        return self.measure_with(w, z)

    def measure_with(self, w_g_true: np.ndarray, z: np.ndarray) -> np.ndarray:
        """:meth:`measure_series` with the standard-normal draws ``z`` (n, 9) given."""
        return gyro_series(np.ascontiguousarray(w_g_true, dtype=float), z, *self.kernel_args())

    def kernel_args(self) -> tuple:
        """The arguments after ``(w, z)`` of :func:`gyro_series`: the error parameters and the
        bias states (updated in place)."""
        return (
            np.ascontiguousarray(self.error_matrix, dtype=float),
            np.asarray(self.turn_on_bias_rad_s, dtype=float),
            self.bias_gm_rad_s,
            self.bias_rrw_rad_s,
            self._phi,
            self._gm_drive,
            self._arw_std,
            self._rrw_std,
            self._range,
            self._lsb,
        )


@njit(cache=True)
def gyro_series(
    w: np.ndarray,
    z: np.ndarray,
    M: np.ndarray,
    b0: np.ndarray,
    b_gm: np.ndarray,
    b_rrw: np.ndarray,
    phi: float,
    gm_drive: float,
    arw_std: float,
    rrw_std: float,
    range_rad_s: float,
    lsb: float,
) -> np.ndarray:
    """Samples (rad/s, ``g``) for true rates ``w`` (n, 3) and draws ``z`` (n, 9): ARW from
    ``z[:, 0:3]``, the Gauss-Markov drive from ``z[:, 3:6]``, the rate random walk from
    ``z[:, 6:9]`` (module docstring). ``b_gm`` and ``b_rrw`` are advanced in place past the last
    sample."""
    n = w.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        gyro_sample(
            w[k, 0], w[k, 1], w[k, 2], z, k, M, b0, b_gm, b_rrw, phi, gm_drive, arw_std,
            rrw_std, range_rad_s, lsb, out[k],
        )  # fmt: skip
    return out


@njit(cache=True)
def gyro_sample(
    wx, wy, wz, z, row, M, b0, b_gm, b_rrw, phi, gm_drive, arw_std, rrw_std, range_rad_s, lsb,
    out,
):  # fmt: skip
    """One sample of :func:`gyro_series` into ``out`` (3,), from the true rate ``(wx, wy, wz)``
    and the draws ``z[row]`` (``z`` (n, 9), indexed here: a row view per sample costs more
    than the sample at 125 Hz); the bias states advance in place."""
    for i in range(3):
        v = M[i, 0] * wx + M[i, 1] * wy + M[i, 2] * wz
        v += b0[i] + b_gm[i] + b_rrw[i] + arw_std * z[row, i]
        b_gm[i] = phi * b_gm[i] + gm_drive * z[row, 3 + i]
        b_rrw[i] += rrw_std * z[row, 6 + i]
        v = min(max(v, -range_rad_s), range_rad_s)
        if lsb > 0.0:
            v = np.round(v / lsb) * lsb
        out[i] = v


@dataclass(frozen=True)
class AccelConfig:
    """Accelerometer parameters in datasheet units (optional sensor)."""

    vrw_m_per_s_per_rt_h: float = 0.07
    bias_mg: float = 2.0
    resolution_mg: float = 0.09
    range_g: float = 6.0

    def __post_init__(self) -> None:
        check_finite_fields(self, "accel")
        for name in ("vrw_m_per_s_per_rt_h", "bias_mg", "resolution_mg"):
            check_range(f"accel.{name}", getattr(self, name), 0.0, None)
        check_range("accel.range_g", self.range_g, 0.0, None, lo_open=True)


class Accelerometer:
    """Specific force (m/s^2, IMU axes) with velocity random walk, turn-on bias, quantization
    and saturation. The truth is MuJoCo's ``accelerometer`` sensor (gravity is off in MuJoCo:
    in orbit the sensor reads only non-gravitational and rotational accelerations)."""

    G0 = 9.80665

    def __init__(self, config: AccelConfig, rate_hz: float, rng: np.random.Generator):
        self.config = config
        self._rng = rng
        self._std = config.vrw_m_per_s_per_rt_h / 60.0 * math.sqrt(rate_hz)
        self.bias_m_s2 = rng.standard_normal(3) * config.bias_mg * 1e-3 * self.G0
        self._lsb = config.resolution_mg * 1e-3 * self.G0
        self._range = config.range_g * self.G0

    def measure(self, f_true: np.ndarray) -> np.ndarray:
        out = (
            np.asarray(f_true, dtype=float)
            + self.bias_m_s2
            + self._std * self._rng.standard_normal(3)
        )
        np.clip(out, -self._range, self._range, out=out)
        if self._lsb > 0.0:
            out = np.round(out / self._lsb) * self._lsb
        return out
