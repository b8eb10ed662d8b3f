"""The fit's report figure: completeness, PSF across the field, photon transfer, photometry."""

from __future__ import annotations

import numpy as np

from citlalli import palette as P
from citlalli.startracker.camfit.atmosphere import transmission
from citlalli.startracker.camfit.psf import radius_norm


def fit_figure(path, fit) -> None:
    """Four panels of a :class:`~.fit.CameraFit` as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cam, g = fit.camera, fit.geometry.geometry
    fig, axes = plt.subplots(2, 2, figsize=(11, 8), dpi=90)
    d = fit.detection
    ax = axes[0, 0]
    ok = d.counts > 0
    ax.plot(d.bins[ok], d.fraction[ok], "o-", color=P.hex_(P.BLUE))
    ax.axvline(d.mag50, color=P.hex_(P.VERMILION), ls="--", label=f"50 % at {d.mag50:.2f}")
    ax.axvline(cam.render_mag_limit, color=P.hex_(P.GREEN), ls=":",
               label=f"rendered to {cam.render_mag_limit:.2f}")  # fmt: skip
    ax.set_xlabel(f"catalogue magnitude ({cam.magnitude_band})")
    ax.set_ylabel("fraction detected at 5 sigma")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[0, 1]
    p = fit.psf
    for s in fit.shapes:
        good = s.ok
        rn = radius_norm(s.u[good], s.v[good], g.cx, g.cy, g.width, g.height)
        ax.plot(rn**2, s.sigma_mean_px[good], ".", color=P.hex_(P.GREY), ms=4)
    x = np.linspace(0, 1, 50)
    s0 = np.sqrt(p.sigma_major_px * p.sigma_minor_px)
    ax.plot(x, s0 * (1 + p.field_growth * x), "-", color=P.hex_(P.VERMILION),
            label=f"{s0:.3f} (1 + {p.field_growth:.3f} rn^2) px")  # fmt: skip
    ax.set_ylim(0, max(2.0 * s0, 0.5))
    ax.set_xlabel("rn^2 (radius / corner radius, squared)")
    ax.set_ylabel("PSF sigma (px)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1, 0]
    t = fit.transfer
    for b in fit.blocks:
        ax.plot(b.level, b.noise**2, ".", color=P.hex_(P.GREY), ms=3)
    xm = np.linspace(*t.mean_range, 20)
    ax.plot(
        xm,
        t.intercept + t.slope * xm,
        "-",
        color=P.hex_(P.VERMILION),
        label=f"gain {t.gain_e_per_dn:.3f} e-/DN, read {cam.sensor.read_noise_e:.2f} e-",
    )
    ax.set_xlabel("background level (DN)")
    ax.set_ylabel("variance (DN^2)")
    ax.set_title("photon transfer over the background blocks", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1, 1]
    r = fit.radiometry
    c1, c2 = r.vignetting
    K = fit.transfer.gain_e_per_dn
    for m, ap in zip(fit.matched, fit.apertures, strict=True):
        with np.errstate(invalid="ignore"):  # forced photometry measured at 10 sigma
            clean = ~m.field_blended & (ap.flux_dn > 10 * ap.error_dn(K))
        uv = m.field_uv[clean]
        rn = radius_norm(uv[:, 0], uv[:, 1], g.cx, g.cy, g.width, g.height)
        minst = -2.5 * np.log10(ap.flux_dn[clean] / cam.optics.exposure_s)
        # the zero point is above the atmosphere and of the light the PSF draws: the photo's
        # transmission and the boxes' aperture correction put back
        seen = transmission(m.photo.altitude_deg, fit.extinction_mag_per_airmass)
        model = (m.field_mag[clean] + r.colour_term * m.field_colour[clean]
                 - 2.5 * np.log10(r.zero_point_dn_s * seen * fit.aperture_correction))  # fmt: skip
        ax.plot(rn**2, minst - model, ".", color=P.hex_(P.BLUE), ms=4)
    ax.plot(x, -2.5 * np.log10(1 + c1 * x + c2 * x * x), "-", color=P.hex_(P.VERMILION),
            label="vignetting -2.5 log10 V")  # fmt: skip
    ax.invert_yaxis()
    ax.set_xlabel("rn^2")
    ax.set_ylabel("instrument - catalogue magnitude (mag)")
    ax.set_title(f"stars at 20 sigma: {r.star_rms_mag:.3f} mag RMS about the model",
                 fontsize=10)  # fmt: skip
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.suptitle(f"{cam.name}: {len(fit.photos)} photo(s)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
