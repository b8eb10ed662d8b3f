"""The tracker as its own program (issue 26): failures that count, stalls within max_timeouts in
every transport and pixel mode, replies that are refused, round trips, centroid-only replies,
the HELLO record, real-time pacing and the TCP bind address; protocol 3 (issue 30): the
observer's velocity to version-3 clients only, versions 1 and 2 byte for byte as before, and
the aberration corrected out of process."""

import sys
import textwrap

import numpy as np
import pytest

from citlalli.startracker import wire
from citlalli.startracker.camera import CameraMount
from citlalli.startracker.external import ExternalTracker
from citlalli.startracker.interfaces import TrackerContext
from citlalli.startracker.messages import StarFrame
from citlalli.startracker.modes import Mode
from citlalli.startracker.reasons import Reason
from citlalli.startracker.sensor import star_camera_preset
from citlalli.startracker.tracker import TrackerConfig

CAM = star_camera_preset("narrow-10deg")
SMALL = np.zeros((16, 16), np.uint16)
BIG = np.zeros((1024, 1024), np.uint16)  # 2 MiB: more than a socket's buffers hold


def frame_of(image, t=0.0, **kw) -> StarFrame:
    return StarFrame(
        t=t, exposure_s=0.1, image=image, gain_e_per_dn=1.0, saturation_dn=4095.0,
        camera=CAM.geometry().with_(width=image.shape[1], height=image.shape[0]),
        mount=CameraMount(), **kw,
    )  # fmt: skip


def context(solver, shape=(16, 16)) -> TrackerContext:
    cam = CAM.geometry().with_(width=shape[1], height=shape[0])
    return TrackerContext(
        cam, CameraMount(), TrackerConfig(latency_s=0.05), 5.0, np.random.default_rng(0),
        lambda: solver,
    )  # fmt: skip


def fake_tracker(tmp_path, body: str) -> list[str]:
    """A tracker program that does ``body`` with each frame (``head``, ``frame``, ``sock``,
    ``n``, ``answer(reason, seq, q, P, cents)`` and ``send(bytes)`` in scope); it reads shared
    frames and version 3's extension too, and keeps a HELLO in ``hello``."""
    script = tmp_path / "fake_tracker.py"
    script.write_text(
        textwrap.dedent(
            """
            import math, os, socket, struct, sys, time
            import numpy as np
            from citlalli.startracker import wire
            sock = wire.connect(os.environ[wire.ADDR_ENV])
            path = os.environ.get(wire.FRAMES_ENV)
            shared = wire.SharedFramesReader(path) if path else None
            def recv(n):
                b = b""
                while len(b) < n:
                    c = sock.recv(n - len(b))
                    if not c:
                        sys.exit(0)
                    b += c
                return b
            def send(b):
                sock.sendall(b)
            def answer(reason="NO_MATCH", seq=None, q=(0.0,) * 4, P=(0.0,) * 9, cents=(),
                       mode=0):
                c = np.asarray(cents, float).reshape(-1, 2)
                h = struct.pack("<4sHHIBBH24s4d9dddII", b"CTLR", 1, 1,
                                head.seq if seq is None else seq, mode, mode, 0,
                                reason.encode(), *q, *P, 1.0, math.nan, len(c), 0)
                send(h + c.astype("<f8").tobytes())
            n, hello = 0, None
            while True:
                raw = recv(wire.FRAME_HEADER_SIZE)
                head = wire.decode_frame_header(raw)
                if head.kind == wire.KIND_END:
                    sys.exit(0)
                if head.kind == wire.KIND_HELLO:
                    hello = wire.decode_hello(raw + recv(head.hello_rest_bytes))
                    continue
                if head.extension_bytes:  # protocol 3: the velocity, before the pixels
                    head = wire.decode_frame_extension(head, recv(head.extension_bytes))
                data = shared.pixels(head) if head.shared else recv(head.n_pixel_bytes)
                frame = wire.decode_frame(head, data)
            """
        )
        + textwrap.indent(textwrap.dedent(body), "    ")
        + "\n    n += 1\n"
    )
    return [sys.executable, str(script)]


def fly(ext, frames, image=SMALL):
    try:
        return [ext.process_frame(frame_of(image, t=0.2 * k)) for k in range(frames)]
    finally:
        ext.close()


# --- 5: failures count ------------------------------------------------------------------
OK_REPLY = "answer('OK', q=(1.0, 0, 0, 0), P=(1e-8, 0, 0, 0, 1e-8, 0, 0, 0, 1e-8), mode=1)"


