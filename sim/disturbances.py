"""Environmental disturbance torques on the bus, in body axes ``b`` (N m).

* Gravity gradient: ``tau = 3 mu / r^3  r_hat_b x (I r_hat_b)`` with ``r_hat_b`` the unit
  geocentric position in ``b`` and ``I`` the composite inertia about the centre of mass
  (Wertz 1978, eq. 17-35; Markley & Crassidis 2014, eq. 3.155).
* Aerodynamic drag, flat-plate face model: each face ``f`` with outward normal ``n``, area
  ``A`` and centre ``c`` that faces the flow gets ``F = -1/2 rho C_D A (n . v_hat) |v|^2 v_hat``
  at its centre (Wertz sec. 17.2.3); the torque is ``(c + cp_offset - com) x F``; ``v`` is the
  velocity relative to an atmosphere co-rotating with the Earth.
* Solar radiation pressure, same faces: ``F = -P A cos(t) [(1 - rho_s) s + 2 (rho_s cos(t) +
  rho_d / 3) n]`` for ``cos(t) = n . s > 0``, ``s`` the unit vector to the Sun,
  ``P = 4.54e-6 N/m^2 (1 AU / d)^2`` times the illumination fraction (0 in umbra)
  (Montenbruck & Gill 2000, eq. 3.73; Wertz eq. 17-48).
* Residual magnetic dipole: ``tau = m_b x B_b`` (Wertz eq. 17-56), ``B`` from the tilted
  dipole of :mod:`citlalli.sim.environment`.
Self-shadowing of faces is not modelled (a convex box has none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citlalli.errors import check_finite_fields, check_range, check_vector
from citlalli.jit import njit
from citlalli.qkernels import cross, mtv, mv
from citlalli.sim.constants import AU_M, MU_EARTH_M3_S2, SOLAR_PRESSURE_1AU_N_M2


@dataclass(frozen=True)
class DisturbanceConfig:
    """Which disturbances act, and the spacecraft's surface and magnetic properties."""

    gravity_gradient: bool = True
    aerodynamic: bool = True
    solar_pressure: bool = True
    magnetic: bool = True
    drag_coefficient: float = 2.2
    cp_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    specular_reflectivity: float = 0.1
    diffuse_reflectivity: float = 0.2
    residual_dipole_a_m2: tuple[float, float, float] = (0.0, 0.0, 0.005)

    def __post_init__(self) -> None:
        check_finite_fields(self, "disturbances")
        check_range("disturbances.drag_coefficient", self.drag_coefficient, 0.0, 10.0)
        check_vector("disturbances.cp_offset_m", self.cp_offset_m, 3)
        check_range("disturbances.specular_reflectivity", self.specular_reflectivity, 0.0, 1.0)
        check_range("disturbances.diffuse_reflectivity", self.diffuse_reflectivity, 0.0, 1.0)
        if self.specular_reflectivity + self.diffuse_reflectivity > 1.0:
            check_range(
                "disturbances.specular_reflectivity + diffuse_reflectivity",
                self.specular_reflectivity + self.diffuse_reflectivity,
                0.0,
                1.0,
            )
        check_vector("disturbances.residual_dipole_a_m2", self.residual_dipole_a_m2, 3)


@dataclass(frozen=True)
class Environment:
    """What the disturbance models need to know about the world at one instant (frame ``i``)."""

    r_i: np.ndarray  # spacecraft position, m
    v_rel_i: np.ndarray  # velocity relative to the atmosphere, m/s
    sun_i: np.ndarray  # Sun position relative to the spacecraft, m
    b_i: np.ndarray  # geomagnetic field, T
    density_kg_m3: float
    illumination: float  # 0 (umbra) .. 1 (sunlit)


