"""A star tracker of your own, in Python, flown by ``python-tracker.toml``.

Lost in space from the library's centroids and solver; tracking from the estimator's prior
(the MEKF's attitude comes with every frame once it runs). Replace either half with yours.
Given the observer's velocity (``frame.v_obs_i_m_s``), the attitude solved against catalogue
directions is referred to the catalogue frame, as flight trackers do: the stars in the frames
are displaced by ~20" of aberration.
"""

import math
from dataclasses import replace

import numpy as np

from citlalli.startracker.aberration import corrected_attitude
from citlalli.startracker.centroid import find_centroids
from citlalli.startracker.messages import StarFrame, TrackerOutput
from citlalli.startracker.modes import ModeCounted, ModeLogic
from citlalli.startracker.tracking import track


class MyTracker(ModeCounted):  # its `mode` is that of self.modes
    def __init__(self, context, sigma_k: float = 5.0):
        self.solver, self.context = context.solver, context
        self.modes = ModeLogic(context.config.lost_after)  # LIS <-> TRACKING, counted
        self.centroid = replace(context.config.centroid, sigma_k=sigma_k)

    def process_frame(self, frame: StarFrame) -> TrackerOutput:
        mode, cam, db = self.mode, frame.camera, self.solver.db
        latency = self.context.config.latency_s
        w_c = frame.mount.w_c(frame.w_b) if frame.w_b is not None else np.zeros(3)
        smear_px = math.hypot(w_c[0], w_c[1]) * frame.exposure_s * cam.fx  # streak length
        if frame.prior_q_ib is not None:  # tracking: look where the estimator says
            P_c = frame.mount.R_bc.T @ frame.prior_P_b @ frame.mount.R_bc
            tr = track(frame.mount.q_ic(frame.prior_q_ib), P_c, cam, db.u_i, db.tree,
                       image=frame.image, config=self.context.config.tracking,
                       smear_px=smear_px)  # fmt: skip
            if tr.ok:
                return self.solution(frame, mode, tr.solution.q_ic, tr.solution.P_c, tr.uv)
        cents = find_centroids(frame.image, self.centroid)
        res = self.solver.solve_centroids(cents, cam)
        if not res.ok:
            self.modes.miss()
            return TrackerOutput(frame.t, mode, res.reason, latency_s=latency)
        uv = cents.uv[res.matched_centroids]
        return self.solution(frame, mode, res.q_ic, res.attitude.P_c, uv)

    def solution(self, frame, mode, q_ic, P_c, matched_uv) -> TrackerOutput:
        self.modes.hit()
        if frame.v_obs_i_m_s is not None and len(matched_uv) >= 2:  # aberration
            b_c = frame.camera.pixels_to_vectors(matched_uv)
            q_ic = corrected_attitude(q_ic, b_c, frame.v_obs_i_m_s)
        return TrackerOutput.solution(frame, mode, q_ic, P_c, self.context.config.latency_s)
