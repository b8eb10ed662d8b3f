"""Overlays on star images: an equatorial RA/Dec grid (the seed CITLALLI's ``grid_on``)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from citlalli.rotations import quat_to_matrix
from citlalli.startracker.camera import CameraGeometry, pointing_from_q_ic
from citlalli.startracker.catalog import radec_to_unit


def grid_step_deg(fov_deg: float) -> float:
    """A round grid spacing giving a handful of lines across the field."""
    for step in (0.5, 1.0, 2.0, 5.0, 10.0, 15.0, 30.0):
        if fov_deg / step <= 8:
            return step
    return 30.0


def draw_radec_grid(
    image: np.ndarray,
    geometry: CameraGeometry,
    q_ic: np.ndarray,
    step_deg: float | None = None,
    value: int | None = None,
) -> np.ndarray:
    """Draw lines of constant RA and Dec (through the lens model) onto a copy of ``image``."""
    out = image.copy()
    step = step_deg or grid_step_deg(geometry.fov_deg)
    value = int(value if value is not None else np.iinfo(image.dtype).max // 2)
    ra0, dec0, _ = pointing_from_q_ic(q_ic)
    hd = math.degrees(geometry.half_diagonal_rad) + step
    dec_lo, dec_hi = max(-90.0, dec0 - hd), min(90.0, dec0 + hd)
    if abs(dec0) + hd >= 89.0:
        ra_lo, ra_hi = 0.0, 360.0
    else:
        width = hd / math.cos(math.radians(max(abs(dec_lo), abs(dec_hi))))
        ra_lo, ra_hi = ra0 - width, ra0 + width
    R_ci = quat_to_matrix(q_ic).T
    fine = step / 50.0
    lines = []
    for ra in np.arange(math.ceil(ra_lo / step) * step, ra_hi + 1e-9, step):
        decs = np.arange(dec_lo, dec_hi + fine, fine)
        lines.append((np.full_like(decs, ra), decs))
    for dec in np.arange(math.ceil(dec_lo / step) * step, dec_hi + 1e-9, step):
        ras = np.arange(ra_lo, ra_hi + fine, fine)
        lines.append((ras, np.full_like(ras, dec)))
    for ras, decs in lines:
        v_c = radec_to_unit(np.radians(ras), np.radians(decs)) @ R_ci.T
        ahead = v_c[:, 2] > math.cos(geometry.half_diagonal_rad * 1.5)
        uv, front = geometry.project(v_c)
        ok = ahead & front & geometry.in_image(np.where(front[:, None], uv, -1e9), margin_px=-50.0)
        # Draw each contiguous run of visible points.
        idx = np.flatnonzero(ok)
        if len(idx) < 2:
            continue
        breaks = np.flatnonzero(np.diff(idx) > 1)
        for run in np.split(idx, breaks + 1):
            if len(run) >= 2:
                pts = np.round(uv[run] * 16).astype(np.int32).reshape(-1, 1, 2)
                cv2.polylines(out, [pts], False, value, 1, cv2.LINE_AA, shift=4)
    return out
