"""One closed-loop run of a scenario: MuJoCo world, gyro, star tracker (images or vectors),
estimator, controller (:class:`Runner`).

The run is built (:mod:`~citlalli.scenarios.engine.build`), then flown by one loop backend
(:mod:`~citlalli.scenarios.engine.backend`: the compiled ticks, or the plain-Python reference
loop) in stretches between the ticks at which Python steps in: wheel failures (they change the
MuJoCo model), the environment for an SGP4 orbit, and every ``PYTHON_EVERY_TICKS`` ticks the
gyro's next random draws and the progress bar. Frames with images
(:mod:`~citlalli.scenarios.engine.frames`) and the recording
(:mod:`~citlalli.scenarios.engine.hook`) are called from inside a stretch. At the end the
loop's records become the :class:`~citlalli.scenarios.engine.summary.RunSummary`.

Rates (``docs/closed-loop.md``): the loop ticks at the fastest of the controller, tracker and
logging rates, in whole physics steps; the gyro samples at its own rate, each sample the average
rate over its interval; the tracker's output is applied ``latency_s`` after its frame, at the
frame's time (snapshot, update, replay: exact, not an approximation of the delay); the
controller acts on the estimate only (detumble on the gyro alone before the first fix or when
the timeline says so).
"""

from __future__ import annotations

import time

import numpy as np

from citlalli.errors import interrupt_in, raise_pending_interrupt
from citlalli.scenarios.engine.backend import LoopBackend, choose_backend
from citlalli.scenarios.engine.build import Parts, build_parts
from citlalli.scenarios.engine.frames import ImageFrames
from citlalli.scenarios.engine.hook import RecordingHook
from citlalli.scenarios.engine.progress import Progress
from citlalli.scenarios.engine.schedule import Schedule
from citlalli.scenarios.engine.summary import RunInfo, RunSummary, reason_decoder, summarize
from citlalli.scenarios.schema import Scenario
from citlalli.sim.mujoco_c import stage_timers_off
from citlalli.sim.wheels import WheelFailure
from citlalli.startracker.readout import limit_windows
from citlalli.startracker.tracker import StarTracker

#: The loops a run can take (``Runner(loop=...)``, ``citlalli run --loop``).
LOOPS = ("auto", "compiled", "reference")


