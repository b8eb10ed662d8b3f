"""Extra attitude sensors that feed the estimator besides the star tracker, and the built-in
magnetometer.

A sensor is built once per run as ``Class(context, **options)`` (``[[sensors]]`` in a scenario:
``plugin``, ``rate_hz``, ``[sensors.options]``) and, at its rate, measures the truth
(:class:`~citlalli.messages.TruthState`) into a :class:`~citlalli.messages.VectorMeasurement`
(a body direction with its inertial reference), which the loop hands to an estimator that
declares :class:`~citlalli.estimators.interfaces.VectorEstimator` (the MEKF does). What a
sensor must offer and is given: :class:`~citlalli.scenarios.interfaces.AuxSensor` and
:class:`~citlalli.scenarios.interfaces.SensorContext`. A run with
sensors takes the reference loop (``docs/plugins.md``).

:class:`Magnetometer`: three-axis, body-mounted, measuring the world's field with white noise,
a turn-on bias and a misalignment; the estimator's reference is the field model the world uses,
so a constant model error (drawn once per run) stands for the difference between the real field
and any model of it (IGRF's is ~100-200 nT in low Earth orbit: Alken et al., "International
Geomagnetic Reference Field: the thirteenth generation", Earth Planets Space 73, 2021). Default
noise and bias are those of a PNI RM3100 class sensor (RM3100 datasheet, 2020: 15 nT noise at
cycle count 200; ~13 nT resolution) with margin for the bus's own fields. The constant errors
are told to the estimator as white noise whose average over ``correlation_time_s`` has their
variance: a filter that took them as white at the sensor's rate would average them away and
become overconfident (measured: NEES 12 instead of 3, and a worse attitude than the gyro alone).
A magnetometer gives ~0.3 deg; it bounds the drift over long tracker outages, not short ones.

>>> from citlalli.messages import TruthState
>>> from citlalli.scenarios.interfaces import SensorContext
>>> import numpy as np
>>> m = Magnetometer(SensorContext(np.random.default_rng(0), 10.0), noise_nT=0.0,
...                  bias_nT=0.0, model_error_nT=0.0, misalignment_mrad=0.0)
>>> t = TruthState(0.0, np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3), np.zeros(3),
...                np.ones(3), np.array([2e-5, 0.0, 0.0]))
>>> [float(x) for x in m.measure(t).b_b]
[1.0, 0.0, 0.0]
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from citlalli.errors import check_range
from citlalli.messages import TruthState, VectorMeasurement
from citlalli.rotations import quat_exp, quat_to_matrix

if TYPE_CHECKING:
    from citlalli.scenarios.interfaces import SensorContext


class Magnetometer:
    """A three-axis magnetometer (module docstring). Options in nT and mrad."""

    def __init__(
        self,
        context: SensorContext,
        noise_nT: float = 50.0,
        bias_nT: float = 50.0,
        model_error_nT: float = 150.0,
        misalignment_mrad: float = 1.0,
        correlation_time_s: float = 600.0,
    ):
        where = "sensors.options"
        for name, v in (("noise_nT", noise_nT), ("bias_nT", bias_nT),
                        ("model_error_nT", model_error_nT),
                        ("misalignment_mrad", misalignment_mrad),
                        ("correlation_time_s", correlation_time_s)):  # fmt: skip
            check_range(f"{where}.{name}", v, 0.0, 1e5)
        rng = context.rng
        self.noise_t = noise_nT * 1e-9
        self.bias_t = rng.standard_normal(3) * bias_nT * 1e-9
        self.model_error_t = rng.standard_normal(3) * model_error_nT / math.sqrt(3) * 1e-9
        self.R_sb = quat_to_matrix(quat_exp(rng.standard_normal(3) * misalignment_mrad * 1e-3))
        self.rng = rng
        # What the estimator is told, as one white error: the noise, and the constant errors
        # (bias, model error, misalignment) weighted as one independent measurement per
        # correlation time (the white noise whose average over that time has their variance),
        # so that averaging many measurements does not make the filter believe them away.
        n_corr = max(1.0, context.rate_hz * correlation_time_s)
        b_ref = 30000.0  # nT, a typical low-orbit field for the misalignment in nT
        const2 = bias_nT**2 + model_error_nT**2 + (misalignment_mrad * 1e-3 * b_ref) ** 2
        self.error_t = math.sqrt(noise_nT**2 + const2 * n_corr) * 1e-9

    def measure(self, truth: TruthState) -> VectorMeasurement | None:
        b_true_i = np.asarray(truth.b_i, float) + self.model_error_t  # the real field
        R_bi = quat_to_matrix(truth.q_ib).T
        b = self.R_sb @ (R_bi @ b_true_i) + self.bias_t + self.noise_t * self.rng.standard_normal(3)
        n_ref = float(np.linalg.norm(truth.b_i))
        if n_ref < 1e-9 or not np.all(np.isfinite(b)):
            return None
        return VectorMeasurement(
            truth.t, "magnetometer", b / np.linalg.norm(b), truth.b_i / n_ref,
            self.error_t / n_ref,
        )  # fmt: skip
