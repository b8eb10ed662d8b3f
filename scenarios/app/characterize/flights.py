"""The characterization's one seam with the rest of the application.

Everything ``citlalli characterize`` takes from the scenario machinery goes through this module
(so that it can be repointed in one place): the scenario (:func:`load_scenario`), the tracker
specs (:func:`parse_tracker_spec`: the built-in tracker, a registered plugin, a
``module:Class``, or a scenario TOML whose ``[star_tracker]`` table is taken), the tracker built
for lost-in-space draws outside the loop (:class:`LisSession`: the scenario's camera, renderer
and tracker context as the closed loop builds them), the short closed-loop flights
(:func:`fly`, on :class:`~citlalli.scenarios.engine.runner.Runner`, with the tracker's every output
recorded against the truth), the environment along the orbit (:func:`environment_along_orbit`)
and the local worker pool (:func:`map_flights`).

Errors are the measured tracker's (``TrackerOutput.q_ic`` against the true camera attitude
``q_ic = q_ib ⊗ q_bc`` at the frame's mid-exposure) and the estimator's (the loop's own frame
records, :mod:`citlalli.scenarios.engine.state`), both as body-frame rotation vectors
``q_true = q_meas ⊗ Exp(dtheta)`` about the camera axes (docs/conventions.md), in arcsec.
"""

from __future__ import annotations

import math
import os
import signal
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from citlalli.errors import ConfigError
from citlalli.rotations import attitude_error, quat_to_matrix
from citlalli.scenarios.engine import state as L
from citlalli.scenarios.engine.runner import Runner
from citlalli.scenarios.plugins import ExternalSettings, build_star_tracker, check_plugin_name
from citlalli.scenarios.plugins import resolve as resolve_plugin
from citlalli.scenarios.schema import Fault, Pointing, Scenario, TimelineEntry
from citlalli.scenarios.schema import load_scenario as _load
from citlalli.startracker.exclusion import view_geometry
from citlalli.startracker.messages import StarFrame, TrackerOutput
from citlalli.startracker.modes import Mode
from citlalli.startracker.reasons import Reason

ARCSEC = 180.0 / math.pi * 3600.0
#: The bright sources of :attr:`FlightRecord.exclusion_margin_deg`'s columns, in order.
EXCLUSION_SOURCES = (Reason.SUN_IN_FOV, Reason.MOON_IN_FOV, Reason.EARTH_IN_FOV)


def load_scenario(name_or_path: str) -> Scenario:
    """The scenario (a built-in name or a TOML path), with images (the tracker reads them)."""
    sc = _load(name_or_path)
    return replace(sc, star_tracker=replace(sc.star_tracker, images=True))


@dataclass(frozen=True)
class TrackerSpec:
    """A tracker to characterize: what ``[star_tracker] plugin`` / ``options`` /
    ``external`` would say, its display name and the file it came from (plugins are looked
    for beside it; an external program runs in its folder)."""

    name: str
    plugin: str = "builtin"
    options: tuple[tuple[str, object], ...] = ()
    external: ExternalSettings | None = None
    source: str = ""


def parse_tracker_spec(spec: str) -> TrackerSpec:
    """``--tracker SPEC``: ``builtin``, a registered name (``tetra3rs``), ``pkg.mod:Class``, or a
    scenario TOML whose ``[star_tracker]`` table is taken. A plugin is imported now, so that an
    unknown one stops the command before any work."""
    if spec.endswith(".toml"):
        if not Path(spec).is_file():
            raise ConfigError("--tracker", spec, "an existing scenario TOML file")
        st = _load(spec).star_tracker
        return TrackerSpec(Path(spec).stem, st.plugin, st.options, st.external, spec)
    plugin = check_plugin_name(spec, "--tracker")
    if plugin not in ("builtin", "external"):
        resolve_plugin(plugin, "--tracker", "")
    elif plugin == "external":
        raise ConfigError("--tracker", spec, "an external tracker through its scenario TOML")
    return TrackerSpec(plugin, plugin)


def with_tracker(sc: Scenario, tracker: TrackerSpec) -> Scenario:
    """The scenario flying ``tracker`` (with images)."""
    st = replace(
        sc.star_tracker,
        plugin=tracker.plugin,
        options=tracker.options,
        external=tracker.external,
        images=True,
    )
    return replace(sc, star_tracker=st, source=tracker.source or sc.source)


