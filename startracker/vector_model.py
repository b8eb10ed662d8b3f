"""A star tracker without images: the same outputs as :class:`~.tracker.StarTracker` from the
true attitude, for fast runs (``--no-images``).

The stars it "sees" are the catalogue stars in the field (see below), so star
counts, TOO_FEW_STARS and the covariance follow the sky; each is measured with the centroid
error predicted for its magnitude (:func:`~.centroid.centroid_sigma_px`) plus the streak term
for the rate. The attitude noise is drawn from the resulting covariance (the Fisher information
of those directions), so the estimator sees the noise the image pipeline would produce (shown
consistent by the image pipeline's chi-square tests). Modes and reasons follow the same rules:
exclusion angles, rate limit, lost-in-space on the first good frame (taking one frame),
tracking after, back to lost-in-space after ``lost_after`` misses.

The frame is one compiled function, :func:`vector_frame` (it also runs inside the compiled
closed loop, :mod:`citlalli.scenarios.engine.ticks`); visibility uses the pinhole projection (lens
distortion moves edge stars by a few pixels, which changes which stars count only at the rim).
"""

from __future__ import annotations

import math
import time

import numpy as np

from citlalli.jit import njit
from citlalli.qkernels import chol, mtv, mv, qexp, qmatrix, qmul
from citlalli.startracker.attitude import fisher_inverse
from citlalli.startracker.camera import CameraMount
from citlalli.startracker.centroid import SIGMA_FLOOR_PX, centroid_sigma
from citlalli.startracker.exclusion import earth_limb_deg, off_axis_deg
from citlalli.startracker.messages import TrackerOutput
from citlalli.startracker.modes import ModeCounted, ModeLogic, tracker_hit, tracker_miss
from citlalli.startracker.reasons import Reason
from citlalli.startracker.sensor import StarCameraConfig
from citlalli.startracker.tracker import TrackerConfig
from citlalli.startracker.verify import CELLS_PER_EDGE, field_cells
from citlalli.startracker.verify_kernels import pinhole_view

#: Reason codes of :func:`vector_frame` (index into this tuple).
REASONS = (
    Reason.OK,
    Reason.SUN_IN_FOV,
    Reason.MOON_IN_FOV,
    Reason.EARTH_IN_FOV,
    Reason.RATE_TOO_HIGH,
    Reason.TOO_FEW_STARS,
    Reason.SATURATED,
)
REASON_CODE = {r: k for k, r in enumerate(REASONS)}
#: Layout of the parameter vector of :func:`vector_frame`.
(P_EXPOSURE, P_FX, P_FY, P_CX, P_CY, P_W, P_H, P_COS_HALF, P_MAX_SMEAR, P_PSF, P_GAIN,
 P_NOISE_DN, P_MAG_LIMIT, P_SUN, P_MOON, P_EARTH, P_MAX_STARS, P_MIN_STARS, P_LOST_AFTER,
 P_SIZE) = range(20)  # fmt: skip


class VectorStarTracker(ModeCounted):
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
        self.geometry = g = camera.geometry()
        self.u_i, self.mag, self.tree = u_i, mag, star_tree
        self.rng = rng
        self.mount = mount or CameraMount()
        self.truth_mount = truth_mount or self.mount  # the camera's real mount (misalignment)
        self.config = cfg = config or TrackerConfig()
        self.min_stars, self.max_stars = min_stars, max_stars
        s = camera.sensor
        noise_dn = (
            math.sqrt(
                (s.dark_current_e_per_s + camera.sky_e_per_px_s()) * camera.optics.exposure_s
                + s.read_noise_e**2
            )
            / s.gain_e_per_dn
        )
        half = g.half_diagonal_rad
        self.cell_start, self.cell_stars, _ = field_cells(star_tree, half)
        self.flux_dn = np.asarray(camera.electrons(mag), float) / s.gain_e_per_dn
        ex = cfg.exclusion
        prm = np.zeros(P_SIZE)
        prm[[P_EXPOSURE, P_FX, P_FY, P_CX, P_CY, P_W, P_H, P_COS_HALF]] = (
            camera.optics.exposure_s, g.fx, g.fy, g.cx, g.cy, g.width, g.height, math.cos(half)
        )  # fmt: skip
        prm[[P_MAX_SMEAR, P_PSF, P_GAIN, P_NOISE_DN, P_MAG_LIMIT]] = (
            cfg.max_smear_px, camera.optics.psf_sigma_px, s.gain_e_per_dn, noise_dn,
            camera.render_mag_limit,
        )  # fmt: skip
        prm[[P_SUN, P_MOON, P_EARTH]] = ex.sun_deg, ex.moon_deg, ex.earth_limb_deg
        prm[[P_MAX_STARS, P_MIN_STARS, P_LOST_AFTER]] = max_stars, min_stars, cfg.lost_after
        self.params = prm
        self.modes = ModeLogic(cfg.lost_after)
        #: The mode counters (:mod:`~.modes` layout), shared with the compiled loop.
        self.counters = self.modes.counters

    def reset(self) -> None:
        self.modes.reset()

    def share_counters(self, counters: np.ndarray) -> None:
        """Keep the mode counters in ``counters`` (e.g. a row of the closed loop's array of
        every head's), taking their present values."""
        counters[:] = self.counters
        self.modes.counters = self.counters = counters

    def tables(self) -> tuple:
        """The star tables :func:`vector_frame` takes after the attitude arguments."""
        return (self.u_i, self.flux_dn, self.mag, self.cell_start, self.cell_stars)

    def process_truth(
        self,
        q_ib_true: np.ndarray,
        w_b_true: np.ndarray,
        t: float,
        sun_i=None,
        moon_i=None,
        r_i=None,
        noise3: np.ndarray | None = None,
    ) -> TrackerOutput:
        """One frame at the true attitude and rate (module docstring); ``noise3``: the three
        standard-normal draws of its attitude noise (default: from the tracker's stream)."""
        t0 = time.perf_counter()
        mode = self.mode
        env = np.zeros((3, 3))
        has = np.zeros(3)
        for k, v in enumerate((sun_i, moon_i, r_i)):
            if v is not None:
                env[k], has[k] = v, 1.0
        code, q_ib, P_c, n = vector_frame(
            np.asarray(q_ib_true, float),
            np.asarray(w_b_true, float),
            self.truth_mount.q_bc,
            self.mount.q_bc,
            env,
            has,
            *self.tables(),
            self.params,
            self.rng.standard_normal(3) if noise3 is None else np.asarray(noise3, float),
            self.counters,
        )
        reason = REASONS[code]
        ms = (time.perf_counter() - t0) * 1e3
        lat = self.config.latency_s
        if reason is not Reason.OK:
            return TrackerOutput(t, mode, reason, process_ms=ms, latency_s=lat)
        q_ic = self.mount.q_ic(q_ib)
        return TrackerOutput(t, mode, reason, q_ic, q_ib, P_c, n, process_ms=ms, latency_s=lat)


