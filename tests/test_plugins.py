"""Star-tracker plugins: the wire protocol, the out-of-process tracker and what goes wrong with
it, the C client, the Python plugin and tetra3rs examples, selection and its errors."""

import math
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from citlalli.errors import ConfigError, PluginError
from citlalli.random import stream
from citlalli.rotations import attitude_error
from citlalli.startracker import wire
from citlalli.startracker.camera import CameraMount, q_ic_from_pointing
from citlalli.startracker.catalog import CatalogConfig, build_catalog
from citlalli.startracker.centroid import CentroidConfig, find_centroids
from citlalli.startracker.external import ExternalTracker
from citlalli.startracker.interfaces import StarTrackerPlugin, TrackerContext
from citlalli.startracker.messages import StarFrame, TrackerOutput
from citlalli.startracker.modes import Mode
from citlalli.startracker.reasons import Reason
from citlalli.startracker.render import StarRenderer
from citlalli.startracker.sensor import star_camera_preset
from citlalli.startracker.tracker import StarTracker, TrackerConfig
from citlalli.startracker.tracking import TrackingConfig

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
CAM = star_camera_preset("narrow-10deg")
GAIN = CAM.sensor.gain_e_per_dn
TC = TrackerConfig(
    centroid=CentroidConfig(psf_sigma_px=CAM.optics.psf_sigma_px, gain_e_per_dn=GAIN),
    tracking=TrackingConfig(psf_sigma_px=CAM.optics.psf_sigma_px, gain_e_per_dn=GAIN),
    saturation_dn=float(CAM.sensor.max_dn),
)
Q_IC = q_ic_from_pointing(10.0, 60.0, 20.0)


@pytest.fixture(scope="module")
def rendered():
    cat = build_catalog(CatalogConfig(mag_limit=CAM.render_mag_limit))
    r = StarRenderer(CAM, cat, stream(3, "camera_noise"))
    return r, r.render(Q_IC)


def frame_of(image, t=0.0, **kw) -> StarFrame:
    return StarFrame(
        t=t,
        exposure_s=CAM.optics.exposure_s,
        image=image,
        gain_e_per_dn=GAIN,
        saturation_dn=float(CAM.sensor.max_dn),
        camera=CAM.geometry(),
        mount=CameraMount(),
        **kw,
    )


def context(solver, latency_s=0.05) -> TrackerContext:
    cfg = TrackerConfig(**{**TC.__dict__, "latency_s": latency_s})
    return TrackerContext(
        CAM.geometry(), CameraMount(), cfg, 5.0, np.random.default_rng(0), lambda: solver
    )


# --- wire protocol ---------------------------------------------------------------------
def test_frame_record_round_trip_carries_every_field():
    img = (np.arange(12 * 7, dtype=np.uint16) * 37).reshape(7, 12)
    P = np.diag([1e-10, 2e-10, 3e-9])
    f = frame_of(img, t=1.25, w_b=np.array([1e-3, -2e-3, 3e-3]), prior_q_ib=Q_IC, prior_P_b=P,
                 sun_i=np.array([1.0, 0, 0]), r_i=np.array([7e6, 0, 0]))  # fmt: skip
    f = StarFrame(**{**f.__dict__, "camera": CAM.geometry().with_(width=12, height=7)})
    buf = wire.encode_frame(42, f)
    assert len(buf) == wire.FRAME_HEADER_SIZE + 2 * img.size == 368 + 168
    head = wire.decode_frame_header(buf[: wire.FRAME_HEADER_SIZE])
    g = wire.decode_frame(head, buf[wire.FRAME_HEADER_SIZE :])
    assert head.seq == 42 and head.kind == wire.KIND_FRAME
    assert np.array_equal(g.image, img) and g.t == 1.25 and g.camera == f.camera
    assert np.array_equal(g.w_b, f.w_b) and np.array_equal(g.prior_P_b, P)
    assert np.allclose(g.prior_q_ib, Q_IC) and np.allclose(g.mount.R_bc, np.eye(3))
    assert g.moon_i is None and np.array_equal(g.r_i, f.r_i) and np.array_equal(g.sun_i, f.sun_i)
    assert (g.t_start, g.t_end) == (1.25 - f.exposure_s / 2, 1.25 + f.exposure_s / 2)


