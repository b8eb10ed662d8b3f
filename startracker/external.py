"""A star tracker that runs as its own program, spoken to over :mod:`~.wire`.

:class:`ExternalTracker` implements :class:`~.interfaces.StarTrackerPlugin` for the loop: it
starts the tracker's command, sends it each frame and reads its answer. Nothing the program does
can hang or crash the run:

* no reply within ``timeout_s`` (``startup_timeout_s`` for the first frame, which may carry the
  program's warm-up): the frame's reason is ``TRACKER_TIMEOUT`` (a late reply is dropped by its
  ``seq``); after ``max_timeouts`` frames in a row without a reply the program is taken as hung
  and killed. Sending and receiving share the frame's deadline, and a frame the program has not
  finished reading stays queued (the next frame goes after it; a frame not begun when the next
  one is due is dropped), so a stalled program costs one timeout a frame in every transport and
  pixel mode, never a fatal one;
* the program exits or closes the connection: ``TRACKER_CRASHED`` for that frame and every later
  one, with its exit status in :attr:`ExternalTracker.problems`;
* a reply that breaks the protocol: ``TRACKER_BAD_REPLY``, and the program is stopped (the
  stream cannot be trusted after it).

After a crash, a hang or a stop the tracker's mode is lost in space, and
:attr:`ExternalTracker.failure` says which happened: the run's result is then a failure (exit
status 1). A :data:`~.wire.CENTROIDS` reply carries centroids alone: they are identified and
solved by the simulator's own tracker (:class:`CentroidTracker`: lost in space, tracking from the
estimator's prior, its mode logic and ``lost_after``), whose mode is then the tracker's.

With ``latency = "measured"`` each output is applied after the round trip the simulator
measured (frame transfer, the tracker's compute time and the reply), not the scenario's fixed
``latency_s``: what a real tracker's latency would be, at the cost of bit-for-bit repeatability.
With ``realtime`` (a factor; ``citlalli run --realtime``) each frame is sent when the wall clock
reaches its time (scaled by the factor) and the latency is the measured one.
"""

from __future__ import annotations

import math
import os
import select
import socket
import subprocess
import tempfile
import time

import numpy as np

from citlalli.errors import PluginError
from citlalli.startracker import wire
from citlalli.startracker.centroid import Centroids
from citlalli.startracker.exclusion import view_geometry
from citlalli.startracker.interfaces import TrackerContext
from citlalli.startracker.messages import StarFrame, TrackerOutput
from citlalli.startracker.modes import Mode
from citlalli.startracker.reasons import Reason
from citlalli.startracker.tracker import StarTracker
from citlalli.startracker.tracking import track

LATENCIES = ("fixed", "measured")
PIXELS = wire.PIXELS


class CentroidTracker(StarTracker):
    """The simulator's tracker on centroids a front end measured (:data:`~.wire.CENTROIDS`
    replies): the built-in exclusion and rate checks, tracking from its last solution or the
    estimator's prior, lost in space otherwise, its mode logic, and its aberration correction
    from the simulator's frame (``v_obs_i_m_s``, whatever the protocol version: the front end
    never needs the velocity)."""

    def process_centroids(self, frame: StarFrame, uv: np.ndarray) -> TrackerOutput:
        t0 = time.perf_counter()
        cfg, mode, t = self.config, self.mode, frame.t
        uv = np.asarray(uv, float).reshape(-1, 2)
        w_c = None if frame.w_b is None else self.mount.w_c(frame.w_b)

        def out(reason: Reason) -> TrackerOutput:
            self._miss()
            ms = (time.perf_counter() - t0) * 1e3
            return TrackerOutput(
                t, mode, reason, centroids_uv=uv, process_ms=ms, latency_s=cfg.latency_s
            )

        q_guess = self._guess(t, w_c, frame.prior_q_ib)
        seen = (frame.sun_i, frame.moon_i, frame.r_i)
        if q_guess is not None and any(x is not None for x in seen):
            from citlalli.rotations import quat_to_matrix

            view = view_geometry(
                quat_to_matrix(q_guess).T, cfg.exclusion, frame.sun_i, frame.moon_i, frame.r_i
            )
            if view.blinded_by:
                return out(view.blinded_by[0])
        if w_c is not None:
            smear = math.hypot(w_c[0], w_c[1]) * frame.exposure_s * self.geometry.fx
            if smear > cfg.max_smear_px:
                return out(Reason.RATE_TOO_HIGH)
        db = self.solver.db
        if mode is Mode.TRACKING or frame.prior_q_ib is not None:
            prior = self._prior(t, w_c, frame.prior_q_ib, frame.prior_P_b)
            if prior is not None:
                tr = track(*prior, self.geometry, db.u_i, db.tree, centroids_uv=uv,
                           config=cfg.tracking)  # fmt: skip
                if tr.ok:
                    s = tr.solution
                    return self._accept(
                        t, mode, s.q_ic, s.P_c, tr.matched_stars, uv, tr.uv, s.rms_arcsec, t0,
                        v_obs=frame.v_obs_i_m_s,
                    )  # fmt: skip
                if mode is Mode.TRACKING:
                    return out(tr.reason)
        g = self.geometry
        cents = Centroids.from_pixels(uv, (g.height, g.width))
        res = self.solver.solve_centroids(cents, g, focal_known=True)
        if not res.ok:
            return out(res.reason)
        return self._accept(
            t, mode, res.q_ic, res.attitude.P_c, res.matched_hip, uv,
            uv[res.matched_centroids], res.rms_arcsec, t0, hip=True, v_obs=frame.v_obs_i_m_s,
        )  # fmt: skip


