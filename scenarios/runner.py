"""The closed loop: MuJoCo world, gyro, star tracker (images or vectors), MEKF, controller.

:class:`Runner` builds a scenario's world and models, hands their state to the compiled ticks
(:mod:`citlalli.scenarios.loop`, whose docstring gives the order of a tick) and steps in where
Python is needed: star frames with images (render, then the image pipeline), the rerun
recording at the logging rate, wheel failures (they change the MuJoCo model), the environment
for an SGP4 orbit, and every ``PYTHON_EVERY_TICKS`` ticks the gyro's next random draws and the
progress bar. At the end it turns the loop's per-frame records into the :class:`RunSummary`.

Rates (``docs/closed-loop.md``): the loop ticks at the fastest of the controller, tracker and
logging rates, in whole physics steps; the gyro samples at its own rate, each sample the average
rate over its interval; the tracker's output is applied ``latency_s`` after its frame, at the
frame's time (snapshot, update, replay: exact, not an approximation of the delay); the
controller acts on the estimate only (detumble on the gyro alone before the first fix or when
the timeline says so).
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from citlalli.errors import (
    ConfigError,
    PluginError,
    check_choice,
    interrupt_in,
    raise_pending_interrupt,
)
from citlalli.estimators.interfaces import Estimator, EstimatorContext
from citlalli.estimators.mekf import MEKF, MekfConfig
from citlalli.random import stream
from citlalli.rotations import (
    attitude_error,
    quat_canonical,
    quat_conj,
    quat_exp,
    quat_log,
    quat_multiply,
    quat_normalize,
    quat_to_matrix,
)
from citlalli.scenarios import loop as L
from citlalli.scenarios.controller import TimelineController, WheelAllocator
from citlalli.scenarios.dispersions import draw
from citlalli.scenarios.interfaces import Controller, ControllerContext, TimelineTarget
from citlalli.scenarios.plugins import build_plugin
from citlalli.scenarios.schema import Pointing, Scenario, check_step_and_rates
from citlalli.sim.disturbances import DisturbanceConfig
from citlalli.sim.environment import ATMOSPHERE
from citlalli.sim.imu import Gyro
from citlalli.sim.mujoco_c import stage_timers_off
from citlalli.sim.orbit import KeplerOrbit
from citlalli.sim.wheels import RPM, WheelFailure
from citlalli.sim.world import ENV_MOON, ENV_R, ENV_SUN, World, WorldConfig
from citlalli.startracker.camera import CameraMount, q_ic_from_pointing
from citlalli.startracker.centroid import CentroidConfig
from citlalli.startracker.interfaces import ClosablePlugin, TrackerContext
from citlalli.startracker.messages import StarFrame
from citlalli.startracker.modes import MODES, Mode
from citlalli.startracker.readout import WindowRequest, choose_readout, limit_windows
from citlalli.startracker.reasons import Reason
from citlalli.startracker.tracker import StarTracker, TrackerConfig
from citlalli.startracker.tracking import TrackingConfig
from citlalli.startracker.vector_model import REASONS

MODE_NAMES = [m.value for m in MODES]
#: The loops a run can take (``Runner(loop=...)``, ``citlalli run --loop``).
LOOPS = ("auto", "compiled", "reference")
#: Ticks between Python's visits to the loop when nothing else calls for one (the gyro's draws
#: are handed over for this stretch; the progress bar is redrawn).
PYTHON_EVERY_TICKS = 100


@dataclass
class RunSummary:
    """What a run measured. Errors are attitude-knowledge errors (truth vs MEKF) about the
    camera axes: cross-boresight (x, y) and roll (z), arcsec."""

    scenario: str
    seed: int
    duration_s: float
    images: bool
    time_to_first_fix_s: float | None
    handoffs_lis_to_tracking: int
    handoffs_tracking_to_lis: int
    tracking_fraction: float
    knowledge_rms_cross_arcsec: float | None
    knowledge_rms_roll_arcsec: float | None
    knowledge_max_arcsec: float | None
    knowledge_by_mode: dict = field(default_factory=dict)
    pointing_rms_deg: float | None = None
    peak_wheel_speed_rpm: list = field(default_factory=list)
    wheel_saturation_fraction: float = 0.0
    reasons: dict = field(default_factory=dict)
    mode_sequence: list = field(default_factory=list)  # [(t, mode, reason)] at each change
    frames: int = 0
    nees_mean: float | None = None
    real_time_factor: float = 0.0
    wall_s: float = 0.0
    recording: str | None = None
    #: The star tracker, estimator and controller that flew (their ``plugin``), and the loop.
    tracker: str = "builtin"
    estimator: str = "builtin"
    controller: str = "builtin"
    loop: str = "compiled"
    #: What went wrong with a plugin tracker (a timeout, a crash), one line each.
    tracker_problems: list = field(default_factory=list)
    #: Extra sensors' measurements: {sensor: {"accepted": n, "rejected": n}}.
    sensor_updates: dict = field(default_factory=dict)
    #: The true body's knowledge error (arcsec, camera axes), which adds the tracker mount's
    #: error (unobservable), and its NEES with the mount's calibration covariance added.
    body_knowledge_rms_cross_arcsec: float | None = None
    body_knowledge_rms_roll_arcsec: float | None = None
    body_nees_mean: float | None = None
    #: The mount's error in this run (arcsec, camera axes; zero undispersed).
    mount_error_arcsec: list = field(default_factory=list)
    #: Gyro calibration (with [estimator] calibration = "estimate" or "consider"): the error
    #: matrix E (w_meas = (I + E) w + b, attitude-reference axes) estimated, true, and the
    #: filter's sigmas, row-major (scale factors on the diagonal), in ppm; and summaries:
    #: the RMS estimate errors of the scale factors (ppm) and misalignments (mrad), and the
    #: mean of (error / sigma)^2 over the 9 (1 expected for an honest filter).
    gyro_calibration: str = "off"
    gyro_error_estimate_ppm: list = field(default_factory=list)
    gyro_error_true_ppm: list = field(default_factory=list)
    gyro_error_sigma_ppm: list = field(default_factory=list)
    gyro_scale_error_ppm: float | None = None
    gyro_misalignment_error_mrad: float | None = None
    gyro_calibration_nees: float | None = None
    #: The camera's read-out (``[star_tracker.readout] mode``), the frames read as windows,
    #: and the fraction of the detector's pixels read over all frames.
    readout: str = "full"
    windowed_frames: int = 0
    pixels_read_fraction: float | None = None
    #: Why the run's result is a failure (exit status 1), one line each: no frame gave an
    #: attitude; an external tracker crashed, hung or was stopped for a bad reply. Empty: none.
    failures: list = field(default_factory=list)
    #: An external tracker's round trips (frame sent to reply read, ms): ``n``, ``median_ms``,
    #: ``p95_ms``, ``max_ms``; and per frame answered, ``[t_s, ms]``. None / empty otherwise.
    round_trip_ms: dict | None = None
    round_trips_ms: list = field(default_factory=list)

    @property
    def failed(self) -> bool:
        return bool(self.failures)

    def to_dict(self) -> dict:
        return asdict(self)


def _disperse_spacecraft(sc: Scenario, dv: dict) -> Scenario:
    """The scenario with the spacecraft's dispersed inertia, centre of mass and wheel friction."""
    from citlalli.sim.model import body_inertia, build_model

    cfg = sc.spacecraft
    if "inertia_rel" in dv or "com_offset_mm" in dv:
        nominal = build_model(cfg)
        m = nominal.model
        bus = nominal.bus_id
        inertia = body_inertia(m, bus)
        if "inertia_rel" in dv:
            inertia = disperse_inertia(inertia, dv["inertia_rel"])
        com = np.array(m.body_ipos[bus])
        if "com_offset_mm" in dv:
            com = com + dv["com_offset_mm"] * 1e-3
        cfg = replace(
            cfg,
            inertia_kg_m2=(
                inertia[0, 0],
                inertia[1, 1],
                inertia[2, 2],
                inertia[0, 1],
                inertia[0, 2],
                inertia[1, 2],
            ),
            com_offset_m=tuple(com),
        )
    if "wheel_friction_rel" in dv:
        k = 1.0 + float(dv["wheel_friction_rel"][0])
        w = cfg.wheel
        cfg = replace(
            cfg,
            wheel=replace(
                w, coulomb_n_m=w.coulomb_n_m * k, viscous_n_m_s_per_rad=w.viscous_n_m_s_per_rad * k
            ),
        )
    return replace(sc, spacecraft=cfg)


