"""The command line: what a user types."""

import json

import pytest

from citlalli.scenarios.app.cli import main


def test_demo_json_reports_momentum_bookkeeping(capsys):
    assert main(["demo", "--duration-s", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["duration_s"] - 5.0) < 1e-9
    assert out["momentum_bookkeeping_error_rel"] < 1e-6
    assert set(out["max_disturbance_torque_n_m"]) == {
        "gravity_gradient",
        "aerodynamic",
        "solar_pressure",
        "magnetic",
    }


def test_bench_dynamics_prints_figures(capsys):
    assert main(["bench", "dynamics", "--duration-s", "2"]) == 0
    assert "real-time factor" in capsys.readouterr().out


def test_render_writes_image_and_truth(tmp_path, capsys):
    import cv2
    import numpy as np

    out, truth = tmp_path / "f.png", tmp_path / "t.json"
    rc = main(
        [
            "render",
            "--ra-deg",
            "56.75",
            "--dec-deg",
            "24.1",
            "--roll-deg",
            "15",
            "--width",
            "640",
            "--height",
            "480",
            "--fov-deg",
            "12",
            "--mag-limit",
            "6.5",
            "--grid",
            "--seed",
            "2",
            "--out",
            str(out),
            "--truth",
            str(truth),
        ]
    )
    assert rc == 0
    img = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert img.shape == (480, 640) and img.dtype == np.uint16
    data = json.loads(truth.read_text())
    assert data["roll_deg"] == 15.0 and len(data["stars"]) > 10
    assert any(s["hip"] == 17702 for s in data["stars"])  # Alcyone
    assert all(-0.5 <= s["u"] <= 639.5 and s["mag"] <= 6.5 for s in data["stars"])


@pytest.mark.parametrize(
    "extra, out_name, message",
    [
        (["--fov-deg", "0"], "a.png", "--fov-deg"),
        (["--width", "0"], "a.png", "--width"),
        (["--preset", "nope"], "a.png", "camera.preset"),
        (["--mag-limit", "25"], "a.png", "mag-limit"),
        ([], "a.jpg", "--out"),
    ],
)
def test_render_bad_input_is_a_clear_error_not_a_traceback(
    tmp_path, capsys, extra, out_name, message
):
    args = ["render", "--ra-deg", "0", "--dec-deg", "0", *extra, "--out", str(tmp_path / out_name)]
    assert main(args) == 2
    assert message in capsys.readouterr().err


def test_run_and_montecarlo_refuse_unusable_outputs_with_a_message(tmp_path, capsys):
    assert main(["run", "lis-to-tracking", "--duration-s", "1", "--out", "/proc/nope/run.rrd"]) == 2
    assert "writable folder" in capsys.readouterr().err
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["montecarlo", "lis-to-tracking", "-n", "1", "--out", str(afile)]) == 2
    assert "a folder" in capsys.readouterr().err
    assert main(["run", "no-such.toml"]) == 2
    assert "existing .toml" in capsys.readouterr().err


def test_bench_vs_basilisk_refuses_what_it_cannot_run(tmp_path, capsys):
    import importlib.util

    assert main(["bench", "run", "--vs-basilisk", str(tmp_path / "missing.py")]) == 2
    assert "scenarioAttitudeFeedbackRW" in capsys.readouterr().err
    if importlib.util.find_spec("Basilisk") is None:
        script = tmp_path / "scenarioAttitudeFeedbackRW.py"
        script.write_text("def run(*a): pass\n")
        assert main(["bench", "run", "--vs-basilisk", str(script)]) == 2
        assert 'pip install "citlalli[basilisk]"' in capsys.readouterr().err


def test_the_basilisk_twin_has_our_spacecraft_parameters():
    """The twin's parameters are lis-to-tracking's (no Basilisk needed)."""
    import numpy as np

    from citlalli.scenarios.app.bench.basilisk_twin import twin_parameters

    p = twin_parameters()
    inertia = np.asarray(p["inertia_b"])
    assert p["mass_kg"] == pytest.approx(4.0)
    np.testing.assert_allclose(inertia, inertia.T, atol=1e-12)
    assert (np.linalg.eigvalsh(inertia) > 0).all() and 0.005 < inertia[0, 0] < 0.05
    axes = np.array([w["axis_b"] for w in p["wheels"]])
    assert axes.shape == (4, 3)
    np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0)
    assert np.linalg.matrix_rank(axes) == 3  # a pyramid: any three span the body
    assert p["imu_hz"] == 125.0 and p["st_hz"] == 5.0 and p["dt_s"] == 0.1
    assert p["duration_s"] == 240.0 and p["K"] > 0 and p["P"] > 0
    assert _slew_angle_deg(p) == pytest.approx(41.18, abs=0.01)


def _slew_angle_deg(p: dict) -> float:
    """The angle (deg) between the twin's initial attitude and its slew target."""
    import math

    import numpy as np

    cos_half = abs(float(np.asarray(p["q_ib0"]) @ np.asarray(p["q_target_ib"])))
    return math.degrees(2.0 * math.acos(min(cos_half, 1.0)))


@pytest.mark.slow
def test_the_basilisk_twin_flies_our_spacecraft_to_the_target(tmp_path):
    """With Basilisk installed, the twin runs (a child interpreter, as the benchmark runs it)
    the whole scenario and ends near the slew's target, 41 deg from the start: within 3 deg
    (docs/closed-loop.md: 1.6 deg, Basilisk's mrpFeedback having no wheel-friction
    feed-forward). Skipped without Basilisk."""
    pytest.importorskip("Basilisk", reason="Basilisk (citlalli[basilisk]) is not installed")
    import subprocess
    import sys

    from citlalli.scenarios.app.bench.basilisk_twin import twin_parameters

    p = twin_parameters()
    path = tmp_path / "twin.json"
    path.write_text(json.dumps(p))
    res = subprocess.run(
        [sys.executable, "-m", "citlalli.scenarios.app.bench.basilisk_twin", str(path), "1"],
        capture_output=True,
        text=True,
        check=True,
    )
    ((wall, simulated, pointing_deg),) = json.loads(res.stdout.strip().splitlines()[-1])
    assert simulated == pytest.approx(p["duration_s"]) and wall > 0
    assert 0 <= pointing_deg < 3.0 < _slew_angle_deg(p)
