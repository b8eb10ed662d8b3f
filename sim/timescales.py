"""Time scales: UTC (the scenario's clock), TAI, TT (the ephemerides') and UT1 (the Earth's
rotation).

Simulation time ``t`` counts SI seconds from the scenario's UTC epoch; a Julian date in citlalli
is on the UTC scale (:func:`citlalli.timeutil.julian_date`). TT = TAI + 32.184 s and
TAI - UTC (leap seconds) come from ERFA's ``dat`` table (IERS Bulletin C; 37 s since 2017).
UT1 = UTC + ``dut1_s``, the IERS' UT1 - UTC (|UT1 - UTC| < 0.9 s), an input that defaults to 0:
the Earth's rotation angle then errs by up to 0.9 s x 7.29e-5 rad/s = 13.5" (a ground site by up
to ~420 m). Source: IERS Conventions (2010), ch. 5; SOFA's "Time scale and calendar tools".

A UTC Julian date through a leap second is ambiguous by that second; citlalli's clock counts SI
seconds from the epoch and does not insert leap seconds (a run across one has UTC late by 1 s
after it).

>>> tt1, tt2 = tt_jd(2451545.0)  # 2000-01-01T12:00 UTC
>>> round(float(tt1 - 2451545.0 + tt2) * 86400.0, 3)  # TT - UTC, s (32 leap seconds then)
64.184
"""

from __future__ import annotations

import warnings

import erfa
import numpy as np

from citlalli.timeutil import SECONDS_PER_DAY

#: TT - TAI, s (IAU 1991 definition of TT).
TT_MINUS_TAI_S = 32.184


def split_jd(jd_utc: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A UTC Julian date as ERFA's two-part date: the preceding midnight (``.5``) and the
    fraction of the day, which keeps the full float64 resolution."""
    jd = np.asarray(jd_utc, dtype=float)
    jd1 = np.floor(jd - 0.5) + 0.5
    return jd1, jd - jd1


def tai_minus_utc_s(jd_utc: float | np.ndarray) -> np.ndarray:
    """TAI - UTC, s (the leap seconds) at UTC Julian date ``jd_utc`` (ERFA ``dat``). ERFA warns
    of a "dubious year" past its table's last announcement; the last value is kept then."""
    jd1, jd2 = split_jd(jd_utc)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", erfa.ErfaWarning)
        tai1, tai2 = erfa.utctai(jd1, jd2)
    return ((tai1 - jd1) + (tai2 - jd2)) * SECONDS_PER_DAY


def tt_jd(jd_utc: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The TT two-part Julian date of UTC Julian date ``jd_utc`` (TT = UTC + (TAI - UTC) +
    32.184 s)."""
    jd1, jd2 = split_jd(jd_utc)
    return jd1, jd2 + (tai_minus_utc_s(jd_utc) + TT_MINUS_TAI_S) / SECONDS_PER_DAY


def ut1_jd(jd_utc: float | np.ndarray, dut1_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The UT1 two-part Julian date of UTC Julian date ``jd_utc`` given UT1 - UTC ``dut1_s``
    (s, from IERS Bulletin A; 0 by default, module docstring)."""
    jd1, jd2 = split_jd(jd_utc)
    return jd1, jd2 + float(dut1_s) / SECONDS_PER_DAY
