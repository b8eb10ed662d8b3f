"""Monte Carlo campaigns: parallel == serial, kill and resume, Dask, failures, report."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.scenarios.app.montecarlo import report, run_campaign, run_one
from citlalli.scenarios.dispersions import parse_dispersions
from citlalli.scenarios.engine.runner import Runner
from citlalli.scenarios.schema import load_scenario, with_overrides

DURATION = 8.0
VOLATILE = {"wall_s", "real_time_factor"}


def comparable(rows):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


@pytest.fixture(scope="module")
def serial_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return run_campaign("lis-to-tracking", 4, out, workers=1, duration_s=DURATION).rows


def test_two_local_workers_give_the_serial_rows(serial_rows, tmp_path):
    res = run_campaign("lis-to-tracking", 4, tmp_path / "par", workers=2, duration_s=DURATION)
    assert res.ran == 4 and res.failed == 0
    assert comparable(res.rows) == comparable(serial_rows)
    assert len({r["seed"] for r in res.rows}) == 4
    # dispersions make the runs differ
    assert len({r["knowledge_rms_cross_arcsec"] for r in res.rows}) == 4


def test_a_run_replays_alone_from_its_seed(serial_rows):
    row = serial_rows[2]
    sc = with_overrides(load_scenario("lis-to-tracking"), DURATION, row["seed"], False)
    s = Runner(sc, dispersed=True).run().to_dict()
    assert s["knowledge_rms_cross_arcsec"] == row["knowledge_rms_cross_arcsec"]
    assert s["peak_wheel_speed_rpm"] == row["peak_wheel_speed_rpm"]


@pytest.mark.slow
def test_killed_campaign_resumes_without_losing_or_repeating(tmp_path):
    out = tmp_path / "camp"
    cmd = [
        sys.executable,
        "-m",
        "citlalli.scenarios.app.cli",
        "montecarlo",
        "lis-to-tracking",
        "-n",
        "8",
        "--workers",
        "1",
        "--duration-s",
        "20",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "runs").glob("*.json"))) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {p.name: p.read_text() for p in (out / "runs").glob("*.json")}
    assert 2 <= len(before) < 8
    res = run_campaign("lis-to-tracking", 8, out, workers=1, duration_s=20.0, resume=True)
    assert res.ran == 8 - len(before)
    after = {p.name: p.read_text() for p in (out / "runs").glob("*.json")}
    assert sorted(int(Path(n).stem) for n in after) == list(range(8))
    for name, text in before.items():  # nothing finished was lost or rewritten
        assert after[name] == text
    lines = (out / "runs.csv").read_text().strip().splitlines()
    assert len(lines) - 1 == 8  # header + one line per run, none twice
    with pytest.raises(ConfigError, match="--out"):
        run_campaign("lis-to-tracking", 8, out, duration_s=20.0)  # not empty, no --resume


@pytest.mark.slow
def test_campaign_through_a_dask_local_cluster(serial_rows, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as c:
        res = run_campaign(
            "lis-to-tracking",
            4,
            tmp_path / "dask",
            scheduler=c.scheduler_address,
            duration_s=DURATION,
        )
    assert res.ran == 4
    assert comparable(res.rows) == comparable(serial_rows)


def test_failing_runs_are_recorded_and_the_campaign_goes_on(tmp_path):
    sc_path = tmp_path / "fragile.toml"
    text = Path(load_scenario("lis-to-tracking").source).read_text()
    text += '\n[dispersions.distortion_k1]\ndist = "normal"\nsigma = 0.0\n'
    sc_path.write_text(
        text.replace(
            '[dispersions.inertia_rel]\ndist = "normal"\nsigma = 0.05',
            # Draws below -1 (a negative mass spread) make the run fail on half of the seeds.
            '[dispersions.inertia_rel]\ndist = "uniform"\nlow = -1.5\nhigh = 1.0',
        )
    )
    res = run_campaign(str(sc_path), 10, tmp_path / "f", workers=2, duration_s=4.0)
    assert res.ran == 10
    failed = [r for r in res.rows if r["status"] == "failed"]
    assert failed and all(r["error"] and r["seed"] == r["index"] + 1 for r in failed)
    assert any(r["status"] == "ok" for r in res.rows)
    stats = report(tmp_path / "f")
    assert len(stats["failed"]) == len(failed)


def test_report_statistics_and_figures(serial_rows, tmp_path):
    out = tmp_path / "rep"
    (out / "runs").mkdir(parents=True)
    for r in serial_rows:
        (out / "runs" / f"{r['index']}.json").write_text(json.dumps(r))
    stats = report(out)
    s = stats["knowledge_rms_cross_arcsec"]
    assert s["p5"] <= s["p50"] <= s["p95"] <= s["max"] and len(s["worst"]) == 3
    assert s["worst"][0]["value"] == s["max"] and "seed" in s["worst"][0]
    assert "nees_averaged_over_runs" in stats
    assert (out / "report.json").is_file() and (
        out / "knowledge_rms_cross_arcsec.png"
    ).stat().st_size > 1000


def test_run_one_never_raises():
    row = run_one("no-such-scenario", 0, 1, 1.0, False)
    assert row["status"] == "failed" and "no-such-scenario" in row["error"]


def test_bad_dispersions_name_the_field():
    with pytest.raises(ConfigError, match="dispersions.wobble"):
        parse_dispersions({"wobble": {"dist": "normal", "sigma": 1.0}})
    with pytest.raises(ConfigError, match=r"dispersions.gyro_bias_deg_per_h.dist.*normal, uniform"):
        parse_dispersions({"gyro_bias_deg_per_h": {"dist": "cauchy"}})
    with pytest.raises(ConfigError, match=r"dispersions.com_offset_mm.sigma.*3 numbers"):
        parse_dispersions({"com_offset_mm": {"dist": "normal", "sigma": [1.0, 2.0]}})
    with pytest.raises(ConfigError, match=r"dispersions.focal_length_rel.high"):
        parse_dispersions({"focal_length_rel": {"dist": "uniform", "low": 0.1, "high": 0.0}})


def test_config_errors_cross_process_boundaries():
    """A worker's ConfigError reaches the parent whole (it used to break the process pool)."""
    import pickle

    from citlalli.errors import ConfigError

    e = pickle.loads(pickle.dumps(ConfigError("gyro.rate_hz", -1.0, "> 0", "x.toml")))
    assert (e.field, e.value, e.allowed, e.source) == ("gyro.rate_hz", -1.0, "> 0", "x.toml")
    assert str(e) == "x.toml: gyro.rate_hz = -1.0 is not allowed; allowed: > 0"


def test_inertia_dispersion_always_gives_a_physical_body():
    """Dispersing the inertia's entries gave impossible bodies in 4 % of the runs (the 3U bus's
    smallest moment is a sixth of the others); dispersing the mass distribution never does."""
    from citlalli.scenarios.engine.build import disperse_inertia
    from citlalli.sim.model import CubeSatConfig, body_inertia, build_model

    built = build_model(CubeSatConfig())
    nominal = body_inertia(built.model, built.bus_id)
    rng = np.random.default_rng(0)
    changes = []
    for _ in range(2000):
        inertia = disperse_inertia(nominal, rng.standard_normal(3) * 0.05)
        moments = np.linalg.eigvalsh(inertia)
        assert moments[0] > 0 and moments[0] + moments[1] >= moments[2]
        changes.append(np.diag(inertia) / np.diag(nominal) - 1.0)
    # Of the order of the draws: a few per cent on every axis.
    assert 0.02 < np.std(changes, axis=0).min() and np.std(changes, axis=0).max() < 0.06
