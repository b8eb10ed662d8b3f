"""Where a simulated second goes in ``citlalli bench run``: the profile of one closed-loop run.

Two measurements, both printed with what they measure:

* **As the run flies** (:func:`profile_run`): the Python-side parts of the loop are timed on the
  wall clock as they are called, by wrapping the run's own bound methods on its instances (the
  numbers of the run are untouched: the wrappers only read the clock): the frames with images
  (:meth:`ImageFrames.frame`), inside them the render (``renderer.render_body``) and the tracker
  (``tracker.process_frame``), the environment refreshed by Python
  (``Parts.refresh_environment``), the gyro's random draws (``Gyro.draws``) and the recording
  (``hook.state``, when there is one). What is left of the loop's wall time is the compiled
  ticks (:func:`~citlalli.scenarios.engine.ticks.run_ticks`), which no Python clock can enter.
* **Per kernel in a compiled loop** (:func:`kernel_costs`): the compiled ticks are split by
  timing each of their kernels alone, ``n`` calls in one compiled loop on a throwaway run's own
  state (MuJoCo's RK4 step with the wheels, :func:`~citlalli.sim.world.physics_step`; one gyro
  sample, :func:`~citlalli.sim.imu.gyro_sample`; one MEKF rate propagation,
  :func:`~citlalli.estimators.mekf_kernels.propagate_rate`; one control tick,
  :func:`~citlalli.scenarios.control.controller.timeline_control` +
  :func:`~citlalli.scenarios.control.controller.allocate`), times the calls a simulated second makes
  (steps ``1/dt``, samples ``1/dt_gyro``, propagations one a sample plus one a tick, control
  ticks ``1/dt_ctrl``). The rest of the ticks (filter updates and their replays, the queues,
  the records) is the difference.

The timing loops' plain references are ``n`` calls of the same kernels from Python
(``tests/test_bench.py`` requires both to leave the same state).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from citlalli.estimators.mekf_kernels import propagate_rate
from citlalli.jit import njit
from citlalli.scenarios.control.controller import allocate, timeline_control
from citlalli.scenarios.engine.summary import RunSummary
from citlalli.sim.imu import gyro_sample
from citlalli.sim.world import physics_step


@dataclass
class PartClock:
    """Wall time (s) and calls of one timed part."""

    seconds: float = 0.0
    calls: int = 0


@dataclass
class RunProfile:
    """One run's wall time split by part (:func:`profile_run`).

    ``parts`` maps each part's name to its wall time (s) in the run; ``sim_s`` is the simulated
    time flown and ``wall_s`` the loop's wall time (the run summary's)."""

    sim_s: float
    wall_s: float
    parts: dict[str, float] = field(default_factory=dict)
    calls: dict[str, int] = field(default_factory=dict)

    def per_sim_second_ms(self) -> dict[str, float]:
        """Each part's wall time per simulated second (ms)."""
        return {k: 1e3 * v / self.sim_s for k, v in self.parts.items()}

    def fractions(self) -> dict[str, float]:
        """Each part's share of the loop's wall time."""
        return {k: v / self.wall_s for k, v in self.parts.items()}


def _timed(fn, clock: PartClock):
    def timed(*args, **kw):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kw)
        finally:
            clock.seconds += time.perf_counter() - t0
            clock.calls += 1

    return timed


def time_method(obj, name: str, clocks: dict[str, PartClock], label: str) -> None:
    """Replace ``obj.name`` (a bound method) on this instance by a wrapper that adds its wall
    time to ``clocks[label]``."""
    clock = clocks.setdefault(label, PartClock())
    object.__setattr__(obj, name, _timed(getattr(obj, name), clock))


