"""Reading a TOML file (a scenario, a camera) and checking its tables' keys and types, with
errors that name the file, the field and what is wrong.

TOML 1.0 (https://toml.io/en/v1.0.0) through the standard library's :mod:`tomllib`; a file must
be UTF-8 text and is refused beyond :data:`MAX_TOML_BYTES`.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from citlalli.errors import ConfigError

#: Largest scenario file read (bytes): a scenario is a page of text, not data.
MAX_TOML_BYTES = 4 << 20


def read_toml(path: Path, field: str = "scenario") -> dict[str, Any]:
    """A TOML file's table; a file that is missing, too large, not UTF-8 text (as TOML must
    be) or not valid TOML is a :class:`ConfigError` naming it and where it goes wrong."""
    if path.is_dir():
        raise ConfigError(field, str(path), "a .toml file (this is a folder)")
    if not path.is_file():
        raise ConfigError(field, str(path), "an existing .toml file")
    try:
        size = path.stat().st_size
        if size > MAX_TOML_BYTES:
            raise ConfigError(
                field, str(path), f"a TOML file of at most {MAX_TOML_BYTES >> 20} MiB "
                f"(this one has {size / 2**20:.1f} MiB)",
            )  # fmt: skip
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(field, str(path), f"a readable file ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark, as Windows editors write, is fine
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            field, str(path), f"UTF-8 text, as TOML requires (byte 0x{raw[exc.start]:02x} on "
            f"line {line} is not UTF-8: re-save the file as UTF-8)",
        ) from None  # fmt: skip
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(field, str(path), f"valid TOML ({exc})") from None


def take_table(table: dict, allowed: dict[str, type | tuple], where: str) -> dict:
    """Check a TOML table's keys and types: ``allowed`` maps each key to its type (``float``
    takes a TOML integer; ``dict`` wants a table, not an array of tables); returns it. Errors
    name ``where.key``."""
    if not isinstance(table, dict):
        raise ConfigError(where, table, "a table")
    for key, value in table.items():
        if key not in allowed:
            raise ConfigError(
                f"{where}.{key}" if where else key, value, "one of the keys " + ", ".join(allowed)
            )
        want = allowed[key]
        if want is dict and not isinstance(value, dict):
            name = f"{where}.{key}" if where else key
            if isinstance(value, list):  # [[name]]: say so, without echoing its tables
                raise ConfigError(name, f"[[{name}]]", f"a table [{name}], not an array of tables")
            raise ConfigError(name, value, f"a table [{name}]")
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            continue
        if want is float and not isinstance(value, float):
            raise ConfigError(f"{where}.{key}" if where else key, value, "a number")
        if (
            want in (int, str, bool, list)
            and not isinstance(value, want)
            or (want is int and isinstance(value, bool))
        ):
            raise ConfigError(f"{where}.{key}" if where else key, value, f"a {want.__name__}")
    return table
