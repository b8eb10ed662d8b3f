"""Handoff and reacquisition: loss of track and the way back.

Method. Short closed-loop flights from lost at rest: the tracker acquires and tracks, then at
:data:`EVENT_S` one cause takes the track away:

* ``rate_step``: the ``mode = "rate"`` timeline entry turns the body about the camera's x axis
  at a rate beyond the tracking envelope for :data:`STEP_S`, then back to rest (rate 0), its
  ramps at :data:`ACCEL_DEG_S2`;
* ``blinding``: the ``tracker_blinded`` fault (a saturated frame) for :data:`BLIND_S`;
* ``gyro_spike``: the ``gyro_spike`` fault (the gyro reads a false rate) for :data:`SPIKE_S`;
* ``sun_exclusion``, ``moon_exclusion``, ``earth_exclusion``: a turn that brings the body's
  exclusion cone onto the boresight and back out (:mod:`.exclusion_cases`); the event is the
  first frame whose true boresight is inside the cone, the cause's end the first frame out of
  it again (both from the flight's own geometry, :attr:`~.flights.FlightRecord.
  exclusion_margin_deg`).

From each flight's frames: the loss (the first frame after the event that sends the tracker to
lost in space), the fix (the next frame with an attitude) and tracking again (the next frame
that tracked), as times from the loss; the fix as a time from the cause's end
(``fix_after_cause_s``: the end of the step, blinding or spike, or the boresight leaving the
cone); the estimator's attitude step at the fix (the change of
its error vector, camera axes, from the fix frame's prior to the next frame's, arcsec); its
mean NEES over the frames from the fix to :data:`NEES_FRAMES` frames later; and false handoffs
(a fix more than :data:`~.sky.FALSE_ARCMIN` from the truth).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from citlalli.scenarios.app.characterize.exclusion_cases import (
    ACCEL_DEG_S2 as EXCLUSION_ACCEL_DEG_S2,
)
from citlalli.scenarios.app.characterize.exclusion_cases import BODIES, TURN_S, ExclusionCase
from citlalli.scenarios.app.characterize.flights import (
    EXCLUSION_SOURCES,
    FlightRecord,
    FlightSpec,
    TrackerSpec,
)
from citlalli.scenarios.app.characterize.sky import FALSE_ARCMIN
from citlalli.scenarios.app.characterize.stats import proportion, times
from citlalli.startracker.reasons import Reason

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
#: The estimator is back when its NEES is below the 0.9999 chi-square quantile of 3 degrees of
#: freedom (the MEKF's own NIS gate).
NEES_BACK = 21.108
EXCLUSION_CAUSES = tuple(f"{b}_exclusion" for b in BODIES)
CAUSES = ("rate_step", "blinding", "gyro_spike", *EXCLUSION_CAUSES)
#: Each exclusion cause's column of the flights' exclusion margins.
MARGIN_COLUMN = {
    "sun_exclusion": EXCLUSION_SOURCES.index(Reason.SUN_IN_FOV),
    "moon_exclusion": EXCLUSION_SOURCES.index(Reason.MOON_IN_FOV),
    "earth_exclusion": EXCLUSION_SOURCES.index(Reason.EARTH_IN_FOV),
}
#: The end of the other causes (s).
CAUSE_END_S = {"rate_step": EVENT_S + STEP_S, "blinding": EVENT_S + BLIND_S,
               "gyro_spike": EVENT_S + SPIKE_S}  # fmt: skip


def handoff_flights(
    trackers: list[TrackerSpec],
    mount_R_bc: np.ndarray,
    pointings: list[tuple[float, float, float]],
    seed: int,
    step_rate_deg_s: float,
    exclusion: dict[str, list[ExclusionCase]] | None = None,
) -> list[FlightSpec]:
    """Every tracker, cause and pointing (``pointings`` for the first three causes); the
    exclusion flights of ``exclusion`` (body: its cases, :func:`.exclusion_cases.
    exclusion_cases`), if given."""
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
        for body, cases in (exclusion or {}).items():
            for j, case in enumerate(cases):
                out.append(
                    FlightSpec(
                        f"{body}_exclusion #{j}",
                        tr,
                        case.duration_s,
                        seed + j,
                        case.pointing_deg,
                        zero,
                        case.timeline,
                        (),
                        coast_before_fix=False,
                        accel_deg_s2=EXCLUSION_ACCEL_DEG_S2,
                        orbit_phase_deg=case.orbit_phase_deg,
                        epoch_offset_days=case.epoch_offset_days,
                    )  # fmt: skip
                )
    return out


@dataclass(frozen=True)
class Handoff:
    """One flight's way back (s from the loss; None: did not happen in the flight).

    ``event_s`` and ``cause_end_s`` are the cause's start and end (s of flight time: for an
    exclusion, the first frame inside the cone and the first frame out of it again, None if
    the flight never entered or never left it); ``lost_at_s`` is the loss after ``event_s``,
    ``fix_after_cause_s`` the fix after ``cause_end_s``; ``loss_reason`` the tracker's reason
    at the frame that lost the track; ``estimator_back_s`` the first frame from the fix on whose
    NEES is below :data:`NEES_BACK`, after the fix (s). For an exclusion the loss is looked
    for from the turn's start (the stray light may take the stars before the cone: then
    ``lost_at_s`` is negative), ``loss_margin_deg`` is the true boresight's angle outside the
    cone at the loss (deg), and ``fix_s`` and ``tracking_s`` are timed from the body leaving
    the cone (no tracker fixes inside it): they equal ``fix_after_cause_s`` there.
    ``beyond_arcmin``: the fix is more than :data:`~.sky.FALSE_ARCMIN` from the truth;
    ``false_fix``: that, and outside the tracker's own covariance (its squared Mahalanobis
    distance above :data:`NEES_BACK`): a wrong solution, not a right one with the rough roll
    the tracker reports for a few smeared stars."""

    cause: str
    lost_at_s: float | None
    fix_s: float | None
    tracking_s: float | None
    attitude_step_arcsec: float | None
    nees_after_fix: float | None
    false_fix: bool
    event_s: float | None = None
    cause_end_s: float | None = None
    fix_after_cause_s: float | None = None
    loss_reason: str = ""
    estimator_back_s: float | None = None
    loss_margin_deg: float | None = None
    beyond_arcmin: bool = False


def cause_of(rec: FlightRecord) -> str:
    return rec.label.split(" ")[0]


def cause_times(rec: FlightRecord) -> tuple[float | None, float | None]:
    """The cause's start and end in ``rec`` (s; :class:`Handoff`)."""
    cause = cause_of(rec)
    if cause not in MARGIN_COLUMN:
        return EVENT_S, CAUSE_END_S.get(cause)
    inside = rec.exclusion_margin_deg[:, MARGIN_COLUMN[cause]] < 0.0
    k = np.flatnonzero(inside)
    if not len(k):
        return None, None
    out = np.flatnonzero(~inside & (np.arange(len(rec.t)) > k[0]))
    return float(rec.t[k[0]]), float(rec.t[out[0]]) if len(out) else None


