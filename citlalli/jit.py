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

    _guard_numba_cache()
    return numba_njit(*args, **options)


_GUARDED = False


def _guard_numba_cache() -> None:
    """Make a damaged compiled-code cache file a cache miss, reported and rebuilt like the other
    cache entries (``citlalli.cache``): numba reads its index (``.nbi``) and data (``.nbc``)
    files with ``pickle`` and lets a truncated, emptied or garbage file raise
    (``UnpicklingError``, ``EOFError``, ...) out of the first call of the kernel. The file is
    removed, one note says so, and numba compiles the kernel again and rewrites it. A cache
    folder removed by another process while numba makes or writes it is made again (or, once
    more removed, the kernel goes uncached with a note), never an error out of a kernel."""
    global _GUARDED
    if _GUARDED:
        return
    _GUARDED = True
    from numba.core import caching

    load = caching.IndexDataCacheFile.load

    def guarded_load(self, key):
        try:
            return load(self, key)
        except Exception as exc:  # not OSError's cases, which numba handles (a miss)
            from citlalli.cache import note

            for path in (self._index_path, *self._damaged_data(key)):
                try:
                    os.remove(path)
                except OSError:
                    pass
            note(
                f"damaged compiled-code cache entry {self._index_path} ({type(exc).__name__}); "
                "removed, compiling it again"
            )
            return None

    def damaged_data(self, key):
        # The index's data files: <name>.<n>.nbc beside <name>.nbi (the index may be unreadable).
        stem = os.path.basename(self._index_path)[: -len("nbi")]
        folder = os.path.dirname(self._index_path)
        try:
            return [os.path.join(folder, n) for n in os.listdir(folder)
                    if n.startswith(stem) and n.endswith(".nbc")]  # fmt: skip
        except OSError:
            return []

    ensure = caching._CacheLocator.ensure_cache_path
    save = caching.Cache.save_overload

    def ensure_cache_path(self):
        # Another process may remove an old cache folder between numba's makedirs and its
        # probe file (citlalli.cache.prune_old_folders spares folders in use; an older
        # citlalli, or a user, may not): make it again.
        for _attempt in range(3):
            try:
                return ensure(self)
            except FileNotFoundError:
                continue
        return ensure(self)

    def save_overload(self, sig, data):
        # The same between the folder's check and the write: write again once, else go on
        # without caching this kernel (it is compiled; the next process compiles it again).
        for _attempt in range(2):
            try:
                return save(self, sig, data)
            except FileNotFoundError as exc:
                last = exc
        from citlalli.cache import note

        note(f"compiled-code cache folder removed while writing ({last}); not cached")

    caching.IndexDataCacheFile.load = guarded_load
    caching._CacheLocator.ensure_cache_path = ensure_cache_path
    caching.Cache.save_overload = save_overload
    caching.IndexDataCacheFile._damaged_data = damaged_data
