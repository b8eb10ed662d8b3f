"""The tetra3rs adapter of the lost-in-space benchmarks: the same centroid sets through
``tetra3rs`` (``pip install tetra3rs``), timed and scored as citlalli's.
"""

from __future__ import annotations

import time

import numpy as np

from citlalli.scenarios.app.bench.common import WARM_UP
from citlalli.scenarios.app.bench.fov import (
    FOV_TOLERANCE,
    UNKNOWN_FOV,
    UNKNOWN_FOV_ESTIMATE_DEG,
    hinted_geometry,
)


def run_tetra3rs(db, cases, geometry, hint_error: float | str | None = None):
    """As :func:`run_citlalli`; with ``hint_error`` tetra3rs is told the same wrong FOV and
    :data:`FOV_TOLERANCE` of it as its ``fov_max_error_deg``."""
    from citlalli.rotations import quat_to_matrix
    from citlalli.startracker.catalog import radec_to_unit

    kw = {"fov_estimate_deg": geometry.fov_deg, "image_width": geometry.width,
          "image_height": geometry.height, "solve_timeout_ms": 5000}  # fmt: skip
    if hint_error == UNKNOWN_FOV:
        kw["fov_estimate_deg"] = UNKNOWN_FOV_ESTIMATE_DEG
    elif hint_error is not None:
        told = hinted_geometry(geometry, hint_error).fov_deg
        kw["fov_estimate_deg"], kw["fov_max_error_deg"] = told, FOV_TOLERANCE * told
    ok = false = 0
    times = []
    for c in cases[:WARM_UP]:
        db.solve_from_centroids(c.uv - np.array([geometry.cx, geometry.cy]), **kw)
    for c in cases:
        xy = c.uv - np.array([geometry.cx, geometry.cy])
        t0 = time.perf_counter()
        res = db.solve_from_centroids(xy, **kw)
        times.append(time.perf_counter() - t0)
        if getattr(res, "ra_deg", None) is not None:
            z = quat_to_matrix(c.q_ic)[:, 2]
            b = radec_to_unit(np.radians(res.ra_deg), np.radians(res.dec_deg))
            if np.degrees(np.arccos(min(1.0, float(z @ b)))) < 0.1:
                ok += 1
            else:
                false += 1
    return ok, false, times
