"""The wire protocol between the simulator and a star tracker running as its own program.

A byte protocol of fixed little-endian records, so that a tracker in any language reads it with
its standard library (``examples/c-tracker/centroid_tracker.c`` does it in 200 lines of C). No
serialization library: a frame is a fixed header and a pixel array, and a general format
(MessagePack, protobuf) would add a dependency on both sides to carry a C struct.

Transport: a local stream socket. The simulator listens, starts the tracker's command with the
address in its environment and waits for it to connect: ``CITLALLI_TRACKER_ADDR=unix:PATH``, a
Unix-domain socket (the default where there are any), or
``CITLALLI_TRACKER_ADDR=tcp:127.0.0.1:PORT``. Then, for each frame, it sends a ``FRAME`` record
and reads one ``OUTPUT`` record with the same ``seq`` back; at the end it sends ``END`` and the
tracker exits. A reply with an older ``seq`` (one that came after its timeout) is read and
dropped.

FRAME (simulator -> tracker), :data:`FRAME_HEADER_SIZE` bytes, then the pixels::

    offset  type        field
    0       char[4]     magic "CTLF"
    4       uint16      version (1)
    6       uint16      kind: 1 FRAME, 2 END (an END carries no pixels)
    8       uint32      seq (0, 1, 2, ...)
    12      uint32      width (px)
    16      uint32      height (px)
    20      uint32      flags: 1 gyro rate, 2 prior attitude, 4 Sun, 8 Moon, 16 position,
                        32 pixels in the shared frame file
    24      float64[42] t (s, mid-exposure), exposure_s, gain_e_per_dn, saturation_dn,
                        fx, fy, cx, cy (px), k1, k2, p1, p2, k3 (OpenCV Brown-Conrady),
                        q_bc[4] (mount), w_b[3] (rad/s), prior_q_ib[4], prior_P_b[9] (rad^2,
                        row-major), sun_i[3], moon_i[3], r_i[3] (m); fields whose flag is
                        clear are zero
    360     uint64      with flag 32: the pixels' byte offset in the shared frame file; else 0
    368     uint16[h*w] pixels (DN), row-major; absent with flag 32

Shared frames (``pixels = "shared-memory"``): the pixels do not cross the socket. The simulator
writes each frame into a file it names in ``CITLALLI_TRACKER_FRAMES`` (two slots, frames
alternating between them; the tracker maps the file read-only once) and sends only the header,
whose offset says where this frame's pixels are; they stay valid until the tracker has answered
that frame and the next one after it. A 2 MiB frame then costs the simulator one memory copy
instead of two kernel copies.

OUTPUT (tracker -> simulator), :data:`OUTPUT_HEADER_SIZE` bytes, then the arrays::

    0       char[4]     magic "CTLR"
    4       uint16      version (1)
    6       uint16      kind: 1 OUTPUT
    8       uint32      seq of the frame answered
    12      uint8       mode that processed the frame: 0 LIS, 1 TRACKING
    13      uint8       mode now (after the frame)
    14      uint16      reserved (0)
    16      char[24]    reason, ASCII, NUL-padded: a citlalli.startracker.reasons.Reason value
    40      float64[4]  q_ic (zero unless the reason is OK)
    72      float64[9]  P_c (rad^2, camera axes, row-major)
    144     float64     compute time (ms), as the tracker measured it
    152     float64     rms residual (arcsec), NaN if none
    160     uint32      n_centroids (<= 65536)
    164     uint32      n_matched (<= n_centroids)
    168     float64[2n_centroids] centroids (u, v) px; int64[n_matched] catalogue ids;
                        float64[2n_matched] matched centroids (u, v) px

Quaternions are Hamilton, scalar first; frames as in ``docs/conventions.md``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from citlalli.startracker.camera import CameraGeometry, CameraMount
from citlalli.startracker.messages import StarFrame, TrackerOutput
from citlalli.startracker.modes import MODES, Mode
from citlalli.startracker.reasons import Reason

VERSION = 1
KIND_FRAME, KIND_END, KIND_OUTPUT = 1, 2, 1
F_GYRO, F_PRIOR, F_SUN, F_MOON, F_POSITION, F_SHARED = 1, 2, 4, 8, 16, 32
FRAME_MAGIC, OUTPUT_MAGIC = b"CTLF", b"CTLR"
_FRAME = struct.Struct("<4sHHIIII42dQ")
_OUTPUT = struct.Struct("<4sHHIBBH24s4d9dddII")
FRAME_HEADER_SIZE = _FRAME.size  # 368
OUTPUT_HEADER_SIZE = _OUTPUT.size  # 168
MAX_CENTROIDS = 65536
MAX_PIXELS = 1 << 28
ADDR_ENV = "CITLALLI_TRACKER_ADDR"
FRAMES_ENV = "CITLALLI_TRACKER_FRAMES"
#: Where the pixels go: after the header, or in the shared frame file.
PIXELS = ("socket", "shared-memory")
#: The transports, by the prefix of the address.
TRANSPORTS = ("unix", "tcp")


def listen(transport: str, folder: str):
    """A listening socket of ``transport`` (a Unix socket in ``folder``) and its address."""
    import os
    import socket

    if transport == "unix":
        path = os.path.join(folder, "tracker.sock")
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.bind(path)
        addr = f"unix:{path}"
    else:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.bind(("127.0.0.1", 0))
        host, port = sock.getsockname()
        addr = f"tcp:{host}:{port}"
    sock.listen(1)
    return sock, addr


def connect(addr: str):
    """The tracker's side: a socket connected to ``addr`` (``unix:PATH`` or ``tcp:HOST:PORT``)."""
    import socket

    kind, _, rest = addr.partition(":")
    if kind == "unix":
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.connect(rest)
    elif kind == "tcp" and ":" in rest:
        host, port = rest.rsplit(":", 1)
        sock = socket.create_connection((host, int(port)))
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    else:
        raise ValueError(f"{ADDR_ENV} = {addr!r}: expected unix:PATH or tcp:HOST:PORT")
    return sock


