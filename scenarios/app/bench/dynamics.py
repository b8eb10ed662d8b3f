"""``citlalli bench dynamics``: the bare dynamics' speed (MuJoCo RK4, every disturbance)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass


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
