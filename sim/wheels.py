"""Reaction wheels: motor torque limit, speed saturation, friction, tachometer, failures.

The rotors are MuJoCo bodies on hinge joints driven by motor actuators (``models/cubesat.xml``),
so the reaction torque on the bus and the gyroscopic coupling come from MuJoCo. This module
is the wheel *electronics*: it turns a commanded torque into the motor torque the drive can
deliver, and reads the tachometer.

* Torque limit: ``|tau| <= max_torque`` (the actuator's ``ctrlrange``).
* Speed saturation: at ``|Omega| >= max_speed`` a command that would spin the rotor faster is
  cut to zero (the drive's speed limiter).
* Friction: viscous ``c Omega`` is MuJoCo's joint ``damping``. Coulomb ``f sign(Omega)`` is a
  torque between rotor and bus (``qfrc_applied`` of the hinge, so the total angular momentum
  is untouched) held over each physics step, linear within ``|Omega| < Omega_s`` (the
  limit-cycle band of Basilisk's reaction-wheel model, which avoids chatter at zero speed):
  ``f sat(Omega / Omega_s)``. ``Omega_s`` is at least ``f dt / J``, so the held torque can
  stop a rotor within a step but never reverse it. Unlike MuJoCo's ``frictionloss``
  constraint, whose softness is tied to the step (its time constant is raised to ``2 dt``),
  this gives the same motion at a 0.1 s step as at 1 ms (tested). Spin-down follows
  ``J dOmega/dt = -c Omega - f sign(Omega)`` (tested against that ODE).
* Tachometer: the rotor rate, rounded to the tachometer's resolution.
* Failures: ``OFF`` (drive dead: no motor torque, the rotor coasts down on friction) and
  ``STUCK`` (bearing seizure: MuJoCo's ``frictionloss`` constraint of a large torque locks
  rotor to bus, its momentum goes into the bus).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from citlalli.errors import ConfigError, check_finite_fields, check_range
from citlalli.jit import njit

RPM = 2.0 * math.pi / 60.0
#: Coulomb friction (N m) of a seized bearing: stops a rotor at full speed in ~2 ms of
#: torque per mN m s and then holds it to the bus.
STUCK_FRICTION_N_M = 0.05


@dataclass(frozen=True)
class WheelConfig:
    """One reaction wheel (all wheels of a layout share it)."""

    inertia_kg_m2: float = 1.6e-5
    max_torque_n_m: float = 1.0e-3
    max_speed_rpm: float = 6000.0
    viscous_n_m_s_per_rad: float = 1.0e-8
    coulomb_n_m: float = 1.0e-5
    tacho_resolution_rpm: float = 0.1
    rotor_mass_kg: float = 0.06
    #: Half-width of the band around zero speed in which the Coulomb torque is linear, rad/s.
    stiction_band_rad_s: float = 0.5

    def __post_init__(self) -> None:
        check_finite_fields(self, "wheel")
        check_range("wheel.inertia_kg_m2", self.inertia_kg_m2, 0.0, None, lo_open=True)
        check_range("wheel.max_torque_n_m", self.max_torque_n_m, 0.0, None, lo_open=True)
        check_range("wheel.max_speed_rpm", self.max_speed_rpm, 0.0, None, lo_open=True)
        check_range("wheel.viscous_n_m_s_per_rad", self.viscous_n_m_s_per_rad, 0.0, None)
        check_range("wheel.coulomb_n_m", self.coulomb_n_m, 0.0, None)
        check_range("wheel.tacho_resolution_rpm", self.tacho_resolution_rpm, 0.0, None)
        check_range("wheel.rotor_mass_kg", self.rotor_mass_kg, 0.0, None, lo_open=True)
        check_range("wheel.stiction_band_rad_s", self.stiction_band_rad_s, 0.0, None, lo_open=True)

    @property
    def max_speed_rad_s(self) -> float:
        return self.max_speed_rpm * RPM

    @property
    def max_momentum_n_m_s(self) -> float:
        return self.inertia_kg_m2 * self.max_speed_rad_s


#: Wheel classes. "rw0.01": the 1 mN m / ~10 mN m s / 6000 rpm class of Rocket Lab (Sinclair)
#: RW-0.01; "rw0.003": the smaller 0.23 mN m / ~1.8 mN m s class of 1U-3U pico wheels
#: (e.g. CubeSpace CW0017). Friction values are assumptions of the order seen in
#: spin-down tests of such wheels.
WHEEL_PRESETS: dict[str, WheelConfig] = {
    "rw0.01": WheelConfig(),
    "rw0.003": WheelConfig(
        inertia_kg_m2=2.8e-6,
        max_torque_n_m=0.23e-3,
        max_speed_rpm=6000.0,
        coulomb_n_m=3e-6,
        viscous_n_m_s_per_rad=3e-9,
        rotor_mass_kg=0.03,
    ),
}


def wheel_preset(name: str, **overrides: float) -> WheelConfig:
    if name not in WHEEL_PRESETS:
        raise ConfigError("wheel.preset", name, "one of " + ", ".join(sorted(WHEEL_PRESETS)))
    return replace(WHEEL_PRESETS[name], **overrides)


class WheelFailure(enum.Enum):
    NONE = "none"
    OFF = "off"
    STUCK = "stuck"


class ReactionWheels:
    """Drive electronics of the wheels of a compiled model.

    Parameters
    ----------
    model, data
        The MuJoCo model and data (wheel joints and motor actuators named ``wheel_k``).
    config
        Wheel parameters (already written into the model by :func:`citlalli.sim.model.build_model`).
    names
        Wheel names in actuator order.
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, config: WheelConfig, names: list[str]
    ):
        self.model, self.data, self.config = model, data, config
        self.names = list(names)
        self.actuator_ids = np.array([model.actuator(n).id for n in names])
        joint_ids = [model.joint(n).id for n in names]
        self.dof_ids = np.array([model.jnt_dofadr[j] for j in joint_ids])
        self.qpos_ids = np.array([model.jnt_qposadr[j] for j in joint_ids])
        self.failures = [WheelFailure.NONE] * len(names)
        self.commanded_n_m = np.zeros(len(names))
        self.applied_n_m = np.zeros(len(names))
        #: 1 where the drive is dead (off or seized): no motor torque.
        self.failed = np.zeros(len(names))
        #: Coulomb torque per wheel (N m); 0 for a seized bearing (MuJoCo's constraint holds it).
        self.coulomb_n_m = np.full(len(names), config.coulomb_n_m)
        dt = float(model.opt.timestep)
        self.stiction_band_rad_s = max(
            config.stiction_band_rad_s, config.coulomb_n_m * dt / config.inertia_kg_m2
        )

    @property
    def n(self) -> int:
        return len(self.names)

    @property
    def speeds_rad_s(self) -> np.ndarray:
        """True rotor rates relative to the bus, rad/s."""
        return self.data.qvel[self.dof_ids].copy()

    @property
    def angles_rad(self) -> np.ndarray:
        """Rotor angles relative to the bus (hinge positions), rad."""
        return self.data.qpos[self.qpos_ids].copy()

    def tachometer_rad_s(self) -> np.ndarray:
        """Measured rotor rates, quantized to the tachometer resolution, rad/s."""
        lsb = self.config.tacho_resolution_rpm * RPM
        w = self.speeds_rad_s
        return np.round(w / lsb) * lsb if lsb > 0 else w

    def set_failure(self, wheel: int, failure: WheelFailure) -> None:
        """Inject (or clear) a failure of wheel index ``wheel``."""
        if not 0 <= wheel < self.n:
            raise ConfigError("fault.wheel", wheel, f"a wheel index 0..{self.n - 1}")
        self.failures[wheel] = failure
        dof = self.dof_ids[wheel]
        stuck = failure is WheelFailure.STUCK
        self.model.dof_frictionloss[dof] = STUCK_FRICTION_N_M if stuck else 0.0
        if stuck:  # a seized rotor is MuJoCo's friction-loss constraint: the solver must run
            self.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        self.coulomb_n_m[wheel] = 0.0 if stuck else self.config.coulomb_n_m
        self.failed[wheel] = float(failure is not WheelFailure.NONE)
        self.command(self.commanded_n_m)

    def apply_friction(self) -> None:
        """Write the Coulomb torques for the present rotor speeds into ``qfrc_applied`` (held
        until the next call; the world calls it before every MuJoCo call)."""
        self.data.qfrc_applied[self.dof_ids] = coulomb_torque(
            self.data.qvel[self.dof_ids], self.coulomb_n_m, self.stiction_band_rad_s
        )

    def limit_speed(self) -> None:
        """Re-apply the speed limiter (called every physics step by the world)."""
        speed = self.data.qvel[self.dof_ids]
        if np.any(np.abs(speed) >= self.config.max_speed_rad_s):
            self.command(self.commanded_n_m.copy())

    def command(self, torque_n_m: np.ndarray, compensate_friction: bool = False) -> np.ndarray:
        """Command motor torques (N m, on the rotors about their spin axes).

        With ``compensate_friction`` the drive adds its friction model (viscous + Coulomb at the
        tachometer speed) so the rotor's net torque is the one commanded, as a wheel drive's
        torque loop does. Returns the torques the drives apply after the torque limit, speed
        limiter and failures. The reaction on the bus is the opposite.
        """
        tau = np.asarray(torque_n_m, dtype=float)
        if tau.shape != (self.n,):
            raise ValueError(f"expected {self.n} wheel torques, got shape {tau.shape}")
        c = self.config
        cmd, out = drive_torque(
            tau,
            self.data.qvel[self.dof_ids],
            self.failed,
            compensate_friction,
            c.tacho_resolution_rpm * RPM,
            c.viscous_n_m_s_per_rad,
            c.coulomb_n_m,
            self.stiction_band_rad_s,
            c.max_torque_n_m,
            c.max_speed_rad_s,
        )
        # In place: the compiled closed loop holds these arrays.
        self.commanded_n_m[:] = cmd
        self.applied_n_m[:] = out
        self.data.ctrl[self.actuator_ids] = out
        return out