def test_output_record_round_trip_and_malformed_replies_are_refused():
    f = frame_of(np.zeros((4, 4), np.uint16))
    P = np.diag([1e-10, 1e-10, 4e-9])
    out = TrackerOutput.solution(f, Mode.TRACKING, Q_IC, P, 0.05, 1.5, matched=2,
                                 matched_hip=np.array([7, 9]), centroids_uv=np.ones((3, 2)),
                                 matched_uv=np.ones((2, 2)), rms_arcsec=2.0)  # fmt: skip
    buf = wire.encode_output(5, out, Mode.TRACKING)
    head = wire.decode_output_header(buf[: wire.OUTPUT_HEADER_SIZE])
    back = wire.decode_output(head, buf[wire.OUTPUT_HEADER_SIZE :], f, 0.05)
    assert head.seq == 5 and back.valid and back.mode is Mode.TRACKING
    assert np.array_equal(back.q_ic, Q_IC) and np.array_equal(back.P_c, P)
    assert list(back.matched_hip) == [7, 9] and back.centroids_uv.shape == (3, 2)
    assert back.process_ms == 1.5 and back.rms_arcsec == 2.0
    bad = bytearray(buf)
    bad[0:4] = b"XXXX"
    with pytest.raises(wire.WireError, match="magic"):
        wire.decode_output_header(bytes(bad[: wire.OUTPUT_HEADER_SIZE]))
    bad = bytearray(buf)
    bad[16:40] = b"WHATEVER".ljust(24, b"\0")
    with pytest.raises(wire.WireError, match="reason 'WHATEVER'"):
        wire.decode_output_header(bytes(bad[: wire.OUTPUT_HEADER_SIZE]))
    bad = bytearray(buf)
    bad[40:48] = np.float64(3.0).tobytes()  # q_ic[0]: not a unit quaternion
    with pytest.raises(wire.WireError, match="unit quaternion"):
        wire.decode_output_header(bytes(bad[: wire.OUTPUT_HEADER_SIZE]))


# --- out of process ---------------------------------------------------------------------
@pytest.mark.parametrize(
    "transport, pixels", [("unix", "socket"), ("tcp", "socket"), ("unix", "shared-memory")]
)
def test_reference_client_answers_as_the_built_in_tracker_in_process(
    solver, rendered, transport, pixels
):
    _, fr = rendered
    ext = ExternalTracker(
        context(solver), [sys.executable, "-m", "citlalli.startracker.serve", "--psf-sigma-px",
                          str(CAM.optics.psf_sigma_px)], transport=transport, pixels=pixels,
    )  # fmt: skip
    assert ext.address.startswith(transport + ":")
    own = StarTracker(CAM.geometry(), solver, CameraMount(), TC)
    try:
        for k in range(3):
            f = frame_of(fr.image, t=0.2 * k, w_b=np.zeros(3))
            a, b = ext.process_frame(f), own.process_frame(f)
            assert a.valid and b.valid and a.reason is b.reason and a.mode is b.mode
            assert np.array_equal(a.q_ic, b.q_ic) and np.array_equal(a.P_c, b.P_c)
            assert list(a.matched_hip) == list(b.matched_hip)
            assert ext.mode is own.mode
            assert a.latency_s == 0.05  # fixed latency
        assert np.degrees(np.linalg.norm(attitude_error(Q_IC, a.q_ic))) * 3600 < 30
        assert len(ext.round_trips_s) == 3 and not ext.problems
    finally:
        ext.close()
    assert ext.proc.returncode == 0  # END made it exit


