"""What a run measured (:class:`RunSummary`), from the records both loops fill
(:class:`~citlalli.scenarios.engine.state.Records`: a row per frame, the pointing error per
control tick, the counters, the peak rotor speeds).

Knowledge errors are those of the estimate against the attitude reference the filter can know
(the tracker's frame through the nominal mount), about the camera axes: cross-boresight (x, y)
and roll (z), arcsec, and their NEES ``e^T P^-1 e`` (3 expected for an honest filter); the
true body's adds the mount's error, with the mount's calibration covariance added.

With several star-tracker heads the estimate is the one the filter fuses from all of them. The
summary's fields are then the first head's (its frames, modes and reasons; the fused estimate's
error about its camera axes), each head's are in ``heads`` (:func:`head_summary`), and
``any_head_tracking_fraction`` and ``longest_without_attitude_s`` say what the fusion gave: the
frame epochs at which some head tracked, and the longest stretch after the first fix with no
head's attitude (the filter on the gyro alone).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np

from citlalli.rotations import quat_log
from citlalli.scenarios.engine.build import Parts
from citlalli.scenarios.engine.state import (
    FR_BODY_CROSS,
    FR_BODY_NEES,
    FR_BODY_ROLL,
    FR_CROSS,
    FR_HEAD,
    FR_INIT,
    FR_MODE,
    FR_NEES,
    FR_NORM,
    FR_REASON,
    FR_ROLL,
    FR_T,
    FR_TRACKING,
    FR_VALID,
    LS_CTRL,
    LS_FIRST_FIX,
    LS_SAT,
    Records,
)
from citlalli.scenarios.interfaces import HasFailure, HasProblems, TimesRoundTrips
from citlalli.sim.wheels import RPM
from citlalli.startracker.modes import MODES
from citlalli.startracker.reasons import Reason
from citlalli.startracker.vector_model import REASONS


@dataclass
class RunSummary:
    """What a run measured. Errors are attitude-knowledge errors (truth vs MEKF) about the
    camera axes: cross-boresight (x, y) and roll (z), arcsec."""

    scenario: str
    seed: int
    duration_s: float
    images: bool
    time_to_first_fix_s: float | None
    handoffs_lis_to_tracking: int
    handoffs_tracking_to_lis: int
    tracking_fraction: float
    knowledge_rms_cross_arcsec: float | None
    knowledge_rms_roll_arcsec: float | None
    knowledge_max_arcsec: float | None
    knowledge_by_mode: dict = field(default_factory=dict)
    pointing_rms_deg: float | None = None
    peak_wheel_speed_rpm: list = field(default_factory=list)
    wheel_saturation_fraction: float = 0.0
    reasons: dict = field(default_factory=dict)
    mode_sequence: list = field(default_factory=list)  # [(t, mode, reason)] at each change
    frames: int = 0
    nees_mean: float | None = None
    real_time_factor: float = 0.0
    wall_s: float = 0.0
    recording: str | None = None
    #: The star tracker, estimator and controller that flew (their ``plugin``), and the loop.
    tracker: str = "builtin"
    estimator: str = "builtin"
    controller: str = "builtin"
    loop: str = "compiled"
    #: What went wrong with a plugin tracker (a timeout, a crash), one line each.
    tracker_problems: list = field(default_factory=list)
    #: Extra sensors' measurements: {sensor: {"accepted": n, "rejected": n}}.
    sensor_updates: dict = field(default_factory=dict)
    #: The true body's knowledge error (arcsec, camera axes), which adds the tracker mount's
    #: error (unobservable), and its NEES with the mount's calibration covariance added.
    body_knowledge_rms_cross_arcsec: float | None = None
    body_knowledge_rms_roll_arcsec: float | None = None
    body_nees_mean: float | None = None
    #: The mount's error in this run (arcsec, camera axes; zero undispersed).
    mount_error_arcsec: list = field(default_factory=list)
    #: Gyro calibration (with [estimator] calibration = "estimate" or "consider"): the error
    #: matrix E (w_meas = (I + E) w + b, attitude-reference axes) estimated, true, and the
    #: filter's sigmas, row-major (scale factors on the diagonal), in ppm; and summaries:
    #: the RMS estimate errors of the scale factors (ppm) and misalignments (mrad), and the
    #: mean of (error / sigma)^2 over the 9 (1 expected for an honest filter).
    gyro_calibration: str = "off"
    gyro_error_estimate_ppm: list = field(default_factory=list)
    gyro_error_true_ppm: list = field(default_factory=list)
    gyro_error_sigma_ppm: list = field(default_factory=list)
    gyro_scale_error_ppm: float | None = None
    gyro_misalignment_error_mrad: float | None = None
    gyro_calibration_nees: float | None = None
    #: The camera's read-out (``[star_tracker.readout] mode``), the frames read as windows,
    #: and the fraction of the detector's pixels read over all frames.
    readout: str = "full"
    windowed_frames: int = 0
    pixels_read_fraction: float | None = None
    #: Why the run's result is a failure (exit status 1), one line each: no frame gave an
    #: attitude; an external tracker crashed, hung or was stopped for a bad reply. Empty: none.
    failures: list = field(default_factory=list)
    #: An external tracker's round trips (frame sent to reply read, ms): ``n``, ``median_ms``,
    #: ``p95_ms``, ``max_ms``; and per frame answered, ``[t_s, ms]``. None / empty otherwise.
    round_trip_ms: dict | None = None
    round_trips_ms: list = field(default_factory=list)
    #: Each star-tracker head's figures (:func:`head_summary`), the first first.
    heads: list = field(default_factory=list)
    #: The fraction of frame epochs (the times any head took a frame) at which at least one
    #: head gave an attitude in tracking.
    any_head_tracking_fraction: float = 0.0
    #: The longest stretch (s) from the first valid frame to the end with no head's valid
    #: frame: how long the fused estimate ran on the gyro alone.
    longest_without_attitude_s: float | None = None

    @property
    def failed(self) -> bool:
        return bool(self.failures)

    def to_dict(self) -> dict:
        return asdict(self)


def reason_decoder(images: bool):
    """The reason of a frame record's code: image frames index :class:`Reason`, the vector
    model's its own table (:data:`~citlalli.startracker.vector_model.REASONS`)."""
    table = list(Reason) if images else REASONS
    return table.__getitem__


