"""The closed loop: MuJoCo world, gyro, star tracker (images or vectors), MEKF, controller.

Rates (``docs/design.md``): the loop ticks at the fastest of the controller, tracker and
logging rates. In each tick the physics runs its steps (MuJoCo, in two halves); the gyro
samples at its own rate, each sample the average rate over its interval (the true rate at the
interval's midpoint, interpolated through the tick's start, middle and end); the MEKF consumes
the samples up to each event (a tracker output, a frame, the controller). The star tracker runs
at its frame rate, rendered from the MuJoCo attitude at mid-exposure with the true rate's smear,
its output applied ``latency_s`` later, at the frame's time (the filter goes back to its state
then, updates, and replays the gyro samples since: exact, not an approximation of the delay);
the controller at its rate, on the estimate only (detumble on the gyro alone before the first
fix or when the timeline says so); logging to rerun at the logging rate.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from citlalli.estimators.mekf import MEKF, MekfConfig
from citlalli.random import stream
from citlalli.rotations import (
    attitude_error,
    quat_exp,
    quat_multiply,
    quat_normalize,
    quat_to_matrix,
)
from citlalli.scenarios.controller import AttitudeController, Slew, WheelAllocator
from citlalli.scenarios.dispersions import draw
from citlalli.scenarios.schema import Pointing, Scenario
from citlalli.sim.disturbances import DisturbanceConfig
from citlalli.sim.imu import Gyro
from citlalli.sim.wheels import RPM, WheelFailure
from citlalli.sim.world import World, WorldConfig
from citlalli.startracker.camera import CameraMount, q_ic_from_pointing
from citlalli.startracker.centroid import CentroidConfig
from citlalli.startracker.reasons import Reason
from citlalli.startracker.tracker import Mode, StarTracker, TrackerConfig
from citlalli.startracker.tracking import TrackingConfig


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
            scale = np.sqrt(
                1.0 + dv["inertia_rel"]
            )  # symmetric scaling keeps it a rotation's inertia
            inertia = inertia * np.outer(scale, scale)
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
            disturbance_dt_s=0.1,
        )
        self.world = World(world_cfg)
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
        if solver is None:
            from citlalli.startracker.identify.database import DatabaseConfig, load_database
            from citlalli.startracker.solver import Solver

            solver = Solver(
                load_database(DatabaseConfig()),
                algorithm=sc.star_tracker.algorithm,
                fov_max_deg=float(math.ceil(cam.fov_deg * 1.02)),
            )
        self.images = sc.star_tracker.images
        if self.images:
            from citlalli.startracker.catalog import CatalogConfig, build_catalog
            from citlalli.startracker.render import StarRenderer

            catalog = build_catalog(
                CatalogConfig(epoch_utc=sc.epoch_utc, mag_limit=cam.render_mag_limit)
            )
            true_cam = cam
            if "focal_length_rel" in dv or "distortion_k1" in dv:
                g0 = cam.geometry()
                fx = g0.fx * (1.0 + float(dv.get("focal_length_rel", [0.0])[0]))
                k1 = float(dv.get("distortion_k1", [0.0])[0])
                true_cam = replace(
                    cam,
                    fov_deg=math.degrees(2 * math.atan(cam.width / 2 / fx)),
                    distortion=(k1, *cam.distortion[1:]),
                )
            self.renderer = StarRenderer(
                true_cam, catalog, stream(sc.seed, "camera_noise"), self.truth_mount
            )
            self.tracker = StarTracker(cam.geometry(), solver, self.mount, tcfg)
        else:
            from citlalli.startracker.vector_model import VectorStarTracker

            db = solver.db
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
        # Covariance at 10 Hz (flushed before each update and frame; van Loan is exact for the
        # mean rate over the interval); the quaternion at every gyro sample.
        self.mekf = MEKF(MekfConfig.from_gyro(sc.gyro, covariance_dt_s=0.1))
        self.controller = AttitudeController(sc.controller, model.inertia_b)
        wheel = sc.spacecraft.wheel
        self.allocator = WheelAllocator(
            model.wheel_axes_b, wheel.max_torque_n_m, sc.controller.null_space_gain
        )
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
        self._warm_up(solver, tcfg)

    def _warm_up(self, solver, tcfg: TrackerConfig) -> None:
        """Load (or, the first time on a machine, compile) the compiled loops before the timed
        loop, the way the database is loaded: a frame at the initial attitude (its noise from a
        throwaway stream) through a throwaway tracker (lost in space, then tracking), a
        throwaway gyro and filter. Nothing here touches the run's random streams or state."""
        from citlalli.startracker.verify import project_stars

        q_ib = self.world.q_ib
        if self.images:
            run_rng, self.renderer.rng = self.renderer.rng, np.random.default_rng(0)
            try:
                img = self.renderer.render_body(q_ib).image
            finally:
                self.renderer.rng = run_rng
            spare = StarTracker(self.tracker.geometry, solver, self.mount, tcfg)
            for t in (0.0, 0.2):
                spare.process(img, t, w_b=np.zeros(3))
        else:
            tr = self.tracker
            project_stars(self.mount.q_ic(q_ib), tr.u_i, tr.tree, tr.geometry, tr.max_stars)
        g = Gyro(self.sc.gyro, np.random.default_rng(0))
        f = MEKF(self.mekf.config)
        f.initialize(q_ib, np.eye(3) * 1e-8)
        f.propagate_series(g.measure_series(np.zeros((3, 3))), self.sc.gyro.dt_s)
        f.update_attitude(q_ib, np.eye(3) * 1e-8)

    # ------------------------------------------------------------------------------------
    def _timeline_at(self, t: float):
        active = None
        for e in self.sc.timeline:
            if e.t_s <= t + 1e-9:
                active = e
        return active

    def run(self) -> RunSummary:
        sc, world = self.sc, self.world
        dt = world.dt
        # One tick per period of the fastest of controller, tracker and logging; the physics
        # runs in between (in two halves, for the gyro's truth), the gyro samples at its own
        # rate and the estimator consumes them up to each event.
        tick_hz = max(sc.controller.rate_hz, sc.star_tracker.rate_hz, sc.logging.rate_hz)
        sub = max(2, 2 * int(round(1.0 / (tick_hz * dt) / 2.0)))
        tick = sub * dt
        n_ticks = int(round(sc.duration_s / tick))
        frame_every = max(1, int(round(1.0 / (sc.star_tracker.rate_hz * tick))))
        ctrl_every = max(1, int(round(1.0 / (sc.controller.rate_hz * tick))))
        log_every = max(1, int(round(1.0 / (sc.logging.rate_hz * tick))))
        gyro_dt = sc.gyro.dt_s
        self._t_est = world.t  # the time the estimate refers to
        self._samples_t = np.zeros(0)  # gyro samples not yet consumed: times ...
        self._samples_w = np.zeros((0, 3))  # ... and measured body rates
        self._w_meas_b = np.zeros(3)
        # The gyro propagations since the oldest frame whose output is pending (for replay).
        self._replay: list = []
        next_sample_t = world.t + gyro_dt
        w_g_prev = self.R_bg.T @ world.w_b
        pending = []  # (t_available, output, filter snapshot at the frame)
        first_fix = None
        reasons: Counter = Counter()
        mode_seq = []
        errs = {"LIS": [], "TRACKING": [], "all": []}
        nees = []
        pointing = []
        tracking_frames = frames = 0
        peak = np.zeros(world.wheels.n)
        sat_count = ctrl_count = 0
        entry, started = None, False
        q_ref, w_ref, slew = None, np.zeros(3), None
        applied = np.zeros(world.wheels.n)
        wall0 = time.perf_counter()
        next_progress = 0.0
        for k in range(n_ticks):
            t = world.t
            # Faults.
            for f in sc.faults:
                if f.kind == "wheel_failure" and t - 1e-9 <= f.t_s < t + tick - 1e-9:
                    world.wheels.set_failure(f.wheel, WheelFailure(f.failure))
                    self.allocator.disable(f.wheel)  # FDIR: allocate over the healthy wheels
            # Outputs whose latency has passed: each is applied at its frame's time (the filter
            # goes back to its state then, updates, and replays the gyro samples since).
            while pending and pending[0][0] <= t + 1e-9:
                t_av, out, snap = pending.pop(0)
                self._estimate_to(t_av)
                if out.valid and first_fix is None:
                    first_fix = out.t + out.latency_s
                self._apply_delayed(out, snap, pending)
            self._estimate_to(t)
            w_meas_b = self._w_meas_b
            # Star tracker frame (mid-exposure now).
            if k % frame_every == 0:
                frames += 1
                out = self._frame(t, w_meas_b)
                if out.mode is Mode.TRACKING and out.valid:
                    tracking_frames += 1
                reasons[out.reason.value] += 1
                key = (self.tracker.mode.value, out.reason.value)
                if not mode_seq or mode_seq[-1][1:] != key:
                    mode_seq.append((round(t, 3), *key))
                pending.append((t + out.latency_s, out, self.mekf.snapshot()))
                self._replay.append(("frame",))
                if (
                    self.recorder
                    and self.images
                    and sc.logging.image_every
                    and (frames - 1) % sc.logging.image_every == 0
                ):
                    self.recorder.frame(
                        t,
                        self._last_image,
                        out.centroids_uv,
                        out.matched_uv,
                        out.matched_hip,
                        self.renderer.config.sensor.max_dn,
                    )
                if self.recorder:
                    self.recorder.tracker(t, self.tracker.mode.value, out.reason.value)
                # Knowledge error at the frame times, once the filter runs.
                if self.mekf.initialized:
                    e_b = attitude_error(world.q_ib, self.mekf.q_ib)
                    e_c = self.mount.R_bc.T @ e_b
                    arc = np.degrees(e_c) * 3600.0
                    row = (math.hypot(arc[0], arc[1]), abs(arc[2]), float(np.linalg.norm(arc)))
                    errs["all"].append(row)
                    errs["TRACKING" if self.tracker.mode is Mode.TRACKING else "LIS"].append(row)
                    P = self.mekf.P[:3, :3]
                    nees.append(float(e_b @ np.linalg.solve(P, e_b)))
            # Control.
            if k % ctrl_every == 0:
                e = self._timeline_at(t)
                # (Re)start a timeline entry when it changes, or when the first fix arrives.
                if e is not entry or (not started and self.mekf.initialized):
                    entry, started, slew, q_ref, w_ref = e, False, None, None, np.zeros(3)
                    if e is not None and e.mode in ("hold", "slew") and self.mekf.initialized:
                        target = (
                            _q_ib_for(e.target, self.mount) if e.target else self.mekf.q_ib.copy()
                        )
                        if e.mode == "slew":
                            slew = Slew(
                                self.mekf.q_ib.copy(),
                                target,
                                t,
                                math.radians(sc.controller.max_rate_deg_s),
                                math.radians(sc.controller.max_accel_deg_s2),
                            )
                        else:
                            q_ref = target
                    started = self.mekf.initialized
                w_est = self.mekf.rate_b(w_meas_b) if self.mekf.initialized else w_meas_b
                h_wheel = world.wheels.speeds_rad_s * world.config.spacecraft.wheel.inertia_kg_m2
                h_w = self.world.sc.wheel_axes_b @ h_wheel
                if slew is not None:
                    q_ref, w_ref = slew.reference(t)
                if q_ref is not None and self.mekf.initialized and entry.mode != "detumble":
                    tau = self.controller.hold(self.mekf.q_ib, w_est, q_ref, w_ref, h_w)
                    if entry is not None and entry.mode == "hold" and entry.target is not None:
                        pointing.append(
                            float(np.degrees(np.linalg.norm(attitude_error(q_ref, world.q_ib))))
                        )
                else:
                    tau = self.controller.detumble(w_meas_b)
                applied = world.wheels.command(
                    self.allocator.allocate(tau, h_wheel), compensate_friction=True
                )
                ctrl_count += 1
                sat_count += int(self.allocator.saturated)
            peak = np.maximum(peak, np.abs(world.wheels.speeds_rad_s))
            if self.recorder and k % log_every == 0:
                self._log(t, applied)
            # Physics over the tick, in two halves: the gyro's truth at t, t + T/2, t + T.
            world.step(sub // 2)
            w_g_mid = self.R_bg.T @ world.w_b
            world.step(sub - sub // 2)
            w_g_end = self.R_bg.T @ world.w_b
            # Gyro samples in (t, t + T]: each the average rate over its interval, taken as
            # the true rate at the interval's midpoint (quadratic through the three).
            n_s = int(math.floor((t + tick - next_sample_t) / gyro_dt + 1e-9)) + 1
            if n_s > 0:
                ts = next_sample_t + gyro_dt * np.arange(n_s)
                x = (ts - 0.5 * gyro_dt - t) / tick  # 0 .. 1 over the tick
                w_true = (
                    ((2 * x - 1) * (x - 1))[:, None] * w_g_prev
                    + (4 * x * (1 - x))[:, None] * w_g_mid
                    + (x * (2 * x - 1))[:, None] * w_g_end
                )
                y = self.gyro.measure_series(w_true)
                for f in sc.faults:
                    if f.kind == "gyro_spike":
                        on = (ts > f.t_s - 1e-9) & (ts < f.t_s + max(f.duration_s, gyro_dt))
                        y[on] += math.radians(f.magnitude_deg_s)
                self._samples_t = np.concatenate([self._samples_t, ts])
                self._samples_w = np.concatenate([self._samples_w, y @ self.R_bg.T])
                next_sample_t = ts[-1] + gyro_dt
            w_g_prev = w_g_end
            if self.progress and t >= next_progress:
                self._progress(t, wall0)
                next_progress += sc.duration_s / 50
        wall = time.perf_counter() - wall0
        if self.progress:
            self._progress(world.t, wall0)
            print(file=sys.stderr)
        if self.recorder:
            self.recorder.close()
        a = np.array(errs["all"]) if errs["all"] else None

        def rms(rows, i):
            return float(np.sqrt(np.mean(np.square(np.array(rows)[:, i])))) if rows else None

        by_mode = {
            m: {"rms_cross_arcsec": rms(v, 0), "rms_roll_arcsec": rms(v, 1), "n": len(v)}
            for m, v in errs.items()
            if m != "all"
        }
        return RunSummary(
            scenario=sc.name,
            seed=sc.seed,
            duration_s=world.t,
            images=self.images,
            time_to_first_fix_s=first_fix,
            handoffs_lis_to_tracking=self.tracker.handoffs_lis_to_tracking,
            handoffs_tracking_to_lis=self.tracker.handoffs_tracking_to_lis,
            tracking_fraction=tracking_frames / max(frames, 1),
            knowledge_rms_cross_arcsec=rms(errs["all"], 0),
            knowledge_rms_roll_arcsec=rms(errs["all"], 1),
            knowledge_max_arcsec=float(a[:, 2].max()) if a is not None else None,
            knowledge_by_mode=by_mode,
            pointing_rms_deg=float(np.sqrt(np.mean(np.square(pointing)))) if pointing else None,
            peak_wheel_speed_rpm=[float(x / RPM) for x in peak],
            wheel_saturation_fraction=sat_count / max(ctrl_count, 1),
            reasons=dict(reasons),
            mode_sequence=mode_seq,
            frames=frames,
            nees_mean=float(np.mean(nees)) if nees else None,
            real_time_factor=world.t / max(wall, 1e-9),
            wall_s=wall,
            recording=self.recording,
        )

    def _estimate_to(self, t: float) -> None:
        """Propagate the MEKF to ``t`` with the gyro samples up to ``t``: the first over what
        is left of its interval, the rest in one series, then the last rate held to ``t``."""
        ts, ws = self._samples_t, self._samples_w
        n = int(np.searchsorted(ts, t + 1e-9, side="right"))
        if n:
            self._propagate(ws[0:1], ts[0] - self._t_est)
            if n > 1:
                self._propagate(ws[1:n], self.sc.gyro.dt_s)
            self._t_est = float(ts[n - 1])
            self._w_meas_b = ws[n - 1]
            self._samples_t, self._samples_w = ts[n:], ws[n:]
        if t > self._t_est + 1e-12:
            # Hold the last rate to t; the next sample's interval is what remains after t.
            self._propagate(self._w_meas_b[None, :], t - self._t_est)
            self._t_est = t

    def _propagate(self, w_b: np.ndarray, dt: float) -> None:
        """MEKF propagation over samples ``(n, 3)`` of ``dt`` each, logged while an output is
        pending (its update will replay them)."""
        if len(w_b) == 1:
            self.mekf.propagate(w_b[0], dt)
        else:
            self.mekf.propagate_series(w_b, dt)
        if self._replay:
            self._replay.append(("gyro", w_b, dt))

    def _apply_delayed(self, out, snap: tuple, pending: list) -> None:
        """Apply the oldest pending output at its frame's time: back to the filter's state at
        the frame (``snap``), the update (or the initialization), then the logged gyro
        propagations since, refreshing on the way the snapshots of the frames still pending.
        The result is what a filter that had the measurement at the frame time would hold now
        (no lag, and no cross-correlation between then and now to approximate)."""
        f = self.mekf
        f.restore(snap)
        if out.valid:
            R_b = self.mount.cov_b(out.P_c)
            if f.initialized:
                f.update_attitude(out.q_ib, R_b)
            else:
                f.initialize(out.q_ib, R_b, f.t)
        events, self._replay = self._replay[1:], []  # [0] is this output's frame mark
        later = 0  # the next pending frame to meet in the log
        for e in events:
            if e[0] == "frame":
                t_av, o, _ = pending[later]
                pending[later] = (t_av, o, f.snapshot())
                self._replay.append(("frame",))
                later += 1
            else:
                self._propagate(e[1], e[2])

    # ------------------------------------------------------------------------------------
    def _frame(self, t: float, w_meas_b: np.ndarray):
        sc, world = self.sc, self.world
        r_i = world.env.r_i
        sun = world.env.sun_i
        moon = world.moon_i - r_i
        blinded = any(
            f.kind == "tracker_blinded" and f.t_s <= t < f.t_s + f.duration_s for f in sc.faults
        )
        prior = self.mekf.q_ib if self.mekf.initialized else None
        prior_P = self.mekf.P[:3, :3] if self.mekf.initialized else None
        if self.images:
            if blinded:
                img = np.full(
                    (self.renderer.geometry.height, self.renderer.geometry.width),
                    self.renderer.config.sensor.max_dn,
                    np.uint16,
                )
            else:
                img = self.renderer.render_body(
                    world.q_ib, world.w_b, t=t, sun_i=sun, moon_i=moon, r_i=r_i
                ).image
            self._last_image = img
            return self.tracker.process(
                img,
                t,
                w_b=w_meas_b,
                prior_q_ib=prior,
                prior_P_b=prior_P,
                sun_i=sun,
                moon_i=moon,
                r_i=r_i,
                exposure_s=self.renderer.config.optics.exposure_s,
            )
        if blinded:
            from citlalli.startracker.tracker import TrackerOutput

            self.tracker._miss()
            return TrackerOutput(
                t, self.tracker.mode, Reason.SATURATED, latency_s=sc.star_tracker.latency_s
            )
        return self.tracker.process_truth(world.q_ib, world.w_b, t, sun_i=sun, moon_i=moon, r_i=r_i)

    def _log(self, t: float, applied: np.ndarray) -> None:
        world, f = self.world, self.mekf
        R_bi = quat_to_matrix(world.q_ib).T
        sun_b = R_bi @ (world.env.sun_i / np.linalg.norm(world.env.sun_i))
        earth_b = R_bi @ (-world.env.r_i / np.linalg.norm(world.env.r_i))
        if f.initialized:
            e_c = self.mount.R_bc.T @ attitude_error(world.q_ib, f.q_ib)
            arc = np.degrees(e_c) * 3600
            P_c = self.mount.R_bc.T @ f.P[:3, :3] @ self.mount.R_bc
            s = np.degrees(np.sqrt(np.diag(P_c))) * 3600
            args = (
                math.hypot(arc[0], arc[1]),
                arc[2],
                3 * math.hypot(s[0], s[1]),
                3 * s[2],
                np.degrees(f.bias_b) * 3600,
                np.degrees(self.R_bg @ self.gyro.bias_rad_s) * 3600,
            )
        else:
            args = (None, None, None, None, None, None)
        self.recorder.state(
            t,
            world.q_ib,
            f.q_ib if f.initialized else None,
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
