"""Benchmarks: print figures, never assert them (``citlalli bench``, ``benchmarks/``).

Each benchmark returns a small dataclass and has a ``print_*`` companion, so the figures in the
docs come from the same code a user runs.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DynamicsBench:
    """Speed of the bare dynamics: MuJoCo RK4 plus all disturbance torques, no sensors."""

    timestep_s: float
    sim_duration_s: float
    wall_s: float
    steps_per_s: float
    real_time_factor: float
    us_per_step: float
    mj_step_only_us: float


def bench_dynamics(sim_duration_s: float = 600.0) -> DynamicsBench:
    """Time ``sim_duration_s`` of the default world with every disturbance on."""
    import mujoco

    from citlalli.sim.world import World, WorldConfig

    world = World(
        WorldConfig(),
        q_ib=(0.9, 0.1, -0.3, 0.3),
        w_b=(0.01, 0.02, -0.01),
        wheel_speeds_rad_s=[100.0, -100.0, 50.0, 0.0],
    )
    n = int(round(sim_duration_s / world.dt))
    world.step(100)  # warm up
    t0 = time.perf_counter()
    world.step(n)
    wall = time.perf_counter() - t0
    t1 = time.perf_counter()
    for _ in range(n // 10):
        mujoco.mj_step(world.model, world.data)
    mj_us = (time.perf_counter() - t1) / max(1, n // 10) * 1e6
    return DynamicsBench(
        timestep_s=world.dt,
        sim_duration_s=n * world.dt,
        wall_s=wall,
        steps_per_s=n / wall,
        real_time_factor=n * world.dt / wall,
        us_per_step=wall / n * 1e6,
        mj_step_only_us=mj_us,
    )


def print_dynamics(b: DynamicsBench) -> None:
    threads = os.environ.get("OPENBLAS_NUM_THREADS", "unset")
    print("bare dynamics (MuJoCo RK4 + gravity gradient, drag, SRP, magnetic), one process")
    print(f"  step                 {b.timestep_s * 1e3:.1f} ms  (OPENBLAS_NUM_THREADS={threads})")
    print(f"  simulated            {b.sim_duration_s:.0f} s in {b.wall_s:.2f} s")
    print(f"  steps per second     {b.steps_per_s:,.0f}")
    print(
        f"  time per step        {b.us_per_step:.1f} us  (mj_step alone {b.mj_step_only_us:.1f} us)"
    )
    print(f"  real-time factor     {b.real_time_factor:,.0f}x")


def median_p95_ms(samples_s: list[float]) -> tuple[float, float]:
    a = np.asarray(samples_s) * 1e3
    return float(np.median(a)), float(np.percentile(a, 95))


@dataclass(frozen=True)
class RenderBench:
    """Time to render one full star-camera frame with noise (one core)."""

    camera: str
    width: int
    height: int
    frames: int
    stars_per_frame: float
    median_ms: float
    p95_ms: float
    median_smeared_ms: float


def bench_render(preset: str = "narrow-10deg", frames: int = 100, seed: int = 0) -> RenderBench:
    """Render ``frames`` frames at random attitudes (still, then at 0.5 deg/s)."""
    from citlalli.random import stream
    from citlalli.rotations import quat_normalize
    from citlalli.startracker.catalog import CatalogConfig, build_catalog
    from citlalli.startracker.render import StarRenderer
    from citlalli.startracker.sensor import star_camera_preset

    cfg = star_camera_preset(preset)
    cat = build_catalog(CatalogConfig(mag_limit=cfg.render_mag_limit))
    renderer = StarRenderer(cfg, cat, stream(seed, "camera_noise"))
    rng = np.random.default_rng(seed)
    qs = quat_normalize(rng.standard_normal((frames, 4)))
    renderer.render(qs[0])  # warm up
    still, smeared, stars = [], [], []
    w = np.radians([0.3, 0.4, 0.0])
    for q in qs:
        t0 = time.perf_counter()
        f = renderer.render(q)
        still.append(time.perf_counter() - t0)
        stars.append(int(f.truth.visible().sum()))
        t0 = time.perf_counter()
        renderer.render(q, w_c=w)
        smeared.append(time.perf_counter() - t0)
    med, p95 = median_p95_ms(still)
    return RenderBench(
        preset,
        cfg.width,
        cfg.height,
        frames,
        float(np.mean(stars)),
        med,
        p95,
        median_p95_ms(smeared)[0],
    )


def print_render(b: RenderBench) -> None:
    print(f"star-camera frame with noise: {b.camera}, {b.width}x{b.height}, {b.frames} attitudes")
    print(f"  stars in view (mean)      {b.stars_per_frame:.0f}")
    print(f"  median / p95              {b.median_ms:.2f} / {b.p95_ms:.2f} ms  (target <= 10 ms)")
    print(f"  median at 0.5 deg/s smear {b.median_smeared_ms:.2f} ms")
