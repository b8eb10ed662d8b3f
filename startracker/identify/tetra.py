"""Default lost-in-space method: hashed 4-star patterns ("tetra", after ESA's tetra3,
G. Pettersson 2020, and cedar-solve, S. Morgan 2023; our implementation).

Given centroids brightest first:

1. Form 4-star patterns from the ``pattern_stars`` brightest, in order of the faintest member
   (so the brightest stars are tried first); they are looked up (compiled, one call) until one
   has candidates, which are tried before the look-up goes on.
2. Each pattern's 5 edge ratios (:func:`~.database.pattern_geometry`) are looked up with a
   tolerance: every combination of the bins within the pattern's tolerance of each ratio. The
   keys are sorted with the largest ratio's bin most significant, so for each combination of
   the three largest ratios' bins the rows of every bin pair of the two smallest lie in one
   range of the sorted keys, found through a bucket index and read in order.
3. Candidates are filtered on their exact ratios (recomputed from the catalogue vectors) and,
   when the focal length is known or bounded by a FOV hint, on the largest inter-star angle.
4. In order, each candidate's 4 correspondences give an attitude (QUEST); its 4 residuals must be
   within the centroid tolerance; then the shared verification
   (:func:`citlalli.startracker.verify.verify`) must accept it. The first accepted candidate is
   refined with every matched star (QUEST) and returned. For a pinhole camera a pattern's
   candidates go through this in one compiled call (:func:`try_candidates`).

With an unknown focal length, the ratios (scale-free) still match; the focal length follows
from the candidate's largest angle and its pixel length, and the candidate is re-solved with it.
"""

from __future__ import annotations

import math

import numpy as np

from citlalli import jit
from citlalli.jit import njit
from citlalli.startracker.camera import CameraGeometry
from citlalli.startracker.identify import Identification, LisConfig
from citlalli.startracker.identify.common import (
    confirm,
    confirm_pinhole,
    confirmed,
    with_tried,
)
from citlalli.startracker.identify.database import PatternDatabase, combos
from citlalli.startracker.identify.tetra_kernels import pattern_focal, tetra_candidates
from citlalli.startracker.reasons import Reason
from citlalli.startracker.verify import field_cells


def _new_patterns(m: int) -> np.ndarray:
    """The 4-combinations of ``range(m)`` whose faintest member is star ``m - 1``."""
    c = combos(m - 1, 3)
    return np.concatenate([c, np.full((len(c), 1), m - 1)], axis=1)


_PATTERNS: dict[int, np.ndarray] = {}
#: A pattern's largest edge-ratio error is below this times ``eps theta^2`` for 95 % of
#: patterns when the focal length is ``eps`` (relative) off in a field of half-diagonal
#: ``theta`` (rad); 0.4 at the most (:meth:`TetraIdentifier.identify`).
FOCAL_RATIO_BEND = 0.2
#: The focal length's uncertainty about a guess when the FOV is not known at all (the guesses
#: of :data:`citlalli.startracker.solver.FOV_GUESSES_DEG` lie ~30 % apart).
UNKNOWN_FOCAL_SPREAD = 0.3
#: A key bitmap that has every key set (bit 0 and a mask of 0): for kernels run as Python,
#: a one-off solve's few look-ups do not pay for building the database's (~30 ms).
ALL_KEYS_OCCUPIED = (np.ones(1, np.uint8), 0)
#: The sky cells a compiled run of candidates with their own focal lengths is given are for
#: a field this much wider than the solve's start (a candidate whose field is wider still is
#: confirmed by the plain calls).
RESCALED_FIELD_MARGIN = 1.3


def _patterns_up_to(m: int) -> np.ndarray:
    """The 4-combinations of ``range(m)`` in order of their faintest member."""
    if m not in _PATTERNS:
        _PATTERNS[m] = np.concatenate([_new_patterns(j) for j in range(4, m + 1)])
    return _PATTERNS[m]


