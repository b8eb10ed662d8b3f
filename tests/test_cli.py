"""The command line: what a user types."""

import json

from citlalli.scenarios.cli import main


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
