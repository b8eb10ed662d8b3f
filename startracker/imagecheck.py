"""Screening of an input image before any star work: what a solver can refuse, and why.

Returns a float32 grey image, or the reason there is nothing to solve: ``BAD_IMAGE`` (not a
2-D mono or (H, W, 3|4) colour array of real numbers, empty, larger than
:data:`MAX_PIXELS`, or no finite pixel), ``SATURATED`` (more than 20 % of the frame at the top
of the range), ``BLANK_IMAGE`` (no contrast at all). NaN and infinite pixels are replaced by the
median of the finite ones.
"""

from __future__ import annotations

import numpy as np

from citlalli.startracker.reasons import Reason

#: Largest image accepted (pixels).
MAX_PIXELS = 100_000_000
SATURATED_FRACTION = 0.2


def check_image(
    image, saturation_dn: float | None = None
) -> tuple[np.ndarray | None, Reason | None]:
    """``(gray, None)`` for a usable image, ``(None, reason)`` otherwise."""
    a = np.asarray(image)
    if a.ndim not in (2, 3) or a.size == 0:
        return None, Reason.BAD_IMAGE
    if a.ndim == 3 and a.shape[2] not in (1, 3, 4):
        return None, Reason.BAD_IMAGE
    if a.shape[0] * a.shape[1] > MAX_PIXELS:
        return None, Reason.BAD_IMAGE
    if a.dtype == bool or not (
        np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)
    ):
        return None, Reason.BAD_IMAGE
    if a.ndim == 3:
        gray = (
            a[:, :, :3].astype(np.float32).mean(axis=2)
            if a.shape[2] >= 3
            else a[:, :, 0].astype(np.float32)
        )
    else:
        gray = a.astype(np.float32, copy=False)
    if np.issubdtype(a.dtype, np.floating):
        finite = np.isfinite(gray)
        if not finite.any():
            return None, Reason.BAD_IMAGE
        if not finite.all():
            gray = np.where(finite, gray, np.float32(np.median(gray[finite])))
    top = float(gray.max())
    full = saturation_dn
    if full is None and np.issubdtype(a.dtype, np.integer):
        full = float(np.iinfo(a.dtype).max)
    if (
        full is not None
        and top >= full
        and float((gray[::8, ::8] >= full).mean()) > SATURATED_FRACTION
    ):
        return None, Reason.SATURATED
    if top - float(gray.min()) <= 0:
        return None, Reason.BLANK_IMAGE
    return gray, None
