"""The plain-Python reference loop against the compiled one, and estimator and controller
plugins (which fly in the reference loop)."""

import textwrap
from pathlib import Path

import numpy as np
import pytest

from citlalli.errors import ConfigError, PluginError
from citlalli.scenarios.engine import state as L
from citlalli.scenarios.engine.backend import CompiledLoop
from citlalli.scenarios.engine.reference import ReferenceLoop
from citlalli.scenarios.engine.runner import Runner
from citlalli.scenarios.schema import builtin_scenarios, load_scenario, with_overrides

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _both(sc, solver):
    runs = {loop: Runner(sc, solver=solver, loop=loop) for loop in ("compiled", "reference")}
    return {loop: (r.run(), r) for loop, r in runs.items()}


def _assert_same(runs):
    (a, ra), (b, rb) = runs["compiled"], runs["reference"]
    assert isinstance(ra.loop, CompiledLoop) and isinstance(rb.loop, ReferenceLoop)
    ca, cb = ra.records, rb.records
    n = ca.frame_n[0]
    assert n == cb.frame_n[0] > 0
    # Bit-identical: the same kernels in the same order (docs/plugins.md).
    np.testing.assert_array_equal(ca.frames[:n], cb.frames[:n])
    np.testing.assert_array_equal(ra.world.data.qpos, rb.world.data.qpos)
    np.testing.assert_array_equal(ra.world.data.qvel, rb.world.data.qvel)
    np.testing.assert_array_equal(ra.estimator.state, rb.estimator.state)
    np.testing.assert_array_equal(ca.pointing, cb.pointing)
    np.testing.assert_array_equal(ca.peak, cb.peak)
    lc = [L.LS_FIRST_FIX, L.LS_CTRL, L.LS_SAT]
    np.testing.assert_array_equal(ca.ls[lc], cb.ls[lc])
    assert ca.ls[L.LS_T_EST] == rb.loop.t_est
    np.testing.assert_array_equal(ca.ls[L.LS_W_MEAS : L.LS_W_MEAS + 3], rb.loop.w_meas)
    da, db = a.to_dict(), b.to_dict()
    for k in ("real_time_factor", "wall_s", "loop"):
        da.pop(k), db.pop(k)
    assert da == db


@pytest.mark.parametrize("name", sorted(builtin_scenarios()))
@pytest.mark.parametrize("images", [False, True], ids=["vectors", "images"])
def test_reference_loop_equals_the_compiled_loop(name, images, solver):
    sc = with_overrides(load_scenario(name), duration_s=60.0, images=images)
    _assert_same(_both(sc, solver))


def test_reference_loop_equals_the_compiled_loop_with_a_long_latency(solver):
    """Outputs that arrive three frames late: snapshots, updates and replays in both loops."""
    from dataclasses import replace

    sc = with_overrides(load_scenario("lis-to-tracking"), duration_s=30.0, images=False)
    sc = replace(sc, star_tracker=replace(sc.star_tracker, latency_s=0.19))
    _assert_same(_both(sc, solver))


#: A TLE (the ISS's, 2024-01-01): an orbit SGP4 propagates, in Python, in both loops.
TLE = (
    "1 25544U 98067A   24001.50000000  .00016717  00000-0  10270-3 0  9001",
    "2 25544  51.6416 247.4627 0006703 130.5360 325.0288 15.50377579999999",
)


def _faulted(name: str, faults, duration_s: float, images: bool):
    from dataclasses import replace

    from citlalli.scenarios.schema import Fault

    sc = with_overrides(load_scenario(name), duration_s=duration_s, images=images)
    return replace(sc, faults=tuple(Fault(**f) for f in faults))


@pytest.mark.parametrize("images", [False, True], ids=["vectors", "images"])
def test_reference_loop_equals_the_compiled_loop_through_a_gyro_spike(images, solver):
    """A 2 deg/s spike for 0.5 s at 6 s: the estimate jumps off and is re-anchored."""
    spike = {"t_s": 6.0, "kind": "gyro_spike", "duration_s": 0.5, "magnitude_deg_s": 2.0}
    sc = _faulted("lis-to-tracking", [spike], 15.0, images)
    runs = _both(sc, solver)
    _assert_same(runs)
    assert sc.faults[0].kind == "gyro_spike"


