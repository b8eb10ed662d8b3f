"""What an attitude estimator must offer to fly in the closed loop, and what it is given.

An estimator is built once per run as ``Class(context, **options)`` (``[estimator] plugin``
and ``[estimator.options]`` in a scenario) with an :class:`EstimatorContext`. The loop
(``docs/plugins.md``) calls, in time order:

* :meth:`Estimator.propagate` with each gyro sample (the measured body rate over its interval),
  and with the last sample's rate held up to a controller or frame tick;
* :meth:`Estimator.update_attitude` with each valid star-tracker output *at the output's time of
  validity*: when the output arrives ``latency_s`` after its frame, the loop restores the
  :meth:`Estimator.snapshot` it took at the frame, updates, and replays the propagations since,
  so an estimator never sees a measurement out of order;
* :meth:`Estimator.estimate` for the controller, the tracker's prior and the metrics.

The built-in :class:`~citlalli.estimators.mekf.MEKF` implements it (and has compiled kernels
the fast loop calls instead).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from citlalli.messages import AttitudeEstimate


@dataclass(frozen=True)
class EstimatorContext:
    """What an estimator plugin is built with.

    Attributes
    ----------
    gyro
        The gyro's datasheet model (``citlalli.sim.imu.GyroConfig``: ARW, RRW, bias
        instability, rate) as the scenario gives it; the truth may be dispersed.
    default
        The built-in MEKF's configuration for that gyro (``MekfConfig``), to start from.
    rng
        The estimator's own random stream.
    source
        The scenario file (for error messages).
    """

    gyro: object
    default: object
    rng: np.random.Generator
    source: str = "<scenario>"


@runtime_checkable
class Estimator(Protocol):
    """An attitude estimator in the closed loop (module docstring)."""

    def propagate(self, w_meas_b: np.ndarray, dt: float) -> None:
        """Advance ``dt`` seconds with the measured body rate ``w_meas_b`` (rad/s, bias
        included)."""
        ...

    def update_attitude(self, q_meas_ib: np.ndarray, R_b: np.ndarray):
        """A measured attitude and its covariance (rad^2, about body axes), valid now; the first
        one may initialize the estimator. The return value is not used by the loop."""
        ...

    def estimate(self) -> AttitudeEstimate:
        """The estimate now."""
        ...

    def snapshot(self) -> object:
        """The whole state, for :meth:`restore`."""
        ...

    def restore(self, state: object) -> None:
        """Go back to a :meth:`snapshot`."""
        ...


@runtime_checkable
class VectorEstimator(Protocol):
    """An estimator that also takes direction measurements (a magnetometer's, a Sun sensor's:
    :class:`~citlalli.messages.VectorMeasurement`), valid now. The MEKF does."""

    def update_vectors(self, b_b: np.ndarray, r_i: np.ndarray, sigma_rad) -> object:
        """Body directions ``b_b`` (n, 3) with their inertial references ``r_i`` (n, 3) and
        1-sigma errors (rad)."""
        ...


@runtime_checkable
class ReportsAcceptance(Protocol):
    """What :meth:`VectorEstimator.update_vectors` may return: ``accepted`` says whether the
    measurement was used (False: refused by a gate, or before the filter is initialized). The
    reference loop counts each extra sensor's accepted and rejected measurements
    (``RunSummary.sensor_updates``); a return value without ``accepted`` counts as its truth
    value. The MEKF's :class:`~citlalli.estimators.mekf.UpdateResult` is one."""

    accepted: bool