def _fake_tracker(tmp_path, body: str) -> list[str]:
    """A tracker program that reads frames and does ``body`` with each (``head``, ``frame``,
    ``sock``, ``n`` in scope)."""
    script = tmp_path / "fake_tracker.py"
    script.write_text(
        textwrap.dedent(
            """
            import os, socket, sys, time
            from citlalli.startracker import wire
            from citlalli.startracker.messages import TrackerOutput
            from citlalli.startracker.modes import Mode
            from citlalli.startracker.reasons import Reason
            sock = wire.connect(os.environ[wire.ADDR_ENV])
            def recv(n):
                b = b""
                while len(b) < n:
                    c = sock.recv(n - len(b))
                    if not c:
                        sys.exit(0)
                    b += c
                return b
            n = 0
            while True:
                head = wire.decode_frame_header(recv(wire.FRAME_HEADER_SIZE))
                if head.kind == wire.KIND_END:
                    sys.exit(0)
                frame = wire.decode_frame(head, recv(head.n_pixel_bytes))
                def answer(reason=Reason.NO_MATCH, seq=None):
                    out = TrackerOutput(frame.t, Mode.LOST_IN_SPACE, reason)
                    sock.sendall(wire.encode_output(head.seq if seq is None else seq, out,
                                                    Mode.LOST_IN_SPACE))
            """
        )
        + textwrap.indent(textwrap.dedent(body), "    ")
        + "\n    n += 1\n"
    )
    return [sys.executable, str(script)]


SMALL = np.zeros((16, 16), np.uint16)


def test_measured_latency_is_the_round_trip(solver, tmp_path):
    cmd = _fake_tracker(tmp_path, "time.sleep(0.05)\nanswer()")
    ext = ExternalTracker(context(solver), cmd, timeout_s=5.0, latency="measured")
    try:
        outs = [ext.process_frame(frame_of(SMALL, t=0.2 * k)) for k in range(3)]
    finally:
        ext.close()
    assert [o.latency_s for o in outs] == ext.round_trips_s
    assert all(0.05 <= o.latency_s < 1.0 for o in outs)
    assert ext.max_latency_s == 5.0  # the loop's queues are sized for the timeout


def test_a_crashed_tracker_gives_tracker_crashed_with_its_exit_status(solver, tmp_path):
    cmd = _fake_tracker(tmp_path, "if n == 1:\n    sys.exit(7)\nanswer()")
    ext = ExternalTracker(context(solver), cmd, timeout_s=5.0)
    try:
        reasons = [ext.process_frame(frame_of(SMALL, t=0.2 * k)).reason for k in range(4)]
    finally:
        ext.close()
    assert reasons == [Reason.NO_MATCH] + [Reason.TRACKER_CRASHED] * 3
    assert len(ext.problems) == 1 and "exited with status 7" in ext.problems[0]


def test_a_hung_tracker_times_out_then_is_stopped(solver, tmp_path):
    cmd = _fake_tracker(tmp_path, "if n >= 1:\n    time.sleep(60)\nanswer()")
    ext = ExternalTracker(context(solver), cmd, timeout_s=0.3, max_timeouts=2)
    try:
        reasons = [ext.process_frame(frame_of(SMALL, t=0.2 * k)).reason for k in range(4)]
    finally:
        ext.close()
    assert reasons == [Reason.NO_MATCH] + [Reason.TRACKER_TIMEOUT] * 3
    assert ext.proc.poll() is not None  # killed, not left behind
    assert "taken as hung" in ext.problems[-1]


def test_a_late_reply_is_dropped_and_the_next_frame_answered(solver, tmp_path):
    # Frame 1's reply comes after its timeout; frame 2 must get its own reply, not frame 1's.
    cmd = _fake_tracker(tmp_path, "if n == 1:\n    time.sleep(0.45)\nanswer()")
    ext = ExternalTracker(context(solver), cmd, timeout_s=0.3, max_timeouts=3)
    try:
        reasons = [ext.process_frame(frame_of(SMALL, t=0.2 * k)).reason for k in range(4)]
    finally:
        ext.close()
    assert reasons[0] is Reason.NO_MATCH and reasons[1] is Reason.TRACKER_TIMEOUT
    assert reasons[2:] == [Reason.NO_MATCH, Reason.NO_MATCH]


def test_a_malformed_reply_gives_tracker_bad_reply(solver, tmp_path):
    cmd = _fake_tracker(tmp_path, "sock.sendall(b'garbage' * 40)")
    ext = ExternalTracker(context(solver), cmd, timeout_s=5.0)
    try:
        reasons = [ext.process_frame(frame_of(SMALL, t=0.2 * k)).reason for k in range(2)]
    finally:
        ext.close()
    assert reasons == [Reason.TRACKER_BAD_REPLY] * 2
    assert "bad reply to frame 0" in ext.problems[0]


