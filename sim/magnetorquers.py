"""Magnetorquers: body-fixed coils whose magnetic dipole turns in the geomagnetic field.

A set of ``n >= 3`` coils along body unit vectors ``a_k`` (the columns of ``A``, 3 x n) makes
the dipole ``m_b = A c + m_res_b`` (A m^2, ``b``) from the coil dipoles ``c`` (A m^2) and an
optional residual dipole of the bus's own currents. The torque on the bus is

    tau_b = m_b x B_b,    B_b = R_bi B_i

(Wertz, *Spacecraft Attitude Determination and Control*, 1978, sec. 19.2; Markley & Crassidis,
*Fundamentals of Spacecraft Attitude Determination and Control*, 2014, sec. 7.5), with
``B_i`` the field of the world's environment row (``ENV_B`` of :mod:`citlalli.sim.world`,
tesla, frame ``i``).

A commanded body dipole ``m_cmd_b`` becomes coil commands by the pseudo-inverse,
``c = A^+ m_cmd_b``; each coil is clipped at its own limit ``max_dipole_am2[k]`` (the driver's
current limit: the direction of the total dipole is not kept, as on the hardware) and then
quantized to the driver's step ``quantization_am2`` (round to nearest, as a DAC or a PWM duty
count does; 0: none). The dipole is held in body axes over a control period (the driver holds
its current); the world applies ``(R_ib m_b) x B_i`` at every physics step
(:func:`citlalli.sim.world.physics_step`), so the torque turns with the attitude within the
period.

:func:`coil_dipole` and :func:`dipole_torque` are compiled (the closed loop calls them);
``tests/test_magnetorquers.py`` holds them to NumPy's statement of the same arithmetic.

>>> mt = Magnetorquers(MagnetorquerConfig())
>>> [float(x) for x in mt.dipole_b([0.5, 0.0, 0.0])]
[0.2, 0.0, 0.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citlalli.bounds import bounded, check_bounds
from citlalli.errors import ConfigError, check_finite_fields
from citlalli.jit import njit

#: The default coils: one along each body axis.
ORTHOGONAL_AXES = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class MagnetorquerConfig:
    """The coils (``[magnetorquers]`` in a scenario).

    Attributes
    ----------
    axes_b
        Each coil's dipole axis, a body-frame unit vector (at least 3 spanning the body).
    max_dipole_am2
        Each coil's dipole limit, A m^2 (a 3U CubeSat's torque rods: ~0.1-0.4).
    quantization_am2
        The driver's dipole step, A m^2 (0: continuous).
    residual_dipole_am2
        The bus's own residual dipole, A m^2, ``b`` (added to the coils' whenever the loop runs).
    """

    axes_b: tuple[tuple[float, float, float], ...] = ORTHOGONAL_AXES
    max_dipole_am2: tuple[float, ...] = bounded((0.2, 0.2, 0.2), 0.0, 100.0, lo_open=True)
    quantization_am2: float = bounded(0.0, 0.0, 1.0)
    residual_dipole_am2: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), -10.0, 10.0)

    def __post_init__(self) -> None:
        check_finite_fields(self, "magnetorquers")
        check_bounds(self, "magnetorquers")
        try:
            axes = np.asarray(self.axes_b, float)
        except (TypeError, ValueError):
            axes = np.zeros(0)
        if axes.ndim != 2 or axes.shape[1] != 3 or axes.shape[0] < 3:
            raise ConfigError(
                "magnetorquers.axes_b", list(self.axes_b), "3 or more body vectors [x, y, z]"
            )
        for k, a in enumerate(axes):
            if abs(np.linalg.norm(a) - 1.0) > 1e-6:
                raise ConfigError(f"magnetorquers.axes_b[{k}]", a.tolist(), "a unit vector")
        if np.linalg.matrix_rank(axes, tol=1e-6) < 3:
            raise ConfigError(
                "magnetorquers.axes_b", axes.tolist(), "axes spanning the three body axes"
            )
        if len(self.max_dipole_am2) != axes.shape[0]:
            raise ConfigError(
                "magnetorquers.max_dipole_am2", list(self.max_dipole_am2),
                f"one limit per coil ({axes.shape[0]} numbers, each > 0 and <= 100 A m^2)",
            )  # fmt: skip
        if len(self.residual_dipole_am2) != 3:
            raise ConfigError(
                "magnetorquers.residual_dipole_am2", list(self.residual_dipole_am2),
                "3 numbers [x, y, z] (A m^2, body)",
            )  # fmt: skip


#: Layout of :meth:`Magnetorquers.params` (``mp``): the quantization step, the residual dipole
#: (3), then per coil its axis (3) and limit.
MP_QUANT, MP_RESIDUAL, MP_COILS = 0, 1, 4


class Magnetorquers:
    """The coils of a :class:`MagnetorquerConfig` (module docstring).

    Parameters
    ----------
    config
        The coils, their limits, quantization and residual dipole.
    """

    def __init__(self, config: MagnetorquerConfig):
        self.config = config
        #: The coil axes as columns (3 x n, ``b``) and their pseudo-inverse (n x 3).
        self.A = np.ascontiguousarray(np.asarray(config.axes_b, float).T)
        self.A_pinv = np.ascontiguousarray(np.linalg.pinv(self.A))
        self.max_dipole_am2 = np.asarray(config.max_dipole_am2, float)
        self.quantization_am2 = float(config.quantization_am2)
        self.residual_b = np.asarray(config.residual_dipole_am2, float)

    def dipole_b(self, m_cmd_b) -> np.ndarray:
        """The dipole (A m^2, ``b``) the coils make for the command ``m_cmd_b``."""
        return coil_dipole(
            np.asarray(m_cmd_b, float), self.A, self.A_pinv, self.max_dipole_am2,
            self.quantization_am2, self.residual_b,
        )  # fmt: skip

    def kernel_args(self) -> tuple:
        """The arguments of :func:`coil_dipole` after the command."""
        return (self.A, self.A_pinv, self.max_dipole_am2, self.quantization_am2, self.residual_b)


@njit(cache=True)
def coil_dipole(m_cmd_b, A, A_pinv, max_dipole, quant, residual_b) -> np.ndarray:
    """The body dipole (A m^2) of the coils ``A`` (3 x n) for the command ``m_cmd_b``: coil
    commands ``A^+ m_cmd_b``, each clipped at its limit, quantized to ``quant`` (0: none), summed
    along the axes, plus ``residual_b`` (module docstring)."""
    n = A.shape[1]
    m = np.empty(3)
    for i in range(3):
        m[i] = residual_b[i]
    for k in range(n):
        c = 0.0
        for j in range(3):
            c += A_pinv[k, j] * m_cmd_b[j]
        c = min(max(c, -max_dipole[k]), max_dipole[k])
        if quant > 0.0:
            c = quant * math.floor(c / quant + 0.5)
            if abs(c) > max_dipole[k]:  # a limit that is not a whole number of steps
                c = math.copysign(quant * math.floor(max_dipole[k] / quant), c)
        for i in range(3):
            m[i] += A[i, k] * c
    return m


@njit(cache=True)
def dipole_torque(m: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``m x b``: the torque (N m) of the dipole ``m`` (A m^2) in the field ``b`` (T), both in
    one frame and the torque in it."""
    out = np.empty(3)
    out[0] = m[1] * b[2] - m[2] * b[1]
    out[1] = m[2] * b[0] - m[0] * b[2]
    out[2] = m[0] * b[1] - m[1] * b[0]
    return out
