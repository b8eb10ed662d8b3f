"""Compiled kernels, or the same functions as plain Python when compiling costs more than it
saves.

Every ``@njit`` of citlalli goes through :func:`njit`. Normally it is numba's (the kernels
compile once per machine and are cached on disk). With the environment variable
``CITLALLI_JIT=0`` set before citlalli is imported, the decorated functions stay plain Python
and numba is never imported: what a one-off ``citlalli solve`` of one image does (loading
numba and the cached kernels takes longer than that solve's Python; see
``docs/startracker.md``). Kernels are written so that they run the same either way; the
hot loops that would be slow in Python have a NumPy path the callers take when
:data:`ENABLED` is False.
"""

from __future__ import annotations

import os

#: Whether kernels are compiled (``CITLALLI_JIT`` unset or anything but ``0``).
ENABLED = os.environ.get("CITLALLI_JIT", "1") != "0"


def njit(*args, **options):
    """``numba.njit`` when :data:`ENABLED`, else the function itself (both ``@njit`` and
    ``@njit(cache=True, ...)`` forms)."""
    if not ENABLED:
        if len(args) == 1 and callable(args[0]) and not options:
            return args[0]
        return lambda func: func
    from numba import njit as numba_njit

    return numba_njit(*args, **options)