def profile_run(scenario, solver=None) -> tuple[RunSummary, RunProfile]:
    """Fly ``scenario`` once with its Python-side parts timed as they run (module docstring).

    The parts: ``frames`` (with images: the whole frame, of which ``render`` and ``tracker``),
    ``environment``, ``gyro draws``, ``recording``; ``compiled ticks`` is the loop's wall time
    less all of them. ``solver``: as :class:`~citlalli.scenarios.engine.runner.Runner`'s.
    Returns the run's summary and its profile."""
    from citlalli.scenarios.engine.runner import Runner

    r = Runner(scenario, solver=solver)
    parts, clocks = r.parts, {}
    if r.image_frames is not None:
        time_method(r.image_frames, "frame", clocks, "frames")
        time_method(parts.renderer, "render_body", clocks, "render")
        time_method(parts.tracker, "process_frame", clocks, "tracker")
        time_method(r.image_frames, "readout_request", clocks, "window request")
    time_method(parts, "refresh_environment", clocks, "environment")
    time_method(parts.truth.gyro, "draws", clocks, "gyro draws")
    if r.hook is not None:
        time_method(r.hook, "state", clocks, "recording")
    s = r.run()
    seconds = {k: c.seconds for k, c in clocks.items()}
    inner = ("render", "tracker", "window request")
    outer = sum(v for k, v in seconds.items() if k not in inner)
    prof = RunProfile(sim_s=scenario.duration_s, wall_s=s.wall_s)
    prof.parts = {"compiled ticks": s.wall_s - outer, **seconds}
    if "frames" in seconds:
        prof.parts["frames: rest"] = seconds["frames"] - sum(seconds[k] for k in inner)
    prof.calls = {k: c.calls for k, c in clocks.items()}
    return s, prof


# The timing loops -----------------------------------------------------------------------
@njit(cache=True)
def physics_loop(
    n, mj, ix, wdof, wact, wheel, wheel_params, dist_b, extra_i, dipole_b, env_row
) -> None:  # fmt: skip
    """``n`` :func:`~citlalli.sim.world.physics_step` calls."""
    for _ in range(n):
        physics_step(mj, ix, wdof, wact, wheel, wheel_params, dist_b, extra_i, dipole_b, env_row)


@njit(cache=True)
def gyro_loop(n, w, z, M, b0, b_gm, b_rrw, gpar, out) -> None:
    """``n`` :func:`~citlalli.sim.imu.gyro_sample` calls at the rate ``w`` (rad/s), draws
    ``z[i % len(z)]``."""
    for i in range(n):
        gyro_sample(w[0], w[1], w[2], z, i % z.shape[0], M, b0, b_gm, b_rrw, gpar[0], gpar[1],
                    gpar[2], gpar[3], gpar[4], gpar[5], out)  # fmt: skip


@njit(cache=True)
def propagate_loop(n, s, c, w, dt) -> None:
    """``n`` :func:`~citlalli.estimators.mekf_kernels.propagate_rate` calls."""
    for _ in range(n):
        propagate_rate(s, c, w[0], w[1], w[2], dt)


@njit(cache=True)
def control_loop(n, t0, dt, q, bias, ctl, w_meas, h, A_pinv, null, null_gain, max_torque):
    """``n`` control ticks (:func:`~citlalli.scenarios.control.controller.timeline_control` and
    :func:`~citlalli.scenarios.control.controller.allocate`) from ``t0`` every ``dt`` s; returns the
    last motor torques."""
    u = np.zeros(A_pinv.shape[0])
    for i in range(n):
        tau, _ = timeline_control(t0 + i * dt, True, q, bias, *ctl, w_meas, h)
        u, _ = allocate(tau, h, A_pinv, null, null_gain, max_torque)
    return u


def _best_per_call(fn, n: int, repeats: int = 5) -> float:
    """The fastest of ``repeats`` timings of ``fn(n)``, per call (s)."""
    fn(1)  # compiled (or loaded) before the clock
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, time.perf_counter() - t0)
    return best / n


