"""A star image's background and noise: the level under the stars and the noise sigma.

* :func:`background_blocks` / :func:`background_map`: the frame averaged over blocks
  (``cv2.resize`` with ``INTER_AREA``), the block map median-filtered so that blocks holding a
  star do not raise it, interpolated back to full size.
* :func:`robust_sigma`: 1.4826 MAD of a sparse pixel sample (robust to stars), with an exact
  counting path for integer pixels; :func:`quantized_sigma` for quantized data whose MAD is
  0; :func:`clipped_sigma` for a background clipped at 0 (its upper half);
  :func:`noise_map`: a local noise level for frames whose noise varies (a lit roof, glow).
* :func:`to_gray`: any mono or colour array as the 2-D float32 image the above take.

Robust statistics after Hampel (1974), "The influence curve and its role in robust
estimation", JASA 69(346); the MAD's 1.4826 is the normal distribution's 1 / Phi^-1(3/4).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from citlalli.errors import ConfigError
from citlalli.startracker.imagecheck import channel_mean


def to_gray(image: np.ndarray) -> np.ndarray:
    """A 2-D float32 image from a mono or colour (H, W, 3|4) array of any numeric dtype."""
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        a = channel_mean(a)
    elif a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != 2:
        raise ConfigError("image", f"shape {a.shape}", "a 2-D mono image or (H, W, 3|4) colour")
    if a.dtype == bool or not np.issubdtype(a.dtype, np.number):
        raise ConfigError("image", f"dtype {a.dtype}", "an integer or floating-point image")
    return a.astype(np.float32, copy=False)


def robust_sigma(img: np.ndarray, step: int = 11) -> float:
    """1.4826 * MAD of a sparse sample of pixels (robust to stars and hot pixels).

    Integer pixels take an exact counting path (two ``bincount`` medians, no sort): the same
    number as the float32 sorting path gives for them, since every median of integers and
    of their half-integer deviations is exact in float32.

    >>> x = np.array([[1, 2, 3, 4, 100]], np.uint16)  # median 3, deviations' median 1
    >>> round(robust_sigma(x, step=1), 4)
    1.4826
    >>> robust_sigma(x, step=1) == robust_sigma(x.astype(np.float32), step=1)
    True
    """
    sample = img[::step, ::step].ravel()
    if sample.dtype.kind in "ui" and 0 < sample.size:
        lo = int(sample.min())
        x = sample.astype(np.int64) - lo
        if int(x.max()) < 1 << 22:  # the counts stay small (any 8-16-bit frame)
            med2 = _twice_median_of_counts(np.bincount(x), sample.size)
            dev2 = np.abs(2 * x - med2)  # 2 |x - median|, integers
            mad = _twice_median_of_counts(np.bincount(dev2), sample.size) / 4.0
            return float(1.4826 * np.float32(mad))
    sample = sample.astype(np.float32)
    med = np.median(sample)
    return float(1.4826 * np.median(np.abs(sample - med)))


#: A block's noise must exceed the frame's by this factor for the local levels to be used.
LOCAL_NOISE_FACTOR = 1.5


def noise_map(resid: np.ndarray, block_px: int, sigma: float) -> np.ndarray | None:
    """The background noise (DN) per pixel where parts of the frame are noisier than the
    frame's level ``sigma`` (a lit roof or tree, city glow, the Moon's halo: their noise made
    hundreds of 5-sigma "spots" at the frame's level), else None (the frame's one level).

    Each ``block_px`` block's 1.4826 MAD from a 4 x 4 sample of its pixels, median-filtered
    over 3 x 3 blocks (a star or a hot block is an outlier there), never below ``sigma``, and
    interpolated bilinearly (as :func:`background_map`). Used only when some block exceeds
    ``LOCAL_NOISE_FACTOR * sigma``: on a uniform frame the levels are left as they were."""
    h, w = resid.shape
    bh, bw = h // block_px, w // block_px
    if min(bh, bw) < 3:
        return None
    step = max(1, block_px // 4)  # a 4 x 4 sample of each block
    k = block_px // step
    cells = np.asarray(resid[: bh * block_px : step, : bw * block_px : step], np.float32)
    cells = cells[: bh * k, : bw * k].reshape(bh, k, bw, k).transpose(0, 2, 1, 3)
    cells = np.sort(cells.reshape(bh, bw, -1), axis=2)
    n = cells.shape[2]
    med = 0.5 * (cells[:, :, (n - 1) // 2] + cells[:, :, n // 2])
    dev = np.sort(np.abs(cells - med[:, :, None]), axis=2)
    mad = (1.4826 * 0.5 * (dev[:, :, (n - 1) // 2] + dev[:, :, n // 2])).astype(np.float32)
    mad = cv2.medianBlur(mad, 3)
    if float(mad.max()) <= LOCAL_NOISE_FACTOR * sigma:
        return None
    mad = np.maximum(mad, np.float32(sigma))
    return cv2.resize(mad, (w, h), interpolation=cv2.INTER_LINEAR)


def quantized_sigma(resid: np.ndarray, mad_sigma: float, step: int = 11) -> float:
    """The background noise (DN) of integer pixels whose MAD collapsed below one DN: JPEG and
    other lossy codecs flatten the background to a few equal values (more than half the
    pixels at the median: MAD 0), while their blocks and ringing stand out by a DN or two.
    ``1.2533`` times the mean absolute deviation (the normal's sigma) of the sample within
    ten DN of the median, and never below the quantization's own 1 / sqrt(12) DN."""
    sample = resid[::step, ::step].ravel().astype(np.float32)
    dev = np.abs(sample - np.median(sample))
    dev = dev[dev <= 10.0]
    mean_abs = float(1.2533 * dev.mean()) if dev.size else 0.0
    return max(mad_sigma, mean_abs, 1.0 / math.sqrt(12.0))


#: The fraction of a frame's pixels at its minimum from which its background counts as clipped.
CLIPPED_FRACTION = 0.1


def clipped_sigma(img: np.ndarray, step: int = 7) -> float | None:
    """The background noise (DN) of a frame whose background is clipped at its minimum, or
    None if it is not (fewer than :data:`CLIPPED_FRACTION` of the pixels there, or so many
    that nothing is left to measure).

    A camera that subtracts its offset before it quantizes clips the background's lower half
    at 0 (openstartracker's 6 deg frames: 26 % of the grey pixels, half of each colour's, at
    0). The MAD collapses there and the threshold with it (1,400 "spots"). The upper side is
    intact: the 84.1 % and 97.7 % points of a normal lie one sigma apart (stars, a few
    pixels in thousands, do not move them).

    >>> rng = np.random.default_rng(0)
    >>> frame = np.clip(rng.normal(0.0, 4.0, (200, 200)), 0, 255).astype(np.uint8)
    >>> unclipped = rng.normal(100.0, 4.0, (200, 200)).astype(np.uint8)
    >>> round(clipped_sigma(frame, step=1), 1), clipped_sigma(unclipped, step=1) is None
    (4.0, True)
    """
    sample = np.asarray(img)[::step, ::step].ravel()
    if sample.size < 100:
        return None
    p0 = float(np.mean(sample <= sample.min()))
    if not CLIPPED_FRACTION <= p0 < 0.75:
        return None
    q84, q98 = _binned_quantiles(sample.astype(np.float64), (0.841345, 0.977250))
    return float(q98 - q84) if q98 > q84 else None


def _binned_quantiles(x: np.ndarray, qs) -> list[float]:
    """Quantiles of ``x``; for values on a coarse grid (integer DN, or the thirds of a grey
    mean of three channels) each value's count is spread over its grid step, so that a
    quantile moves smoothly instead of jumping a whole DN."""
    values, counts = np.unique(x, return_counts=True)
    if len(values) < 2 or len(values) > 4096:
        return [float(v) for v in np.quantile(x, qs)]
    step = float(np.min(np.diff(values)))
    edges = np.concatenate([values - step / 2, [values[-1] + step / 2]])
    cdf = np.concatenate([[0.0], np.cumsum(counts) / len(x)])
    return [float(np.interp(q, cdf, edges)) for q in qs]


def _twice_median_of_counts(counts: np.ndarray, n: int) -> int:
    """Twice the median of ``n`` integers given as their ``bincount`` (the sum of the two
    middle values, which are equal for odd ``n``)."""
    c = np.cumsum(counts)
    lo, hi = np.searchsorted(c, [(n - 1) // 2, n // 2], side="right")
    return int(lo) + int(hi)


def background_blocks(img: np.ndarray, block_px: int) -> np.ndarray:
    """The local background at block resolution: block means (``INTER_AREA``), median-filtered
    over 3 x 3 and 5 x 5 blocks so that blocks holding a star do not raise it (float32)."""
    h, w = img.shape
    bw, bh = max(1, w // block_px), max(1, h // block_px)
    small = cv2.resize(img, (bw, bh), interpolation=cv2.INTER_AREA)
    if min(bw, bh) >= 3:
        small = cv2.medianBlur(small, 3)
    if min(bw, bh) >= 5:
        small = cv2.medianBlur(small, 5)
    return small


def background_map(img: np.ndarray, block_px: int) -> np.ndarray:
    """Smooth local background: :func:`background_blocks` interpolated bilinearly to the
    frame's size (float32)."""
    h, w = img.shape
    small = background_blocks(img, block_px)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
