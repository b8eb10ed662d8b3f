"""Solves the centroid sets of an ``.npz`` with cedar-solve's
``tetra3.Tetra3().solve_from_centroids`` and prints JSON (each solve's RA, Dec and time).

Run by :mod:`citlalli.scenarios.app.bench.cedar_peer` by its path, ``CEDAR_PYTHON cedar_child.py
CASES.npz``, in cedar-solve's own environment (it pins numpy < 2): it imports nothing of
citlalli, which is not installed there.
"""

import json
import sys
import time

import numpy as np


def main(argv: list[str]) -> int:
    import tetra3  # cedar-solve's package

    data = np.load(argv[0], allow_pickle=False)
    t3 = tetra3.Tetra3()
    size = (int(data["h"]), int(data["w"]))
    for k in range(min(int(data["warm"]), int(data["n"]))):  # untimed, as for every solver
        t3.solve_from_centroids(data[f"c{k}"][:, ::-1], size, fov_estimate=float(data["fov"]))
    out = []
    for k in range(int(data["n"])):
        yx = data[f"c{k}"][:, ::-1]  # tetra3 takes (row, column)
        t0 = time.perf_counter()
        size = (int(data["h"]), int(data["w"]))
        r = t3.solve_from_centroids(yx, size, fov_estimate=float(data["fov"]))
        dt = time.perf_counter() - t0
        out.append({"ra": r.get("RA"), "dec": r.get("Dec"), "s": dt})
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
