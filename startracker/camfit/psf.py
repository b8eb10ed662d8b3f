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

The PSF the camera renders, a core and a round halo (:func:`fit_halo`), is fitted to the bright
stars' pixels through the renderer's own pixel integrals, each star's position free (Anderson
& King, PASP 112, 1360, 2000): an undersampled star's gaussian fit above, or a profile stacked
at its centroid, blurs a core sharper than a pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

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
    """The PSF as the renderer draws it, fitted to the stars' pixels: an elliptical core
    (sigmas at the principal point, px, its major axis's angle from +u towards +v, deg; the
    growth off axis is :class:`PsfFit`'s) and a round halo's share and sigma (px), with 1-sigma
    errors, the fit's reduced chi-square and the stars used. ``core_sigma_px`` is the core's
    geometric-mean sigma."""

    core_sigma_px: float
    halo_fraction: float
    halo_sigma_px: float
    halo_fraction_err: float
    halo_sigma_err: float
    n_stars: int
    core_major_px: float = 0.0
    core_minor_px: float = 0.0
    core_angle_deg: float = 0.0
    core_sigma_err: float = 0.0
    chi2_reduced: float = 1.0
    #: The stars fitted: photo index, fitted position (px) and total flux of the model (DN).
    star_photo: np.ndarray = field(default_factory=lambda: np.zeros(0, np.intp))
    star_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    star_flux_dn: np.ndarray = field(default_factory=lambda: np.zeros(0))


#: Stars for the profile fit: box flux at this many sigma, and at least this many of them.
HALO_SNR = 10.0
MIN_HALO_STARS = 8
#: Half-size of a star's stamp in the profile fit (px); the halo's sigma is at most a third of
#: it, so that the stamp holds the halo out to 3 sigma (a wider one is a pedestal the stars'
#: backgrounds take up as well: their fluxes and it are then not measured).
HALO_RADIUS_PX = 6
#: The renderer's smallest sigma (:class:`~citlalli.startracker.sensor.PsfShape`, px).
MIN_SIGMA_PX = 0.1


def _core_ellipse(l11: float, l22: float, l21: float) -> tuple[float, float, float]:
    """Major and minor sigma (px, at least ``MIN_SIGMA_PX``) and the major axis's angle (rad)
    of the covariance ``L L^T``, ``L = [[l11, 0], [l21, l22]]``."""
    c = np.array([[l11 * l11, l11 * l21], [l11 * l21, l21 * l21 + l22 * l22]])
    lam, vec = np.linalg.eigh(c)
    major = vec[:, 1]
    return (max(math.sqrt(max(lam[1], 0.0)), MIN_SIGMA_PX),
            max(math.sqrt(max(lam[0], 0.0)), MIN_SIGMA_PX),
            math.atan2(major[1], major[0]))  # fmt: skip


