"""A scenario's ``[environment]`` table: the geomagnetic field and atmosphere models and the
solar and geomagnetic activity (:class:`~citlalli.sim.environment.EnvironmentConfig`, whose
fields, defaults and ranges these are).

::

    [environment]
    magnetic_field = "igrf"    # or "dipole"
    atmosphere = "msis"        # or "exponential"
    f107 = 150.0               # sfu, 50 .. 400 (MSIS)
    f107a = 150.0              # sfu, 50 .. 400 (MSIS)
    ap = 15.0                  # 0 .. 400 (MSIS)

Errors name the field (``environment.f107``) and its allowed range or choices; with IGRF, a run
outside IGRF-14's 1900-2030 is refused naming ``epoch_utc``.
"""

from __future__ import annotations

from citlalli.bounds import check_table, toml_types
from citlalli.errors import check_choice
from citlalli.scenarios.tomlfile import take_table
from citlalli.sim.environment import ATMOSPHERES, MAGNETIC_FIELDS, EnvironmentConfig
from citlalli.sim.igrf import check_igrf_date
from citlalli.timeutil import julian_date


def parse_environment(table: dict, epoch_utc: str, duration_s: float) -> EnvironmentConfig:
    """``[environment]`` (a TOML table) of a scenario starting at ``epoch_utc`` and lasting
    ``duration_s`` s."""
    take_table(table, toml_types(EnvironmentConfig), "environment")
    check_table(table, EnvironmentConfig, "environment")
    if "magnetic_field" in table:
        check_choice("environment.magnetic_field", table["magnetic_field"], MAGNETIC_FIELDS)
    if "atmosphere" in table:
        check_choice("environment.atmosphere", table["atmosphere"], ATMOSPHERES)
    config = EnvironmentConfig(
        **{k: v if isinstance(v, str) else float(v) for k, v in table.items()}
    )
    if config.magnetic_field == "igrf":
        jd0 = julian_date(epoch_utc)
        check_igrf_date("epoch_utc", epoch_utc, jd0, jd0 + duration_s / 86400.0)
    return config