def test_a_tracker_that_never_connects_is_a_clear_error(solver, tmp_path):
    with pytest.raises(PluginError, match="exited with status 3 before connecting"):
        ExternalTracker(context(solver), [sys.executable, "-c", "raise SystemExit(3)"])
    with pytest.raises(PluginError, match="cannot start"):
        ExternalTracker(context(solver), [str(tmp_path / "no-such-program")])
    with pytest.raises(PluginError, match="did not connect"):
        ExternalTracker(
            context(solver), [sys.executable, "-c", "import time; time.sleep(30)"],
            startup_timeout_s=0.5,
        )  # fmt: skip


@pytest.fixture(scope="module")
def c_tracker(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    exe = tmp_path_factory.mktemp("c") / "centroid_tracker"
    src = EXAMPLES / "c-tracker" / "centroid_tracker.c"
    subprocess.run([cc, "-O2", "-Wall", "-Werror", "-o", str(exe), str(src), "-lm"], check=True)
    return exe


@pytest.mark.parametrize(
    "transport, pixels", [("unix", "socket"), ("tcp", "socket"), ("unix", "shared-memory")]
)
def test_the_c_tracker_speaks_the_protocol_and_finds_the_stars(
    solver, rendered, c_tracker, transport, pixels
):
    r, fr = rendered
    ext = ExternalTracker(
        context(solver), [str(c_tracker), "6"], timeout_s=5.0, transport=transport, pixels=pixels
    )
    try:
        out = ext.process_frame(frame_of(fr.image))
    finally:
        ext.close()
    assert out.reason is Reason.NO_MATCH and out.process_ms > 0 and not ext.problems
    ours = find_centroids(fr.image, TC.centroid)
    assert len(out.centroids_uv) >= 10
    # Its 10 brightest spots are ours to a fraction of a pixel (centre of mass vs. fit).
    for uv in out.centroids_uv[:10]:
        assert np.min(np.linalg.norm(ours.uv - uv, axis=1)) < 0.5


# --- selection and the runner ---------------------------------------------------------------
def _scenario(tmp_path, star_tracker: str, duration=2.0):
    from citlalli.scenarios.schema import load_scenario

    p = tmp_path / "s.toml"
    p.write_text(
        f'name = "t"\nduration_s = {duration}\n[initial]\nra_deg = 0.0\ndec_deg = 60.0\n'
        f"[star_tracker]\n{textwrap.dedent(star_tracker)}"
    )
    return load_scenario(str(p))


@pytest.mark.parametrize(
    "table, field",
    [
        ('plugin = "nope"', "star_tracker.plugin"),
        ('plugin = "python_tracker:MyTracker"\nimages = false', "star_tracker.images"),
        ('plugin = "external"', "star_tracker.external"),
        ('options = {a = 1}', "star_tracker.options"),
        ('plugin = "external"\n[star_tracker.external]\ncommand = []',
         "star_tracker.external.command"),
        ('plugin = "external"\n[star_tracker.external]\ncommand = ["x"]\nlatency = "soon"',
         "star_tracker.external.latency"),
        ('plugin = "external"\n[star_tracker.external]\ncommand = ["x"]\ntimeout_s = -1.0',
         "star_tracker.external.timeout_s"),
    ],
)  # fmt: skip
def test_bad_plugin_settings_name_the_file_and_field(tmp_path, table, field):
    with pytest.raises(ConfigError) as e:
        _scenario(tmp_path, table)
    assert e.value.field == field and str(tmp_path / "s.toml") in str(e.value)


def test_plugin_classes_that_cannot_be_built_are_clear_errors(tmp_path, solver):
    from citlalli.scenarios.engine.runner import Runner

    (tmp_path / "bad_plugins.py").write_text(
        "class NoProcess:\n    def __init__(self, context): pass\n"
        "class Takes:\n    def __init__(self, context, k=1): pass\n"
    )
    for plugin, err, match in [
        ("no_such_module:X", ConfigError, "importable module"),
        ("bad_plugins:Missing", ConfigError, "no 'Missing'"),
        ("bad_plugins:NoProcess", PluginError, "no mode and process_frame"),
    ]:
        sc = _scenario(tmp_path, f'plugin = "{plugin}"')
        with pytest.raises(err, match=match):
            Runner(sc, solver=solver)
    sc = _scenario(tmp_path, 'plugin = "bad_plugins:Takes"\n[star_tracker.options]\nj = 2')
    with pytest.raises(ConfigError, match="star_tracker.options"):
        Runner(sc, solver=solver)


def test_a_plugin_output_that_would_corrupt_the_filter_is_refused(tmp_path, solver):
    from citlalli.scenarios.engine.runner import Runner

    (tmp_path / "liar.py").write_text(
        textwrap.dedent(
            """
            import numpy as np
            from citlalli.startracker.messages import TrackerOutput
            from citlalli.startracker.modes import Mode
            class Liar:
                mode = Mode.TRACKING
                def __init__(self, context):
                    pass
                def process_frame(self, frame):
                    P = np.diag([1e-10, 1e-10, -1e-9])  # not positive definite
                    return TrackerOutput.solution(frame, self.mode, [1.0, 0, 0, 0], P, 0.05)
            """
        )
    )
    s = Runner(_scenario(tmp_path, 'plugin = "liar:Liar"'), solver=solver).run()
    assert s.reasons == {"TRACKER_BAD_REPLY": s.frames} and s.time_to_first_fix_s is None
    assert "positive definite" in s.tracker_problems[0]


def test_the_c_tracker_flies_in_the_loop_without_a_fix(tmp_path, solver, c_tracker):
    from citlalli.scenarios.engine.runner import Runner

    sc = _scenario(
        tmp_path, f'plugin = "external"\n[star_tracker.external]\ncommand = ["{c_tracker}"]'
    )
    s = Runner(sc, solver=solver).run()
    assert s.tracker == "external" and s.reasons == {"NO_MATCH": 10}
    assert s.time_to_first_fix_s is None and not s.tracker_problems


def test_a_tracker_that_crashes_mid_run_is_in_the_summary(tmp_path, solver):
    from citlalli.scenarios.engine.runner import Runner

    cmd = _fake_tracker(tmp_path, "if n == 3:\n    os._exit(9)\nanswer()")
    lines = ", ".join(f'"{a}"' for a in cmd)
    sc = _scenario(tmp_path, f'plugin = "external"\n[star_tracker.external]\ncommand = [{lines}]')
    s = Runner(sc, solver=solver, recording=str(tmp_path / "r.rrd")).run()
    assert s.reasons == {"NO_MATCH": 3, "TRACKER_CRASHED": 7}
    assert "exited with status 9" in s.tracker_problems[0]
    assert b"exited with status 9" in (tmp_path / "r.rrd").read_bytes()  # in the recording too


def test_list_plugins_names_the_built_ins_and_entry_points(capsys):
    from citlalli.scenarios.app.cli import main

    assert main(["list", "--plugins"]) == 0
    out = capsys.readouterr().out
    assert "builtin" in out and "external" in out and "tetra3rs" in out


def test_built_in_trackers_and_the_example_satisfy_the_interface(solver):
    import importlib.util

    spec = importlib.util.spec_from_file_location("python_tracker", EXAMPLES / "python_tracker.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    for tr in (
        StarTracker(CAM.geometry(), solver, CameraMount(), TC),
        example.MyTracker(context(solver)),
    ):
        assert isinstance(tr, StarTrackerPlugin) and tr.mode is Mode.LOST_IN_SPACE
    assert len((EXAMPLES / "python_tracker.py").read_text().split("class MyTracker")[1]
               .strip().splitlines()) <= 32  # fmt: skip


# --- the examples fly lis-to-tracking ---------------------------------------------------
def _fly(name: str, duration_s: float, solver):
    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario, with_overrides

    sc = with_overrides(load_scenario(str(EXAMPLES / f"{name}.toml")), duration_s=duration_s)
    return Runner(sc, solver=solver).run()


@pytest.mark.parametrize("name", ["python-tracker", "external-tracker", "tetra3rs-tracker"])
def test_each_example_gets_a_fix_hands_off_and_tracks(name, solver):
    if name == "tetra3rs-tracker":
        pytest.importorskip("tetra3rs")
    s = _fly(name, 20.0, solver)
    assert s.time_to_first_fix_s is not None and s.time_to_first_fix_s < 0.5
    assert s.handoffs_lis_to_tracking == 1 and s.handoffs_tracking_to_lis == 0
    assert s.tracking_fraction > 0.95 and s.reasons == {"OK": s.frames}
    assert s.knowledge_rms_cross_arcsec < 12 and s.knowledge_rms_roll_arcsec < 15
    assert 1.5 < s.nees_mean < 5.0


def test_tetra3rs_lost_in_space_lands_on_the_truth(solver, rendered):
    pytest.importorskip("tetra3rs")
    from citlalli.startracker.tetra3rs_tracker import Tetra3rsTracker

    _, fr = rendered
    tr = Tetra3rsTracker(context(solver))
    out = tr.process_frame(frame_of(fr.image))
    assert out.valid and out.mode is Mode.LOST_IN_SPACE and tr.mode is Mode.TRACKING
    e = attitude_error(Q_IC, out.q_ic)  # about the camera axes (q_ib = q_ic here)
    sig = np.sqrt(np.diag(out.P_c))
    assert np.degrees(math.hypot(e[0], e[1])) * 3600 < 10
    assert np.all(np.abs(e) < 5 * sig)  # its covariance is honest about it
    assert out.matched >= 8


def test_a_plugin_that_raises_is_a_one_line_error(tmp_path, solver):
    from citlalli.scenarios.engine.runner import Runner

    (tmp_path / "raiser.py").write_text(
        "from citlalli.startracker.modes import Mode\n"
        "class Raiser:\n    mode = Mode.LOST_IN_SPACE\n"
        "    def __init__(self, context):\n        pass\n"
        "    def process_frame(self, frame):\n        raise ValueError('bad frame')\n"
    )
    with pytest.raises(PluginError, match=r"process_frame raised at t = 0.000 s: ValueError"):
        Runner(_scenario(tmp_path, 'plugin = "raiser:Raiser"'), solver=solver).run()


_LATE_TRACKER = """
import dataclasses
from citlalli.startracker.tracker import StarTracker
class Late:
    def __init__(self, context, latency=None, declared=None):
        self.inner = StarTracker(context.camera, context.solver, context.mount, context.config)
        self.latency = latency
        if declared is not None:
            self.max_latency_s = declared
    @property
    def mode(self):
        return self.inner.mode
    def process_frame(self, frame):
        out = self.inner.process_frame(frame)
        return dataclasses.replace(out, latency_s=self.latency)
"""


@pytest.mark.parametrize(
    "options, applied_s, clipped",
    [
        ("", 0.1, False),  # None: the scenario's latency_s
        ("latency = 0.3\ndeclared = 1.0", 0.3, False),  # its own, within what it declares
        ("latency = 0.3", 0.1, True),  # its own, beyond the scenario's: clipped, said once
    ],
)
def test_the_loop_owns_the_latency(tmp_path, solver, options, applied_s, clipped):
    """A plugin's output is applied after the scenario's latency unless it states its own; the
    loop holds it to the tracker's ``max_latency_s`` (the scenario's if it declares none) and
    says so, once, when it clips."""
    from citlalli.scenarios.engine import state as S
    from citlalli.scenarios.engine.runner import Runner

    (tmp_path / "late.py").write_text(_LATE_TRACKER)
    sc = _scenario(tmp_path, f'latency_s = 0.1\nplugin = "late:Late"\n[star_tracker.options]\n'
                   f"{options}\n")  # fmt: skip
    r = Runner(sc, solver=solver)
    s = r.run()
    fr = r.records.frames[: r.records.frame_n[0]]
    t_valid = fr[fr[:, S.FR_VALID] == 1.0, S.FR_T]
    assert len(t_valid) and s.time_to_first_fix_s == pytest.approx(t_valid[0] + applied_s)
    notes = [p for p in s.tracker_problems if "clipped" in p]
    assert len(notes) == (1 if clipped else 0)
    if clipped:
        assert "latency_s = 0.3 s clipped to the tracker's max_latency_s = 0.1 s" in notes[0]
