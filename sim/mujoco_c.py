"""MuJoCo's ``mj_step`` for compiled (numba) code, from the C library the Python bindings ship
and use.

The bindings' ``MjModel`` and ``MjData`` expose the address of their C structs
(``_address``), and their array fields (``qpos``, ``qvel``, ``ctrl``, ...) are NumPy views of
the struct's memory, so a compiled loop can read and write the state in place and call the C
function directly: ``mj_step(m._address, d._address)`` inside ``@njit`` code is the same call
as ``mujoco.mj_step(m, d)`` (tested bit-identical), without a Python round trip per step. The
function is declared by name (``numba.types.ExternalFunction``) after the library is loaded
into the process's symbol table, so compiled callers can be cached on disk.

:func:`stage_timers_off`: the Python bindings install a clock callback (MuJoCo's global
``mjcb_time``) so that ``MjData.timer`` profiles each pipeline stage; that is two clock reads
per stage, measured at 2.3 us of an 8.2 us RK4 step of the CubeSat. Loops that read no timer
run without it (the dynamics do not depend on it: the same states to the bit, tested).

>>> import mujoco
>>> m = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
>>> d = mujoco.MjData(m)
>>> step_n(m._address, d._address, 3)
>>> d.time == 3 * m.opt.timestep
True
"""

from __future__ import annotations

import ctypes
import glob
import os
from collections.abc import Iterator
from contextlib import contextmanager

import llvmlite.binding
import mujoco
from numba import njit, types


def _library_path() -> str:
    here = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(glob.glob(os.path.join(here, pattern)))
        if found:
            return found[0]
    raise ImportError(f"the MuJoCo C library was not found beside the bindings in {here}")


llvmlite.binding.load_library_permanently(_library_path())
try:
    #: MuJoCo's ``mjcb_time`` (``mjfTime``: the clock of its stage timers), or None.
    _MJCB_TIME: ctypes.c_void_p | None = ctypes.c_void_p.in_dll(
        ctypes.CDLL(_library_path()), "mjcb_time"
    )
except (OSError, ValueError):  # a build that does not export it: nothing to switch off
    _MJCB_TIME = None


@contextmanager
def stage_timers_off() -> Iterator[None]:
    """MuJoCo's stage timers (``MjData.timer``) off inside the block, and the clock callback
    the process had put back after it, also on an error (module docstring)."""
    if _MJCB_TIME is None:
        yield
        return
    saved = _MJCB_TIME.value
    _MJCB_TIME.value = None
    try:
        yield
    finally:
        _MJCB_TIME.value = saved


def stage_timer_clock() -> int | None:
    """The address of the clock callback of MuJoCo's stage timers now (None: off)."""
    return None if _MJCB_TIME is None else _MJCB_TIME.value


#: ``void mj_step(const mjModel* m, mjData* d)``, the pointers passed as integers.
mj_step = types.ExternalFunction("mj_step", types.void(types.intp, types.intp))


@njit(cache=True)
def step_n(m_addr: int, d_addr: int, n: int) -> None:
    """``n`` calls of ``mj_step`` on the model and data at these addresses."""
    for _ in range(n):
        mj_step(m_addr, d_addr)
