"""The cedar-solve adapter of the lost-in-space benchmarks: the same centroid sets through
cedar-solve in its own interpreter (it pins numpy < 2; ``CITLALLI_CEDAR_PYTHON`` names that
venv's python), which runs :mod:`.cedar_child` by its path (citlalli is not installed there).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from citlalli.scenarios.app.bench.common import WARM_UP

#: The program cedar-solve's interpreter runs (by its path).
CEDAR_CHILD = Path(__file__).with_name("cedar_child.py")


def run_cedar(python: str, cases, geometry):
    """The same centroid sets through cedar-solve in its own interpreter (``python``)."""
    import json
    import subprocess
    import tempfile

    from citlalli.rotations import quat_to_matrix
    from citlalli.startracker.catalog import radec_to_unit

    with tempfile.TemporaryDirectory() as d:
        path = f"{d}/cases.npz"
        np.savez(
            path,
            n=len(cases),
            w=geometry.width,
            h=geometry.height,
            fov=geometry.fov_deg,
            warm=WARM_UP,
            **{f"c{k}": c.uv for k, c in enumerate(cases)},
        )
        res = subprocess.run(
            [python, str(CEDAR_CHILD), path], capture_output=True, text=True, check=True
        )
    rows = json.loads(res.stdout.strip().splitlines()[-1])
    ok = false = 0
    for c, r in zip(cases, rows, strict=True):
        if r["ra"] is None:
            continue
        z = quat_to_matrix(c.q_ic)[:, 2]
        b = radec_to_unit(np.radians(r["ra"]), np.radians(r["dec"]))
        if np.degrees(np.arccos(min(1.0, float(z @ b)))) < 0.1:
            ok += 1
        else:
            false += 1
    return ok, false, [r["s"] for r in rows]
