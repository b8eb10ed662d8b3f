"""``citlalli solve`` (an image to RA, Dec, roll) and ``citlalli db build`` (the database)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import cv2
import numpy as np

from citlalli.errors import ConfigError, check_range
from citlalli.jsonio import dumps
from citlalli.scenarios.cli_args import integer, real
from citlalli.startracker.identify.database import DatabaseConfig, load_database
from citlalli.startracker.identify.registry import ALGORITHMS
from citlalli.startracker.imagecheck import image_problem

READABLE = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm")


def add_parsers(sub, solve_func, db_func) -> None:
    p = sub.add_parser("solve", help="solve a star image: RA, Dec, roll of the camera")
    p.add_argument("image", help="PNG, JPEG or TIFF; 8 or 16 bit; mono or colour")
    p.add_argument(
        "--fov-deg", type=real(0.5, 120.0), help="horizontal FOV if known to ~10 %% (refined)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--algorithm",
        default="tetra",
        choices=list(ALGORITHMS),
        help="lost-in-space method (all but tetra need --fov-deg, taken as calibrated)",
    )
    p.add_argument("--mag-limit", type=real(3.0, 8.0), default=6.5, help="database magnitude limit")
    p.set_defaults(func=solve_func)

    d = sub.add_parser("db", help="star-pattern database")
    dsub = d.add_subparsers(dest="db_command", required=True)
    b = dsub.add_parser("build", help="build (or refresh) the lost-in-space pattern database")
    b.add_argument("--fov-min-deg", type=real(1.0, 90.0), default=8.0)
    b.add_argument("--fov-max-deg", type=real(1.0, 90.0), default=30.0)
    b.add_argument("--mag-limit", type=real(2.0, 10.0), default=6.5)
    b.add_argument("--pattern-stars", type=integer(4, 16), default=10)
    b.add_argument("--epoch", default="2026-01-01T00:00:00Z")
    b.add_argument("--refresh", action="store_true", help="rebuild even if cached")
    b.set_defaults(func=db_func)


def read_image(path: str) -> np.ndarray:
    """Read an image file as it is stored (bit depth and channels kept)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError("image", path, "an existing image file")
    if p.suffix.lower() not in READABLE:
        raise ConfigError("image", path, "a file ending in " + ", ".join(READABLE))
    size = _stored_size(p)
    if size is not None:  # refuse a huge image before decoding it (memory)
        problem = image_problem(np.broadcast_to(np.uint8(0), (size[1], size[0])))
        if problem:
            raise ConfigError("image", path, problem)
    try:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    if img is None:
        raise ConfigError(
            "image", path, "a readable PNG, JPEG or TIFF (OpenCV could not decode it)"
        )
    problem = image_problem(img)
    if problem:
        raise ConfigError("image", path, problem)
    return img


def _stored_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from the file's header, without decoding it (Pillow reads headers
    lazily), or None if Pillow does not know the format."""
    from PIL import Image

    try:
        Image.MAX_IMAGE_PIXELS = None  # we set the limit (image_problem), not Pillow
        with Image.open(path) as im:
            return im.size
    except Exception:  # a format or a file Pillow cannot read: OpenCV has its say
        return None


def solve_command(args: argparse.Namespace) -> int:
    from citlalli.startracker.solver import Solver

    img = read_image(args.image)
    if args.fov_deg is not None:
        check_range("--fov-deg", args.fov_deg, 0.5, 120.0)
    db = load_database(
        DatabaseConfig(mag_limit=check_range("--mag-limit", args.mag_limit, 3.0, 8.0)),
        progress=sys.stderr.isatty(),
    )
    if args.algorithm != "tetra" and args.fov_deg is None:
        raise ConfigError(
            "--fov-deg", None, f"the calibrated FOV: --algorithm {args.algorithm} needs it"
        )
    fov_max = None if args.fov_deg is None else float(math.ceil(args.fov_deg * 1.02))
    res = Solver(db, algorithm=args.algorithm, fov_max_deg=fov_max).solve_image(
        img, fov_deg=args.fov_deg
    )
    if args.json:
        print(dumps(res.to_dict(), indent=2))
    elif res.ok:
        rows = [
            ("RA", f"{res.ra_deg:.5f} deg"),
            ("Dec", f"{res.dec_deg:+.5f} deg"),
            ("roll", f"{res.roll_deg:+.4f} deg"),
            ("FOV", f"{res.fov_deg:.4f} deg (horizontal)"),
            ("matched stars", f"{res.matched} of {res.n_centroids} spots"),
            ("residual RMS", f"{res.rms_arcsec:.2f} arcsec"),
            ("mismatch probability", f"{res.mismatch_probability:.1e}"),
            ("solve time", f"{res.solve_ms:.1f} ms"),
        ]
        for k, v in rows:
            print(f"{k:<22}{v}")
    if not res.ok:
        print(
            f"citlalli: no solution: {res.reason.value} ({res.n_centroids} spots found)",
            file=sys.stderr,
        )
        return 1
    return 0


def db_command(args: argparse.Namespace) -> int:
    cfg = DatabaseConfig(
        fov_min_deg=args.fov_min_deg,
        fov_max_deg=args.fov_max_deg,
        mag_limit=args.mag_limit,
        pattern_stars=args.pattern_stars,
        epoch_utc=args.epoch,
    )
    db = load_database(cfg, progress=True, refresh=args.refresh)
    print(f"patterns        {len(db):,}")
    print(f"stars           {len(db.u_i):,} (mag <= {cfg.mag_limit})")
    print(f"size            {db.size_bytes / 1e6:.1f} MB")
    print(f"build time      {db.build_s:.1f} s")
    from citlalli.cache import cache_dir

    print(f"cache           {cache_dir()}")
    return 0