# lost in space outside the loop ------------------------------------------------------------
class LisSession:
    """One tracker answering lost-in-space frames rendered with the scenario's camera.

    The camera, its renderer (the scenario's ``camera_noise`` stream) and the tracker's
    context are the closed loop's own (a :class:`Runner` is built for them, and flies
    nothing). Before each frame the tracker is returned to lost in space: by its ``reset()``
    if it has one, else by blank frames through its own mode logic, else it is rebuilt.
    """

    def __init__(self, sc: Scenario, tracker: TrackerSpec, solver=None):
        self.name = tracker.name
        self.scenario = with_tracker(replace(sc, faults=()), tracker)
        self.runner = Runner(self.scenario, solver=solver)
        self.renderer = self.runner.renderer
        self.camera = self.renderer.config
        self.context = self.runner.tracker_context
        self.tracker = self.runner.tracker
        self.t = 0.0
        # Warm up (load or compile the tracker's code) on a throwaway frame, with a throwaway
        # noise stream, so that no measured frame carries a compilation.
        run_rng, self.renderer.rng = self.renderer.rng, np.random.default_rng(0)
        try:
            self.solve(self.renderer.render(self.runner.mount.q_ic(self.runner.world.q_ib)).image)
        finally:
            self.renderer.rng = run_rng

    @property
    def solver(self):
        return self.runner.solver

    def close(self) -> None:
        """Release what the tracker holds (a process); safe to call twice."""
        if self.tracker is not self.runner.tracker and callable(
            getattr(self.tracker, "close", None)
        ):
            self.tracker.close()
        self.runner.close()

    def _frame(self, image, t: float) -> StarFrame:
        cam = self.camera
        return StarFrame(
            t=t,
            exposure_s=cam.optics.exposure_s,
            image=image,
            gain_e_per_dn=cam.sensor.gain_e_per_dn,
            saturation_dn=self.context.config.saturation_dn,
            camera=self.context.camera,
            mount=self.context.mount,
        )

    def _to_lost(self) -> None:
        if self.tracker.mode is Mode.LOST_IN_SPACE:
            return
        if callable(getattr(self.tracker, "reset", None)):
            self.tracker.reset()
            return
        s = self.camera.sensor
        blank = np.full((self.camera.height, self.camera.width), s.black_level_dn, np.uint16)
        for _ in range(self.context.config.lost_after + 2):
            self.t += 1.0
            self.tracker.process_frame(self._frame(blank, self.t))
            if self.tracker.mode is Mode.LOST_IN_SPACE:
                return
        if callable(getattr(self.tracker, "close", None)):
            self.tracker.close()
        self.tracker = build_star_tracker(self.scenario.star_tracker, self.context)

    def solve(self, image, w_c=None) -> TrackerOutput:
        """The tracker's lost-in-space answer to ``image`` (no prior; the gyro's rate if the
        camera turns at ``w_c``, rad/s, ``c``)."""
        self._to_lost()
        self.t += 1000.0  # nothing of the last frame is near in time
        frame = self._frame(image, self.t)
        if w_c is not None:
            frame = replace(frame, w_b=self.context.mount.R_bc @ np.asarray(w_c, float))
        return self.tracker.process_frame(frame)


# closed-loop flights -----------------------------------------------------------------------
@dataclass(frozen=True)
class FlightSpec:
    """One short closed-loop flight of a measurement.

    Attributes
    ----------
    label
        What the flight measures (e.g. ``"rate cross 0.5"``).
    tracker
        The tracker that flies.
    duration_s, seed
        Flight length (s) and the scenario seed.
    pointing_deg
        Initial boresight (RA, Dec, roll), deg.
    rate_deg_s
        Initial body rate (deg/s, ``b``).
    timeline
        ``(t_s, mode, rate_deg_s or None)`` entries (the controller's; holds keep where the
        estimate is).
    faults
        ``(t_s, kind, duration_s, magnitude_deg_s)``: ``tracker_blinded`` or ``gyro_spike``.
    coast_before_fix
        No detumbling before the first fix: the body keeps its initial rate.
    recording
        A rerun recording (.rrd) to write, or "".
    accel_deg_s2
        The controller's acceleration limit (slews, rate ramps), deg/s^2; None: the
        scenario's.
    orbit_phase_deg, epoch_offset_days
        Where on its orbit the flight starts: degrees of mean anomaly after the scenario's
        (Kepler orbits), and its epoch: days after the scenario's.
    """

    label: str
    tracker: TrackerSpec
    duration_s: float
    seed: int
    pointing_deg: tuple[float, float, float]
    rate_deg_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    timeline: tuple[tuple[float, str, tuple | None], ...] = ((0.0, "hold", None),)
    faults: tuple[tuple[float, str, float, float], ...] = ()
    coast_before_fix: bool = True
    recording: str = ""
    accel_deg_s2: float | None = None
    orbit_phase_deg: float = 0.0
    epoch_offset_days: float = 0.0


