"""Monte Carlo campaigns: many dispersed runs of one scenario, on local processes or Dask.

* Run ``k`` has seed ``base seed + k``; its dispersions are drawn from that seed (so
  ``citlalli run SCENARIO --seed S --dispersed --out run.rrd`` replays it alone, recorded).
* Workers: a local process pool (``concurrent.futures.ProcessPoolExecutor``, the default) or a
  Dask distributed cluster when a scheduler address is given (``distributed.Client``).
* Each finished run is written at once: ``runs/<k>.json`` (written to a temporary file and
  renamed) and a line appended to ``runs.csv`` (flushed and fsynced). The run files are the
  campaign's truth: ``runs.csv`` is rebuilt from them whenever a campaign (re)starts. A killed
  campaign keeps every finished run; ``resume`` runs only the missing ones, after checking
  that the campaign's definition (scenario values, seeds, duration, code) is unchanged. A
  failing run is recorded with its error and seed and does not stop the campaign.
* :func:`report` writes per-metric statistics (mean, sigma, percentiles, worst runs with their
  seeds), a histogram + CDF PNG per key metric, and the NEES averaged over the runs.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import signal
import sys
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from citlalli.errors import ConfigError, check_range, interrupt_in
from citlalli.jsonio import write_json
from citlalli.scenarios.app.cluster import connect, results_on_cluster

if TYPE_CHECKING:
    from citlalli.scenarios.schema import Scenario

#: The true body's knowledge and the gyro calibration's errors (docs/closed-loop.md).
ESTIMATION_METRICS = (
    "body_knowledge_rms_cross_arcsec",
    "body_knowledge_rms_roll_arcsec",
    "body_nees_mean",
    "gyro_scale_error_ppm",
    "gyro_misalignment_error_mrad",
    "gyro_calibration_nees",
)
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
    *ESTIMATION_METRICS,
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
    *ESTIMATION_METRICS,
)


@dataclass(frozen=True)
class CampaignResult:
    out_dir: Path
    rows: list[dict]
    ran: int  # runs executed by this call (not resumed)
    failed: int  # of those
    wall_s: float

    @property
    def failed_total(self) -> int:
        """Failed runs in the whole campaign, resumed ones included."""
        return sum(r.get("status") != "ok" for r in self.rows)


def _worker_init() -> None:
    """A local worker: one BLAS thread; Ctrl-C is the parent's to handle (the parent stops
    the workers); SIGTERM kills (the parent's handler, inherited by fork, would raise
    inside a run); and the worker dies with its parent, even a parent killed by SIGKILL."""
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)


def _stop_local_workers() -> None:
    """Terminate (then kill) this process's worker processes and reap them."""
    import multiprocessing

    children = multiprocessing.active_children()
    for p in children:
        p.terminate()
    for p in children:
        p.join(timeout=5.0)
        if p.is_alive():
            p.kill()
            p.join(timeout=5.0)


def run_one(
    scenario: str | Scenario,
    index: int,
    base_seed: int,
    duration_s: float | None,
    images: bool | None,
) -> dict:
    """One dispersed run; returns its summary row (never raises: failures are rows too)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    seed = base_seed + index
    t0 = time.perf_counter()
    try:
        from citlalli.scenarios.engine.runner import Runner
        from citlalli.scenarios.schema import load_scenario, with_overrides

        sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
        sc = with_overrides(sc, duration_s, seed, images)
        summary = Runner(sc, dispersed=True).run().to_dict()
        row = {"index": index, "seed": seed, "status": "ok", "error": "", **summary}
    except Exception as exc:  # recorded, never fatal to the campaign
        if (stop := interrupt_in(exc)) is not None:
            raise stop from None  # an interrupt is not a failed run
        row = {
            "index": index,
            "seed": seed,
            "status": "failed",
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=4),
        }
    row["wall_s"] = time.perf_counter() - t0
    return row


def _read_runs(out: Path, repair: bool = False) -> dict[int, dict]:
    """The finished runs, by index. A run file that cannot be read (torn by a kill, damaged
    by hand) is not a finished run: with ``repair`` it is removed, so that it runs again."""
    rows: dict[int, dict] = {}
    runs = out / "runs"
    if repair:
        for p in runs.glob(".*.tmp"):  # a write a kill interrupted
            p.unlink(missing_ok=True)
    for p in runs.glob("*.json"):
        try:
            row = json.loads(p.read_text(encoding="utf-8"))
            index = int(row["index"])
            if p.stem != str(index) or row.get("status") not in ("ok", "failed"):
                raise ValueError(p.name)
            rows[index] = row
        except (ValueError, KeyError, TypeError, UnicodeDecodeError, OSError):
            if repair:
                print(f"citlalli: note: {p} is damaged; that run is done again", file=sys.stderr)
                p.unlink(missing_ok=True)
    return rows


def _write_csv(out: Path, rows: list[dict]) -> None:
    """``runs.csv`` rewritten (atomically) from the run files, which are the campaign's truth."""
    path = out / "runs.csv"
    tmp = out / ".runs.csv.tmp"
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for row in sorted(rows, key=lambda r: r["index"]):
            w.writerow({k: _csv_value(row.get(k, "")) for k in CSV_FIELDS})
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _csv_value(v):
    return "" if v is None or (isinstance(v, float) and not math.isfinite(v)) else v


