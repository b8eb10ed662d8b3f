"""B-dot detumble (scenarios/control/magnetic.py) against its analytic energy balance.

For a field fixed in ``i`` the normalized B-dot law ``m = -(k/|B|^2) dB_b/dt`` is
``m = (k/|B|^2) w x B``, whose torque ``m x B = -k (1 - b b^T) w`` removes kinetic energy at

    dE/dt = w . tau = -k |b x w|^2                                            (1)

(Avanzini & Giulietti, JGCD 35(4), 2012, eq. 8-10). With ``|b x w|^2 <= |w|^2 <= 2E/I_min``,
(1) gives the strict bound ``E(T) >= E0 exp(-2 k T / I_min)``; averaged over a tumble that
samples every direction of ``b`` in body axes (``<|b x w|^2> = 2/3 |w|^2``) and with
``2E/I_max <= |w|^2 <= 2E/I_min``, ``E(T)/E0`` lies between ``exp(-4/3 k T / I_min)`` and
``exp(-4/3 k T / I_max)``. The tests fly the law, the coils and the world (MuJoCo, no
disturbances, the field of the environment row renewed every second) at 10 Hz, and then the
built-in ``bdot-detumble`` scenario through the closed loop.
"""

import numpy as np
import pytest

from citlalli.rotations import quat_exp, quat_to_matrix
from citlalli.scenarios.control.magnetic import (
    MP_BDOT,
    MP_BDOT_GAIN,
    MP_SIZE,
    MagneticControl,
    avanzini_gain,
)
from citlalli.sim.disturbances import DisturbanceConfig
from citlalli.sim.magnetorquers import MagnetorquerConfig, Magnetorquers
from citlalli.sim.orbit import KeplerElements
from citlalli.sim.world import ENV_B, World, WorldConfig

QUIET = DisturbanceConfig(
    gravity_gradient=False, aerodynamic=False, solar_pressure=False, magnetic=False
)


def _fly(rate_deg_s, duration_s, max_dipole=1.0):
    """B-dot at 10 Hz on a world without disturbances; per tick: t, w_b, the unit field in
    body axes, the dipole."""
    world = World(
        WorldConfig(orbit=KeplerElements(altitude_km=500.0, inclination_deg=97.4),
                    disturbances=QUIET),
        q_ib=quat_exp([0.4, 0.1, -0.3]), w_b=np.radians(rate_deg_s),
    )  # fmt: skip
    k = avanzini_gain(*world.orbit.state_i(0.0), world.sc.inertia_b)
    p = np.zeros(MP_SIZE)
    p[MP_BDOT_GAIN], p[MP_BDOT] = k, 1.0
    coils = Magnetorquers(MagnetorquerConfig(max_dipole_am2=(max_dipole,) * 3))
    law = MagneticControl(coils, p, [0.0], [True], world.sc.wheel_axes_b)
    every = int(round(0.1 / world.dt))
    rows = []
    for _ in range(int(round(duration_s / 0.1))):
        t = world.t
        law.step(t, False, np.array([1.0, 0, 0, 0]), np.zeros(4), world.q_ib, world.env_row,
                 world.dipole_b)  # fmt: skip
        b_b = quat_to_matrix(world.q_ib).T @ world.env_row[ENV_B : ENV_B + 3]
        rows.append((t, world.w_b, b_b / np.linalg.norm(b_b), world.dipole_b.copy()))
        world.step(every)  # the field renewed every second, as in the loop
    return world, k, rows


def _energy(world, w):
    return 0.5 * w @ world.sc.inertia_b @ w


def test_avanzini_gain_for_the_scenario_orbit():
    """2 n (1 + sin i) I_min with n from the state at the epoch: the osculating semi-major
    axis of a J2 orbit is within ~0.3 % of the mean one (n within 0.5 %)."""
    world = World(WorldConfig(orbit=KeplerElements(altitude_km=500.0, inclination_deg=97.4)))
    n = np.sqrt(3.986004418e14 / (6378137.0 + 500e3) ** 3)
    i_min = np.linalg.eigvalsh(world.sc.inertia_b)[0]
    want = 2 * n * (1 + np.sin(np.radians(97.4))) * i_min
    assert avanzini_gain(*world.orbit.state_i(0.0), world.sc.inertia_b) == pytest.approx(
        want, rel=5e-3
    )


@pytest.mark.parametrize(("rate_deg_s", "rel"), [(10.0, 0.02), (3.0, 0.06)])
def test_bdot_removes_energy_as_the_analytic_rate_says(rate_deg_s, rel):
    """(1), integrated over 10 min (coils never saturated): the energy lost equals
    k * integral |b x w|^2 dt. What is left is the field's own turn in ``i`` (~2n, which the
    first difference adds to ``w x B``) against the rate across the field: ~1 % from 10 deg/s
    per axis, ~4 % from 3 deg/s."""
    world, k, rows = _fly([rate_deg_s, -rate_deg_s, rate_deg_s], 600.0, max_dipole=10.0)
    t = np.array([r[0] for r in rows])
    w = np.array([r[1] for r in rows])
    b = np.array([r[2] for r in rows])
    m = np.array([r[3] for r in rows])
    assert np.abs(m).max() < 10.0  # never saturated
    p = k * np.sum(np.cross(b, w) ** 2, axis=1)
    lost = np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t))
    e0, e1 = _energy(world, w[0]), _energy(world, w[-1])
    print(f"from {rate_deg_s} deg/s: energy lost {e0 - e1:.6e} J of {e0:.6e}, "
          f"k * integral {lost:.6e} J")  # fmt: skip
    assert e0 - e1 > 0.2 * e0  # a real decay
    assert (e0 - e1) == pytest.approx(lost, rel=rel)


@pytest.mark.slow
def test_bdot_decay_within_its_analytic_bounds_with_saturated_coils():
    """From 10 deg/s per axis with 0.2 A m^2 coils (saturated at first: clipping each coil
    keeps every term of (1) dissipative, only smaller): E(T) above the strict bound and inside
    the tumble-averaged bracket, and the rate down to near the B-dot floor (~2n)."""
    T = 3000.0
    world, k, rows = _fly([10.0, -10.0, 10.0], T, max_dipole=0.2)
    m = np.array([r[3] for r in rows])
    assert np.isclose(np.abs(m).max(), 0.2)  # saturated at times
    i = np.linalg.eigvalsh(world.sc.inertia_b)
    e0, e1 = _energy(world, rows[0][1]), _energy(world, world.w_b)
    assert e1 / e0 >= np.exp(-2 * k * T / i[0])
    assert np.exp(-4 / 3 * k * T / i[0]) <= e1 / e0 <= np.exp(-4 / 3 * k * T / i[2])
    energies = np.array([_energy(world, r[1]) for r in rows[::100]])
    assert np.all(np.diff(energies) < 0)  # falls over every 10 s


def test_the_bdot_scenario_detumbles_with_the_wheels_idle():
    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario, with_overrides

    sc = with_overrides(load_scenario("bdot-detumble"), duration_s=600.0, images=False)
    r = Runner(sc)
    w0 = r.world.w_b
    s = r.run()
    assert np.degrees(np.abs(w0)).tolist() == pytest.approx([10.0, 10.0, 10.0])
    e0, e1 = _energy(r.world, w0), _energy(r.world, r.world.w_b)
    assert e1 < 0.8 * e0
    # No torque asked of the wheels: they move only by their bearings' drag.
    assert max(s.peak_wheel_speed_rpm) < 10.0
    assert s.loop == "compiled"