@pytest.mark.parametrize(
    "body, reason, what",
    [
        ("if n == 2:\n    os._exit(9)\n" + OK_REPLY, Reason.TRACKER_CRASHED, "crashed"),
        ("if n == 2:\n    send(b'junk' * 60)\n" + OK_REPLY, Reason.TRACKER_BAD_REPLY,
         "stopped for a bad reply"),
        ("if n >= 2:\n    time.sleep(60)\n" + OK_REPLY, Reason.TRACKER_TIMEOUT, "hung"),
    ],
)  # fmt: skip
def test_a_tracker_gone_mid_run_is_a_failure_and_its_mode_is_lost(
    solver, tmp_path, body, reason, what
):
    ext = ExternalTracker(context(solver), fake_tracker(tmp_path, body), timeout_s=0.3,
                          max_timeouts=2)  # fmt: skip
    outs, modes = [], []
    try:
        for k in range(5):
            outs.append(ext.process_frame(frame_of(SMALL, t=0.2 * k)))
            modes.append(ext.mode)
    finally:
        ext.close()
    assert [o.reason for o in outs[:2]] == [Reason.OK] * 2 and modes[:2] == [Mode.TRACKING] * 2
    assert outs[-1].reason is reason and modes[-1] is Mode.LOST_IN_SPACE
    assert ext.failure is not None and f"star tracker {what} at t = " in ext.failure


def _scenario_file(tmp_path, cmd, extra="", duration=2.0):
    lines = ", ".join(f'"{a}"' for a in cmd)
    p = tmp_path / "s.toml"
    p.write_text(
        f'name = "t"\nduration_s = {duration}\n[initial]\nra_deg = 0.0\ndec_deg = 60.0\n'
        f'[star_tracker]\nplugin = "external"\n[star_tracker.external]\ncommand = [{lines}]\n'
        f"timeout_s = 0.5\n{extra}"
    )
    return p


def test_run_exits_1_when_the_tracker_crashed_and_the_summary_agrees(solver, tmp_path, capsys):
    from citlalli.scenarios.app.cli import main
    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario

    path = _scenario_file(tmp_path, fake_tracker(tmp_path, "if n == 3:\n    os._exit(9)\n"
                                                             + OK_REPLY))  # fmt: skip
    s = Runner(load_scenario(str(path)), solver=solver).run()
    assert s.reasons == {"OK": 3, "TRACKER_CRASHED": 7}
    assert len(s.failures) == 1 and "crashed at t = 0.600 s" in s.failures[0]
    # After the crash the frames are lost in space: the per-mode lines agree with the fraction.
    by_mode = s.knowledge_by_mode
    assert by_mode["TRACKING"]["n"] == round(s.tracking_fraction * s.frames) == 2
    assert by_mode["LIS"]["n"] == 7
    assert main(["run", str(path), "--out", ""]) == 1
    out, err = capsys.readouterr()
    assert "result: FAILED" in out and "crashed at t = 0.600 s" in out
    assert err.count("\n") == 1 and "citlalli: the run failed: the star tracker crashed" in err
    assert main(["run", str(path), "--out", "", "--json"]) == 1
    assert '"failures": [\n    "the star tracker crashed' in capsys.readouterr().out


def test_run_exits_1_when_no_frame_gave_an_attitude(solver, tmp_path, capsys):
    from citlalli.scenarios.app.cli import main

    path = _scenario_file(tmp_path, fake_tracker(tmp_path, "answer()"))
    assert main(["run", str(path), "--out", ""]) == 1
    assert "no frame gave an attitude (10 frames)" in capsys.readouterr().err


@pytest.mark.parametrize(
    "transport, pixels",
    [("unix", "socket"), ("tcp", "socket"), ("unix", "shared-memory"), ("tcp", "shared-memory")],
)
def test_a_stall_shorter_than_max_timeouts_is_survived_in_every_transport(
    solver, tmp_path, transport, pixels
):
    # The program stalls 1.2 s on frame 1 with timeout_s 0.4: frames 1-3 time out (at most), and
    # with 2 MiB frames on the socket the next frame cannot be sent while it stalls: that frame
    # is queued (one timeout), not fatal.
    cmd = fake_tracker(tmp_path, "if n == 1:\n    time.sleep(1.2)\nanswer()")
    ext = ExternalTracker(context(solver, BIG.shape), cmd, timeout_s=0.4, max_timeouts=5,
                          transport=transport, pixels=pixels)  # fmt: skip
    reasons = [o.reason for o in fly(ext, 9, BIG)]
    assert ext.failure is None and not any("hung" in p for p in ext.problems), ext.problems
    assert reasons[0] is Reason.NO_MATCH and reasons[1] is Reason.TRACKER_TIMEOUT
    assert 1 <= reasons.count(Reason.TRACKER_TIMEOUT) <= 4
    assert reasons[-3:] == [Reason.NO_MATCH] * 3  # answered again, each frame its own reply


def test_the_first_frames_timeout_names_the_time_waited(solver, tmp_path):
    # startup_timeout_s also bounds the connection: long enough for a loaded machine's start-up.
    cmd = fake_tracker(tmp_path, "if n == 0:\n    time.sleep(8)\nanswer()")
    ext = ExternalTracker(context(solver), cmd, timeout_s=0.2, startup_timeout_s=4.0)
    fly(ext, 1)
    assert ext.problems == ["t = 0.000 s: no reply to frame 0 within 4 s"]