def hello_of(context: TrackerContext, version: int) -> wire.Hello:
    """The HELLO record the simulator sends a protocol-2 or -3 tracker: the scenario's epoch,
    the camera and mount as calibrated, the frame rate, the tracker settings (version 3: also
    whether it corrects aberration) and the catalogue."""
    from citlalli.startracker.catalog import (
        GAIA_EPOCH_JYEAR,
        HIPPARCOS_EPOCH_JYEAR,
        gaia_path,
        hipparcos_path,
    )

    cfg = context.config
    db = context.solver.db.config
    try:
        path = str(hipparcos_path() if db.catalog == "hipparcos" else gaia_path())
    except Exception:  # not installed: the tracker is told so by an empty path
        path = ""
    return wire.Hello(
        version=version,
        epoch_utc=context.epoch_utc,
        camera=context.camera,
        q_bc=context.mount.q_bc,
        rate_hz=float(context.rate_hz),
        lost_after=int(cfg.lost_after),
        latency_s=float(cfg.latency_s),
        sun_exclusion_deg=cfg.exclusion.sun_deg,
        earth_limb_exclusion_deg=cfg.exclusion.earth_limb_deg,
        moon_exclusion_deg=cfg.exclusion.moon_deg,
        max_smear_px=cfg.max_smear_px,
        psf_sigma_px=cfg.centroid.psf_sigma_px,
        gain_e_per_dn=cfg.centroid.gain_e_per_dn,
        saturation_dn=math.nan if cfg.saturation_dn is None else float(cfg.saturation_dn),
        catalog=db.catalog,
        catalog_epoch_jyear=GAIA_EPOCH_JYEAR if db.catalog == "gaia" else HIPPARCOS_EPOCH_JYEAR,
        catalog_mag_limit=db.mag_limit,
        catalog_positions_utc=db.epoch_utc,
        catalog_path=path,
        aberration_correction=(
            bool(cfg.aberration_correction) if version >= wire.VELOCITY_VERSION else None
        ),
    )


