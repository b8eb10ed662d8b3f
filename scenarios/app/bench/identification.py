"""``citlalli bench id``: every lost-in-space strategy (and the peers) on the same centroid sets."""

from __future__ import annotations

import math
import os
import time

import numpy as np

from citlalli.scenarios.app.bench.cedar_peer import run_cedar
from citlalli.scenarios.app.bench.common import LisRow, median_p95_ms
from citlalli.scenarios.app.bench.tetra3rs_peer import run_tetra3rs

#: The centroid sets of ``citlalli bench id``: (label, fov_deg, noise_px, drop, false stars, mag).
ID_CONDITIONS = (
    ("clean 15 deg", 15.0, 0.1, 0.0, 0, 6.5),
    ("noise 1 px", 15.0, 1.0, 0.0, 0, 6.5),
    ("10% dropped, 1 false", 15.0, 0.3, 0.1, 1, 6.5),
    ("30% dropped, 5 false", 15.0, 0.3, 0.3, 5, 6.5),
    ("FOV 8 deg", 8.0, 0.3, 0.0, 0, 6.5),
    ("FOV 20 deg", 20.0, 0.3, 0.0, 0, 6.5),
    ("mag <= 5.5", 15.0, 0.3, 0.0, 0, 5.5),
)


def bench_id(
    n: int = 100, seed: int = 7, algorithms=None, plot: str | None = None
) -> tuple[list[LisRow], dict]:
    """Every lost-in-space strategy (and tetra3rs when installed) on the same centroid sets."""
    import importlib.util

    from citlalli.scenarios.app.bench.lis_cases import classify, make_cases
    from citlalli.startracker.camera import CameraGeometry
    from citlalli.startracker.catalog import CatalogConfig, build_catalog
    from citlalli.startracker.identify import LisConfig
    from citlalli.startracker.identify.database import DatabaseConfig, load_database
    from citlalli.startracker.identify.registry import ALGORITHMS, make_identifier

    algorithms = tuple(algorithms or ALGORITHMS)
    db = load_database(DatabaseConfig())
    cat = build_catalog(CatalogConfig(mag_limit=6.5, merge_separation_arcsec=60.0))
    rows: list[LisRow] = []
    sizes: dict = {"tetra": (db.size_bytes / 1e6, db.build_s)}
    identifiers: dict = {}
    peer = None
    if importlib.util.find_spec("tetra3rs") is not None:
        from citlalli.startracker.tetra3rs_tracker import tetra3rs_database

        peer = tetra3rs_database(8.0, 30.0)
    for label, fov, noise, drop, nfalse, mag in ID_CONDITIONS:
        g = CameraGeometry.from_fov(fov, 1024, 1024)
        cases = make_cases(
            cat, g, n, seed, noise_px=noise, drop=drop, false_stars=(nfalse, nfalse), mag_limit=mag
        )
        cfg = LisConfig(centroid_sigma_px=max(0.3, noise))
        for alg in algorithms:
            fov_max = float(math.ceil(fov * 1.02))
            key = (alg, fov_max if alg != "tetra" else 0)
            if key not in identifiers:
                t0 = time.perf_counter()
                identifiers[key] = make_identifier(alg, db, fov_max)
                ident = identifiers[key]
                sub = (
                    getattr(ident, "tdb", None)
                    or getattr(ident, "qe", None)
                    or getattr(ident, "pairs", None)
                )
                if sub is not None:
                    sizes[f"{alg} ({fov_max:.0f} deg)"] = (
                        sub.size_bytes / 1e6,
                        sub.build_s or time.perf_counter() - t0,
                    )
            ident = identifiers[key]
            ok = false = 0
            times = []
            for c in cases:
                v = g.pixels_to_vectors(c.uv)
                t0 = time.perf_counter()
                res = ident.identify(v, c.uv, g, cfg)
                times.append(time.perf_counter() - t0)
                if res.ok:
                    if classify(c.q_ic, res.solution) == "ok":
                        ok += 1
                    else:
                        false += 1
            rows.append(LisRow(alg, label, n, ok / n, false, *median_p95_ms(times)))
        if peer is not None:
            ok, false, times = run_tetra3rs(peer, cases, g)
            rows.append(LisRow("tetra3rs", label, n, ok / n, false, *median_p95_ms(times)))
        cedar = os.environ.get("CITLALLI_CEDAR_PYTHON")
        if cedar:
            ok, false, times = run_cedar(cedar, cases, g)
            rows.append(LisRow("cedar-solve", label, n, ok / n, false, *median_p95_ms(times)))
    if plot:
        _plot_id(rows, plot)
    return rows, sizes


def _plot_id(rows: list[LisRow], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r.case for r in rows))
    solvers = list(dict.fromkeys(r.solver for r in rows))
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4))
    x = np.arange(len(cases))
    w = 0.8 / len(solvers)
    for k, s in enumerate(solvers):
        sr = {r.case: r for r in rows if r.solver == s}
        a.bar(x + k * w, [100 * sr[c].success for c in cases], w, label=s)
        b.bar(x + k * w, [sr[c].median_ms for c in cases], w, label=s)
    for ax, lab in ((a, "success %"), (b, "median solve ms")):
        ax.set_xticks(x + 0.4 - w / 2, cases, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(lab)
    b.set_yscale("log")
    a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def print_id(rows: list[LisRow], sizes: dict) -> None:
    print("lost-in-space strategies on the same centroid sets (1024x1024)")
    head = ("solver", "centroid set", "n", "success", "false", "median ms", "p95 ms")
    print("  {:<18} {:<24} {:>4} {:>8} {:>6} {:>10} {:>8}".format(*head))
    for r in rows:
        cells = (r.solver, r.case, r.n, r.success, r.false_solutions, r.median_ms, r.p95_ms)
        print("  {:<18} {:<24} {:>4} {:>8.3f} {:>6} {:>10.2f} {:>8.2f}".format(*cells))
    print("  databases (MB, build s):")
    for k, (mb, s) in sizes.items():
        print(f"    {k:<34} {mb:8.1f} MB  {s:6.1f} s")
