"""A ``[[timeline]]`` entry's pointing-mode keys (``mode = "nadir"``, ``"sun"``,
``"target"``): checked against their ranges and made into the mode's dataclass of
:mod:`citlalli.scenarios.control.pointing` (whose fields and defaults they are); and a ``mode =
"rate"`` entry's ``rate_deg_s`` (:func:`check_rate_entry`).

Errors name the entry's field (``timeline[k].lat_deg``) and its allowed range; a key of one
mode in another's entry, or an inertial target (``ra_deg``, ``q_ib``) in a pointing entry, is
refused with the mode it belongs to.
"""

from __future__ import annotations

from citlalli.bounds import Range
from citlalli.errors import ConfigError, check_choice, check_range, check_vector
from citlalli.scenarios.control.pointing import (  # noqa: F401 - POINTING_MODES re-exported
    POINTING_MODES,
    SUN_CONSTRAINTS,
    NadirPointing,
    SunPointing,
    TargetPointing,
)

#: A pointing entry's parameters.
PointingParams = NadirPointing | SunPointing | TargetPointing
#: The TOML types of the pointing keys (:func:`citlalli.scenarios.tomlfile.take_table`).
POINTING_KEY_TYPES: dict[str, type] = {
    "primary_axis_b": list,
    "secondary_axis_b": list,
    "constraint": str,
    "lat_deg": float,
    "lon_deg": float,
    "alt_m": float,
    "min_elevation_deg": float,
    "dut1_s": float,
}
#: Which mode takes which key.
MODE_KEYS: dict[str, tuple[str, ...]] = {
    "nadir": ("primary_axis_b", "secondary_axis_b"),
    "sun": ("primary_axis_b", "secondary_axis_b", "constraint"),
    "target": (
        "lat_deg", "lon_deg", "alt_m", "min_elevation_deg", "primary_axis_b", "secondary_axis_b",
        "dut1_s",
    ),
}  # fmt: skip
#: The target's ranges (those :class:`~citlalli.scenarios.control.pointing.TargetPointing` checks).
RANGES: dict[str, Range] = {
    "lat_deg": Range(-90.0, 90.0),
    "lon_deg": Range(-180.0, 360.0),
    "alt_m": Range(-500.0, 9000.0),
    "min_elevation_deg": Range(-90.0, 90.0),
    "dut1_s": Range(-0.9, 0.9),
}


def _axes(e: dict, where: str) -> dict:
    out = {}
    for key in ("primary_axis_b", "secondary_axis_b"):
        if key in e:
            v = check_vector(f"{where}.{key}", e[key], 3)
            if not any(v):
                raise ConfigError(f"{where}.{key}", e[key], "a nonzero body axis [x, y, z]")
            out[key] = v
    p = out.get("primary_axis_b", (0.0, 0.0, 1.0))
    s = out.get("secondary_axis_b", (1.0, 0.0, 0.0))
    cx = (p[1] * s[2] - p[2] * s[1], p[2] * s[0] - p[0] * s[2], p[0] * s[1] - p[1] * s[0])
    n2 = sum(x * x for x in cx) / (sum(x * x for x in p) * sum(x * x for x in s))
    if n2 < 1e-12:
        raise ConfigError(
            f"{where}.secondary_axis_b", list(s), "a body axis not parallel to primary_axis_b"
        )
    return out


def check_pointing_entry(
    e: dict, mode: str, target, where: str, epoch_utc: str
) -> PointingParams | None:
    """The pointing parameters of the timeline entry ``e`` (a TOML table, its keys' types
    already checked) for ``mode``; None for the other modes (which take none of the keys)."""
    for key in POINTING_KEY_TYPES:
        if key in e and (mode not in POINTING_MODES or key not in MODE_KEYS[mode]):
            takers = " or ".join(f'"{m}"' for m in POINTING_MODES if key in MODE_KEYS[m])
            raise ConfigError(f"{where}.{key}", e[key], f"only with mode = {takers}")
    if mode not in POINTING_MODES:
        return None
    if target is not None:
        raise ConfigError(
            f"{where}.ra_deg/dec_deg", None, f'no inertial target with mode = "{mode}"'
        )
    kw: dict = _axes(e, where)
    if mode == "nadir":
        return NadirPointing(**kw)
    if mode == "sun":
        if "constraint" in e:
            kw["constraint"] = check_choice(f"{where}.constraint", e["constraint"], SUN_CONSTRAINTS)
        return SunPointing(**kw)
    for key in ("lat_deg", "lon_deg"):
        if key not in e:
            raise ConfigError(f"{where}.{key}", None, f'the site\'s {key} for mode = "target"')
    for key, rng in RANGES.items():
        if key in e:
            kw[key] = rng.check(f"{where}.{key}", e[key])
    return TargetPointing(epoch_utc=epoch_utc, **kw)


def check_rate_entry(e: dict, mode: str, target, where: str) -> tuple | None:
    """A timeline entry's ``rate_deg_s``: three body rates (deg/s, each within +-30) for, and
    only for, ``mode = "rate"`` (which takes no target)."""
    rate = e.get("rate_deg_s")
    if mode != "rate":
        if rate is not None:
            raise ConfigError(f"{where}.rate_deg_s", rate, 'only with mode = "rate"')
        return None
    if target is not None:
        raise ConfigError(f"{where}.ra_deg/dec_deg", None, 'no target with mode = "rate"')
    ok = isinstance(rate, list) and len(rate) == 3
    if not ok or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in rate):
        raise ConfigError(f"{where}.rate_deg_s", rate, "[x, y, z] body rates, deg/s")
    return tuple(check_range(f"{where}.rate_deg_s", float(x), -30.0, 30.0) for x in rate)
