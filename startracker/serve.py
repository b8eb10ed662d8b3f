"""The reference out-of-process star tracker: the built-in tracker behind :mod:`~.wire`.

Run by the simulator as ``python -m citlalli.startracker.serve [options]`` (see
``examples/external-tracker.toml``); it connects to ``CITLALLI_TRACKER_ADDR``, answers each
FRAME with an OUTPUT and exits at END. The camera, mount and gain come with each frame; the
options below set what the wire does not carry. It is also the model for a tracker in another
language: read a record, answer it, repeat.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
from dataclasses import replace

from citlalli.startracker import wire


def serve(sock: socket.socket, args: argparse.Namespace, solver) -> int:
    """Answer frames until END; returns the number of frames answered."""
    from citlalli.startracker.centroid import CentroidConfig
    from citlalli.startracker.tracker import StarTracker, TrackerConfig
    from citlalli.startracker.tracking import TrackingConfig

    tracker = None
    n = 0
    pixels = bytearray()  # kept across frames (the tracker keeps no image between frames)
    path = os.environ.get(wire.FRAMES_ENV)
    shared = wire.SharedFramesReader(path) if path else None
    while True:
        head = wire.decode_frame_header(wire.recv_exactly(sock, wire.FRAME_HEADER_SIZE))
        if head.kind == wire.KIND_END:
            return n
        if head.shared:
            if shared is None:
                raise wire.WireError(f"a shared frame, but {wire.FRAMES_ENV} is not set")
            data = shared.pixels(head)
        else:
            data = wire.recv_exactly(sock, head.n_pixel_bytes, pixels)
        frame = wire.decode_frame(head, data)
        if tracker is None:
            psf, gain = args.psf_sigma_px, frame.gain_e_per_dn
            config = TrackerConfig(
                lost_after=args.lost_after,
                latency_s=0.0,
                centroid=CentroidConfig(psf_sigma_px=psf, gain_e_per_dn=gain),
                tracking=TrackingConfig(psf_sigma_px=psf, gain_e_per_dn=gain),
                saturation_dn=frame.saturation_dn,
            )
            tracker = StarTracker(frame.camera, solver, frame.mount, config)
            # Load (or compile) the code of both modes now, within the first frame's startup
            # timeout, as the simulator does for its own tracker: a throwaway tracker takes this
            # frame lost in space, then tracking. The real tracker's state is not touched.
            spare = StarTracker(frame.camera, solver, frame.mount, config)
            for dt in (0.0, 0.2):
                spare.process_frame(replace(frame, t=frame.t + dt))
        out = tracker.process_frame(frame)
        sock.sendall(wire.encode_output(head.seq, out, tracker.mode))
        n += 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m citlalli.startracker.serve", description=__doc__)
    p.add_argument("--lost-after", type=int, default=3, help="misses before lost-in-space")
    p.add_argument("--psf-sigma-px", type=float, default=0.8, help="the optics' PSF sigma (px)")
    p.add_argument("--algorithm", default="tetra", help="lost-in-space algorithm")
    args = p.parse_args(argv)
    addr = os.environ.get(wire.ADDR_ENV)
    if not addr or not addr.startswith(("unix:", "tcp:")):
        print(
            f"serve: {wire.ADDR_ENV} is not set (unix:PATH or tcp:HOST:PORT); "
            "the simulator sets it",
            file=sys.stderr,
        )
        return 2
    from citlalli.startracker.identify.database import DatabaseConfig, load_database
    from citlalli.startracker.solver import Solver

    # Ready before connecting: the simulator's startup timeout covers loading the database.
    solver = Solver(load_database(DatabaseConfig()), algorithm=args.algorithm)
    with wire.connect(addr) as sock:
        try:
            serve(sock, args, solver)
        except (EOFError, ConnectionError):
            return 0  # the simulator went away: nothing to answer
    return 0


if __name__ == "__main__":
    sys.exit(main())