@pytest.mark.parametrize("images", [False, True], ids=["vectors", "images"])
def test_reference_loop_equals_the_compiled_loop_through_a_blinding(images, solver):
    """The tracker blinded from 5 s to 9 s (every frame saturated), in vector mode too."""
    blind = {"t_s": 5.0, "kind": "tracker_blinded", "duration_s": 4.0}
    runs = _both(_faulted("lis-to-tracking", [blind], 15.0, images), solver)
    _assert_same(runs)
    s = runs["compiled"][0]
    assert s.reasons["SATURATED"] == 20  # 4 s at 5 Hz
    assert s.handoffs_tracking_to_lis >= 1  # lost, then found again
    assert s.mode_sequence[-1][1] == "TRACKING"


def test_reference_loop_equals_the_compiled_loop_through_a_wheel_failure_mid_run(solver):
    """Wheel 2 seizes at 10 s of 20: both loops re-allocate over the three healthy wheels at
    the same tick."""
    stuck = {"t_s": 10.0, "kind": "wheel_failure", "wheel": 1, "failure": "stuck"}
    runs = _both(_faulted("wheel-failure", [stuck], 20.0, False), solver)
    _assert_same(runs)
    for _, r in runs.values():
        assert abs(r.world.wheels.speeds_rad_s[1]) < 1e-5  # seized (rad/s)
        assert np.abs(r.parts.allocator.A_pinv[1]).max() < 1e-12  # no torque asked of it


@pytest.mark.parametrize("images", [False, True], ids=["vectors", "images"])
def test_reference_loop_equals_the_compiled_loop_on_an_sgp4_orbit(images, solver):
    from citlalli.scenarios.schema import parse_scenario

    d = {"name": "tle", "duration_s": 10.0, "epoch_utc": "2024-01-01T12:00:00Z"}
    d |= {"orbit": {"tle": list(TLE)}, "star_tracker": {"images": images}}
    d |= {"initial": {"ra_deg": 0.0, "dec_deg": 60.0}}
    runs = _both(parse_scenario(d, "tle.toml"), solver)
    _assert_same(runs)
    assert not runs["compiled"][1].loop.kepler  # Python propagates it


def _write(tmp_path, name, text):
    (tmp_path / name).write_text(textwrap.dedent(text))


def _scenario(tmp_path, tables: str, duration=20.0, images=False):
    from citlalli.scenarios.schema import load_scenario

    p = tmp_path / "s.toml"
    base = (EXAMPLES / "python-tracker.toml").read_text()
    base = base.replace(
        'plugin = "python_tracker:MyTracker"\n\n[star_tracker.options]\nsigma_k = 5.0\n', ""
    )
    base = base.replace("[controller]\n", textwrap.dedent(tables) + "\n[controller]\n", 1)
    p.write_text(base)
    return with_overrides(load_scenario(str(p)), duration_s=duration, images=images)


def test_built_in_classes_as_plugins_give_the_compiled_numbers(tmp_path, solver):
    """The MEKF and the timeline controller named as plugins (subclasses, so the reference loop
    flies them through their public methods) give the compiled loop's run."""
    _write(
        tmp_path,
        "same.py",
        """
        from citlalli.estimators.mekf import MEKF
        from citlalli.scenarios.control.controller import TimelineController
        class MyMEKF(MEKF):
            def __init__(self, context):
                super().__init__(context.default)
        class MyController(TimelineController):
            pass
        """,
    )
    sc = _scenario(tmp_path, '[estimator]\nplugin = "same:MyMEKF"\n', duration=40.0)
    from dataclasses import replace

    from citlalli.scenarios.plugins import PluginChoice

    sc = replace(sc, controller_plugin=PluginChoice("same:MyController"))
    plug = Runner(sc, solver=solver)
    assert plug.loop.name == "reference"
    a = plug.run()
    builtin = replace(sc, estimator=PluginChoice(), controller_plugin=PluginChoice())
    ref = Runner(builtin, solver=solver)
    assert ref.loop.name == "compiled"
    b = ref.run()
    np.testing.assert_array_equal(plug.records.frames, ref.records.frames)
    np.testing.assert_array_equal(plug.world.data.qpos, ref.world.data.qpos)
    assert a.estimator == "same:MyMEKF" and b.estimator == "builtin"


def test_the_estimator_example_flies_lis_to_tracking(solver):
    sc = with_overrides(
        load_scenario(str(EXAMPLES / "estimator-plugin.toml")), duration_s=30.0, images=False
    )
    r = Runner(sc, solver=solver)
    s = r.run()
    assert s.loop == "reference" and s.estimator.endswith(":GyroResetEstimator")
    assert s.time_to_first_fix_s is not None and s.handoffs_lis_to_tracking == 1
    # No bias estimation: each frame's attitude, drifted over 0.2 s by the gyro.
    assert s.knowledge_rms_cross_arcsec < 20 and 0.5 < s.nees_mean < 10


