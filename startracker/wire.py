"""The wire protocol between the simulator and a star tracker running as its own program.

A byte protocol of fixed little-endian records, so that a tracker in any language reads it with
its standard library (``examples/c-tracker/centroid_tracker.c`` does it in C). No serialization
library: a frame is a fixed header and a pixel array, and a general format (MessagePack,
protobuf) would add a dependency on both sides to carry a C struct.

Transport: a stream socket. The simulator listens, starts the tracker's command with the
address in its environment and waits for it to connect: ``CITLALLI_TRACKER_ADDR=unix:PATH``, a
Unix-domain socket (the default where there are any), or ``CITLALLI_TRACKER_ADDR=tcp:HOST:PORT``
(loopback unless the scenario binds another address). ``CITLALLI_TRACKER_PROTOCOL`` says the
protocol version the simulator speaks to it (1, 2 or 3; 2 and 3 send a :data:`KIND_HELLO` record
first, with the epoch, the camera, the mount, the rate, the tracker settings and the catalogue).
Then, for each frame, it sends a ``FRAME`` record and reads one ``OUTPUT`` record with the same
``seq`` back; at the end it sends ``END`` (a FRAME header of kind 2, no pixels) and the tracker
exits. A reply with an older ``seq`` (one that came after its timeout) is read and dropped.

Version 3 adds the observer's barycentric velocity ``v_obs_i_m_s`` (m/s, ``i`` axes: the
Earth's plus the spacecraft's), which a tracker needs to correct the ~20" of aberration in the
star places it sees (:mod:`.aberration`): a version-3 FRAME header is followed by the
:data:`FRAME_EXTENSION_LAYOUT` (24 bytes, then the pixels), flag :data:`F_VELOCITY` saying
whether the velocity is given; a version-3 HELLO says whether the scenario's tracker corrects
aberration (:data:`T_ABERRATION` in ``tracker_flags``, a field that is zero in version 2).
Version 1 and 2 records are byte for byte what they were: neither carries the velocity, and a
decoded version 1 or 2 frame has ``v_obs_i_m_s = None``.

The records' layouts are :data:`FRAME_LAYOUT`, :data:`FRAME_EXTENSION_LAYOUT`,
:data:`OUTPUT_LAYOUT` and :data:`HELLO_LAYOUT`: (offset, type, fields) rows, from which the
:mod:`struct` formats are built, and which
``docs/plugins.md`` tabulates byte for byte (``tests/test_wire_docs.py`` reads those tables and
checks them against these rows and the structs, so the two cannot drift).

Shared frames (``pixels = "shared-memory"``): the pixels do not cross the socket. The simulator
writes each frame into a file it names in ``CITLALLI_TRACKER_FRAMES`` (two slots, frames
alternating between them; the tracker maps the file read-only once) and sends only the header,
whose offset says where this frame's pixels are; they stay valid until the tracker has answered
that frame and the next one after it. A 2 MiB frame then costs the simulator one memory copy
instead of two kernel copies.

A reply whose reason is :data:`CENTROIDS` carries centroids alone (``n_matched`` 0): the
simulator identifies and solves them with its own tracker, so that a front end (spot finding
and centroiding) flies by itself.

Quaternions are Hamilton, scalar first; frames as in ``docs/conventions.md``.
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass, replace

import numpy as np

from citlalli.startracker.apparent import C_M_S
from citlalli.startracker.camera import CameraGeometry, CameraMount
from citlalli.startracker.messages import StarFrame, TrackerOutput
from citlalli.startracker.modes import MODES, Mode
from citlalli.startracker.reasons import Reason

#: The newest protocol version, and every version the simulator speaks (chosen per scenario).
VERSION = 3
VERSIONS = (1, 2, 3)
#: The first version whose FRAME records carry the observer's velocity (the extension).
VELOCITY_VERSION = 3
KIND_FRAME, KIND_END, KIND_HELLO, KIND_OUTPUT = 1, 2, 3, 1
F_GYRO, F_PRIOR, F_SUN, F_MOON, F_POSITION, F_SHARED = 1, 2, 4, 8, 16, 32
#: FRAME flag (version 3 only): ``v_obs_i_m_s`` in the extension is given.
F_VELOCITY = 64
#: HELLO ``tracker_flags`` bit (version 3 only): the scenario's tracker corrects aberration.
T_ABERRATION = 1
FRAME_MAGIC, OUTPUT_MAGIC = b"CTLF", b"CTLR"
#: The reply reason of a tracker that sends centroids alone (not a :class:`Reason`: the
#: simulator's own tracker gives the frame's reason).
CENTROIDS = "CENTROIDS"

#: The FRAME record's fixed part (also END's, whose values are zero): (offset, type, fields).
FRAME_LAYOUT = (
    (0, "char[4]", "magic"),
    (4, "uint16", "version"),
    (6, "uint16", "kind"),
    (8, "uint32", "seq"),
    (12, "uint32", "width"),
    (16, "uint32", "height"),
    (20, "uint32", "flags"),
    (24, "float64[42]", "t, exposure_s, gain_e_per_dn, saturation_dn, fx, fy, cx, cy, k1, k2, "
     "p1, p2, k3, q_bc[4], w_b[3], prior_q_ib[4], prior_P_b[9], sun_i[3], moon_i[3], r_i[3]"),
    (360, "uint64", "shm_offset"),
)  # fmt: skip
#: What follows a version-3 FRAME header (kind 1 only; not END or HELLO), before the pixels:
#: offsets from the record's start.
FRAME_EXTENSION_LAYOUT = ((368, "float64[3]", "v_obs_i_m_s[3]"),)
#: The OUTPUT record's fixed part.
OUTPUT_LAYOUT = (
    (0, "char[4]", "magic"),
    (4, "uint16", "version"),
    (6, "uint16", "kind"),
    (8, "uint32", "seq"),
    (12, "uint8", "mode"),
    (13, "uint8", "mode_now"),
    (14, "uint16", "reserved"),
    (16, "char[24]", "reason"),
    (40, "float64[4]", "q_ic[4]"),
    (72, "float64[9]", "P_c[9]"),
    (144, "float64", "process_ms"),
    (152, "float64", "rms_arcsec"),
    (160, "uint32", "n_centroids"),
    (164, "uint32", "n_matched"),
)
#: The HELLO record's fixed part (protocols 2 and 3; then ``path_bytes`` of the catalogue's path,
#: UTF-8).
#: As long as a FRAME header, so that a tracker reads 368 bytes and tells them by ``kind``.
HELLO_LAYOUT = (
    (0, "char[4]", "magic"),
    (4, "uint16", "version"),
    (6, "uint16", "kind"),
    (8, "uint32", "size"),
    (12, "uint32", "width"),
    (16, "uint32", "height"),
    (20, "uint32", "lost_after"),
    (24, "float64[24]", "rate_hz, latency_s, fx, fy, cx, cy, k1, k2, p1, p2, k3, q_bc[4], "
     "sun_exclusion_deg, earth_limb_exclusion_deg, moon_exclusion_deg, max_smear_px, "
     "psf_sigma_px, gain_e_per_dn, saturation_dn, catalog_epoch_jyear, catalog_mag_limit"),
    (216, "char[32]", "epoch_utc"),
    (248, "char[16]", "catalog"),
    (264, "char[32]", "catalog_positions_utc"),
    (296, "uint32", "path_bytes"),
    (300, "uint32", "tracker_flags"),
    (304, "char[64]", "reserved"),
)  # fmt: skip

_CODES = {"char": "s", "uint8": "B", "uint16": "H", "uint32": "I", "uint64": "Q", "int64": "q",
          "float64": "d"}  # fmt: skip
_TYPE = re.compile(r"^(\w+?)(?:\[(\d+)\])?$")


def layout_format(layout) -> str:
    """The :mod:`struct` format of a layout's rows (little-endian, no padding)."""
    fmt = "<"
    for _, typ, _ in layout:
        base, n = _TYPE.match(typ).groups()
        fmt += f"{n or ''}{_CODES[base]}" if base == "char" or n else _CODES[base]
    return fmt


