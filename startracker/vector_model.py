"""A star tracker without images: the same outputs as :class:`~.tracker.StarTracker` from the
true attitude, for fast runs (``--no-images``).

The stars it "sees" are the catalogue stars in the field (through the lens model), so star
counts, TOO_FEW_STARS and the covariance follow the sky; each is measured with the centroid
error predicted for its magnitude (:func:`~.centroid.centroid_sigma_px`) plus the streak term
for the rate. The attitude noise is drawn from the resulting covariance (the Fisher information
of those directions), so the estimator sees the noise the image pipeline would produce (shown
consistent by the image pipeline's chi-square tests). Modes and reasons follow the same rules:
exclusion angles, rate limit, lost-in-space on the first good frame (taking one frame),
tracking after, back to lost-in-space after ``lost_after`` misses.
"""

from __future__ import annotations

import math
import time

import numpy as np

from citlalli.rotations import quat_exp, quat_multiply, quat_to_matrix
from citlalli.startracker.attitude import fisher_covariance
from citlalli.startracker.camera import CameraMount
from citlalli.startracker.centroid import STREAK_COM_SIGMA_PER_PX, centroid_sigma_px
from citlalli.startracker.exclusion import view_geometry
from citlalli.startracker.reasons import Reason
from citlalli.startracker.sensor import StarCameraConfig
from citlalli.startracker.tracker import Mode, TrackerConfig, TrackerOutput
from citlalli.startracker.verify import project_stars


class VectorStarTracker:
    """Truth-driven tracker model with the interface of :class:`StarTracker`."""

    def __init__(
        self,
        camera: StarCameraConfig,
        u_i: np.ndarray,
        mag: np.ndarray,
        star_tree,
        rng: np.random.Generator,
        mount: CameraMount | None = None,
        config: TrackerConfig | None = None,
        min_stars: int = 4,
        max_stars: int = 25,
        truth_mount: CameraMount | None = None,
    ):
        self.camera = camera
        self.geometry = camera.geometry()
        self.u_i, self.mag, self.tree = u_i, mag, star_tree
        self.rng = rng
        self.mount = mount or CameraMount()
        self.truth_mount = truth_mount or self.mount  # the camera's real mount (misalignment)
        self.config = config or TrackerConfig()
        self.min_stars, self.max_stars = min_stars, max_stars
        self.mode = Mode.LOST_IN_SPACE
        self._misses = 0
        self.handoffs_lis_to_tracking = 0
        self.handoffs_tracking_to_lis = 0
        s = camera.sensor
        self._noise_dn = (
            math.sqrt(
                (s.dark_current_e_per_s + camera.sky_e_per_px_s()) * camera.optics.exposure_s
                + s.read_noise_e**2
            )
            / s.gain_e_per_dn
        )

    def reset(self) -> None:
        self.mode = Mode.LOST_IN_SPACE
        self._misses = 0

    def _miss(self) -> None:
        self._misses += 1
        if self.mode is Mode.TRACKING and self._misses >= self.config.lost_after:
            self.mode = Mode.LOST_IN_SPACE
            self.handoffs_tracking_to_lis += 1

    def process_truth(
        self,
        q_ib_true: np.ndarray,
        w_b_true: np.ndarray,
        t: float,
        sun_i=None,
        moon_i=None,
        r_i=None,
    ) -> TrackerOutput:
        t0 = time.perf_counter()
        cfg = self.config
        mode = self.mode
        q_ic = self.truth_mount.q_ic(np.asarray(q_ib_true, float))
        w_c = self.truth_mount.w_c(w_b_true)

        def fail(reason):
            self._miss()
            return TrackerOutput(
                t,
                mode,
                reason,
                process_ms=(time.perf_counter() - t0) * 1e3,
                latency_s=cfg.latency_s,
            )

        view = view_geometry(quat_to_matrix(q_ic).T, cfg.exclusion, sun_i, moon_i, r_i)
        if view.blinded_by:
            return fail(view.blinded_by[0])
        g = self.geometry
        exposure = self.camera.optics.exposure_s
        smear = math.hypot(w_c[0], w_c[1]) * exposure * g.fx  # |w_c x z|: cross-boresight rate
        if smear > cfg.max_smear_px:
            return fail(Reason.RATE_TOO_HIGH)
        idx, uv = project_stars(q_ic, self.u_i, self.tree, g, max_stars=self.max_stars)
        idx = idx[self.mag[idx] <= self.camera.render_mag_limit]
        if len(idx) < self.min_stars:
            return fail(Reason.TOO_FEW_STARS)
        flux = self.camera.electrons(self.mag[idx]) / self.camera.sensor.gain_e_per_dn
        sig_px = centroid_sigma_px(
            flux,
            self._noise_dn,
            self.camera.optics.psf_sigma_px,
            self.camera.sensor.gain_e_per_dn,
            smear_px=smear,
        )
        if smear > 1.5:
            sig_px = np.sqrt(sig_px**2 + (STREAK_COM_SIGMA_PER_PX * smear) ** 2)
        v_c = self.u_i[idx] @ quat_to_matrix(q_ic)
        P_c = fisher_covariance(v_c, sig_px / g.fx)
        err = np.linalg.cholesky(P_c) @ self.rng.standard_normal(3)  # ~ N(0, P_c)
        q_meas_ic = quat_multiply(q_ic, quat_exp(err))
        if self.mode is Mode.LOST_IN_SPACE:
            self.handoffs_lis_to_tracking += 1
        self.mode = Mode.TRACKING
        self._misses = 0
        q_ib = self.mount.q_ib(q_meas_ic)
        return TrackerOutput(
            t,
            mode,
            Reason.OK,
            q_meas_ic,
            q_ib,
            P_c,
            len(idx),
            np.zeros(0, np.int64),
            uv[: len(idx)],
            uv[: len(idx)],
            None,
            (time.perf_counter() - t0) * 1e3,
            cfg.latency_s,
        )