def box_faces(size_m: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normals (6, 3), areas (6,) and centres (6, 3) of a box centred on the origin of ``b``."""
    sx, sy, sz = size_m
    normals = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    areas = np.array([sy * sz, sy * sz, sx * sz, sx * sz, sx * sy, sx * sy])
    centres = normals * 0.5 * np.array([sx, sy, sz])
    return normals, areas, centres


def gravity_gradient_torque(inertia_b: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Gravity-gradient torque (N m, ``b``) for geocentric position ``r_b`` (m, ``b`` axes)."""
    return _gravity_gradient(np.asarray(inertia_b, float), np.asarray(r_b, float))


class Disturbances:
    """Sum of the enabled disturbance torques for a spacecraft.

    Parameters
    ----------
    config
        Switches and surface properties.
    inertia_b
        Composite inertia about the centre of mass (kg m^2, ``b``).
    com_b
        Centre of mass in ``b`` (m).
    bus_size_m
        Box dimensions for the face model (m).
    """

    def __init__(
        self, config: DisturbanceConfig, inertia_b: np.ndarray, com_b: np.ndarray, bus_size_m
    ):
        self.config = config
        self.inertia_b = np.ascontiguousarray(inertia_b, dtype=float)
        self.normals, self.areas, centres = box_faces(bus_size_m)
        self.arms = centres + np.asarray(config.cp_offset_m) - np.asarray(com_b)
        self.arms_x_normals = np.cross(self.arms, self.normals)
        self.dipole_b = np.asarray(config.residual_dipole_a_m2, dtype=float)
        self.arms = np.ascontiguousarray(self.arms)
        self.arms_x_normals = np.ascontiguousarray(self.arms_x_normals)
        self.last = {}

    def aerodynamic(self, v_rel_b: np.ndarray, density: float) -> np.ndarray:
        return _aerodynamic(
            np.asarray(v_rel_b, float), density, self.normals, self.areas, self.arms,
            self.config.drag_coefficient,
        )  # fmt: skip

    def solar_pressure(self, sun_b: np.ndarray, illumination: float) -> np.ndarray:
        c = self.config
        return _solar_pressure(
            np.asarray(sun_b, float), illumination, self.normals, self.areas, self.arms,
            self.arms_x_normals, c.specular_reflectivity, c.diffuse_reflectivity,
        )  # fmt: skip

    def magnetic(self, b_b: np.ndarray) -> np.ndarray:
        return np.cross(self.dipole_b, b_b)

    def kernel_args(self) -> tuple:
        """The model for compiled callers: switches, inertia, faces, dipole and
        ``[drag coefficient, specular, diffuse reflectivity]``."""
        c = self.config
        on = np.array([c.gravity_gradient, c.aerodynamic, c.solar_pressure, c.magnetic])
        return (
            on, self.inertia_b, self.normals, self.areas, self.arms, self.arms_x_normals,
            self.dipole_b,
            np.array([c.drag_coefficient, c.specular_reflectivity, c.diffuse_reflectivity]),
        )  # fmt: skip

    def torque_b(self, R_bi: np.ndarray, env: Environment) -> np.ndarray:
        """Total enabled torque (N m, ``b``) at attitude ``R_bi``; parts stay in ``self.last``."""
        c = self.config
        on = np.array([c.gravity_gradient, c.aerodynamic, c.solar_pressure, c.magnetic])
        parts = torque_parts(
            np.ascontiguousarray(R_bi, dtype=float), np.asarray(env.r_i, float),
            np.asarray(env.v_rel_i, float), np.asarray(env.sun_i, float),
            np.asarray(env.b_i, float), float(env.density_kg_m3), float(env.illumination),
            on, self.inertia_b, self.normals, self.areas, self.arms, self.arms_x_normals,
            self.dipole_b, c.drag_coefficient, c.specular_reflectivity, c.diffuse_reflectivity,
        )  # fmt: skip
        self.last = {name: parts[k] for k, name in enumerate(PARTS) if on[k]}
        return parts.sum(axis=0)


#: The parts of :meth:`Disturbances.torque_b`, in the order of its switches.
PARTS = ("gravity_gradient", "aerodynamic", "solar_pressure", "magnetic")


@njit(cache=True)
def _gravity_gradient(inertia_b: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    r = math.sqrt(r_b[0] ** 2 + r_b[1] ** 2 + r_b[2] ** 2)
    u = r_b / r
    return 3.0 * MU_EARTH_M3_S2 / r**3 * cross(u, mv(inertia_b, u))


@njit(cache=True)
def _aerodynamic(v_rel_b, density, normals, areas, arms, drag_coefficient) -> np.ndarray:
    speed = math.sqrt(v_rel_b[0] ** 2 + v_rel_b[1] ** 2 + v_rel_b[2] ** 2)
    if speed == 0.0 or density == 0.0:
        return np.zeros(3)
    v_hat = v_rel_b / speed
    cos = np.maximum(mv(normals, v_hat), 0.0)
    # Every face force is along v_hat: sum the lever arms first.
    k = -0.5 * density * drag_coefficient * speed**2 * areas * cos
    return cross(mtv(arms, k), v_hat)


@njit(cache=True)
def _solar_pressure(sun_b, illumination, normals, areas, arms, arms_x_normals, rs, rd):
    if illumination <= 0.0:
        return np.zeros(3)
    d = math.sqrt(sun_b[0] ** 2 + sun_b[1] ** 2 + sun_b[2] ** 2)
    s = sun_b / d
    p = SOLAR_PRESSURE_1AU_N_M2 * (AU_M / d) ** 2 * illumination
    cos = np.maximum(mv(normals, s), 0.0)
    # F_f = a_f s + b_f n_f, so the torque is (sum a_f arm_f) x s + sum b_f (arm_f x n_f).
    pa = p * areas * cos
    a = -pa * (1.0 - rs)
    b = -pa * 2.0 * (rs * cos + rd / 3.0)
    return cross(mtv(arms, a), s) + mtv(arms_x_normals, b)


@njit(cache=True)
def torque_parts(
    R_bi, r_i, v_rel_i, sun_i, b_i, density, illumination, on, inertia_b, normals, areas, arms,
    arms_x_normals, dipole_b, drag_coefficient, rs, rd,
):  # fmt: skip
    """The four parts (rows, N m, ``b``), zero where switched off (one compiled call: the
    closed loop evaluates them every simulated second)."""
    out = np.zeros((4, 3))
    if on[0]:
        out[0] = _gravity_gradient(inertia_b, mv(R_bi, r_i))
    if on[1]:
        out[1] = _aerodynamic(mv(R_bi, v_rel_i), density, normals, areas, arms, drag_coefficient)
    if on[2]:
        out[2] = _solar_pressure(
            mv(R_bi, sun_i), illumination, normals, areas, arms, arms_x_normals, rs, rd
        )
    if on[3]:
        out[3] = cross(dipole_b, mv(R_bi, b_i))
    return out
