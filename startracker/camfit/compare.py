"""A photo against its camera's twin: the same sky rendered by the fitted camera.

The photo is solved with the camera's own lens (attitude only refitted to its matched stars);
its sky level and plane are fitted with the camera's offset, vignetting and zero point held
(:func:`.radiometry.fit_radiometry` with ``fixed``), so the twin's vignetting is the camera
file's, never the photo's. The twin is rendered at that attitude with fresh noise and passed
through the camera's file format (:func:`citlalli.startracker.imagefile.encode_frame`), then
both are measured the same way:

* ``spots``: spots at 5 sigma (:func:`.stars.detect`);
* the flux ratio of the stars both detect (matched to one catalogue star, clean: unsaturated
  and unblended), both in the same boxes (:mod:`.photometry`): its median and its robust
  scatter ``1.4826 MAD / median``, beside the scatter photon and read noise explain,
  ``median_k sqrt(var_real / F_real^2 + var_twin / F_twin^2)`` with ``var`` the box's
  variance (:meth:`.photometry.Aperture.error_dn`);
* the background's shape: each frame's block levels over their median; the RMS of their
  difference, and the radial profile (mean over rings of ``rn``);
* the noise: the median of the blocks' noise (1.4826 MAD, DN), and the residuals' histogram;
* whether the built-in solver solves each (told the FOV to 5 %).

A photo taken from the ground with a known altitude gets its atmosphere's extinction on the
twin's stars (:mod:`.atmosphere`): the camera's zero point is the one above the atmosphere.
Given the site, the altitude is the solved boresight's (:func:`.atmosphere.site_vertical_i`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from citlalli import palette as P
from citlalli.errors import ConfigError
from citlalli.rotations import quat_to_matrix
from citlalli.startracker.camfit.atmosphere import (
    DEFAULT_EXTINCTION_MAG_PER_AIRMASS,
    altitude_deg,
    site_vertical_i,
    transmission,
)
from citlalli.startracker.camfit.background import block_statistics
from citlalli.startracker.camfit.geometry import fit_geometry
from citlalli.startracker.camfit.photo import Photo, photo_from_array
from citlalli.startracker.camfit.photometry import aperture_half, aperture_photometry
from citlalli.startracker.camfit.psf import radius_norm
from citlalli.startracker.camfit.radiometry import fit_radiometry
from citlalli.startracker.camfit.stars import MatchedStars, detect, match_catalog
from citlalli.startracker.sensor import StarCameraConfig

RADIAL_BINS = 10


@dataclass(frozen=True)
class Comparison:
    """The figures of a photo against its twin (see the module docstring)."""

    photo: str
    spots_real: int
    spots_twin: int
    spots_ratio: float
    flux_ratio_median: float
    flux_ratio_scatter: float
    flux_ratio_scatter_expected: float
    flux_scatter_over_expected: float
    flux_stars: int
    background_shape_rms: float
    noise_real_dn: float
    noise_twin_dn: float
    noise_ratio: float
    solved_real: bool
    solved_twin: bool
    radial_rn: list[float]
    radial_real: list[float]
    radial_twin: list[float]
    sky_e_per_px_s: float
    sky_gradient: tuple[float, float]
    ra_deg: float
    dec_deg: float
    roll_deg: float
    #: The boresight's altitude the twin's atmosphere is for (deg; -1: none, a photo in orbit).
    altitude_deg: float = -1.0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Twin:
    """The twin frame as its file holds it, the photo's own figures and the comparison."""

    image: np.ndarray  # as the camera's file holds it (uint8/uint16, mono or RGB)
    frame_dn: np.ndarray  # the rendered frame (ADC counts), before the file
    photo: Photo  # the twin as a Photo (ADC counts)
    comparison: Comparison
    real_resid: np.ndarray
    twin_resid: np.ndarray


def exposure_terms(camera: StarCameraConfig, blocks) -> tuple[float, tuple]:
    """The photo's sky at the principal point (e-/px/s) and its plane (per px), with the
    camera's offset and vignetting held."""
    g = camera.geometry()
    r_c = camera.corner_radius_px()
    o, s = camera.optics, camera.sensor
    t = o.exposure_s
    K = s.gain_e_per_dn
    fixed = {
        "offset_dn": s.black_level_dn + s.dark_current_e_per_s * t / K,
        "vignetting": o.vignetting[:2],
        "zero_point_dn_s": 1.0,  # no stars: the zero point plays no part
        "colour_term": s.colour_term,
    }
    rad = fit_radiometry([(blocks.u, blocks.v, blocks.level)], [], [t], (g.cx, g.cy), r_c,
                         fixed=fixed)  # fmt: skip
    a, b = rad.sky_plane[0]
    return max(rad.sky_dn[0], 0.0) * K / t, (a / r_c, b / r_c)


