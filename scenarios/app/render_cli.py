"""``citlalli render``: the frame a star camera sees at (RA, Dec, roll), and its truth.

The inputs are the seed CITLALLI simulator's nine (INAOE thesis, ch. 4): central RA and Dec,
image width and height, horizontal and vertical FOV, gamma (brightness), star size constant
(PSF sigma) and rotation angle (roll), plus the magnitude limit, noise and seed. Roll follows
``docs/conventions.md``: at roll 0 north is up and east is left; positive roll turns the camera
right-handedly about its boresight. ``citlalli solve`` returns the same RA, Dec and roll.

``--camera CAMERA.toml`` renders a camera file (:mod:`citlalli.startracker.camera_file`, e.g.
one ``citlalli camera fit`` wrote) instead of a preset: with its own catalogue (Gaia when the
file says so), written in its own file format (bit depth, shift, mono/RGB, JPEG:
:func:`citlalli.startracker.imagefile.write_frame_image`). The other options override it.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from citlalli.errors import check_range
from citlalli.jsonio import write_json
from citlalli.random import stream
from citlalli.resources import check_memory
from citlalli.rotations import quat_canonical
from citlalli.scenarios.app.cli_args import integer, real, seed
from citlalli.startracker.camera import q_ic_from_pointing
from citlalli.startracker.catalog import MAG_LIMIT_RANGE, build_catalog
from citlalli.startracker.imagefile import (
    check_image_path,
    write_frame_image,
)
from citlalli.startracker.overlay import draw_radec_grid
from citlalli.startracker.render import StarRenderer
from citlalli.startracker.sensor import STAR_CAMERA_PRESETS, star_camera_preset

#: Peak memory of a render per pixel (bytes): 6.7 GB measured for 16384 x 16384, with a margin.
RENDER_BYTES_PER_PIXEL = 28


def add_render_parser(sub, func) -> None:
    p = sub.add_parser("render", help="render a star-camera frame for a pointing")
    p.add_argument(
        "--ra-deg", type=real(-360.0, 360.0), required=True, help="boresight right ascension (deg)"
    )
    p.add_argument(
        "--dec-deg", type=real(-90.0, 90.0), required=True, help="boresight declination (deg)"
    )
    p.add_argument(
        "--roll-deg", type=real(-360.0, 360.0), default=0.0, help="roll about the boresight (deg)"
    )
    cam = p.add_mutually_exclusive_group()
    cam.add_argument(
        "--preset", default="narrow-10deg", help=f"camera ({', '.join(STAR_CAMERA_PRESETS)})"
    )
    cam.add_argument(
        "--camera",
        metavar="CAMERA.toml",
        help="a camera file (e.g. from `citlalli camera fit`): its catalogue and file format",
    )
    p.add_argument("--width", type=integer(1, 1 << 16), help="image width (px)")
    p.add_argument("--height", type=integer(1, 1 << 16), help="image height (px)")
    p.add_argument(
        "--fov-deg",
        type=real(0.0, 180.0, lo_open=True, hi_open=True),
        help="horizontal field of view (deg)",
    )
    p.add_argument(
        "--fov-v-deg",
        type=real(0.0, 180.0, lo_open=True, hi_open=True),
        help="vertical field of view (deg); default: square pixels",
    )
    p.add_argument("--mag-limit", type=real(*MAG_LIMIT_RANGE), help="faintest magnitude drawn")
    p.add_argument(
        "--psf-sigma-px", type=real(0.1, 20.0), help="PSF (defocus) sigma, px: the star size"
    )
    p.add_argument(
        "--gamma",
        type=real(0.05, 20.0),
        default=1.0,
        help="display gamma (> 1 brightens faint stars)",
    )
    p.add_argument("--exposure-s", type=real(0.0, 60.0, lo_open=True), help="exposure time (s)")
    p.add_argument("--epoch", default="2026-01-01T00:00:00Z", help="UTC epoch for proper motion")
    p.add_argument("--no-noise", action="store_true", help="the expected image, without noise")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--grid", action="store_true", help="overlay an equatorial RA/Dec grid")
    p.add_argument(
        "--out",
        default="frame.png",
        help="output image (.png, .tif; .jpg for an 8-bit camera), in the camera's file format",
    )
    p.add_argument("--truth", help="write the truth (every star's pixel, magnitude, ...) as JSON")
    p.set_defaults(func=func)


def render_command(args: argparse.Namespace) -> int:
    if getattr(args, "camera", None):
        from citlalli.startracker.camera_file import load_camera

        cfg = load_camera(args.camera)
    else:
        cfg = star_camera_preset(args.preset)
    out = check_image_path(args.out, cfg.file)
    changes = {}
    if args.width is not None:
        changes["width"] = args.width
    if args.height is not None:
        changes["height"] = args.height
    if args.fov_deg is not None:
        changes["fov_deg"] = args.fov_deg
    if args.fov_v_deg is not None:
        changes["fov_v_deg"] = args.fov_v_deg
    if args.mag_limit is not None:
        check_range("--mag-limit", args.mag_limit, *MAG_LIMIT_RANGE)
        changes["render_mag_limit"] = args.mag_limit
    optics = cfg.optics
    if args.psf_sigma_px is not None:
        optics = replace(  # a round PSF of this sigma (a camera file's ellipse is dropped)
            optics,
            psf_sigma_px=check_range("--psf-sigma-px", args.psf_sigma_px, 0.1, 20.0),
            psf=None,
        )
    if args.exposure_s is not None:
        optics = replace(optics, exposure_s=args.exposure_s)
    cfg = replace(cfg, optics=optics, **changes)
    check_range("--gamma", args.gamma, 0.05, 20.0)
    check_range("--dec-deg", args.dec_deg, -90.0, 90.0)
    # Measured: 6.7 GB peak for a 16384 x 16384 frame (25 bytes a pixel), plus the process.
    check_memory(
        "--width/--height", f"{cfg.width} x {cfg.height}",
        RENDER_BYTES_PER_PIXEL * cfg.width * cfg.height + 300e6,
        f"a {cfg.width} x {cfg.height} frame", "render a smaller frame",
    )  # fmt: skip
    catalog = build_catalog(cfg.catalog_config(args.epoch))
    renderer = StarRenderer(cfg, catalog, stream(args.seed, "camera_noise"))
    q_ic = q_ic_from_pointing(args.ra_deg, args.dec_deg, args.roll_deg)
    frame = renderer.render(q_ic, noise=not args.no_noise)
    image = frame.image
    if args.gamma != 1.0:
        black = cfg.sensor.black_level_dn
        top = float(cfg.sensor.max_dn)
        x = np.clip((image.astype(np.float64) - black) / (top - black), 0.0, 1.0)
        image = (black + (top - black) * x ** (1.0 / args.gamma)).round().astype(image.dtype)
    if args.grid:
        image = draw_radec_grid(image, renderer.geometry, q_ic, value=cfg.sensor.max_dn // 2)
    # Written beside the target and renamed: an earlier file is replaced whole or not at all.
    write_frame_image(out, image, cfg.file)
    t = frame.truth
    f = cfg.file
    kind = f"{f.bit_depth}-bit {f.colour}" + (f" <<{f.lsb_shift}" if f.lsb_shift else "")
    print(f"wrote {out} ({cfg.width}x{cfg.height}, {kind}, {int(t.visible().sum())} stars)")
    if args.truth:
        truth = {
            "camera": cfg.name,
            "camera_file": str(args.camera) if getattr(args, "camera", None) else None,
            "ra_deg": args.ra_deg,
            "dec_deg": args.dec_deg,
            "roll_deg": args.roll_deg,
            "fov_deg": renderer.geometry.fov_deg,
            "width": cfg.width,
            "height": cfg.height,
            "q_ic": quat_canonical(q_ic).tolist(),
            "exposure_s": frame.exposure_s,
            "seed": args.seed,
            "noise": not args.no_noise,
            "stars": [rec for rec in t.to_records() if rec["in_image"]],
        }
        write_json(args.truth, truth, indent=1)
        print(f"wrote {args.truth}")
    return 0