@dataclass(frozen=True)
class RunInfo:
    """What the summary says of the run besides its records: the loop's name, the recording's
    path, the wall time (s), the problems the loop noted about the trackers' outputs, the
    read-out counters (the first head's, then each head's) and the extra sensors' updates."""

    loop: str
    recording: str | None
    wall_s: float
    problems: list
    windowed_frames: int = 0
    pixels_read: int = 0
    sensor_updates: dict = field(default_factory=dict)
    #: Each head's frames read as windows and pixels read (images; empty otherwise).
    head_windowed_frames: tuple = ()
    head_pixels_read: tuple = ()


def summarize(parts: Parts, rec: Records, info: RunInfo) -> RunSummary:
    """The :class:`RunSummary` of a finished run."""
    sc, world, images = parts.scenario, parts.world, parts.images
    reason_of = reason_decoder(images)
    every = rec.frames[: rec.frame_n[0]]
    fr = every[every[:, FR_HEAD] == 0.0]  # the first head's frames
    run = fr[fr[:, FR_INIT] == 1.0]
    cols = [FR_CROSS, FR_ROLL, FR_NORM]
    trk = run[:, FR_MODE] == 1.0

    def rms(rows, i):
        return float(np.sqrt(np.mean(np.square(rows[:, cols[i]])))) if len(rows) else None

    def body(col):
        return float(np.sqrt(np.mean(np.square(run[:, col])))) if len(run) else None

    by_mode = {
        m: {"rms_cross_arcsec": rms(r, 0), "rms_roll_arcsec": rms(r, 1), "n": len(r)}
        for m, r in (("LIS", run[~trk]), ("TRACKING", run[trk]))
    }
    pointing = rec.pointing[: rec.pointing_n[0]]
    first = float(rec.ls[LS_FIRST_FIX])
    # The mode before the first frame (lost in space), then after each frame.
    modes = np.concatenate(([0], fr[:, FR_MODE].astype(np.int64)))
    mount = parts.truth.mount
    tracker = parts.tracker
    detector_px = sc.star_tracker.camera.width * sc.star_tracker.camera.height
    heads = [head_summary(parts, every, k, reason_of, info) for k in range(len(parts.heads))]
    return RunSummary(
        scenario=sc.name,
        seed=sc.seed,
        duration_s=world.t,
        images=images,
        time_to_first_fix_s=first if first >= 0 else None,
        handoffs_lis_to_tracking=int(np.sum((modes[:-1] == 0) & (modes[1:] == 1))),
        handoffs_tracking_to_lis=int(np.sum((modes[:-1] == 1) & (modes[1:] == 0))),
        tracking_fraction=float(fr[:, FR_TRACKING].sum()) / max(len(fr), 1),
        knowledge_rms_cross_arcsec=rms(run, 0),
        knowledge_rms_roll_arcsec=rms(run, 1),
        knowledge_max_arcsec=float(run[:, FR_NORM].max()) if len(run) else None,
        knowledge_by_mode=by_mode,
        pointing_rms_deg=float(np.sqrt(np.mean(np.square(pointing)))) if len(pointing) else None,
        peak_wheel_speed_rpm=[float(x / RPM) for x in rec.peak],
        wheel_saturation_fraction=float(rec.ls[LS_SAT] / max(rec.ls[LS_CTRL], 1.0)),
        reasons=dict(Counter(reason_of(int(c)).value for c in fr[:, FR_REASON])),
        mode_sequence=mode_sequence(fr, reason_of),
        frames=len(fr),
        nees_mean=float(np.mean(run[:, FR_NEES])) if len(run) else None,
        real_time_factor=world.t / max(info.wall_s, 1e-9),
        wall_s=info.wall_s,
        recording=info.recording,
        tracker=sc.star_tracker.plugin,
        estimator=sc.estimator.plugin,
        controller=sc.controller_plugin.plugin,
        loop=info.loop,
        tracker_problems=(list(tracker.problems) if isinstance(tracker, HasProblems) else [])
        + list(info.problems),
        sensor_updates=dict(info.sensor_updates),
        body_knowledge_rms_cross_arcsec=body(FR_BODY_CROSS),
        body_knowledge_rms_roll_arcsec=body(FR_BODY_ROLL),
        body_nees_mean=float(np.mean(run[:, FR_BODY_NEES])) if len(run) else None,
        mount_error_arcsec=[
            float(x)
            for x in mount.R_bc.T @ quat_log(parts.truth.align[:4]) * (180 / math.pi * 3600)
        ],
        readout=parts.renderer.config.readout.mode if images else "none",
        windowed_frames=info.windowed_frames,
        pixels_read_fraction=info.pixels_read / (len(fr) * detector_px)
        if images and len(fr)
        else None,
        **calibration_summary(parts),
        **tracker_status(tracker, len(fr), first >= 0),
        heads=heads,
        **fusion_summary(every, world.t),
    )