_FRAME = struct.Struct(layout_format(FRAME_LAYOUT))
_OUTPUT = struct.Struct(layout_format(OUTPUT_LAYOUT))
_HELLO = struct.Struct(layout_format(HELLO_LAYOUT))
_EXTENSION = struct.Struct(layout_format(FRAME_EXTENSION_LAYOUT))
FRAME_HEADER_SIZE = _FRAME.size  # 368
FRAME_EXTENSION_SIZE = _EXTENSION.size  # 24, after a version-3 FRAME header
OUTPUT_HEADER_SIZE = _OUTPUT.size  # 168
HELLO_HEADER_SIZE = _HELLO.size  # 368: a FRAME header's size, read the same way
MAX_CENTROIDS = 65536
MAX_PIXELS = 1 << 28
MAX_PATH_BYTES = 4096
ADDR_ENV = "CITLALLI_TRACKER_ADDR"
FRAMES_ENV = "CITLALLI_TRACKER_FRAMES"
PROTOCOL_ENV = "CITLALLI_TRACKER_PROTOCOL"
#: Where the pixels go: after the header, or in the shared frame file.
PIXELS = ("socket", "shared-memory")
#: The transports, by the prefix of the address.
TRANSPORTS = ("unix", "tcp")


def listen(transport: str, folder: str, bind: str = "127.0.0.1", port: int = 0):
    """A listening socket of ``transport`` (a Unix socket in ``folder``; TCP on ``bind``:``port``,
    loopback and a free port by default) and the address a tracker connects to."""
    import os
    import socket

    if transport == "unix":
        path = os.path.join(folder, "tracker.sock")
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.bind(path)
        addr = f"unix:{path}"
    else:
        family = socket.AF_INET6 if ":" in bind else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((bind, port))
        host, port = sock.getsockname()[:2]
        if host in ("0.0.0.0", "::"):  # every interface: a child reaches it on loopback
            host = "127.0.0.1" if family == socket.AF_INET else "::1"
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


