"""Time scales: UTC epochs as ISO-8601 strings, Julian dates, Greenwich sidereal time.

A scenario's epoch is a UTC ISO-8601 string; simulation time ``t`` counts SI seconds from it.
Julian dates here are on the UTC scale; the almanac formulas (accurate to ~0.01 deg) do not
resolve the ~69 s between UTC and TT. GMST is IAU-82 (Vallado, *Fundamentals of
Astrodynamics and Applications*, 4th ed., eq. 3-47), which treats UT1 = UTC.

>>> round(julian_date("2000-01-01T12:00:00Z"), 6)
2451545.0
"""

from __future__ import annotations

import math
from datetime import UTC, datetime

from citlalli.errors import ConfigError
from citlalli.jit import njit

JD_J2000 = 2451545.0
SECONDS_PER_DAY = 86400.0


def parse_epoch(epoch_utc: str, field: str = "epoch_utc") -> datetime:
    """Parse an ISO-8601 UTC string (``Z`` or ``+00:00`` or naive, taken as UTC)."""
    try:
        dt = datetime.fromisoformat(str(epoch_utc).replace("Z", "+00:00"))
    except ValueError:
        raise ConfigError(
            field, epoch_utc, "an ISO-8601 UTC time, e.g. 2026-03-20T00:00:00Z"
        ) from None
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    return dt.astimezone(UTC)


def julian_date(epoch_utc: str | datetime) -> float:
    """Julian date (UTC) of an epoch."""
    dt = parse_epoch(epoch_utc) if isinstance(epoch_utc, str) else epoch_utc
    j2000 = datetime(2000, 1, 1, 12, 0, 0, tzinfo=UTC)
    return JD_J2000 + (dt - j2000).total_seconds() / SECONDS_PER_DAY


def julian_year(jd: float) -> float:
    """Julian epoch year, e.g. 1991.25 for the Hipparcos epoch."""
    return 2000.0 + (jd - JD_J2000) / 365.25


@njit(cache=True)
def gmst_rad(jd: float) -> float:
    """Greenwich mean sidereal time (rad), IAU-82, Vallado eq. 3-47 (UT1 ~ UTC)."""
    t = (jd - JD_J2000) / 36525.0
    sec = 67310.54841 + (876600.0 * 3600.0 + 8640184.812866) * t + 0.093104 * t**2 - 6.2e-6 * t**3
    return math.radians((sec % SECONDS_PER_DAY) / 240.0)
