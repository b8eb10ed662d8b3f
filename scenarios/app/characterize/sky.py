"""Sky coverage: lost in space from attitudes uniform on the sphere with uniform roll.

Method. ``n`` camera attitudes ``q_ic`` are drawn uniform on SO(3) (SciPy's
``Rotation.random``, Shoemake's uniform quaternions: the boresight uniform on the sphere and
the roll uniform and independent of it). Each is rendered once, at rest, with the scenario's
camera and its noise (no Sun, Moon or Earth: the sky alone), and the same image is handed to
every tracker's lost-in-space entry (:class:`~.flights.LisSession`). A returned attitude more
than :data:`FALSE_ARCMIN` from the truth (the angle of ``dtheta``, ``q_true = q_meas ⊗
Exp(dtheta)``) is a false identification; an answer without one carries its reason.

Each draw also records the number of catalogue stars the camera can detect in the field
(:func:`detectable_stars`), from the renderer's truth: a star on the detector whose mean signal
in its brightest pixel, ``e f_peak`` with ``f_peak = erf(1 / (2 sqrt(2) sigma))^2`` the share a
pixel-centred gaussian PSF of ``sigma`` puts there, reaches ``k`` times the background noise
``sqrt(read^2 + (dark + sky) t_exp)`` (Janesick, *Photon Transfer*, 2007, ch. 2). With ``k``
the centroider's ``sigma_k`` this is a necessary condition of a detection (an upper bound of
the spots found).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.special import erf

from citlalli.rotations import attitude_error
from citlalli.scenarios.app.characterize.stats import proportion, times
from citlalli.startracker.camera import pointing_from_q_ic

#: A returned attitude further than this from the truth is false (arcmin).
FALSE_ARCMIN = 1.0


def sky_attitudes(n: int, seed: int) -> np.ndarray:
    """``n`` camera attitudes ``q_ic`` (scalar first) uniform on SO(3)."""
    rot = Rotation.random(n, random_state=np.random.default_rng(seed))
    return rot.as_quat(scalar_first=True).reshape(n, 4)


def detectable_stars(truth, camera, k_sigma: float) -> int:
    """Stars of ``truth`` (:class:`~citlalli.startracker.render.StarTruth`) whose brightest
    pixel's mean signal reaches ``k_sigma`` times the background noise of ``camera`` (module
    docstring)."""
    s, o = camera.sensor, camera.optics
    f_peak = erf(0.5 / (math.sqrt(2.0) * o.render_sigma_px)) ** 2
    bg_e = (s.dark_current_e_per_s + camera.sky_e_per_px_s()) * o.exposure_s
    noise_e = math.sqrt(s.read_noise_e**2 + bg_e)
    vis = truth.visible()
    return int(np.sum(truth.electrons[vis] * f_peak >= k_sigma * noise_e))


@dataclass
class SkyDraw:
    """One attitude's answer: the truth's boresight and roll (deg), the detectable stars, the
    reason, whether it was a correct (``ok``) or false attitude, its error (arcsec, the angle)
    and the tracker's compute time (ms)."""

    ra_deg: float
    dec_deg: float
    roll_deg: float
    n_detectable: int
    reason: str
    ok: bool
    false: bool
    error_arcsec: float | None
    solve_ms: float


@dataclass
class SkyResult:
    """A tracker's draws (filled as they are made: an interrupted run keeps them)."""

    tracker: str
    draws: list[SkyDraw] = field(default_factory=list)
    wall_s: float = 0.0

    def summary(self) -> dict:
        """``n``, ``success`` and ``false`` (proportions with Wilson intervals; ``false`` of
        the attitudes returned and of the draws), the failures' reasons, solve time median /
        p95 (ms, order-statistics intervals)."""
        n = len(self.draws)
        ok = sum(d.ok for d in self.draws)
        false = sum(d.false for d in self.draws)
        reasons = Counter("FALSE" if d.false else d.reason for d in self.draws if not d.ok)
        t = times([d.solve_ms for d in self.draws])
        return {
            "n": n,
            "success": proportion(ok, n).to_dict(),
            "false": proportion(false, n).to_dict(),
            "false_given_attitude": proportion(false, ok + false).to_dict(),
            "failure_reasons": dict(sorted(reasons.items())),
            "solve_ms": t.to_dict(),
            "solve_ms_median": t.median,
            "solve_ms_p95": t.p95,
            "false_arcmin": FALSE_ARCMIN,
            "wall_s": self.wall_s,
        }


def measure_sky(
    sessions: list, q_ic: np.ndarray, results: list[SkyResult], progress=None
) -> list[SkyResult]:
    """Render each attitude of ``q_ic`` with the first session's camera and solve it with
    every session (trackers on the same images); appends to ``results`` as it goes."""
    cam = sessions[0].camera
    renderer = sessions[0].renderer
    k_sigma = sessions[0].context.config.centroid.sigma_k
    t0 = time.perf_counter()
    for j, q in enumerate(q_ic):
        frame = renderer.render(q)
        n_det = detectable_stars(frame.truth, cam, k_sigma)
        ra, dec, roll = pointing_from_q_ic(q)
        for session, res in zip(sessions, results, strict=True):
            out = session.solve(frame.image)
            err = None
            if out.valid and out.q_ic is not None:
                err = float(np.linalg.norm(attitude_error(q, out.q_ic))) * 180 / math.pi * 3600
            false = err is not None and err > FALSE_ARCMIN * 60.0
            res.draws.append(
                SkyDraw(
                    float(ra),
                    float(dec),
                    float(roll),
                    n_det,
                    out.reason.value,
                    out.valid and not false,
                    false,
                    err,
                    float(out.process_ms),
                )  # fmt: skip
            )
            res.wall_s = time.perf_counter() - t0
        if progress is not None:
            progress(j + 1, len(q_ic))
    return results