@pytest.mark.parametrize(
    "body, match",
    [
        (OK_REPLY.replace("mode=1)", "mode=1, cents=[(1.0, 2.0), (math.nan, 3.0)])"),
         r"centroids\[1\] = \[nan, 3.0\] is not finite"),
        ("answer('OK', q=(1.0, 0, 0, 0), P=(1e-10, 1e-10, 0, 0, 1e-10, 0, 0, 0, 1e-10))",
         "P_c is not symmetric"),
        ("answer('NO_MATCH', q=(math.nan, 0, 0, 0))", "must be zero"),
        ("answer('TOO_FEW_STARS', P=(1.0,) * 9)", "must be zero"),
        ("answer('TRACKER_TIMEOUT')", "reason 'TRACKER_TIMEOUT'"),
        ("answer(cents=[(math.inf, 1.0)])", "not finite"),
    ],
)  # fmt: skip
def test_replies_that_would_mislead_are_bad_replies(solver, tmp_path, body, match):
    import re

    ext = ExternalTracker(context(solver), fake_tracker(tmp_path, body), timeout_s=5.0)
    outs = fly(ext, 2)
    assert [o.reason for o in outs] == [Reason.TRACKER_BAD_REPLY] * 2
    assert re.search(match, ext.problems[0]), ext.problems
    assert "stopped for a bad reply" in ext.failure


def test_the_covariance_checks_are_relative_to_its_scale():
    small = np.diag([1e-10, 2e-10, 4e-9])
    assert wire.check_covariance(small) is None
    assert wire.check_covariance(small * 1e6) is None
    skew = small.copy()
    skew[0, 1] = 1e-10  # wholly asymmetric at this scale (np.allclose's 1e-8 passed it)
    assert "not symmetric" in wire.check_covariance(skew)
    indefinite = np.array([[1e-10, 2e-10, 0], [2e-10, 1e-10, 0], [0, 0, 1e-10]])
    assert "positive definite" in wire.check_covariance(indefinite)
    assert "not positive" in wire.check_covariance(np.diag([1e-10, 0.0, 1e-10]))


