"""The statistics every figure of the characterization carries: its n and a 95 % interval.

* A proportion ``k / n`` (success, false identification, availability) with the Wilson score
  interval (Wilson, JASA 22(158), 1927; Brown, Cai & DasGupta, Stat. Sci. 16(2), 2001), from
  SciPy's ``binomtest(...).proportion_ci(method="wilson")``.
* A quantile (median, p95 of a time) with the distribution-free interval of order statistics
  (the binomial bracket of the sample quantile; Hahn & Meeker, *Statistical Intervals*, 1991,
  sec. 5.2), from SciPy's ``quantile_test(...).confidence_interval()``; a bound it cannot give
  with so few samples is None.
* A 1-sigma error (RMS about zero of a per-axis error) with the chi-square interval of a
  variance, ``sigma^2 n / chi2_{n}``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

#: The confidence of every interval.
CONFIDENCE = 0.95


def _finite(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


@dataclass(frozen=True)
class Proportion:
    """``k`` of ``n`` with its Wilson interval (``low``, ``high``); ``value`` None if n is 0."""

    n: int
    k: int
    value: float | None
    low: float | None
    high: float | None

    def to_dict(self) -> dict:
        return asdict(self)


def proportion(k: int, n: int) -> Proportion:
    """``k`` successes in ``n`` trials, with the Wilson score interval.

    >>> p = proportion(95, 100); (p.value, round(p.low, 4), round(p.high, 4))
    (0.95, 0.8882, 0.9785)
    """
    k, n = int(k), int(n)
    if n == 0:
        return Proportion(0, 0, None, None, None)
    ci = stats.binomtest(k, n).proportion_ci(CONFIDENCE, method="wilson")
    return Proportion(n, k, k / n, float(ci.low), float(ci.high))


@dataclass(frozen=True)
class Quantile:
    """The ``q`` quantile of ``n`` samples and its order-statistics interval."""

    n: int
    q: float
    value: float | None
    low: float | None
    high: float | None

    def to_dict(self) -> dict:
        return asdict(self)


def quantile(x, q: float) -> Quantile:
    """The ``q`` quantile of the finite values of ``x`` and its distribution-free interval.

    >>> r = quantile(np.arange(1.0, 101.0), 0.5); (r.value, r.low, r.high)
    (50.5, 40.0, 61.0)
    """
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return Quantile(0, q, None, None, None)
    value = float(np.quantile(x, q))
    if len(x) == 1:
        return Quantile(1, q, value, None, None)
    ci = stats.quantile_test(x, q=value, p=q).confidence_interval(CONFIDENCE)
    return Quantile(len(x), q, value, _finite(ci.low), _finite(ci.high))


@dataclass(frozen=True)
class Times:
    """A time's distribution: ``n``, median and p95 with their intervals (s or ms)."""

    n: int
    median: float | None
    median_low: float | None
    median_high: float | None
    p95: float | None
    p95_low: float | None
    p95_high: float | None

    def to_dict(self) -> dict:
        return asdict(self)


def times(x) -> Times:
    """Median and p95 of ``x`` (its finite values) with their intervals."""
    m, p = quantile(x, 0.5), quantile(x, 0.95)
    return Times(m.n, m.value, m.low, m.high, p.value, p.low, p.high)


@dataclass(frozen=True)
class Sigma:
    """A 1-sigma error (RMS about zero) of ``n`` samples and its chi-square interval."""

    n: int
    value: float | None
    low: float | None
    high: float | None

    def to_dict(self) -> dict:
        return asdict(self)


def sigma(x) -> Sigma:
    """RMS of the finite values of ``x`` with the interval ``sqrt(n s^2 / chi2_n)``.

    >>> s = sigma(np.ones(100)); (s.value, round(s.low, 3), round(s.high, 3))
    (1.0, 0.879, 1.161)
    """
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return Sigma(0, None, None, None)
    ss = float(np.sum(x * x))
    a = (1.0 - CONFIDENCE) / 2.0
    lo = math.sqrt(ss / stats.chi2.ppf(1.0 - a, n))
    hi = math.sqrt(ss / stats.chi2.ppf(a, n))
    return Sigma(n, math.sqrt(ss / n), lo, hi)
