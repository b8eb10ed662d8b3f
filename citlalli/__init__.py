"""citlalli: a physics-based spacecraft attitude simulator with a star-tracker plugin.

Packages
--------
citlalli.rotations
    Quaternion and frame helpers shared by every package (conventions in ``docs/conventions.md``).
citlalli.sim
    The world: MuJoCo rigid-body dynamics, orbit, environment, disturbances, IMU, wheels.
citlalli.startracker
    The star tracker: catalogue, camera, renderer and (later) identification. No MuJoCo.
citlalli.estimators
    Attitude estimators.
citlalli.scenarios
    The application: scenarios, runner, command-line interface.
"""

__version__ = "0.1.0"

import os as _os
import sys as _sys


def _numba_cache_in_the_cache_folder() -> None:
    """Compiled code (numba, ``cache=True``) is cached with the other derived data, in
    :func:`citlalli.cache.cache_dir` ``/numba``, not beside the installed modules: site-packages
    may be read-only, and files pip does not know of outlive an uninstall (their folders, left
    behind, would shadow a later editable install of the same package). A ``NUMBA_CACHE_DIR``
    set by the user is kept."""
    if "NUMBA_CACHE_DIR" in _os.environ:
        return
    from citlalli.cache import cache_dir

    path = str(cache_dir() / "numba")
    _os.environ["NUMBA_CACHE_DIR"] = path
    if "numba" in _sys.modules:  # numba has read its configuration already
        _sys.modules["numba"].config.CACHE_DIR = path


_numba_cache_in_the_cache_folder()
