"""Dispersions: the parameters a Monte Carlo campaign varies, declared in the scenario TOML.

::

    [dispersions.initial_attitude_deg]   # angle of a rotation about a random axis
    dist = "uniform"
    low = 0.0
    high = 5.0

    [dispersions.initial_rate_deg_s]     # per axis
    dist = "normal"
    sigma = [0.02, 0.02, 0.02]

Each entry has ``dist = "normal"`` (``mean`` default 0, ``sigma``) or ``"uniform"`` (``low``,
``high``); ``mean``/``sigma``/``low``/``high`` are a number (the same for every axis) or a list
of 3 (per axis). The parameters (:data:`PARAMETERS`, units in their names): initial attitude and
rate, gyro bias (added to the turn-on bias) and scale factor, IMU and camera misalignment (the
true mount differs from the one the software assumes), bus inertia (relative, applied to the
bus's second moments of mass along its axes, so every draw is a physical body) and centre of mass,
true focal length and k1 of the camera (the tracker keeps its nominal calibration), wheel
friction (relative). Run ``k`` of a campaign has seed ``base seed + k``; its draws come from that
seed's ``dispersions`` stream, so any run can be replayed alone from its seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from citlalli.errors import ConfigError, check_choice, check_range

#: name -> (number of values, allowed absolute range of a draw's parameters)
PARAMETERS: dict[str, tuple[int, float]] = {
    "initial_attitude_deg": (1, 180.0),
    "initial_rate_deg_s": (3, 30.0),
    "gyro_bias_deg_per_h": (3, 36000.0),
    "gyro_scale_ppm": (3, 1e5),
    "imu_misalignment_mrad": (3, 100.0),
    "camera_misalignment_arcsec": (3, 3600.0),
    "inertia_rel": (3, 10.0),
    "com_offset_mm": (3, 50.0),
    "focal_length_rel": (1, 0.5),
    "distortion_k1": (1, 1.0),
    "wheel_friction_rel": (1, 10.0),
}
DISTS = ("normal", "uniform")


@dataclass(frozen=True)
class Dispersion:
    name: str
    dist: str
    a: np.ndarray  # mean (normal) or low (uniform), per value
    b: np.ndarray  # sigma (normal) or high (uniform), per value

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        if self.dist == "normal":
            return self.a + self.b * rng.standard_normal(len(self.a))
        return rng.uniform(self.a, self.b)


def _values(where: str, value, n: int, limit: float) -> np.ndarray:
    if isinstance(value, bool):
        raise ConfigError(where, value, "a number or a list of numbers")
    if isinstance(value, int | float):
        arr = np.full(n, float(value))
    elif (
        isinstance(value, list)
        and len(value) == n
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        arr = np.asarray(value, dtype=float)
    else:
        raise ConfigError(where, value, f"a number or a list of {n} numbers")
    for k, v in enumerate(arr):
        check_range(f"{where}[{k}]" if n > 1 else where, v, -limit, limit)
    return arr


def parse_dispersions(table: dict) -> tuple[Dispersion, ...]:
    """Validate the ``[dispersions]`` table."""
    if not isinstance(table, dict):
        raise ConfigError("dispersions", table, "a table of parameters")
    out = []
    for name, spec in table.items():
        where = f"dispersions.{name}"
        if name not in PARAMETERS:
            raise ConfigError(where, spec, "one of the parameters " + ", ".join(PARAMETERS))
        if not isinstance(spec, dict):
            raise ConfigError(where, spec, "a table with dist and its parameters")
        n, limit = PARAMETERS[name]
        dist = check_choice(f"{where}.dist", spec.get("dist"), DISTS)
        allowed = {"dist", "mean", "sigma"} if dist == "normal" else {"dist", "low", "high"}
        for key in spec:
            if key not in allowed:
                raise ConfigError(
                    f"{where}.{key}", spec[key], "one of the keys " + ", ".join(sorted(allowed))
                )
        if dist == "normal":
            if "sigma" not in spec:
                raise ConfigError(f"{where}.sigma", None, "a standard deviation")
            a = _values(f"{where}.mean", spec.get("mean", 0.0), n, limit)
            b = _values(f"{where}.sigma", spec["sigma"], n, limit)
            if np.any(b < 0):
                raise ConfigError(f"{where}.sigma", spec["sigma"], ">= 0")
        else:
            if "low" not in spec or "high" not in spec:
                raise ConfigError(
                    f"{where}.low/high", None, "both bounds of the uniform distribution"
                )
            a = _values(f"{where}.low", spec["low"], n, limit)
            b = _values(f"{where}.high", spec["high"], n, limit)
            if np.any(b < a):
                raise ConfigError(f"{where}.high", spec["high"], f">= low ({spec['low']})")
        out.append(Dispersion(name, dist, a, b))
    return tuple(out)


def draw(dispersions, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One run's values, in the order the scenario declares them (reproducible per seed)."""
    values = {}
    for d in dispersions:
        values[d.name] = d.draw(rng)
    # The random axis of the attitude dispersion.
    if "initial_attitude_deg" in values:
        axis = rng.standard_normal(3)
        values["initial_attitude_axis"] = axis / np.linalg.norm(axis)
    return values