def _write_row(out: Path, row: dict) -> None:
    write_json(out / "runs" / f"{row['index']}.json", row, indent=1)
    with open(out / "runs.csv", "a", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writerow({k: _csv_value(row.get(k, "")) for k in CSV_FIELDS})
        fh.flush()
        os.fsync(fh.fileno())


def load_rows(out_dir: str | Path) -> list[dict]:
    """All finished runs of a campaign, by index (unreadable run files are left out)."""
    return [row for _, row in sorted(_read_runs(Path(out_dir)).items())]


def campaign_definition(
    sc: Scenario, base_seed: int, duration_s: float | None, images: bool | None
) -> dict:
    """What defines a campaign's runs, each part as a digest (``campaign.json``'s
    ``definition``): a resume must find all of them unchanged."""
    from dataclasses import replace

    import mujoco

    from citlalli import sources_digest

    def digest(text: str) -> str:
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    return {
        # The scenario as loaded (every value, not the file's comments or layout).
        "scenario": digest(repr(replace(sc, source=""))),
        "base_seed": base_seed,
        "duration_s": duration_s,
        "images": images,
        # The code that flies it.
        "citlalli": sources_digest(),  # the version and every source file
        "libraries": f"numpy {np.__version__}, mujoco {mujoco.__version__}",
    }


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
    """Run (or complete, with ``resume``) a campaign of ``n`` runs into ``out_dir``.

    Every argument is checked before anything is written; ``resume`` refuses a campaign
    whose definition (:func:`campaign_definition`) differs from this one's. Interrupted
    (Ctrl-C, SIGTERM), the campaign stops its workers, keeps every finished run and
    re-raises; ``resume`` completes it.
    """
    from citlalli.scenarios.app.cli_args import SEED_MAX
    from citlalli.scenarios.schema import load_scenario, with_overrides

    n = int(check_range("-n", n, 1, 1_000_000))
    workers = int(check_range("--workers", workers, 1, 4096))
    sc = load_scenario(scenario)  # validate everything before starting anything
    with_overrides(sc, duration_s, None, images)
    base = sc.seed if base_seed is None else base_seed
    if not 0 <= base <= SEED_MAX - n:
        raise ConfigError("seed", base, f"an integer from 0 to {SEED_MAX - n} (for {n} runs)")
    out = Path(out_dir)
    meta_path = out / "campaign.json"
    definition = campaign_definition(sc, base, duration_s, images)
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", str(out), "a folder (this is a file)")
    if out.exists() and any(out.iterdir()) and not resume:
        raise ConfigError("--out", str(out), "an empty or new folder (or pass --resume)")
    if resume and out.exists() and any(out.iterdir()):
        _check_resume(meta_path, definition)
    if not sc.dispersions:
        print(
            f"citlalli: note: {scenario} declares no [dispersions]; runs differ by seed only",
            file=sys.stderr,
        )
    client = connect(scheduler) if scheduler else None
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "runs").mkdir(exist_ok=True)
        write_json(
            meta_path,
            {"scenario": str(scenario), "n": n, "definition": definition},
            indent=1,
        )
        done = _read_runs(out, repair=True)
        _write_csv(out, list(done.values()))
        todo = sorted(set(range(n)) - set(done))
        return _fly(sc, todo, n, out, base, duration_s, images, workers, client, progress)
    finally:
        if client is not None:
            client.close()


def _check_resume(meta_path: Path, definition: dict) -> None:
    try:
        old = json.loads(meta_path.read_text(encoding="utf-8"))["definition"]
        if not isinstance(old, dict):
            raise TypeError
    except FileNotFoundError:
        raise ConfigError(
            "--resume", str(meta_path.parent), "a campaign folder (it has no campaign.json)"
        ) from None
    except (ValueError, KeyError, TypeError, UnicodeDecodeError):
        raise ConfigError(
            "--resume", str(meta_path), "a readable campaign.json (it is damaged)"
        ) from None
    for key, value in definition.items():
        if old.get(key) != value:
            what = {
                "scenario": "the scenario's values",
                "citlalli": "citlalli's code",
                "libraries": "the libraries",
            }.get(key, key)
            raise ConfigError(
                f"--resume ({key})", value,
                f"the campaign's own {old.get(key)!r}: {what} changed since it started, and "
                "its runs would mix two configurations (start a new campaign in a new folder)",
            )  # fmt: skip