def test_the_controller_example_holds_the_first_attitude(solver):
    sc = with_overrides(
        load_scenario(str(EXAMPLES / "controller-plugin.toml")), duration_s=60.0, images=False
    )
    s = Runner(sc, solver=solver).run()
    assert s.loop == "reference" and s.controller.endswith(":HoldController")
    assert s.time_to_first_fix_s is not None and s.pointing_rms_deg is not None
    assert s.pointing_rms_deg < 0.2  # it stops the initial drift, then holds
    assert s.knowledge_rms_cross_arcsec < 10


def test_a_compiled_loop_cannot_fly_a_plugin(tmp_path, solver):
    sc = _scenario(tmp_path, '[estimator]\nplugin = "gyro_reset_estimator:GyroResetEstimator"\n')
    (tmp_path / "gyro_reset_estimator.py").write_text(
        (EXAMPLES / "gyro_reset_estimator.py").read_text()
    )
    sc = with_overrides(load_scenario(str(tmp_path / "s.toml")), duration_s=2.0, images=False)
    with pytest.raises(ConfigError, match="reference loop"):
        Runner(sc, solver=solver, loop="compiled")


def test_estimator_and_controller_plugin_errors_are_clear(tmp_path, solver):
    _write(
        tmp_path,
        "bad.py",
        """
        class NoEstimate:
            def __init__(self, context):
                pass
            def propagate(self, w, dt):
                pass
        class Boom:
            def __init__(self, context):
                raise RuntimeError("no gains")
        class ReturnsNone:
            def __init__(self, context):
                pass
            def command(self, t, estimate, w, h):
                return None
        """,
    )
    with pytest.raises(PluginError, match="update_attitude, estimate, snapshot"):
        Runner(_scenario(tmp_path, '[estimator]\nplugin = "bad:NoEstimate"\n'), solver=solver)
    sc = _scenario(tmp_path, "")
    from dataclasses import replace

    from citlalli.scenarios.plugins import PluginChoice

    with pytest.raises(PluginError, match="failed to build: RuntimeError"):
        Runner(replace(sc, controller_plugin=PluginChoice("bad:Boom")), solver=solver)
    with pytest.raises(PluginError, match="not a TorqueCommand"):
        Runner(replace(sc, controller_plugin=PluginChoice("bad:ReturnsNone")), solver=solver).run()
    with pytest.raises(ConfigError) as e:
        _scenario(tmp_path, '[estimator]\nplugin = "builtin"\noptions = {a = 1}\n')
    assert e.value.field == "estimator.options"
    with pytest.raises(ConfigError) as e:
        _scenario(tmp_path, '[estimator]\nfilter = "ukf"\n')
    assert e.value.field == "estimator.filter"


def test_a_magnetometer_bounds_the_error_while_the_tracker_is_blinded(solver):
    """The example: a MEMS gyro, the tracker blinded for 15 minutes. With the magnetometer the
    MEKF's attitude sigma at the end of the outage is less than half of the gyro's alone, the
    error is smaller, and the filter stays honest (its constant errors told as correlated)."""
    from dataclasses import replace

    sc = with_overrides(
        load_scenario(str(EXAMPLES / "magnetometer.toml")), duration_s=990.0, images=False
    )
    runs = {}
    for name, s in (("mag", sc), ("gyro", replace(sc, sensors=()))):
        r = Runner(s, solver=solver)
        runs[name] = (r.run(), r)
    (a, ra), (b, rb) = runs["mag"], runs["gyro"]
    assert ra.loop.name == "reference" and rb.loop.name == "compiled"
    assert a.sensor_updates["magnetometer"]["accepted"] > 1900
    sig_mag = np.sqrt(np.diag(ra.estimator.P[:3, :3]))
    sig_gyro = np.sqrt(np.diag(rb.estimator.P[:3, :3]))
    assert np.all(sig_mag < 0.5 * sig_gyro)  # measured 5200/5400/1900" vs 12000"
    assert a.knowledge_max_arcsec < 0.8 * b.knowledge_max_arcsec  # 2500" vs 3800"
    assert a.reasons["SATURATED"] == b.reasons["SATURATED"] == 4500
    assert 0.3 < a.nees_mean < 3.5  # measured 0.84: conservative, not overconfident


