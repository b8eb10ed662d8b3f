"""The point-spread function from the photo's stars: an elliptical gaussian that widens off axis.

Each clean star (matched, unsaturated, not blended, peak at least ``min_snr`` times the noise)
is fitted in a ``(2 h + 1)^2`` stamp by ``scipy.optimize.least_squares`` with

    I(u, v) = b + A exp(-1/2 d^T C^-1 d),   d = (u - u0, v - v0),
    C = [[s_u^2, rho s_u s_v], [rho s_u s_v, s_v^2]],

sampled at pixel centres. A pixel integrates the optical PSF over its area, which adds the
box's variance ``1/12 px^2`` to each axis (the second moments of a convolution add), so the
optical PSF's covariance is ``C - I / 12``. The total flux of the fitted star is
``2 pi A sqrt(det C)`` (DN).

Across the field the PSF's size grows as ``sigma(rn) = sigma0 (1 + g rn^2)``, ``rn`` the
distance from the principal point over the distance to the farthest corner (the lowest-order
even term of field curvature and off-axis aberrations); ``sigma0`` and ``g`` are a weighted
linear fit to the stars' mean sigmas ``sqrt((l1 + l2) / 2)`` (``l`` the eigenvalues of the
optical covariance). The shape at the centre (major and minor sigma, the major axis's angle
from +u towards +v) is the median of the stars' covariances scaled back to ``rn = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citlalli.errors import ConfigError
from citlalli.startracker.camera import corner_radius_px

#: Half-size of a stamp, px.
STAMP_HALF_PX = 4
#: Fewest clean stars for a PSF (and the growth term needs this many).
MIN_PSF_STARS = 5
MIN_GROWTH_STARS = 15


@dataclass(frozen=True)
class StarShapes:
    """Gaussian fits of stars, one row each (px, DN); ``ok`` marks the fits that converged
    inside their stamp."""

    u: np.ndarray
    v: np.ndarray
    flux_dn: np.ndarray
    flux_err_dn: np.ndarray  # from the background noise alone
    peak_dn: np.ndarray
    background_dn: np.ndarray
    cov: np.ndarray  # (n, 2, 2) optical PSF covariance, px^2 (pixel box removed)
    ok: np.ndarray

    def __len__(self) -> int:
        return len(self.u)

    @property
    def sigma_mean_px(self) -> np.ndarray:
        tr = self.cov[:, 0, 0] + self.cov[:, 1, 1]
        return np.sqrt(np.maximum(tr / 2.0, 1e-6))


@dataclass(frozen=True)
class PsfFit:
    """The fitted PSF (px, deg) with 1-sigma uncertainties and the fit's scatter."""

    sigma_major_px: float
    sigma_minor_px: float
    angle_deg: float
    field_growth: float
    sigma0_err_px: float
    field_growth_err: float
    scatter_px: float  # RMS of the stars' mean sigmas about the field model
    n_stars: int


def fit_stars(
    dn: np.ndarray, uv: np.ndarray, noise_dn: float, half: int = STAMP_HALF_PX
) -> StarShapes:
    """Fit an elliptical gaussian to the stamp around each ``uv`` (see module docstring)."""
    from scipy.optimize import least_squares

    h, w = dn.shape
    n = len(uv)
    out = {k: np.full(n, np.nan) for k in ("u", "v", "f", "fe", "pk", "b")}
    cov = np.full((n, 2, 2), np.nan)
    ok = np.zeros(n, bool)
    yy, xx = np.mgrid[-half : half + 1, -half : half + 1].astype(float)
    for k, (u, v) in enumerate(np.asarray(uv, float)):
        iu, iv = int(round(u)), int(round(v))
        if iu - half < 0 or iv - half < 0 or iu + half >= w or iv + half >= h:
            continue
        st = dn[iv - half : iv + half + 1, iu - half : iu + half + 1].astype(float)
        b0 = float(np.median(np.concatenate([st[0], st[-1], st[:, 0], st[:, -1]])))
        a0 = float(st.max() - b0)
        if a0 <= 0:
            continue
        du0, dv0 = u - iu, v - iv

        def model(p):
            a, x0, y0, ls_u, ls_v, t, b = p
            su, sv, rho = math.exp(ls_u), math.exp(ls_v), math.tanh(t)
            dx, dy = (xx - x0) / su, (yy - y0) / sv
            q = (dx * dx - 2 * rho * dx * dy + dy * dy) / (1 - rho * rho)
            return b + a * np.exp(-0.5 * q)

        p0 = [a0, du0, dv0, 0.0, 0.0, 0.0, b0]
        try:
            res = least_squares(lambda p, st=st: (model(p) - st).ravel(), p0, method="lm")
        except (ValueError, np.linalg.LinAlgError):
            continue
        a, x0, y0, ls_u, ls_v, t, b = res.x
        su, sv, rho = math.exp(ls_u), math.exp(ls_v), math.tanh(t)
        if not (res.success and a > 0 and abs(x0) < 2 and abs(y0) < 2 and 0.3 < su < half
                and 0.3 < sv < half):  # fmt: skip
            continue
        c = np.array([[su * su, rho * su * sv], [rho * su * sv, sv * sv]])
        flux = 2.0 * math.pi * a * su * sv * math.sqrt(1 - rho * rho)
        # The flux's error from the background noise over the PSF's footprint (the star's own
        # shot noise is added where the gain is known, :mod:`.photometry`).
        n_eff = 4.0 * math.pi * su * sv
        out["u"][k], out["v"][k] = iu + x0, iv + y0
        out["f"][k] = flux
        out["fe"][k] = math.sqrt(n_eff) * noise_dn
        out["pk"][k], out["b"][k] = a, b
        cov[k] = c - np.eye(2) / 12.0
        ok[k] = True
    return StarShapes(out["u"], out["v"], out["f"], out["fe"], out["pk"], out["b"], cov, ok)


