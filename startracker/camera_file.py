"""Camera files: a star camera (:class:`~citlalli.startracker.sensor.StarCameraConfig`) as TOML.

A camera fitted from its own sky photos (``citlalli camera fit``) is written here, and a
scenario (``[star_tracker] camera = "my-camera.toml"``) or ``citlalli render --camera`` reads
it back. Units are in the key names, as everywhere (``docs/conventions.md``)::

    name = "my-camera"
    preset = "narrow-10deg"      # optional: the preset it starts from (missing keys)

    [geometry]                   # pinhole intrinsics (px) and OpenCV's Brown-Conrady terms
    width = 1024
    height = 1024
    fx = 5851.6
    fy = 5851.6
    cx = 511.5                   # (u, v) of the principal point: origin at the centre of the
    cy = 511.5                   # top-left pixel
    distortion = [0.0, 0.0, 0.0, 0.0, 0.0]   # k1, k2, p1, p2, k3

    [sensor]                     # SensorConfig: pixel_pitch_um, quantum_efficiency,
                                 # full_well_e, read_noise_e, dark_current_e_per_s, dsnu_e_per_s,
                                 # hot_pixel_fraction, hot_pixel_dark_e_per_s, prnu,
                                 # gain_e_per_dn, black_level_dn, adc_bits, colour_term
    [optics]                     # OpticsConfig: aperture_mm, throughput, psf_sigma_px,
                                 # exposure_s, sky_mag_per_arcsec2, vignetting = [c1, c2, c3],
                                 # sky_gradient = [gu, gv], sky_e_per_px_s, zero_point_e_per_s
    [optics.psf]                 # PsfShape: sigma_major_px, sigma_minor_px, angle_deg,
                                 # field_growth (absent: the round psf_sigma_px)
    [file]                       # ImageFileConfig: bit_depth, lsb_shift, colour, jpeg_quality
    [catalog]                    # source = "hipparcos" | "gaia", mag_limit, magnitude_band
    [fit]                        # what the fit found (uncertainties, residuals, photos):
                                 # kept as written, read by load_camera_fit, not by load_camera

A key that is absent takes the value of the preset named by ``preset`` (or of the default
camera, :class:`StarCameraConfig`); the optional values (``sky_e_per_px_s``,
``zero_point_e_per_s``, ``jpeg_quality``, ``[optics.psf]``) are absent when unset (TOML has no
null). Every value is checked as it is read: a wrong type, a value out of range or an unknown
key is a :class:`~citlalli.errors.ConfigError` naming the file, the dotted field and what is
allowed.

The camera holds its geometry as ``fov_deg``, ``fov_v_deg`` and ``principal_offset_px``;
:meth:`StarCameraConfig.from_intrinsics` converts the file's ``fx``, ``fy``, ``cx``, ``cy``,
which :meth:`StarCameraConfig.geometry` gives back to ~1e-12 px (exactly for a camera saved
from a config). Floats are written with ``repr``, which TOML reads back to the same double.
``[fit]`` is written as given (nested tables, arrays of tables, NumPy values), except that
TOML has no null: a ``None`` value is left out, and inside an array written as ``nan``. The
exclusion angles, read-out and frame rate are the scenario's, not the camera file's (a loaded
camera takes its preset's, or the defaults).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from citlalli.cache import write_atomic
from citlalli.errors import ConfigError
from citlalli.startracker.sensor import (
    CAMERA_CATALOG_BANDS,
    CAMERA_CATALOG_SOURCES,
    CAMERA_GAIA_MAG_LIMIT,
    STAR_CAMERA_PRESETS,
    ImageFileConfig,
    OpticsConfig,
    PsfShape,
    SensorConfig,
    StarCameraConfig,
)

#: Largest camera file read (bytes): a camera is a page of text (its [fit] a few more).
MAX_CAMERA_FILE_BYTES = 4 << 20
_TOP = ("name", "preset", "geometry", "sensor", "optics", "file", "catalog", "fit")
_GEOMETRY = {
    "width": int,
    "height": int,
    "fx": float,
    "fy": float,
    "cx": float,
    "cy": float,
    "distortion": (float, 5),
}
_VECTORS = {"vignetting": 3, "sky_gradient": 2}
_OPTIONAL = {"sky_e_per_px_s", "zero_point_e_per_s", "jpeg_quality"}


def _kind(cls) -> dict[str, Any]:
    """The key types of a config dataclass's fields (ints, floats, strings, vectors)."""
    out: dict[str, Any] = {}
    for f in fields(cls):
        t = str(f.type)
        if f.name == "psf":
            continue
        if f.name in _VECTORS:
            out[f.name] = (float, _VECTORS[f.name])
        elif t.startswith("int"):
            out[f.name] = int
        elif t.startswith("str"):
            out[f.name] = str
        else:
            out[f.name] = float
    return out


