"""Aerodynamic, solar-pressure and magnetic torques against a face-by-face evaluation."""

import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.sim.constants import AU_M
from citlalli.sim.disturbances import DisturbanceConfig, Disturbances, Environment, box_faces
from citlalli.sim.world import World, WorldConfig

SIZE = (0.1, 0.1, 0.34)
COM = np.array([0.002, -0.001, 0.015])


def faces_loop(cfg, v_b=None, rho=0.0, sun_b=None, nu=1.0):
    """Per face, per formula, in plain loops (Wertz eqs. 17-48 and the drag plate model)."""
    normals, areas, centres = box_faces(SIZE)
    tau = np.zeros(3)
    for n, a, c in zip(normals, areas, centres, strict=True):
        arm = c + np.array(cfg.cp_offset_m) - COM
        if v_b is not None:
            vh = v_b / np.linalg.norm(v_b)
            cos = n @ vh
            if cos > 0:
                f = -0.5 * rho * cfg.drag_coefficient * a * cos * (v_b @ v_b) * vh
                tau += np.cross(arm, f)
        if sun_b is not None:
            s = sun_b / np.linalg.norm(sun_b)
            cos = n @ s
            if cos > 0:
                p = 4.54e-6 * (AU_M / np.linalg.norm(sun_b)) ** 2 * nu
                rs, rd = cfg.specular_reflectivity, cfg.diffuse_reflectivity
                f = -p * a * cos * ((1 - rs) * s + 2 * (rs * cos + rd / 3) * n)
                tau += np.cross(arm, f)
    return tau


def test_aero_and_srp_match_face_by_face_evaluation():
    cfg = DisturbanceConfig(cp_offset_m=(0.0, 0.003, -0.01))
    d = Disturbances(cfg, np.diag([0.04, 0.04, 0.006]), COM, SIZE)
    rng = np.random.default_rng(0)
    for _ in range(20):
        v = rng.standard_normal(3) * 7600
        s = rng.standard_normal(3)
        s *= 1.0 * AU_M / np.linalg.norm(s)
        np.testing.assert_allclose(
            d.aerodynamic(v, 3e-12), faces_loop(cfg, v_b=v, rho=3e-12), rtol=1e-10, atol=1e-22
        )
        np.testing.assert_allclose(
            d.solar_pressure(s, 0.7), faces_loop(cfg, sun_b=s, nu=0.7), rtol=1e-10, atol=1e-22
        )
    assert np.all(d.solar_pressure(s, 0.0) == 0.0)


def test_magnitudes_are_those_of_a_3u_cubesat_in_leo():
    world = World(WorldConfig(), q_ib=(0.95, 0.1, 0.2, 0.2))  # nadir off the principal axes
    world.step(1)
    parts = world.disturbances.last
    mags = {k: np.linalg.norm(v) for k, v in parts.items()}
    assert 1e-10 < mags["gravity_gradient"] < 1e-6  # Markley & Crassidis Table 3.3 class
    assert mags["aerodynamic"] < 1e-6 and mags["solar_pressure"] < 1e-7
    assert 1e-9 < mags["magnetic"] < 1e-6  # 0.005 A m^2 in ~30 uT
    np.testing.assert_allclose(world.torque_b, sum(parts.values()))


def test_magnetic_torque_is_m_cross_b():
    cfg = DisturbanceConfig(residual_dipole_a_m2=(0.01, -0.02, 0.005))
    d = Disturbances(cfg, np.eye(3), np.zeros(3), SIZE)
    b = np.array([2e-5, -1e-5, 3e-5])
    np.testing.assert_allclose(d.magnetic(b), np.cross(cfg.residual_dipole_a_m2, b))
    env = Environment(np.array([7e6, 0, 0]), np.zeros(3), np.array([AU_M, 0, 0]), b, 0.0, 1.0)
    only_mag = DisturbanceConfig(
        gravity_gradient=False,
        aerodynamic=False,
        solar_pressure=False,
        residual_dipole_a_m2=cfg.residual_dipole_a_m2,
    )
    np.testing.assert_allclose(
        Disturbances(only_mag, np.eye(3), np.zeros(3), SIZE).torque_b(np.eye(3), env),
        np.cross(cfg.residual_dipole_a_m2, b),
    )


def test_bad_disturbance_input():
    with pytest.raises(ConfigError, match="disturbances.specular_reflectivity"):
        DisturbanceConfig(specular_reflectivity=1.5)
    with pytest.raises(ConfigError, match=r"disturbances.cp_offset_m.*3 numbers"):
        DisturbanceConfig(cp_offset_m=(0, 0))


def test_world_same_seedless_run_is_bit_identical_and_bad_state_is_rejected():
    def run():
        w = World(
            WorldConfig(),
            q_ib=(0.9, 0.1, -0.2, 0.3),
            w_b=(0.01, -0.02, 0.005),
            wheel_speeds_rad_s=[10.0, 20.0, -30.0, 5.0],
        )
        w.wheels.command(np.array([1e-4, -2e-4, 3e-4, 0.0]))
        w.run_for(5.0)
        return np.concatenate([w.q_ib, w.w_b, w.wheels.speeds_rad_s])

    np.testing.assert_array_equal(run(), run())
    with pytest.raises(ConfigError, match=r"initial.q_ib.*4 finite numbers"):
        World(WorldConfig(), q_ib=(0, 0, 0, 0))
    with pytest.raises(ConfigError, match=r"initial.wheel_speeds.*4 finite numbers"):
        World(WorldConfig(), wheel_speeds_rad_s=[1.0, 2.0])
