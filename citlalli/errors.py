"""Errors for bad input, and small validators that produce them.

Every configuration value that can be wrong is checked when it is loaded, and the error names
where it came from (file), which field, the value, and what is allowed, so that a user never
sees a traceback from deep inside NumPy or MuJoCo for a typo in a scenario.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any


class ConfigError(ValueError):
    """An input value is out of range, of the wrong type, or unknown.

    Parameters
    ----------
    field
        Dotted name of the offending field, e.g. ``"gyro.arw_deg_per_rt_h"``.
    value
        The value that was given.
    allowed
        Human-readable description of what is allowed, e.g. ``"> 0"`` or ``"one of a, b"``.
    source
        The file (or other origin) the value came from, if any.
    """

    def __init__(self, field: str, value: Any, allowed: str, source: str | None = None):
        self.field = field
        self.value = value
        self.allowed = allowed
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field} = {value!r} is not allowed; allowed: {allowed}")

    def __reduce__(self):
        # Picklable with its fields (a worker process's error crosses to the parent).
        return (ConfigError, (self.field, self.value, self.allowed, self.source))

    def with_source(self, source: str, prefix: str = "") -> ConfigError:
        """Return a copy that names the file and (optionally) a parent field prefix."""
        field = f"{prefix}.{self.field}" if prefix else self.field
        return ConfigError(field, self.value, self.allowed, source)


def _as_float(field: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ConfigError(field, value, "a real number")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigError(field, value, "a real number") from None
    if math.isnan(x):
        raise ConfigError(field, value, "a real number (not NaN)")
    return x


def check_range(
    field: str,
    value: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """Return ``value`` as a float, or raise :class:`ConfigError` if it lies outside the range.

    ``lo_open``/``hi_open`` make a bound exclusive.

    >>> check_range("fov_deg", 10, 0, 180, lo_open=True, hi_open=True)
    10.0
    >>> check_range("fov_deg", 0, 0, 180, lo_open=True, hi_open=True)
    Traceback (most recent call last):
    ...
    citlalli.errors.ConfigError: fov_deg = 0 is not allowed; allowed: > 0 and < 180
    """
    x = _as_float(field, value)
    bad = not math.isfinite(x)
    if lo is not None and (x < lo or (lo_open and x == lo)):
        bad = True
    if hi is not None and (x > hi or (hi_open and x == hi)):
        bad = True
    if bad:  # the message only when it is needed (solves check their hint every time)
        parts = []
        if lo is not None:
            parts.append(f"{'>' if lo_open else '>='} {lo:g}")
        if hi is not None:
            parts.append(f"{'<' if hi_open else '<='} {hi:g}")
        raise ConfigError(field, value, " and ".join(parts) if parts else "a finite number")
    return x


def check_choice(field: str, value: Any, choices: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise :class:`ConfigError`."""
    choices = list(choices)
    if value not in choices:
        raise ConfigError(field, value, "one of " + ", ".join(map(str, choices)))
    return value


def check_vector(field: str, value: Any, n: int) -> tuple[float, ...]:
    """Return ``value`` as a tuple of ``n`` finite floats, or raise :class:`ConfigError`."""
    try:
        items = list(value)
    except TypeError:
        raise ConfigError(field, value, f"a list of {n} numbers") from None
    if len(items) != n:
        raise ConfigError(field, value, f"a list of {n} numbers")
    out = []
    for k, v in enumerate(items):
        x = _as_float(f"{field}[{k}]", v)
        if not math.isfinite(x):
            raise ConfigError(f"{field}[{k}]", v, "a finite number")
        out.append(x)
    return tuple(out)


def check_finite_fields(obj: Any, prefix: str) -> None:
    """Raise :class:`ConfigError` if a number in a dataclass's fields is NaN or infinite.

    Floats, and floats inside tuples and lists (vectors, matrices), are checked; ``prefix``
    names the table the dataclass is, e.g. ``"orbit"``. Every configuration dataclass calls
    this first in ``__post_init__``, so a NaN from the Python API is refused as one from TOML.

    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class Orbit:
    ...     altitude_km: float = 500.0
    ...     def __post_init__(self):
    ...         check_finite_fields(self, "orbit")
    >>> Orbit(float("nan"))
    Traceback (most recent call last):
    ...
    citlalli.errors.ConfigError: orbit.altitude_km = nan is not allowed; allowed: a finite number
    """
    from dataclasses import fields

    def walk(name: str, v: Any) -> None:
        if isinstance(v, float):
            if not math.isfinite(v):
                raise ConfigError(name, v, "a finite number")
        elif isinstance(v, tuple | list):
            for k, x in enumerate(v):
                walk(f"{name}[{k}]", x)
        elif hasattr(v, "dtype") and getattr(v.dtype, "kind", "") in "fc":
            import numpy as np

            if not np.all(np.isfinite(v)):
                raise ConfigError(name, v.tolist(), "finite numbers")

    for f in fields(obj):
        walk(f"{prefix}.{f.name}" if prefix else f.name, getattr(obj, f.name))


def interrupt_in(exc: BaseException) -> BaseException | None:
    """The interrupt (KeyboardInterrupt, a SIGTERM's exception, SystemExit) that ``exc`` stands
    for, or None.

    A signal handler raises where the interpreter happens to be. Inside compiled code that
    called back into Python (a numba dispatcher, a C extension), the interrupt comes out as a
    ``SystemError`` "returned a result with an exception set", whose cause is the interrupt.
    Code that catches ``Exception`` to report a failure asks this first, and re-raises the
    interrupt rather than reporting it as a failure.
    """
    seen = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if not isinstance(e, Exception):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


#: Interrupts the command line's signal handlers raised that have not reached it yet. Python
#: prints and drops an exception raised inside a destructor ("Exception ignored in ..."), so a
#: Ctrl-C that lands in one (numba compiling, say) would be lost: the loops ask
#: :func:`raise_pending_interrupt` between segments.
_PENDING: list[BaseException] = []


def note_interrupt(exc: BaseException) -> BaseException:
    """Record the interrupt a signal handler is about to raise; returns it."""
    _PENDING[:] = [exc]
    return exc


def raise_pending_interrupt() -> None:
    """Raise again an interrupt that was raised and then dropped (see :data:`_PENDING`)."""
    if _PENDING:
        raise _PENDING.pop()


def clear_pending_interrupt() -> None:
    """The interrupt was handled (the command line caught it)."""
    _PENDING.clear()


class PluginError(RuntimeError):
    """A plugin (a star tracker, estimator or controller named in a scenario) could not be
    loaded, built or started; the message names the plugin and what went wrong."""

    def __reduce__(self):
        return (PluginError, self.args)
