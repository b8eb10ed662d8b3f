"""A dynamics demo: the CubeSat tumbling in orbit with every disturbance on and a MEMS gyro.

Until the closed-loop scenarios run, this is what ``citlalli demo`` shows: the physics works
(angular momentum bookkeeping, disturbance torques, eclipse, gyro errors) and how fast.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from citlalli.errors import ConfigError, check_range
from citlalli.random import stream
from citlalli.sim.imu import Gyro, gyro_preset
from citlalli.sim.world import World, WorldConfig


@dataclass(frozen=True)
class DemoSummary:
    """What the demo measured (SI unless the name says otherwise)."""

    duration_s: float
    seed: int
    initial_rate_deg_s: float
    final_rate_deg_s: float
    momentum_change_n_m_s: float
    disturbance_impulse_n_m_s: float
    momentum_bookkeeping_error_rel: float
    max_disturbance_torque_n_m: dict
    eclipse_fraction: float
    gyro_rms_error_deg_per_h: float
    gyro_bias_deg_per_h: float
    real_time_factor: float

    def to_dict(self) -> dict:
        return asdict(self)


def run_dynamics_demo(duration_s: float = 600.0, seed: int = 1) -> DemoSummary:
    """Tumble for ``duration_s`` (s), logging the momentum budget and the gyro's errors."""
    check_range("--duration-s", duration_s, 0.0, 30 * 86400.0, lo_open=True)
    world = World(
        WorldConfig(),
        q_ib=(0.8, 0.2, -0.4, 0.4),
        w_b=np.radians([1.0, -0.5, 0.7]),
        wheel_speeds_rad_s=[0.0, 0.0, 0.0, 0.0],
    )
    gyro = Gyro(gyro_preset("stim210"), stream(seed, "gyro"))
    per_sample = max(1, int(round(gyro.config.dt_s / world.dt)))
    h0 = world.angular_momentum_i()
    w0 = np.degrees(np.linalg.norm(world.w_b))
    impulse = np.zeros(3)
    peaks: dict[str, float] = {}
    errors = []
    shadow = []
    t0 = time.perf_counter()
    n = int(round(duration_s / (world.dt * per_sample)))
    if n < 1:
        sample = world.dt * per_sample
        raise ConfigError("--duration-s", duration_s, f">= one gyro sample ({sample:g} s)")
    for _ in range(n):
        for _ in range(per_sample):
            world.step(1)
            impulse += world.data.xfrc_applied[world.sc.bus_id, 3:] * world.dt  # as applied
            for k, v in world.disturbances.last.items():
                peaks[k] = max(peaks.get(k, 0.0), float(np.linalg.norm(v)))
        errors.append(gyro.measure(world.gyro_truth_g()) - world.gyro_truth_g())
        shadow.append(world.env.illumination < 1.0)
    wall = time.perf_counter() - t0
    dh = world.angular_momentum_i() - h0
    return DemoSummary(
        duration_s=world.t,
        seed=seed,
        initial_rate_deg_s=float(w0),
        final_rate_deg_s=float(np.degrees(np.linalg.norm(world.w_b))),
        momentum_change_n_m_s=float(np.linalg.norm(dh)),
        disturbance_impulse_n_m_s=float(np.linalg.norm(impulse)),
        momentum_bookkeeping_error_rel=float(
            np.linalg.norm(dh - impulse) / max(np.linalg.norm(impulse), 1e-30)
        ),
        max_disturbance_torque_n_m=peaks,
        eclipse_fraction=float(np.mean(shadow)),
        gyro_rms_error_deg_per_h=float(np.degrees(np.sqrt(np.mean(np.square(errors)))) * 3600.0),
        gyro_bias_deg_per_h=float(np.degrees(np.linalg.norm(gyro.bias_rad_s)) * 3600.0),
        real_time_factor=world.t / wall,
    )