_SENSOR = _kind(SensorConfig)
_OPTICS = _kind(OpticsConfig)
_PSF = _kind(PsfShape)
_FILE = _kind(ImageFileConfig)
_CATALOG = {"source": str, "mag_limit": float, "magnitude_band": str}


def _check(where: str, key: str, value: Any, want: Any) -> Any:
    """``value`` as ``want`` (int, float, str or ``(float, n)``), or a ConfigError."""
    name = f"{where}.{key}"
    if want is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(name, value, "a whole number")
        return value
    if want is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(name, value, "a number")
        x = float(value)
        if not math.isfinite(x):
            raise ConfigError(name, value, "a finite number")
        return x
    if want is str:
        if not isinstance(value, str):
            raise ConfigError(name, value, "a string")
        return value
    n = want[1]
    if not isinstance(value, list) or len(value) != n:
        raise ConfigError(name, value, f"a list of {n} numbers")
    return tuple(_check(where, f"{key}[{k}]", v, float) for k, v in enumerate(value))


def _table(d: dict, where: str, spec: dict[str, Any], subtables: tuple[str, ...] = ()) -> dict:
    """The checked values of table ``d`` (its keys must be in ``spec`` or ``subtables``)."""
    if not isinstance(d, dict):
        raise ConfigError(where, d, "a table")
    out = {}
    for key, value in d.items():
        if key in subtables:
            continue
        if key not in spec:
            allowed = ", ".join([*spec, *subtables])
            raise ConfigError(f"{where}.{key}", value, f"one of the keys {allowed}")
        out[key] = _check(where, key, value, spec[key])
    return out