class WireError(Exception):
    """A record that does not follow the protocol (the stream cannot be trusted after it)."""


def _vec(x, n: int) -> list[float]:
    return [0.0] * n if x is None else [float(v) for v in np.asarray(x, float).ravel()[:n]]


def encode_frame(seq: int, frame: StarFrame) -> bytes:
    """A FRAME record for ``frame``, as one bytes object (:func:`frame_parts` avoids the
    copy)."""
    head, pixels = frame_parts(seq, frame)
    return head + pixels.tobytes()


def frame_parts(seq: int, frame: StarFrame, shared=None) -> tuple[bytes, memoryview]:
    """A FRAME record as its header and a view of the pixels (no copy of the image when it is
    already little-endian uint16 and contiguous), for :func:`send_parts`; with ``shared`` (a
    :class:`SharedFrames`) the pixels are written there and the view is empty."""
    img = np.ascontiguousarray(frame.image, dtype="<u2")
    h, w = img.shape
    g = frame.camera
    offset = 0
    if shared is not None:
        offset = shared.write(seq, img)
    flags = (
        (F_SHARED if shared is not None else 0)
        | (F_GYRO if frame.w_b is not None else 0)
        | (F_PRIOR if frame.prior_q_ib is not None else 0)
        | (F_SUN if frame.sun_i is not None else 0)
        | (F_MOON if frame.moon_i is not None else 0)
        | (F_POSITION if frame.r_i is not None else 0)
    )
    prior_P = frame.prior_P_b if frame.prior_q_ib is not None else None
    values = (
        [frame.t, frame.exposure_s, frame.gain_e_per_dn, frame.saturation_dn]
        + [g.fx, g.fy, g.cx, g.cy, *map(float, g.distortion)]
        + _vec(frame.mount.q_bc, 4)
        + _vec(frame.w_b, 3)
        + _vec(frame.prior_q_ib, 4)
        + _vec(prior_P, 9)
        + _vec(frame.sun_i, 3)
        + _vec(frame.moon_i, 3)
        + _vec(frame.r_i, 3)
    )
    head = _FRAME.pack(FRAME_MAGIC, VERSION, KIND_FRAME, seq, w, h, flags, *values, offset)
    return head, memoryview(b"" if shared is not None else img).cast("B")


class SharedFrames:
    """The shared frame file (module docstring): two slots of ``slot_bytes``, mapped."""

    def __init__(self, path: str, slot_bytes: int):
        import mmap

        self.path, self.slot_bytes = path, int(slot_bytes)
        with open(path, "w+b") as f:
            f.truncate(2 * self.slot_bytes)
            self._map = mmap.mmap(f.fileno(), 2 * self.slot_bytes)

    def write(self, seq: int, img: np.ndarray) -> int:
        """Copy ``img`` into the slot of frame ``seq``; returns its byte offset."""
        if img.nbytes > self.slot_bytes:
            raise ValueError(f"a {img.nbytes}-byte frame in {self.slot_bytes}-byte slots")
        offset = (seq % 2) * self.slot_bytes
        dst = np.frombuffer(self._map, np.uint16, img.size, offset).reshape(img.shape)
        dst[...] = img
        return offset

    def close(self) -> None:
        self._map.close()


