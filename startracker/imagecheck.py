"""Screening of an input image before any star work: what a solver can refuse, and why.

Returns a grey image (a 2-D input as it is, colour averaged to float32), or the reason there
is nothing to solve: ``BAD_IMAGE`` (not a 2-D mono or (H, W, 3|4) colour array of real numbers,
empty, larger than :data:`MAX_PIXELS`, or no finite pixel), ``SATURATED`` (more than 20 % of a
sample of the frame at the top of the range), ``BLANK_IMAGE`` (no contrast at all). NaN and
infinite pixels are replaced by the median of the finite ones.
"""

from __future__ import annotations

import cv2
import numpy as np

from citlalli.startracker.reasons import Reason

#: Largest image accepted (pixels).
MAX_PIXELS = 100_000_000
SATURATED_FRACTION = 0.2


#: The dtypes ``cv2.minMaxLoc`` takes (one pass for both extremes, no conversion).
_MINMAX_DTYPES = tuple(
    np.dtype(t) for t in (np.uint8, np.int8, np.uint16, np.int16, np.int32, np.float32, np.float64)
)


def _min_max(gray: np.ndarray) -> tuple[float, float]:
    if gray.dtype in _MINMAX_DTYPES:
        lo, hi, _, _ = cv2.minMaxLoc(gray)
        return float(lo), float(hi)
    return float(gray.min()), float(gray.max())


#: The dtypes OpenCV splits and adds to the same float32 sums as NumPy (the others, float64
#: among them, whose channels OpenCV would add in double precision, take NumPy's path).
_CV_DTYPES = tuple(
    np.dtype(t) for t in (np.uint8, np.int8, np.uint16, np.int16, np.int32, np.float32)
)


def channel_mean(image: np.ndarray) -> np.ndarray:
    """The grey of a colour (H, W, 3|4) array: the float32 mean of its first three channels
    (an alpha channel is ignored), the project's one grey conversion.

    In OpenCV (split, two float32 additions, one division: 0.4 ms for a 512 x 512 JPEG,
    against 5 ms for NumPy's mean over the last axis), with the same float32 values as
    ``a[:, :, :3].astype(np.float32).mean(axis=2)``.

    >>> a = np.array([[[1, 2, 4], [250, 251, 255]]], np.uint8)
    >>> channel_mean(a)
    array([[  2.3333333, 252.       ]], dtype=float32)
    """
    a = np.asarray(image)
    if a.dtype not in _CV_DTYPES or a.shape[2] > 4:
        return a[:, :, :3].astype(np.float32).mean(axis=2)
    planes = cv2.split(np.ascontiguousarray(a))
    total = cv2.add(planes[0], planes[1], dtype=cv2.CV_32F)
    total = cv2.add(total, planes[2], dtype=cv2.CV_32F)
    return cv2.divide(total, 3.0)


def image_problem(image) -> str | None:
    """Why ``image`` is a ``BAD_IMAGE`` by its shape, size or type (None if it is not).

    >>> image_problem(np.zeros((20000, 20000), np.uint8))
    'an image of at most 100 Mpx (this one is 20000 x 20000 = 400 Mpx): bin or crop it'
    >>> image_problem(np.zeros((4, 4, 2)))
    'a mono (H, W) or colour (H, W, 3 or 4) array (this one has shape (4, 4, 2))'
    """
    a = np.asarray(image)
    if a.ndim not in (2, 3) or a.size == 0 or (a.ndim == 3 and a.shape[2] not in (1, 3, 4)):
        return f"a mono (H, W) or colour (H, W, 3 or 4) array (this one has shape {a.shape})"
    h, w = a.shape[:2]
    if h * w > MAX_PIXELS:
        return (
            f"an image of at most {MAX_PIXELS / 1e6:.0f} Mpx (this one is {w} x {h} = "
            f"{w * h / 1e6:.0f} Mpx): bin or crop it"
        )
    if a.dtype == bool or not (
        np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)
    ):
        return f"integer or real pixels (these are {a.dtype})"
    return None


def check_image(
    image, saturation_dn: float | None = None
) -> tuple[np.ndarray | None, Reason | None]:
    """``(gray, None)`` for a usable image, ``(None, reason)`` otherwise."""
    a = np.asarray(image)
    if image_problem(a) is not None:
        return None, Reason.BAD_IMAGE
    if a.ndim == 3:
        gray = channel_mean(a) if a.shape[2] >= 3 else a[:, :, 0].astype(np.float32)
    else:
        # A 2-D image is returned as it is (any numeric dtype): the tracking mode reads only its
        # windows, and converts those; the lost-in-space centroiding converts the whole frame.
        gray = a if a.dtype in _MINMAX_DTYPES else a.astype(np.float32)
    if np.issubdtype(a.dtype, np.floating):
        finite = np.isfinite(gray)
        if not finite.any():
            return None, Reason.BAD_IMAGE
        if not finite.all():
            gray = np.where(finite, gray, np.float32(np.median(gray[finite])))
    # Screen a sparse sample (every 8th row: contiguous reads); only a flat sample sends the
    # whole frame through the contrast test (a dark frame with one lit pixel is not blank).
    sample = gray[::8]
    full = saturation_dn
    if full is None and np.issubdtype(a.dtype, np.integer):
        full = float(np.iinfo(a.dtype).max)
    lo, hi = _min_max(sample)
    if (
        full is not None
        and hi >= full
        and np.count_nonzero(sample >= full) > SATURATED_FRACTION * sample.size
    ):
        return None, Reason.SATURATED
    if hi - lo <= 0:
        lo, hi = _min_max(gray)
        if hi - lo <= 0:
            return None, Reason.BLANK_IMAGE
    return gray, None
