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
friction (relative). ``head_misalignment_arcsec`` (camera axes) is the true mount of each
star-tracker head after the first against its nominal one, drawn per head from its own stream
(:func:`draw_heads`): the heads' relative mount errors. Run ``k`` of a campaign has seed
``base seed + k``; its draws come from that seed's ``dispersions`` stream, so any run can be
replayed alone from its seed.

The camera's parameters disperse the *true* camera the renderer draws from, around the
scenario's camera (a preset or a fitted camera file, ``[star_tracker] camera = "x.toml"``);
the tracker keeps the nominal values (its centroider's PSF sigma and gain, its calibration),
as a tracker flying a ground-calibrated camera does. :func:`disperse_camera` applies them:

* ``focal_length_rel``: ``fx`` (and ``fy`` of a camera with its own ``fov_v_deg``) times
  ``1 + x``; ``distortion_k1``: added to the camera's k1 (a preset's is 0).
* ``zero_point_rel``: the photometric zero point (e-/s of a magnitude-0 star) times ``1 + x``
  (the lens' throughput and QE as built; a sky given in mag/arcsec^2 follows it).
* ``psf_sigma_rel``: every PSF sigma (the round one, an elliptical :class:`PsfShape`'s and
  its halo's) times ``1 + x`` (focus as built).
* ``vignetting_c1``: added to the relative illumination's ``c1`` (the ``rn^2`` term).
* ``read_noise_rel``, ``gain_rel``, ``dark_current_rel``: the detector's read noise, conversion
  gain (e-/DN) and mean dark current times ``1 + x`` (part-to-part spread of a detector lot).

A draw that leaves a parameter's allowed range (a sigma below 0.1 px, an illumination that
reaches 0) fails that run with the parameter named.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from citlalli.errors import ConfigError, check_choice, check_range
from citlalli.startracker.sensor import StarCameraConfig

#: name -> (number of values, allowed absolute range of a draw's parameters)
PARAMETERS: dict[str, tuple[int, float]] = {
    "initial_attitude_deg": (1, 180.0),
    "initial_rate_deg_s": (3, 30.0),
    "gyro_bias_deg_per_h": (3, 36000.0),
    "gyro_scale_ppm": (3, 1e5),
    "imu_misalignment_mrad": (3, 100.0),
    "camera_misalignment_arcsec": (3, 3600.0),
    "head_misalignment_arcsec": (3, 3600.0),
    "inertia_rel": (3, 10.0),
    "com_offset_mm": (3, 50.0),
    "focal_length_rel": (1, 0.5),
    "distortion_k1": (1, 1.0),
    "zero_point_rel": (1, 0.9),
    "psf_sigma_rel": (1, 0.9),
    "vignetting_c1": (1, 2.0),
    "read_noise_rel": (1, 0.9),
    "gain_rel": (1, 0.9),
    "dark_current_rel": (1, 10.0),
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
        if d.name not in HEAD_PARAMETERS:
            values[d.name] = d.draw(rng)
    # The random axis of the attitude dispersion.
    if "initial_attitude_deg" in values:
        axis = rng.standard_normal(3)
        values["initial_attitude_axis"] = axis / np.linalg.norm(axis)
    return values


#: The dispersions drawn per star-tracker head after the first (:func:`draw_heads`), not by
#: :func:`draw`.
HEAD_PARAMETERS = ("head_misalignment_arcsec",)


def draw_heads(dispersions, streams) -> dict[str, np.ndarray]:
    """The heads' draws (:data:`HEAD_PARAMETERS`): one row per head after the first, each from
    its own generator in ``streams`` (so a head added leaves the others' draws as they were)."""
    return {
        d.name: np.array([d.draw(rng) for rng in streams]).reshape(-1, len(d.a))
        for d in dispersions
        if d.name in HEAD_PARAMETERS
    }


#: The dispersions of the true camera (:func:`disperse_camera`).
CAMERA_PARAMETERS = (
    "focal_length_rel",
    "distortion_k1",
    "zero_point_rel",
    "psf_sigma_rel",
    "vignetting_c1",
    "read_noise_rel",
    "gain_rel",
    "dark_current_rel",
)


def disperse_camera(cam: StarCameraConfig, values: dict[str, np.ndarray]) -> StarCameraConfig:
    """The true camera of a run: ``cam`` with the drawn camera dispersions applied (module
    docstring); ``cam`` itself when the run draws none. A draw out of a field's range is a
    :class:`ConfigError` naming the dispersion."""
    drawn = {k: float(values[k][0]) for k in CAMERA_PARAMETERS if k in values}
    if not drawn:
        return cam
    try:
        return _disperse_camera(cam, drawn)
    except ConfigError as exc:
        names = ", ".join(f"dispersions.{k}" for k in drawn)
        raise ConfigError(
            f"{names} -> {exc.field}", exc.value, f"draws that keep it {exc.allowed}"
        ) from None


def _disperse_camera(cam: StarCameraConfig, d: dict[str, float]) -> StarCameraConfig:
    true_cam = cam
    if "focal_length_rel" in d or "distortion_k1" in d:
        g0 = cam.geometry()
        scale = 1.0 + d.get("focal_length_rel", 0.0)
        fx = g0.fx * scale
        k1 = cam.distortion[0] + d.get("distortion_k1", 0.0)
        changes = {}
        if cam.fov_v_deg is not None:
            changes["fov_v_deg"] = math.degrees(2 * math.atan(cam.height / 2 / (g0.fy * scale)))
        true_cam = replace(
            cam,
            fov_deg=math.degrees(2 * math.atan(cam.width / 2 / fx)),
            distortion=(k1, *cam.distortion[1:]),
            **changes,
        )
    o, s = true_cam.optics, true_cam.sensor
    if "zero_point_rel" in d:
        zp = true_cam.electrons(0.0) / o.exposure_s
        o = replace(o, zero_point_e_per_s=zp * (1.0 + d["zero_point_rel"]))
    if "psf_sigma_rel" in d:
        f = 1.0 + d["psf_sigma_rel"]
        psf = o.psf
        if psf is not None:
            extra = {"halo_sigma_px": psf.halo_sigma_px * f} if psf.halo_fraction else {}
            psf = replace(psf, sigma_major_px=psf.sigma_major_px * f,
                          sigma_minor_px=psf.sigma_minor_px * f, **extra)  # fmt: skip
        o = replace(o, psf_sigma_px=o.psf_sigma_px * f, psf=psf)
    if "vignetting_c1" in d:
        c1, c2, c3 = o.vignetting
        o = replace(o, vignetting=(c1 + d["vignetting_c1"], c2, c3))
    sensor = {}
    for key, name in (
        ("read_noise_rel", "read_noise_e"),
        ("gain_rel", "gain_e_per_dn"),
        ("dark_current_rel", "dark_current_e_per_s"),
    ):
        if key in d:
            sensor[name] = getattr(s, name) * (1.0 + d[key])
    if sensor:
        s = replace(s, **sensor)
    if o is not true_cam.optics or s is not true_cam.sensor:
        true_cam = replace(true_cam, optics=o, sensor=s)
    return true_cam