class Runner:
    """Runs one scenario (module docstring).

    Parameters
    ----------
    scenario
        What to fly.
    recording
        The rerun recording (.rrd) to write, or None.
    progress
        Draw a progress bar on stderr.
    solver
        A lost-in-space solver to share between runs (else the built-in one, loaded on use).
    dispersed
        Apply the scenario's ``[dispersions]`` drawn from its seed (a Monte Carlo run).
    loop
        ``"compiled"``, ``"reference"`` or ``"auto"`` (the compiled loop where it can fly).
    """

    def __init__(self, scenario: Scenario, recording: str | None = None, progress: bool = False,
                 solver=None, dispersed: bool = False, loop: str = "auto"):  # fmt: skip
        self.parts: Parts = build_parts(scenario, solver, dispersed)
        self.hook: RecordingHook | None = None
        try:  # from here on a failure releases what the tracker holds (a process)
            parts = self.parts
            self.schedule = Schedule.of(parts.scenario, parts.world)
            backend = choose_backend(loop, parts)
            self.recording = recording
            self.hook = RecordingHook(recording, parts) if recording else None
            self.image_frames = (
                ImageFrames(parts, self.schedule.tick, self.hook, self.schedule.head_frame_every)
                if parts.images
                else None
            )
            self.progress = progress
            #: The loop backend that flies the run.
            self.loop: LoopBackend = backend(parts, self.schedule, self.image_frames, self.hook)
            self._warm_up()
        except BaseException:
            self.close()
            raise

    # The run's parts, by name ------------------------------------------------------------
    @property
    def sc(self) -> Scenario:
        """The scenario as flown (dispersed, with ``dispersed``)."""
        return self.parts.scenario

    @property
    def dispersion(self) -> dict:
        """This seed's dispersion draws (empty unless ``dispersed``)."""
        return self.parts.dispersion

    @property
    def world(self):
        return self.parts.world

    @property
    def estimator(self):
        return self.parts.estimator

    @property
    def tracker(self):
        return self.parts.tracker

    @property
    def renderer(self):
        return self.parts.renderer

    @property
    def mount(self):
        """The camera mount as calibrated (the tracker's; the truth's may be dispersed)."""
        return self.parts.truth.mount

    @property
    def tracker_context(self):
        return self.parts.tracker_context

    @property
    def solver(self):
        """The lost-in-space solver (loaded on first use)."""
        return self.parts.solver()

    @property
    def records(self):
        """The loop's records (:class:`~citlalli.scenarios.engine.state.Records`)."""
        return self.loop.records

    def close(self) -> None:
        """Release what a plugin tracker holds (its process) and discard an unfinished
        recording; safe to call twice."""
        if self.hook is not None:
            self.hook.discard()
        self.parts.close()

    def _warm_up(self) -> None:
        """Load (or, the first time on a machine, compile) the compiled code before the timed
        loop, the way the database is loaded: with images, a frame at the initial attitude (its
        noise from a throwaway stream) through a throwaway tracker (lost in space, then
        tracking); the compiled loop over zero ticks. Nothing here touches the run's random
        streams or state."""
        parts = self.parts
        if parts.images and isinstance(parts.tracker, StarTracker):
            renderer = parts.renderer
            q_ib = parts.world.q_ib
            ro = renderer.config.readout
            spare = StarTracker(parts.tracker.geometry, parts.solver(), parts.truth.mount,
                                parts.tracker_config)  # fmt: skip
            run_rng, renderer.rng = renderer.rng, np.random.default_rng(0)
            try:
                img = renderer.render_body(q_ib).image
                for t in (0.0, 0.2):
                    spare.process(img, t, w_b=np.zeros(3))
                req = spare.readout_request(0.4, ro, w_b=np.zeros(3)) if ro.windowed else None
                if req is not None:
                    geo = renderer.geometry
                    boxes = limit_windows(req.boxes, ro, (geo.height, geo.width))
                    windowed = renderer.render_body(q_ib, windows=boxes).image
                    spare.process(windowed, 0.4, w_b=np.zeros(3))
            finally:
                renderer.rng = run_rng
        parts.refresh_environment(0.0)
        self.loop.warm_up()

    def run(self) -> RunSummary:
        """Fly the scenario; the tracker plugin is closed at the end, also on an error.

        The recording is renamed to its path only when the run completes. After an error its
        partial recording is kept as ``<name>.partial.rrd`` (the error says so); after an
        interrupt (Ctrl-C, SIGTERM) it is discarded. An earlier file of the same name is never
        replaced by an incomplete run."""
        try:
            with stage_timers_off():  # the loop reads no MuJoCo stage timer
                return self._run()
        except Exception as exc:
            if (stop := interrupt_in(exc)) is not None:
                raise stop from None  # an interrupt that compiled code wrapped: not an error
            kept = self.hook.discard(keep_partial=True) if self.hook else None
            if kept is not None:
                exc.add_note(f"the partial recording is in {kept}")
            raise
        finally:
            self.close()

    def _run(self) -> RunSummary:
        parts, sch, loop, hook = self.parts, self.schedule, self.loop, self.hook
        world = parts.world
        failures = sch.wheel_failures(parts.scenario)
        stops = sch.stops(loop.python_every(), failures)
        log_every = sch.log_every if hook else 0
        reason_of = reason_decoder(parts.images)
        wall0 = time.perf_counter()
        progress = (
            Progress(parts.scenario.name, parts.scenario.duration_s, wall0)
            if self.progress
            else None
        )
        for k, k_next in zip(stops[:-1], stops[1:], strict=True):
            raise_pending_interrupt()  # a Ctrl-C that a destructor dropped
            for f in failures.get(k, ()):
                world.wheels.set_failure(f.wheel, WheelFailure(f.failure))
                parts.allocator.disable(f.wheel)  # FDIR: allocate over the healthy wheels
                loop.model_changed()
            loop.run_segment(k, k_next, log_every)
            if hook:
                hook.tracker_rows(loop.records, reason_of)
            if progress:
                progress.update(world.t)
        wall = time.perf_counter() - wall0
        world.set_environment(world.env_row)  # the world's view of the last one
        if progress:
            progress.end(world.t)
        summary = self._summary(wall)
        if hook:
            hook.finish(summary.round_trips_ms)
        return summary

    def _summary(self, wall: float) -> RunSummary:
        frames = self.image_frames
        info = RunInfo(
            loop=self.loop.name,
            recording=self.recording,
            wall_s=wall,
            problems=frames.problems if frames else [],
            windowed_frames=frames.head_windowed[0] if frames else 0,
            pixels_read=frames.head_pixels[0] if frames else 0,
            sensor_updates=self.loop.sensor_updates(),
            head_windowed_frames=tuple(frames.head_windowed) if frames else (),
            head_pixels_read=tuple(frames.head_pixels) if frames else (),
        )
        return summarize(self.parts, self.loop.records, info)