def test_sensors_need_an_estimator_that_takes_directions(tmp_path, solver):
    sc = _scenario(
        tmp_path,
        '[estimator]\nplugin = "gyro_reset_estimator:GyroResetEstimator"\n'
        '[[sensors]]\nplugin = "magnetometer"\nrate_hz = 1.0\n',
    )
    (tmp_path / "gyro_reset_estimator.py").write_text(
        (EXAMPLES / "gyro_reset_estimator.py").read_text()
    )
    sc = with_overrides(load_scenario(str(tmp_path / "s.toml")), duration_s=2.0, images=False)
    with pytest.raises(ConfigError, match="update_vectors"):
        Runner(sc, solver=solver)
    with pytest.raises(ConfigError) as e:
        _scenario(tmp_path, '[[sensors]]\nplugin = "magnetometer"\nrate_hz = 20.0\n')
    assert e.value.field == "sensors[0].rate_hz"


def test_the_snapshot_and_replay_rules_hold(tmp_path, solver):
    """The rules of ``citlalli.estimators.interfaces`` (its docstring), seen from an estimator
    that logs its calls: outputs three frames late (0.55 s at 5 Hz), so several are pending at
    once and each replay refreshes the later frames' snapshots."""
    _write(
        tmp_path,
        "logged.py",
        """
        import numpy as np
        from citlalli.estimators.mekf import MEKF
        class Logged(MEKF):
            def __init__(self, context):
                super().__init__(context.default)
                self.calls, self.taken, self.n = [], {}, 0
            def snapshot(self):
                self.n += 1
                s = (self.n, super().snapshot())
                self.taken[self.n] = s[1].copy()
                self.calls.append(("snapshot", self.n))
                return s
            def restore(self, s):
                self.calls.append(("restore", s[0], np.array_equal(s[1], self.taken[s[0]])))
                super().restore(s[1])
            def propagate(self, w, dt):
                self.calls.append(("propagate", tuple(np.asarray(w, float)), dt))
                super().propagate(w, dt)
            def update_attitude(self, q, R):
                self.calls.append(("update",))
                return super().update_attitude(q, R)
            def estimate(self):
                self.calls.append(("estimate",))
                return super().estimate()
        """,
    )
    from dataclasses import replace

    sc = _scenario(tmp_path, '[estimator]\nplugin = "logged:Logged"\n', duration=6.0)
    sc = replace(sc, star_tracker=replace(sc.star_tracker, latency_s=0.55))
    r = Runner(sc, solver=solver)
    s = r.run()
    assert r.loop.name == "reference" and s.time_to_first_fix_s is not None
    calls = r.estimator.calls
    restores = [i for i, c in enumerate(calls) if c[0] == "restore"]
    assert len(restores) == s.frames - 3  # every output due within the run was applied
    restored = set()
    for i in restores:
        _, sid, unchanged = calls[i]
        assert unchanged  # rule 1: the snapshot did not change with the estimator
        assert sid not in restored  # rule 2: restored at most once
        restored.add(sid)
        taken = calls.index(("snapshot", sid))
        # Rule 3: after the update, the propagations since the snapshot, replayed in order
        # with the same arguments (the later frames' snapshots refreshed on the way).
        since = [c for c in calls[taken + 1 : i] if c[0] == "propagate"]
        j = i + 1
        if calls[j] == ("update",):
            j += 1
        replay = [c for c in calls[j:] if c[0] != "snapshot"][: len(since)]
        assert replay == since
        # Rule 4: no estimate() between a restore and the end of its replay.
        n_prop, k = 0, j
        while n_prop < len(since):
            assert calls[k][0] in ("propagate", "snapshot")
            n_prop += calls[k][0] == "propagate"
            k += 1
        # Before the restore the filter was propagated to the output's time, 0.55 s on.
        assert sum(c[2] for c in since) == pytest.approx(0.55, abs=1e-9)
    # The outputs in time order: the restored snapshots are the oldest pending each time.
    assert [calls[i][1] for i in restores] == sorted(calls[i][1] for i in restores)


@pytest.mark.parametrize(
    "name, duration_s",
    [("ground-pass", 120.0), ("sun-safe", 200.0), ("nadir-pointing", 60.0)],
    ids=["target-through-aos", "sun-after-detumble", "nadir"],
)
def test_reference_loop_equals_the_compiled_loop_in_the_pointing_modes(name, duration_s, solver):
    # ground-pass: held below the horizon, then tracking from the site's rise at 90 s.
    sc = with_overrides(load_scenario(name), duration_s=duration_s, images=False)
    _assert_same(_both(sc, solver))
