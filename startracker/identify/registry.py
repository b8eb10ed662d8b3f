"""The lost-in-space strategies by name, built on one star table (the pattern database's).

All of them confirm candidates with the same verification and attitude solver
(:mod:`.common`), so they differ only in how they propose correspondences.
"""

from __future__ import annotations

import math

from citlalli.errors import ConfigError
from citlalli.startracker.identify.database import PatternDatabase

ALGORITHMS = ("tetra", "pyramid", "planar-triangle", "quasi-equilateral")


def make_identifier(name: str, db: PatternDatabase, fov_max_deg: float | None = None):
    """The identifier ``name`` over ``db``'s star table (and its own database, cached)."""
    if name not in ALGORITHMS:
        raise ConfigError("algorithm", name, "one of " + ", ".join(ALGORITHMS))
    fov = fov_max_deg or db.config.fov_max_deg
    key = {
        "table": db.config.mag_limit,
        "blend": db.config.blend_arcsec,
        "epoch": db.config.epoch_utc,
    }
    if name == "tetra":
        from citlalli.startracker.identify.tetra import TetraIdentifier

        return TetraIdentifier(db)
    if name == "pyramid":
        from citlalli.startracker.identify.pairs import build_pairs
        from citlalli.startracker.identify.pyramid import PyramidIdentifier

        # Pairs up to the diagonal of a square field of the largest FOV.
        pairs = build_pairs(db.u_i, db.tree, math.radians(fov * math.sqrt(2.0)), key)
        return PyramidIdentifier(db.u_i, db.tree, db.hip, pairs)
    if name == "planar-triangle":
        from citlalli.startracker.identify.planar import PlanarTriangleIdentifier, build_triangles

        return PlanarTriangleIdentifier(db, build_triangles(db, math.radians(fov), key))
    from citlalli.startracker.identify.quasi_equilateral import QuasiEquilateralIdentifier, build_qe

    return QuasiEquilateralIdentifier(db, build_qe(db, math.radians(fov), key))
