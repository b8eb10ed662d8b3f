"""Monte Carlo campaigns: many dispersed runs of one scenario, on local processes or Dask.

* Run ``k`` has seed ``base seed + k``; its dispersions are drawn from that seed (so
  ``citlalli run SCENARIO --seed S --dispersed --out run.rrd`` replays it alone, recorded).
* Workers: a local process pool (``concurrent.futures.ProcessPoolExecutor``, the default) or a
  Dask distributed cluster when a scheduler address is given (``distributed.Client``).
* Each finished run is written at once: ``runs/<k>.json`` (written to a temporary file and
  renamed) and a line appended to ``runs.csv`` (flushed and fsynced). A killed campaign keeps
  every finished run; ``resume`` runs only the missing ones. A failing run is recorded with its
  error and seed and does not stop the campaign.
* :func:`report` writes per-metric statistics (mean, sigma, percentiles, worst runs with their
  seeds), a histogram + CDF PNG per key metric, and the NEES averaged over the runs.
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from citlalli.errors import ConfigError, check_range

#: Summary fields written as CSV columns (the full summary is in the JSON).
CSV_FIELDS = (
    "index",
    "seed",
    "status",
    "error",
    "duration_s",
    "time_to_first_fix_s",
    "handoffs_lis_to_tracking",
    "handoffs_tracking_to_lis",
    "tracking_fraction",
    "knowledge_rms_cross_arcsec",
    "knowledge_rms_roll_arcsec",
    "knowledge_max_arcsec",
    "pointing_rms_deg",
    "nees_mean",
    "wheel_saturation_fraction",
    "real_time_factor",
    "wall_s",
)
#: Metrics the report summarizes and plots (lower is better for the "worst runs").
KEY_METRICS = (
    "knowledge_rms_cross_arcsec",
    "knowledge_rms_roll_arcsec",
    "knowledge_max_arcsec",
    "time_to_first_fix_s",
    "pointing_rms_deg",
    "nees_mean",
)


@dataclass(frozen=True)
class CampaignResult:
    out_dir: Path
    rows: list[dict]
    ran: int  # runs executed by this call (not resumed)
    failed: int
    wall_s: float


def _worker_init() -> None:
    os.environ["OPENBLAS_NUM_THREADS"] = "1"


def run_one(
    scenario: str, index: int, base_seed: int, duration_s: float | None, images: bool
) -> dict:
    """One dispersed run; returns its summary row (never raises: failures are rows too)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    seed = base_seed + index
    t0 = time.perf_counter()
    try:
        from citlalli.scenarios.runner import Runner
        from citlalli.scenarios.schema import load_scenario, with_overrides

        sc = with_overrides(load_scenario(scenario), duration_s, seed, images)
        summary = Runner(sc, dispersed=True).run().to_dict()
        row = {"index": index, "seed": seed, "status": "ok", "error": "", **summary}
    except Exception as exc:  # recorded, never fatal to the campaign
        row = {
            "index": index,
            "seed": seed,
            "status": "failed",
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=4),
        }
    row["wall_s"] = time.perf_counter() - t0
    return row


def _done_indices(out: Path) -> set[int]:
    done = set()
    for p in (out / "runs").glob("*.json"):
        try:
            done.add(int(json.loads(p.read_text())["index"]))
        except (ValueError, KeyError, json.JSONDecodeError):
            p.unlink(missing_ok=True)  # a torn file: run it again
    return done


def _write_row(out: Path, row: dict) -> None:
    runs = out / "runs"
    tmp = runs / f".{row['index']}.json.tmp"
    tmp.write_text(json.dumps(row, indent=1, default=float))
    os.replace(tmp, runs / f"{row['index']}.json")
    csv_path = out / "runs.csv"
    new = not csv_path.exists()
    with open(csv_path, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerow({k: row.get(k, "") for k in CSV_FIELDS})
        fh.flush()
        os.fsync(fh.fileno())


def load_rows(out_dir: str | Path) -> list[dict]:
    """All finished runs of a campaign, by index."""
    rows = [json.loads(p.read_text()) for p in Path(out_dir, "runs").glob("*.json")]
    return sorted(rows, key=lambda r: r["index"])


def run_campaign(
    scenario: str,
    n: int,
    out_dir: str | Path,
    workers: int = 1,
    scheduler: str | None = None,
    duration_s: float | None = None,
    images: bool = False,
    resume: bool = False,
    base_seed: int | None = None,
    progress: bool = False,
) -> CampaignResult:
    """Run (or complete, with ``resume``) a campaign of ``n`` runs into ``out_dir``."""
    from citlalli.scenarios.schema import load_scenario

    check_range("-n", n, 1, 1_000_000)
    check_range("--workers", workers, 1, 4096)
    sc = load_scenario(scenario)  # validate before starting anything
    if not sc.dispersions:
        print(
            f"citlalli: note: {scenario} declares no [dispersions]; runs differ by seed only",
            file=sys.stderr,
        )
    base = sc.seed if base_seed is None else base_seed
    out = Path(out_dir)
    meta_path = out / "campaign.json"
    meta = {
        "scenario": str(scenario),
        "n": n,
        "base_seed": base,
        "duration_s": duration_s,
        "images": images,
    }
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", str(out), "a folder (this is a file)")
    if out.exists() and any(out.iterdir()) and not resume:
        raise ConfigError("--out", str(out), "an empty or new folder (or pass --resume)")
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    if resume and meta_path.is_file():
        old = json.loads(meta_path.read_text())
        for k in ("scenario", "base_seed", "duration_s", "images"):
            if old.get(k) != meta[k]:
                raise ConfigError(
                    f"--resume ({k})", meta[k], f"the campaign's own value {old.get(k)!r}"
                )
    meta_path.write_text(json.dumps(meta, indent=1))
    todo = sorted(set(range(n)) - _done_indices(out))
    t0 = time.perf_counter()
    ran = failed = 0
    args = [(str(scenario), k, base, duration_s, images) for k in todo]

    def finished(row):
        nonlocal ran, failed
        _write_row(out, row)
        ran += 1
        failed += row["status"] != "ok"
        if progress:
            _bar(n - len(todo) + ran, n, failed, t0)

    if scheduler:
        from distributed import Client, as_completed

        with Client(scheduler) as client:
            futures = [client.submit(run_one, *a, pure=False) for a in args]
            for fut in as_completed(futures):
                finished(fut.result())
    elif workers == 1:
        for a in args:
            finished(run_one(*a))
    else:
        with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init) as pool:
            pending = {pool.submit(run_one, *a) for a in args}
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    finished(fut.result())
    if progress:
        print(file=sys.stderr)
    return CampaignResult(out, load_rows(out), ran, failed, time.perf_counter() - t0)


