"""Vignetting, offset, sky and zero point fitted together from the background and the stars.

The lens passes ``V(rn) = 1 + c1 rn^2 + c2 rn^4`` of the light at normalized radius ``rn``
(:func:`.psf.radius_norm`): the even polynomial that fits the cos^4 law and mechanical
vignetting over a star camera's field (Kang & Weiss, "Can we calibrate a camera using an image
of a flat, textureless Lambertian surface?", ECCV 2000; Goldman, "Vignette and exposure
calibration and compensation", IEEE PAMI 32(12), 2010). In ADC counts:

* a background block at ``(u, v)`` of photo ``p``:
  ``B = O + S_p V(rn) (1 + a_p x + b_p y)``, ``x = (u - cx) / r_c``, ``y = (v - cy) / r_c``
  (the sky's level and plane are the exposure's; ``O`` the camera's offset);
* an unblended catalogue star of magnitude ``m`` and colour index ``c`` in photo ``p``:
  ``F = Z t_p 10^(-0.4 (m + k c)) V(rn)`` for its flux ``F`` (DN), the exposure ``t_p``, the
  colour term ``k`` and the zero point ``Z`` (DN/s at ``m = 0``, ``c = 0``): a silicon
  detector's band is not the catalogue's. The fluxes are forced photometry at every catalogue
  star's predicted place, detected or not, and are fitted as fluxes (residuals over their
  errors), so that faint stars enter without the bias of a detection (near its limit the stars
  found are those that noise made brighter) and a negative flux is a measurement like any
  other.

With the background alone ``O`` and ``S_p`` are degenerate (``O + S_p`` and ``S_p c_i`` are
all it measures); the stars measure ``V`` apart from any sky, which separates them. One
``scipy.optimize.least_squares`` fits all parameters with a soft-L1 loss (bright outliers: a
star's wrong colour, a blend); each group's residuals are scaled by its robust RMS, and the
parameters' errors are from the Jacobian at the solution, scaled by the residuals' scatter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citlalli.errors import ConfigError

#: Fewest clean stars for a zero point; a colour term and the vignetting from stars need more.
MIN_ZP_STARS = 5
MIN_COLOUR_STARS = 15
MIN_VIGNETTING_STARS = 20
#: Added in quadrature to each star's photometric error (mag): catalogue and colour scatter.
STAR_FLOOR_MAG = 0.03


@dataclass(frozen=True)
class RadiometryFit:
    """The fitted camera terms (ADC counts, per second) with 1-sigma errors, and the
    exposure terms of each photo."""

    offset_dn: float
    offset_err: float
    vignetting: tuple[float, float]
    vignetting_err: tuple[float, float]
    zero_point_dn_s: float
    zero_point_rel_err: float
    colour_term: float
    colour_term_err: float
    sky_dn: tuple[float, ...]  # S_p, at the principal point, DN in the photo's exposure
    sky_err: tuple[float, ...]
    sky_plane: tuple[tuple[float, float], ...]  # (a_p, b_p) per r_c
    background_rms_rel: float  # blocks about the model, relative to the sky
    star_rms_mag: float  # of the stars measured at 20 sigma
    n_stars: int
    n_blocks: int


def fit_radiometry(
    blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    stars: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    exposures_s: list[float],
    centre: tuple[float, float],
    r_corner: float,
    fit_colour: bool = True,
    fixed: dict | None = None,
) -> RadiometryFit:
    """Fit the model of the module docstring.

    Parameters
    ----------
    blocks
        Per photo: block centres ``u``, ``v`` (px) and levels (DN).
    stars
        Per photo: unblended, unsaturated catalogue stars' ``u``, ``v`` (px), forced flux
        (DN), its error (DN), magnitude and colour index as ``(u, v, flux, flux_err, mag,
        colour)``.
    exposures_s
        Per photo, s.
    centre, r_corner
        Principal point (px) and its distance to the farthest corner (px).
    fixed
        Camera terms held fixed (``offset_dn``, ``vignetting``, ``zero_point_dn_s``,
        ``colour_term``): the exposure terms of a photo the camera was not fitted on.
    """
    from scipy.optimize import least_squares

    fixed = fixed or {}
    cx, cy = centre
    n_p = len(blocks)
    bu = [((b[0] - cx) / r_corner, (b[1] - cy) / r_corner, np.asarray(b[2], float)) for b in blocks]
    n_blocks = sum(len(b[2]) for b in bu)
    st = []
    for p, s in enumerate(stars):
        u, v, f, fe, m, c = (np.asarray(x, float) for x in s)
        ok = np.isfinite(f) & np.isfinite(fe) & (fe > 0) & np.isfinite(m)
        x, y = (u[ok] - cx) / r_corner, (v[ok] - cy) / r_corner
        st.append((exposures_s[p], x * x + y * y, f[ok], m[ok], np.nan_to_num(c[ok]), fe[ok]))
    n_stars = sum(int(np.sum(s[2] > 3 * s[5])) for s in st)  # stars measured at 3 sigma
    if "zero_point_dn_s" not in fixed and n_stars < MIN_ZP_STARS:
        raise ConfigError(
            "zero point", f"{n_stars} clean stars",
            f"at least {MIN_ZP_STARS} unsaturated, unblended matched stars",
        )  # fmt: skip
    fit_colour = fit_colour and "colour_term" not in fixed and n_stars >= MIN_COLOUR_STARS
    vig_from_stars = n_stars >= MIN_VIGNETTING_STARS or "vignetting" in fixed
    if not vig_from_stars:
        raise ConfigError(
            "vignetting", f"{n_stars} clean stars",
            f"at least {MIN_VIGNETTING_STARS} unsaturated, unblended matched stars across the "
            "field (they separate the lens's fall-off from the sky's level)",
        )  # fmt: skip

    names = []
    x0 = []
    if "offset_dn" not in fixed:
        lo = min(float(np.percentile(b[2], 1)) for b in bu)
        names.append("O")
        x0.append(0.5 * lo)
    if "vignetting" not in fixed:
        names += ["c1", "c2"]
        x0 += [-0.3, 0.0]
    if "zero_point_dn_s" not in fixed:
        names.append("lz")
        lz0 = []
        for t, _r2, f, m, _c, fe in st:
            good = f > 10 * fe
            lz0.extend(np.log10(f[good] / t) + 0.4 * m[good])
        x0.append(float(np.median(lz0)) if lz0 else 0.0)  # log10 Z
    if fit_colour:
        names.append("k")
        x0.append(0.0)
    for p in range(n_p):
        names += [f"S{p}", f"a{p}", f"b{p}"]
        x0 += [float(np.median(bu[p][2])) * 0.5, 0.0, 0.0]
    ix = {n: i for i, n in enumerate(names)}

    def get(x, name, default):
        return x[ix[name]] if name in ix else default

    def unpack(x):
        off = get(x, "O", fixed.get("offset_dn"))
        c1, c2 = (x[ix["c1"]], x[ix["c2"]]) if "c1" in ix else fixed["vignetting"]
        lz0 = math.log10(fixed["zero_point_dn_s"]) if "zero_point_dn_s" in fixed else 0.0
        lz = get(x, "lz", lz0)
        k = get(x, "k", fixed.get("colour_term", 0.0))
        return off, c1, c2, lz, k

    scale = {"b": 1.0, "s": 1.0}

    def resid(x):
        off, c1, c2, lz, k = unpack(x)
        out = []
        for p, (bx, by, lev) in enumerate(bu):
            r2 = bx * bx + by * by
            V = 1 + c1 * r2 + c2 * r2 * r2
            S, a, b = x[ix[f"S{p}"]], x[ix[f"a{p}"]], x[ix[f"b{p}"]]
            model = off + S * V * (1 + a * bx + b * by)
            out.append((lev - model) / scale["b"])
        for t, r2, f, m, c, fe in st:
            V = np.maximum(1 + c1 * r2 + c2 * r2 * r2, 1e-3)
            model = 10.0 ** (lz - 0.4 * (m + k * c)) * t * V
            err = np.hypot(fe, STAR_FLOOR_MAG / 1.0857 * model)
            out.append((f - model) / (scale["s"] * err))
        return np.concatenate(out)

    res = None
    for _ in range(3):  # rescale each group by its robust RMS, refit
        res = least_squares(resid, x0, loss="soft_l1", f_scale=3.0, x_scale="jac")
        x0 = res.x
        r = res.fun
        rb, rs = r[:n_blocks], r[n_blocks:]
        scale["b"] *= max(1.4826 * float(np.median(np.abs(rb))), 1e-9)
        if len(rs):
            scale["s"] *= max(1.4826 * float(np.median(np.abs(rs))), 0.2)
    res = least_squares(resid, x0, loss="soft_l1", f_scale=3.0, x_scale="jac")
    J = res.jac
    dof = max(len(res.fun) - len(res.x), 1)
    s2 = float(np.sum(res.fun**2) / dof)
    try:
        cov = np.linalg.pinv(J.T @ J) * max(s2, 1e-12)
    except np.linalg.LinAlgError:
        cov = np.full((len(res.x), len(res.x)), np.nan)
    err = np.sqrt(np.maximum(np.diag(cov), 0.0))

    def e(name, default=0.0):
        return float(err[ix[name]]) if name in ix else default

    off, c1, c2, lz, k = unpack(res.x)
    # Residual figures in physical units.
    brel, smag = [], []
    for p, (bx, by, lev) in enumerate(bu):
        r2 = bx * bx + by * by
        S, a, b = res.x[ix[f"S{p}"]], res.x[ix[f"a{p}"]], res.x[ix[f"b{p}"]]
        brel.append((lev - (off + S * (1 + c1 * r2 + c2 * r2 * r2) * (1 + a * bx + b * by))) / S)
    for t, r2, f, m, c, fe in st:
        V = np.maximum(1 + c1 * r2 + c2 * r2 * r2, 1e-3)
        bright = f > 20 * fe  # the scatter of the stars measured well, in magnitudes
        model = 10.0 ** (lz - 0.4 * (m + k * c)) * t * V
        smag.append(-2.5 * np.log10(f[bright] / model[bright]))
    brel = np.concatenate(brel)
    smag = np.concatenate(smag) if smag else np.zeros(0)
    return RadiometryFit(
        offset_dn=float(off), offset_err=e("O"),
        vignetting=(float(c1), float(c2)), vignetting_err=(e("c1"), e("c2")),
        zero_point_dn_s=float(10.0**lz), zero_point_rel_err=math.log(10.0) * e("lz"),
        colour_term=float(k), colour_term_err=e("k"),
        sky_dn=tuple(float(res.x[ix[f"S{p}"]]) for p in range(n_p)),
        sky_err=tuple(e(f"S{p}") for p in range(n_p)),
        sky_plane=tuple((float(res.x[ix[f"a{p}"]]), float(res.x[ix[f"b{p}"]]))
                        for p in range(n_p)),
        background_rms_rel=float(np.sqrt(np.mean(brel**2))),
        star_rms_mag=float(1.4826 * np.median(np.abs(smag))) if len(smag) else float("nan"),
        n_stars=n_stars, n_blocks=n_blocks,
    )  # fmt: skip
