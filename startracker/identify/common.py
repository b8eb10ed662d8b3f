"""What every identification strategy shares: the confirmation of a candidate.

A strategy proposes correspondences (image centroid ``ci[k]`` is table star ``si[k]``). The
confirmation solves them (QUEST), screens the residuals, and then runs the shared verification
(:func:`citlalli.startracker.verify.verify`, binomial mismatch probability) on every star the
attitude predicts. The attitude returned is fitted (QUEST with outlier rejection) to the
verified correspondences (matched again with the refined attitude, which may add stars near the
edges), and its stars must span a quarter of the image diagonal, even without any one of them
(a solution resting on a tight cluster does not constrain roll, and the binomial test's
uniform-density assumption fails there).
"""

from __future__ import annotations

import numpy as np

from citlalli.jit import njit
from citlalli.qkernels import qmatrix_scaled
from citlalli.startracker.attitude.quest import quaternion_compiled
from citlalli.startracker.attitude.robust import robust_solve
from citlalli.startracker.calibration import refine_focal
from citlalli.startracker.camera import CameraGeometry
from citlalli.startracker.identify import Identification, LisConfig
from citlalli.startracker.kernels import span_without_one2
from citlalli.startracker.reasons import Reason
from citlalli.startracker.verify import verify

#: Rounds of matching again with the refined attitude (:func:`confirm`).
_MAX_REMATCHES = 6


def confirm(
    ci,
    si,
    v_c: np.ndarray | None,
    uv: np.ndarray,
    geometry: CameraGeometry,
    u_i: np.ndarray,
    tree,
    hip: np.ndarray,
    config: LisConfig,
    sigma: np.ndarray,
    n_fitted: int | None = None,
    fit_focal: bool = False,
) -> Identification | None:
    """Verify the candidate correspondences ``ci`` (centroids) -> ``si`` (table stars).
    ``v_c`` are the centroids' unit vectors, or None to have them made from ``uv`` with
    ``geometry`` (when a candidate's focal length is its own).

    With ``fit_focal`` (a pinhole ``geometry`` whose focal length is only estimated), the
    focal length is fitted with the attitude to the verified stars
    (:func:`~citlalli.startracker.calibration.refine_focal`) before each round of matching
    again, and ``v_c`` and ``sigma`` (rad) follow it."""
    ci, si = np.asarray(ci), np.asarray(si)
    b_c = geometry.pixels_to_vectors(uv[ci]) if v_c is None else v_c[ci]
    r_i = u_i[si]
    # Screen on the candidate's own residuals (R_ci r - b) before projecting the catalogue.
    q, worst = candidate_fit(b_c, r_i, 1.0 / sigma[ci] ** 2)
    if worst > 5.0 * config.match_radius_px / geometry.fx:
        return None
    if v_c is None:  # only now: most candidates stop at the screen
        v_c = geometry.pixels_to_vectors(uv)
    nf = len(ci) if n_fitted is None else n_fitted

    def check(q):
        return verify(
            q,
            uv,
            u_i,
            tree,
            geometry,
            config.match_radius_px,
            config.mismatch_threshold,
            n_fitted=nf,
        )

    final = check(q)
    if not final.accepted:
        return None
    mc, ms = final.matched_centroids, final.matched_stars
    sol, keep = robust_solve(v_c[mc], u_i[ms], sigma[mc])
    fitted = False
    # Match again with the refined attitude: the candidate's attitude is coarse in roll, the
    # refined one may pick up stars near the edges; then fit to those correspondences, until
    # no more stars join. Each round reaches farther out: a solution found on a patch of the
    # field with its roll off (1 px noise: 10 of 44 stars in a 220 x 470 px patch, the roll
    # 0.76 deg off at 6 sigma of its own covariance) grows to the whole field and its roll.
    for _ in range(_MAX_REMATCHES):
        if fit_focal and len(mc[keep]) >= 4:  # the focal length from every kept star
            cal = refine_focal(uv[mc[keep]], u_i[ms[keep]], sol.q_ic, geometry)
            if cal.geometry.fx > 0.2 * geometry.fx and cal.geometry.fx < 5.0 * geometry.fx:
                sigma = sigma * (geometry.fx / cal.geometry.fx)
                geometry = cal.geometry
                v_c = geometry.pixels_to_vectors(uv)
                sol, keep = robust_solve(v_c[mc], u_i[ms], sigma[mc])
                fitted = True
        again = check(sol.q_ic)
        if not (again.accepted and len(again.matched_centroids) > len(mc)):
            break
        final = again
        mc, ms = final.matched_centroids, final.matched_stars
        sol, keep = robust_solve(v_c[mc], u_i[ms], sigma[mc])
    # Fewer than half the predicted stars matched, as when the stars outside the patch are
    # all off by more than the match radius: match within four radii, fit robustly (the
    # chance pairs that wide are outliers), and keep it if more stars match at the radius.
    if len(mc) < 0.5 * min(final.n_predicted, len(uv)):
        wide = verify(sol.q_ic, uv, u_i, tree, geometry, 4.0 * config.match_radius_px, 1.0, nf)
        if len(wide.matched_centroids) > len(mc):
            wc, ws = wide.matched_centroids, wide.matched_stars
            trial, _ = robust_solve(v_c[wc], u_i[ws], sigma[wc])
            again = check(trial.q_ic)
            if again.accepted and len(again.matched_centroids) > len(mc):
                final = again
                mc, ms = final.matched_centroids, final.matched_stars
                sol, keep = robust_solve(v_c[mc], u_i[ms], sigma[mc])
    # The binomial test assumes stars spread over the frame; in a tight cluster (the Pleiades,
    # the Hyades) chance matches are far likelier and roll is unconstrained. Ask the matched
    # stars to span a quarter of the image diagonal, and to still span it without any one of
    # them: a cluster identified with a wrong roll picks up the odd chance match far away
    # (the planar-triangle method, 1 px noise: 13 stars in a cluster and one chance match
    # passed the plain span test with a roll 1.3 deg off).
    span2 = span_without_one2(np.ascontiguousarray(uv[mc[keep]], dtype=float))
    if span2 < (0.25**2) * (geometry.width**2 + geometry.height**2):
        return None
    return Identification(
        Reason.OK,
        sol,
        mc[keep],
        ms[keep],
        hip[ms[keep]],
        final.mismatch_probability,
        0,
        geometry.fx,
        fitted,
    )