class SharedFramesReader:
    """The tracker's side of the shared frame file (``CITLALLI_TRACKER_FRAMES``)."""

    def __init__(self, path: str):
        import mmap

        with open(path, "rb") as f:
            self._map = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)

    def pixels(self, head: FrameHeader) -> memoryview:
        n = 2 * head.width * head.height
        if head.shm_offset + n > len(self._map):
            raise WireError(f"pixels at {head.shm_offset} + {n} beyond the shared frame file")
        return memoryview(self._map)[head.shm_offset : head.shm_offset + n]


def send_parts(sock, parts) -> None:
    """Send byte buffers in order with scatter-gather I/O (``sendmsg``, one system call for a
    header and a 2 MiB image where it can), whatever part of them each call takes."""
    views = [memoryview(p).cast("B") for p in parts]
    if not hasattr(sock, "sendmsg"):  # Windows
        for v in views:
            sock.sendall(v)
        return
    while views:
        n = sock.sendmsg(views)
        while views and n >= len(views[0]):
            n -= len(views[0])
            views.pop(0)
        if views and n:
            views[0] = views[0][n:]


def recv_exactly(sock, n: int, into: bytearray | None = None) -> memoryview:
    """Receive exactly ``n`` bytes (into ``into`` if given, grown as needed); EOFError if the
    peer closes first."""
    buf = into if into is not None else bytearray(n)
    if len(buf) < n:
        buf.extend(bytes(n - len(buf)))
    view = memoryview(buf)[:n]
    got = 0
    while got < n:
        k = sock.recv_into(view[got:], n - got)
        if k == 0:
            raise EOFError("the connection closed")
        got += k
    return view


def encode_end() -> bytes:
    """The END record."""
    return _FRAME.pack(FRAME_MAGIC, VERSION, KIND_END, 0, 0, 0, 0, *([0.0] * 42), 0)


@dataclass(frozen=True)
class FrameHeader:
    kind: int
    seq: int
    width: int
    height: int
    flags: int
    values: tuple
    shm_offset: int = 0

    @property
    def shared(self) -> bool:
        return bool(self.flags & F_SHARED)

    @property
    def n_pixel_bytes(self) -> int:
        """The pixel bytes that follow the header on the socket."""
        return 2 * self.width * self.height if self.kind == KIND_FRAME and not self.shared else 0


def decode_frame_header(buf: bytes) -> FrameHeader:
    """The fixed part of a FRAME or END record."""
    magic, version, kind, seq, w, h, flags, *values, offset = _FRAME.unpack(buf)
    if magic != FRAME_MAGIC or version != VERSION or kind not in (KIND_FRAME, KIND_END):
        raise WireError(f"not a version-{VERSION} frame record (magic {magic!r}, kind {kind})")
    if kind == KIND_FRAME and not (0 < w * h <= MAX_PIXELS):
        raise WireError(f"frame size {w} x {h} px out of range")
    return FrameHeader(kind, seq, w, h, flags, tuple(values), offset)


def decode_frame(head: FrameHeader, pixels) -> StarFrame:
    """The :class:`StarFrame` of a FRAME record (``pixels``: its bytes, from the socket or
    :meth:`SharedFramesReader.pixels`; the image is a view of them, read-only when they are)."""
    v = np.asarray(head.values)
    img = np.frombuffer(pixels, dtype="<u2").reshape(head.height, head.width)
    if img.dtype != np.uint16:  # a big-endian host
        img = img.astype(np.uint16)
    geometry = CameraGeometry(head.width, head.height, *v[4:8], distortion=tuple(v[8:13]))
    f = head.flags
    q_bc = v[13:17]
    from citlalli.rotations import quat_to_matrix

    return StarFrame(
        t=float(v[0]),
        exposure_s=float(v[1]),
        image=img,
        gain_e_per_dn=float(v[2]),
        saturation_dn=float(v[3]),
        camera=geometry,
        mount=CameraMount(quat_to_matrix(q_bc)),
        w_b=v[17:20].copy() if f & F_GYRO else None,
        prior_q_ib=v[20:24].copy() if f & F_PRIOR else None,
        prior_P_b=v[24:33].reshape(3, 3).copy() if f & F_PRIOR else None,
        sun_i=v[33:36].copy() if f & F_SUN else None,
        moon_i=v[36:39].copy() if f & F_MOON else None,
        r_i=v[39:42].copy() if f & F_POSITION else None,
    )