def encode_frame(seq: int, frame: StarFrame, version: int = 1) -> bytes:
    """A FRAME record for ``frame``, as one bytes object (:func:`frame_parts` avoids the
    copy)."""
    head, pixels = frame_parts(seq, frame, version=version)
    return head + pixels.tobytes()


def frame_parts(
    seq: int, frame: StarFrame, shared=None, version: int = 1
) -> tuple[bytes, memoryview]:
    """A FRAME record as its header and a view of the pixels (no copy of the image when it is
    already little-endian uint16 and contiguous), for :func:`send_parts`; with ``shared`` (a
    :class:`SharedFrames`) the pixels are written there and the view is empty.

    For ``version`` >= 3 the header is followed by the extension (:data:`FRAME_EXTENSION_LAYOUT`,
    in the returned header bytes) with ``frame.v_obs_i_m_s`` and flag :data:`F_VELOCITY`; older
    versions never carry the velocity."""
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
    v_obs = None
    if version >= VELOCITY_VERSION and frame.v_obs_i_m_s is not None:
        v_obs = checked_velocity(frame.v_obs_i_m_s, ValueError, "StarFrame.v_obs_i_m_s")
        flags |= F_VELOCITY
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
    head = _FRAME.pack(FRAME_MAGIC, version, KIND_FRAME, seq, w, h, flags, *values, offset)
    if version >= VELOCITY_VERSION:
        head += _EXTENSION.pack(*_vec(v_obs, 3))
    return head, memoryview(b"" if shared is not None else img).cast("B")


def checked_velocity(v, error=ValueError, what: str = "v_obs_i_m_s") -> np.ndarray:
    """``v`` as a finite 3-vector of speed below light's (m/s), or ``error`` naming ``what``."""
    a = np.asarray(v, dtype=float).ravel()
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise error(f"{what} = {a.tolist()}: expected 3 finite values (m/s)")
    if np.linalg.norm(a) >= C_M_S:
        raise error(f"{what} = {a.tolist()}: a speed of {np.linalg.norm(a):.6g} m/s "
                    f"(allowed: below c = {C_M_S:.0f} m/s)")  # fmt: skip
    return a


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


