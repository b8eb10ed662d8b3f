"""Aperture photometry of stars: the flux in a square box less the local background.

``F = sum_box (I - b)`` with ``b`` the median of the ring of pixels between ``half + 1`` and
``half + 3`` px from the star (blind to a neighbour's few pixels). A box whose edges
(``half + 1/2`` px from its centre pixel) are at least ``4 sigma`` of the widest PSF away holds
all but ~1e-4 of a gaussian star whatever its sub-pixel phase, which a gaussian fit to an
undersampled star (sigma < 1 px) does not: its flux moves with the phase by several percent.
The error from the background alone is ``sigma_bg sqrt(n_box + (pi / 2) n_box^2 / n_ring)``
(the box's own noise, and the background's, whose median has ``pi / 2`` the variance of a
mean); the star's own shot noise ``F / K`` is added where the gain ``K`` is known.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Aperture:
    """Fluxes (DN) of stars in boxes of ``half`` px, their background-noise errors (DN) and
    the local backgrounds (DN); NaN where the box leaves the frame."""

    flux_dn: np.ndarray
    flux_err_dn: np.ndarray
    background_dn: np.ndarray
    half: int

    def error_dn(self, gain_e_per_dn: float) -> np.ndarray:
        """The flux's 1-sigma error with the star's shot noise (DN)."""
        return np.sqrt(self.flux_err_dn**2 + np.maximum(self.flux_dn, 0.0) / gain_e_per_dn)


def aperture_half(psf_sigma_max_px: float) -> int:
    """The box half-size (px) for a PSF whose largest sigma is ``psf_sigma_max_px``."""
    return max(1, int(math.ceil(4.0 * psf_sigma_max_px - 0.5)))


def aperture_photometry(dn: np.ndarray, uv: np.ndarray, half: int, noise_dn: float) -> Aperture:
    """Box photometry of the stars at ``uv`` (module docstring), vectorized over the stars."""
    h, w = dn.shape
    uv = np.asarray(uv, float).reshape(-1, 2)
    outer = half + 3
    n = len(uv)
    flux = np.full(n, np.nan)
    bg = np.full(n, np.nan)
    iu = np.rint(uv[:, 0]).astype(np.int64) if n else np.zeros(0, np.int64)
    iv = np.rint(uv[:, 1]).astype(np.int64) if n else np.zeros(0, np.int64)
    inside = (iu - outer >= 0) & (iv - outer >= 0) & (iu + outer < w) & (iv + outer < h)
    k = np.flatnonzero(inside)
    if len(k):
        d = np.arange(-outer, outer + 1)
        rows = iv[k, None, None] + d[None, :, None]
        cols = iu[k, None, None] + d[None, None, :]
        stamps = dn[rows, cols].astype(np.float64)  # (m, 2 outer + 1, 2 outer + 1)
        cheb = np.maximum(np.abs(d)[:, None], np.abs(d)[None, :])
        box = cheb <= half
        ring = cheb > half + 1
        b = np.median(stamps[:, ring], axis=1)
        flux[k] = np.sum(stamps[:, box], axis=1) - b * box.sum()
        bg[k] = b
    n_box = (2 * half + 1) ** 2
    n_ring = (2 * outer + 1) ** 2 - (2 * half + 3) ** 2
    err = np.full(n, noise_dn * math.sqrt(n_box + math.pi / 2.0 * n_box**2 / n_ring))
    err[~inside] = np.nan
    return Aperture(flux, err, bg, half)


def box_fraction(
    sigma_px: float, half: int, halo_fraction: float = 0.0, halo_sigma_px: float = 0.0
) -> float:
    """The share of a star's light inside its box (the aperture correction): a round gaussian
    core of ``sigma_px`` plus a halo, centred on the box's centre pixel, integrated over the
    box's ``(2 half + 1)^2`` pixels, ``erf((half + 1/2) / (sqrt 2 s))^2`` for each gaussian.

    >>> round(box_fraction(0.6, 2), 6), round(box_fraction(0.5, 2, 0.3, 1.4), 3)
    (0.999938, 0.957)
    """

    def share(s: float) -> float:
        return math.erf((half + 0.5) / (math.sqrt(2.0) * s)) ** 2

    core = share(sigma_px)
    if halo_fraction <= 0.0:
        return core
    return (1.0 - halo_fraction) * core + halo_fraction * share(halo_sigma_px)
