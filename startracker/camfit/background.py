"""The background of a photo in blocks: its level, its noise, and the pixels that are not sky.

The frame is cut into ``block_px`` square blocks. Pixels near a detected spot (within
``mask_px`` of its centroid) are masked; in each block the median of the rest is its level and
``1.4826 MAD`` of the rest, after the smooth background is removed, its noise (the median
absolute deviation is a gaussian's sigma times 0.6745, and is blind to the few hot pixels and
faint stars left). A block with fewer than half its pixels left is dropped.

Photon transfer (Janesick, *Photon Transfer*, SPIE 2007, ch. 4): in ADC counts, a background
pixel's variance is ``var = (r / K)^2 + (mean - O) / K + 1/12`` for read noise ``r`` (e-),
conversion gain ``K`` (e-/DN), offset ``O`` and the ADC's quantization; over blocks at
different vignetting levels ``var`` is a straight line in ``mean`` of slope ``1 / K``.
Weighted least squares over the blocks gives the slope and the intercept with their errors;
the read noise follows once the offset is known (:mod:`.radiometry`): the intercept is
``(r / K)^2 + 1/12 - O / K``, which holds the offset's share as well as the read noise.

Hot pixels: single pixels of the residual above ``hot_sigma`` sigma whose second brightest
four-neighbour holds less than a quarter of the excess (a star lights one along each axis) and
that no catalogue star explains. Fixed-pattern noise needs two photos: the covariance of two
photos' residuals at the same pixels is the variance of the pattern alone (their temporal
noises are independent).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import cv2
import numpy as np

from citlalli.errors import ConfigError

BLOCK_PX = 32
MASK_PX = 6.0


@dataclass(frozen=True)
class BackgroundBlocks:
    """Block statistics of one photo (ADC counts): centres ``u``, ``v`` (px), ``level`` (the
    masked median), ``noise`` (1.4826 MAD of the residual), ``n`` pixels used; ``smooth`` the
    full-size background map (bilinear between block levels) and ``resid`` the photo minus it,
    with masked pixels NaN."""

    u: np.ndarray
    v: np.ndarray
    level: np.ndarray
    noise: np.ndarray
    n: np.ndarray
    smooth: np.ndarray
    resid: np.ndarray
    mask: np.ndarray


def star_mask(shape: tuple[int, int], uv: np.ndarray, radius_px: float) -> np.ndarray:
    """True at pixels within ``radius_px`` of any position ``uv``."""
    m = np.zeros(shape, np.uint8)
    for u, v in np.asarray(uv, float):
        if np.isfinite(u) and np.isfinite(v):
            cv2.circle(m, (int(round(u)), int(round(v))), int(math.ceil(radius_px)), 1, -1)
    return m.astype(bool)


def block_statistics(
    dn: np.ndarray, spots_uv: np.ndarray, block_px: int = BLOCK_PX, mask_px: float = MASK_PX,
    radii_px: np.ndarray | None = None,
) -> BackgroundBlocks:  # fmt: skip
    """Levels and noises of the blocks of ``dn`` with the spots masked (module docstring).
    ``radii_px`` (one per spot) widens the mask of bright spots."""
    h, w = dn.shape
    if radii_px is None:
        mask = star_mask((h, w), spots_uv, mask_px)
    else:
        mask = np.zeros((h, w), bool)
        for r in np.unique(np.ceil(radii_px)):
            mask |= star_mask((h, w), np.asarray(spots_uv)[np.ceil(radii_px) == r], r)
    nb_v, nb_u = h // block_px, w // block_px
    if nb_v < 2 or nb_u < 2:
        raise ConfigError("photo", f"{w}x{h} px", f"at least {2 * block_px} px on each side")
    a = np.where(mask, np.nan, dn.astype(np.float64))
    # Crop to whole blocks, centred.
    v0, u0 = (h - nb_v * block_px) // 2, (w - nb_u * block_px) // 2
    crop = a[v0 : v0 + nb_v * block_px, u0 : u0 + nb_u * block_px]
    blocks = crop.reshape(nb_v, block_px, nb_u, block_px).transpose(0, 2, 1, 3)
    blocks = blocks.reshape(nb_v, nb_u, block_px * block_px)
    n = np.sum(np.isfinite(blocks), axis=2)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-masked blocks: NaN, dropped
        level = np.nanmedian(blocks, axis=2)
    good = n >= block_px * block_px // 2
    fill = np.where(good, level, np.nanmedian(level[good]) if good.any() else 0.0)
    # Smooth map: block levels resized (bilinear) to the frame.
    smooth = np.full((h, w), float(np.median(fill)), np.float64)
    smooth[v0 : v0 + nb_v * block_px, u0 : u0 + nb_u * block_px] = cv2.resize(
        fill.astype(np.float32), (nb_u * block_px, nb_v * block_px),
        interpolation=cv2.INTER_LINEAR,
    )  # fmt: skip
    # Extend the edge strips.
    smooth[:v0] = smooth[v0]
    smooth[v0 + nb_v * block_px :] = smooth[v0 + nb_v * block_px - 1]
    smooth[:, :u0] = smooth[:, u0 : u0 + 1]
    smooth[:, u0 + nb_u * block_px :] = smooth[:, u0 + nb_u * block_px - 1 : u0 + nb_u * block_px]
    resid = a - smooth
    rb = resid[v0 : v0 + nb_v * block_px, u0 : u0 + nb_u * block_px]
    rb = rb.reshape(nb_v, block_px, nb_u, block_px).transpose(0, 2, 1, 3)
    rb = rb.reshape(nb_v, nb_u, -1)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-masked blocks: NaN, dropped
        med = np.nanmedian(rb, axis=2)
        noise = 1.4826 * np.nanmedian(np.abs(rb - med[..., None]), axis=2)
    vv, uu = np.mgrid[0:nb_v, 0:nb_u]
    uc = u0 + (uu + 0.5) * block_px - 0.5
    vc = v0 + (vv + 0.5) * block_px - 0.5
    return BackgroundBlocks(
        u=uc[good], v=vc[good], level=level[good], noise=noise[good], n=n[good],
        smooth=smooth, resid=resid, mask=mask,
    )  # fmt: skip


@dataclass(frozen=True)
class PhotonTransfer:
    """``var = intercept + slope mean`` over background blocks (ADC counts), with errors."""

    slope: float
    slope_err: float
    intercept: float
    intercept_err: float
    n_blocks: int
    mean_range: tuple[float, float]
    scatter_rel: float  # RMS relative residual of the blocks' variances about the line

    @property
    def gain_e_per_dn(self) -> float:
        return 1.0 / self.slope

    @property
    def gain_err(self) -> float:
        return self.slope_err / self.slope**2

    def read_noise_e(self, offset_dn: float) -> float:
        """The read noise (e-) of a camera whose black level is ``offset_dn``: the line's
        intercept is ``(r / K)^2 + 1/12 - O / K`` (the module docstring's ``var`` at
        ``mean = 0``), so ``r = K sqrt(intercept - 1/12 + O / K)`` (0 if that is negative).

        >>> t = PhotonTransfer(0.4, 0.0, (6.0 * 0.4) ** 2 + 1 / 12 - 30.0 * 0.4, 0.0, 10,
        ...                    (100.0, 200.0), 0.0)
        >>> round(t.read_noise_e(30.0), 9)
        6.0
        """
        K = self.gain_e_per_dn
        return K * math.sqrt(max(self.intercept - 1.0 / 12.0 + offset_dn / K, 0.0))


def photon_transfer(blocks: list[BackgroundBlocks]) -> PhotonTransfer:
    """The photon-transfer line over the blocks of one or more photos of one camera."""
    mean = np.concatenate([b.level for b in blocks])
    var = np.concatenate([b.noise for b in blocks]) ** 2
    n = np.concatenate([b.n for b in blocks]).astype(float)
    ok = np.isfinite(mean) & np.isfinite(var) & (var > 0)
    mean, var, n = mean[ok], var[ok], n[ok]
    if len(mean) < 10 or np.ptp(mean) < 0.05 * np.median(mean):
        raise ConfigError(
            "noise",
            f"{len(mean)} background blocks over {np.ptp(mean) if len(mean) else 0:.3g} DN",
            "at least 10 blocks whose levels span 5 % of the background (vignetting or a "
            "second photo at another sky level) for photon transfer",
        )  # fmt: skip
    # The MAD variance of n samples has a relative error ~ 1.65 / sqrt(n) (Rousseeuw & Croux
    # 1993: the MAD's efficiency 37 %); weights 1 / sigma_var^2.
    w = n / (2.72 * var**2)
    keep = np.ones(len(mean), bool)
    for _ in range(3):
        A = np.stack([np.ones(keep.sum()), mean[keep]], axis=1)
        W = w[keep]
        M = A.T @ (A * W[:, None])
        coef = np.linalg.solve(M, A.T @ (W * var[keep]))
        r = (var - (coef[0] + coef[1] * mean)) / var
        s = 1.4826 * np.median(np.abs(r[keep]))
        keep = np.abs(r) <= 4.0 * max(s, 1e-3)
    A = np.stack([np.ones(keep.sum()), mean[keep]], axis=1)
    W = w[keep]
    M = A.T @ (A * W[:, None])
    coef = np.linalg.solve(M, A.T @ (W * var[keep]))
    chi2 = float(np.sum(W * (var[keep] - A @ coef) ** 2) / max(keep.sum() - 2, 1))
    cov = np.linalg.inv(M) * max(chi2, 1.0)
    if coef[1] <= 0:
        raise ConfigError(
            "noise", f"photon-transfer slope {coef[1]:.3g}",
            "a variance that grows with the background (the noise is not shot noise: a JPEG's "
            "smoothing, or a background that does not vary enough)",
        )  # fmt: skip
    slope_err = float(math.sqrt(cov[1, 1]))
    if coef[1] < 3.0 * slope_err:
        raise ConfigError(
            "noise", f"photon-transfer slope {coef[1]:.3g} +- {slope_err:.2g} over background "
            f"levels {mean.min():.4g}-{mean.max():.4g} DN",
            "a slope measured to 3 sigma (a background bright enough, and spread enough, for "
            "its shot noise to show; a JPEG's smoothing hides it)",
        )  # fmt: skip
    rr = (var[keep] - A @ coef) / var[keep]
    return PhotonTransfer(
        slope=float(coef[1]), slope_err=float(math.sqrt(cov[1, 1])),
        intercept=float(coef[0]), intercept_err=float(math.sqrt(cov[0, 0])),
        n_blocks=int(keep.sum()), mean_range=(float(mean.min()), float(mean.max())),
        scatter_rel=float(np.sqrt(np.mean(rr**2))),
    )  # fmt: skip


@dataclass(frozen=True)
class HotPixels:
    """Hot pixels found: their fraction of the frame and their median excess (DN)."""

    fraction: float
    excess_dn: float
    n: int


def hot_pixels(
    blocks: BackgroundBlocks, star_uv: np.ndarray, hot_sigma: float = 6.0, star_px: float = 3.0
) -> HotPixels:
    """Single-pixel spikes of the residual that no catalogue star explains (module doc)."""
    r = np.nan_to_num(blocks.resid, nan=0.0)
    sigma = float(np.median(blocks.noise))
    peak = (r > hot_sigma * sigma) & (r == cv2.dilate(r.astype(np.float32), np.ones((3, 3))))
    vs, us = np.nonzero(peak)
    h, w = r.shape
    inner = (vs > 0) & (us > 0) & (vs < h - 1) & (us < w - 1)
    vs, us = vs[inner], us[inner]
    nb = np.stack([r[vs - 1, us], r[vs + 1, us], r[vs, us - 1], r[vs, us + 1]], axis=1)
    second = np.sort(nb, axis=1)[:, -2]
    single = second < 0.25 * r[vs, us]
    if len(star_uv):
        from scipy.spatial import cKDTree

        d, _ = cKDTree(np.asarray(star_uv, float)).query(np.stack([us, vs], axis=1))
        single &= d > star_px
    # Masked pixels (spots) hide some: scale the count to the unmasked area.
    free = float(np.mean(~blocks.mask))
    n = int(single.sum())
    return HotPixels(
        fraction=n / (h * w * max(free, 1e-3)),
        excess_dn=float(np.median(r[vs[single], us[single]])) if n else 0.0,
        n=n,
    )


def fixed_pattern_variance(blocks: list[BackgroundBlocks]) -> float | None:
    """Variance (DN^2) of the pixels' fixed pattern: the mean product of two photos'
    residuals at the same pixels (``None`` with one photo)."""
    if len(blocks) < 2:
        return None
    prods = []
    for i in range(len(blocks)):
        for j in range(i + 1, len(blocks)):
            a, b = blocks[i].resid, blocks[j].resid
            ok = np.isfinite(a) & np.isfinite(b)
            sa = 1.4826 * np.median(np.abs(a[ok]))
            sb = 1.4826 * np.median(np.abs(b[ok]))
            ok &= (np.abs(a) < 5 * sa) & (np.abs(b) < 5 * sb)
            prods.append(float(np.mean(a[ok] * b[ok])))
    return max(float(np.mean(prods)), 0.0)
