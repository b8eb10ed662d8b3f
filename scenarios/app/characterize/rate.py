"""Accuracy against rate, lost-in-space success against rate, and the tracking envelope.

Method.

* **Tracking at a constant rate** (:func:`rate_flights`): a short closed-loop flight per rate
  and axis: lost in space and tracking at rest for :data:`ACQUIRE_S`, then the
  ``mode = "rate"`` timeline entry (:mod:`citlalli.scenarios.control.rate_mode`) turns the
  body about the camera's x axis (cross-boresight) or its z axis (the boresight), ramping at
  :data:`ACCEL_DEG_S2`, and holds the rate; after :data:`SETTLE_S` the measured window of
  :data:`HOLD_S` begins. The tracker's 1-sigma error per camera axis is the RMS of its measured
  attitude's error against the truth over the window's tracked frames (``q_true = q_meas ⊗
  Exp(dtheta)``, camera axes; cross = x and y pooled), with the chi-square interval; the
  tracking fraction is the share of the window's frames that tracked.
* **The tracking envelope**: the largest cross-boresight rate of the grid at which tracking,
  acquired at rest, holds through the ramp and the window without a fall back to lost in
  space, with every smaller rate of the grid holding too (a lower bound, to the grid's step).
* **Lost in space against rate** (:func:`lis_vs_rate`): frames rendered at uniform attitudes
  with the smear of a cross-boresight rate (the gyro's rate handed to the tracker), solved by
  each tracker's lost-in-space entry: success with its Wilson interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from citlalli.rotations import attitude_error
from citlalli.scenarios.app.characterize.flights import FlightRecord, FlightSpec, TrackerSpec
from citlalli.scenarios.app.characterize.sky import FALSE_ARCMIN, sky_attitudes
from citlalli.scenarios.app.characterize.stats import proportion, sigma

#: Tracking must hold this long (s) at a rate for the rate to be inside the envelope.
HOLD_S = 60.0
#: The flights acquire at rest for ACQUIRE_S (s), ramp to the rate at ACCEL_DEG_S2 (deg/s^2)
#: and settle for SETTLE_S (s) before the measured window of HOLD_S.
ACQUIRE_S, ACCEL_DEG_S2, SETTLE_S = 3.0, 1.0, 5.0
#: The camera axis a rate is about.
AXES = ("cross", "boresight")


def axis_rate_b(mount_R_bc: np.ndarray, axis: str, rate_deg_s: float) -> tuple:
    """The body rate (deg/s, ``b``) of ``rate_deg_s`` about the camera's x axis ("cross") or
    its boresight z ("boresight")."""
    col = 0 if axis == "cross" else 2
    return tuple(float(x) for x in rate_deg_s * np.asarray(mount_R_bc)[:, col])


def window_s(rate_deg_s: float, hold_s: float = HOLD_S) -> tuple[float, float]:
    """The measured window (s) of a flight at ``rate_deg_s``."""
    t0 = ACQUIRE_S + abs(rate_deg_s) / ACCEL_DEG_S2 + SETTLE_S
    return t0, t0 + hold_s


def rate_flights(
    trackers: list[TrackerSpec],
    mount_R_bc: np.ndarray,
    rates: dict[str, list[float]],
    pointings,
    seed: int,
    hold_s: float = HOLD_S,
) -> list[FlightSpec]:
    """The flights of the measurement: every tracker, axis, rate and pointing; ``pointings``
    is a list of (RA, Dec, roll) or a function of (axis, rate, turn in deg) giving one."""
    out = []
    for tr in trackers:
        for axis in AXES:
            for r in rates[axis]:
                arc = r * (window_s(r, hold_s)[1] - ACQUIRE_S)
                ps = pointings(axis, r, arc) if callable(pointings) else pointings
                for j, p in enumerate(ps):
                    w = axis_rate_b(mount_R_bc, axis, r)
                    out.append(
                        FlightSpec(
                            f"rate {axis} {r:g} #{j}",
                            tr,
                            window_s(r, hold_s)[1] + 1.0,
                            seed + j,
                            p,
                            (0.0, 0.0, 0.0),
                            ((0.0, "hold", None), (ACQUIRE_S, "rate", w)),
                            coast_before_fix=False,
                            accel_deg_s2=ACCEL_DEG_S2,
                        )  # fmt: skip
                    )
    return out


def held(rec: FlightRecord, rate_deg_s: float, hold_s: float = HOLD_S) -> bool:
    """Whether the flight, once tracking, never fell back to lost in space up to the end of
    its measured window, and tracked in it."""
    if rec.time_to_first_fix_s is None:
        return False
    t0, t1 = window_s(rate_deg_s, hold_s)
    if rec.t[-1] < t1 - rec.frame_interval_s:
        return False
    span = (rec.t >= rec.time_to_first_fix_s) & (rec.t <= t1)
    return bool(np.all(rec.mode_after[span] == 1))


@dataclass
class RatePoint:
    """One rate and axis: the flights' records pooled."""

    rate_deg_s: float
    axis: str
    records: list[FlightRecord] = field(default_factory=list)

    def summary(self, hold_s: float = HOLD_S) -> dict:
        t0, t1 = window_s(self.rate_deg_s, hold_s)
        wins = [(r.t >= t0) & (r.t <= t1) for r in self.records]
        trk = [r.valid & (r.mode_before == 1) & w for r, w in zip(self.records, wins, strict=True)]
        e = np.concatenate([r.meas_error_arcsec[m] for r, m in zip(self.records, trk, strict=True)]
                           or [np.zeros((0, 3))])  # fmt: skip
        e = e[np.linalg.norm(e, axis=1) <= FALSE_ARCMIN * 60.0]  # a false solve is not noise
        cross, roll = sigma(e[:, :2].ravel()), sigma(e[:, 2])
        frac = proportion(sum(int(m.sum()) for m in trk), sum(int(w.sum()) for w in wins))
        holds = proportion(
            sum(held(r, self.rate_deg_s, hold_s) for r in self.records), len(self.records)
        )
        pairs = zip(self.records, wins, strict=True)
        w_true = [np.linalg.norm(r.w_true_deg_s[w], axis=1) for r, w in pairs]
        w_true = np.concatenate(w_true) if w_true else np.zeros(0)
        return {
            "rate_deg_s": self.rate_deg_s,
            "axis": self.axis,
            "flights": len(self.records),
            "true_rate_deg_s": float(w_true.mean()) if len(w_true) else None,
            "cross_arcsec": cross.value,
            "cross_arcsec_ci": [cross.low, cross.high],
            "roll_arcsec": roll.value,
            "roll_arcsec_ci": [roll.low, roll.high],
            "n_frames_tracked": roll.n,
            "tracking_fraction": frac.value,
            "tracking_fraction_ci": [frac.low, frac.high],
            "held": holds.to_dict(),
        }


def envelope(points: list[RatePoint], hold_s: float = HOLD_S) -> float | None:
    """The largest cross-boresight rate (deg/s) of the grid below which every rate, and
    itself, held tracking in every flight; None if the smallest did not."""
    best = None
    for p in sorted((p for p in points if p.axis == "cross"), key=lambda p: p.rate_deg_s):
        if not p.records or not all(held(r, p.rate_deg_s, hold_s) for r in p.records):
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