def _fly(sc, todo, n, out, base, duration_s, images, workers, client, progress):
    t0 = time.perf_counter()
    ran = failed = 0
    args = [(sc, k, base, duration_s, images) for k in todo]

    def finished(row):
        nonlocal ran, failed
        _write_row(out, row)
        ran += 1
        failed += row["status"] != "ok"
        if progress:
            _bar(n - len(todo) + ran, n, failed, t0)

    workers = min(workers, max(1, len(todo)))
    try:
        if client is not None:
            for r in results_on_cluster(client, run_one, args, "campaign", in_order=False):
                finished(r)
        elif workers == 1:
            for a in args:
                finished(run_one(*a))
        else:
            pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)
            try:
                pending = {pool.submit(run_one, *a) for a in args}
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        finished(fut.result())
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                _stop_local_workers()
                raise
            pool.shutdown()
    except BaseException as exc:
        if progress:
            print(file=sys.stderr)
        kept = n - len(todo) + ran
        exc.add_note(
            f"{kept} of {n} runs are finished and kept in {out}; "
            "the same command with --resume completes the campaign"
        )
        raise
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
        lo, hi = nees_band(len(nees))
        stats["nees_band_95"] = [lo, hi]
        stats["nees_in_band"] = bool(lo <= stats["nees_averaged_over_runs"] <= hi)
        stats["runs_with_nees_above_3x"] = int(sum(x > 9.0 for x in nees))
    return stats


def nees_band(runs: int, dof: int = 3, probability: float = 0.95) -> tuple[float, float]:
    """The two-sided chi-square band of an NEES averaged over ``runs`` independent runs of a
    consistent filter: ``chi2(dof * runs) / runs`` (Bar-Shalom, Li & Kirubarajan, *Estimation
    with Applications to Tracking and Navigation*, 2001, sec. 5.4). A run's own mean NEES
    averages many correlated frames, so the band is conservative for it.

    >>> [round(x, 2) for x in nees_band(16)]
    [1.92, 4.31]
    """
    from scipy.stats import chi2

    a = (1.0 - probability) / 2.0
    return float(chi2.ppf(a, dof * runs) / runs), float(chi2.ppf(1.0 - a, dof * runs) / runs)


def report(out_dir: str | Path) -> dict:
    """Write ``report.json`` and one PNG per key metric; returns the statistics."""
    out = Path(out_dir)
    rows = load_rows(out)
    stats = statistics(rows)
    write_json(out / "report.json", stats, indent=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from citlalli.palette import SERIES, hex_

    c_hist, c_cdf = hex_(SERIES[0]), hex_(SERIES[1])  # the recording's first two hues
    ok = [r for r in rows if r.get("status") == "ok"]
    for m in KEY_METRICS:
        v = np.array([r[m] for r in ok if r.get(m) is not None and math.isfinite(r[m])])
        if len(v) == 0:
            continue
        fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.2))
        a.hist(v, bins=min(30, max(5, len(v) // 3)), color=c_hist)
        a.set_xlabel(m)
        a.set_ylabel("runs")
        xs = np.sort(v)
        b.plot(xs, np.arange(1, len(xs) + 1) / len(xs), drawstyle="steps-post", color=c_cdf)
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
    print("  {:<32} {:>9} {:>9} {:>9} {:>9} {:>9}  worst runs (seed)".format(*head))
    for m in KEY_METRICS:
        s = stats.get(m)
        if not s:
            continue
        worst = ", ".join(f"{w['value']:.3g} ({w['seed']})" for w in s["worst"])
        cells = (m, s["mean"], s["sigma"], s["p5"], s["p50"], s["p95"])
        print("  {:<32} {:9.3g} {:9.3g} {:9.3g} {:9.3g} {:9.3g}  ".format(*cells) + worst)
    if "nees_averaged_over_runs" in stats:
        nees = stats["nees_averaged_over_runs"]
        lo, hi = stats["nees_band_95"]
        where = "inside" if stats["nees_in_band"] else "OUTSIDE"
        print(
            f"  attitude NEES averaged over runs: {nees:.2f} (3 expected; {where} the 95 % band "
            f"{lo:.2f}-{hi:.2f} for {stats['ok']} runs; {stats['runs_with_nees_above_3x']} runs "
            "above 9)"
        )
