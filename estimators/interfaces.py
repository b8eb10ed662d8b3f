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

Snapshot and replay, the rules an estimator can rely on and must keep
(``tests/test_reference_loop.py`` checks them):

1. At each star frame the loop calls :meth:`Estimator.snapshot` once and keeps what it returns
   with the frame's output until the output's latency has passed. The snapshot must not change
   when the estimator does afterwards (return copies, not views of arrays that
   :meth:`Estimator.propagate` writes in place).
2. When the output is due (at the first tick at or after its frame time plus latency), the
   loop first propagates to that time, then calls :meth:`Estimator.restore` with that frame's
   snapshot (each snapshot is restored at most once, oldest first), then
   :meth:`Estimator.update_attitude` if the output is valid (an invalid one: no update).
3. It then replays, in their original order and with the same arguments, every
   :meth:`Estimator.propagate` (and ``update_vectors`` of an extra sensor) made since that
   snapshot; for each later frame still pending on the way it takes a fresh
   :meth:`Estimator.snapshot` in place of the one it held. After the replay the estimator is at
   the same time as before the restore, with the measurement applied at its frame's time.
4. The estimator is never shown a measurement out of time order, and :meth:`Estimator.estimate`
   is never called between a restore and the end of its replay.

The built-in :class:`~citlalli.estimators.mekf.MEKF` implements it (and has compiled kernels
the fast loop calls instead).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from citlalli.messages import AttitudeEstimate

if TYPE_CHECKING:
    from citlalli.estimators.mekf import MekfConfig
    from citlalli.sim.imu import GyroConfig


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

    gyro: GyroConfig
    default: MekfConfig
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