def radius_norm(u, v, cx: float, cy: float, width: int, height: int) -> np.ndarray:
    """Distance from the principal point over the distance to the farthest image corner
    (:func:`~citlalli.startracker.camera.corner_radius_px`)."""
    r_c = corner_radius_px(cx, cy, width, height)
    return np.hypot(np.asarray(u) - cx, np.asarray(v) - cy) / r_c


def fit_psf(shapes: StarShapes, rn: np.ndarray, snr: np.ndarray, min_snr: float = 20.0) -> PsfFit:
    """The field model of the PSF from star fits (``rn`` their normalized radii, ``snr``
    their peak over the noise)."""
    good = shapes.ok & (snr >= min_snr) & np.all(np.isfinite(shapes.cov), axis=(1, 2))
    good &= np.linalg.det(np.where(np.isfinite(shapes.cov), shapes.cov, 1.0)) > 0
    n = int(good.sum())
    if n < MIN_PSF_STARS:
        raise ConfigError(
            "psf", f"{n} clean stars",
            f"at least {MIN_PSF_STARS} unsaturated, unblended stars at SNR >= {min_snr:g}",
        )  # fmt: skip
    s = shapes.sigma_mean_px[good]
    r2 = np.asarray(rn)[good] ** 2
    # Robust linear fit s = s0 + (s0 g) r2: two passes, the second without > 3-sigma outliers.
    keep = np.ones(n, bool)
    growth, g_err = 0.0, 0.0
    for _ in range(2):
        if n >= MIN_GROWTH_STARS and np.ptp(r2[keep]) > 0.1:
            A = np.stack([np.ones(keep.sum()), r2[keep]], axis=1)
            coef, *_ = np.linalg.lstsq(A, s[keep], rcond=None)
            resid = s - (coef[0] + coef[1] * r2)
            sd = 1.4826 * np.median(np.abs(resid[keep]))
            cov = np.linalg.inv(A.T @ A) * max(sd, 1e-3) ** 2
            s0, growth = float(coef[0]), float(coef[1] / coef[0])
            s0_err = math.sqrt(cov[0, 0])
            g_err = math.sqrt(cov[1, 1]) / s0
        else:
            s0 = float(np.median(s[keep]))
            resid = s - s0
            sd = 1.4826 * np.median(np.abs(resid[keep]))
            s0_err = sd / math.sqrt(keep.sum())
        keep = np.abs(resid) <= 3.0 * max(sd, 1e-3)
    # Covariances scaled back to the centre: C0 = C / (1 + g rn^2)^2.
    f = (1.0 + growth * r2) ** 2
    c0 = np.median(shapes.cov[good] / f[:, None, None], axis=0)
    lam, vec = np.linalg.eigh(c0)
    lam = np.maximum(lam, 1e-4)
    major = vec[:, 1]
    angle = math.degrees(math.atan2(major[1], major[0]))
    angle = (angle + 90.0) % 180.0 - 90.0
    return PsfFit(
        sigma_major_px=float(math.sqrt(lam[1])),
        sigma_minor_px=float(math.sqrt(lam[0])),
        angle_deg=float(angle),
        field_growth=growth,
        sigma0_err_px=float(s0_err),
        field_growth_err=float(g_err),
        scatter_px=float(1.4826 * np.median(np.abs(resid[keep]))),
        n_stars=n,
    )