def compare(
    photo: Photo,
    camera: StarCameraConfig,
    catalog,
    solver,
    seed: int = 0,
    fov_deg: float | None = None,
    extinction_mag_per_airmass: float = DEFAULT_EXTINCTION_MAG_PER_AIRMASS,
    site: tuple[float, float] | None = None,
) -> Twin:
    """Render the twin of ``photo`` with ``camera`` and compare (module docstring). A photo
    with an ``altitude_deg`` has its atmosphere's extinction put back on the twin's stars (the
    camera's zero point is above the atmosphere: :mod:`.atmosphere`); with a ``site``
    (latitude, longitude, deg) and the photo's ``epoch_utc``, the altitude is the solved
    boresight's."""
    from citlalli.startracker.camfit.stars import solve_photo
    from citlalli.startracker.imagefile import encode_frame
    from citlalli.startracker.render import StarRenderer

    g = camera.geometry()
    fov = fov_deg if fov_deg is not None else g.fov_deg
    sol = solve_photo(photo, solver, fov)
    cents = detect(photo, psf_sigma_px=camera.optics.psf_sigma_px)
    # matched at the solve's own pinhole, then the attitude refitted through the camera's lens
    m = match_catalog(photo, catalog, sol.q_ic, sol.geometry, cents, refit=False)
    att = fit_geometry([m.uv], [m.u_i], [m.q_ic], g, terms=())
    m = match_catalog(photo, catalog, att.q_ic[0], g, cents, refit=False)
    q_ic = fit_geometry([m.uv], [m.u_i], [m.q_ic], g, terms=()).q_ic[0]
    radius = np.clip(2.0 + 1.5 * np.sqrt(np.maximum(cents.area_px, 1.0)), 4.0, 40.0)
    blocks_real = block_statistics(photo.dn, cents.uv, radii_px=radius)
    sky, grad = exposure_terms(camera, blocks_real)
    from dataclasses import replace

    optics = replace(camera.optics, sky_e_per_px_s=sky, sky_gradient=grad)
    alt = photo.altitude_deg
    if site is not None:
        if photo.epoch_utc is None:
            raise ConfigError("photo", photo.name, "a photo with its time (epoch_utc) when a "
                              "site is given")  # fmt: skip
        up_i = site_vertical_i(site[0], site[1], photo.epoch_utc)
        alt = float(np.clip(altitude_deg(quat_to_matrix(q_ic)[:, 2], up_i), 0.0, 90.0))
    atm = transmission(alt, extinction_mag_per_airmass)
    if atm != 1.0:
        zp = camera.optics.zero_point_e_per_s or camera.electrons(0.0) / camera.optics.exposure_s
        optics = replace(optics, zero_point_e_per_s=zp * atm)
    cam = replace(camera, optics=optics)
    renderer = StarRenderer(cam, catalog, np.random.default_rng(seed))
    frame = renderer.render(q_ic, noise=True)
    file_image = encode_frame(np.asarray(frame.image), cam.file)
    twin = photo_from_array(file_image, name=f"twin of {photo.name}",
                            jpeg_quality=cam.file.jpeg_quality)  # fmt: skip
    # The same measurements on both.
    tc = detect(twin, psf_sigma_px=camera.optics.psf_sigma_px)
    radius_t = np.clip(2.0 + 1.5 * np.sqrt(np.maximum(tc.area_px, 1.0)), 4.0, 40.0)
    blocks_twin = block_statistics(twin.dn, tc.uv, radii_px=radius_t)
    mt = match_catalog(twin, catalog, q_ic, g, tc, refit=False)
    flux = _flux_ratio(m, mt, blocks_real, blocks_twin, camera)
    shape_rms, rn, prof_r, prof_t = _background_shape(blocks_real, blocks_twin, camera)
    n_r = float(np.median(blocks_real.noise))
    n_t = float(np.median(blocks_twin.noise))
    solved_t = solver.solve_image(twin.dn, fov_deg=fov).ok
    from citlalli.startracker.camera import pointing_from_q_ic

    ra, dec, roll = pointing_from_q_ic(q_ic)
    cmp = Comparison(
        photo=photo.name, spots_real=len(cents), spots_twin=len(tc),
        spots_ratio=len(tc) / max(len(cents), 1), **flux,
        background_shape_rms=shape_rms, noise_real_dn=n_r, noise_twin_dn=n_t,
        noise_ratio=n_t / n_r, solved_real=True, solved_twin=bool(solved_t),
        radial_rn=rn, radial_real=prof_r, radial_twin=prof_t, sky_e_per_px_s=sky,
        sky_gradient=grad, ra_deg=ra, dec_deg=dec, roll_deg=roll,
        altitude_deg=-1.0 if alt is None else alt,
    )  # fmt: skip
    return Twin(
        file_image, np.asarray(frame.image), twin, cmp, blocks_real.resid, blocks_twin.resid
    )