def disperse_inertia(inertia: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """The inertia (kg m^2) of the bus with its mass spread along its axes changed by ``rel``.

    The second moments of mass ``J = tr(I)/2 1 - I`` (positive semi-definite for any body) are
    scaled along the body axes, ``J' = D J D`` with ``D = diag(sqrt(1 + rel))``, and
    ``I' = tr(J') 1 - J'``: a physical inertia for every draw (its principal moments obey the
    triangle inequality). Scaling the entries of ``I`` itself is not: on the 3U bus, whose
    smallest moment is a sixth of the others, 4 % of 5 % draws gave an impossible body, and those
    Monte Carlo runs failed.
    """
    rel = np.asarray(rel, dtype=float)
    if np.any(1.0 + rel <= 0.0):
        raise ConfigError("dispersions.inertia_rel", rel.tolist(), "draws above -1 (relative)")
    J = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    d = np.sqrt(1.0 + rel)
    J = J * np.outer(d, d)
    return np.trace(J) * np.eye(3) - J


def _q_ib_for(p: Pointing, mount: CameraMount) -> np.ndarray:
    if p.q_ib is not None:
        return quat_normalize(np.asarray(p.q_ib, float))
    return mount.q_ib(q_ic_from_pointing(p.ra_deg, p.dec_deg, p.roll_deg))


class Runner:
    """Runs one scenario (see module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        recording: str | None = None,
        progress: bool = False,
        solver=None,
        dispersed: bool = False,
        loop: str = "auto",
    ):
        self.sc = sc = scenario
        self.progress = progress
        # Dispersions (Monte Carlo): this seed's draws, applied to the truth only.
        self.dispersion = draw(sc.dispersions, stream(sc.seed, "dispersions")) if dispersed else {}
        dv = self.dispersion
        if dv:
            sc = self.sc = _disperse_spacecraft(sc, dv)
        # Disturbance torques (~1e-7 N m, slowly varying) are re-evaluated at 10 Hz.
        world_cfg = WorldConfig(
            epoch_utc=sc.epoch_utc,
            orbit=sc.orbit,
            spacecraft=sc.spacecraft,
            disturbances=DisturbanceConfig(),
        )
        self.world = World(world_cfg)
        self.world.skip_unused_physics()
        model = self.world.sc
        self.mount = CameraMount(model.star_tracker.R_bs)
        self.R_bg = model.imu.R_bs
        q0 = _q_ib_for(sc.initial, self.mount)
        w0 = np.radians(sc.initial_rate_deg_s)
        if "initial_attitude_deg" in dv:
            q0 = quat_multiply(
                q0,
                quat_exp(dv["initial_attitude_axis"] * math.radians(dv["initial_attitude_deg"][0])),
            )
        if "initial_rate_deg_s" in dv:
            w0 = w0 + np.radians(dv["initial_rate_deg_s"])
        self.world.set_state(q0, w0, np.zeros(self.world.wheels.n))
        self.gyro = Gyro(sc.gyro, stream(sc.seed, "gyro"))
        if "gyro_bias_deg_per_h" in dv:
            self.gyro.turn_on_bias_rad_s = (
                self.gyro.turn_on_bias_rad_s + np.radians(dv["gyro_bias_deg_per_h"]) / 3600
            )
        if "gyro_scale_ppm" in dv:
            self.gyro.error_matrix = self.gyro.error_matrix + np.diag(dv["gyro_scale_ppm"] * 1e-6)
        if "imu_misalignment_mrad" in dv:
            self.gyro.error_matrix = self.gyro.error_matrix @ quat_to_matrix(
                quat_exp(dv["imu_misalignment_mrad"] * 1e-3)
            )
        # The true camera mount and optics may differ from what the tracker assumes.
        self.truth_mount = self.mount
        if "camera_misalignment_arcsec" in dv:
            d_rad = np.radians(dv["camera_misalignment_arcsec"] / 3600.0)
            self.truth_mount = CameraMount(self.mount.R_bc @ quat_to_matrix(quat_exp(d_rad)))
        # The attitude reference the filter can know: the tracker's frame through the nominal
        # mount, q_true ⊗ q_align with q_align = q_bc_true ⊗ q_bc_nominal^-1 (docs/closed-loop.md),
        # and the mount's calibration covariance (body axes) for the true body's error.
        q_align = np.array([1.0, 0.0, 0.0, 0.0])
        if self.truth_mount is not self.mount:
            q_align = quat_canonical(
                quat_multiply(self.truth_mount.q_bc, quat_conj(self.mount.q_bc))
            )
        sig = np.radians(np.asarray(sc.star_tracker.mount_sigma_arcsec, float) / 3600.0)
        P_mount_b = self.mount.R_bc @ np.diag(sig**2) @ self.mount.R_bc.T
        self.align = np.concatenate((q_align, P_mount_b.ravel()))
        #: The gyro's error matrix relative to that reference, w_meas = (I + E) w + b: what a
        #: calibrating filter estimates (R_bg M R_gb R_align - I).
        R_align = quat_to_matrix(q_align)
        M_b = self.R_bg @ self.gyro.error_matrix @ self.R_bg.T
        self.gyro_error_truth = M_b @ R_align - np.eye(3)
        cam = sc.star_tracker.camera
        gain = cam.sensor.gain_e_per_dn
        tcfg = TrackerConfig(
            lost_after=sc.star_tracker.lost_after,
            latency_s=sc.star_tracker.latency_s,
            exclusion=cam.exclusion,
            centroid=CentroidConfig(psf_sigma_px=cam.optics.psf_sigma_px, gain_e_per_dn=gain),
            tracking=TrackingConfig(psf_sigma_px=cam.optics.psf_sigma_px, gain_e_per_dn=gain),
            saturation_dn=float(
                min(cam.sensor.max_dn, cam.sensor.full_well_e / gain + cam.sensor.black_level_dn)
            ),
        )
        self._solver = solver
        self.images = sc.star_tracker.images
        # Read-out bookkeeping (windowed frames, pixels read, the last full frame's time).
        self.windowed_frames, self.pixels_read, self._last_full_t = 0, 0, None
        self._detector_px = cam.width * cam.height
        if self.images:
            from citlalli.scenarios.dispersions import disperse_camera
            from citlalli.startracker.catalog import build_catalog
            from citlalli.startracker.render import StarRenderer

            # the catalogue the camera asks for (a camera file's [catalog]; a preset's Hipparcos)
            catalog = build_catalog(cam.catalog_config(sc.epoch_utc))
            true_cam = disperse_camera(cam, dv)
            self.renderer = StarRenderer(
                true_cam, catalog, stream(sc.seed, "camera_noise"), self.truth_mount
            )
            from citlalli.scenarios.plugins import build_star_tracker

            self.tracker_context = TrackerContext(
                cam.geometry(), self.mount, tcfg, sc.star_tracker.rate_hz,
                stream(sc.seed, "tracker"), self._get_solver, self._source, sc.epoch_utc,
            )  # fmt: skip
            self.tracker = build_star_tracker(sc.star_tracker, self.tracker_context)
        else:
            from citlalli.startracker.vector_model import VectorStarTracker

            db = self._get_solver().db
            self.tracker = VectorStarTracker(
                cam,
                db.u_i,
                db.mag,
                db.tree,
                stream(sc.seed, "tracker"),
                self.mount,
                tcfg,
                truth_mount=self.truth_mount,
            )
        try:  # from here on a failure releases what the tracker holds (a process)
            #: The longest delay a tracker output can carry (s): the loop's queues are sized by it.
            self.max_latency_s = float(getattr(self.tracker, "max_latency_s", tcfg.latency_s))
            self.estimator = self._build_estimator()
            self.controller = self._build_controller(model)
            self.sensors = self._build_sensors()
            wheel = sc.spacecraft.wheel
            self.allocator = WheelAllocator(
                model.wheel_axes_b, wheel.max_torque_n_m, sc.controller.null_space_gain
            )
            #: Which loop runs: "compiled" (the built-in estimator and controller, any tracker) or
            #: "reference" (plain Python through the components' public methods; any plugin).
            # Exactly the built-in classes: a subclass may override what the compiled loop skips.
            compiled_ok = (
                type(self.estimator) is MEKF
                and type(self.controller) is TimelineController
                and not self.sensors
            )
            check_choice("loop", loop, LOOPS)
            if loop == "compiled" and not compiled_ok:
                raise ConfigError(
                    "loop", loop, "reference or auto: a plugin estimator or controller, or extra "
                    "sensors, run in the reference loop", sc.source or None,
                )  # fmt: skip
            self.loop = ("compiled" if compiled_ok else "reference") if loop == "auto" else loop
            self.recorder = None
            if recording:
                from citlalli.scenarios.recording import Recorder

                self.recorder = Recorder(
                    recording,
                    sc.name,
                    sc.spacecraft.bus_size_m,
                    model.wheel_axes_b,
                    self.mount.R_bc,
                    wheel_mounts=model.wheel_mounts,
                )
            self.recording = recording
            self._image_reasons = list(Reason)
            self._problems_logged = 0
            self._setup_loop()
            self._warm_up(tcfg)
        except BaseException:
            self.close()
            raise

    def _build_estimator(self):
        """The built-in MEKF, or the scenario's ``[estimator] plugin``."""
        sc = self.sc
        # Covariance at 10 Hz (flushed before each update and frame; van Loan is exact for the
        # mean rate over the interval); the quaternion at every gyro sample.
        e = sc.estimator_settings
        default = MekfConfig.from_gyro(
            sc.gyro, covariance_dt_s=0.1, calibration=e.calibration,
            gyro_scale_sigma_ppm=sc.gyro.scale_factor_ppm
            if e.gyro_scale_sigma_ppm is None else e.gyro_scale_sigma_ppm,
            gyro_misalignment_sigma_mrad=sc.gyro.misalignment_mrad
            if e.gyro_misalignment_sigma_mrad is None else e.gyro_misalignment_sigma_mrad,
        )  # fmt: skip
        if sc.estimator.builtin:
            return MEKF(default)
        ctx = EstimatorContext(sc.gyro, default, stream(sc.seed, "estimator"), self._source)
        return build_plugin(
            "estimator", sc.estimator.plugin, sc.estimator.options, ctx, Estimator,
            "propagate, update_attitude, estimate, snapshot and restore "
            "(citlalli.estimators.interfaces.Estimator)",
        )  # fmt: skip

    def _build_controller(self, model):
        """The built-in timeline controller, or the scenario's ``[controller] plugin``."""
        sc = self.sc
        timeline = tuple(
            TimelineTarget(
                e.t_s,
                e.mode,
                _q_ib_for(e.target, self.mount) if e.target else None,
                None if e.rate_deg_s is None else np.radians(e.rate_deg_s),
            )
            for e in sc.timeline
        )
        ctx = ControllerContext(
            sc.controller, model.inertia_b, np.ascontiguousarray(model.wheel_axes_b),
            sc.spacecraft.wheel.max_torque_n_m, timeline, sc.controller.rate_hz,
            stream(sc.seed, "controller"), self._source,
        )  # fmt: skip
        if sc.controller_plugin.builtin:
            return TimelineController(ctx)
        return build_plugin(
            "controller", sc.controller_plugin.plugin, sc.controller_plugin.options, ctx,
            Controller, "command(t, estimate, w_meas_b, wheel_momentum_n_m_s) "
            "(citlalli.scenarios.interfaces.Controller)",
        )  # fmt: skip

    def _build_sensors(self) -> list:
        """The scenario's ``[[sensors]]``, built (each with its own stream)."""
        from citlalli.estimators.interfaces import VectorEstimator
        from citlalli.sim.sensors import AuxSensor, SensorContext

        sc = self.sc
        if sc.sensors and not isinstance(self.estimator, VectorEstimator):
            raise ConfigError(
                "sensors", [x.plugin for x in sc.sensors], "an estimator with update_vectors "
                f"(estimator.plugin = {sc.estimator.plugin!r} has none)", sc.source or None,
            )  # fmt: skip
        out = []
        for k, choice in enumerate(sc.sensors):
            ctx = SensorContext(stream(sc.seed, "sensors", k), choice.rate_hz, self._source)
            out.append(
                build_plugin(
                    "sensors",
                    choice.plugin,
                    choice.options,
                    ctx,
                    AuxSensor,
                    "measure(truth) (citlalli.sim.sensors.AuxSensor)",
                )  # fmt: skip
            )
        return out

    @property
    def _source(self) -> str:
        return self.sc.source or "<scenario>"

    def _get_solver(self):
        """The built-in lost-in-space solver, its database loaded on first use."""
        if self._solver is None:
            from citlalli.startracker.identify.database import DatabaseConfig, load_database
            from citlalli.startracker.solver import Solver

            cam = self.sc.star_tracker.camera
            self._solver = Solver(
                load_database(DatabaseConfig()),
                algorithm=self.sc.star_tracker.algorithm,
                fov_max_deg=float(math.ceil(cam.fov_deg * 1.02)),
            )
        return self._solver

    @property
    def solver(self):
        return self._get_solver()

    def close(self) -> None:
        """Release what a plugin tracker holds (its process) and discard an unfinished
        recording; safe to call twice."""
        if getattr(self, "recorder", None) is not None:
            self.recorder.discard()
        if isinstance(self.tracker, ClosablePlugin):
            self.tracker.close()

    def _warm_up(self, tcfg: TrackerConfig) -> None:
        """Load (or, the first time on a machine, compile) the compiled code before the timed
        loop, the way the database is loaded: with images, a frame at the initial attitude (its
        noise from a throwaway stream) through a throwaway tracker (lost in space, then
        tracking); the compiled loop over zero ticks. Nothing here touches the run's random
        streams or state."""
        if self.images and isinstance(self.tracker, StarTracker):
            q_ib = self.world.q_ib
            ro = self.renderer.config.readout
            spare = StarTracker(self.tracker.geometry, self._get_solver(), self.mount, tcfg)
            run_rng, self.renderer.rng = self.renderer.rng, np.random.default_rng(0)
            try:
                img = self.renderer.render_body(q_ib).image
                for t in (0.0, 0.2):
                    spare.process(img, t, w_b=np.zeros(3))
                req = spare.readout_request(0.4, ro, w_b=np.zeros(3)) if ro.windowed else None
                if req is not None:
                    geo = self.renderer.geometry
                    boxes = limit_windows(req.boxes, ro, (geo.height, geo.width))
                    windowed = self.renderer.render_body(q_ib, windows=boxes).image
                    spare.process(windowed, 0.4, w_b=np.zeros(3))
            finally:
                self.renderer.rng = run_rng
        self._refresh(0)
        if self.loop == "compiled":
            self._ticks(0, 0, 0, 0)

    # ------------------------------------------------------------------------------------
    def _setup_loop(self) -> None:
        """The loop's schedule, its records, and the arrays the compiled loop
        (:mod:`citlalli.scenarios.loop`) works on."""
        sc, world = self.sc, self.world
        dt = world.dt
        # Scenarios built in code (not loaded from a file) are checked here.
        check_step_and_rates(dt, sc.star_tracker.rate_hz, sc.controller.rate_hz, sc.logging.rate_hz)
        tick_hz = max(sc.controller.rate_hz, sc.star_tracker.rate_hz, sc.logging.rate_hz)
        self.steps = steps = max(1, int(round(1.0 / (tick_hz * dt))))
        self.tick = tick = steps * dt
        self.n_ticks = int(round(sc.duration_s / tick))  # >= 1: Scenario.__post_init__ checks
        self.frame_every = max(1, int(round(1.0 / (sc.star_tracker.rate_hz * tick))))
        self.log_every = max(1, int(round(1.0 / (sc.logging.rate_hz * tick))))
        self.env_every = max(1, int(round(world.config.environment_dt_s / tick)))
        self.ctrl_every = ctrl_every = max(1, int(round(1.0 / (sc.controller.rate_hz * tick))))
        wc = sc.spacecraft.wheel
        kc = np.zeros(L.K_SIZE)
        kc[[L.K_DT, L.K_STEPS, L.K_TICK, L.K_GYRO_DT, L.K_FRAME_EVERY, L.K_CTRL_EVERY]] = (
            dt, steps, tick, sc.gyro.dt_s, self.frame_every, ctrl_every
        )  # fmt: skip
        kc[[L.K_LATENCY, L.K_WHEEL_J, L.K_MAX_TORQUE, L.K_NULL_GAIN, L.K_VECTOR]] = (
            sc.star_tracker.latency_s, wc.inertia_kg_m2, wc.max_torque_n_m,
            sc.controller.null_space_gain, 0.0 if self.images else 1.0,
        )  # fmt: skip
        kc[[L.K_ENV_EVERY, L.K_JD0, L.K_CONICAL]] = (
            self.env_every, world.jd0, float(world.config.shadow_model == "conical")
        )  # fmt: skip
        # A Kepler orbit is propagated inside the compiled loop; any other (SGP4) by Python.
        self.orbit_params = (
            world.orbit.params if isinstance(world.orbit, KeplerOrbit) else np.zeros(0)
        )
        self.dist = world.disturbances.kernel_args()
        self.kc = kc
        self.phys = world.physics_args()
        # Gyro sample queue, pending outputs with their filter snapshots, the replay log.
        self.gq_t, self.gq_w, self.gq = np.zeros(4096), np.zeros((4096, 3)), np.zeros(2, np.int64)
        n_pend = int(math.ceil(self.max_latency_s * sc.star_tracker.rate_hz)) + 4
        self.pf = np.zeros((n_pend, L.PF_SIZE))
        state_size = self.estimator.state.size if isinstance(self.estimator, MEKF) else 1
        self.ps = np.zeros((n_pend, state_size))
        self.pn = np.zeros(2, np.int64)
        n_log = int((self.max_latency_s + tick) * sc.gyro.rate_hz * 2 + 4 * n_pend + 64)
        self.log = np.zeros((n_log, 5))
        self.log_n = np.zeros(1, np.int64)
        deg = math.pi / 180.0
        spikes = [(f.t_s, f.duration_s, f.magnitude_deg_s * deg) for f in sc.faults
                  if f.kind == "gyro_spike"]  # fmt: skip
        blind = [(f.t_s, f.duration_s) for f in sc.faults if f.kind == "tracker_blinded"]
        self.spikes = np.array(spikes, float).reshape(-1, 3)
        self.blinded = np.array(blind, float).reshape(-1, 2)
        n_frames = self.n_ticks // self.frame_every + 2
        self.frames = np.zeros((n_frames, L.FR_SIZE))
        self.frame_n = np.zeros(1, np.int64)
        self.pointing = np.zeros(self.n_ticks // ctrl_every + 2)
        self.pointing_n = np.zeros(1, np.int64)
        self.ls = np.zeros(L.LS_SIZE)
        self.ls[L.LS_FIRST_FIX] = -1.0
        self.ls[L.LS_T_EST] = world.t
        self.peak = np.zeros(world.wheels.n)
        #: Sun and Moon directions and the position (rows, ``i``) for the vector tracker.
        self.env = np.zeros((3, 3))
        self.has = np.ones(3)
        self._mats()
        self.gpar = np.zeros(7)
        self.gyro_z = np.zeros((0, 9))
        self.tracker_noise = np.zeros((n_frames, 3))
        if not self.images:
            tr = self.tracker
            self.tracker_noise = tr.rng.standard_normal((n_frames, 3))
            self.tr = (tr.tables(), tr.params, tr.counters, tr.truth_mount.q_bc, tr.mount.q_bc,
                       self.env, self.has, self.tracker_noise)  # fmt: skip
        else:
            self.tr = (
                (np.zeros((1, 3)), np.zeros(1), np.zeros(1), np.zeros(2, np.int64),
                 np.zeros(1, np.int64)),
                np.zeros(20), np.zeros(4, np.int64), self.mount.q_bc, self.mount.q_bc,
                self.env, self.has, self.tracker_noise,
            )  # fmt: skip
        self._gyro_args = self.gyro.kernel_args()
        if self.loop == "reference":
            from citlalli.scenarios.reference_loop import ReferenceLoop

            self.reference = ReferenceLoop(self)

    def _mats(self) -> None:
        self.mats = (
            np.ascontiguousarray(self.R_bg), np.ascontiguousarray(self.mount.R_bc),
            np.ascontiguousarray(self.allocator.A_pinv), np.ascontiguousarray(self.allocator.null),
            self.align,
        )  # fmt: skip

    def _ticks(self, k0: int, p0: int, k_end: int, log_every: int) -> tuple[int, int]:
        """The compiled loop from tick ``k0``, phase ``p0`` to the start of ``k_end``, with the
        gyro draws it will use."""
        j = int(self.ls[L.LS_GYRO_J])
        need = L.gyro_samples_until(k_end * self.steps * self.world.dt, self.sc.gyro.dt_s) - j
        if need > 0 and p0 == 0:
            self.gyro_z = self.gyro.draws(need)
            self.gpar[6] = j
        elif p0 == 0:
            self.gyro_z = np.zeros((0, 9))
            self.gpar[6] = j
        M, b0, b_gm, b_rrw, *scal = self._gyro_args
        self.gpar[:6] = scal
        gyro = (M, b0, b_gm, b_rrw, self.gpar, np.ascontiguousarray(self.gyro_z))
        est = self.estimator
        code, k = L.run_ticks(
            k0, p0, k_end, log_every, self.phys, self.kc, self.mats, est.state, est.cvec, gyro,
            self.gq_t, self.gq_w, self.gq, self.tr, self.pf, self.ps, self.pn, self.log,
            self.log_n, self.controller.kernel_args(), self.spikes, self.blinded, self.frames,
            self.frame_n, self.pointing, self.pointing_n, self.ls, self.peak, self.orbit_params,
            ATMOSPHERE, self.dist, self.world.env_row,
        )  # fmt: skip
        return int(code), int(k)

    def _refresh(self, k: int) -> None:
        """The environment and the disturbance torque at tick ``k``
        (:meth:`~citlalli.sim.world.World.refresh_environment`), and the tracker's view of it."""
        self.world.refresh_environment(k * self.tick)
        e = self.world.env_row
        self.env[0] = e[ENV_SUN : ENV_SUN + 3]
        self.env[1] = e[ENV_MOON : ENV_MOON + 3]
        self.env[2] = e[ENV_R : ENV_R + 3]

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
            kept = self.recorder.discard(keep_partial=True) if self.recorder else None
            if kept is not None:
                exc.add_note(f"the partial recording is in {kept}")
            raise
        finally:
            self.close()

    def _run(self) -> RunSummary:
        sc, world = self.sc, self.world
        tick, n_ticks = self.tick, self.n_ticks
        compiled = self.loop == "compiled"
        # Ticks at which Python steps in: wheel failures; the environment if the compiled loop
        # does not propagate the orbit; every PYTHON_EVERY_TICKS for the gyro's draws and the
        # progress bar.
        python_every = (
            self.env_every if compiled and not len(self.orbit_params) else PYTHON_EVERY_TICKS
        )
        stops = set(range(0, n_ticks, python_every))
        failures = {}
        for f in sc.faults:
            if f.kind == "wheel_failure":
                k = int(math.floor((f.t_s + 1e-9) / tick))
                if k < n_ticks:
                    stops.add(k)
                    failures.setdefault(k, []).append(f)
        stops = sorted(stops) + [n_ticks]
        log_every = self.log_every if self.recorder else 0
        logged_frames = 0
        wall0 = time.perf_counter()
        next_progress = 0.0
        for k, k_next in zip(stops[:-1], stops[1:], strict=True):
            raise_pending_interrupt()  # a Ctrl-C that a destructor dropped
            for f in failures.get(k, ()):
                world.wheels.set_failure(f.wheel, WheelFailure(f.failure))
                self.allocator.disable(f.wheel)  # FDIR: allocate over the healthy wheels
                self._mats()
            if not compiled:
                self.reference.run_ticks(k, k_next, log_every)
            else:
                if not len(self.orbit_params) and k % self.env_every == 0:
                    self._refresh(k)
                p = 0
                while True:
                    code, kk = self._ticks(k, p, k_next, log_every)
                    if code == L.DONE:
                        break
                    if code == L.NEED_FRAME:
                        self._image_frame(kk)
                        p = 2
                    else:  # LOG
                        self._log(kk * tick, world.wheels.applied_n_m)
                        p = 3
                    k = kk
            if self.recorder:
                logged_frames = self._log_tracker(logged_frames)
            t = world.t
            if self.progress and t >= next_progress:
                self._progress(t, wall0)
                next_progress += sc.duration_s / 50
        wall = time.perf_counter() - wall0
        world.set_environment(world.env_row)  # the world's view of the last one
        if self.progress:
            self._progress(world.t, wall0)
            print(file=sys.stderr)
        summary = self._summary(wall)
        if self.recorder:
            if summary.round_trips_ms:  # an external tracker's, per frame
                t_ms = np.asarray(summary.round_trips_ms, float)
                self.recorder.round_trips(t_ms[:, 0], t_ms[:, 1])
            self.recorder.commit()
        return summary

    # The two loops' ways of queueing a tracker output and recording a frame -------------------
    def queue_output(self, t_avail: float, valid: bool, q_ib: np.ndarray, R_b: np.ndarray):
        """Queue a tracker output, applied at ``t_avail`` at its frame's time (now)."""
        if self.loop == "compiled":
            L.push_output(
                t_avail, valid, q_ib, R_b, self.estimator.state, self.pf, self.ps, self.pn,
                self.log, self.log_n,
            )  # fmt: skip
        else:
            self.reference.push_output(t_avail, valid, q_ib, R_b)

    def record_frame(self, t, mode_after, code, valid, tracking, q_true) -> None:
        """The frame's record (:data:`~citlalli.scenarios.loop.FR_SIZE` columns) with the
        knowledge error of the estimate now."""
        row = self.frames[self.frame_n[0]]
        if self.loop == "compiled":
            est = self.estimator
            L.mekf_frame_row(
                row, t, mode_after, code, valid, tracking, q_true, est.state, est.cvec,
                self.mats[1], self.align,
            )  # fmt: skip
        else:
            e = self.estimator.estimate()
            L.frame_row(
                row, t, mode_after, code, valid, tracking, q_true, bool(e.initialized),
                np.asarray(e.q_ib, float), np.ascontiguousarray(e.P_att_b, dtype=float),
                self.mats[1], self.align,
            )  # fmt: skip
        self.frame_n[0] += 1

    def _summary(self, wall: float) -> RunSummary:
        sc, world = self.sc, self.world
        fr = self.frames[: self.frame_n[0]]
        reasons = Counter(self._reason_of(int(c)).value for c in fr[:, L.FR_REASON])
        mode_seq = []
        for row in fr:
            key = (MODE_NAMES[int(row[L.FR_MODE])], self._reason_of(int(row[L.FR_REASON])).value)
            if not mode_seq or tuple(mode_seq[-1][1:]) != key:
                mode_seq.append((round(float(row[L.FR_T]), 3), *key))
        run = fr[fr[:, L.FR_INIT] == 1.0]
        cols = [L.FR_CROSS, L.FR_ROLL, L.FR_NORM]
        trk = run[:, L.FR_MODE] == 1.0

        def rms(rows, i):
            return float(np.sqrt(np.mean(np.square(rows[:, cols[i]])))) if len(rows) else None

        def body(col):
            return float(np.sqrt(np.mean(np.square(run[:, col])))) if len(run) else None

        by_mode = {
            m: {"rms_cross_arcsec": rms(r, 0), "rms_roll_arcsec": rms(r, 1), "n": len(r)}
            for m, r in (("LIS", run[~trk]), ("TRACKING", run[trk]))
        }
        pointing = self.pointing[: self.pointing_n[0]]
        first = float(self.ls[L.LS_FIRST_FIX])
        # The mode before the first frame (lost in space), then after each frame.
        modes = np.concatenate(([0], fr[:, L.FR_MODE].astype(np.int64)))
        return RunSummary(
            scenario=sc.name,
            seed=sc.seed,
            duration_s=world.t,
            images=self.images,
            time_to_first_fix_s=first if first >= 0 else None,
            handoffs_lis_to_tracking=int(np.sum((modes[:-1] == 0) & (modes[1:] == 1))),
            handoffs_tracking_to_lis=int(np.sum((modes[:-1] == 1) & (modes[1:] == 0))),
            tracking_fraction=float(fr[:, L.FR_TRACKING].sum()) / max(len(fr), 1),
            knowledge_rms_cross_arcsec=rms(run, 0),
            knowledge_rms_roll_arcsec=rms(run, 1),
            knowledge_max_arcsec=float(run[:, L.FR_NORM].max()) if len(run) else None,
            knowledge_by_mode=by_mode,
            pointing_rms_deg=float(np.sqrt(np.mean(np.square(pointing))))
            if len(pointing)
            else None,
            peak_wheel_speed_rpm=[float(x / RPM) for x in self.peak],
            wheel_saturation_fraction=float(self.ls[L.LS_SAT] / max(self.ls[L.LS_CTRL], 1.0)),
            reasons=dict(reasons),
            mode_sequence=mode_seq,
            frames=len(fr),
            nees_mean=float(np.mean(run[:, L.FR_NEES])) if len(run) else None,
            real_time_factor=world.t / max(wall, 1e-9),
            wall_s=wall,
            recording=self.recording,
            tracker=sc.star_tracker.plugin,
            estimator=sc.estimator.plugin,
            controller=sc.controller_plugin.plugin,
            loop=self.loop,
            tracker_problems=list(getattr(self.tracker, "problems", []))
            + list(getattr(self, "_plugin_problems", [])),
            sensor_updates=dict(self.reference.sensor_updates) if self.loop == "reference" else {},
            body_knowledge_rms_cross_arcsec=body(L.FR_BODY_CROSS),
            body_knowledge_rms_roll_arcsec=body(L.FR_BODY_ROLL),
            body_nees_mean=float(np.mean(run[:, L.FR_BODY_NEES])) if len(run) else None,
            mount_error_arcsec=[
                float(x)
                for x in self.mount.R_bc.T @ quat_log(self.align[:4]) * (180 / math.pi * 3600)
            ],
            readout=self.renderer.config.readout.mode if self.images else "none",
            windowed_frames=self.windowed_frames,
            pixels_read_fraction=self.pixels_read / (len(fr) * self._detector_px)
            if self.images and len(fr)
            else None,
            **self._calibration_summary(),
            **self._tracker_status(len(fr), first >= 0),
        )

    def _tracker_status(self, frames: int, fixed: bool) -> dict:
        """What failed (``RunSummary.failures``) and an external tracker's round trips."""
        failures = []
        if (failure := getattr(self.tracker, "failure", None)) is not None:
            failures.append(failure)
        if frames and not fixed:
            failures.append(f"no frame gave an attitude ({frames} frames)")
        rt = getattr(self.tracker, "round_trip_stats", None)
        per_frame = [
            [float(t), float(s * 1e3)]
            for t, s in zip(
                getattr(self.tracker, "round_trip_t", []),
                getattr(self.tracker, "round_trips_s", []),
                strict=False,
            )
        ]
        return {
            "failures": failures,
            "round_trip_ms": rt() if rt is not None else None,
            "round_trips_ms": per_frame,
        }

    def _calibration_summary(self) -> dict:
        est = self.estimator
        if not getattr(est, "calibrating", False):
            return {}
        E, sig, true = est.gyro_error_matrix, est.sigma_gyro_error, self.gyro_error_truth
        err = E - true
        diag = np.eye(3, dtype=bool)
        return {
            "gyro_calibration": est.config.calibration,
            "gyro_error_estimate_ppm": (E * 1e6).ravel().tolist(),
            "gyro_error_true_ppm": (true * 1e6).ravel().tolist(),
            "gyro_error_sigma_ppm": (sig * 1e6).ravel().tolist(),
            "gyro_scale_error_ppm": float(np.sqrt(np.mean(err[diag] ** 2)) * 1e6),
            "gyro_misalignment_error_mrad": float(np.sqrt(np.mean(err[~diag] ** 2)) * 1e3),
            "gyro_calibration_nees": float(np.mean((err / sig) ** 2)),
        }

    def _reason_of(self, code: int) -> Reason:
        return REASONS[code] if not self.images else self._image_reasons[code]

    # ------------------------------------------------------------------------------------
    def _image_frame(self, k: int) -> None:
        """Render the frame of tick ``k`` from the MuJoCo attitude, process it, queue the
        output (its latency counted from the frame) and record it."""
        sc, world = self.sc, self.world
        t = k * self.tick
        world.set_environment(world.env_row)
        r_i, sun = world.env.r_i, world.env.sun_i
        moon = world.moon_i - r_i
        w_meas_b = self.w_meas_b()
        blinded = any(
            f_.kind == "tracker_blinded" and f_.t_s <= t < f_.t_s + f_.duration_s
            for f_ in sc.faults
        )
        mode_before = self.tracker.mode
        rcfg = self.renderer.config
        est = self.estimator.estimate()
        prior_q = est.q_ib if est.initialized else None
        prior_P = est.P_att_b if est.initialized else None
        geo = self.renderer.geometry
        windows = None
        if rcfg.readout.windowed and not blinded:
            windows = choose_readout(
                rcfg.readout,
                self._readout_request(t, w_meas_b, prior_q, prior_P),
                t,
                self._last_full_t,
                (geo.height, geo.width),
            )
        if blinded:
            img = np.full((geo.height, geo.width), rcfg.sensor.max_dn, np.uint16)
        else:
            img = self.renderer.render_body(
                world.q_ib, world.w_b, t=t, sun_i=sun, moon_i=moon, r_i=r_i, windows=windows
            ).image
        if windows is None:
            self._last_full_t = t
            self.pixels_read += self._detector_px
        else:
            self.windowed_frames += 1
            self.pixels_read += img.n_pixels
        frame = StarFrame(
            t=t,
            exposure_s=rcfg.optics.exposure_s,
            image=img,
            gain_e_per_dn=rcfg.sensor.gain_e_per_dn,
            saturation_dn=self.tracker_context.config.saturation_dn,
            camera=self.tracker_context.camera,
            mount=self.mount,
            w_b=w_meas_b,
            prior_q_ib=prior_q,
            prior_P_b=prior_P,
            sun_i=sun,
            moon_i=moon,
            r_i=r_i,
        )
        raw = self._tracker_call("process_frame", t, frame)
        out = self._checked(raw, t)
        if self.recorder:
            problems = list(getattr(self.tracker, "problems", [])) + getattr(
                self, "_plugin_problems", []
            )
            for text in problems[self._problems_logged :]:
                self.recorder.problem(t, text)
            self._problems_logged = len(problems)
        latency_s = min(out.latency_s, self.max_latency_s)
        R_b = self.mount.cov_b(out.P_c) if out.valid else np.zeros((3, 3))
        q = out.q_ib if out.valid else np.zeros(4)
        self.queue_output(t + latency_s, out.valid, np.asarray(q, float), np.ascontiguousarray(R_b))
        code = self._image_reasons.index(out.reason)
        mode_after = MODE_NAMES.index(self.tracker.mode.value)
        self.record_frame(
            t, mode_after, code, out.valid, out.valid and mode_before is Mode.TRACKING, world.q_ib
        )
        frames = int(self.frame_n[0])
        if self.recorder and sc.logging.image_every and (frames - 1) % sc.logging.image_every == 0:
            self.recorder.frame(
                t,
                img,
                out.centroids_uv,
                out.matched_uv,
                out.matched_hip,
                self.renderer.config.sensor.max_dn,
            )

    def _tracker_call(self, method: str, t: float, *args, **kw):
        """``tracker.method(*args, **kw)``; what it raises (but an interrupt, or a
        :class:`PluginError` it raised itself) ends the run as a one-line PluginError naming
        the plugin, the method and the time."""
        try:
            return getattr(self.tracker, method)(*args, **kw)
        except PluginError:
            raise
        except Exception as exc:
            if (stop := interrupt_in(exc)) is not None:
                raise stop from None
            raise PluginError(
                f"star_tracker.plugin = {self.sc.star_tracker.plugin!r}: {method} raised at "
                f"t = {t:.3f} s: {exc!r}"
            ) from exc

    def _readout_request(self, t, w_meas_b, prior_q, prior_P) -> WindowRequest | None:
        """The tracker's windows for the frame at ``t`` (:mod:`~citlalli.startracker.readout`),
        or None: a tracker without ``readout_request`` reads full frames."""
        if getattr(self.tracker, "readout_request", None) is None:
            return None
        req = self._tracker_call(
            "readout_request",
            t,
            t,
            self.renderer.config.readout,
            w_b=w_meas_b,
            prior_q_ib=prior_q,
            prior_P_b=prior_P,
            exposure_s=self.renderer.config.optics.exposure_s,
        )
        if req is not None and not isinstance(req, WindowRequest):
            raise PluginError(
                f"star_tracker.plugin = {self.sc.star_tracker.plugin!r}: readout_request "
                f"returned {type(req).__name__}, not a WindowRequest or None (at t = {t:.3f} s)"
            )
        return req

    def w_meas_b(self) -> np.ndarray:
        """The latest gyro sample (rad/s, body axes) the estimator has seen."""
        if self.loop == "compiled":
            return self.ls[L.LS_W_MEAS : L.LS_W_MEAS + 3].copy()
        return self.reference.w_meas.copy()

    def _checked(self, out, t: float):
        """A plugin's output, refused (``TRACKER_BAD_REPLY``, noted in the summary) if its
        attitude or covariance could corrupt the estimator."""
        from citlalli.startracker.messages import TrackerOutput

        if not isinstance(out, TrackerOutput) or not isinstance(out.reason, Reason):
            raise PluginError(
                f"star_tracker.plugin = {self.sc.star_tracker.plugin!r}: process_frame returned "
                f"{type(out).__name__}, not a TrackerOutput with a Reason (at t = {t:.3f} s)"
            )
        if not out.valid:
            return out
        problem = None
        q = None if out.q_ib is None else np.asarray(out.q_ib, float)
        P = None if out.P_c is None else np.asarray(out.P_c, float)
        if q is None or q.shape != (4,) or not np.all(np.isfinite(q)):
            problem = "q_ib missing or not finite"
        elif abs(np.linalg.norm(q) - 1.0) > 1e-6:
            problem = f"|q_ib| = {np.linalg.norm(q):.9f}, not 1"
        elif P is None or P.shape != (3, 3) or not np.all(np.isfinite(P)):
            problem = "P_c missing or not a finite 3 x 3 matrix"
        elif (
            not (np.abs(P - P.T) <= 1e-30 + 1e-9 * np.abs(P.T)).all()  # np.allclose's test
            or np.linalg.eigvalsh(P)[0] <= 0
        ):
            problem = "P_c not symmetric positive definite"
        elif not 0.0 <= out.latency_s < math.inf:
            problem = f"latency_s = {out.latency_s}"
        if problem is None:
            return out
        note = getattr(self, "_plugin_problems", None)
        if note is None:
            note = self._plugin_problems = []
        if len(note) < 20:
            note.append(f"t = {t:.3f} s: output refused: {problem}")
        return replace(out, reason=Reason.TRACKER_BAD_REPLY)

    def _log_tracker(self, done: int) -> int:
        """Tracker mode and reason of the frames since ``done`` into the recording."""
        rows = self.frames[done : self.frame_n[0]]
        self.recorder.tracker_rows(
            rows[:, L.FR_T],
            [MODE_NAMES[int(m)] for m in rows[:, L.FR_MODE]],
            [self._reason_of(int(c)).value for c in rows[:, L.FR_REASON]],
        )
        return int(self.frame_n[0])

    def _log(self, t: float, applied: np.ndarray) -> None:
        world = self.world
        world.set_environment(world.env_row)
        est = self.estimator.estimate()
        R_bi = quat_to_matrix(world.q_ib).T
        sun_b = R_bi @ (world.env.sun_i / np.linalg.norm(world.env.sun_i))
        earth_b = R_bi @ (-world.env.r_i / np.linalg.norm(world.env.r_i))
        if est.initialized:
            e_c = self.mount.R_bc.T @ attitude_error(world.q_ib, est.q_ib)
            arc = np.degrees(e_c) * 3600
            P_c = self.mount.R_bc.T @ est.P_att_b @ self.mount.R_bc
            s = np.degrees(np.sqrt(np.diag(P_c))) * 3600
            args = (
                math.hypot(arc[0], arc[1]),
                arc[2],
                3 * math.hypot(s[0], s[1]),
                3 * s[2],
                np.degrees(est.bias_b) * 3600,
                np.degrees(self.R_bg @ self.gyro.bias_rad_s) * 3600,
            )
        else:
            args = (None, None, None, None, None, None)
        self.recorder.state(
            t,
            world.q_ib,
            est.q_ib if est.initialized else None,
            sun_b,
            earth_b,
            *args,
            world.wheels.speeds_rad_s / RPM,
            applied * 1e3,
            world.wheels.angles_rad,
        )

    def _progress(self, t: float, wall0: float) -> None:
        wall = time.perf_counter() - wall0
        frac = t / self.sc.duration_s
        n = int(30 * frac)
        rtf = t / wall if wall > 0 else 0.0
        print(
            f"\r{self.sc.name} [{'#' * n}{'.' * (30 - n)}] t = {t:7.1f} s  {rtf:6.1f}x real time",
            end="",
            file=sys.stderr,
            flush=True,
        )