def _read(path: Path) -> dict:
    if path.is_dir():
        raise ConfigError("camera", str(path), "a .toml camera file (this is a folder)")
    if not path.is_file():
        raise ConfigError("camera", str(path), "an existing .toml camera file")
    try:
        size = path.stat().st_size
        if size > MAX_CAMERA_FILE_BYTES:
            raise ConfigError(
                "camera", str(path), f"a camera file of at most {MAX_CAMERA_FILE_BYTES >> 20} MiB"
            )
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError("camera", str(path), f"a readable file ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ConfigError("camera", str(path), "UTF-8 text, as TOML requires") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("camera", str(path), f"valid TOML ({exc})") from None


def parse_camera(d: dict, source: str = "<camera>") -> StarCameraConfig:
    """A camera from a camera file's table (as read from TOML); errors name ``source``."""
    try:
        return _parse(d)
    except ConfigError as exc:
        raise exc.with_source(source) from None


def _parse(d: dict) -> StarCameraConfig:
    if not isinstance(d, dict):
        raise ConfigError("camera", d, "a table")
    for key, value in d.items():
        if key not in _TOP:
            raise ConfigError(key, value, "one of the keys " + ", ".join(_TOP))
    name = _check("", "name", d["name"], str) if "name" in d else None
    if "preset" in d:
        preset = _check("", "preset", d["preset"], str)
        if preset not in STAR_CAMERA_PRESETS:
            raise ConfigError("preset", preset, "one of " + ", ".join(STAR_CAMERA_PRESETS))
        base = STAR_CAMERA_PRESETS[preset]
    else:
        base = StarCameraConfig()
    if name is None:
        raise ConfigError("name", None, "the camera's name (a string)")

    g0 = base.geometry()
    geo = _table(d.get("geometry", {}), "geometry", _GEOMETRY)
    width, height = geo.get("width", base.width), geo.get("height", base.height)
    for key, v in (("width", width), ("height", height)):
        if not 1 <= v <= 16384:
            raise ConfigError(f"geometry.{key}", v, "1-16384 px")
    fx, fy = geo.get("fx", g0.fx), geo.get("fy", g0.fy)
    for key, v in (("fx", fx), ("fy", fy)):
        if not 0.0 < v <= 1e7:
            raise ConfigError(f"geometry.{key}", v, "> 0 and <= 1e7 px")
    cx, cy = geo.get("cx", g0.cx), geo.get("cy", g0.cy)
    for key, v, size in (("cx", cx, width), ("cy", cy, height)):
        if not -size <= v <= 2 * size:
            raise ConfigError(f"geometry.{key}", v, f"{-size} to {2 * size} px")
    dist = geo.get("distortion", base.distortion)
    for k, v in enumerate(dist):
        if abs(v) > 100.0:
            raise ConfigError(f"geometry.distortion[{k}]", v, "-100 to 100")

    sensor = replace(base.sensor, **_table(d.get("sensor", {}), "sensor", _SENSOR))
    o = d.get("optics", {})
    opt = _table(o, "optics", _OPTICS, ("psf",))
    psf = base.optics.psf
    if isinstance(o, dict) and "psf" in o:
        p = _table(o["psf"], "optics.psf", _PSF)
        for key in ("sigma_major_px", "sigma_minor_px"):
            if key not in p:
                raise ConfigError(f"optics.psf.{key}", None, "a sigma (px): both are needed")
        psf = PsfShape(**p)
    if "psf_sigma_px" not in opt and psf is not None and "psf" in o:
        # the tracker's nominal round sigma: the ellipse's geometric mean
        opt["psf_sigma_px"] = math.sqrt(psf.sigma_major_px * psf.sigma_minor_px)
    optics = replace(base.optics, psf=psf, **opt)
    fil = _table(d.get("file", {}), "file", _FILE)
    file = replace(base.file, **fil)
    cat = _table(d.get("catalog", {}), "catalog", _CATALOG)
    source = cat.get("source", base.catalog_source)
    if source not in CAMERA_CATALOG_SOURCES:
        raise ConfigError("catalog.source", source, "one of " + ", ".join(CAMERA_CATALOG_SOURCES))
    bands = CAMERA_CATALOG_BANDS[source]
    band = cat.get("magnitude_band", base.magnitude_band if source == base.catalog_source else None)
    if band is None and len(bands) == 1:
        band = bands[0]
    if band not in bands:
        raise ConfigError(
            "catalog.magnitude_band", band, f"one of {', '.join(bands)} (the bands of {source})"
        )
    mag_limit = cat.get("mag_limit", base.render_mag_limit)
    hi = CAMERA_GAIA_MAG_LIMIT if source == "gaia" else 14.0
    if not -1.0 <= mag_limit <= hi:
        raise ConfigError("catalog.mag_limit", mag_limit, f"-1 to {hi:g} ({source})")
    if "fit" in d and not isinstance(d["fit"], dict):
        raise ConfigError("fit", d["fit"], "a table")
    return StarCameraConfig.from_intrinsics(
        width, height, fx, fy, cx, cy, dist,
        name=name, sensor=sensor, optics=optics, exclusion=base.exclusion,
        render_mag_limit=mag_limit, rate_hz=base.rate_hz, readout=base.readout, file=file,
        catalog_source=source, magnitude_band=band,
    )  # fmt: skip


def load_camera(path) -> StarCameraConfig:
    """The camera of a camera file (module docstring); its ``[fit]`` is not read (see
    :func:`load_camera_fit`)."""
    path = Path(path)
    return parse_camera(_read(path), str(path))


def load_camera_fit(path) -> dict:
    """The ``[fit]`` table of a camera file as written (``{}`` if it has none)."""
    path = Path(path)
    d = _read(path)
    fit = d.get("fit", {})
    if not isinstance(fit, dict):
        raise ConfigError("fit", fit, "a table", str(path))
    return fit


# writing ------------------------------------------------------------------------------------
def _value(v: Any, where: str) -> str:
    """One TOML value: a string, bool, int, float (``repr``: read back exactly) or array."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if v is None:  # TOML has no null: in an array, NaN (a missing value)
        return "nan"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a TOML basic string (JSON's escapes)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x, where) for x in v) + "]"
    if isinstance(v, dict):  # an inline table (inside an array)
        return "{" + ", ".join(f"{_key(k)} = {_value(x, where)}" for k, x in v.items()) + "}"
    raise ConfigError(where, v, "TOML values: strings, numbers, booleans, lists, tables")


def _key(k: str) -> str:
    k = str(k)
    if k and all(c.isalnum() or c in "_-" for c in k) and k.isascii():
        return k
    return json.dumps(k)


def _write_table(lines: list[str], name: str, table: dict) -> None:
    """``[name]`` with its values, then its sub-tables and arrays of tables."""
    table = {k: v for k, v in table.items() if v is not None}  # TOML has no null: left out
    plain = {k: v for k, v in table.items() if not _is_table(v) and not _is_table_array(v)}
    if plain or not table:
        lines.append(f"\n[{name}]")
        for k, v in plain.items():
            lines.append(f"{_key(k)} = {_value(v, f'{name}.{k}')}")
    for k, v in table.items():
        if _is_table(v):
            _write_table(lines, f"{name}.{_key(k)}", v)
        elif _is_table_array(v):
            for item in v:
                lines.append(f"\n[[{name}.{_key(k)}]]")
                for kk, vv in item.items():
                    if vv is not None:
                        lines.append(f"{_key(kk)} = {_value(vv, f'{name}.{k}.{kk}')}")


def _is_table(v) -> bool:
    return isinstance(v, dict)


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def camera_to_dict(config: StarCameraConfig, preset: str | None = None) -> dict:
    """The camera file's tables of ``config`` (every value written out)."""
    g = config.geometry()
    o = config.optics
    optics = {
        f.name: getattr(o, f.name)
        for f in fields(OpticsConfig)
        if f.name != "psf" and getattr(o, f.name) is not None
    }
    if o.psf is not None:
        optics["psf"] = {f.name: getattr(o.psf, f.name) for f in fields(PsfShape)}
    file = {
        f.name: getattr(config.file, f.name)
        for f in fields(ImageFileConfig)
        if getattr(config.file, f.name) is not None
    }
    d: dict[str, Any] = {"name": config.name}
    if preset is not None:
        d["preset"] = preset
    d["geometry"] = {
        "width": config.width, "height": config.height,
        "fx": g.fx, "fy": g.fy, "cx": g.cx, "cy": g.cy, "distortion": list(g.distortion),
    }  # fmt: skip
    d["sensor"] = {f.name: getattr(config.sensor, f.name) for f in fields(SensorConfig)}
    d["optics"] = optics
    d["file"] = file
    d["catalog"] = {
        "source": config.catalog_source,
        "mag_limit": config.render_mag_limit,
        "magnitude_band": config.magnitude_band,
    }
    return d


def camera_to_toml(config: StarCameraConfig, fit: dict | None = None, preset=None) -> str:
    """The text of the camera file of ``config`` (and its ``[fit]``)."""
    d = camera_to_dict(config, preset)
    lines = [
        "# A citlalli star camera (citlalli.startracker.camera_file); units in the key names.",
        f"name = {_value(d['name'], 'name')}",
    ]
    if "preset" in d:
        lines.append(f"preset = {_value(d['preset'], 'preset')}")
    for name in ("geometry", "sensor", "optics", "file", "catalog"):
        _write_table(lines, name, d[name])
    if fit:
        if not isinstance(fit, dict):
            raise ConfigError("fit", fit, "a dict (the [fit] table)")
        _write_table(lines, "fit", fit)
    return "\n".join(lines) + "\n"


def save_camera(
    path, config: StarCameraConfig, fit: dict | None = None, preset: str | None = None
) -> None:
    """Write ``config`` (and the fit's ``[fit]`` table) as a camera file, atomically: an
    earlier file is replaced whole or not at all. ``preset``: the preset it started from
    (recorded; every value is written anyway)."""
    path = Path(path)
    if path.suffix.lower() != ".toml":
        raise ConfigError("camera", str(path), "a file name ending in .toml")
    if preset is not None and preset not in STAR_CAMERA_PRESETS:
        raise ConfigError("preset", preset, "one of " + ", ".join(STAR_CAMERA_PRESETS))
    text = camera_to_toml(config, fit, preset)
    tomllib.loads(text)  # what is written reads back (a bad key in [fit] fails here)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"), suffix=".toml")
