"""Argument types of the command line: every number is checked (finite, in range) as it is
parsed, before any work starts, and a bad argument is one line naming it and what is allowed.

>>> parse = real(0.0, 90.0)
>>> parse("12.5")
12.5
>>> parse("nan")
Traceback (most recent call last):
...
argparse.ArgumentTypeError: 'nan' is not allowed; allowed: a finite number >= 0 and <= 90
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import NoReturn

#: Largest seed (a seed is an unsigned 63-bit integer, so that seed + run index stays one).
SEED_MAX = 2**63 - 1 - 10**7


def _bounds(lo, hi, lo_open: bool, hi_open: bool) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts)


def _number(convert, kind: str, lo, hi, lo_open: bool, hi_open: bool) -> Callable:
    allowed = f"a {kind}" + (
        " " + _bounds(lo, hi, lo_open, hi_open) if lo is not None or hi is not None else ""
    )

    def parse(text: str):
        try:
            x = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {kind}") from None
        bad = isinstance(x, float) and not math.isfinite(x)
        bad |= lo is not None and (x < lo or (lo_open and x == lo))
        bad |= hi is not None and (x > hi or (hi_open and x == hi))
        if bad:
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; allowed: {allowed}")
        return x

    parse.__name__ = convert.__name__  # argparse names the type in its messages
    return parse


def real(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> Callable[[str], float]:
    """An argparse ``type``: a finite real number within the bounds (``*_open``: exclusive)."""
    return _number(float, "finite number", lo, hi, lo_open, hi_open)


def integer(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: a whole number within ``[lo, hi]``."""
    return _number(int, "whole number", lo, hi, False, False)


#: A seed: a whole number from 0 to :data:`SEED_MAX`.
seed = integer(0, SEED_MAX)
#: A simulated duration (s): more than 0, at most 30 days.
duration_s = real(0.0, 30 * 86400.0, lo_open=True)


class Parser(argparse.ArgumentParser):
    """``argparse`` with a one-line error (the usage is one ``--help`` away)."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see: {self.prog} --help)", file=sys.stderr)
        sys.exit(2)
