"""MuJoCo dynamics against conservation laws and analytic cases."""

import numpy as np
import pytest

from citlalli.rotations import quat_exp
from citlalli.sim.disturbances import DisturbanceConfig, gravity_gradient_torque
from citlalli.sim.model import R_CAM_MJ_TO_C, CubeSatConfig, build_model
from citlalli.sim.wheels import WheelFailure
from citlalli.sim.world import World, WorldConfig

QUIET = DisturbanceConfig(
    gravity_gradient=False, aerodynamic=False, solar_pressure=False, magnetic=False
)


def test_angular_momentum_conserved_over_one_hour_with_wheels_commanded():
    cfg = WorldConfig(disturbances=QUIET, environment_dt_s=600)  # default 5 ms step
    world = World(
        cfg,
        q_ib=quat_exp([0.3, -0.2, 0.1]),
        w_b=(0.02, -0.01, 0.015),
        wheel_speeds_rad_s=[100, -50, 20, 0],
    )
    h0 = world.angular_momentum_i()
    rng = np.random.default_rng(3)
    for k in range(3600):  # a new wheel command every second, within the limits
        cmd = 0.5e-3 * np.sin(0.01 * k + np.arange(4)) * (1 + 0.2 * rng.standard_normal(4))
        world.wheels.command(cmd)
        world.run_for(1.0)
    h1 = world.angular_momentum_i()
    assert world.t == pytest.approx(3600.0)
    assert np.abs(world.wheels.speeds_rad_s).max() > 10  # the wheels really moved
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) <= 1e-8


def test_external_torque_changes_momentum_by_tau_times_t():
    world = World(
        WorldConfig(disturbances=QUIET), w_b=(0.01, 0.0, 0.0), wheel_speeds_rad_s=[50, 50, -50, 0]
    )
    h0 = world.angular_momentum_i()
    tau = np.array([1e-5, -2e-5, 3e-5])
    world.extra_torque_i = tau
    world.run_for(20.0)
    np.testing.assert_allclose(world.angular_momentum_i() - h0, tau * 20.0, rtol=1e-9, atol=1e-14)


def test_torque_free_axisymmetric_body_precesses_at_analytic_rate():
    # Axisymmetric bus (the pyramid of rotors is symmetric under 90 deg turns about Z), rotors
    # seized to the bus so the whole is one rigid body.
    sc = CubeSatConfig(
        inertia_kg_m2=(0.03, 0.03, 0.006, 0, 0, 0),
        com_offset_m=(0, 0, 0),
    )
    world = World(WorldConfig(spacecraft=sc, disturbances=QUIET), w_b=(0.02, 0.0, 0.3))
    for k in range(world.wheels.n):
        world.wheels.set_failure(k, WheelFailure.STUCK)
    inertia = world.sc.inertia_b
    assert inertia[0, 0] == pytest.approx(inertia[1, 1], rel=1e-12)
    i1, i3 = inertia[0, 0], inertia[2, 2]
    t, phase = [], []
    for _ in range(400):
        world.step(10)
        w = world.w_b
        t.append(world.t)
        phase.append(np.arctan2(w[1], w[0]))
    rate = np.polyfit(t, np.unwrap(phase), 1)[0]
    # Euler: I1 dw1/dt = (I1 - I3) w3 w2, so (w1, w2) turns at (I3 - I1) / I1 * w3.
    expected = (i3 - i1) / i1 * 0.3
    assert rate == pytest.approx(expected, rel=1e-4)


def test_gravity_gradient_formula_equals_point_mass_sum():
    rng = np.random.default_rng(5)
    masses = rng.uniform(0.1, 1.0, 40)
    pos = rng.standard_normal((40, 3)) * [0.05, 0.05, 0.17]
    pos -= (masses[:, None] * pos).sum(0) / masses.sum()
    inertia = sum(
        m * (p @ p * np.eye(3) - np.outer(p, p)) for m, p in zip(masses, pos, strict=True)
    )
    mu = 3.986004418e14
    for _ in range(5):
        r_b = rng.standard_normal(3)
        r_b *= 6.9e6 / np.linalg.norm(r_b)
        rr = r_b + pos
        forces = -mu * masses[:, None] * rr / np.linalg.norm(rr, axis=1)[:, None] ** 3
        tau_sum = np.cross(pos, forces).sum(0)
        tau = gravity_gradient_torque(inertia, r_b)
        np.testing.assert_allclose(tau, tau_sum, rtol=1e-5, atol=1e-15)


def test_gravity_gradient_known_attitude_analytic_and_applied_by_world():
    # I diagonal, nadir tilted by theta in the x-z plane: tau_y = 3 mu / r^3 (Ix - Iz) s c.
    inertia = np.diag([0.038, 0.037, 0.006])
    theta = np.radians(30)
    r = 6.9e6
    tau = gravity_gradient_torque(inertia, r * np.array([np.cos(theta), 0, np.sin(theta)]))
    expected = 3 * 3.986004418e14 / r**3 * (0.038 - 0.006) * np.sin(theta) * np.cos(theta)
    np.testing.assert_allclose(tau, [0, expected, 0], rtol=1e-12, atol=1e-20)
    # The world writes R_ib tau_b into xfrc_applied of the bus.
    gg_only = DisturbanceConfig(aerodynamic=False, solar_pressure=False, magnetic=False)
    q = quat_exp([0.4, 0.2, -0.3])
    world = World(WorldConfig(disturbances=gg_only), q_ib=q)
    world.step(1)
    r_ib = world.sc.model.body  # noqa: F841 (keep the model alive)
    from citlalli.rotations import quat_to_matrix

    R_ib = quat_to_matrix(q)
    expect_b = gravity_gradient_torque(world.sc.inertia_b, R_ib.T @ world.env.r_i)
    np.testing.assert_allclose(
        world.data.xfrc_applied[world.sc.bus_id, 3:], R_ib @ expect_b, rtol=1e-12, atol=1e-20
    )