def _bar(done: int, total: int, failed: int, t0: float) -> None:
    frac = done / total
    k = int(30 * frac)
    print(
        f"\rcampaign [{'#' * k}{'.' * (30 - k)}] {done}/{total} runs, {failed} failed, "
        f"{time.perf_counter() - t0:6.1f} s",
        end="",
        file=sys.stderr,
        flush=True,
    )


def statistics(rows: list[dict]) -> dict:
    """Per-metric mean, sigma, percentiles and the worst runs (with their seeds)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    stats = {
        "runs": len(rows),
        "ok": len(ok),
        "failed": [
            {"index": r["index"], "seed": r["seed"], "error": r["error"]}
            for r in rows
            if r["status"] != "ok"
        ],
    }
    for m in KEY_METRICS:
        vals = [(r[m], r) for r in ok if r.get(m) is not None and math.isfinite(r[m])]
        if not vals:
            continue
        v = np.array([x for x, _ in vals])
        worst = sorted(vals, key=lambda xr: -xr[0])[:3]
        stats[m] = {
            "mean": float(v.mean()),
            "sigma": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
            "p5": float(np.percentile(v, 5)),
            "p50": float(np.percentile(v, 50)),
            "p95": float(np.percentile(v, 95)),
            "max": float(v.max()),
            "worst": [
                {"index": r["index"], "seed": r["seed"], "value": float(x)} for x, r in worst
            ],
        }
    nees = [r["nees_mean"] for r in ok if r.get("nees_mean") is not None]
    if nees:
        stats["nees_averaged_over_runs"] = float(np.mean(nees))
    return stats


def report(out_dir: str | Path) -> dict:
    """Write ``report.json`` and one PNG per key metric; returns the statistics."""
    out = Path(out_dir)
    rows = load_rows(out)
    stats = statistics(rows)
    (out / "report.json").write_text(json.dumps(stats, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r.get("status") == "ok"]
    for m in KEY_METRICS:
        v = np.array([r[m] for r in ok if r.get(m) is not None and math.isfinite(r[m])])
        if len(v) == 0:
            continue
        fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.2))
        a.hist(v, bins=min(30, max(5, len(v) // 3)), color="#4a6fb5")
        a.set_xlabel(m)
        a.set_ylabel("runs")
        xs = np.sort(v)
        b.plot(xs, np.arange(1, len(xs) + 1) / len(xs), drawstyle="steps-post", color="#c0602a")
        b.set_xlabel(m)
        b.set_ylabel("CDF")
        fig.suptitle(f"{m}: {len(v)} runs, mean {v.mean():.3g}, p95 {np.percentile(v, 95):.3g}")
        fig.tight_layout()
        fig.savefig(out / f"{m}.png", dpi=90)
        plt.close(fig)
    return stats


def print_report(stats: dict) -> None:
    print(f"runs: {stats['runs']} ({stats['ok']} ok, {len(stats['failed'])} failed)")
    for f in stats["failed"][:5]:
        print(f"  failed run {f['index']} (seed {f['seed']}): {f['error']}")
    head = ("metric", "mean", "sigma", "p5", "p50", "p95")
    print("  {:<28} {:>9} {:>9} {:>9} {:>9} {:>9}  worst runs (seed)".format(*head))
    for m in KEY_METRICS:
        s = stats.get(m)
        if not s:
            continue
        worst = ", ".join(f"{w['value']:.3g} ({w['seed']})" for w in s["worst"])
        cells = (m, s["mean"], s["sigma"], s["p5"], s["p50"], s["p95"])
        print("  {:<28} {:9.3g} {:9.3g} {:9.3g} {:9.3g} {:9.3g}  ".format(*cells) + worst)
    if "nees_averaged_over_runs" in stats:
        nees = stats["nees_averaged_over_runs"]
        print(f"  attitude NEES averaged over runs: {nees:.2f} (3 expected)")