def encode_output(seq: int, out: TrackerOutput, mode_now: Mode) -> bytes:
    """An OUTPUT record for ``out``."""
    cents = np.ascontiguousarray(out.centroids_uv, dtype="<f8").reshape(-1, 2)[:MAX_CENTROIDS]
    ids = np.ascontiguousarray(out.matched_hip, dtype="<i8").ravel()[: len(cents)]
    muv = np.ascontiguousarray(out.matched_uv, dtype="<f8").reshape(-1, 2)[: len(ids)]
    if len(muv) != len(ids):  # ids without their centroids: send the ids' count of zeros
        muv = np.zeros((len(ids), 2))
    q = _vec(out.q_ic, 4) if out.valid else [0.0] * 4
    P = _vec(out.P_c, 9) if out.valid else [0.0] * 9
    rms = math.nan if out.rms_arcsec is None else float(out.rms_arcsec)
    head = _OUTPUT.pack(
        OUTPUT_MAGIC, VERSION, KIND_OUTPUT, seq, MODES.index(out.mode), MODES.index(mode_now), 0,
        out.reason.value.encode("ascii"), *q, *P, float(out.process_ms), rms, len(cents),
        len(ids),
    )  # fmt: skip
    return head + cents.tobytes() + ids.tobytes() + muv.tobytes()


@dataclass(frozen=True)
class OutputHeader:
    seq: int
    mode: Mode
    mode_now: Mode
    reason: Reason
    q_ic: np.ndarray
    P_c: np.ndarray
    process_ms: float
    rms_arcsec: float | None
    n_centroids: int
    n_matched: int

    @property
    def n_array_bytes(self) -> int:
        return 16 * self.n_centroids + 24 * self.n_matched


_REASONS = {r.value: r for r in Reason}


def decode_output_header(buf: bytes) -> OutputHeader:
    """The fixed part of an OUTPUT record; :class:`WireError` if it breaks the protocol."""
    magic, version, kind, seq, m0, m1, _, reason, *rest = _OUTPUT.unpack(buf)
    if magic != OUTPUT_MAGIC or version != VERSION or kind != KIND_OUTPUT:
        raise WireError(f"not a version-{VERSION} output record (magic {magic!r}, kind {kind})")
    if m0 > 1 or m1 > 1:
        raise WireError(f"mode codes {m0}, {m1} (allowed: 0 LIS, 1 TRACKING)")
    name = reason.rstrip(b"\0").decode("ascii", "replace")
    if name not in _REASONS:
        raise WireError(f"reason {name!r} (allowed: {', '.join(_REASONS)})")
    q, P = np.array(rest[0:4]), np.array(rest[4:13]).reshape(3, 3)
    ms, rms, nc, nm = rest[13], rest[14], int(rest[15]), int(rest[16])
    if nc > MAX_CENTROIDS or nm > nc:
        raise WireError(f"{nc} centroids, {nm} matched (allowed: <= {MAX_CENTROIDS}, nm <= nc)")
    r = _REASONS[name]
    if r is Reason.OK:
        if not (np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-6):
            raise WireError(f"q_ic {q.tolist()} is not a unit quaternion")
        if not (np.all(np.isfinite(P)) and np.allclose(P, P.T) and np.all(np.diag(P) > 0)):
            raise WireError("P_c is not a symmetric matrix with a positive diagonal")
    return OutputHeader(
        seq, MODES[m0], MODES[m1], r, q, P, float(ms), None if math.isnan(rms) else rms, nc, nm
    )


def decode_output(head: OutputHeader, arrays: bytes, frame: StarFrame, latency_s: float):
    """The :class:`TrackerOutput` of an OUTPUT record answering ``frame``."""
    nc, nm = head.n_centroids, head.n_matched
    cents = np.frombuffer(arrays, "<f8", 2 * nc).reshape(nc, 2).copy()
    ids = np.frombuffer(arrays, "<i8", nm, 16 * nc).copy()
    muv = np.frombuffer(arrays, "<f8", 2 * nm, 16 * nc + 8 * nm).reshape(nm, 2).copy()
    common = dict(
        matched=nm,
        matched_hip=ids,
        centroids_uv=cents,
        matched_uv=muv,
        rms_arcsec=head.rms_arcsec,
    )
    if head.reason is Reason.OK:
        return TrackerOutput.solution(
            frame, head.mode, head.q_ic, head.P_c, latency_s, head.process_ms, **common
        )
    return TrackerOutput(
        frame.t, head.mode, head.reason, process_ms=head.process_ms, latency_s=latency_s, **common
    )