def _flux_ratio(m: MatchedStars, mt: MatchedStars, br, bt, camera) -> dict:
    K = camera.sensor.gain_e_per_dn
    common, ir, it = np.intersect1d(m.star_id, mt.star_id, return_indices=True)
    clean = ~m.saturated[ir] & ~m.blended[ir] & ~mt.saturated[it] & ~mt.blended[it]
    ir, it = ir[clean], it[clean]
    psf = camera.optics.psf  # boxes sized to the PSF's second moment, as the fit's
    width = psf.sigma_rms_px * max(1.0, 1.0 + psf.field_growth) if psf else None
    half = aperture_half(width or camera.optics.psf_sigma_px)
    sr = aperture_photometry(m.photo.dn, m.uv[ir], half, float(np.median(br.noise)))
    st = aperture_photometry(mt.photo.dn, mt.uv[it], half, float(np.median(bt.noise)))
    with np.errstate(invalid="ignore"):
        ok = (sr.flux_dn > 0) & (st.flux_dn > 0)
    nan = float("nan")
    if ok.sum() < 3:
        return dict(flux_ratio_median=nan, flux_ratio_scatter=nan,
                    flux_ratio_scatter_expected=nan, flux_scatter_over_expected=nan,
                    flux_stars=int(ok.sum()))  # fmt: skip
    fr, ft = sr.flux_dn[ok], st.flux_dn[ok]
    ratio = fr / ft
    med = float(np.median(ratio))
    scatter = float(1.4826 * np.median(np.abs(ratio - med)) / med)
    var_r = sr.error_dn(K)[ok] ** 2
    var_t = st.error_dn(K)[ok] ** 2
    expected = float(np.median(np.sqrt(var_r / fr**2 + var_t / ft**2)))
    return dict(
        flux_ratio_median=med,
        flux_ratio_scatter=scatter,
        flux_ratio_scatter_expected=expected,
        flux_scatter_over_expected=scatter / expected,
        flux_stars=int(ok.sum()),
    )


def _background_shape(br, bt, camera):
    g = camera.geometry()
    # the blocks both frames kept
    key_r = {(float(u), float(v)): k for k, (u, v) in enumerate(zip(br.u, br.v, strict=True))}
    pairs = [(key_r[(float(u), float(v))], j) for j, (u, v) in enumerate(zip(bt.u, bt.v,
             strict=True)) if (float(u), float(v)) in key_r]  # fmt: skip
    ir = np.array([p[0] for p in pairs])
    it = np.array([p[1] for p in pairs])
    lr = br.level[ir] / np.median(br.level[ir])
    lt = bt.level[it] / np.median(bt.level[it])
    rms = float(np.sqrt(np.mean((lr - lt) ** 2)))
    rn = radius_norm(br.u[ir], br.v[ir], g.cx, g.cy, camera.width, camera.height)
    edges = np.linspace(0.0, 1.0, RADIAL_BINS + 1)
    k = np.clip(np.digitize(rn, edges) - 1, 0, RADIAL_BINS - 1)
    centres, pr, pt = [], [], []
    for b in range(RADIAL_BINS):
        s = k == b
        if s.any():
            centres.append(float((edges[b] + edges[b + 1]) / 2))
            pr.append(float(lr[s].mean()))
            pt.append(float(lt[s].mean()))
    return rms, centres, pr, pt