def encode_end(version: int = 1) -> bytes:
    """The END record: a FRAME header of kind 2 whose other fields are zero (368 bytes)."""
    return _FRAME.pack(FRAME_MAGIC, version, KIND_END, 0, 0, 0, 0, *([0.0] * 42), 0)


@dataclass(frozen=True)
class Hello:
    """What the HELLO record (protocols 2 and 3) tells the tracker, once, before the first
    frame."""

    version: int
    epoch_utc: str
    camera: CameraGeometry
    q_bc: np.ndarray
    rate_hz: float
    lost_after: int
    latency_s: float
    sun_exclusion_deg: float
    earth_limb_exclusion_deg: float
    moon_exclusion_deg: float
    max_smear_px: float
    psf_sigma_px: float
    gain_e_per_dn: float
    saturation_dn: float
    #: The catalogue the simulator identifies with: its name (``hipparcos``: Hipparcos 2, ids
    #: HIP numbers), its reference epoch (Julian year), the magnitude limit of the pattern
    #: database, the UTC epoch its positions are propagated to, and the installed file.
    catalog: str
    catalog_epoch_jyear: float
    catalog_mag_limit: float
    catalog_positions_utc: str
    catalog_path: str
    #: Whether the scenario's tracker refers its attitude to the catalogue frame given the
    #: frames' velocity (``[star_tracker] aberration_correction``); None in a version-2 HELLO
    #: (not told; a version-2 frame carries no velocity anyway).
    aberration_correction: bool | None = None


def _text(s: str, n: int, what: str) -> bytes:
    b = s.encode("utf-8")
    if len(b) >= n:
        raise ValueError(f"{what} {s!r} longer than {n - 1} bytes")
    return b


def encode_hello(h: Hello) -> bytes:
    """The HELLO record of ``h``."""
    g = h.camera
    path = h.catalog_path.encode("utf-8")[:MAX_PATH_BYTES]
    values = [h.rate_hz, h.latency_s, g.fx, g.fy, g.cx, g.cy, *map(float, g.distortion),
              *_vec(h.q_bc, 4), h.sun_exclusion_deg, h.earth_limb_exclusion_deg,
              h.moon_exclusion_deg, h.max_smear_px, h.psf_sigma_px, h.gain_e_per_dn,
              h.saturation_dn, h.catalog_epoch_jyear, h.catalog_mag_limit]  # fmt: skip
    values = [math.nan if v is None else float(v) for v in values]  # NaN: not known
    tracker_flags = T_ABERRATION if h.version >= VELOCITY_VERSION and h.aberration_correction else 0
    head = _HELLO.pack(
        FRAME_MAGIC, h.version, KIND_HELLO, HELLO_HEADER_SIZE + len(path), g.width, g.height,
        h.lost_after, *values, _text(h.epoch_utc, 32, "epoch_utc"),
        _text(h.catalog, 16, "catalog"), _text(h.catalog_positions_utc, 32, "catalog epoch"),
        len(path), tracker_flags, b"",
    )  # fmt: skip
    return head + path


def decode_hello(buf: bytes) -> Hello:
    """A HELLO record (its fixed part and the path after it)."""
    if len(buf) < HELLO_HEADER_SIZE:
        raise WireError(f"a HELLO record of {len(buf)} bytes (at least {HELLO_HEADER_SIZE})")
    magic, version, kind, size, w, h, lost_after, *rest = _HELLO.unpack(buf[:HELLO_HEADER_SIZE])
    v, (epoch, cat, cat_utc, n_path, tracker_flags, _) = rest[:24], rest[24:]
    if magic != FRAME_MAGIC or kind != KIND_HELLO or version not in VERSIONS[1:]:
        raise WireError(f"not a HELLO record (magic {magic!r}, version {version}, kind {kind})")
    if size != HELLO_HEADER_SIZE + n_path or len(buf) < size:
        raise WireError(f"HELLO size {size} with a {n_path}-byte path in {len(buf)} bytes")

    def text(b: bytes) -> str:
        return b.rstrip(b"\0").decode("utf-8", "replace")

    return Hello(
        version, text(epoch), CameraGeometry(w, h, *v[2:6], distortion=tuple(v[6:11])),
        np.array(v[11:15]), v[0], lost_after, v[1], *v[15:22], text(cat), v[22], v[23],
        text(cat_utc), bytes(buf[HELLO_HEADER_SIZE:size]).decode("utf-8", "replace"),
        bool(tracker_flags & T_ABERRATION) if version >= VELOCITY_VERSION else None,
    )  # fmt: skip