def kernel_args(scenario) -> dict:
    """The timing loops' arguments from a throwaway run of ``scenario`` (built, not flown):
    its world, gyro, filter (initialized at the true attitude) and controller. ``"runner"``
    holds the run, whose MuJoCo model and data the physics arguments point into: keep it while
    they are used, then close it."""
    from citlalli.scenarios.engine.runner import Runner

    r = Runner(scenario)
    try:
        p, sc = r.parts, r.parts.scenario
        M, b0, b_gm, b_rrw, *scal = p.truth.gyro.kernel_args()
        est = p.estimator
        est.initialize(p.world.q_ib, np.eye(3) * 1e-8, t=0.0)
        w = np.full(3, 0.01)
        return {
            "runner": r,
            "physics": p.world.physics_args(),
            "gyro": (
                w,
                p.truth.gyro.draws(256),
                M,
                b0,
                b_gm,
                b_rrw,
                np.array(scal, float),
                np.zeros(3),
            ),  # fmt: skip
            "mekf": (est.state.copy(), est.cvec.copy(), w, sc.gyro.dt_s),
            "control": (
                np.asarray(p.world.q_ib, float),
                np.zeros(3),
                p.controller.kernel_args(),
                np.zeros(3),
                np.zeros(p.world.wheels.n),
                np.ascontiguousarray(p.allocator.A_pinv),
                np.ascontiguousarray(p.allocator.null),
                float(sc.controller.null_space_gain),
                float(sc.spacecraft.wheel.max_torque_n_m),
            ),
            "control_dt": r.schedule.tick * r.schedule.ctrl_every,
            "rates_hz": {
                "physics": 1.0 / r.schedule.dt,
                "gyro": 1.0 / sc.gyro.dt_s,
                "mekf": 1.0 / sc.gyro.dt_s + 1.0 / r.schedule.tick,
                "control": 1.0 / (r.schedule.tick * r.schedule.ctrl_every),
            },
        }
    except BaseException:
        r.close()
        raise


def kernel_costs(scenario, n: int = 20000) -> dict[str, tuple[float, float]]:
    """Each kernel's cost per call (s, the best of 5 timings of ``n`` calls in a compiled loop)
    and its calls per simulated second, from :func:`kernel_args`: ``{part: (s_call, hz)}``."""
    a = kernel_args(scenario)
    (q, bias, ctl, w_meas, h, A_pinv, null, k, tmax), tick = a["control"], a["control_dt"]
    loops = {
        "physics": lambda m: physics_loop(m, *a["physics"]),
        "gyro": lambda m: gyro_loop(m, *a["gyro"]),
        "mekf": lambda m: propagate_loop(m, *a["mekf"]),
        "control": lambda m: control_loop(
            m, 0.0, tick, q, bias, ctl, w_meas, h, A_pinv, null, k, tmax
        ),  # fmt: skip
    }
    try:
        return {name: (_best_per_call(fn, n), a["rates_hz"][name]) for name, fn in loops.items()}
    finally:
        a["runner"].close()


#: The printed names of the parts.
LABELS = {
    "physics": "physics steps (MuJoCo RK4 + wheels)",
    "gyro": "gyro samples",
    "mekf": "MEKF propagations",
    "control": "controller + allocation",
}


def profile_table(prof: RunProfile, kernels: dict[str, tuple[float, float]]) -> list[tuple]:
    """Rows ``(part, ms per simulated second, fraction of the wall time, how measured)``: the
    parts timed as they ran, with the compiled ticks split by the kernel costs."""
    sim_ms = 1e3 / prof.sim_s
    rows = []
    ticks_s = prof.parts["compiled ticks"]
    inside = 0.0
    for name, (s_call, hz) in kernels.items():
        ms = 1e3 * s_call * hz
        inside += ms
        rows.append((f"  {LABELS[name]}", ms, ms * 1e-3 * prof.sim_s / prof.wall_s, "kernel"))
    rest_ms = ticks_s * sim_ms - inside
    rows.append(("  rest (updates, replays, vector frames, queues, calls)", rest_ms,
                 rest_ms * 1e-3 * prof.sim_s / prof.wall_s, "difference"))  # fmt: skip
    head = [("compiled ticks", ticks_s * sim_ms, ticks_s / prof.wall_s, "run - Python parts")]
    for name in ("frames", "render", "window request", "tracker", "frames: rest", "environment",
                 "gyro draws", "recording"):  # fmt: skip
        if name in prof.parts:
            label = (
                name
                if name in ("frames", "environment", "gyro draws", "recording")
                else ("  " + name)
            )
            v = prof.parts[name]
            rows.append((label, v * sim_ms, v / prof.wall_s, "as run"))
    return head + rows


def print_profile(title: str, prof: RunProfile, kernels: dict[str, tuple[float, float]]):
    """Print :func:`profile_table`."""
    print(f"  profile, {title}: {prof.wall_s / prof.sim_s * 1e3:.2f} ms of wall time per "
          f"simulated second ({prof.sim_s:.0f} s flown)")  # fmt: skip
    for label, ms, frac, how in profile_table(prof, kernels):
        print(f"    {label:<58} {ms:8.3f} ms  {100 * frac:5.1f} %  ({how})")