class ExternalTracker:
    """The tracker program ``command`` (a list of arguments), started once per run.

    Parameters
    ----------
    context
        The run's :class:`~.interfaces.TrackerContext` (its ``latency_s`` is the fixed latency).
    command
        The program and its arguments; ``{python}`` in an argument is this Python interpreter.
    timeout_s
        How long to wait for each reply (s).
    startup_timeout_s
        How long to wait for the program to connect, and for its first reply (s).
    max_timeouts
        Frames in a row without a reply after which the program is taken as hung and killed.
    latency
        ``"fixed"``: the scenario's ``latency_s``; ``"measured"``: the round trip (s).
    transport
        ``"unix"`` (a Unix-domain socket; TCP where there are none) or ``"tcp"``.
    pixels
        ``"socket"`` (after each header) or ``"shared-memory"`` (the shared frame file of
        :mod:`~.wire`; the program must support it).
    protocol
        The protocol version to speak (1; 2: a HELLO record first; 3: as 2, and each frame
        carries the observer's velocity ``v_obs_i_m_s``, :mod:`~.wire`).
    bind, port
        Where a TCP transport listens: loopback and a free port by default; another address
        (``"0.0.0.0"``) for a tracker on another machine.
    realtime
        0: frames as fast as the loop makes them; a factor > 0: each frame sent when the wall
        clock reaches its time divided by the factor, and the latency measured (s of wall
        clock times the factor).
    """

    def __init__(
        self,
        context: TrackerContext,
        command: list[str],
        timeout_s: float = 2.0,
        startup_timeout_s: float = 30.0,
        max_timeouts: int = 5,
        latency: str = "fixed",
        cwd: str | None = None,
        transport: str = "unix",
        pixels: str = "socket",
        protocol: int = 1,
        bind: str = "127.0.0.1",
        port: int = 0,
        realtime: float = 0.0,
    ):
        import sys

        self.context = context
        self.command = [a.replace("{python}", sys.executable) for a in command]
        self.timeout_s = float(timeout_s)
        self.startup_timeout_s = float(startup_timeout_s)
        self.max_timeouts = int(max_timeouts)
        self.realtime = float(realtime)
        self.latency = "measured" if self.realtime > 0 else latency
        self.version = int(protocol)
        if self.version not in wire.VERSIONS:
            allowed = ", ".join(map(str, wire.VERSIONS))
            raise PluginError(f"external star tracker: protocol {protocol} (allowed: {allowed})")
        self.fixed_latency_s = context.config.latency_s
        #: The longest latency an output can carry (s): the loop sizes its queues with it.
        scale = self.realtime if self.realtime > 0 else 1.0
        self.max_latency_s = (
            self.timeout_s * scale if self.latency == "measured" else self.fixed_latency_s
        )
        self.mode = Mode.LOST_IN_SPACE
        #: What went wrong, one line each (``t``: the frame's time), for the run's summary.
        self.problems: list[str] = []
        #: Round-trip times of the frames answered (s), and each one's frame time (s).
        self.round_trips_s: list[float] = []
        self.round_trip_t: list[float] = []
        #: Why the program is gone (it crashed, hung or was stopped for a bad reply), or None.
        self.failure: str | None = None
        #: Frames sent after their wall-clock time (``realtime`` only).
        self.late_frames = 0
        self._seq = 0
        self._timeouts = 0
        self._dead: Reason | None = None
        self._sock: socket.socket | None = None
        self._rx = bytearray()
        self._tx: list[list[memoryview]] = []  # records not yet wholly sent
        self._tx_begun = False  # whether the first of them is partly sent
        self._centroid_tracker: CentroidTracker | None = None
        self._wall0: tuple[float, float] | None = None
        #: The wall clock and the sleep the real-time pacing uses (a test gives its own).
        self.clock, self.sleep = time.monotonic, time.sleep
        if transport == "unix" and not hasattr(socket, "AF_UNIX"):
            transport = "tcp"
        hello = wire.encode_hello(hello_of(context, self.version)) if self.version >= 2 else None
        self._folder = tempfile.TemporaryDirectory(prefix="citlalli-tracker-")
        try:
            listener, addr = wire.listen(transport, self._folder.name, bind, port)
        except OSError as exc:
            self._folder.cleanup()
            raise PluginError(
                f"external star tracker: cannot listen on {transport} {bind}:{port}: {exc}"
            ) from None
        #: The address the program was given (``unix:PATH`` or ``tcp:HOST:PORT``).
        self.address = addr
        env = dict(os.environ, **{wire.ADDR_ENV: addr, wire.PROTOCOL_ENV: str(self.version)})
        self._shared = None
        if pixels == "shared-memory":
            g = context.camera
            path = os.path.join(self._folder.name, "frames.bin")
            self._shared = wire.SharedFrames(path, 2 * g.width * g.height)
            env[wire.FRAMES_ENV] = path
        try:
            self.proc = subprocess.Popen(
                self.command,
                env=env,
                cwd=cwd,
                stdin=subprocess.DEVNULL,
                start_new_session=True,  # a Ctrl-C at the terminal is the loop's to handle
            )
        except OSError as exc:
            listener.close()
            self._folder.cleanup()
            raise PluginError(
                f"external star tracker {self.command!r}: cannot start: {exc}"
            ) from None
        deadline = time.monotonic() + startup_timeout_s
        try:
            listener.settimeout(0.05)
            while self._sock is None:
                try:
                    self._sock, _ = listener.accept()
                except TimeoutError:
                    if self.proc.poll() is not None:
                        raise PluginError(
                            f"external star tracker {self.command!r} exited with status "
                            f"{self.proc.returncode} before connecting"
                        ) from None
                    if time.monotonic() > deadline:
                        self._kill()
                        raise PluginError(
                            f"external star tracker {self.command!r} did not connect to "
                            f"{addr} within {startup_timeout_s:g} s"
                        ) from None
        finally:
            listener.close()
        if self._sock.family in (socket.AF_INET, socket.AF_INET6):
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.setblocking(False)
        if hello is not None:
            self._tx.append([memoryview(hello)])

    # ------------------------------------------------------------------------------------
    def process_frame(self, frame: StarFrame) -> TrackerOutput:
        """Send ``frame``, read its answer (module docstring for what can go wrong)."""
        if self._dead is not None:
            return self._fail(frame, self._dead)
        self._pace(frame)
        seq = self._seq
        self._seq += 1
        # Records not begun when the next frame is due are dropped (the program, late on an
        # earlier frame, never saw them: they already timed out); a partly sent one is finished.
        keep = 1 if self._tx_begun else 0
        if len(self._tx) > keep and seq > 0:
            del self._tx[keep:]
        t0 = time.perf_counter()
        # The first frame may carry the program's warm-up (loading, compiling): it gets the
        # startup timeout.
        wait = self.startup_timeout_s if seq == 0 else self.timeout_s
        deadline = time.monotonic() + wait
        try:
            parts = wire.frame_parts(seq, frame, self._shared, self.version)
            self._tx.append([memoryview(p).cast("B") for p in parts if len(p)])
            head, arrays = self._exchange(seq, deadline)
        except TimeoutError:
            return self._timeout(frame, seq, wait)
        except wire.WireError as exc:
            return self._die(
                frame, Reason.TRACKER_BAD_REPLY, f"bad reply to frame {seq}: {exc}; stopped",
                "stopped for a bad reply",
            )  # fmt: skip
        except (OSError, EOFError) as exc:
            return self._die(frame, Reason.TRACKER_CRASHED, self._exit_text(exc), "crashed")
        rtt = time.perf_counter() - t0
        self._timeouts = 0
        self.round_trips_s.append(rtt)
        self.round_trip_t.append(frame.t)
        lat = rtt * (self.realtime or 1.0) if self.latency == "measured" else self.fixed_latency_s
        try:
            out = wire.decode_output(head, arrays, frame, lat)
        except wire.WireError as exc:
            return self._die(
                frame, Reason.TRACKER_BAD_REPLY, f"bad reply to frame {seq}: {exc}; stopped",
                "stopped for a bad reply",
            )  # fmt: skip
        if not head.centroids_only:
            self.mode = head.mode_now
            return out
        # Centroids alone: the simulator's own tracker identifies and solves them.
        inner = self._inner()
        solved = inner.process_centroids(frame, out.centroids_uv)
        self.mode = inner.mode
        from dataclasses import replace

        ms = solved.process_ms
        extra = ms * 1e-3 * (self.realtime or 1.0) if self.latency == "measured" else 0.0
        return replace(solved, process_ms=head.process_ms + ms, latency_s=lat + extra)

    def _inner(self) -> CentroidTracker:
        if self._centroid_tracker is None:
            c = self.context
            self._centroid_tracker = CentroidTracker(c.camera, c.solver, c.mount, c.config)
        return self._centroid_tracker

    def _pace(self, frame: StarFrame) -> None:
        """With ``realtime``: wait for the wall-clock time of ``frame``."""
        if self.realtime <= 0:
            return
        now = self.clock()
        if self._wall0 is None:
            self._wall0 = (now, frame.t)
            return
        due = self._wall0[0] + (frame.t - self._wall0[1]) / self.realtime
        period = 1.0 / max(self.context.rate_hz, 1e-9) / self.realtime  # wall-clock s
        if due > now:
            self.sleep(due - now)
            return
        if now - due > 0.5 * period:
            self.late_frames += 1
            if self.late_frames == 1:
                self.problems.append(
                    f"t = {frame.t:.3f} s: frame sent {now - due:.3f} s after its wall-clock "
                    "time (the loop or the tracker's replies are slower than real time)"
                )
        if now - due > period:  # the clock goes on from here (not every later frame late)
            self._wall0 = (now, frame.t)

    def _exchange(self, seq: int, deadline: float):
        """Send what is queued and read replies until the one to ``seq`` (older ones dropped),
        both within ``deadline``; returns its header and arrays."""
        sock, H = self._sock, wire.OUTPUT_HEADER_SIZE
        while True:
            while len(self._rx) >= H:
                head = wire.decode_output_header(bytes(self._rx[:H]))
                total = H + head.n_array_bytes
                if len(self._rx) < total:
                    break
                arrays = bytes(self._rx[H:total])
                del self._rx[:total]
                if head.seq == seq:
                    return head, arrays
                if head.seq > seq:
                    raise wire.WireError(f"a reply to frame {head.seq}, not yet sent")
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            r, w, _ = select.select([sock], [sock] if self._tx else [], [], left)
            if w:
                self._send_some()
            if r:
                try:
                    chunk = sock.recv(1 << 16)
                except BlockingIOError:
                    continue
                if not chunk:
                    raise EOFError("the tracker closed the connection")
                self._rx += chunk

    def _send_some(self) -> None:
        """Send as much of the queued records as the socket takes now."""
        views, sock = self._tx[0], self._sock
        try:
            n = sock.sendmsg(views) if hasattr(sock, "sendmsg") else sock.send(views[0])
        except BlockingIOError:
            return
        self._tx_begun = True
        while views and n >= len(views[0]):
            n -= len(views[0])
            views.pop(0)
        if views and n:
            views[0] = views[0][n:]
        if not views:
            self._tx.pop(0)
            self._tx_begun = False

    def _fail(self, frame: StarFrame, reason: Reason) -> TrackerOutput:
        return TrackerOutput(frame.t, self.mode, reason, latency_s=self.fixed_latency_s)

    def _timeout(self, frame: StarFrame, seq: int, wait: float) -> TrackerOutput:
        self._timeouts += 1
        if self._timeouts >= self.max_timeouts:
            return self._die(
                frame,
                Reason.TRACKER_TIMEOUT,
                f"no reply to {self._timeouts} frames in a row (last: frame {seq}, within "
                f"{wait:g} s); taken as hung and stopped",
                "hung",
            )
        if self._timeouts == 1:
            self.problems.append(f"t = {frame.t:.3f} s: no reply to frame {seq} within {wait:g} s")
        return self._fail(frame, Reason.TRACKER_TIMEOUT)

    def _die(self, frame: StarFrame, reason: Reason, text: str, what: str) -> TrackerOutput:
        self.problems.append(f"t = {frame.t:.3f} s: {text}")
        self.failure = f"the star tracker {what} at t = {frame.t:.3f} s ({text})"
        self._dead = reason
        self.mode = Mode.LOST_IN_SPACE  # no tracker: no track
        self._kill()
        return self._fail(frame, reason)

    def _exit_text(self, exc: BaseException) -> str:
        try:
            code = self.proc.wait(timeout=1.0)
            return f"the tracker exited with status {code}"
        except subprocess.TimeoutExpired:
            return f"the connection failed ({exc})"

    def round_trip_stats(self) -> dict | None:
        """Median, 95th percentile and maximum of the round trips (ms), and their count."""
        if not self.round_trips_s:
            return None
        ms = np.asarray(self.round_trips_s) * 1e3
        return {
            "n": len(ms),
            "median_ms": float(np.median(ms)),
            "p95_ms": float(np.percentile(ms, 95)),
            "max_ms": float(ms.max()),
        }

    def _kill(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5.0)
        if self._shared is not None:
            self._shared.close()
            self._shared = None
        self._folder.cleanup()

    def close(self) -> None:
        """Send END, give the program a moment to exit, then stop it."""
        if self._sock is not None and self._dead is None:
            try:
                self._sock.setblocking(True)
                self._sock.settimeout(1.0)
                if not self._tx_begun:  # else the stream is mid-record: END would be garbage
                    self._sock.sendall(wire.encode_end(self.version))
                    self.proc.wait(timeout=2.0)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self._kill()

    def __del__(self):  # a run that failed before close()
        try:
            self._kill()
        except Exception:
            pass