@dataclass(frozen=True)
class FrameHeader:
    kind: int
    seq: int
    width: int
    height: int
    flags: int
    values: tuple
    shm_offset: int = 0
    version: int = 1
    #: The extension's values (version 3: ``v_obs_i_m_s``), once :func:`decode_frame_extension`
    #: has read them; empty before, and for older versions.
    extension: tuple = ()

    @property
    def extension_bytes(self) -> int:
        """The extension's bytes that follow this header before the pixels (version >= 3
        FRAME records: :data:`FRAME_EXTENSION_SIZE`; else 0)."""
        v3 = self.kind == KIND_FRAME and self.version >= VELOCITY_VERSION
        return FRAME_EXTENSION_SIZE if v3 else 0

    @property
    def shared(self) -> bool:
        return bool(self.flags & F_SHARED)

    @property
    def hello_rest_bytes(self) -> int:
        """For a HELLO: the bytes that follow its first :data:`FRAME_HEADER_SIZE` bytes."""
        return max(self.seq - FRAME_HEADER_SIZE, 0) if self.kind == KIND_HELLO else 0

    @property
    def n_pixel_bytes(self) -> int:
        """The pixel bytes that follow the header on the socket."""
        return 2 * self.width * self.height if self.kind == KIND_FRAME and not self.shared else 0


def _versions_text() -> str:
    return ", ".join(map(str, VERSIONS[:-1])) + f" or {VERSIONS[-1]}"


def decode_frame_header(buf: bytes) -> FrameHeader:
    """The fixed part of a FRAME or END record (a HELLO's first 368 bytes: kind 3, and
    ``seq`` is then the HELLO's size in bytes)."""
    magic, version, kind, seq, w, h, flags, *values, offset = _FRAME.unpack(buf)
    if magic != FRAME_MAGIC or version not in VERSIONS or kind not in (1, 2, 3):
        raise WireError(
            f"not a frame record of version {_versions_text()} "
            f"(magic {magic!r}, version {version}, kind {kind})"
        )
    if kind == KIND_HELLO:
        return FrameHeader(kind, seq, 0, 0, 0, (), 0, version)
    if kind == KIND_FRAME and not (0 < w * h <= MAX_PIXELS):
        raise WireError(f"frame size {w} x {h} px out of range")
    return FrameHeader(kind, seq, w, h, flags, tuple(values), offset, version)


def decode_frame_extension(head: FrameHeader, buf: bytes) -> FrameHeader:
    """``head`` with its extension (the :attr:`FrameHeader.extension_bytes` after it) read from
    ``buf``; :class:`WireError` for a velocity, flagged as given, that is not finite or not
    below the speed of light."""
    if len(buf) != head.extension_bytes:
        raise WireError(f"a {len(buf)}-byte frame extension (expected {head.extension_bytes})")
    if not head.extension_bytes:
        return head
    values = _EXTENSION.unpack(buf)
    if head.flags & F_VELOCITY:
        checked_velocity(values[0:3], WireError, f"frame {head.seq}: v_obs_i_m_s")
    return replace(head, extension=values)