# --- 4: round trips ---------------------------------------------------------------------
def test_round_trips_are_in_the_summary_and_the_json(solver, tmp_path, capsys):
    import json

    from citlalli.scenarios.app.cli import main

    path = _scenario_file(tmp_path, fake_tracker(tmp_path, OK_REPLY))
    assert main(["run", str(path), "--out", "", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    rt, per = s["round_trip_ms"], s["round_trips_ms"]
    assert rt["n"] == len(per) == s["frames"] == 10
    ms = sorted(m for _, m in per)
    assert rt["max_ms"] == ms[-1] and rt["median_ms"] == pytest.approx(np.median(ms))
    assert 0 < rt["median_ms"] <= rt["p95_ms"] <= rt["max_ms"]
    assert [t for t, _ in per] == pytest.approx([0.2 * k for k in range(10)])
    assert main(["run", str(path), "--out", ""]) == 0
    assert "tracker round trips" in capsys.readouterr().out
    # and in the recording, one value a frame at the frame's time
    from rerun.chunk import RrdReader

    rrd = tmp_path / "rt.rrd"
    assert main(["run", str(path), "--out", str(rrd)]) == 0
    chunks = [c for c in RrdReader(str(rrd)).stream() if c.entity_path == "/tracker/round_trip_ms"]
    assert chunks and sum(c.num_rows for c in chunks) == 10


# --- 1: centroid-only replies -------------------------------------------------------------
EXAMPLES = __import__("pathlib").Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("example", ["c-tracker/c-tracker", "centroid-client"])
def test_a_front_end_that_sends_centroids_alone_flies_lis_to_tracking(solver, example):
    import shutil

    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario, with_overrides

    if example.startswith("c-") and not (shutil.which("cc")):
        pytest.skip("no C compiler (cc)")
    sc = load_scenario(str(EXAMPLES / f"{example}.toml"))
    assert sc.star_tracker.external.protocol == 2  # it gets (and skips or reads) a HELLO
    s = Runner(with_overrides(sc, duration_s=20.0), solver=solver).run()
    assert s.time_to_first_fix_s is not None and s.time_to_first_fix_s < 0.5
    assert s.handoffs_lis_to_tracking == 1 and s.handoffs_tracking_to_lis == 0
    assert s.tracking_fraction > 0.95 and s.reasons == {"OK": s.frames}
    assert s.knowledge_rms_cross_arcsec < 12 and s.knowledge_rms_roll_arcsec < 15
    assert 1.5 < s.nees_mean < 5.0
    assert not s.failures and not s.tracker_problems and s.round_trip_ms["n"] == s.frames


def test_centroids_are_solved_lost_in_space_then_tracked_by_the_simulators_tracker(solver):
    from citlalli.random import stream
    from citlalli.startracker.camera import q_ic_from_pointing
    from citlalli.startracker.catalog import CatalogConfig, build_catalog
    from citlalli.startracker.centroid import CentroidConfig, find_centroids
    from citlalli.startracker.external import CentroidTracker
    from citlalli.startracker.render import StarRenderer

    q = q_ic_from_pointing(10.0, 60.0, 20.0)
    r = StarRenderer(CAM, build_catalog(CatalogConfig(mag_limit=CAM.render_mag_limit)),
                     stream(3, "camera_noise"))  # fmt: skip
    img = r.render(q).image
    uv = find_centroids(img, CentroidConfig(psf_sigma_px=CAM.optics.psf_sigma_px)).uv
    tr = CentroidTracker(CAM.geometry(), solver, CameraMount(), TrackerConfig(lost_after=2))
    outs = [tr.process_centroids(frame_of(img, t=0.2 * k), uv) for k in range(2)]
    assert [o.mode for o in outs] == [Mode.LOST_IN_SPACE, Mode.TRACKING]
    assert all(o.valid and o.matched >= 8 for o in outs) and tr.mode is Mode.TRACKING
    from citlalli.rotations import attitude_error

    assert np.degrees(np.linalg.norm(attitude_error(q, outs[1].q_ic))) * 3600 < 30
    # The matched centroids are measured ones, and the ids HIP numbers of the catalogue.
    assert all(np.min(np.linalg.norm(uv - m, axis=1)) == 0 for m in outs[1].matched_uv)
    assert set(outs[1].matched_hip) <= set(solver.db.hip.tolist())
    # Three frames without stars: lost in space after lost_after misses.
    for k in range(2):
        miss = tr.process_centroids(frame_of(img, t=0.6 + 0.2 * k), np.zeros((0, 2)))
        assert not miss.valid
    assert tr.mode is Mode.LOST_IN_SPACE


def test_a_centroids_reply_with_matched_stars_is_a_bad_reply():
    head = bytearray(wire.encode_centroids(3, np.ones((4, 2)), 1.0))
    head[164:168] = (2).to_bytes(4, "little")
    with pytest.raises(wire.WireError, match="CENTROIDS reply with 2 matched"):
        wire.decode_output_header(bytes(head[: wire.OUTPUT_HEADER_SIZE]))
    ok = wire.decode_output_header(wire.encode_centroids(3, np.ones((4, 2)), 1.0)[:168])
    assert ok.centroids_only and ok.n_centroids == 4 and ok.reason is None


# --- 2: HELLO -----------------------------------------------------------------------------
def test_protocol_2_sends_a_hello_with_the_scenarios_settings(solver, tmp_path):
    import json

    from citlalli.startracker.catalog import hipparcos_path

    dump = tmp_path / "hello.json"
    body = f"""
    if n == 0:
        open({str(dump)!r}, "w").write(json.dumps(dict(
            version=hello.version, epoch=hello.epoch_utc, w=hello.camera.width,
            fx=hello.camera.fx, rate=hello.rate_hz, lost_after=hello.lost_after,
            latency=hello.latency_s, sun=hello.sun_exclusion_deg, catalog=hello.catalog,
            cat_epoch=hello.catalog_epoch_jyear, path=hello.catalog_path,
            env=os.environ[wire.PROTOCOL_ENV], frame_version=head.version)))
    answer()
    """
    cmd = fake_tracker(tmp_path, "import json\n" + textwrap.dedent(body))
    ctx = context(solver)
    cfg = TrackerConfig(lost_after=4, latency_s=0.07)
    ctx = TrackerContext(ctx.camera, ctx.mount, cfg, 5.0, ctx.rng, ctx.solver_factory,
                         epoch_utc="2026-03-20T00:00:00Z")  # fmt: skip
    outs = fly(ExternalTracker(ctx, cmd, timeout_s=5.0, protocol=2), 2)
    assert [o.reason for o in outs] == [Reason.NO_MATCH] * 2
    h = json.loads(dump.read_text())
    assert h == {
        "version": 2, "epoch": "2026-03-20T00:00:00Z", "w": 16, "fx": ctx.camera.fx,
        "rate": 5.0, "lost_after": 4, "latency": 0.07, "sun": 45.0, "catalog": "hipparcos",
        "cat_epoch": 1991.25, "path": str(hipparcos_path()), "env": "2", "frame_version": 2,
    }  # fmt: skip


def test_a_version_1_client_gets_no_hello(solver, tmp_path):
    # A client written to version 1 reads a FRAME first, of version 1: protocol 1 is the default.
    body = "assert head.kind == wire.KIND_FRAME and head.version == 1, head\nanswer()"
    ext = ExternalTracker(context(solver), fake_tracker(tmp_path, body), timeout_s=5.0)
    assert [o.reason for o in fly(ext, 2)] == [Reason.NO_MATCH] * 2
    raw = wire.encode_end()
    assert wire.decode_frame_header(raw).kind == wire.KIND_END and len(raw) == 368


def test_the_hello_record_round_trips():
    h = wire.Hello(2, "2026-03-20T00:00:00Z", CAM.geometry(), np.array([1.0, 0, 0, 0]), 5.0, 3,
                   0.05, 45.0, 25.0, 12.0, 15.0, 0.8, 1.5, 4095.0, "hipparcos", 1991.25, 6.5,
                   "2026-01-01T00:00:00Z", "/some/where/hip2.dat")  # fmt: skip
    raw = wire.encode_hello(h)
    head = wire.decode_frame_header(raw[:368])
    assert head.kind == wire.KIND_HELLO and head.hello_rest_bytes == len(raw) - 368
    back = wire.decode_hello(raw)
    assert back.camera == h.camera and np.array_equal(back.q_bc, h.q_bc)
    assert {k: v for k, v in back.__dict__.items() if k not in ("camera", "q_bc")} == {
        k: v for k, v in h.__dict__.items() if k not in ("camera", "q_bc")
    }


# --- 3: real-time pacing, the TCP bind address ---------------------------------------------
class FakeClock:
    def __init__(self):
        self.now, self.sleeps = 100.0, []

    def clock(self):
        return self.now

    def sleep(self, s):
        self.sleeps.append(s)
        self.now += s


def test_realtime_sends_each_frame_at_its_wall_clock_time(solver, tmp_path):
    ext = ExternalTracker(context(solver), fake_tracker(tmp_path, "answer()"), timeout_s=5.0,
                          realtime=2.0)  # fmt: skip
    fake = FakeClock()
    ext.clock, ext.sleep = fake.clock, fake.sleep
    try:
        outs = []
        for k, work in enumerate([0.0, 0.03, 0.25, 0.0, 0.0]):  # the loop's own time a frame
            outs.append(ext.process_frame(frame_of(SMALL, t=0.2 * k)))
            fake.now += work
    finally:
        ext.close()
    # Frames 0.2 s apart at 2x real time: due 0.1 s apart on the wall clock. Frame 3 is
    # 0.15 s late (sent at once, counted); the clock goes on from it: frame 4 waits 0.1 s.
    assert fake.sleeps == pytest.approx([0.1, 0.07, 0.1])
    assert ext.late_frames == 1 and "after its wall-clock time" in ext.problems[0]
    # The latency is the round trip, in simulated seconds (x the factor), as in flight.
    assert [o.latency_s for o in outs] == pytest.approx([2 * r for r in ext.round_trips_s])
    assert ext.latency == "measured" and ext.max_latency_s == 10.0


def test_tcp_listens_on_loopback_unless_told_otherwise(solver, tmp_path):
    cmd = fake_tracker(tmp_path, "answer()")
    ext = ExternalTracker(context(solver), cmd, transport="tcp")
    assert ext.address.startswith("tcp:127.0.0.1:")
    assert [o.reason for o in fly(ext, 1)] == [Reason.NO_MATCH]
    ext = ExternalTracker(context(solver), cmd, transport="tcp", bind="0.0.0.0")
    assert ext.address.startswith("tcp:127.0.0.1:")  # every interface; the child on loopback
    assert [o.reason for o in fly(ext, 1)] == [Reason.NO_MATCH]


@pytest.mark.parametrize(
    "table, field",
    [
        ('transport = "unix"\nbind = "0.0.0.0"', "bind"),
        ('transport = "tcp"\nbind = "localhost:80"', "bind"),
        ('transport = "tcp"\nport = 70000', "port"),
        ("protocol = 4", "protocol"),
        ("realtime = -1.0", "realtime"),
    ],
)
def test_bad_external_settings_name_the_field(tmp_path, table, field):
    from citlalli.errors import ConfigError
    from citlalli.scenarios.schema import load_scenario

    path = _scenario_file(tmp_path, ["x"], table)
    with pytest.raises(ConfigError) as e:
        load_scenario(str(path))
    assert e.value.field == f"star_tracker.external.{field}" and str(path) in str(e.value)


def test_run_realtime_paces_an_external_tracker_and_refuses_others(tmp_path, capsys):
    import json

    from citlalli.scenarios.app.cli import main

    path = _scenario_file(tmp_path, fake_tracker(tmp_path, "answer()"), duration=1.0)
    assert main(["run", str(path), "--out", "", "--json", "--realtime", "50"]) == 1  # no fix
    s = json.loads(capsys.readouterr().out)
    assert s["round_trip_ms"]["n"] == s["frames"] == 5
    assert main(["run", "lis-to-tracking", "--no-images", "--out", "", "--realtime"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--realtime" in err and 'plugin = "external"' in err


# --- issue 30: protocol 3, the observer's velocity -------------------------------------------
V_OBS = np.array([6.0e3, -2.0e3, 3.0e4])  # m/s: the Earth's orbit and a LEO spacecraft's
OLD_FRAME = "<4sHHIIII42dQ"  # the version 1 and 2 FRAME header, as docs/plugins.md had it


def full_frame(t=1.5, **kw) -> StarFrame:
    img = np.arange(16 * 16, dtype=np.uint16).reshape(16, 16)
    fields = dict(w_b=np.array([1e-3, 2e-3, 3e-3]), sun_i=np.array([1.0, 0, 0]),
                  r_i=np.array([7e6, 0, 0]), v_obs_i_m_s=V_OBS)  # fmt: skip
    return frame_of(img, t=t, **{**fields, **kw})


def test_versions_1_and_2_frames_are_byte_for_byte_what_they_were():
    import hashlib
    import struct

    f = full_frame()
    g = f.camera
    for version in (1, 2):
        raw = wire.encode_frame(7, f, version)
        values = [1.5, 0.1, 1.0, 4095.0, g.fx, g.fy, g.cx, g.cy, *g.distortion, 1.0, 0, 0, 0,
                  1e-3, 2e-3, 3e-3, *[0.0] * 13, 1.0, 0, 0, 0, 0, 0, 7e6, 0, 0]  # fmt: skip
        head = struct.pack(OLD_FRAME, b"CTLF", version, 1, 7, 16, 16, 1 | 4 | 16, *values, 0)
        assert raw == head + f.image.astype("<u2").tobytes()  # no velocity, no flag 64
        back = wire.decode_frame(wire.decode_frame_header(raw[:368]), raw[368:])
        assert back.v_obs_i_m_s is None and np.array_equal(back.r_i, f.r_i)
        assert wire.encode_end(version) == struct.pack(OLD_FRAME, b"CTLF", version, 2,
                                                       *[0] * 4, *[0.0] * 42, 0)  # fmt: skip
    # sha256 of these records (and a version-2 HELLO) as the version-2 code (commit 30ca8b1)
    # made them
    records = (wire.encode_frame(7, f, 1), wire.encode_end(1), wire.encode_frame(7, f, 2),
               wire.encode_end(2), wire.encode_hello(hello_record(2, True)))  # fmt: skip
    assert [hashlib.sha256(b).hexdigest()[:16] for b in records] == [
        "524303bea5ed9a8a", "8b1b5b80badc472b", "4fe0ce8229c27154", "3c2f5621403d6cee",
        "e1d90486ff91b864",
    ]  # fmt: skip


def hello_record(version, aberration_correction):
    return wire.Hello(version, "2026-03-20T00:00:00Z", CAM.geometry(), np.array([1.0, 0, 0, 0]),
                      5.0, 3, 0.05, 45.0, 25.0, 12.0, 15.0, 0.8, 1.5, 4095.0, "hipparcos",
                      1991.25, 6.5, "2026-01-01T00:00:00Z", "/hip2.dat",
                      aberration_correction)  # fmt: skip


def test_the_hello_tells_the_aberration_setting_in_version_3_only():
    v2 = wire.encode_hello(hello_record(2, True))
    assert v2 == wire.encode_hello(hello_record(2, None)) and v2[300:368] == bytes(68)
    assert wire.decode_hello(v2).aberration_correction is None  # version 2: not told
    for on in (True, False):
        raw = wire.encode_hello(hello_record(3, on))
        assert raw[300:304] == int(on).to_bytes(4, "little") and raw[304:368] == bytes(64)
        assert raw[:300] == v2[:4] + (3).to_bytes(2, "little") + v2[6:300]
        assert wire.decode_hello(raw).aberration_correction is on


@pytest.mark.parametrize("shared", [False, True])
def test_a_version_3_frame_carries_the_velocity_after_its_header(tmp_path, shared):
    f = full_frame()
    sf = wire.SharedFrames(str(tmp_path / "frames.bin"), 2 * 16 * 16) if shared else None
    head, pixels = wire.frame_parts(3, f, sf, version=3)
    assert len(head) == 368 + 24 and len(pixels) == (0 if shared else 512)
    h = wire.decode_frame_header(head[:368])
    assert h.version == 3 and h.flags & wire.F_VELOCITY and h.extension_bytes == 24
    assert np.frombuffer(head[368:], "<f8").tolist() == V_OBS.tolist()
    h = wire.decode_frame_extension(h, head[368:])
    data = wire.SharedFramesReader(sf.path).pixels(h) if shared else pixels
    back = wire.decode_frame(h, data)
    assert np.array_equal(back.v_obs_i_m_s, V_OBS) and np.array_equal(back.image, f.image)
    # Without a velocity: flag 64 clear, zeros, None; the same 24 bytes follow.
    head, _ = wire.frame_parts(4, full_frame(v_obs_i_m_s=None), version=3)
    h = wire.decode_frame_header(head[:368])
    assert not h.flags & wire.F_VELOCITY and head[368:] == bytes(24)
    assert (
        wire.decode_frame(wire.decode_frame_extension(h, head[368:]), f.image.tobytes()).v_obs_i_m_s
        is None
    )
    # END has no extension in any version.
    assert wire.decode_frame_header(wire.encode_end(3)).extension_bytes == 0
    if sf is not None:
        sf.close()


def test_bad_velocities_are_refused_naming_the_field():
    with pytest.raises(ValueError, match=r"StarFrame.v_obs_i_m_s = \[nan"):
        wire.encode_frame(0, full_frame(v_obs_i_m_s=np.array([np.nan, 0, 0])), version=3)
    assert wire.encode_frame(0, full_frame(v_obs_i_m_s=[np.nan] * 3), version=2)  # not sent
    raw = bytearray(wire.encode_frame(5, full_frame(), version=3))
    h = wire.decode_frame_header(bytes(raw[:368]))
    with pytest.raises(wire.WireError, match="its extension was not read"):
        wire.decode_frame(h, raw[392:])
    for v, match in (([np.inf, 0, 0], "3 finite values"), ([3e8, 0, 0], "below c")):
        raw[368:392] = np.asarray(v, "<f8").tobytes()
        with pytest.raises(wire.WireError, match=rf"frame 5: v_obs_i_m_s .*{match}"):
            wire.decode_frame_extension(h, bytes(raw[368:392]))
    with pytest.raises(wire.WireError, match=r"a 10-byte frame extension \(expected 24\)"):
        wire.decode_frame_extension(h, bytes(10))


@pytest.mark.parametrize("protocol", [1, 2, 3])
def test_only_a_version_3_client_gets_the_velocity(solver, tmp_path, protocol):
    import json

    dump = tmp_path / "seen.json"
    body = f"""
    if n == 0:
        open({str(dump)!r}, "w").write(json.dumps(dict(
            version=head.version, flags=head.flags,
            v=None if frame.v_obs_i_m_s is None else frame.v_obs_i_m_s.tolist(),
            aberration=None if hello is None else hello.aberration_correction)))
    answer()
    """
    cmd = fake_tracker(tmp_path, "import json\n" + textwrap.dedent(body))
    ext = ExternalTracker(context(solver), cmd, timeout_s=5.0, protocol=protocol)
    try:  # the client reads two frames (the second after the extension): no desync
        outs = [ext.process_frame(full_frame(t=0.2 * k)) for k in range(2)]
    finally:
        ext.close()
    assert [o.reason for o in outs] == [Reason.NO_MATCH] * 2 and ext.failure is None
    seen = json.loads(dump.read_text())
    assert seen["version"] == protocol
    assert seen["v"] == (V_OBS.tolist() if protocol == 3 else None)
    assert bool(seen["flags"] & wire.F_VELOCITY) is (protocol == 3)
    assert seen["aberration"] == {1: None, 2: None, 3: True}[protocol]


SKIES = [(120, 10, 10), (250, -15, 80), (10, 20, 200)]  # ra, dec, roll (deg)


def aberrated_frames(pointings=SKIES):
    """Frames of the lis-15deg camera rendered at apparent places for ``V_OBS`` (as
    tests/test_apparent.py), 0.2 s apart, each with its own noise, and their true ``q_ic``."""
    from citlalli.random import stream
    from citlalli.startracker.camera import q_ic_from_pointing
    from citlalli.startracker.catalog import CatalogConfig, build_catalog
    from citlalli.startracker.render import StarRenderer

    cfg = star_camera_preset("lis-15deg")
    cat = build_catalog(CatalogConfig(mag_limit=7.0))
    out = []
    for k, (ra, dec, roll) in enumerate(pointings):
        q = q_ic_from_pointing(ra, dec, roll)
        r = StarRenderer(cfg, cat, stream(10 + k, "camera_noise"))
        f = StarFrame(
            t=0.2 * k, exposure_s=0.1, image=r.render(q, v_obs_m_s=V_OBS).image,
            gain_e_per_dn=cfg.sensor.gain_e_per_dn, saturation_dn=float(cfg.sensor.max_dn),
            camera=r.geometry, mount=CameraMount(), v_obs_i_m_s=V_OBS,
        )  # fmt: skip
        out.append((q, f))
    return cfg, out


def cross_arcsec(q_true, q_ic) -> float:
    from citlalli.rotations import attitude_error

    return float(np.degrees(np.linalg.norm(attitude_error(q_true, q_ic)[:2])) * 3600)


def test_the_reference_client_corrects_aberration_out_of_process(solver):
    """``serve`` at protocol 3 gives the built-in tracker's corrected attitudes on the same
    frames (lost in space, then tracking); at protocol 2 (no velocity) the ~20" of aberration
    stays in them."""
    from dataclasses import replace

    from citlalli.startracker.centroid import CentroidConfig
    from citlalli.startracker.tracker import StarTracker
    from citlalli.startracker.tracking import TrackingConfig

    cfg, frames = aberrated_frames([SKIES[0]] * 3)  # one sky, three frames
    gain, geo = cfg.sensor.gain_e_per_dn, frames[0][1].camera
    tc = TrackerConfig(latency_s=0.0, centroid=CentroidConfig(psf_sigma_px=0.8, gain_e_per_dn=gain),
                       tracking=TrackingConfig(psf_sigma_px=0.8, gain_e_per_dn=gain),
                       saturation_dn=float(cfg.sensor.max_dn))  # fmt: skip
    ctx = TrackerContext(geo, CameraMount(), tc, 5.0, np.random.default_rng(0), lambda: solver)
    cmd = ["{python}", "-m", "citlalli.startracker.serve"]
    err = {}
    for protocol in (2, 3):
        ext = ExternalTracker(ctx, cmd, timeout_s=20.0, startup_timeout_s=120.0,
                              protocol=protocol)  # fmt: skip
        try:
            outs = [ext.process_frame(f) for _, f in frames]
        finally:
            ext.close()
        assert all(o.valid for o in outs) and ext.failure is None, ext.problems
        assert [o.mode for o in outs] == [Mode.LOST_IN_SPACE] + [Mode.TRACKING] * 2
        err[protocol] = [cross_arcsec(q, o.q_ic) for (q, _), o in zip(frames, outs, strict=True)]
        if protocol == 3:  # the built-in tracker, in process, on the same frames
            inner = StarTracker(geo, solver, CameraMount(), tc)
            for (_, f), o in zip(frames, outs, strict=True):
                mine = inner.process_frame(f)
                assert cross_arcsec(mine.q_ic, o.q_ic) < 1e-6 and o.matched == mine.matched
    # Measured (2026-12-25): protocol 3 0.78 / 0.79 / 0.11", protocol 2 21.9 / 20.3 / 21.1".
    assert max(err[3]) < 3.0 and min(err[2]) > 12.0, err
    # The scenario's aberration_correction = false reaches it in the HELLO: not corrected.
    off = replace(ctx, config=replace(tc, aberration_correction=False))
    ext = ExternalTracker(off, cmd, timeout_s=20.0, startup_timeout_s=120.0, protocol=3)
    try:
        out = ext.process_frame(frames[0][1])
    finally:
        ext.close()
    assert cross_arcsec(frames[0][0], out.q_ic) > 12.0


def test_centroids_are_corrected_with_the_simulators_frame(solver):
    """A front end's centroids (CENTROIDS) are solved by the simulator's tracker, which corrects
    with the frame's own velocity whatever the protocol version."""
    from citlalli.startracker.centroid import CentroidConfig, find_centroids
    from citlalli.startracker.external import CentroidTracker

    cfg, frames = aberrated_frames()
    err = {True: [], False: []}
    for q, f in frames:
        uv = find_centroids(f.image, CentroidConfig(psf_sigma_px=0.8)).uv
        for given in (True, False):
            tr = CentroidTracker(f.camera, solver, CameraMount(), TrackerConfig())
            frame = f if given else StarFrame(**{**f.__dict__, "v_obs_i_m_s": None})
            out = tr.process_centroids(frame, uv)
            assert out.valid
            err[given].append(cross_arcsec(q, out.q_ic))
    # Measured (2026-12-25): given 0.78 / 0.51 / 1.08", not given 21.7 / 20.7 / 19.2".
    assert max(err[True]) < 3.0 and min(err[False]) > 12.0, err


def test_the_c_front_end_flies_protocol_3(solver):
    """The C client reads version 3's extension (and ignores the velocity): its CENTROIDS are
    solved and corrected by the simulator."""
    import shutil
    import tomllib

    if not shutil.which("cc"):
        pytest.skip("no C compiler (cc)")
    toml = tomllib.loads((EXAMPLES / "c-tracker" / "c-tracker.toml").read_text())
    cmd = toml["star_tracker"]["external"]["command"]
    cfg, frames = aberrated_frames([SKIES[1]] * 2)  # lost in space, then tracking
    ctx = TrackerContext(frames[0][1].camera, CameraMount(), TrackerConfig(), 5.0,
                         np.random.default_rng(0), lambda: solver)  # fmt: skip
    ext = ExternalTracker(ctx, cmd, cwd=str(EXAMPLES / "c-tracker"), timeout_s=10.0, protocol=3)
    try:
        outs = [ext.process_frame(f) for _, f in frames]
    finally:
        ext.close()
    assert ext.failure is None and all(o.valid for o in outs), ext.problems
    assert max(cross_arcsec(q, o.q_ic) for (q, _), o in zip(frames, outs, strict=True)) < 3.0


def test_the_example_python_plugin_corrects_with_the_frames_velocity(solver):
    """examples/python_tracker.py reads the velocity from each StarFrame (its context has none)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("python_tracker", EXAMPLES / "python_tracker.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    _, frames = aberrated_frames()
    err = {True: [], False: []}
    for q, f in frames:
        ctx = TrackerContext(f.camera, CameraMount(), TrackerConfig(), 5.0,
                             np.random.default_rng(0), lambda: solver)  # fmt: skip
        for given in (True, False):
            frame = f if given else StarFrame(**{**f.__dict__, "v_obs_i_m_s": None})
            out = example.MyTracker(ctx).process_frame(frame)
            assert out.valid
            err[given].append(cross_arcsec(q, out.q_ic))
    # Tracking from the estimator's prior (10" 1-sigma about the truth): corrected too.
    prior = dict(prior_q_ib=CameraMount().q_ib(q), prior_P_b=np.eye(3) * (10 / 206265) ** 2)
    for given in (True, False):
        frame = StarFrame(**{**f.__dict__, **prior, "v_obs_i_m_s": V_OBS if given else None})
        out = example.MyTracker(ctx).process_frame(frame)
        assert out.valid  # the track() branch: a prior was given
        err[given].append(cross_arcsec(q, out.q_ic))
    # Measured (2026-12-25): given 0.85 / 0.49 / 0.65" and 0.99" tracking, not given 21.9 /
    # 20.7 / 18.7" and 19.0".
    assert max(err[True]) < 3.0 and min(err[False]) > 12.0, err