def comparison_figure(path, photo: Photo, twin: Twin) -> None:
    """Real | twin | difference side by side with the figures, the background's radial
    profile and the noise histograms (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = twin.comparison
    real, tw = photo.dn, twin.photo.dn
    lo, hi = np.percentile(real, [1.0, 99.7])
    fig = plt.figure(figsize=(15, 12.5), dpi=90)
    gs = fig.add_gridspec(3, 3, height_ratios=[1.0, 1.0, 0.8])
    # a crop around the brightest unsaturated spot of the real frame, 4x the pixels
    h, w = real.shape
    ch, cw = min(h, 96), min(w, 128)
    smooth = real - np.median(real)
    iv, iu = np.unravel_index(
        np.argmax(np.where(real < photo.saturation_dn, smooth, 0)), real.shape
    )
    v0 = int(np.clip(iv - ch // 2, 0, h - ch))
    u0 = int(np.clip(iu - cw // 2, 0, w - cw))
    crop = (slice(v0, v0 + ch), slice(u0, u0 + cw))
    clo, chi = np.percentile(real[crop], [1.0, 99.9])
    for row, (sl, vmin, vmax, note) in enumerate([
        ((slice(None), slice(None)), lo, hi, ""),
        (crop, clo, chi, f" (u {u0}-{u0 + cw}, v {v0}-{v0 + ch})"),
    ]):  # fmt: skip
        for k, (img, title) in enumerate(
            [(real, "real"), (tw, "twin"), (real - tw, "real - twin")]
        ):
            ax = fig.add_subplot(gs[row, k])
            part = img[sl]
            if k < 2:
                ax.imshow(part, cmap="gray", vmin=vmin, vmax=vmax, interpolation="nearest")
            else:
                d = float(np.percentile(np.abs(part), 99.0))
                ax.imshow(part, cmap="RdBu_r", vmin=-d, vmax=d, interpolation="nearest")
            if row == 0 and k < 2:
                title += f": {c.spots_real if k == 0 else c.spots_twin} spots at 5 sigma"
            elif k == 2:
                title += " (DN)"
            ax.set_title(title + note, fontsize=10)
            ax.set_xticks([])
            ax.set_yticks([])
    ax = fig.add_subplot(gs[2, 0])
    ax.plot(c.radial_rn, c.radial_real, "o-", color=P.hex_(P.BLUE), label="real")
    ax.plot(c.radial_rn, c.radial_twin, "s--", color=P.hex_(P.VERMILION), label="twin")
    ax.set_xlabel("radius / corner radius")
    ax.set_ylabel("background / median")
    ax.set_title(f"background: shape differs by {100 * c.background_shape_rms:.1f} % RMS",
                 fontsize=10)  # fmt: skip
    ax.legend(fontsize=9)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(gs[2, 1])
    rr = twin.real_resid[np.isfinite(twin.real_resid)]
    rt = twin.twin_resid[np.isfinite(twin.twin_resid)]
    lim = 6.0 * max(c.noise_real_dn, 1e-3)
    bins = np.linspace(-lim, lim, 61)
    ax.hist(rr, bins=bins, histtype="step", density=True, color=P.hex_(P.BLUE), label="real")
    ax.hist(rt, bins=bins, histtype="step", density=True, color=P.hex_(P.VERMILION), label="twin")
    ax.set_yscale("log")
    ax.set_xlabel("background residual (DN)")
    ax.set_title(f"noise {c.noise_real_dn:.2f} / {c.noise_twin_dn:.2f} DN "
                 f"(ratio {c.noise_ratio:.3f})", fontsize=10)  # fmt: skip
    ax.legend(fontsize=9)
    ax = fig.add_subplot(gs[2, 2])
    ax.axis("off")
    lines = [
        f"photo: {photo.name}",
        f"pointing: RA {c.ra_deg:.3f}  Dec {c.dec_deg:.3f}  roll {c.roll_deg:.2f} deg",
        f"spots at 5 sigma: real {c.spots_real}, twin {c.spots_twin} (ratio {c.spots_ratio:.2f})",
        f"flux ratio real/twin ({c.flux_stars} stars): median {c.flux_ratio_median:.3f}",
        f"   scatter {100 * c.flux_ratio_scatter:.1f} % "
        f"(noise explains {100 * c.flux_ratio_scatter_expected:.1f} %: "
        f"{c.flux_scatter_over_expected:.2f}x)",
        f"background shape: {100 * c.background_shape_rms:.2f} % RMS",
        f"noise: {c.noise_ratio:.3f} of the real",
        f"solved by the built-in tracker: real {c.solved_real}, twin {c.solved_twin}",
        f"sky {c.sky_e_per_px_s:.1f} e-/px/s, plane ({c.sky_gradient[0]:.2e}, "
        f"{c.sky_gradient[1]:.2e}) /px",
    ]
    ax.text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
