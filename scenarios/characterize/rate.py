"""Accuracy against rate, lost-in-space success against rate, and the tracking envelope.

Method.

* **Tracking at a constant rate** (:func:`rate_flights`): a short closed-loop flight per rate
  and axis, the body turning from the start at that rate about the camera's x axis
  (cross-boresight) or its z axis (the boresight), held by the ``mode = "rate"`` timeline
  entry (:mod:`citlalli.scenarios.rate_mode`) once the estimator starts, and coasting before
  (no detumbling). The tracker's 1-sigma error per camera axis is the RMS of its measured
  attitude's error against the truth over the frames it tracked (``q_true = q_meas ⊗
  Exp(dtheta)``, camera axes; cross = x and y pooled), with the chi-square interval; the
  tracking fraction is the share of the frames after the first fix that tracked.
* **The tracking envelope**: the largest cross-boresight rate of the grid at which tracking,
  once acquired, holds for :data:`HOLD_S` without a fall back to lost in space, with every
  smaller rate of the grid holding too (so it is a lower bound, to the grid's step).
* **Lost in space against rate** (:func:`lis_vs_rate`): frames rendered at uniform attitudes
  with the smear of a cross-boresight rate (the gyro's rate handed to the tracker), solved by
  each tracker's lost-in-space entry: success with its Wilson interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from citlalli.rotations import attitude_error
from citlalli.scenarios.characterize.flights import FlightRecord, FlightSpec, TrackerSpec
from citlalli.scenarios.characterize.sky import FALSE_ARCMIN, sky_attitudes
from citlalli.scenarios.characterize.stats import proportion, sigma

#: Tracking must hold this long (s) at a rate for the rate to be inside the envelope.
HOLD_S = 60.0
#: Flight length beyond the hold (s): the first fix and a margin.
MARGIN_S = 5.0
#: The camera axis a rate is about.
AXES = ("cross", "boresight")


def axis_rate_b(mount_R_bc: np.ndarray, axis: str, rate_deg_s: float) -> tuple:
    """The body rate (deg/s, ``b``) of ``rate_deg_s`` about the camera's x axis ("cross") or
    its boresight z ("boresight")."""
    col = 0 if axis == "cross" else 2
    return tuple(float(x) for x in rate_deg_s * np.asarray(mount_R_bc)[:, col])


def rate_flights(
    trackers: list[TrackerSpec],
    mount_R_bc: np.ndarray,
    rates: dict[str, list[float]],
    pointings: list[tuple[float, float, float]],
    seed: int,
    hold_s: float = HOLD_S,
) -> list[FlightSpec]:
    """The flights of the measurement: every tracker, axis, rate and pointing."""
    out = []
    for tr in trackers:
        for axis in AXES:
            for r in rates[axis]:
                for j, p in enumerate(pointings):
                    w = axis_rate_b(mount_R_bc, axis, r)
                    out.append(
                        FlightSpec(
                            f"rate {axis} {r:g} #{j}",
                            tr,
                            hold_s + MARGIN_S,
                            seed + j,
                            p,
                            w,
                            ((0.0, "rate", w),),
                        )  # fmt: skip
                    )
    return out


def held(rec: FlightRecord, hold_s: float = HOLD_S) -> bool:
    """Whether the flight tracked without losing track for ``hold_s`` after its first
    handoff to tracking."""
    trk = np.flatnonzero(rec.valid & (rec.mode_before == 1))
    if rec.time_to_first_fix_s is None or not len(trk):
        return False
    t_fix = rec.time_to_first_fix_s
    window = (rec.t >= t_fix) & (rec.t <= t_fix + hold_s)
    if rec.t[-1] < t_fix + hold_s - rec.frame_interval_s:
        return False
    # lost in space after any frame of the window = a loss
    return bool(np.all(rec.mode_after[window] == 1))


@dataclass
class RatePoint:
    """One rate and axis: the flights' records pooled."""

    rate_deg_s: float
    axis: str
    records: list[FlightRecord] = field(default_factory=list)

    def summary(self, hold_s: float = HOLD_S) -> dict:
        err = [r.meas_error_arcsec[r.valid & (r.mode_before == 1)] for r in self.records]
        e = np.concatenate(err) if err else np.zeros((0, 3))
        good = np.linalg.norm(e, axis=1) <= FALSE_ARCMIN * 60.0  # a false solve is not noise
        e = e[good]
        cross = sigma(e[:, :2].ravel())
        roll = sigma(e[:, 2])
        after = [
            (r.valid & (r.mode_before == 1))[r.t >= r.time_to_first_fix_s]
            for r in self.records
            if r.time_to_first_fix_s is not None
        ]
        n_after = sum(len(a) for a in after)
        frames = sum(len(r.t) for r in self.records)
        trk = proportion(sum(int(a.sum()) for a in after), n_after if n_after else frames)
        holds = proportion(sum(held(r, hold_s) for r in self.records), len(self.records))
        return {
            "rate_deg_s": self.rate_deg_s,
            "axis": self.axis,
            "flights": len(self.records),
            "cross_arcsec": cross.value,
            "cross_arcsec_ci": [cross.low, cross.high],
            "roll_arcsec": roll.value,
            "roll_arcsec_ci": [roll.low, roll.high],
            "n_frames_tracked": cross.n // 2,
            "tracking_fraction": trk.value if n_after else 0.0,
            "tracking_fraction_ci": [trk.low, trk.high],
            "held": holds.to_dict(),
        }


def envelope(points: list[RatePoint], hold_s: float = HOLD_S) -> float | None:
    """The largest cross-boresight rate (deg/s) of the grid below which every rate, and
    itself, held tracking in every flight; None if the smallest did not."""
    best = None
    for p in sorted((p for p in points if p.axis == "cross"), key=lambda p: p.rate_deg_s):
        if not p.records or not all(held(r, hold_s) for r in p.records):
            break
        best = p.rate_deg_s
    return best


def lis_vs_rate(
    sessions: list, rates_deg_s: list[float], n: int, seed: int, progress=None
) -> dict[str, list[dict]]:
    """Lost-in-space success against a cross-boresight rate (module docstring): ``n`` frames
    per rate, the same for every tracker."""
    cam_renderer = sessions[0].renderer
    out: dict[str, list[dict]] = {s_.name: [] for s_ in sessions}
    q_all = sky_attitudes(n, seed)
    done = 0
    for r in rates_deg_s:
        w_c = np.array([math.radians(r), 0.0, 0.0])
        counts = {s_.name: [0, 0] for s_ in sessions}
        for q in q_all:
            img = cam_renderer.render(q, w_c).image
            for s_ in sessions:
                o = s_.solve(img, w_c)
                ok = o.valid and o.q_ic is not None
                if ok:
                    err = np.linalg.norm(attitude_error(q, o.q_ic)) * 180 / math.pi * 3600
                    ok = err <= FALSE_ARCMIN * 60.0
                counts[s_.name][0] += int(ok)
                counts[s_.name][1] += 1
            done += 1
            if progress is not None:
                progress(done, len(rates_deg_s) * n)
        for name, (k, m) in counts.items():
            out[name].append({"rate_deg_s": r, "axis": "cross", **proportion(k, m).to_dict()})
    return out