def decode_frame(head: FrameHeader, pixels) -> StarFrame:
    """The :class:`StarFrame` of a FRAME record (``pixels``: its bytes, from the socket or
    :meth:`SharedFramesReader.pixels`; the image is a view of them, read-only when they are).
    ``v_obs_i_m_s`` is the extension's velocity for a version-3 record with :data:`F_VELOCITY`
    (``head`` from :func:`decode_frame_extension`), None otherwise (versions 1 and 2)."""
    v = np.asarray(head.values)
    img = np.frombuffer(pixels, dtype="<u2").reshape(head.height, head.width)
    if img.dtype != np.uint16:  # a big-endian host
        img = img.astype(np.uint16)
    geometry = CameraGeometry(head.width, head.height, *v[4:8], distortion=tuple(v[8:13]))
    f = head.flags
    q_bc = v[13:17]
    v_obs = None
    if head.extension_bytes and f & F_VELOCITY:
        if not head.extension:
            raise WireError(
                f"frame {head.seq}: its extension was not read (decode_frame_extension)"
            )
        v_obs = np.array(head.extension[0:3])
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
        v_obs_i_m_s=v_obs,
    )


def encode_output(seq: int, out: TrackerOutput, mode_now: Mode, version: int = 1) -> bytes:
    """An OUTPUT record for ``out`` (q_ic and P_c zero unless it is valid)."""
    cents = np.ascontiguousarray(out.centroids_uv, dtype="<f8").reshape(-1, 2)[:MAX_CENTROIDS]
    ids = np.ascontiguousarray(out.matched_hip, dtype="<i8").ravel()[: len(cents)]
    muv = np.ascontiguousarray(out.matched_uv, dtype="<f8").reshape(-1, 2)[: len(ids)]
    if len(muv) != len(ids):  # ids without their centroids: send the ids' count of zeros
        muv = np.zeros((len(ids), 2))
    q = _vec(out.q_ic, 4) if out.valid else [0.0] * 4
    P = _vec(out.P_c, 9) if out.valid else [0.0] * 9
    rms = math.nan if out.rms_arcsec is None else float(out.rms_arcsec)
    head = _OUTPUT.pack(
        OUTPUT_MAGIC, version, KIND_OUTPUT, seq, MODES.index(out.mode), MODES.index(mode_now), 0,
        out.reason.value.encode("ascii"), *q, *P, float(out.process_ms), rms, len(cents),
        len(ids),
    )  # fmt: skip
    return head + cents.tobytes() + ids.tobytes() + muv.tobytes()


def encode_centroids(seq: int, centroids_uv, process_ms: float, version: int = 1) -> bytes:
    """A :data:`CENTROIDS` reply: the centroids (px, brightest first) alone, for the simulator
    to identify and solve."""
    cents = np.ascontiguousarray(centroids_uv, dtype="<f8").reshape(-1, 2)[:MAX_CENTROIDS]
    head = _OUTPUT.pack(
        OUTPUT_MAGIC, version, KIND_OUTPUT, seq, 0, 0, 0, CENTROIDS.encode("ascii"),
        *([0.0] * 13), float(process_ms), math.nan, len(cents), 0,
    )  # fmt: skip
    return head + cents.tobytes()


@dataclass(frozen=True)
class OutputHeader:
    seq: int
    mode: Mode
    mode_now: Mode
    #: The reply's reason; None for a :data:`CENTROIDS` reply (the simulator solves it).
    reason: Reason | None
    q_ic: np.ndarray
    P_c: np.ndarray
    process_ms: float
    rms_arcsec: float | None
    n_centroids: int
    n_matched: int

    @property
    def centroids_only(self) -> bool:
        return self.reason is None

    @property
    def n_array_bytes(self) -> int:
        return 16 * self.n_centroids + 24 * self.n_matched


_REASONS = {r.value: r for r in Reason}
#: The reasons a reply may carry (the ``TRACKER_*`` ones are the simulator's own), and CENTROIDS.
REPLY_REASONS = tuple(r.value for r in Reason if not r.value.startswith("TRACKER_")) + (CENTROIDS,)
#: Relative asymmetry a covariance may have (of its largest diagonal term).
SYMMETRY_RTOL = 1e-9


