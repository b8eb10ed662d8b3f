"""What a star tracker must offer to fly in the closed loop, and what it is given.

A star tracker is any object with a ``mode`` and a ``process_frame`` method
(:class:`StarTrackerPlugin`); it is built once per run from a :class:`TrackerContext` and the
keyword options of its scenario table (``[star_tracker.options]``). The built-in
:class:`~.tracker.StarTracker`, the out-of-process :class:`~.external.ExternalTracker` and
plugins such as ``examples/python_tracker.py`` all implement it; the loop calls nothing else.
What the loop guarantees (call order, times, what a plugin may keep) is in ``docs/plugins.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from citlalli.startracker.camera import CameraGeometry, CameraMount
from citlalli.startracker.messages import StarFrame, TrackerOutput
from citlalli.startracker.modes import Mode

if TYPE_CHECKING:
    from citlalli.startracker.solver import Solver
    from citlalli.startracker.tracker import TrackerConfig


@dataclass(frozen=True)
class TrackerContext:
    """What a star-tracker plugin is built with.

    Attributes
    ----------
    camera
        Intrinsics and distortion as calibrated.
    mount
        The camera mount on the body, as calibrated.
    config
        The scenario's tracker settings: ``lost_after``, ``latency_s``, exclusion angles,
        centroid and tracking settings, ``saturation_dn``, ``aberration_correction``
        (whether the scenario wants attitudes referred to the catalogue frame).
    rate_hz
        Frame rate (Hz).
    rng
        The tracker's own random stream (spawned from the scenario's seed).
    solver
        The built-in lost-in-space solver with the pattern database loaded (a plugin may use
        it, or its pieces, or ignore it): a callable so that a plugin that does not use it
        never loads it.
    source
        The scenario file (for error messages).
    epoch_utc
        The scenario's epoch (UTC, ISO 8601): frame times are seconds since it.

    Notes
    -----
    What changes from frame to frame is not here but in each :class:`~.messages.StarFrame`:
    among it the observer's barycentric velocity ``frame.v_obs_i_m_s`` (m/s, ``i`` axes: the
    Earth's orbital velocity plus the spacecraft's; None when not known). The stars in the
    frames are at their apparent places, displaced ~20" towards it; a tracker that matches them
    to catalogue directions refers its attitude to the catalogue frame with
    :func:`~.aberration.corrected_attitude` (as the built-in tracker and
    ``examples/python_tracker.py`` do), or its attitude is off by that much.
    """

    camera: CameraGeometry
    mount: CameraMount
    config: TrackerConfig
    rate_hz: float
    rng: np.random.Generator
    solver_factory: Callable[[], Solver]
    source: str = "<scenario>"
    epoch_utc: str = "2026-01-01T00:00:00Z"

    @property
    def solver(self) -> Solver:
        return self.solver_factory()


@runtime_checkable
class StarTrackerPlugin(Protocol):
    """A star tracker in the closed loop.

    The loop calls :meth:`process_frame` once per frame, in time order, and reads ``mode``
    after each call; it then applies the output ``latency_s`` after ``frame.t``.
    """

    #: The mode the next frame will be processed in.
    mode: Mode

    def process_frame(self, frame: StarFrame) -> TrackerOutput:
        """Process one frame; never raise for a frame without a solution (answer with a
        :class:`~.reasons.Reason` instead)."""
        ...


@runtime_checkable
class ClosablePlugin(Protocol):
    """A plugin that holds resources (a process, a socket): the loop calls :meth:`close` once
    at the end of the run, also when the run fails."""

    def close(self) -> None: ...
