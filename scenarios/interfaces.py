"""What a controller must offer to fly in the closed loop, and what it is given.

A controller is built once per run as ``Class(context, **options)`` (``[controller] plugin``
and ``[controller.options]`` in a scenario) with a :class:`ControllerContext`. At every
controller tick the loop calls :meth:`Controller.command` with the estimator's estimate, the
latest gyro sample and the rotor momenta, and allocates the :class:`~citlalli.messages.
TorqueCommand` to the wheels (a :class:`~citlalli.messages.WheelCommand` goes to the drives as
it is). The built-in :class:`~citlalli.scenarios.controller.TimelineController` implements it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from citlalli.messages import AttitudeEstimate, TorqueCommand, WheelCommand


@dataclass(frozen=True)
class TimelineTarget:
    """A timeline entry with its target resolved: from ``t_s`` on, ``mode`` ("detumble",
    "hold", "slew" or "rate") towards ``q_target_ib`` (None: hold where the estimate is), or
    turning at the body rate ``w_cmd_b`` (rad/s, ``b``; a "rate" entry)."""

    t_s: float
    mode: str
    q_target_ib: np.ndarray | None
    w_cmd_b: np.ndarray | None = None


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
    """

    config: object
    inertia_b: np.ndarray
    wheel_axes_b: np.ndarray
    wheel_max_torque_n_m: float
    timeline: tuple[TimelineTarget, ...]
    rate_hz: float
    rng: np.random.Generator
    source: str = "<scenario>"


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
