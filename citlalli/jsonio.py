"""JSON that every reader accepts: NaN and infinities become ``null`` (the JSON standard has
no such numbers, and ``json.dumps`` would write ``NaN``), and files are replaced atomically.

>>> dumps({"nees_mean": float("nan"), "runs": [1.5, float("inf")]})
'{"nees_mean": null, "runs": [1.5, null]}'
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any


def finite(obj: Any) -> Any:
    """``obj`` with every non-finite float (NumPy's too) replaced by None, and NumPy scalars
    and arrays turned into Python numbers and lists."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    if hasattr(obj, "tolist") and hasattr(obj, "dtype"):  # NumPy scalar or array
        return finite(obj.tolist())
    return obj


def dumps(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`finite` ``(obj)``, refusing anything that is not JSON."""
    return json.dumps(finite(obj), allow_nan=False, **kwargs)


def write_json(path: str | Path, obj: Any, **kwargs: Any) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (a temporary file, fsynced, renamed): a
    reader sees the old file or the new one, never a torn one."""
    from citlalli.cache import write_atomic

    path = Path(path)
    text = dumps(obj, **kwargs)

    def write(tmp: Path) -> None:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    try:
        write_atomic(path, write)
    except OSError as exc:  # name the file the caller asked for, not the temporary one
        raise OSError(exc.errno, exc.strerror, str(path)) from None
