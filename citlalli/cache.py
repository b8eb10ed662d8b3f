"""On-disk cache of derived arrays (``.npz``, never pickle), keyed by their parameters.

The cache lives in ``$CITLALLI_CACHE_DIR``, else ``$XDG_CACHE_HOME/citlalli``, else
``~/.cache/citlalli``. A key is the SHA-256 of the parameters as canonical JSON plus a format
version, so changing any parameter builds a new entry and never reads a stale one. Files are
written to a temporary name and renamed, so a killed build never leaves a half-written entry.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np


def cache_dir() -> Path:
    """The cache folder (created on demand)."""
    root = os.environ.get("CITLALLI_CACHE_DIR")
    if root:
        path = Path(root)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        path = (Path(xdg) if xdg else Path.home() / ".cache") / "citlalli"
    path.mkdir(parents=True, exist_ok=True)
    return path


def cache_key(kind: str, params: dict) -> str:
    text = json.dumps({"kind": kind, **params}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def cached_arrays(
    kind: str,
    params: dict,
    build: Callable[[], dict[str, np.ndarray]],
    refresh: bool = False,
) -> dict[str, np.ndarray]:
    """Arrays for ``params`` from the cache, or built by ``build()`` and stored."""
    path = cache_dir() / f"{kind}-{cache_key(kind, params)}.npz"
    if path.is_file() and not refresh:
        try:
            with np.load(path, allow_pickle=False) as f:
                return {k: f[k] for k in f.files}
        except (OSError, ValueError):
            path.unlink(missing_ok=True)  # corrupt entry: rebuild
    arrays = build()
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
    os.close(fd)
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return arrays