@dataclass
class FlightRecord:
    """Per frame of a flight: time (s), the mode it was processed in and the one after,
    validity, reason, the tracker's error (arcsec, camera axes x, y, z; NaN without a
    solution), the true body rate (deg/s, ``b``), the estimator's knowledge error (cross and
    roll, arcsec) and NEES (NaN before the estimator starts), its error vector (arcsec,
    camera axes) from the prior it handed the tracker, and the true boresight's angle from
    the Sun, the Moon and the Earth's limb less their exclusion angles
    (``exclusion_margin_deg``, deg, columns :data:`EXCLUSION_SOURCES`: negative inside the
    cone; NaN for a source the frame did not carry), and the squared Mahalanobis distance of the
    tracker's error in its own covariance (``meas_mahalanobis``: ``e^T P_c^-1 e``; NaN without
    a solution or a covariance)."""

    label: str
    tracker: str
    t: np.ndarray
    mode_before: np.ndarray  # 1: tracking, 0: lost in space
    mode_after: np.ndarray
    valid: np.ndarray
    reason: list
    meas_error_arcsec: np.ndarray
    w_true_deg_s: np.ndarray
    knowledge_cross_arcsec: np.ndarray
    knowledge_roll_arcsec: np.ndarray
    nees: np.ndarray
    prior_error_arcsec: np.ndarray
    exclusion_margin_deg: np.ndarray
    meas_mahalanobis: np.ndarray
    time_to_first_fix_s: float | None
    frame_interval_s: float
    lost_after: int
    wall_s: float
    error: str = ""
    extra: dict = field(default_factory=dict)


class _RecordingTracker:
    """The tracker of a flight, with every output recorded against the truth."""

    def __init__(self, inner, runner: Runner):
        self.inner, self.runner = inner, runner
        self.exclusion = runner.tracker_context.config.exclusion
        self.rows: list[tuple] = []

    @property
    def mode(self):
        return self.inner.mode

    def __getattr__(self, name):  # readout_request, problems, close, failure, ...
        return getattr(self.inner, name)

    def process_frame(self, frame: StarFrame) -> TrackerOutput:
        before = self.inner.mode
        out = self.inner.process_frame(frame)
        q_ib = self.runner.world.q_ib.copy()
        q_ic_true = self.runner.parts.truth.truth_mount.q_ic(q_ib)
        err = np.full(3, np.nan)
        mahalanobis = np.nan
        if out.valid and out.q_ic is not None:
            e = attitude_error(q_ic_true, np.asarray(out.q_ic, float))
            err = e * ARCSEC
            if out.P_c is not None:
                mahalanobis = float(e @ np.linalg.solve(np.asarray(out.P_c, float), e))
        prior = np.full(3, np.nan)
        if frame.prior_q_ib is not None:
            e_b = attitude_error(q_ib, np.asarray(frame.prior_q_ib, float))
            prior = self.runner.mount.R_bc.T @ e_b * ARCSEC
        w = np.degrees(self.runner.world.w_b)
        margin = np.full(len(EXCLUSION_SOURCES), np.nan)
        view = view_geometry(
            quat_to_matrix(q_ic_true).T, self.exclusion, frame.sun_i, frame.moon_i, frame.r_i
        )
        for src in view.sources:
            margin[EXCLUSION_SOURCES.index(src.reason)] = src.angle_deg - src.exclusion_deg
        self.rows.append((frame.t, before, out, err, w, prior, margin, mahalanobis))
        return out