def fit_halo(
    dn: list[np.ndarray],
    stars: list[tuple[np.ndarray, np.ndarray]],
    noise_dn: list[float],
    psf: PsfFit,
    gain_e_per_dn: float,
    centre_px: tuple[float, float],
    r_corner_px: float,
) -> HaloFit | None:
    """The core and halo of the PSF, fitted to the stars' pixels through the renderer's own
    pixel integrals.

    Each clean star with a box flux at ``HALO_SNR`` sigma or more (``stars`` per photo:
    ``(uv, flux_snr)``) is a ``(2 R + 1)^2`` stamp, ``R = HALO_RADIUS_PX``, modelled as

        ``b + F [(1 - f) E_core(u0, v0) + f E_halo(u0, v0)]``

    with ``E_core`` the pixel integral of the elliptical core, its covariance ``L L^T`` at
    the principal point grown by ``(1 + g rn^2)`` (``g`` from ``psf``), and ``E_halo`` that of a
    round gaussian of sigma ``s_h``: :func:`~citlalli.startracker.detector.add_stamps_elliptical`
    and :func:`~citlalli.startracker.detector.add_stamps`, the renderer's loops, so the PSF
    fitted is the PSF drawn. Each star's position ``(u0, v0)``, flux ``F`` and background ``b``
    are free; the core's three terms, ``f`` and ``s_h`` are shared. All are fitted together
    (``scipy.optimize.least_squares``, the Jacobian's sparsity given), each pixel weighted by
    its noise ``sqrt(noise^2 + (model - b) / K)`` (DN), soft-L1 against a neighbour's pixels.

    Why not a profile stacked at the detected centroids: a star of sigma < 1 px is undersampled
    and its centroid is pulled towards the pixel's centre by up to a few tenths of a pixel
    (the pixel-phase error; Anderson & King, "Toward high-precision astrometry with WFPC2. I.
    Deriving an accurate point-spread function", PASP 112, 1360, 2000, who fit an undersampled
    PSF as its pixel integral with each star's position free). Stacked at those centroids, a
    sharp core is blurred and the halo's share and width come out wrong; on the ESA frames the
    stacked fit gave a 0.49 px core with 33 % of the light at 1.4 px, the forward fit a core
    of 0.1 x 0.3 px with 75 % at 0.77 px, which puts a faint star's second pixel where the
    photos have it (``docs/camera-twin.md``).

    ``None`` with fewer than ``MIN_HALO_STARS`` stars or no halo the data can tell from zero
    (``f`` within 2 sigma of 0, or a halo no wider than the core): the single gaussian of
    :func:`fit_psf` is the PSF then."""
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix

    from citlalli.startracker.detector import add_stamps, add_stamps_elliptical

    R = HALO_RADIUS_PX
    S = 2 * R + 1
    stamps, x_star, origin, noise, which = [], [], [], [], []
    d = np.arange(-R, R + 1)
    edge = np.maximum(np.abs(d)[:, None], np.abs(d)[None, :]) == R
    for p, (img, (uv, snr), sig) in enumerate(zip(dn, stars, noise_dn, strict=True)):
        h, w = img.shape
        for (u, v), q in zip(uv, snr, strict=True):
            iu, iv = int(round(u)), int(round(v))
            if not q >= HALO_SNR or iu - R < 0 or iv - R < 0 or iu + R >= w or iv + R >= h:
                continue
            st = img[iv - R : iv + R + 1, iu - R : iu + R + 1].astype(np.float64)
            b0 = float(np.median(st[edge]))
            f0 = float(st.sum() - b0 * st.size)
            if f0 <= 0:
                continue
            stamps.append(st)
            x_star.append((u - iu, v - iv, f0, b0))
            origin.append((iu - R, iv - R))
            noise.append(sig)
            which.append(p)
    n = len(stamps)
    if n < MIN_HALO_STARS:
        return None
    data = np.stack(stamps)
    noise2 = np.asarray(noise)[:, None, None] ** 2
    org = np.asarray(origin, np.float64)
    cx, cy = centre_px
    box = np.array([[0, S, 0, S]], np.int64)
    track = np.zeros((1, 1, 2))
    one = np.ones(1)

    def unpack(x):
        major, minor, ang = _core_ellipse(math.exp(x[0]), math.exp(x[1]), x[2])
        return major, minor, ang, x[3], math.exp(x[4]), x[5:].reshape(n, 4)

    def model(x):
        major, minor, ang, f, sh, per = unpack(x)
        out = np.zeros((n, S, S))
        for k in range(n):
            du, dv, flux, _ = per[k]
            track[0, 0, 0], track[0, 0, 1] = R + du, R + dv
            add_stamps_elliptical(out[k], track, one * (flux * (1.0 - f)), box, major, minor,
                                  ang, psf.field_growth, cx - org[k, 0], cy - org[k, 1],
                                  r_corner_px)  # fmt: skip
            add_stamps(out[k], track, one * (flux * f), sh, box)
        return out, per[:, 3][:, None, None]

    def residuals(x):
        star, b = model(x)
        var = noise2 + np.maximum(star, 0.0) / gain_e_per_dn
        return ((star + b - data) / np.sqrt(var)).ravel()

    s0 = max(math.sqrt(psf.sigma_major_px * psf.sigma_minor_px), 0.3)
    x0 = np.concatenate([[math.log(0.8 * s0), math.log(0.8 * s0), 0.0, 0.3,
                          math.log(2.0 * s0)], np.asarray(x_star).ravel()])  # fmt: skip
    inf = np.inf
    lo = np.concatenate([[math.log(0.02), math.log(0.02), -5.0, 0.0, math.log(MIN_SIGMA_PX)],
                         np.tile([-1.5, -1.5, 0.0, -inf], n)])  # fmt: skip
    hi = np.concatenate([[math.log(5.0), math.log(5.0), 5.0, 0.95, math.log(R / 3.0)],
                         np.tile([1.5, 1.5, inf, inf], n)])  # fmt: skip
    x0 = np.clip(x0, lo + 1e-6, np.where(np.isfinite(hi), hi - 1e-6, hi))
    npx = S * S
    sparsity = lil_matrix((n * npx, 5 + 4 * n), dtype=np.int8)
    for k in range(n):
        sparsity[k * npx : (k + 1) * npx, :5] = 1
        sparsity[k * npx : (k + 1) * npx, 5 + 4 * k : 9 + 4 * k] = 1
    res = least_squares(residuals, x0, jac_sparsity=sparsity, bounds=(lo, hi), x_scale="jac",
                        loss="soft_l1", f_scale=3.0)  # fmt: skip
    dof = max(len(res.fun) - len(x0), 1)
    chi2 = float(np.sum(res.fun**2) / dof)
    J = res.jac.toarray() if hasattr(res.jac, "toarray") else np.asarray(res.jac)
    cov = np.linalg.pinv(J.T @ J) * max(chi2, 1.0)
    err = np.sqrt(np.maximum(np.diag(cov)[:5], 0.0))
    major, minor, ang, f, sh, per = unpack(res.x)
    core = math.sqrt(major * minor)
    # the core's geometric-mean sigma: d ln(core) = (d ln l11 + d ln l22) / 2 near round
    core_err = core * 0.5 * math.sqrt(max(cov[0, 0] + cov[1, 1] + 2 * cov[0, 1], 0.0))
    if f < 2.0 * err[3] or sh <= major:
        return None
    angle = (math.degrees(ang) + 90.0) % 180.0 - 90.0
    return HaloFit(
        core_sigma_px=core, halo_fraction=float(f), halo_sigma_px=float(sh),
        halo_fraction_err=float(err[3]), halo_sigma_err=float(sh * err[4]), n_stars=n,
        core_major_px=major, core_minor_px=minor, core_angle_deg=float(angle),
        core_sigma_err=float(core_err), chi2_reduced=chi2,
        star_photo=np.asarray(which, np.intp), star_uv=org + R + per[:, :2],
        star_flux_dn=per[:, 2].copy(),
    )  # fmt: skip
