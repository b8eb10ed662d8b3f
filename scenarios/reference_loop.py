"""The closed loop in plain Python: the same ticks as the compiled loop, through the
components' public methods, for any estimator, controller or tracker.

One tick (period ``T``) is what :mod:`citlalli.scenarios.loop`'s docstring says, in the same
order, written once more as readable Python:

A. the environment every ``environment_dt_s`` (:meth:`World.refresh_environment`); tracker
   outputs whose latency has passed applied at their frame's time (the estimator's snapshot
   taken at the frame is restored, the update applied, the propagations since replayed, and the
   snapshots of the frames still pending refreshed on the way); the estimate propagated to the
   tick with the gyro samples up to it, then the last rate held to the tick;
B. on a frame tick: the image pipeline (any :class:`StarTrackerPlugin`) or the vector model;
   the output queued with the estimator's snapshot, the frame recorded;
C. on a controller tick: the controller's command from the estimate, the latest gyro sample and
   the rotor momenta; the torque allocated to the wheels, the drives' limits applied;
D. the physics steps (:meth:`World.physics_step`), each followed by the gyro samples whose
   interval midpoint it passed (the average rate over the interval, interpolated linearly in the
   step), queued with their time stamps.

It is the specification the compiled loop is tested against
(``tests/test_reference_loop.py``: every built-in scenario gives the same numbers through
both), and the loop that flies plugin estimators and controllers, at Python speed.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from citlalli.messages import GyroSample, TorqueCommand, TruthState, WheelCommand
from citlalli.qkernels import mm, mmt, mtv, mv
from citlalli.scenarios import loop as L
from citlalli.startracker.modes import MODES, Mode
from citlalli.startracker.vector_model import REASON_CODE


class _Pending:
    """A queued tracker output with the estimator's snapshot at its frame."""

    __slots__ = ("t_avail", "valid", "q_ib", "R_b", "snapshot")

    def __init__(self, t_avail, valid, q_ib, R_b, snapshot):
        self.t_avail, self.valid, self.q_ib, self.R_b = t_avail, valid, q_ib, R_b
        self.snapshot = snapshot