def handoff(rec: FlightRecord, event_s: float | None = None) -> Handoff:
    """The loss after the cause's start (``event_s``: :func:`cause_times`' unless given), the
    fix and the tracking after it (module docstring)."""
    cause = cause_of(rec)
    start, end = cause_times(rec)
    event_s = start if event_s is None else event_s
    if event_s is None:
        return Handoff(cause, None, None, None, None, None, False, None, end)
    search_from = TURN_S if cause in MARGIN_COLUMN else event_s
    after = rec.t >= search_from - 1e-9
    lost = np.flatnonzero(after & (rec.mode_before == 1) & (rec.mode_after == 0))
    if not len(lost):
        return Handoff(cause, None, None, None, None, None, False, event_s, end)
    k = int(lost[0])
    t_loss = float(rec.t[k])
    margin = (
        float(rec.exclusion_margin_deg[k, MARGIN_COLUMN[cause]]) if cause in MARGIN_COLUMN else None
    )
    # the way back: from the loss; for an exclusion, from the body leaving the cone (no tracker
    # fixes inside it, and the stray light may have taken the track long before)
    exclusion = cause in MARGIN_COLUMN
    if exclusion and end is None:
        return Handoff(cause, t_loss - event_s, None, None, None, None, False, event_s, end,
                       None, rec.reason[k], None, margin)  # fmt: skip
    t_ref = end if exclusion else t_loss
    fixes = np.flatnonzero((np.arange(len(rec.t)) > k) & (rec.t >= t_ref - 1e-9) & rec.valid)
    if not len(fixes):
        return Handoff(cause, t_loss - event_s, None, None, None, None, False, event_s, end,
                       None, rec.reason[k], None, margin)  # fmt: skip
    f = int(fixes[0])
    trk = np.flatnonzero((np.arange(len(rec.t)) > f) & rec.valid & (rec.mode_before == 1))
    t_trk = float(rec.t[trk[0]]) - t_ref if len(trk) else None
    step = None
    if f + 1 < len(rec.t):
        d = rec.prior_error_arcsec[f + 1] - rec.prior_error_arcsec[f]
        step = float(np.linalg.norm(d)) if np.all(np.isfinite(d)) else None
    back = np.flatnonzero((np.arange(len(rec.t)) >= f) & (rec.nees <= NEES_BACK))
    t_back = float(rec.t[back[0]] - rec.t[f]) if len(back) else None
    nees = rec.nees[f : f + NEES_FRAMES + 1]
    nees = nees[np.isfinite(nees)]
    beyond = bool(np.linalg.norm(rec.meas_error_arcsec[f]) > FALSE_ARCMIN * 60.0)
    # false: beyond 1 arcmin and outside the tracker's own 0.9999 ellipsoid (a wrong solution),
    # not a right one whose roll is as rough as the tracker says (a few stars, a smeared field)
    outside = not rec.meas_mahalanobis[f] <= NEES_BACK  # NaN: no covariance to excuse it
    false = beyond and outside
    return Handoff(
        cause, t_loss - event_s, float(rec.t[f]) - t_ref, t_trk, step,
        float(nees.mean()) if len(nees) else None, false, event_s, end,
        None if end is None else float(rec.t[f]) - end, rec.reason[k], t_back, margin, beyond,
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
            "fix_after_cause_s": times(
                [h.fix_after_cause_s for h in fixed if h.fix_after_cause_s is not None]
            ).to_dict(),
            "retrack_s": times([h.tracking_s for h in fixed if h.tracking_s is not None]).to_dict(),
            "attitude_step_arcsec": times(
                [h.attitude_step_arcsec for h in fixed if h.attitude_step_arcsec is not None]
            ).to_dict(),
            "estimator_back_s": times(
                [h.estimator_back_s for h in fixed if h.estimator_back_s is not None]
            ).to_dict(),
            "estimator_not_back": sum(h.estimator_back_s is None for h in fixed),
            "nees_after_fix": times(
                [h.nees_after_fix for h in fixed if h.nees_after_fix is not None]
            ).to_dict(),
            "false_handoffs": proportion(sum(h.false_fix for h in fixed), len(fixed)).to_dict(),
            "beyond_1arcmin": proportion(sum(h.beyond_arcmin for h in fixed), len(fixed)).to_dict(),
        }

    out = {c: block([h for h in hs if h.cause == c]) for c in CAUSES}
    for c in EXCLUSION_CAUSES:
        items = [h for h in hs if h.cause == c]
        out[c]["entered"] = sum(h.event_s is not None for h in items)
        out[c]["loss_reasons"] = _count([h.loss_reason for h in items if h.loss_reason])
        out[c]["loss_margin_deg"] = times(
            [h.loss_margin_deg for h in items if h.loss_margin_deg is not None]
        ).to_dict()
    out["all"] = block(hs)
    out["cases"] = [h.__dict__ for h in hs]
    return out


def _count(items: list[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for x in items:
        out[x] = out.get(x, 0) + 1
    return out
