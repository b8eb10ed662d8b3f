"""Star frames with a lit foreground, for ``citlalli bench lis`` and the tests: a rendered star
frame with a textured bright region added (a tree lit by a lamp, a spacecraft's own structure,
Earth's limb), which gives more false spots than stars, bunched in one part of the frame.

The foreground (:func:`add_lit_foreground`) is a band along the bottom edge of the frame
(``height_fraction`` of it, its top edge a random wave: a horizon or a limb) with a smooth glow
that falls off upward, and inside it ``n_spots`` bright compact blobs (Gaussian, sigma 1-3 px,
peaks as bright as the frame's brighter stars) at random places: the leaves that a lamp lights.
The number of blobs is set from the fraction of false spots wanted, against the spots the
tracker's own centroiding finds on the clean frame (:func:`foreground_frames`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ForegroundFrame:
    """One frame: ``image`` (DN, the renderer's dtype), the camera attitude ``q_ic`` it was
    rendered at, the stars' spots found on the clean frame ``n_star_spots`` and the blobs added
    ``n_false``."""

    image: np.ndarray
    q_ic: np.ndarray
    n_star_spots: int
    n_false: int

    @property
    def false_fraction(self) -> float:
        """False spots over all spots."""
        return self.n_false / max(1, self.n_false + self.n_star_spots)


def add_lit_foreground(image: np.ndarray, n_spots: int, rng: np.random.Generator,
                       peak_dn: float, height_fraction: float = 0.3,
                       glow_dn: float = 0.05) -> np.ndarray:  # fmt: skip
    """``image`` with a lit foreground (module docstring) added, clipped to the dtype's range.

    Parameters
    ----------
    image
        The star frame (DN), 2-D, integer.
    n_spots
        The bright blobs to add.
    rng
        Their places, sizes and brightnesses.
    peak_dn
        The brightest blob's peak above the frame (DN); the others' are 0.3-1 of it.
    height_fraction
        The band's mean height, as a fraction of the frame's.
    glow_dn
        The glow's peak, as a fraction of ``peak_dn``.
    """
    if image.ndim != 2 or not np.issubdtype(image.dtype, np.integer):
        raise ValueError(f"image: a 2-D integer frame, not {image.dtype} {image.shape}")
    if not 0.0 < height_fraction < 1.0:
        raise ValueError(f"height_fraction: in (0, 1), not {height_fraction}")
    h, w = image.shape
    out = image.astype(np.float64)
    x = np.arange(w)
    # The band's top edge: a random wave around (1 - height_fraction) h.
    phase, k = rng.uniform(0, 2 * np.pi, 2), rng.uniform(1.0, 3.0, 2)
    wave = 0.3 * np.sin(2 * np.pi * k[0] * x / w + phase[0]) + 0.2 * np.sin(
        2 * np.pi * k[1] * x / w + phase[1]
    )
    top = h * (1.0 - height_fraction * (1.0 + wave))
    rows = np.arange(h)[:, None]
    inside = rows >= top[None, :]
    depth = np.clip((rows - top[None, :]) / (height_fraction * h), 0.0, 1.0)
    out += np.where(inside, glow_dn * peak_dn * (0.3 + 0.7 * depth), 0.0)
    # The blobs, inside the band.
    ys, xs = np.nonzero(inside)
    pick = rng.integers(0, len(ys), n_spots)
    sig = rng.uniform(1.0, 3.0, n_spots)
    amp = peak_dn * rng.uniform(0.3, 1.0, n_spots)
    for y0, x0, s, a in zip(ys[pick], xs[pick], sig, amp, strict=True):
        r = int(np.ceil(4 * s))
        y_lo, y_hi = max(0, y0 - r), min(h, y0 + r + 1)
        x_lo, x_hi = max(0, x0 - r), min(w, x0 + r + 1)
        yy, xx = np.mgrid[y_lo:y_hi, x_lo:x_hi]
        out[y_lo:y_hi, x_lo:x_hi] += a * np.exp(-((yy - y0) ** 2 + (xx - x0) ** 2) / (2 * s * s))
    info = np.iinfo(image.dtype)
    return np.clip(np.rint(out), info.min, info.max).astype(image.dtype)


def foreground_frames(renderer, count_spots, fractions, n_frames: int, seed: int):
    """``n_frames`` random attitudes, each rendered once and given, for each false-spot
    fraction of ``fractions``, a lit foreground: ``{fraction: [ForegroundFrame, ...]}``.

    ``count_spots(image)`` counts the spots the tracker finds on the clean frame; the blobs
    added are ``round(n f / (1 - f))`` for ``n`` such spots (the same star frames at every
    fraction, so that only the foreground differs)."""
    from citlalli.rotations import quat_normalize

    rng = np.random.default_rng(seed)
    out: dict[float, list[ForegroundFrame]] = {f: [] for f in fractions}
    for _ in range(n_frames):
        q = quat_normalize(rng.standard_normal(4))
        clean = renderer.render(q).image
        n = int(count_spots(clean))
        peak = float(np.percentile(clean, 99.99)) - float(np.median(clean))
        for f in fractions:
            if not 0.0 <= f < 1.0:
                raise ValueError(f"fractions: each in [0, 1), not {f}")
            k = int(round(n * f / (1.0 - f)))
            img = add_lit_foreground(clean, k, rng, max(peak, 200.0)) if k else clean
            out[f].append(ForegroundFrame(img, q, n, k))
    return out
