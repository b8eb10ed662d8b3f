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

from dataclasses import dataclass

import numpy as np

from citlalli.errors import check_range, check_vector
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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (``np.cross`` costs ~10 us of axis handling per call)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def gravity_gradient_torque(inertia_b: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Gravity-gradient torque (N m, ``b``) for geocentric position ``r_b`` (m, ``b`` axes)."""
    r = float(np.linalg.norm(r_b))
    u = r_b / r
    return 3.0 * MU_EARTH_M3_S2 / r**3 * _cross(u, inertia_b @ u)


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
        self.inertia_b = np.asarray(inertia_b, dtype=float)
        self.normals, self.areas, centres = box_faces(bus_size_m)
        self.arms = centres + np.asarray(config.cp_offset_m) - np.asarray(com_b)
        self.arms_x_normals = np.cross(self.arms, self.normals)
        self.dipole_b = np.asarray(config.residual_dipole_a_m2, dtype=float)
        self.last = {}

    def aerodynamic(self, v_rel_b: np.ndarray, density: float) -> np.ndarray:
        speed = float(np.linalg.norm(v_rel_b))
        if speed == 0.0 or density == 0.0:
            return np.zeros(3)
        v_hat = v_rel_b / speed
        cos = np.maximum(self.normals @ v_hat, 0.0)
        # Every face force is along v_hat: sum the lever arms first.
        k = -0.5 * density * self.config.drag_coefficient * speed**2 * self.areas * cos
        return _cross(k @ self.arms, v_hat)

    def solar_pressure(self, sun_b: np.ndarray, illumination: float) -> np.ndarray:
        d = float(np.linalg.norm(sun_b))
        if illumination <= 0.0:
            return np.zeros(3)
        s = sun_b / d
        p = SOLAR_PRESSURE_1AU_N_M2 * (AU_M / d) ** 2 * illumination
        cos = np.maximum(self.normals @ s, 0.0)
        rs, rd = self.config.specular_reflectivity, self.config.diffuse_reflectivity
        # F_f = a_f s + b_f n_f, so the torque is (sum a_f arm_f) x s + sum b_f (arm_f x n_f).
        pa = p * self.areas * cos
        a = -pa * (1.0 - rs)
        b = -pa * 2.0 * (rs * cos + rd / 3.0)
        return _cross(a @ self.arms, s) + b @ self.arms_x_normals

    def magnetic(self, b_b: np.ndarray) -> np.ndarray:
        return _cross(self.dipole_b, b_b)

    def torque_b(self, R_bi: np.ndarray, env: Environment) -> np.ndarray:
        """Total enabled torque (N m, ``b``) at attitude ``R_bi``; parts stay in ``self.last``."""
        c = self.config
        total = np.zeros(3)
        parts = {}
        if c.gravity_gradient:
            parts["gravity_gradient"] = gravity_gradient_torque(self.inertia_b, R_bi @ env.r_i)
        if c.aerodynamic:
            parts["aerodynamic"] = self.aerodynamic(R_bi @ env.v_rel_i, env.density_kg_m3)
        if c.solar_pressure:
            parts["solar_pressure"] = self.solar_pressure(R_bi @ env.sun_i, env.illumination)
        if c.magnetic:
            parts["magnetic"] = self.magnetic(R_bi @ env.b_i)
        for v in parts.values():
            total += v
        self.last = parts
        return total
