"""MuJoCo's ``mj_step`` for compiled (numba) code, from the C library the Python bindings ship
and use.

The bindings' ``MjModel`` and ``MjData`` expose the address of their C structs
(``_address``), and their array fields (``qpos``, ``qvel``, ``ctrl``, ...) are NumPy views of
the struct's memory, so a compiled loop can read and write the state in place and call the C
function directly: ``mj_step(m._address, d._address)`` inside ``@njit`` code is the same call
as ``mujoco.mj_step(m, d)`` (tested bit-identical), without a Python round trip per step. The
function is declared by name (``numba.types.ExternalFunction``) after the library is loaded
into the process's symbol table, so compiled callers can be cached on disk.

>>> import mujoco
>>> m = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
>>> d = mujoco.MjData(m)
>>> step_n(m._address, d._address, 3)
>>> d.time == 3 * m.opt.timestep
True
"""

from __future__ import annotations

import glob
import os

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
#: ``void mj_step(const mjModel* m, mjData* d)``, the pointers passed as integers.
mj_step = types.ExternalFunction("mj_step", types.void(types.intp, types.intp))


@njit(cache=True)
def step_n(m_addr: int, d_addr: int, n: int) -> None:
    """``n`` calls of ``mj_step`` on the model and data at these addresses."""
    for _ in range(n):
        mj_step(m_addr, d_addr)
