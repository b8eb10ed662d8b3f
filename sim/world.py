"""The world loop: MuJoCo rigid-body dynamics of the CubeSat in its orbital environment.

MuJoCo integrates the bus and the wheel rotors with RK4 (the only one of its integrators that
keeps the total angular momentum over hours: Euler and implicitfast lose tens of per cent of
|H| in an hour). MuJoCo's world frame is the inertial frame ``i``. The orbit is propagated
outside MuJoCo (the bus stays near the origin): gravity and contacts are off, and each step
writes the sum of the disturbance torques into ``xfrc_applied`` of the bus (world axes; the
array persists across steps, so it is rewritten every step).

The slow environment (orbit position, Sun, Moon, geomagnetic field, density, shadow) is
recomputed every ``environment_dt_s``; the torques, which depend on the attitude, every step.

>>> world = World(WorldConfig())
>>> world.step(200)
>>> round(world.t, 6)
1.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numba import njit

from citlalli.errors import ConfigError, check_choice, check_range
from citlalli.sim.constants import OMEGA_EARTH_RAD_S, R_EARTH_M
from citlalli.sim.disturbances import DisturbanceConfig, Disturbances, Environment
from citlalli.sim.eclipse import SHADOW_MODELS, illumination
from citlalli.sim.environment import ATMOSPHERE, density_from_table, dipole_field_i
from citlalli.sim.ephemeris import moon_position_i, sun_position_i
from citlalli.sim.model import CubeSatConfig, CubeSatModel, build_model
from citlalli.sim.orbit import KeplerElements, KeplerOrbit, Orbit, TLEOrbit
from citlalli.sim.wheels import ReactionWheels
from citlalli.timeutil import gmst_rad, julian_date, parse_epoch


@dataclass(frozen=True)
class TLE:
    """A two-line element set."""

    line1: str
    line2: str


@dataclass(frozen=True)
class WorldConfig:
    """The world of one run."""

    epoch_utc: str = "2026-03-20T00:00:00Z"
    orbit: KeplerElements | TLE = field(default_factory=KeplerElements)
    spacecraft: CubeSatConfig = field(default_factory=CubeSatConfig)
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    environment_dt_s: float = 1.0
    shadow_model: str = "conical"
    #: Interval (s) at which the attitude-dependent disturbance torques are re-evaluated; 0:
    #: every physics step. They are held (``xfrc_applied``) in between.
    disturbance_dt_s: float = 0.0

    def __post_init__(self) -> None:
        parse_epoch(self.epoch_utc)
        check_range("world.environment_dt_s", self.environment_dt_s, 0.0, 600.0, lo_open=True)
        check_choice("world.shadow_model", self.shadow_model, SHADOW_MODELS)
        check_range("world.disturbance_dt_s", self.disturbance_dt_s, 0.0, 60.0)


@dataclass(frozen=True)
class WorldState:
    """A snapshot of the truth."""

    t: float
    q_ib: np.ndarray
    w_b: np.ndarray
    wheel_speeds_rad_s: np.ndarray


# Layout of an environment row (:func:`environment_row`): position, inertial velocity,
# velocity relative to the atmosphere, Sun and Moon relative to the spacecraft (m, m/s, ``i``),
# geomagnetic field (T), density (kg/m^3), illumination fraction.
ENV_R, ENV_V, ENV_VREL, ENV_SUN, ENV_MOON, ENV_B, ENV_DENSITY, ENV_ILLUM, ENV_SIZE = (
    0,
    3,
    6,
    9,
    12,
    15,
    18,
    19,
    20,
)


@njit(cache=True)
def environment_row(
    r: np.ndarray, v: np.ndarray, jd: float, atmosphere: np.ndarray, conical: bool
) -> np.ndarray:
    """The slow environment at geocentric position ``r`` and velocity ``v`` (``i``) at Julian
    date ``jd``, as one row (layout ``ENV_*``), in one compiled call (the closed loop takes one
    every simulated second)."""
    e = np.empty(ENV_SIZE)
    sun = sun_position_i(jd)
    e[ENV_R : ENV_R + 3] = r
    e[ENV_V : ENV_V + 3] = v
    e[ENV_VREL] = v[0] + OMEGA_EARTH_RAD_S * r[1]  # v - (Omega z) x r
    e[ENV_VREL + 1] = v[1] - OMEGA_EARTH_RAD_S * r[0]
    e[ENV_VREL + 2] = v[2]
    e[ENV_SUN : ENV_SUN + 3] = sun - r
    e[ENV_MOON : ENV_MOON + 3] = moon_position_i(jd) - r
    e[ENV_B : ENV_B + 3] = dipole_field_i(r, gmst_rad(jd))
    rn = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    e[ENV_DENSITY] = density_from_table(rn - R_EARTH_M, atmosphere)
    e[ENV_ILLUM] = illumination(r, sun, conical)
    return e


class World:
    """The simulated spacecraft and its environment.

    Parameters
    ----------
    config
        Epoch, orbit, spacecraft, disturbances.
    q_ib
        Initial attitude (scalar-first, body to inertial).
    w_b
        Initial body rate, rad/s, ``b`` axes.
    wheel_speeds_rad_s
        Initial rotor rates relative to the bus.
    """

    def __init__(
        self,
        config: WorldConfig | None = None,
        q_ib=(1.0, 0.0, 0.0, 0.0),
        w_b=(0.0, 0.0, 0.0),
        wheel_speeds_rad_s=None,
        cubesat: CubeSatModel | None = None,
    ):
        self.config = config = config or WorldConfig()
        self.sc = cubesat or build_model(config.spacecraft)
        self.model = self.sc.model
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self.jd0 = julian_date(config.epoch_utc)
        if isinstance(config.orbit, TLE):
            self.orbit: Orbit = TLEOrbit(config.orbit.line1, config.orbit.line2, config.epoch_utc)
        else:
            self.orbit = KeplerOrbit(config.orbit)
        self.wheels = ReactionWheels(
            self.model, self.data, config.spacecraft.wheel, self.sc.wheel_names
        )
        self.disturbances = Disturbances(
            config.disturbances, self.sc.inertia_b, self.sc.com_b, config.spacecraft.bus_size_m
        )
        self.bus_id = self.sc.bus_id
        self.qpos_adr = int(self.model.jnt_qposadr[self.model.joint("bus_free").id])
        self.qvel_adr = int(self.model.jnt_dofadr[self.model.joint("bus_free").id])
        self._gyro_adr = int(self.model.sensor_adr[self.model.sensor("imu_gyro").id])
        self._accel_adr = int(self.model.sensor_adr[self.model.sensor("imu_accel").id])
        self._R = np.zeros(9)
        self.torque_b = np.zeros(3)
        #: An extra torque (N m, frame ``i``) applied on top of the disturbances, e.g. a test
        #: load or a thruster fault.
        self.extra_torque_i = np.zeros(3)
        self.set_state(q_ib, w_b, wheel_speeds_rad_s)

    # state --------------------------------------------------------------------------------
    def set_state(self, q_ib, w_b, wheel_speeds_rad_s=None) -> None:
        """Reset the attitude, rate and rotor speeds (time is kept)."""
        q = np.asarray(q_ib, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) == 0:
            raise ConfigError(
                "initial.q_ib", list(q_ib), "4 finite numbers [w, x, y, z], not all zero"
            )
        w = np.asarray(w_b, dtype=float)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise ConfigError("initial.w_b", list(w_b), "3 finite numbers (rad/s)")
        self.data.qpos[self.qpos_adr + 3 : self.qpos_adr + 7] = q / np.linalg.norm(q)
        self.data.qvel[self.qvel_adr + 3 : self.qvel_adr + 6] = w
        if wheel_speeds_rad_s is not None:
            s = np.asarray(wheel_speeds_rad_s, dtype=float)
            if s.shape != (self.wheels.n,):
                raise ConfigError(
                    "initial.wheel_speeds", list(s), f"{self.wheels.n} numbers (rad/s)"
                )
            self.data.qvel[self.wheels.dof_ids] = s
        mujoco.mj_forward(self.model, self.data)
        self._next_env_t = self.t
        self._next_dist_t = self.t
        self._torque_i = np.zeros(3)
        self._update_environment()

    @property
    def t(self) -> float:
        """Simulation time since the epoch, s."""
        return float(self.data.time)

    @property
    def jd(self) -> float:
        return self.jd0 + self.t / 86400.0

    @property
    def q_ib(self) -> np.ndarray:
        return self.data.qpos[self.qpos_adr + 3 : self.qpos_adr + 7].copy()

    @property
    def w_b(self) -> np.ndarray:
        return self.data.qvel[self.qvel_adr + 3 : self.qvel_adr + 6].copy()

    def R_ib(self) -> np.ndarray:
        mujoco.mju_quat2Mat(self._R, self.data.qpos[self.qpos_adr + 3 : self.qpos_adr + 7])
        return self._R.reshape(3, 3).copy()

    def state(self) -> WorldState:
        return WorldState(self.t, self.q_ib, self.w_b, self.wheels.speeds_rad_s)

    def gyro_truth_g(self) -> np.ndarray:
        """True angular rate of the IMU frame ``g`` (MuJoCo gyro sensor), rad/s."""
        return self.data.sensordata[self._gyro_adr : self._gyro_adr + 3].copy()

    def specific_force_g(self) -> np.ndarray:
        """True specific force at the IMU site (MuJoCo accelerometer sensor), m/s^2."""
        return self.data.sensordata[self._accel_adr : self._accel_adr + 3].copy()

    def angular_momentum_i(self) -> np.ndarray:
        """Total angular momentum of bus + rotors about the system centre of mass, ``i``, N m s."""
        # mj_step leaves positions from the start of the step: bring them to the current state.
        mujoco.mj_forward(self.model, self.data)
        mujoco.mj_subtreeVel(self.model, self.data)
        return self.data.subtree_angmom[self.bus_id].copy()

    # environment --------------------------------------------------------------------------
    def _update_environment(self) -> None:
        r, v = self.orbit.state_i(self.t)
        e = environment_row(r, v, self.jd, ATMOSPHERE, self.config.shadow_model == "conical")
        self.set_environment(e)
        self._next_env_t += self.config.environment_dt_s

    def set_environment(self, e: np.ndarray) -> None:
        """Take an :func:`environment_row`."""
        self.env = Environment(
            r_i=e[ENV_R : ENV_R + 3].copy(),
            v_rel_i=e[ENV_VREL : ENV_VREL + 3].copy(),
            sun_i=e[ENV_SUN : ENV_SUN + 3].copy(),
            b_i=e[ENV_B : ENV_B + 3].copy(),
            density_kg_m3=float(e[ENV_DENSITY]),
            illumination=float(e[ENV_ILLUM]),
        )
        self.moon_i = e[ENV_MOON : ENV_MOON + 3] + self.env.r_i
        self.v_i = e[ENV_V : ENV_V + 3].copy()

    # stepping -----------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps of ``dt`` seconds.

        Steps between two events (environment update, disturbance update) run in one MuJoCo
        call (``mj_step(..., nstep=k)``) when no rotor can reach its speed limit within them
        (the limiter, a drive behaviour, is otherwise re-applied every step); the wheels'
        Coulomb torques are re-evaluated with the disturbance torques and held as they are.
        """
        xfrc = self.data.xfrc_applied[self.bus_id]
        dt = self.dt
        w = self.wheels
        # Fastest a rotor speed can change: full torque on the rotor inertia.
        accel = w.config.max_torque_n_m / w.config.inertia_kg_m2
        vmax = w.config.max_speed_rad_s
        left = n
        while left > 0:
            t = self.t
            if t >= self._next_env_t - 1e-9:
                self._update_environment()
            if t >= self._next_dist_t - 1e-9:
                r_ib = self.R_ib()
                self.torque_b = self.disturbances.torque_b(r_ib.T, self.env)
                self._torque_i = r_ib @ self.torque_b
                self._next_dist_t = t + self.config.disturbance_dt_s
                w.apply_friction()
            xfrc[3:6] = self._torque_i + self.extra_torque_i
            w.limit_speed()
            # Steps until the next event.
            k = min(left, max(1, int((self._next_env_t - t) / dt + 1e-6)))
            if self.config.disturbance_dt_s > 0:
                k = min(k, max(1, int((self._next_dist_t - t) / dt + 1e-6)))
            else:
                k = 1
            if k > 1 and np.abs(self.data.qvel[w.dof_ids]).max() + accel * k * dt >= vmax:
                k = 1
            mujoco.mj_step(self.model, self.data, nstep=k)
            left -= k

    def run_for(self, duration_s: float) -> None:
        self.step(int(round(duration_s / self.dt)))