@njit(cache=True)
def candidate_fit(b_c: np.ndarray, r_i: np.ndarray, w: np.ndarray):
    """QUEST of a candidate's correspondences (weights ``w``) and its largest residual
    component ``max |R_ci r - b|``, in one compiled call (the plain statement:
    ``quest.quaternion(b_c, r_i, w, compiled=False)`` and ``np.abs(r_i @ quat_to_matrix(q) -
    b_c).max()``; a test compares them)."""
    q = quaternion_compiled(b_c, r_i, w)
    R = qmatrix_scaled(q)
    worst = 0.0
    for k in range(b_c.shape[0]):
        for j in range(3):
            p = r_i[k, 0] * R[0, j] + r_i[k, 1] * R[1, j] + r_i[k, 2] * R[2, j]
            worst = max(worst, abs(p - b_c[k, j]))
    return q, worst


def with_tried(found: Identification, tried: int) -> Identification:
    """``found`` with its count of candidates tried (no ``dataclasses.replace``: this is on the
    lost-in-space hot path)."""
    f = found
    return Identification(
        f.reason,
        f.solution,
        f.matched_centroids,
        f.matched_stars,
        f.matched_hip,
        f.mismatch_probability,
        tried,
        f.focal_px,
        f.focal_fitted,
    )


def sigmas(config: LisConfig, sigma_px, n: int, geometry: CameraGeometry) -> np.ndarray:
    sig = config.centroid_sigma_px if sigma_px is None else sigma_px
    return np.broadcast_to(np.asarray(sig, dtype=float), (n,)) / geometry.fx


def angle_matrix(v: np.ndarray) -> np.ndarray:
    """Pairwise angles (rad) of unit vectors ``(n, 3)``, from chords (accurate when small)."""
    d = np.linalg.norm(v[:, None, :] - v[None, :, :], axis=2)
    return 2.0 * np.arcsin(np.clip(d / 2.0, 0.0, 1.0))
