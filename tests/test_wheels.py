"""Reaction-wheel drive: limits, friction spin-down against its ODE, tachometer, failures."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from citlalli.errors import ConfigError
from citlalli.sim.disturbances import DisturbanceConfig
from citlalli.sim.model import CubeSatConfig
from citlalli.sim.wheels import RPM, WheelConfig, WheelFailure, wheel_preset
from citlalli.sim.world import World, WorldConfig

QUIET = DisturbanceConfig(
    gravity_gradient=False, aerodynamic=False, solar_pressure=False, magnetic=False
)


def make_world(wheel=None, layout="pyramid4", **kw):
    sc = CubeSatConfig(wheel=wheel or WheelConfig(), wheel_layout=layout)
    return World(WorldConfig(spacecraft=sc, disturbances=QUIET), **kw)


def test_torque_limit_clips_command():
    world = make_world()
    out = world.wheels.command(np.array([5e-3, -5e-3, 2e-4, 0.0]))
    np.testing.assert_allclose(out, [1e-3, -1e-3, 2e-4, 0.0])


def test_speed_saturation_no_torque_past_max_speed():
    wheel = WheelConfig(coulomb_n_m=0.0, viscous_n_m_s_per_rad=0.0)
    world = make_world(wheel)
    world.wheels.command(np.array([1e-3, -1e-3, 0, 0]))
    world.run_for(15.0)  # 1 mN m on 1.6e-5 kg m^2: 6000 rpm in ~10 s
    speeds = world.wheels.speeds_rad_s
    limit = wheel.max_speed_rad_s
    assert abs(speeds[0]) <= limit * 1.002 and abs(speeds[1]) <= limit * 1.002
    assert abs(speeds[0]) >= limit * 0.99
    assert world.wheels.applied_n_m[0] == 0.0
    # A command that slows the wheel is still applied.
    out = world.wheels.command(np.array([-1e-3, 1e-3, 0, 0]))
    np.testing.assert_allclose(out[:2], [-1e-3, 1e-3])


def test_spin_down_follows_viscous_plus_coulomb_ode():
    wheel = WheelConfig(coulomb_n_m=2e-5, viscous_n_m_s_per_rad=5e-8)
    world = make_world(wheel, layout="orthogonal3", wheel_speeds_rad_s=[500.0, 0.0, 0.0])
    # Hold the bus (a large bus makes the reaction negligible): compare against the rotor ODE
    # J dW/dt = -c W - f sign(W) in the bus frame (bus rate stays ~1e-4 of the wheel rate).
    ts = np.arange(1, 41) * 5.0
    measured = []
    for _ in ts:
        world.run_for(5.0)
        measured.append(world.wheels.speeds_rad_s[0] + world.w_b @ world.sc.wheel_axes_b[:, 0])
    j = wheel.inertia_kg_m2

    def rhs(_, y):
        return [(-wheel.viscous_n_m_s_per_rad * y[0] - wheel.coulomb_n_m * np.sign(y[0])) / j]

    ref = solve_ivp(rhs, (0, ts[-1]), [500.0], t_eval=ts, rtol=1e-10, atol=1e-9).y[0]
    keep = ref > 5.0
    np.testing.assert_allclose(np.array(measured)[keep], ref[keep], rtol=2e-3, atol=0.2)


def test_tachometer_quantizes():
    world = make_world(WheelConfig(tacho_resolution_rpm=1.0), wheel_speeds_rad_s=[100.3, 0, 0, 0])
    tach = world.wheels.tachometer_rad_s()
    assert tach[0] / RPM == pytest.approx(round(100.3 / RPM))


def test_wheel_off_coasts_and_stuck_wheel_dumps_momentum_into_bus():
    world = make_world(wheel_speeds_rad_s=[300.0, 0, 0, 0])
    h0 = world.angular_momentum_i()
    world.wheels.set_failure(0, WheelFailure.OFF)
    assert world.wheels.command(np.full(4, 1e-3))[0] == 0.0
    world.wheels.set_failure(0, WheelFailure.STUCK)
    world.run_for(2.0)
    assert abs(world.wheels.speeds_rad_s[0]) < 1e-3  # seized
    # Its momentum went into the bus; the total is unchanged.
    assert np.linalg.norm(world.w_b) > 1e-3
    np.testing.assert_allclose(world.angular_momentum_i(), h0, rtol=1e-8, atol=1e-14)


def test_bad_wheel_input_names_field_and_range():
    with pytest.raises(ConfigError, match=r"wheel.max_torque_n_m = 0.*> 0"):
        WheelConfig(max_torque_n_m=0.0)
    with pytest.raises(ConfigError, match=r"wheel.inertia_kg_m2 = -1e-05.*> 0"):
        WheelConfig(inertia_kg_m2=-1e-5)
    with pytest.raises(ConfigError, match=r"wheel.preset.*one of"):
        wheel_preset("nope")
    with pytest.raises(ConfigError, match=r"spacecraft.wheel_layout.*pyramid4, orthogonal3"):
        CubeSatConfig(wheel_layout="tetra")
    with pytest.raises(ConfigError, match=r"inertia_kg_m2\[1\] \(Iyy\) = -0.03.*> 0"):
        CubeSatConfig(inertia_kg_m2=(0.03, -0.03, 0.006, 0, 0, 0))
    with pytest.raises(ConfigError, match=r"triangle"):
        CubeSatConfig(inertia_kg_m2=(0.001, 0.001, 0.03, 0, 0, 0))