@dataclass(frozen=True)
class HaloFit:
    """The core's sigma (px) and the halo's share and sigma (px) from the stars' stacked
    profiles, with 1-sigma errors; ``n_stars`` used."""

    core_sigma_px: float
    halo_fraction: float
    halo_sigma_px: float
    halo_fraction_err: float
    halo_sigma_err: float
    n_stars: int


#: Stars for the halo: box flux at this many sigma, and at least this many of them.
HALO_SNR = 15.0
MIN_HALO_STARS = 8
HALO_RADIUS_PX = 6


def fit_halo(dn: list[np.ndarray], stars: list[tuple[np.ndarray, np.ndarray]],
             noise_dn: list[float], core_sigma_px: float) -> HaloFit | None:  # fmt: skip
    """A gaussian core plus a round gaussian halo fitted to the bright stars' profiles.

    Each star's pixels within ``HALO_RADIUS_PX`` of its centroid, less the median of the ring
    beyond, are divided by the star's flux in that box; the model of a pixel at distance ``r``
    is ``(1 - f) g(r, s_c) + f g(r, s_h)`` with ``g(r, s) = exp(-r^2 / (2 (s^2 + 1/12))) /
    (2 pi (s^2 + 1/12))`` (a gaussian sampled at the pixel centre, the pixel's box variance
    added, as in :func:`fit_stars`). ``stars`` are per photo ``(uv, flux_snr)``. ``None`` with
    fewer than ``MIN_HALO_STARS`` stars or no halo the data can tell from zero (``f`` within
    2 sigma of 0)."""
    from scipy.optimize import least_squares

    r2s, vals, errs = [], [], []
    R = HALO_RADIUS_PX
    d = np.arange(-R - 3, R + 4)
    cheb = np.maximum(np.abs(d)[:, None], np.abs(d)[None, :])
    ring = cheb > R + 1
    n = 0
    for img, (uv, snr), noise in zip(dn, stars, noise_dn, strict=True):
        h, w = img.shape
        for (u, v), q in zip(uv, snr, strict=True):
            iu, iv = int(round(u)), int(round(v))
            if q < HALO_SNR or iu - R - 3 < 0 or iv - R - 3 < 0 or iu + R + 3 >= w or (
                    iv + R + 3 >= h):  # fmt: skip
                continue
            st = img[iv - R - 3 : iv + R + 4, iu - R - 3 : iu + R + 4].astype(float)
            st = st - np.median(st[ring])
            yy, xx = np.meshgrid(d + iv - v, d + iu - u, indexing="ij")
            r2 = xx * xx + yy * yy
            inner = r2 <= R * R
            flux = st[inner].sum()
            if flux <= 0:
                continue
            r2s.append(r2[inner])
            vals.append(st[inner] / flux)
            errs.append(np.full(inner.sum(), noise / flux))
            n += 1
    if n < MIN_HALO_STARS:
        return None
    r2 = np.concatenate(r2s)
    y = np.concatenate(vals)
    e = np.concatenate(errs)

    def model(p):
        sc, f, sh = p
        vc, vh = sc * sc + 1.0 / 12.0, sh * sh + 1.0 / 12.0
        return ((1 - f) * np.exp(-r2 / (2 * vc)) / (2 * math.pi * vc)
                + f * np.exp(-r2 / (2 * vh)) / (2 * math.pi * vh))  # fmt: skip

    res = least_squares(lambda p: (model(p) - y) / e, [core_sigma_px, 0.2, 2.0],
                        bounds=([0.1, 0.0, 0.5], [5.0, 0.9, 5.0]), loss="soft_l1")  # fmt: skip
    J = res.jac
    cov = np.linalg.pinv(J.T @ J) * float(np.sum(res.fun**2) / max(len(y) - 3, 1))
    err = np.sqrt(np.maximum(np.diag(cov), 0.0))
    sc, f, sh = res.x
    if f < 2.0 * err[1] or sh <= sc:
        return None
    return HaloFit(float(sc), float(f), float(sh), float(err[1]), float(err[2]), n)
