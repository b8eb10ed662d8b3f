"""A star tracker that runs as its own program, spoken to over :mod:`~.wire`.

:class:`ExternalTracker` implements :class:`~.interfaces.StarTrackerPlugin` for the loop: it
starts the tracker's command, sends it each frame and reads its answer. Nothing the program does
can hang or crash the run:

* no reply within ``timeout_s`` (``startup_timeout_s`` for the first frame, which may carry the
  program's warm-up): the frame's reason is ``TRACKER_TIMEOUT`` (a late reply is
  dropped by its ``seq``); after ``max_timeouts`` in a row the program is taken as hung and
  killed;
* the program exits or closes the connection: ``TRACKER_CRASHED`` for that frame and every later
  one, with its exit status in :attr:`ExternalTracker.problems`;
* a reply that breaks the protocol: ``TRACKER_BAD_REPLY``, and the program is stopped (the
  stream cannot be trusted after it).

The run's summary lists :attr:`~ExternalTracker.problems`; the recording shows the reasons.
With ``latency = "measured"`` each output is applied after the round trip the simulator
measured (frame transfer, the tracker's compute time and the reply), not the scenario's fixed
``latency_s``: what a real tracker's latency would be, at the cost of bit-for-bit repeatability.
"""

from __future__ import annotations

import os
import socket
import subprocess
import tempfile
import time

from citlalli.errors import PluginError
from citlalli.startracker import wire
from citlalli.startracker.interfaces import TrackerContext
from citlalli.startracker.messages import StarFrame, TrackerOutput
from citlalli.startracker.modes import Mode
from citlalli.startracker.reasons import Reason

LATENCIES = ("fixed", "measured")
PIXELS = wire.PIXELS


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
        How long to wait for the program to connect (s).
    max_timeouts
        Timeouts in a row after which the program is taken as hung and killed.
    latency
        ``"fixed"``: the scenario's ``latency_s``; ``"measured"``: the round trip (s).
    transport
        ``"unix"`` (a Unix-domain socket; TCP where there are none) or ``"tcp"`` (loopback).
    pixels
        ``"socket"`` (after each header) or ``"shared-memory"`` (the shared frame file of
        :mod:`~.wire`; the program must support it).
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
    ):
        import sys

        self.command = [a.replace("{python}", sys.executable) for a in command]
        self.timeout_s = float(timeout_s)
        self.startup_timeout_s = float(startup_timeout_s)
        self.max_timeouts = int(max_timeouts)
        self.latency = latency
        self.fixed_latency_s = context.config.latency_s
        #: The longest latency an output can carry (s): the loop sizes its queues with it.
        self.max_latency_s = self.timeout_s if latency == "measured" else self.fixed_latency_s
        self.mode = Mode.LOST_IN_SPACE
        #: What went wrong, one line each (``t``: the frame's time), for the run's summary.
        self.problems: list[str] = []
        #: Round-trip times of the frames answered (s).
        self.round_trips_s: list[float] = []
        self._seq = 0
        self._timeouts = 0
        self._dead: Reason | None = None
        self._sock: socket.socket | None = None
        self._rx = bytearray()
        if transport == "unix" and not hasattr(socket, "AF_UNIX"):
            transport = "tcp"
        self._folder = tempfile.TemporaryDirectory(prefix="citlalli-tracker-")
        listener, addr = wire.listen(transport, self._folder.name)
        #: The address the program was given (``unix:PATH`` or ``tcp:HOST:PORT``).
        self.address = addr
        env = dict(os.environ, **{wire.ADDR_ENV: addr})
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
        if self._sock.family == socket.AF_INET:
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    # ------------------------------------------------------------------------------------
    def process_frame(self, frame: StarFrame) -> TrackerOutput:
        """Send ``frame``, read its answer (module docstring for what can go wrong)."""
        if self._dead is not None:
            return self._fail(frame, self._dead)
        seq = self._seq
        self._seq += 1
        t0 = time.perf_counter()
        try:
            self._sock.settimeout(self.startup_timeout_s if seq == 0 else self.timeout_s)
            wire.send_parts(self._sock, wire.frame_parts(seq, frame, self._shared))
        except TimeoutError:
            return self._die(
                frame, Reason.TRACKER_TIMEOUT, f"the tracker did not take frame {seq} in time"
            )
        except OSError as exc:
            return self._die(frame, Reason.TRACKER_CRASHED, self._exit_text(exc))
        # The first frame may carry the program's warm-up (loading, compiling): it gets the
        # startup timeout.
        wait = self.startup_timeout_s if seq == 0 else self.timeout_s
        deadline = time.monotonic() + wait
        H = wire.OUTPUT_HEADER_SIZE
        try:
            while True:  # replies to older frames (late after a timeout) are dropped
                self._fill(H, deadline)
                head = wire.decode_output_header(bytes(self._rx[:H]))
                total = H + head.n_array_bytes
                self._fill(total, deadline)
                arrays = bytes(self._rx[H:total])
                del self._rx[:total]
                if head.seq == seq:
                    break
                if head.seq > seq:
                    raise wire.WireError(f"a reply to frame {head.seq}, not yet sent")
        except TimeoutError:
            return self._timeout(frame, seq)
        except wire.WireError as exc:
            return self._die(frame, Reason.TRACKER_BAD_REPLY, f"bad reply to frame {seq}: {exc}")
        except (OSError, EOFError) as exc:
            return self._die(frame, Reason.TRACKER_CRASHED, self._exit_text(exc))
        rtt = time.perf_counter() - t0
        self._timeouts = 0
        self.round_trips_s.append(rtt)
        self.mode = head.mode_now
        lat = rtt if self.latency == "measured" else self.fixed_latency_s
        return wire.decode_output(head, arrays, frame, lat)

    def _fill(self, n: int, deadline: float) -> None:
        """Receive until ``n`` bytes are buffered (a partial record stays for the next call)."""
        while len(self._rx) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            self._sock.settimeout(left)
            chunk = self._sock.recv(max(4096, n - len(self._rx)))
            if not chunk:
                raise EOFError("the tracker closed the connection")
            self._rx += chunk

    def _fail(self, frame: StarFrame, reason: Reason) -> TrackerOutput:
        return TrackerOutput(frame.t, self.mode, reason, latency_s=self.fixed_latency_s)

    def _timeout(self, frame: StarFrame, seq: int) -> TrackerOutput:
        self._timeouts += 1
        if self._timeouts >= self.max_timeouts:
            return self._die(
                frame,
                Reason.TRACKER_TIMEOUT,
                f"no reply within {self.timeout_s:g} s to {self._timeouts} frames in a row "
                f"(last: frame {seq}); taken as hung and stopped",
            )
        if self._timeouts == 1:
            self.problems.append(
                f"t = {frame.t:.3f} s: no reply to frame {seq} within {self.timeout_s:g} s"
            )
        return self._fail(frame, Reason.TRACKER_TIMEOUT)

    def _die(self, frame: StarFrame, reason: Reason, text: str) -> TrackerOutput:
        self.problems.append(f"t = {frame.t:.3f} s: {text}")
        self._dead = reason
        self._kill()
        return self._fail(frame, reason)

    def _exit_text(self, exc: BaseException) -> str:
        try:
            code = self.proc.wait(timeout=1.0)
            return f"the tracker exited with status {code}"
        except subprocess.TimeoutExpired:
            return f"the connection failed ({exc})"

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
                self._sock.settimeout(1.0)
                self._sock.sendall(wire.encode_end())
                self.proc.wait(timeout=2.0)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self._kill()

    def __del__(self):  # a run that failed before close()
        try:
            self._kill()
        except Exception:
            pass
