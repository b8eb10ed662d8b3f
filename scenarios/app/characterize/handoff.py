"""Handoff and reacquisition: loss of track and the way back.

Method. Short closed-loop flights from lost at rest: the tracker acquires and tracks, then at
:data:`EVENT_S` one cause takes the track away:

* ``rate_step``: the ``mode = "rate"`` timeline entry turns the body about the camera's x axis
  at a rate beyond the tracking envelope for :data:`STEP_S`, then back to rest (rate 0), its
  ramps at :data:`ACCEL_DEG_S2`;
* ``blinding``: the ``tracker_blinded`` fault (a saturated frame) for :data:`BLIND_S`;
* ``gyro_spike``: the ``gyro_spike`` fault (the gyro reads a false rate) for :data:`SPIKE_S`.

From each flight's frames: the loss (the first frame after the event that sends the tracker to
lost in space), the fix (the next frame with an attitude) and tracking again (the next frame
that tracked), as times from the loss; the estimator's attitude step at the fix (the change of
its error vector, camera axes, from the fix frame's prior to the next frame's, arcsec); its
mean NEES over the frames from the fix to :data:`NEES_FRAMES` frames later; and false handoffs
(a fix more than :data:`~.sky.FALSE_ARCMIN` from the truth).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from citlalli.scenarios.app.characterize.flights import FlightRecord, FlightSpec, TrackerSpec
from citlalli.scenarios.app.characterize.sky import FALSE_ARCMIN
from citlalli.scenarios.app.characterize.stats import proportion, times

#: When the cause strikes (s), and how long each lasts (s).
EVENT_S, STEP_S, BLIND_S, SPIKE_S = 15.0, 5.0, 5.0, 2.0
#: Flight length after the event (s).
AFTER_S = 25.0
#: The controller's acceleration limit in these flights (deg/s^2): the rate step's ramps.
ACCEL_DEG_S2 = 1.0
#: The gyro spike's false rate (deg/s).
SPIKE_DEG_S = 5.0
#: Frames after the fix over which the NEES is averaged.
NEES_FRAMES = 10
CAUSES = ("rate_step", "blinding", "gyro_spike")


def handoff_flights(
    trackers: list[TrackerSpec],
    mount_R_bc: np.ndarray,
    pointings: list[tuple[float, float, float]],
    seed: int,
    step_rate_deg_s: float,
) -> list[FlightSpec]:
    """Every tracker, cause and pointing."""
    w = tuple(float(x) for x in step_rate_deg_s * np.asarray(mount_R_bc)[:, 0])
    zero = (0.0, 0.0, 0.0)
    causes = {
        "rate_step": (
            ((0.0, "hold", None), (EVENT_S, "rate", w), (EVENT_S + STEP_S, "rate", zero)),
            (),
        ),
        "blinding": (((0.0, "hold", None),), ((EVENT_S, "tracker_blinded", BLIND_S, 1.0),)),
        "gyro_spike": (
            ((0.0, "hold", None),),
            ((EVENT_S, "gyro_spike", SPIKE_S, SPIKE_DEG_S),),
        ),
    }
    out = []
    for tr in trackers:
        for cause, (timeline, faults) in causes.items():
            for j, p in enumerate(pointings):
                out.append(
                    FlightSpec(
                        f"{cause} #{j}",
                        tr,
                        EVENT_S + AFTER_S,
                        seed + j,
                        p,
                        zero,
                        timeline,
                        faults,
                        coast_before_fix=False,
                        accel_deg_s2=ACCEL_DEG_S2,
                    )  # fmt: skip
                )
    return out


@dataclass(frozen=True)
class Handoff:
    """One flight's way back (s from the loss; None: did not happen in the flight)."""

    cause: str
    lost_at_s: float | None
    fix_s: float | None
    tracking_s: float | None
    attitude_step_arcsec: float | None
    nees_after_fix: float | None
    false_fix: bool


def cause_of(rec: FlightRecord) -> str:
    return rec.label.split(" ")[0]


def handoff(rec: FlightRecord, event_s: float = EVENT_S) -> Handoff:
    """The loss after ``event_s``, the fix and the tracking after it (module docstring)."""
    cause = cause_of(rec)
    after = rec.t >= event_s - 1e-9
    lost = np.flatnonzero(after & (rec.mode_before == 1) & (rec.mode_after == 0))
    if not len(lost):
        return Handoff(cause, None, None, None, None, None, False)
    k = int(lost[0])
    t_loss = float(rec.t[k])
    fixes = np.flatnonzero((np.arange(len(rec.t)) > k) & rec.valid)
    if not len(fixes):
        return Handoff(cause, t_loss, None, None, None, None, False)
    f = int(fixes[0])
    trk = np.flatnonzero((np.arange(len(rec.t)) > f) & rec.valid & (rec.mode_before == 1))
    t_trk = float(rec.t[trk[0]]) - t_loss if len(trk) else None
    step = None
    if f + 1 < len(rec.t):
        d = rec.prior_error_arcsec[f + 1] - rec.prior_error_arcsec[f]
        step = float(np.linalg.norm(d)) if np.all(np.isfinite(d)) else None
    nees = rec.nees[f : f + NEES_FRAMES + 1]
    nees = nees[np.isfinite(nees)]
    false = bool(np.linalg.norm(rec.meas_error_arcsec[f]) > FALSE_ARCMIN * 60.0)
    return Handoff(
        cause, t_loss - event_s, float(rec.t[f]) - t_loss, t_trk, step,
        float(nees.mean()) if len(nees) else None, false,
    )  # fmt: skip


def handoff_summary(records: list[FlightRecord]) -> dict:
    """Per cause and over all: the reacquisition times (``reacquire_s``: loss to fix;
    ``retrack_s``: loss to tracking), the attitude steps, NEES and false handoffs."""
    hs = [handoff(r) for r in records]

    def block(items: list[Handoff]) -> dict:
        lost = [h for h in items if h.lost_at_s is not None]
        fixed = [h for h in lost if h.fix_s is not None]
        return {
            "flights": len(items),
            "lost": len(lost),
            "loss_after_event_s": times([h.lost_at_s for h in lost]).to_dict(),
            "reacquire_s": times([h.fix_s for h in fixed]).to_dict(),
            "retrack_s": times([h.tracking_s for h in fixed if h.tracking_s is not None]).to_dict(),
            "attitude_step_arcsec": times(
                [h.attitude_step_arcsec for h in fixed if h.attitude_step_arcsec is not None]
            ).to_dict(),
            "nees_after_fix": times(
                [h.nees_after_fix for h in fixed if h.nees_after_fix is not None]
            ).to_dict(),
            "false_handoffs": proportion(sum(h.false_fix for h in fixed), len(fixed)).to_dict(),
        }

    out = {c: block([h for h in hs if h.cause == c]) for c in CAUSES}
    out["all"] = block(hs)
    out["cases"] = [h.__dict__ for h in hs]
    return out
