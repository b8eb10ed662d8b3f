"""Reaction wheels: motor torque limit, speed saturation, friction, tachometer, failures.

The rotors are MuJoCo bodies on hinge joints driven by motor actuators (``models/cubesat.xml``),
so the reaction torque on the bus and the gyroscopic coupling come from MuJoCo. This module
is the wheel *electronics*: it turns a commanded torque into the motor torque the drive can
deliver, and reads the tachometer.

* Torque limit: ``|tau| <= max_torque`` (the actuator's ``ctrlrange``).
* Speed saturation: at ``|Omega| >= max_speed`` a command that would spin the rotor faster is
  cut to zero (the drive's speed limiter).
* Friction: viscous ``c Omega`` and Coulomb ``f sign(Omega)`` bearing torques are MuJoCo's
  joint ``damping`` and ``frictionloss`` (the latter a constraint, so it also sticks at rest).
  Spin-down follows ``J dOmega/dt = -c Omega - f sign(Omega)`` (tested against that ODE).
* Tachometer: the rotor rate, rounded to the tachometer's resolution.
* Failures: ``OFF`` (drive dead: no motor torque, the rotor coasts down on friction) and
  ``STUCK`` (bearing seizure: a large Coulomb friction locks rotor to bus, its momentum goes
  into the bus).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from citlalli.errors import ConfigError, check_range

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

    def __post_init__(self) -> None:
        check_range("wheel.inertia_kg_m2", self.inertia_kg_m2, 0.0, None, lo_open=True)
        check_range("wheel.max_torque_n_m", self.max_torque_n_m, 0.0, None, lo_open=True)
        check_range("wheel.max_speed_rpm", self.max_speed_rpm, 0.0, None, lo_open=True)
        check_range("wheel.viscous_n_m_s_per_rad", self.viscous_n_m_s_per_rad, 0.0, None)
        check_range("wheel.coulomb_n_m", self.coulomb_n_m, 0.0, None)
        check_range("wheel.tacho_resolution_rpm", self.tacho_resolution_rpm, 0.0, None)
        check_range("wheel.rotor_mass_kg", self.rotor_mass_kg, 0.0, None, lo_open=True)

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
        self.model.dof_frictionloss[dof] = (
            STUCK_FRICTION_N_M if failure is WheelFailure.STUCK else self.config.coulomb_n_m
        )
        self.command(self.commanded_n_m)

    def limit_speed(self) -> None:
        """Re-apply the speed limiter (called every physics step by the world)."""
        speed = self.data.qvel[self.dof_ids]
        if np.any(np.abs(speed) >= self.config.max_speed_rad_s):
            self.command(self.commanded_n_m)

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
        if compensate_friction:
            w = self.tachometer_rad_s()
            c = self.config
            tau = tau + c.viscous_n_m_s_per_rad * w + c.coulomb_n_m * np.sign(w)
        self.commanded_n_m = tau.copy()
        lim = self.config.max_torque_n_m
        out = np.clip(tau, -lim, lim)
        speed = self.speeds_rad_s
        over = (np.abs(speed) >= self.config.max_speed_rad_s) & (np.sign(out) == np.sign(speed))
        out[over] = 0.0
        for k, f in enumerate(self.failures):
            if f is not WheelFailure.NONE:
                out[k] = 0.0
        self.applied_n_m = out
        self.data.ctrl[self.actuator_ids] = out
        return out