def test_model_is_a_3u_cubesat():
    sc = build_model()
    assert 3.5 <= sc.mass_kg <= 4.5
    ev = np.linalg.eigvalsh(sc.inertia_b)
    assert 0.004 < ev[0] < 0.01 and 0.03 < ev[2] < 0.045  # 3U class
    assert sc.model.opt.gravity.tolist() == [0, 0, 0]
    assert sc.wheel_axes_b.shape == (3, 4)
    # Pyramid: sum a a^T = 4/3 I (isotropic)
    np.testing.assert_allclose(sc.wheel_axes_b @ sc.wheel_axes_b.T, 4 / 3 * np.eye(3), atol=1e-5)
    ortho = build_model(CubeSatConfig(wheel_layout="orthogonal3"))
    np.testing.assert_allclose(ortho.wheel_axes_b, np.eye(3), atol=1e-9)
    assert ortho.model.nu == 3


def test_com_offset_is_settable():
    sc = build_model(CubeSatConfig(com_offset_m=(0.001, -0.002, 0.01)))
    bus = sc.model.body("bus").id
    np.testing.assert_allclose(sc.model.body_ipos[bus], [0.001, -0.002, 0.01])


def test_star_tracker_mount_converts_mujoco_camera_to_opencv_frame():
    sc = build_model()
    R_bc = sc.star_tracker.R_bs
    # MuJoCo's camera looks along its -Z; the c frame looks along +Z: boresight is -Y_b.
    np.testing.assert_allclose(R_bc @ [0, 0, 1], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R_bc @ [1, 0, 0], [1, 0, 0], atol=1e-12)  # image columns: +X_b
    np.testing.assert_allclose(R_bc @ [0, 1, 0], [0, 0, 1], atol=1e-12)  # image rows: +Z_b
    np.testing.assert_allclose(np.linalg.det(R_bc), 1.0)
    np.testing.assert_allclose(R_CAM_MJ_TO_C @ R_CAM_MJ_TO_C, np.eye(3))


def test_stepping_many_at_once_equals_one_by_one():
    """World.step(n) runs the steps between refreshes in one compiled call: bit-identical to n
    single steps, including near the rotor speed limit (where the limiter runs every step)."""
    states = []
    for chunks in ((400,), (1,) * 400):
        cfg = WorldConfig()
        world = World(cfg, w_b=(0.01, -0.02, 0.03), wheel_speeds_rad_s=[100.0, -50.0, 20.0, 0.0])
        vmax = world.wheels.config.max_speed_rad_s
        world.set_state(world.q_ib, world.w_b, [vmax - 0.5, -50.0, 20.0, 0.0])
        world.wheels.command(np.array([1e-3, -1e-3, 5e-4, 0.0]))
        for n in chunks:
            world.step(n)
        states.append(np.concatenate([world.data.qpos, world.data.qvel, [world.t]]))
    np.testing.assert_array_equal(states[0], states[1])


def test_skipping_unused_physics_gives_the_same_dynamics():
    """``World.skip_unused_physics`` (MuJoCo's sensors and empty constraint solver off): the
    same states to the last bit, near the rotor speed limit too."""
    states = []
    for skip in (False, True):
        world = World(WorldConfig(), w_b=(0.01, -0.02, 0.03))
        if skip:
            world.skip_unused_physics()
        vmax = world.wheels.config.max_speed_rad_s
        world.set_state(world.q_ib, world.w_b, [vmax - 0.5, -50.0, 20.0, 0.0])
        world.wheels.command(np.array([1e-3, -1e-3, 5e-4, 0.0]))
        world.step(400)
        states.append(np.concatenate([world.data.qpos, world.data.qvel, [world.t]]))
    np.testing.assert_array_equal(states[0], states[1])


def test_mujocos_stage_timers_off_change_nothing_and_come_back():
    """The loops run without MuJoCo's stage timers (``stage_timers_off``): the same states
    to the last bit as ``mujoco.mj_step`` with them, and the process's clock callback is
    back afterwards, also after an error."""
    import mujoco

    from citlalli.sim.mujoco_c import stage_timer_clock, stage_timers_off

    clock = stage_timer_clock()
    assert clock is not None  # the bindings install one: what the loops switch off
    states = []
    for off in (False, True):
        world = World(WorldConfig(), w_b=(0.01, -0.02, 0.03))
        world.wheels.command(np.array([1e-3, -1e-3, 5e-4, 0.0]))
        m, d = world.model, world.data
        n0 = int(d.timer[mujoco.mjtTimer.mjTIMER_STEP].number)
        if off:
            with stage_timers_off():
                assert stage_timer_clock() is None
                for _ in range(50):
                    mujoco.mj_step(m, d)
            # steps are still counted, but no time is measured
            assert d.timer[mujoco.mjtTimer.mjTIMER_STEP].number == n0 + 50
        else:
            for _ in range(50):
                mujoco.mj_step(m, d)
        states.append(np.concatenate([d.qpos, d.qvel, [d.time]]))
        assert stage_timer_clock() == clock
    np.testing.assert_array_equal(states[0], states[1])
    with pytest.raises(RuntimeError), stage_timers_off():
        raise RuntimeError("inside")
    assert stage_timer_clock() == clock
    World(WorldConfig()).step(3)  # World.step switches them off and back
    assert stage_timer_clock() == clock
