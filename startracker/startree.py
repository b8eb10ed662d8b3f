"""A star table's KD-tree, built (and SciPy imported) only when a query needs it.

The lost-in-space path asks the tree for one thing per table and radius: the sky grid's cell
lists (:func:`citlalli.startracker.verify.sky_cells`), which are cached on disk by the table's
digest. A one-off ``citlalli solve`` so never builds the tree and never imports
``scipy.spatial`` (~0.2-0.4 s). Every other query goes to ``scipy.spatial.cKDTree`` (chord
distances on the unit vectors).

>>> import numpy as np
>>> t = LazyTree(np.eye(3))
>>> t.built, t.digest[:8], len(t.data)
(False, 'f74732b7', 3)
>>> sorted(t.query_ball_point([1.0, 0.0, 0.0], 0.1)), t.built
([0], True)
"""

from __future__ import annotations

import hashlib
from functools import cached_property

import numpy as np


class LazyTree:
    """``scipy.spatial.cKDTree(data)``, built on the first query. ``data`` (n, 3) float64 is
    kept as given (not copied); ``digest`` names its contents for caches."""

    def __init__(self, data: np.ndarray):
        self.data = np.ascontiguousarray(data, dtype=np.float64)
        self._tree = None

    @property
    def built(self) -> bool:
        return self._tree is not None

    @cached_property
    def digest(self) -> str:
        """SHA-1 of the table's shape and bytes (4 MB of a 177,000-star table: ~5 ms)."""
        h = hashlib.sha1(str(self.data.shape).encode())
        h.update(self.data.tobytes())
        return h.hexdigest()

    def tree(self):
        """The ``cKDTree`` itself."""
        if self._tree is None:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self.data)
        return self._tree

    def __getattr__(self, name: str):  # query_ball_point, query, ...: the real tree's
        if name.startswith("__") or name in ("_tree", "data"):
            raise AttributeError(name)
        return getattr(self.tree(), name)