@njit(cache=True)
def coulomb_torque(speeds: np.ndarray, coulomb_n_m: np.ndarray, band_rad_s: float) -> np.ndarray:
    """Coulomb bearing torque on each rotor (N m): ``-f sat(Omega / Omega_s)``."""
    out = np.empty(speeds.shape[0])
    for k in range(speeds.shape[0]):
        out[k] = coulomb_one(speeds[k], coulomb_n_m[k], band_rad_s)
    return out


@njit(cache=True)
def coulomb_one(speed: float, coulomb_n_m: float, band_rad_s: float) -> float:
    """:func:`coulomb_torque` of one rotor."""
    x = speed / band_rad_s
    return -coulomb_n_m * (1.0 if x > 1.0 else (-1.0 if x < -1.0 else x))


@njit(cache=True)
def drive_torque(
    tau: np.ndarray,
    speeds: np.ndarray,
    failed: np.ndarray,
    compensate: bool,
    tacho_lsb_rad_s: float,
    viscous: float,
    coulomb: float,
    band_rad_s: float,
    max_torque: float,
    max_speed: float,
) -> tuple[np.ndarray, np.ndarray]:
    """What the drives do with commanded torques ``tau`` (N m): the friction feed-forward at
    the tachometer speed (if ``compensate``), the torque limit, the speed limiter, failures.
    Returns the command (with feed-forward) and the applied torques."""
    n = tau.shape[0]
    cmd = np.empty(n)
    out = np.empty(n)
    for k in range(n):
        c = tau[k]
        if compensate:
            w = speeds[k]
            if tacho_lsb_rad_s > 0.0:
                w = np.round(w / tacho_lsb_rad_s) * tacho_lsb_rad_s
            c += viscous * w - coulomb_one(w, coulomb, band_rad_s)
        cmd[k] = c
        o = min(max(c, -max_torque), max_torque)
        if abs(speeds[k]) >= max_speed and o * speeds[k] > 0.0:
            o = 0.0
        if failed[k] != 0.0:
            o = 0.0
        out[k] = o
    return cmd, out
