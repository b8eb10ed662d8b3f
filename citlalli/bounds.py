"""Allowed ranges declared beside a configuration field's default, checked from Python and TOML.

A configuration dataclass declares each bounded field with :func:`bounded` (its default and
its range together) and calls :func:`check_bounds` in ``__post_init__``. The scenario parser
(:mod:`citlalli.scenarios.schema`) checks a TOML table against the same declarations
(:func:`check_table`) before it builds the object, so that a field's default and range are
written once, and a value out of range is refused naming the file and the dotted field.

A field may carry a narrower ``scenario`` range: what a scenario file may set where the model
itself allows more (a scenario's gyro must be noisy for its filter to be well posed; a test may
build an ideal one).

>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Lens:
...     fov_deg: float = bounded(10.0, 0.0, 180.0, lo_open=True)
...     def __post_init__(self):
...         check_bounds(self, "lens")
>>> Lens(0.0)
Traceback (most recent call last):
...
citlalli.errors.ConfigError: lens.fov_deg = 0.0 is not allowed; allowed: > 0 and <= 180
>>> default_of(Lens, "fov_deg"), field_range(Lens, "fov_deg").hi
(10.0, 180.0)
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import MISSING, dataclass
from typing import Any

from citlalli.errors import check_range

#: Field metadata keys.
RANGE = "range"
SCENARIO_RANGE = "scenario_range"


@dataclass(frozen=True)
class Range:
    """A closed (or, with ``lo_open`` / ``hi_open``, open) interval; ``None``: unbounded."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def check(self, field: str, value: Any) -> float:
        """``value`` as a float, or a :class:`ConfigError` naming ``field`` and this range."""
        return check_range(
            field, value, self.lo, self.hi, lo_open=self.lo_open, hi_open=self.hi_open
        )


def bounded(
    default: Any = MISSING,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    scenario: Range | None = None,
) -> Any:
    """A dataclass field with its ``default`` and its allowed range ``lo .. hi`` (for a vector
    field, of each element); ``scenario``: a narrower range for scenario files. ``lo`` and
    ``hi`` both None: only the scenario range."""
    metadata: dict[str, Range] = {}
    if lo is not None or hi is not None:
        metadata[RANGE] = Range(lo, hi, lo_open, hi_open)
    if scenario is not None:
        metadata[SCENARIO_RANGE] = scenario
    return dataclasses.field(default=default, metadata=metadata)


def like(cls: type, name: str) -> Any:
    """A field with the default and ranges of ``cls``'s field ``name`` (one declaration for a
    setting two dataclasses carry)."""
    f = _field(cls, name)
    return dataclasses.field(default=f.default, metadata=f.metadata)


def _field(cls: type, name: str) -> dataclasses.Field:
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f
    raise KeyError(f"{cls.__name__} has no field {name!r}")


def default_of(cls: type, name: str) -> Any:
    """The default of ``cls``'s field ``name``."""
    f = _field(cls, name)
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    raise KeyError(f"{cls.__name__}.{name} has no default")


def field_range(cls: type, name: str, scenario: bool = False) -> Range | None:
    """The range of ``cls``'s field ``name`` (with ``scenario``, a scenario file's, which is
    the field's own unless it declares a narrower one); None if it has none."""
    md = _field(cls, name).metadata
    return (md.get(SCENARIO_RANGE) if scenario else None) or md.get(RANGE)


def _check_value(rng: Range, field: str, value: Any) -> None:
    if value is None:
        return
    if isinstance(value, tuple | list):
        for k, x in enumerate(value):
            rng.check(f"{field}[{k}]", x)
    else:
        rng.check(field, value)


def check_bounds(obj: Any, prefix: str) -> None:
    """Check every bounded field of the dataclass ``obj`` (None values are not checked);
    ``prefix`` names its table, e.g. ``"gyro"``."""
    for f in dataclasses.fields(obj):
        rng = f.metadata.get(RANGE)
        if rng is not None:
            _check_value(rng, f"{prefix}.{f.name}" if prefix else f.name, getattr(obj, f.name))


def check_table(table: dict, cls: type, where: str) -> None:
    """Check the keys of a TOML ``table`` that are bounded fields of ``cls`` against their
    scenario ranges, naming ``where.key``."""
    names = {f.name for f in dataclasses.fields(cls)}
    for key, value in table.items():
        if key in names:
            rng = field_range(cls, key, scenario=True)
            if rng is not None:
                _check_value(rng, f"{where}.{key}", value)


def toml_types(cls: type, exclude: tuple[str, ...] = ()) -> dict[str, type]:
    """The TOML type of each field of ``cls`` from its annotation: ``float`` (a TOML integer is
    taken too), ``int``, ``bool``, ``str``, and ``list`` for tuples; optional types as their
    type. Fields of other types are left out (their tables parse them)."""
    hints = typing.get_type_hints(cls)
    out: dict[str, type] = {}
    for f in dataclasses.fields(cls):
        if f.name in exclude:
            continue
        t = hints[f.name]
        if isinstance(t, types.UnionType) or typing.get_origin(t) is typing.Union:
            args = [a for a in typing.get_args(t) if a is not type(None)]
            t = args[0] if len(args) == 1 else t
        t = typing.get_origin(t) or t
        if t is tuple:
            t = list
        if t in (float, int, bool, str, list):
            out[f.name] = t
    return out
