"""The characterization's figures (PNG, matplotlib's Agg backend, citlalli's palette).

* :func:`sky_map`: the boresights of the sky-coverage draws on an equal-area Mollweide map of
  RA / Dec (RA increasing to the left, as the sky is seen from inside), coloured by the outcome
  per tracker, and a map of the number of detectable stars.
* :func:`error_vs_rate`: the 1-sigma cross-boresight and roll errors against rate, per axis and
  tracker, with their intervals.
* :func:`reacquisition_cdf`: the empirical CDF of the time from loss to fix.
* :func:`handoff_timeline`: one flight's mode, validity and estimator error against time.
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.palette import GREY, SERIES, VERMILION, hex_


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _lon(ra_deg) -> np.ndarray:
    """RA (deg) to Mollweide longitude (rad), RA increasing to the left."""
    ra = np.mod(np.asarray(ra_deg, float) + 180.0, 360.0) - 180.0
    return -np.radians(ra)


def sky_map(path: str, sky: dict[str, list]) -> None:
    """``sky``: tracker name -> its :class:`~.sky.SkyDraw` list (the same attitudes)."""
    plt = _plt()
    names = list(sky)
    fig = plt.figure(figsize=(7.0, 3.2 * (len(names) + 1)))
    for k, name in enumerate(names):
        ax = fig.add_subplot(len(names) + 1, 1, k + 1, projection="mollweide")
        d = sky[name]
        ra = np.array([x.ra_deg for x in d])
        dec = np.radians([x.dec_deg for x in d])
        ok = np.array([x.ok for x in d], bool)
        false = np.array([x.false for x in d], bool)
        ax.scatter(_lon(ra[ok]), dec[ok], s=4, color=hex_(SERIES[2]), label="solved")
        ax.scatter(_lon(ra[~ok & ~false]), dec[~ok & ~false], s=14, marker="x",
                   color=hex_(VERMILION), label="no attitude")  # fmt: skip
        ax.scatter(_lon(ra[false]), dec[false], s=18, marker="D", color="black", label="false")
        ax.set_title(f"{name}: lost in space, {ok.sum()} / {len(d)} solved", fontsize=9)
        ax.set_xticklabels([])
        ax.grid(True, color=hex_(GREY), lw=0.3)
        ax.legend(loc="lower right", fontsize=6, markerscale=1.5)
    ax = fig.add_subplot(len(names) + 1, 1, len(names) + 1, projection="mollweide")
    d = sky[names[0]]
    sc = ax.scatter(
        _lon([x.ra_deg for x in d]), np.radians([x.dec_deg for x in d]), s=6,
        c=[x.n_detectable for x in d], cmap="viridis",
    )  # fmt: skip
    fig.colorbar(sc, ax=ax, shrink=0.7, label="detectable stars")
    ax.set_title("detectable catalogue stars per field", fontsize=9)
    ax.set_xticklabels([])
    ax.grid(True, color=hex_(GREY), lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def error_vs_rate(path: str, points: dict[str, list[dict]]) -> None:
    """``points``: tracker -> its ``accuracy_vs_rate`` rows."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.4), sharey=True)
    for ax, axis in zip(axes, ("cross", "boresight"), strict=True):
        for k, (name, rows) in enumerate(points.items()):
            rows = [r for r in rows if r["axis"] == axis and r["cross_arcsec"] is not None]
            if not rows:
                continue
            x = np.array([r["rate_deg_s"] for r in rows])
            for key, style in (("cross", "-o"), ("roll", "--s")):
                y = np.array([r[f"{key}_arcsec"] for r in rows], float)
                ci = np.array([r[f"{key}_arcsec_ci"] for r in rows], float)
                ax.errorbar(x, y, yerr=[y - ci[:, 0], ci[:, 1] - y], fmt=style, ms=3,
                            color=hex_(SERIES[k % len(SERIES)]), label=f"{name} {key}")  # fmt: skip
        ax.set_xlabel(f"rate about the {'camera x axis' if axis == 'cross' else 'boresight'}, "
                      "deg/s")  # fmt: skip
        ax.set_yscale("log")
        ax.grid(True, color=hex_(GREY), lw=0.3)
    axes[0].set_ylabel("1-sigma error in tracking, arcsec")
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def reacquisition_cdf(path: str, cases: dict[str, list[dict]]) -> None:
    """``cases``: tracker -> its handoff cases (dicts with ``cause`` and ``fix_s``)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for k, (name, hs) in enumerate(cases.items()):
        t = np.sort([h["fix_s"] for h in hs if h["fix_s"] is not None])
        if len(t):
            colour = hex_(SERIES[k % len(SERIES)])
            label = f"{name} (n = {len(hs)})"
            ax.step(t, np.arange(1, len(t) + 1) / len(hs), where="post", color=colour, label=label)
    ax.set_xlabel("time from loss of track to fix, s")
    ax.set_ylabel("fraction of losses")
    ax.set_ylim(0, 1.05)
    ax.grid(True, color=hex_(GREY), lw=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def handoff_timeline(path: str, rec) -> None:
    """One :class:`~.flights.FlightRecord`: mode and validity, the tracker's and the
    estimator's errors, against time."""
    plt = _plt()
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(7.0, 4.2), sharex=True)
    a0.step(rec.t, rec.mode_after, where="post", color=hex_(SERIES[0]), label="tracking (1)")
    a0.plot(rec.t[~rec.valid], np.full((~rec.valid).sum(), 0.5), "x", ms=3,
            color=hex_(VERMILION), label="no attitude")  # fmt: skip
    a0.set_yticks([0, 1], ["LIS", "TRACKING"])
    a0.legend(fontsize=7, loc="center right")
    a0.set_title(f"{rec.tracker}: {rec.label}", fontsize=9)
    meas = np.linalg.norm(rec.meas_error_arcsec, axis=1)
    a1.semilogy(rec.t, meas, ".", ms=2, color=hex_(SERIES[1]), label="tracker |error|")
    a1.semilogy(rec.t, rec.knowledge_cross_arcsec, "-", lw=1, color=hex_(SERIES[3]),
                label="estimator cross error")  # fmt: skip
    a1.set_xlabel("t, s")
    a1.set_ylabel("arcsec")
    a1.grid(True, color=hex_(GREY), lw=0.3)
    a1.legend(fontsize=7)
    if not math.isfinite(float(np.nanmax(np.r_[meas, rec.knowledge_cross_arcsec, 1.0]))):
        a1.set_yscale("linear")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
