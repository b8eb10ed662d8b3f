"""The reference out-of-process star tracker: the built-in tracker behind :mod:`~.wire`.

Run by the simulator as ``python -m citlalli.startracker.serve [options]`` (see
``examples/external-tracker.toml``); it connects to ``CITLALLI_TRACKER_ADDR``, answers each
FRAME with an OUTPUT and exits at END. The camera, mount and gain come with each frame; with
protocol 2 or 3 (``CITLALLI_TRACKER_PROTOCOL``) the HELLO record before the first frame also
gives the tracker settings (``lost_after``, the PSF, the exclusion angles, the saturation;
version 3: whether to correct aberration), which then take the place of the options below. With
protocol 3 each frame carries the observer's velocity, and the tracker refers its attitude to
the catalogue frame with it (:func:`~.aberration.corrected_attitude`, as the built-in tracker
does in the simulator) unless the HELLO says the scenario turned that off; with
protocols 1 and 2 there is no velocity, and the attitude carries the ~20" of aberration the
renders have. With ``--centroids-only`` it is a front end: it finds the
centroids and replies CENTROIDS, for the simulator to identify and solve
(``examples/centroid-client.toml``). It is also the model for a tracker in another language:
read a record, answer it, repeat.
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
    import time

    from citlalli.startracker.centroid import CentroidConfig, find_centroids
    from citlalli.startracker.exclusion import ExclusionConfig
    from citlalli.startracker.tracker import StarTracker, TrackerConfig
    from citlalli.startracker.tracking import TrackingConfig

    tracker = None
    hello: wire.Hello | None = None
    n = 0
    pixels = bytearray()  # kept across frames (the tracker keeps no image between frames)
    path = os.environ.get(wire.FRAMES_ENV)
    shared = wire.SharedFramesReader(path) if path else None
    while True:
        raw = bytes(wire.recv_exactly(sock, wire.FRAME_HEADER_SIZE))
        head = wire.decode_frame_header(raw)
        if head.kind == wire.KIND_END:
            return n
        if head.kind == wire.KIND_HELLO:
            hello = wire.decode_hello(raw + bytes(wire.recv_exactly(sock, head.hello_rest_bytes)))
            continue
        if head.extension_bytes:  # version 3: the observer's velocity, before the pixels
            ext = bytes(wire.recv_exactly(sock, head.extension_bytes))
            head = wire.decode_frame_extension(head, ext)
        if head.shared:
            if shared is None:
                raise wire.WireError(f"a shared frame, but {wire.FRAMES_ENV} is not set")
            data = shared.pixels(head)
        else:
            data = wire.recv_exactly(sock, head.n_pixel_bytes, pixels)
        frame = wire.decode_frame(head, data)
        if tracker is None:
            psf, gain = args.psf_sigma_px, frame.gain_e_per_dn
            lost_after, exclusion, sat = args.lost_after, ExclusionConfig(), frame.saturation_dn
            aberration = True  # the built-in default; only version 3 frames carry a velocity
            if hello is not None:  # the scenario's settings
                psf, lost_after = hello.psf_sigma_px, hello.lost_after
                exclusion = ExclusionConfig(
                    hello.sun_exclusion_deg, hello.earth_limb_exclusion_deg,
                    hello.moon_exclusion_deg,
                )  # fmt: skip
                if hello.aberration_correction is not None:  # version 3
                    aberration = hello.aberration_correction
            config = TrackerConfig(
                lost_after=lost_after,
                latency_s=0.0,
                exclusion=exclusion,
                centroid=CentroidConfig(psf_sigma_px=psf, gain_e_per_dn=gain),
                tracking=TrackingConfig(psf_sigma_px=psf, gain_e_per_dn=gain),
                saturation_dn=sat,
                aberration_correction=aberration,
            )
            tracker = StarTracker(frame.camera, solver, frame.mount, config)
            if not args.centroids_only:
                # Load (or compile) the code of both modes now, within the first frame's startup
                # timeout, as the simulator does for its own tracker: a throwaway tracker takes
                # this frame lost in space, then tracking. The real tracker's state is untouched.
                spare = StarTracker(frame.camera, solver, frame.mount, config)
                for dt in (0.0, 0.2):
                    spare.process_frame(replace(frame, t=frame.t + dt))
        if args.centroids_only:
            t0 = time.perf_counter()
            cents = find_centroids(frame.image, tracker.config.centroid)
            ms = (time.perf_counter() - t0) * 1e3
            sock.sendall(wire.encode_centroids(head.seq, cents.uv, ms, head.version))
        else:
            out = tracker.process_frame(frame)
            sock.sendall(wire.encode_output(head.seq, out, tracker.mode, head.version))
        n += 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m citlalli.startracker.serve", description=__doc__)
    p.add_argument("--lost-after", type=int, default=3, help="misses before lost-in-space")
    p.add_argument("--psf-sigma-px", type=float, default=0.8, help="the optics' PSF sigma (px)")
    p.add_argument("--algorithm", default="tetra", help="lost-in-space algorithm")
    p.add_argument(
        "--centroids-only",
        action="store_true",
        help="a front end: reply CENTROIDS (the simulator identifies and solves them)",
    )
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
    solver = None
    if not args.centroids_only:
        solver = Solver(load_database(DatabaseConfig()), algorithm=args.algorithm)
    with wire.connect(addr) as sock:
        try:
            serve(sock, args, solver)
        except (EOFError, ConnectionError):
            return 0  # the simulator went away: nothing to answer
    return 0


if __name__ == "__main__":
    sys.exit(main())