def head_summary(parts: Parts, every: np.ndarray, k: int, reason_of, info: RunInfo) -> dict:
    """Head ``k``'s figures from the frame records of every head (``every``): its mount
    (boresight and up, body axes), frames, modes, reasons, first valid frame, and the fused
    estimate's knowledge error about its camera axes (arcsec) at its frames."""
    head = parts.heads[k]
    fr = every[every[:, FR_HEAD] == float(k)]
    run = fr[fr[:, FR_INIT] == 1.0]
    modes = np.concatenate(([0], fr[:, FR_MODE].astype(np.int64)))
    valid = fr[fr[:, FR_VALID] == 1.0]
    R = head.mount.R_bc

    def rms(col):
        return float(np.sqrt(np.mean(np.square(run[:, col])))) if len(run) else None

    out = {
        "head": k,
        "plugin": head.settings.plugin,
        "rate_hz": head.settings.rate_hz,
        "boresight_b": [float(x) for x in R[:, 2]],
        "up_b": [float(-x) for x in R[:, 1]],
        "frames": len(fr),
        "tracking_fraction": float(fr[:, FR_TRACKING].sum()) / max(len(fr), 1),
        "first_valid_frame_s": float(valid[0, FR_T]) if len(valid) else None,
        "handoffs_lis_to_tracking": int(np.sum((modes[:-1] == 0) & (modes[1:] == 1))),
        "handoffs_tracking_to_lis": int(np.sum((modes[:-1] == 1) & (modes[1:] == 0))),
        "reasons": dict(Counter(reason_of(int(c)).value for c in fr[:, FR_REASON])),
        "mode_sequence": mode_sequence(fr, reason_of),
        "knowledge_rms_cross_arcsec": rms(FR_CROSS),
        "knowledge_rms_roll_arcsec": rms(FR_ROLL),
    }
    if parts.images:
        cam = head.settings.camera
        windowed = info.head_windowed_frames[k] if info.head_windowed_frames else 0
        pixels = info.head_pixels_read[k] if info.head_pixels_read else 0
        out["windowed_frames"] = windowed
        out["pixels_read_fraction"] = (
            pixels / (len(fr) * cam.width * cam.height) if len(fr) else None
        )
    return out


