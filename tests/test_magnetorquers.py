"""The magnetorquer model (sim/magnetorquers.py): the torque is m x B, the coils saturate and
quantize per coil, the world applies the torque of the held dipole, and ``[magnetorquers]``
refuses bad values naming the file, the field and the allowed range."""

import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.rotations import quat_exp, quat_to_matrix
from citlalli.scenarios.schema import parse_scenario
from citlalli.sim.disturbances import DisturbanceConfig
from citlalli.sim.magnetorquers import (
    MagnetorquerConfig,
    Magnetorquers,
    coil_dipole,
    dipole_torque,
)
from citlalli.sim.world import ENV_B, World, WorldConfig

QUIET = DisturbanceConfig(
    gravity_gradient=False, aerodynamic=False, solar_pressure=False, magnetic=False
)


def coil_dipole_numpy(m_cmd, axes_b, max_dipole, quant, residual):
    """The coils' dipole as NumPy states it: pseudo-inverse, clip, round to the step."""
    A = np.asarray(axes_b, float).T
    c = np.clip(np.linalg.pinv(A) @ m_cmd, -np.asarray(max_dipole), max_dipole)
    if quant > 0:
        c = quant * np.floor(c / quant + 0.5)
        over = np.abs(c) > max_dipole
        c[over] = np.sign(c[over]) * quant * np.floor(np.asarray(max_dipole)[over] / quant)
    return A @ c + residual


def test_torque_is_m_cross_b_exactly():
    rng = np.random.default_rng(1)
    for _ in range(100):
        m, b = rng.standard_normal(3), rng.standard_normal(3) * 3e-5
        np.testing.assert_array_equal(dipole_torque(m, b), np.cross(m, b))


def test_each_coil_saturates_at_its_own_limit():
    mt = Magnetorquers(MagnetorquerConfig(max_dipole_am2=(0.2, 0.1, 0.3)))
    np.testing.assert_array_equal(mt.dipole_b([1.0, 0.05, -1.0]), [0.2, 0.05, -0.3])
    np.testing.assert_array_equal(mt.dipole_b([0.01, -0.02, 0.03]), [0.01, -0.02, 0.03])


def test_quantization_rounds_to_the_step_and_stays_within_the_limit():
    mt = Magnetorquers(MagnetorquerConfig(quantization_am2=0.03))
    # 0.05 -> 0.06 (nearest step); 1.0 clips to 0.2, which rounds to 0.21 > 0.2: 0.18.
    np.testing.assert_allclose(mt.dipole_b([0.05, 1.0, -0.004]), [0.06, 0.18, 0.0], atol=1e-15)


def test_the_kernel_agrees_with_numpy_on_skewed_coils_with_a_residual():
    s = 1.0 / np.sqrt(3.0)
    axes = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (s, s, s))
    cfg = MagnetorquerConfig(
        axes_b=axes, max_dipole_am2=(0.2, 0.15, 0.2, 0.1), quantization_am2=0.002,
        residual_dipole_am2=(0.001, -0.002, 0.003),
    )  # fmt: skip
    mt = Magnetorquers(cfg)
    rng = np.random.default_rng(2)
    for scale in (0.01, 0.1, 1.0):
        for _ in range(50):
            m_cmd = rng.standard_normal(3) * scale
            want = coil_dipole_numpy(
                m_cmd, axes, cfg.max_dipole_am2, 0.002, cfg.residual_dipole_am2
            )
            np.testing.assert_allclose(mt.dipole_b(m_cmd), want, rtol=0, atol=1e-15)
    # Unsaturated and continuous, the coils make the commanded dipole.
    cont = Magnetorquers(MagnetorquerConfig(axes_b=axes, max_dipole_am2=(1.0,) * 4))
    np.testing.assert_allclose(cont.dipole_b([0.05, -0.02, 0.01]), [0.05, -0.02, 0.01], atol=1e-16)
    np.testing.assert_array_equal(
        coil_dipole(np.zeros(3), *mt.kernel_args()), cfg.residual_dipole_am2
    )


