"""citlalli: a physics-based spacecraft attitude simulator with a star-tracker plugin.

The packages and their folders are listed once, in ``pyproject.toml``'s
``[tool.setuptools]``; :func:`sources_digest` reads them there.

Packages
--------
citlalli.rotations
    Quaternion and frame helpers shared by every package (conventions in ``docs/conventions.md``).
citlalli.sim
    The world: MuJoCo rigid-body dynamics, orbit, environment, disturbances, IMU, wheels.
citlalli.startracker
    The star tracker: catalogue, camera, renderer, centroids, lost-in-space identification,
    tracking, verification and attitude solutions. No MuJoCo.
citlalli.estimators
    Attitude estimators (the MEKF).
citlalli.scenarios
    The application: scenarios, runner, benchmarks, command-line interface.
citlalli.models
    The MuJoCo model of the CubeSat.
"""

__version__ = "0.1.0"

import os as _os
import sys as _sys

#: Compiled-code cache folders kept besides the current one (older builds of the sources).
_KEEP_OLD = 2
#: The compiled-code cache folder citlalli chose (None if the user set ``NUMBA_CACHE_DIR``).
NUMBA_CACHE_DIR: str | None = None


def _package_locations() -> list[tuple[str, str]]:
    """``(package name, folder)`` of every top package whose sources key the compiled-code
    cache. In a source tree (an editable install) the folders are pyproject.toml's
    ``[tool.setuptools.package-dir]``, the one place that lists them; an installed copy holds
    every subpackage inside this package's own folder."""
    import tomllib
    from pathlib import Path

    here = Path(__file__).resolve().parent
    pyproject = here.parent / "pyproject.toml"
    try:
        cfg = tomllib.loads(pyproject.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError):  # an installed copy: no pyproject beside it
        cfg = {}
    if cfg.get("project", {}).get("name") != __name__:
        return [(__name__, str(here))]
    dirs = cfg["tool"]["setuptools"]["package-dir"]
    return [(name, str(here.parent / folder)) for name, folder in sorted(dirs.items())]


def sources_digest(locations: list[tuple[str, str]] | None = None) -> str:
    """A hash of every Python source of the package (its names and contents); ``locations``:
    ``(package name, folder)`` pairs (default: this package's).

    numba keys a cached function by its own file only, so after an edit of a function it calls
    from another module, the cache would serve the old machine code; keying the cache folder
    by all the sources makes any edit start a fresh folder."""
    import hashlib
    from pathlib import Path

    h = hashlib.sha256(__version__.encode())
    for name, loc in _package_locations() if locations is None else locations:
        root = Path(loc)
        for f in sorted(root.rglob("*.py")):
            h.update(f"{name}/{f.relative_to(root)}\0".encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _numba_cache_in_the_cache_folder() -> None:
    """Compiled code (numba, ``cache=True``) is cached with the other derived data, in
    :func:`citlalli.cache.cache_dir` ``/numba/<sources digest>``, not beside the installed
    modules: site-packages may be read-only, and files pip does not know of outlive an
    uninstall (their folders, left behind, would shadow a later editable install of the same
    package). The folder is named by :func:`sources_digest`, so a source edit never reuses
    stale machine code; the oldest folders beyond the newest few are removed unless a running
    process uses them (:func:`citlalli.cache.prune_old_folders`). A
    ``NUMBA_CACHE_DIR`` set by the user is kept."""
    global NUMBA_CACHE_DIR
    if "NUMBA_CACHE_DIR" in _os.environ:
        return
    from citlalli.cache import cache_dir, mark_in_use, prune_old_folders

    try:
        root = cache_dir() / "numba"
        path = root / sources_digest()
        path.mkdir(parents=True, exist_ok=True)
        path.touch()  # its time says when these sources last ran
    except (OSError, ValueError):  # an unusable cache folder: the first command says so
        return
    mark_in_use(path)
    prune_old_folders(root, path, _KEEP_OLD)
    _os.environ["NUMBA_CACHE_DIR"] = NUMBA_CACHE_DIR = str(path)
    if "numba" in _sys.modules:  # numba has read its configuration already
        _sys.modules["numba"].config.CACHE_DIR = str(path)


_numba_cache_in_the_cache_folder()