@njit(cache=True)
def vector_frame(
    q_ib_true, w_b_true, q_bc_true, q_bc, env, has, u_i, flux_dn, mag, cell_start, cell_stars,
    prm, noise3, counters,
):  # fmt: skip
    """One frame of the vector model (module docstring).

    ``env`` rows: Sun and Moon directions from the spacecraft and its geocentric position
    (m), frame ``i``, each used where ``has`` is 1. ``noise3``: three standard-normal draws.
    ``counters`` (mode, misses, handoffs) is updated. Returns the reason code
    (:data:`REASONS`), the measured ``q_ib``, its covariance about the camera axes (rad^2) and
    the number of stars.
    """
    q_ic = qmul(q_ib_true, q_bc_true)
    R_ic = qmatrix(q_ic)
    R_bc = qmatrix(q_bc_true)
    w_c = mtv(R_bc, w_b_true)
    bore = R_ic[:, 2].copy()
    P_c = np.zeros((3, 3))
    q_out = np.zeros(4)
    code = 0
    if has[0] != 0.0 and off_axis_deg(bore, env[0]) < prm[P_SUN]:
        code = 1
    elif has[1] != 0.0 and off_axis_deg(bore, env[1]) < prm[P_MOON]:
        code = 2
    elif has[2] != 0.0 and earth_limb_deg(bore, env[2]) < prm[P_EARTH]:
        code = 3
    fx = prm[P_FX]
    smear = math.hypot(w_c[0], w_c[1]) * prm[P_EXPOSURE] * fx
    if code == 0 and smear > prm[P_MAX_SMEAR]:
        code = 4
    n = 0
    if code == 0:
        idx, _ = pinhole_view(
            u_i, cell_start, cell_stars, CELLS_PER_EDGE, R_ic, prm[P_COS_HALF], fx, prm[P_FY],
            prm[P_CX], prm[P_CY], int(prm[P_W]), int(prm[P_H]), int(prm[P_MAX_STARS]),
        )  # fmt: skip
        keep = idx[mag[idx] <= prm[P_MAG_LIMIT]]
        n = keep.shape[0]
        if n < prm[P_MIN_STARS]:
            code = 5
    if code != 0:
        tracker_miss(counters, int(prm[P_LOST_AFTER]))
        return code, q_out, P_c, n
    sig = centroid_sigma(
        flux_dn[keep], prm[P_NOISE_DN], prm[P_PSF], prm[P_GAIN], SIGMA_FLOOR_PX, smear
    )
    v_c = np.empty((n, 3))
    w = np.empty(n)
    for k in range(n):
        w[k] = (fx / sig[k]) ** 2  # 1 / sigma^2 in rad^-2
        j = keep[k]
        for a in range(3):  # R_ic^T u_i, as qkernels.mtv (without an array a star)
            v_c[k, a] = (
                0.0 + R_ic[0, a] * u_i[j, 0] + R_ic[1, a] * u_i[j, 1] + R_ic[2, a] * u_i[j, 2]
            )
    P_c = fisher_inverse(v_c, w)
    if not np.isfinite(P_c[0, 0]):  # the stars do not fix the attitude (collinear)
        tracker_miss(counters, int(prm[P_LOST_AFTER]))
        return 5, q_out, np.zeros((3, 3)), n
    err = mv(chol(P_c), noise3)  # ~ N(0, P_c)
    q_meas_ic = qmul(q_ic, qexp(err))
    tracker_hit(counters)
    qc = q_bc.copy()
    qc[1:] = -qc[1:]
    q_out = qmul(q_meas_ic, qc)
    if q_out[0] < 0:
        q_out = -q_out
    return code, q_out, P_c, n