class ReferenceLoop:
    """The ticks of a :class:`~citlalli.scenarios.runner.Runner`, in Python (module
    docstring). It fills the runner's records (frames, pointing, counters) as the compiled loop
    does, so the summary is made the same way."""

    def __init__(self, runner):
        self.r = runner
        self.gyro_queue: deque[GyroSample] = deque()
        self.pending: deque[_Pending] = deque()
        #: The replay log while outputs are pending: ``None`` marks a frame, ``(w, dt)`` a
        #: propagation.
        self.log: list = []
        self.t_est = runner.world.t
        #: The latest gyro sample (rad/s, body axes).
        self.w_meas = np.zeros(3)
        self.gyro_j = 0  # samples generated
        self.noise_j = 0  # vector-tracker frames drawn
        #: Ticks between each extra sensor's measurements.
        self.sensor_every = [
            max(1, int(round(1.0 / (c.rate_hz * runner.tick)))) for c in runner.sc.sensors
        ]
        #: {sensor: {"accepted": n, "rejected": n}}.
        self.sensor_updates: dict[str, dict[str, int]] = {}

    # A --------------------------------------------------------------------------------------
    def _propagate(self, w: np.ndarray, dt: float) -> None:
        self.r.estimator.propagate(w, dt)
        if self.log:
            self.log.append((w, dt))

    def _vector_update(self, m) -> bool:
        """A sensor's direction measurement, valid now (logged for replays while tracker
        outputs are pending)."""
        res = self.r.estimator.update_vectors(m.b_b[None, :], m.r_i[None, :], m.sigma_rad)
        if self.log:
            self.log.append(m)
        return bool(getattr(res, "accepted", res))

    def estimate_to(self, t: float) -> None:
        """Propagate the estimator to ``t`` with the queued gyro samples up to ``t``."""
        q = self.gyro_queue
        while q and q[0].t <= t + 1e-9:
            g = q.popleft()
            self._propagate(g.w_b, g.t - self.t_est)
            self.t_est = g.t
            self.w_meas = g.w_b
        if t > self.t_est + 1e-12:
            self._propagate(self.w_meas.copy(), t - self.t_est)
            self.t_est = t

    def push_output(self, t_avail: float, valid: bool, q_ib: np.ndarray, R_b: np.ndarray):
        """Queue a tracker output with the estimator's state at its frame (now)."""
        self.pending.append(
            _Pending(t_avail, valid, q_ib.copy(), R_b.copy(), self.r.estimator.snapshot())
        )
        self.log.append(None)

    def _apply_oldest(self) -> None:
        est = self.r.estimator
        p = self.pending.popleft()
        est.restore(p.snapshot)
        if p.valid:
            est.update_attitude(p.q_ib, p.R_b)
        events, self.log = self.log[1:], []  # [0] is this output's frame mark
        later = iter(self.pending)
        for e in events:
            if e is None:
                next(later).snapshot = est.snapshot()
                self.log.append(None)
            elif isinstance(e, tuple):
                self._propagate(*e)
            else:
                self._vector_update(e)

    # the ticks ------------------------------------------------------------------------------
    def run_ticks(self, k0: int, k_end: int, log_every: int) -> None:
        """Ticks ``k0`` to ``k_end - 1`` (``log_every``: record every so many; 0: never)."""
        r = self.r
        for k in range(k0, k_end):
            t = k * r.tick
            if k % r.env_every == 0:
                r._refresh(k)
            # A.
            while self.pending and self.pending[0].t_avail <= t + 1e-9:
                t_av = self.pending[0].t_avail
                self.estimate_to(t_av)
                if self.pending[0].valid and r.ls[L.LS_FIRST_FIX] < 0.0:
                    r.ls[L.LS_FIRST_FIX] = t_av
                self._apply_oldest()
            self.estimate_to(t)
            for sensor, every in zip(r.sensors, self.sensor_every, strict=True):
                if k % every == 0:
                    self._sense(sensor, t)
            # B.
            if k % r.frame_every == 0:
                if r.images:
                    r._image_frame(k)
                else:
                    self._vector_frame(t)
            # C.
            if k % r.ctrl_every == 0:
                self._control(t)
            speeds = r.world.wheels.speeds_rad_s
            np.maximum(r.peak, np.abs(speeds), out=r.peak)
            if log_every > 0 and k % log_every == 0:
                r._log(t, r.world.wheels.applied_n_m)
            # D.
            self._physics(k)

    def _sense(self, sensor, t: float) -> None:
        world = self.r.world
        e = world.env
        truth = TruthState(t, world.q_ib, world.w_b, e.r_i, world.v_i, e.sun_i, e.b_i)
        m = sensor.measure(truth)
        if m is None:
            return
        ok = self._vector_update(m)
        n = self.sensor_updates.setdefault(m.sensor, {"accepted": 0, "rejected": 0})
        n["accepted" if ok else "rejected"] += 1

    def _vector_frame(self, t: float) -> None:
        r = self.r
        tracker, world = r.tracker, r.world
        q_true, w_true = world.q_ib, world.w_b
        mode_before = tracker.mode
        j = self.noise_j
        self.noise_j += 1
        blinded = any(b0 <= t < b0 + b1 for b0, b1 in r.blinded)
        if blinded:
            tracker.modes.miss()
            code = L.BLINDED_CODE
            valid, q, R_b = False, np.zeros(4), np.zeros((3, 3))
        else:
            out = tracker.process_truth(
                q_true, w_true, t, r.env[0], r.env[1], r.env[2], noise3=r.tracker_noise[j]
            )
            code = REASON_CODE[out.reason]
            valid = out.valid
            q = out.q_ib if valid else np.zeros(4)
            P_c = out.P_c if valid else np.zeros((3, 3))
            R_bc = r.mats[1]
            R_b = mmt(mm(R_bc, P_c), R_bc)
        self.push_output(t + r.sc.star_tracker.latency_s, valid, q, R_b)
        tracking = valid and mode_before is Mode.TRACKING
        mode_after = MODES.index(tracker.mode)
        r.record_frame(t, mode_after, code, valid, tracking, q_true)

    def _control(self, t: float) -> None:
        r = self.r
        world = r.world
        wheels = world.wheels
        h = wheels.speeds_rad_s * r.sc.spacecraft.wheel.inertia_kg_m2
        cmd = r.controller.command(t, r.estimator.estimate(), self.w_meas.copy(), h)
        if isinstance(cmd, WheelCommand):
            u, saturated = np.asarray(cmd.torque_n_m, float), False
        elif isinstance(cmd, TorqueCommand):
            if cmd.q_ref_ib is not None:
                q_ref = np.asarray(cmd.q_ref_ib, float)
                r.pointing[r.pointing_n[0]] = L.pointing_error_deg(world.q_ib, q_ref)
                r.pointing_n[0] += 1
            u = r.allocator.allocate(np.asarray(cmd.tau_b, float), h)
            saturated = r.allocator.saturated
        else:
            from citlalli.errors import PluginError

            raise PluginError(
                f"controller.plugin = {r.sc.controller_plugin.plugin!r}: command returned "
                f"{type(cmd).__name__}, not a TorqueCommand or WheelCommand (t = {t:.3f} s)"
            )
        wheels.command(u, compensate_friction=True)
        r.ls[L.LS_CTRL] += 1.0
        if saturated:
            r.ls[L.LS_SAT] += 1.0

    def _physics(self, k: int) -> None:
        r = self.r
        world, gyro = r.world, r.gyro
        dt, steps, gdt = world.dt, r.steps, r.sc.gyro.dt_s
        R_bg = r.mats[0]
        w_prev = mtv(R_bg, world.w_b)
        for s in range(steps):
            world.physics_step()
            t0 = (k * steps + s) * dt
            t1 = (k * steps + s + 1) * dt
            w_now = mtv(R_bg, world.w_b)
            j_end = L.gyro_samples_until(t1, gdt)  # samples whose midpoint is passed
            for jj in range(self.gyro_j, j_end):
                x = ((jj + 0.5) * gdt - t0) / dt  # the midpoint's place in the step
                w_g = np.array([(1.0 - x) * w_prev[i] + x * w_now[i] for i in range(3)])
                y = gyro.measure(w_g)
                ts = (jj + 1) * gdt
                y = y + L.spike_at(ts, gdt, r.spikes)
                self.gyro_queue.append(GyroSample(ts, gdt, mv(R_bg, y)))  # to body axes
            self.gyro_j = max(self.gyro_j, j_end)
            w_prev = w_now
