"""``citlalli bench mc``: Monte Carlo campaign throughput on 1 and 2 local workers."""

from __future__ import annotations

import numpy as np


def bench_montecarlo(n: int = 64, duration_s: float | None = None) -> dict:
    """Campaign throughput on 1 and 2 local workers, and the per-run overhead (``n`` runs of
    the whole scenario by default: a run takes ~0.1 s, so fewer or shorter runs would time the
    process pool's start rather than the campaign)."""
    import tempfile

    from citlalli.scenarios.app.montecarlo import run_campaign, run_one

    # One untimed run first: imports, the database and the compiled code are loaded once per
    # process, and forked workers inherit them from this one.
    run_one("lis-to-tracking", 0, 0, 1.0, False)
    out = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as d:
            res = run_campaign("lis-to-tracking", n, d, workers=workers, duration_s=duration_s)
        out[workers] = {
            "wall_s": res.wall_s,
            "runs_per_min": 60.0 * n / res.wall_s,
            "run_wall_s": float(np.mean([r["wall_s"] for r in res.rows])),
        }
    one = out[1]
    out["n"] = n
    out["speedup"] = out[1]["wall_s"] / out[2]["wall_s"]
    # Overhead: campaign time per run beyond the runs' own wall time, single worker.
    out["overhead_per_run_s"] = (one["wall_s"] - n * one["run_wall_s"]) / n
    return out


def print_montecarlo(r: dict) -> None:
    print(f"Monte Carlo: lis-to-tracking, vector tracker, {r['n']} dispersed runs")
    for w in (1, 2):
        rate, one = r[w]["runs_per_min"], r[w]["run_wall_s"]
        print(f"  {w} worker(s)   {rate:7.1f} runs/min  (one run {one:.2f} s)")
    print(f"  speed-up on 2 workers     {r['speedup']:.2f}x  (target >= 1.8x)")
    ms = 1e3 * r["overhead_per_run_s"]
    print(f"  overhead per run          {ms:.0f} ms (writing rows, scheduling)")