def scenario_for(sc: Scenario, f: FlightSpec) -> Scenario:
    """The scenario of flight ``f``."""
    sc = with_tracker(sc, f.tracker)
    ra, dec, roll = f.pointing_deg
    timeline = tuple(TimelineEntry(t, m, None, r) for t, m, r in f.timeline)
    faults = tuple(
        Fault(t, kind, duration_s=d, magnitude_deg_s=mag) for t, kind, d, mag in f.faults
    )
    ctl = sc.controller
    if f.coast_before_fix:
        ctl = replace(ctl, detumble_gain=0.0)
    if f.accel_deg_s2 is not None:
        ctl = replace(ctl, max_accel_deg_s2=f.accel_deg_s2)
    if f.orbit_phase_deg:
        if not hasattr(sc.orbit, "mean_anomaly_deg"):
            raise ConfigError("orbit", "tle", "Kepler elements (a flight at another orbit phase)")
        m = (sc.orbit.mean_anomaly_deg + f.orbit_phase_deg) % 360.0
        sc = replace(sc, orbit=replace(sc.orbit, mean_anomaly_deg=m))
    if f.epoch_offset_days:
        import datetime

        t0 = datetime.datetime.fromisoformat(sc.epoch_utc.replace("Z", "+00:00"))
        t1 = t0 + datetime.timedelta(days=f.epoch_offset_days)
        sc = replace(sc, epoch_utc=t1.strftime("%Y-%m-%dT%H:%M:%SZ"))
    sc = replace(
        sc,
        name=f"{sc.name}: {f.label}",
        duration_s=f.duration_s,
        seed=f.seed,
        initial=Pointing(ra, dec, roll),
        initial_rate_deg_s=tuple(float(x) for x in f.rate_deg_s),
        timeline=timeline,
        faults=faults,
        controller=ctl,
        dispersions=(),
    )
    return sc


def fly(sc: Scenario, f: FlightSpec, solver=None) -> FlightRecord:
    """Fly ``f`` on ``sc``'s spacecraft, camera and estimator; the record of every frame
    (and the rerun recording ``f.recording``, if named)."""
    import time

    t0 = time.perf_counter()
    runner = Runner(scenario_for(sc, f), recording=f.recording or None, solver=solver)
    rec = _RecordingTracker(runner.tracker, runner)
    runner.parts.tracker = rec
    summary = runner.run()
    fr = runner.records.frames[: runner.records.frame_n[0]]
    rows = rec.rows
    n = len(rows)
    if n != len(fr):
        raise RuntimeError(f"{n} tracker outputs for {len(fr)} frame records")

    def col(i):
        return np.array([r[i] for r in rows]) if n else np.zeros(0)

    return FlightRecord(
        label=f.label,
        tracker=f.tracker.name,
        t=col(0).astype(float),
        mode_before=np.array([r[1] is Mode.TRACKING for r in rows], np.int8),
        mode_after=fr[:, L.FR_MODE].astype(np.int8),
        valid=np.array([r[2].valid for r in rows], bool),
        reason=[r[2].reason.value for r in rows],
        meas_error_arcsec=col(3).reshape(-1, 3),
        w_true_deg_s=col(4).reshape(-1, 3),
        knowledge_cross_arcsec=fr[:, L.FR_CROSS].copy(),
        knowledge_roll_arcsec=fr[:, L.FR_ROLL].copy(),
        nees=fr[:, L.FR_NEES].copy(),
        prior_error_arcsec=col(5).reshape(-1, 3),
        exclusion_margin_deg=col(6).reshape(-1, len(EXCLUSION_SOURCES)),
        meas_mahalanobis=col(7).astype(float),
        time_to_first_fix_s=summary.time_to_first_fix_s,
        frame_interval_s=1.0 / sc.star_tracker.rate_hz,
        lost_after=sc.star_tracker.lost_after,
        wall_s=time.perf_counter() - t0,
    )


def _worker_setup() -> None:
    """A worker process: one BLAS thread; Ctrl-C is the parent's to handle."""
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _fly_job(args) -> FlightRecord:
    sc, f = args
    return fly(sc, f)


def map_flights(
    sc: Scenario, flights: list[FlightSpec], workers: int = 1, solver=None, client=None
) -> Iterator[FlightRecord]:
    """Fly each of ``flights``, yielding records in order: in this process (``workers`` 1,
    sharing ``solver``), over a local pool of ``workers`` processes, or on the Dask cluster of
    ``client`` (a ``distributed.Client``, :func:`citlalli.scenarios.app.cluster.connect`).
    A flight is the same computation wherever it runs (its scenario and seed), so the records
    are the same."""
    if client is not None:
        yield from _map_on_cluster(client, sc, flights)
        return
    if workers <= 1:
        for f in flights:
            yield fly(sc, f, solver)
        return
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(workers, initializer=_worker_setup) as pool:
        try:
            yield from pool.map(_fly_job, [(sc, f) for f in flights])
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _map_on_cluster(client, sc: Scenario, flights: list[FlightSpec]) -> Iterator[FlightRecord]:
    """The flights as Dask tasks (all submitted at once), their records in order; a lost
    scheduler is a :class:`~citlalli.scenarios.app.cluster.SchedulerLost`, and an interrupt
    cancels what has not run."""
    from citlalli.scenarios.app.cluster import results_on_cluster

    yield from results_on_cluster(client, fly, [(sc, f) for f in flights], "characterization")