def fusion_summary(every: np.ndarray, t_end: float) -> dict:
    """What the heads gave together (``RunSummary.any_head_tracking_fraction`` and
    ``longest_without_attitude_s``) from the frame records of every head."""
    if not len(every):
        return {"any_head_tracking_fraction": 0.0, "longest_without_attitude_s": None}
    epochs = np.unique(every[:, FR_T])
    tracked = np.unique(every[every[:, FR_TRACKING] == 1.0, FR_T])
    t_valid = np.unique(every[every[:, FR_VALID] == 1.0, FR_T])
    gap = float(np.max(np.diff(np.append(t_valid, t_end)))) if len(t_valid) else None
    return {
        "any_head_tracking_fraction": len(tracked) / len(epochs),
        "longest_without_attitude_s": gap,
    }


def mode_sequence(fr: np.ndarray, reason_of) -> list:
    """``[t, mode, reason]`` at each change of the frame records' mode or reason."""
    seq: list = []
    for row in fr:
        key = (MODES[int(row[FR_MODE])].value, reason_of(int(row[FR_REASON])).value)
        if not seq or tuple(seq[-1][1:]) != key:
            seq.append((round(float(row[FR_T]), 3), *key))
    return seq


def tracker_status(tracker, frames: int, fixed: bool) -> dict:
    """What failed (``RunSummary.failures``) and an external tracker's round trips."""
    failures = []
    if isinstance(tracker, HasFailure) and tracker.failure is not None:
        failures.append(tracker.failure)
    if frames and not fixed:
        failures.append(f"no frame gave an attitude ({frames} frames)")
    timed = isinstance(tracker, TimesRoundTrips)
    per_frame = [
        [float(t), float(s * 1e3)]
        for t, s in zip(tracker.round_trip_t, tracker.round_trips_s, strict=False)
    ] if timed else []  # fmt: skip
    return {
        "failures": failures,
        "round_trip_ms": tracker.round_trip_stats() if timed else None,
        "round_trips_ms": per_frame,
    }


def calibration_summary(parts: Parts) -> dict:
    """The gyro calibration's results (``RunSummary.gyro_*``), if the estimator calibrates."""
    est = parts.estimator
    if not getattr(est, "calibrating", False):
        return {}
    E, sig, true = est.gyro_error_matrix, est.sigma_gyro_error, parts.truth.gyro_error_truth
    err = E - true
    diag = np.eye(3, dtype=bool)
    return {
        "gyro_calibration": est.config.calibration,
        "gyro_error_estimate_ppm": (E * 1e6).ravel().tolist(),
        "gyro_error_true_ppm": (true * 1e6).ravel().tolist(),
        "gyro_error_sigma_ppm": (sig * 1e6).ravel().tolist(),
        "gyro_scale_error_ppm": float(np.sqrt(np.mean(err[diag] ** 2)) * 1e6),
        "gyro_misalignment_error_mrad": float(np.sqrt(np.mean(err[~diag] ** 2)) * 1e3),
        "gyro_calibration_nees": float(np.mean((err / sig) ** 2)),
    }