def test_the_world_applies_the_held_dipole_s_torque_in_the_field():
    """dH_i/dt = (R_ib m_b) x B_i, the torque taken at each step's starting attitude and held
    over the step (as the disturbances are): the momentum change over 2 s against the sum of
    that torque over the steps."""
    world = World(
        WorldConfig(disturbances=QUIET, environment_dt_s=600.0),
        q_ib=quat_exp([0.3, -0.2, 0.1]), w_b=(0.05, -0.03, 0.08),
    )  # fmt: skip
    b_i = world.env_row[ENV_B : ENV_B + 3].copy()
    assert 1e-5 < np.linalg.norm(b_i) < 1e-4  # the field at 500 km, T
    m_b = np.array([0.2, -0.1, 0.15])
    world.dipole_b[:] = m_b
    h0 = world.angular_momentum_i()
    expected = np.zeros(3)
    for _ in range(400):
        expected += np.cross(quat_to_matrix(world.q_ib) @ m_b, b_i) * world.dt
        world.step(1)
    dh = world.angular_momentum_i() - h0
    assert np.linalg.norm(expected) > 1e-6
    np.testing.assert_allclose(dh, expected, rtol=1e-8, atol=1e-15)


def test_no_dipole_leaves_the_world_alone():
    a = World(WorldConfig(disturbances=QUIET), w_b=(0.01, 0.02, -0.01))
    b = World(WorldConfig(disturbances=QUIET), w_b=(0.01, 0.02, -0.01))
    b.dipole_b[:] = [0.2, 0.2, 0.2]
    a.step(100)
    b.step(100)
    assert not np.array_equal(a.w_b, b.w_b)
    b.dipole_b[:] = 0.0
    c = World(WorldConfig(disturbances=QUIET), w_b=(0.01, 0.02, -0.01))
    c.step(100)
    np.testing.assert_array_equal(a.w_b, c.w_b)


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ({"max_dipole_am2": [0.2, 0.0, 0.2]},
         r"x.toml: magnetorquers.max_dipole_am2\[1\] = 0.0 .*> 0 and <= 100"),
        ({"max_dipole_am2": [0.2, 0.2]}, r"magnetorquers.max_dipole_am2 .*one limit per coil"),
        ({"axes_b": [[1, 0, 0], [0, 1, 0]]}, r"magnetorquers.axes_b .*3 or more body vectors"),
        ({"axes_b": [[1, 0, 0], [0, 2, 0], [0, 0, 1]]}, r"magnetorquers.axes_b\[1\] .*unit"),
        ({"axes_b": [[1, 0, 0], [0, 1, 0], [1, 0, 0]]}, r"axes_b .*spanning the three body"),
        ({"quantization_am2": -0.1}, r"magnetorquers.quantization_am2 = -0.1 .*>= 0 and <= 1"),
        ({"residual_dipole_am2": [0, 0, 20]}, r"residual_dipole_am2\[2\] = 20 .*<= 10"),
        ({"detumble": "thrusters"}, r"magnetorquers.detumble = 'thrusters'.*bdot"),
        ({"bdot_gain_n_m_s": 0.0}, r"magnetorquers.bdot_gain_n_m_s = 0.0 .*> 0 and <= 1"),
        ({"magnetometer_resolution_nT": -1.0}, r"magnetometer_resolution_nT = -1.0 .*>= 0"),
        ({"coils": 3}, r"magnetorquers.coils .*one of the keys axes_b"),
    ],
)  # fmt: skip
def test_the_schema_refuses_bad_magnetorquers_naming_file_field_and_range(table, match):
    with pytest.raises(ConfigError, match=match):
        parse_scenario({"name": "x", "magnetorquers": table}, "x.toml")


def test_momentum_dumping_needs_magnetorquers_and_its_gain_a_range():
    with pytest.raises(ConfigError, match=r"x.toml: controller.momentum_dumping = True .*"
                       r"false without a \[magnetorquers\] table"):  # fmt: skip
        parse_scenario({"name": "x", "controller": {"momentum_dumping": True}}, "x.toml")
    with pytest.raises(ConfigError, match=r"controller.dumping_gain_per_s = 2.0 .*> 0 and <= 1"):
        parse_scenario({"name": "x", "controller": {"dumping_gain_per_s": 2.0}}, "x.toml")
    sc = parse_scenario(
        {"name": "x", "controller": {"momentum_dumping": True}, "magnetorquers": {}}, "x.toml"
    )
    assert sc.controller.momentum_dumping and sc.magnetorquers.coils == MagnetorquerConfig()
    assert parse_scenario({"name": "x"}, "x.toml").magnetorquers is None