class TetraIdentifier:
    """Hashed 4-star pattern identification against a :class:`PatternDatabase`."""

    name = "tetra"
    #: Whether it needs the focal length (a calibrated FOV) to identify.
    needs_focal_length = False

    def __init__(self, db: PatternDatabase):
        self.db = db

    def candidates(
        self,
        v_c: np.ndarray,
        config: LisConfig,
        focal_known: bool,
        img: np.ndarray,
        start: int,
        focal_tolerance: float | None = None,
        tol_scale: np.ndarray | None = None,
        tol_base: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """For image patterns ``img[start:]`` (k, 4) of centroid indices, up to the first that
        has candidates: the patterns in the DB order, the (image pattern, DB pattern) candidate
        pairs, best first, and where to continue (compiled:
        :func:`citlalli.startracker.identify.tetra_kernels.tetra_candidates`).

        A candidate's largest angle must match the pattern's to ``config.fov_tolerance`` when
        the focal length is known, to ``focal_tolerance`` when it is known that well, and at
        all otherwise. ``tol_scale`` (rad, per centroid) and ``tol_base`` set each pattern's
        ratio tolerance (:func:`~.tetra_kernels.tetra_candidates`; None: the
        fixed ``config.ratio_tolerance``)."""
        db, cfg = self.db, self.db.config
        if tol_scale is None:
            tol_scale = np.full(len(v_c), np.inf)
        check = focal_known or focal_tolerance is not None
        tol = config.fov_tolerance if focal_known or focal_tolerance is None else focal_tolerance
        return tetra_candidates(
            v_c,
            img,
            config.ratio_tolerance,
            cfg.bin_width,
            cfg.n_bins,
            check,
            tol,
            db.keys,
            *db.buckets,
            db.patterns,
            db.u_i,
            start,
            tol_scale,
            config.ratio_tolerance_min,
            tol_base,
            *(db.key_bits if jit.ENABLED else ALL_KEYS_OCCUPIED),
        )

    def identify(
        self,
        v_c: np.ndarray,
        uv: np.ndarray,
        geometry: CameraGeometry,
        config: LisConfig,
        focal_known: bool = True,
        sigma_px: np.ndarray | None = None,
        focal_tolerance: float | None = None,
    ) -> Identification:
        """Identify centroids (``v_c`` unit vectors and ``uv`` pixels, brightest first).

        ``sigma_px`` are the centroids' predicted errors (px) for the attitude weights and
        covariance; ``config.centroid_sigma_px`` for all when not given. With
        ``focal_known=False``, ``focal_tolerance`` is how far (relative) the focal length may
        be from ``geometry``'s: candidates whose scale is further off are not tried (None:
        any scale).
        """
        n = len(v_c)
        if n < 4:
            return Identification(Reason.TOO_FEW_STARS)
        sig = config.centroid_sigma_px if sigma_px is None else sigma_px
        sigma = np.broadcast_to(np.asarray(sig, dtype=float), (n,)) / geometry.fx
        # Each pattern's ratio tolerance from its centroids' errors (in rad over its largest
        # angle in rad: the focal length cancels) and from the focal length's own
        # uncertainty, which bends the ratios by 0.2 eps theta^2 at the 95th percentile (0.4
        # at the most) for a relative focal error eps in a field of half-diagonal theta
        # (measured on 4,000 random patterns of 15 and 30 deg cameras, eps 5-30 %). The few
        # patterns bent further are missed; a solve needs only one of the others.
        tol_scale = (
            np.full(n, np.inf)
            if config.ratio_sigmas == 0
            else np.ascontiguousarray(config.ratio_sigmas * sigma)
        )
        eps = 0.0 if focal_known else (UNKNOWN_FOCAL_SPREAD if focal_tolerance is None
                                       else focal_tolerance)  # fmt: skip
        tol_base = FOCAL_RATIO_BEND * eps * geometry.half_diagonal_rad**2
        tried = 0
        # Patterns in order of their faintest member (the brightest patterns first), looked up
        # only as far as the first one with candidates, which are tried before going on.
        pats = _patterns_up_to(min(n, config.pattern_stars))
        start = 0
        run = self._compiled_run(v_c, uv, geometry, config, focal_known, sigma)
        while start < len(pats):
            img, img_rows, db_rows, start = self.candidates(
                v_c, config, focal_known, pats, start, focal_tolerance, tol_scale, tol_base
            )
            k = 0
            while k < len(img_rows):
                if tried >= config.max_candidates:
                    return Identification(Reason.NO_MATCH, candidates_tried=tried)
                if run is not None:  # the candidates in one compiled call, up to a decision
                    done, status, *out = try_candidates(
                        img, img_rows[k:], db_rows[k:], config.max_candidates - tried, *run
                    )
                    tried += done
                    k += done
                    if status == 1:
                        return with_tried(confirmed(self.db.hip, *out), tried)
                    if status != 2:
                        continue
                    ir, dr = img_rows[k - 1], db_rows[k - 1]  # undecided: the plain calls
                else:
                    ir, dr = img_rows[k], db_rows[k]
                    tried += 1
                    k += 1
                found = self._try(img[ir], dr, v_c, uv, geometry, config, focal_known, sigma,
                                  compiled=run is None)  # fmt: skip
                if found is not None:
                    return with_tried(found, tried)
        return Identification(Reason.NO_MATCH, candidates_tried=tried)

    def _compiled_run(self, v_c, uv, geometry, config, focal_known, sigma) -> tuple | None:
        """The arguments of :func:`try_candidates` after the candidates themselves, or None
        where the candidates are tried one by one in Python (a camera with distortion,
        kernels run as Python)."""
        g = geometry
        if not jit.ENABLED or g.has_distortion:
            return None
        margin = 1.0 if focal_known else RESCALED_FIELD_MARGIN
        start, stars, cell_radius = field_cells(self.db.tree, g.half_diagonal_rad * margin)
        return (
            self.db.patterns, np.ascontiguousarray(v_c, dtype=float),
            np.ascontiguousarray(uv, dtype=float), g.fx, g.fy, g.cx, g.cy, g.width, g.height,
            self.db.u_i, start, stars, cell_radius, float(config.match_radius_px),
            float(config.mismatch_threshold), np.ascontiguousarray(sigma, dtype=float),
            not focal_known,
        )  # fmt: skip

    def _try(self, ci, dr, v_c, uv, geometry, config, focal_known, sigma, compiled=True
             ) -> Identification | None:  # fmt: skip
        """Solve and verify one candidate: image pattern ``ci`` against DB pattern ``dr`` (the
        plain statement of :func:`try_candidates` for one candidate; ``compiled`` as in
        :func:`~.common.confirm`)."""
        db = self.db
        si = db.patterns[dr]
        geom = geometry
        vc = v_c
        if not focal_known:
            # Focal length from the pattern's largest edge: pixels against catalogue angle;
            # the vectors with it only for a candidate that passes its own screen.
            geom, vc = _rescale(geometry, uv, ci, db.u_i[si]), None
            if geom is None:
                return None
            sigma = sigma * (geometry.fx / geom.fx)
        fit = not focal_known and not geom.has_distortion
        return confirm(ci, si, vc, uv, geom, db.u_i, db.tree, db.hip, config, sigma, fit_focal=fit,
                       compiled=compiled)  # fmt: skip


@njit(cache=True)
def try_candidates(
    img, img_rows, db_rows, budget, db_patterns, v_c, uv, fx, fy, cx, cy, width, height, u_i,
    start, stars, cell_radius, radius, threshold, sigma, rescale,
):  # fmt: skip
    """:meth:`TetraIdentifier._try` on the candidates (image pattern ``img[img_rows[j]]``,
    database pattern ``db_rows[j]``) in order, at most ``budget`` of them, up to the first
    that :func:`~.common.confirm_pinhole` confirms or leaves undecided, in one call. With
    ``rescale`` (the focal length not known) each candidate first takes its own focal length
    (:func:`_rescale`) and is confirmed with it fitted.

    Returns ``(candidates tried, status, q_ic, P_c, residuals, matched centroids, matched
    stars, mismatch probability, fx, focal fitted)``: status 1 confirmed, 2 the last one
    tried undecided (the caller runs the plain calls on it), 0 none confirmed."""
    n_try = min(budget, img_rows.shape[0])
    no_v = np.zeros((0, 3))
    for j in range(n_try):
        ci = img[img_rows[j]].copy()
        si = db_patterns[db_rows[j]].astype(np.intp)
        gfx, gfy, sig = fx, fy, sigma
        if rescale:
            f = pattern_focal(uv, ci, u_i[si], fx, fy, cx, cy)
            if not f > 0.0:
                continue
            scale = f / fx
            if not (0.2 < scale < 5.0):
                continue
            gfx, gfy = fx * scale, fy * scale
            sig = sigma * (fx / gfx)
        status, q, P, resid, mc, ms, p, ffx, _ffy, fitted = confirm_pinhole(
            ci, si, no_v if rescale else v_c, not rescale, uv, gfx, gfy, cx, cy, width, height,
            u_i, start, stars, cell_radius, radius, threshold, 4, sig, rescale,
        )  # fmt: skip
        if status != 0:
            return j + 1, status, q, P, resid, mc, ms, p, ffx, fitted
    nothing = np.zeros(0, np.intp)
    return n_try, 0, np.zeros(4), np.zeros((3, 3)), np.zeros(0), nothing, nothing, 1.0, fx, False


def _rescale(geometry: CameraGeometry, uv: np.ndarray, ci: np.ndarray, r_i: np.ndarray):
    """A geometry whose focal length makes the pattern's pixel spread match the catalogue
    (compiled: :func:`citlalli.startracker.identify.tetra_kernels.pattern_focal`), or None."""
    g = geometry
    f = pattern_focal(uv, ci, r_i, g.fx, g.fy, g.cx, g.cy)
    if not f > 0.0:
        return None
    scale = f / g.fx
    if not 0.2 < scale < 5.0:
        return None
    return g.with_focal(g.fx * scale, g.fy * scale)


def pattern_focal_reference(
    geometry: CameraGeometry, uv: np.ndarray, ci: np.ndarray, r_i: np.ndarray
) -> float | None:
    """The plain statement of :func:`~.tetra_kernels.pattern_focal`, in closed
    form where the kernel iterates: the focal length ``fx`` (px) under which the pattern's
    longest pixel edge spans its catalogue angle, or None.

    With the edge's ends ``p_a``, ``p_b`` from the principal point (square-pixel units), the
    rays ``(p_a, f)`` and ``(p_b, f)`` make the angle ``theta`` when ``(d + F)^2 = c^2 (a + F)
    (b + F)``, ``F = f^2``, ``d = p_a . p_b``, ``a = |p_a|^2``, ``b = |p_b|^2``,
    ``c = cos theta``: the quadratic ``(1 - c^2) F^2 + (2 d - c^2 (a + b)) F + d^2 - c^2 a b =
    0``, whose root with ``d + F > 0`` (an acute angle) is the one."""
    pairs = [(a, b) for a in range(4) for b in range(a + 1, 4)]
    d_px = [np.linalg.norm(uv[ci[a]] - uv[ci[b]]) for a, b in pairs]
    ia, ib = pairs[int(np.argmax(d_px))]
    theta = 2.0 * math.asin(min(1.0, np.linalg.norm(r_i[ia] - r_i[ib]) / 2.0))
    if not theta > 0.0:
        return None
    ratio = geometry.fy / geometry.fx
    pa = np.array([uv[ci[ia], 0] - geometry.cx, (uv[ci[ia], 1] - geometry.cy) / ratio])
    pb = np.array([uv[ci[ib], 0] - geometry.cx, (uv[ci[ib], 1] - geometry.cy) / ratio])
    d, a, b, c2 = float(pa @ pb), float(pa @ pa), float(pb @ pb), math.cos(theta) ** 2
    roots = np.roots([1.0 - c2, 2.0 * d - c2 * (a + b), d * d - c2 * a * b])
    good = [r.real for r in roots if abs(r.imag) < 1e-9 * abs(r) and r.real > 0 and d + r.real > 0]
    return math.sqrt(max(good)) if good else None