def check_covariance(P: np.ndarray) -> str | None:
    """What is wrong with ``P`` as an attitude covariance (rad^2), or None: finite, symmetric
    to :data:`SYMMETRY_RTOL` of its own scale (a covariance of 1e-10 rad^2 is judged at that
    scale, not against an absolute tolerance), positive definite."""
    if P.shape != (3, 3) or not np.all(np.isfinite(P)):
        return "P_c is not a finite 3 x 3 matrix"
    scale = float(np.max(np.abs(np.diag(P))))
    if not np.all(np.diag(P) > 0):
        return f"P_c's diagonal {np.diag(P).tolist()} is not positive"
    asym = float(np.max(np.abs(P - P.T)))
    if asym > SYMMETRY_RTOL * scale:
        return f"P_c is not symmetric (|P - P^T| = {asym:.3g}, its diagonal up to {scale:.3g})"
    if np.linalg.eigvalsh(0.5 * (P + P.T))[0] <= 0:
        return "P_c is not positive definite"
    return None


def decode_output_header(buf: bytes) -> OutputHeader:
    """The fixed part of an OUTPUT record; :class:`WireError` if it breaks the protocol."""
    magic, version, kind, seq, m0, m1, _, reason, *rest = _OUTPUT.unpack(buf)
    if magic != OUTPUT_MAGIC or version not in VERSIONS or kind != KIND_OUTPUT:
        raise WireError(
            f"not an output record of version {_versions_text()} "
            f"(magic {magic!r}, version {version}, kind {kind})"
        )
    name = reason.rstrip(b"\0").decode("ascii", "replace")
    if name not in REPLY_REASONS:
        raise WireError(f"reason {name!r} (allowed: {', '.join(REPLY_REASONS)})")
    centroids_only = name == CENTROIDS
    if not centroids_only and (m0 > 1 or m1 > 1):
        raise WireError(f"mode codes {m0}, {m1} (allowed: 0 LIS, 1 TRACKING)")
    q, P = np.array(rest[0:4]), np.array(rest[4:13]).reshape(3, 3)
    ms, rms, nc, nm = rest[13], rest[14], int(rest[15]), int(rest[16])
    if nc > MAX_CENTROIDS or nm > nc:
        raise WireError(f"{nc} centroids, {nm} matched (allowed: <= {MAX_CENTROIDS}, nm <= nc)")
    if centroids_only and nm:
        raise WireError(f"a {CENTROIDS} reply with {nm} matched stars (allowed: 0)")
    if not (math.isfinite(ms) and ms >= 0):
        raise WireError(f"compute time {ms} ms (allowed: finite, >= 0)")
    if not (math.isnan(rms) or 0 <= rms < math.inf):
        raise WireError(f"rms residual {rms} arcsec (allowed: finite, >= 0, or NaN for none)")
    r = _REASONS.get(name)
    if r is Reason.OK:
        if not (np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-6):
            raise WireError(f"q_ic {q.tolist()} is not a unit quaternion")
        if (problem := check_covariance(P)) is not None:
            raise WireError(problem)
    elif not centroids_only and (np.any(q != 0) or np.any(P != 0)):
        raise WireError(f"q_ic and P_c of a {name} reply must be zero (they carry no attitude)")
    if centroids_only:
        m0 = m1 = 0
    return OutputHeader(
        seq, MODES[m0], MODES[m1], r, q, P, float(ms), None if math.isnan(rms) else rms, nc, nm
    )


def decode_output(head: OutputHeader, arrays: bytes, frame: StarFrame, latency_s: float):
    """The :class:`TrackerOutput` of an OUTPUT record answering ``frame`` (for a
    :data:`CENTROIDS` reply: NO_MATCH with the centroids, for the caller to solve);
    :class:`WireError` for centroids that are not finite."""
    nc, nm = head.n_centroids, head.n_matched
    cents = np.frombuffer(arrays, "<f8", 2 * nc).reshape(nc, 2).copy()
    ids = np.frombuffer(arrays, "<i8", nm, 16 * nc).copy()
    muv = np.frombuffer(arrays, "<f8", 2 * nm, 16 * nc + 8 * nm).reshape(nm, 2).copy()
    for what, a in (("centroids", cents), ("matched centroids", muv)):
        if not np.all(np.isfinite(a)):
            k = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
            raise WireError(f"{what}[{k}] = {a[k].tolist()} is not finite")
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
        frame.t, head.mode, head.reason or Reason.NO_MATCH, process_ms=head.process_ms,
        latency_s=latency_s, **common,
    )  # fmt: skip