# the environment along the orbit ------------------------------------------------------------
@dataclass(frozen=True)
class Environment:
    """Sun and Moon directions from the spacecraft and its position (m), ``i``, at ``t_s``;
    the orbit's period (s) and the scenario's initial camera attitude ``q_ic``."""

    t_s: np.ndarray
    sun_i: np.ndarray
    moon_i: np.ndarray
    r_i: np.ndarray
    period_s: float
    q_ic0: np.ndarray


#: Earth's gravitational parameter (m^3/s^2, WGS-84).
MU_EARTH = 3.986004418e14


def environment_along_orbit(session: LisSession, step_s: float) -> Environment:
    """The environment of ``session``'s scenario over one orbital period (from the state at
    the epoch, vis-viva: ``a = 1 / (2 / r - v^2 / mu)``), every ``step_s``."""
    world = session.runner.world
    r, v = world.orbit.state_i(0.0)
    a = 1.0 / (2.0 / np.linalg.norm(r) - float(v @ v) / MU_EARTH)
    period = 2.0 * math.pi * math.sqrt(a**3 / MU_EARTH)
    ts = np.arange(0.0, period, step_s)
    sun, moon, pos = [], [], []
    for t in ts:
        world.refresh_environment(float(t))
        sun.append(world.env.sun_i.copy())
        moon.append(world.moon_i - world.env.r_i)
        pos.append(world.env.r_i.copy())
    q_ic0 = session.runner.mount.q_ic(world.q_ib)
    return Environment(ts, np.array(sun), np.array(moon), np.array(pos), period, q_ic0)


def sky_sweeps(
    session: LisSession, arc_deg: float, n: int, exclusion=None
) -> list[tuple[float, float, float]]:
    """``n`` starting pointings (RA, Dec, roll deg) whose boresight, turned about the camera's
    x axis through ``arc_deg``, sweeps an arc that stays furthest beyond the exclusion angles
    of the Earth's limb, the Sun and the Moon at the epoch, so that a flight measures its rate,
    not an exclusion. Arcs are centred on 300 directions of a Fibonacci sphere, each with 12
    axes; the best margins come first (the worst of the three along the arc)."""
    from citlalli.rotations import matrix_to_quat, quat_from_axis_angle, quat_to_matrix
    from citlalli.startracker.camera import pointing_from_q_ic

    world = session.runner.world
    world.refresh_environment(0.0)
    exc = exclusion or session.context.config.exclusion
    r = world.env.r_i
    nadir = -r / np.linalg.norm(r)
    earth_radius_deg = math.degrees(math.asin(min(1.0, 6378137.0 / np.linalg.norm(r))))
    sun = world.env.sun_i / np.linalg.norm(world.env.sun_i)
    moon = world.moon_i - r
    moon = moon / np.linalg.norm(moon)
    k = np.arange(300) + 0.5
    z = 1.0 - 2.0 * k / 300
    lon = math.pi * (1.0 + 5.0**0.5) * k
    centres = np.column_stack(
        (np.sqrt(1 - z * z) * np.cos(lon), np.sqrt(1 - z * z) * np.sin(lon), z)
    )
    half = math.radians(0.5 * arc_deg)
    thetas = np.linspace(-half, half, 13)

    def ang(b, v):
        return np.degrees(np.arccos(np.clip(b @ v, -1.0, 1.0)))

    ranked = []
    for c in centres:
        e1 = np.cross(c, [0.0, 0.0, 1.0] if abs(c[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(c, e1)
        for phi in np.radians(np.arange(0.0, 180.0, 15.0)):
            x_c = math.cos(phi) * e1 + math.sin(phi) * e2
            b = np.array([quat_to_matrix(quat_from_axis_angle(x_c, th)) @ c for th in thetas])
            margin = min(
                float((ang(b, nadir) - earth_radius_deg).min()) - exc.earth_limb_deg,
                float(ang(b, sun).min()) - exc.sun_deg,
                float(ang(b, moon).min()) - exc.moon_deg,
            )
            ranked.append((margin, x_c, b[0]))
    ranked.sort(key=lambda m: -m[0])
    out = []
    for j in range(n):
        _, x_c, z_c = ranked[j % len(ranked)]
        R_ic = np.column_stack((x_c, np.cross(z_c, x_c), z_c))
        out.append(tuple(float(v) for v in pointing_from_q_ic(matrix_to_quat(R_ic))))
    return out
