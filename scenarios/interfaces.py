"""What a controller and an extra sensor must offer to fly in the closed loop, and what they
are given.

A controller is built once per run as ``Class(context, **options)`` (``[controller] plugin``
and ``[controller.options]`` in a scenario) with a :class:`ControllerContext`. At every
controller tick the loop calls :meth:`Controller.command` with the estimator's estimate, the
latest gyro sample and the rotor momenta, and allocates the :class:`~citlalli.messages.
TorqueCommand` to the wheels (a :class:`~citlalli.messages.WheelCommand` goes to the drives as
it is). The built-in :class:`~citlalli.scenarios.control.controller.TimelineController`
implements it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from citlalli.messages import (
    AttitudeEstimate,
    TorqueCommand,
    TruthState,
    VectorMeasurement,
    WheelCommand,
)

if TYPE_CHECKING:
    from citlalli.scenarios.control.controller import ControllerConfig


@dataclass(frozen=True)
class TimelineTarget:
    """A timeline entry with its target resolved: from ``t_s`` on, ``mode`` ("detumble",
    "hold", "slew", "rate", "nadir", "sun" or "target") towards ``q_target_ib`` (None: hold
    where the estimate is), turning at the body rate ``w_cmd_b`` (rad/s, ``b``; a "rate"
    entry), or following a pointing mode's reference (``pointing``: the mode's
    :mod:`~citlalli.scenarios.control.pointing` dataclass)."""

    t_s: float
    mode: str
    q_target_ib: np.ndarray | None
    w_cmd_b: np.ndarray | None = None
    pointing: object | None = None


@dataclass(frozen=True)
class ControllerContext:
    """What a controller plugin is built with.

    Attributes
    ----------
    config
        The scenario's ``[controller]`` gains and limits (``ControllerConfig``).
    inertia_b
        The bus inertia as designed (kg m^2, ``b``; the truth may be dispersed).
    wheel_axes_b
        Wheel spin axes (3 x n, ``b``); ``wheel_max_torque_n_m`` their torque limit.
    timeline
        The scenario's timeline (:class:`TimelineTarget`), in time order.
    rate_hz
        Controller rate (Hz).
    rng, source
        The controller's random stream; the scenario file.
    env_row, environment_dt_s
        The world's environment row (``citlalli.sim.world`` ``ENV_*``: the orbit state and the
        Sun, refreshed in place every ``environment_dt_s`` s) that the pointing modes read;
        None without one (no pointing modes then).
    """

    config: ControllerConfig
    inertia_b: np.ndarray
    wheel_axes_b: np.ndarray
    wheel_max_torque_n_m: float
    timeline: tuple[TimelineTarget, ...]
    rate_hz: float
    rng: np.random.Generator
    source: str = "<scenario>"
    env_row: np.ndarray | None = None
    environment_dt_s: float = 1.0


@runtime_checkable
class Controller(Protocol):
    """A controller in the closed loop (module docstring)."""

    def command(
        self,
        t: float,
        estimate: AttitudeEstimate,
        w_meas_b: np.ndarray,
        wheel_momentum_n_m_s: np.ndarray,
    ) -> TorqueCommand | WheelCommand:
        """The command at ``t`` (s) from the estimate, the latest measured body rate (rad/s)
        and the rotor momenta (N m s, per wheel)."""
        ...


@dataclass(frozen=True)
class SensorContext:
    """What an extra sensor (``[[sensors]]``) is built with.

    Attributes
    ----------
    rng
        The sensor's own random stream (spawned from the scenario's seed).
    rate_hz
        Its measurement rate (Hz): the loop calls :meth:`AuxSensor.measure` at it.
    source
        The scenario file (for error messages).
    """

    rng: np.random.Generator
    rate_hz: float
    source: str = "<scenario>"


@runtime_checkable
class AuxSensor(Protocol):
    """An extra sensor in the closed loop (:mod:`citlalli.sim.sensors`; the built-in
    ``magnetometer`` is :class:`~citlalli.sim.sensors.Magnetometer`).

    Built once per run as ``Class(context, **options)`` with a :class:`SensorContext`. Every
    ``1 / rate_hz`` the reference loop calls :meth:`measure` with the truth at the tick (after
    the estimator has been propagated to it) and hands the measurement, valid now, to the
    estimator's ``update_vectors``
    (:class:`~citlalli.estimators.interfaces.VectorEstimator`); while a star-tracker output is
    pending, the measurement is replayed after that output's update, in time order.
    """

    def measure(self, truth: TruthState) -> VectorMeasurement | None:
        """A measurement of ``truth``, or None when the sensor has none (e.g. the Sun in
        eclipse)."""
        ...


# Optional hooks of a star-tracker plugin ---------------------------------------------------
# A tracker need only be a StarTrackerPlugin (citlalli.startracker.interfaces); the loop checks
# each of these with isinstance and uses the hook when the tracker has it.


@runtime_checkable
class DeclaresMaxLatency(Protocol):
    """A tracker that states the longest delay its outputs can carry.

    ``max_latency_s`` (s) sizes the loop's queues of pending outputs; an output's
    ``latency_s`` above it is clipped to it and the run's ``tracker_problems`` say so, once.
    A tracker without it is held to the scenario's ``[star_tracker] latency_s``. The
    out-of-process :class:`~citlalli.startracker.external.ExternalTracker` declares it (with
    ``realtime``, its replies' measured round trips are their latency).
    """

    max_latency_s: float


@runtime_checkable
class HasProblems(Protocol):
    """A tracker that notes what went wrong (a timeout, a crash, a bad reply), one line each.

    The loop copies ``problems`` into the run's ``tracker_problems`` (after its own notes of
    refused outputs) and into the recording as they appear; it never clears the list.
    """

    problems: list[str]


@runtime_checkable
class HasFailure(Protocol):
    """A tracker whose failure makes the run's result a failure (``RunSummary.failures``):
    ``failure`` is None, or a line saying what happened (it crashed, hung, or was stopped for a
    bad reply)."""

    failure: str | None


@runtime_checkable
class TimesRoundTrips(Protocol):
    """A tracker that measures its round trips (frame sent to reply read): ``round_trip_t``
    (frame times, s) and ``round_trips_s`` (s) per frame answered, and their statistics
    (``round_trip_stats()``: ``n``, ``median_ms``, ``p95_ms``, ``max_ms``; None without any).
    The summary's ``round_trip_ms`` and ``round_trips_ms`` report them."""

    round_trip_t: list[float]
    round_trips_s: list[float]

    def round_trip_stats(self) -> dict | None: ...


@runtime_checkable
class RequestsReadout(Protocol):
    """A tracker that chooses the camera's read-out windows (``[star_tracker.readout] mode =
    "windowed"``; :mod:`citlalli.startracker.readout`).

    Before each frame that is not blinded the loop calls :meth:`readout_request`; the windows
    it returns (limited to what the camera can read) are rendered, the rest of the detector is
    not read; None reads a full frame. A tracker without it always reads full frames.
    """

    def readout_request(
        self,
        t: float,
        readout,
        w_b: np.ndarray | None = None,
        prior_q_ib: np.ndarray | None = None,
        prior_P_b: np.ndarray | None = None,
        exposure_s: float = 0.1,
    ):
        """The :class:`~citlalli.startracker.readout.WindowRequest` for the frame at ``t``
        (s), from the measured body rate (rad/s), the estimator's prior (``q_ib``, covariance
        rad^2 about ``b``; None before the first fix) and the exposure (s); or None."""
        ...
