"""What every identification strategy shares: the confirmation of a candidate.

A strategy proposes correspondences (image centroid ``ci[k]`` is table star ``si[k]``). The
confirmation solves them (SVD), screens the residuals, and then runs the shared verification
(:func:`citlalli.startracker.verify.verify`, binomial mismatch probability) and the shared
attitude solver (QUEST with outlier rejection) on every star the attitude predicts; the final
attitude is verified again, and its matched stars must span a quarter of the image diagonal
(a solution resting on a tight cluster does not constrain roll, and the binomial test's
uniform-density assumption fails there).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from citlalli.rotations import matrix_to_quat
from citlalli.startracker.attitude import quest, svd
from citlalli.startracker.attitude.robust import robust_solve
from citlalli.startracker.camera import CameraGeometry
from citlalli.startracker.identify import Identification, LisConfig
from citlalli.startracker.reasons import Reason
from citlalli.startracker.verify import verify


def confirm(
    ci,
    si,
    v_c: np.ndarray,
    uv: np.ndarray,
    geometry: CameraGeometry,
    u_i: np.ndarray,
    tree,
    hip: np.ndarray,
    config: LisConfig,
    sigma: np.ndarray,
    n_fitted: int | None = None,
) -> Identification | None:
    """Verify the candidate correspondences ``ci`` (centroids) -> ``si`` (table stars)."""
    ci, si = np.asarray(ci), np.asarray(si)
    A = svd.rotation(v_c[ci], u_i[si])  # R_ci
    resid = u_i[si] @ A.T - v_c[ci]
    if np.abs(resid).max() > 5.0 * config.match_radius_px / geometry.fx:
        return None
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

    ver = check(matrix_to_quat(A.T))
    if not ver.accepted:
        return None
    ref = quest.solve(
        v_c[ver.matched_centroids], u_i[ver.matched_stars], sigma[ver.matched_centroids]
    )
    ver2 = check(ref.q_ic)
    if ver2.accepted and len(ver2.matched_centroids) >= len(ver.matched_centroids):
        ver = ver2
    mc, ms = ver.matched_centroids, ver.matched_stars
    sol, keep = robust_solve(v_c[mc], u_i[ms], sigma[mc])
    # The attitude returned is the one verified: check the final solution once more.
    final = check(sol.q_ic)
    if not final.accepted:
        return None
    # The binomial test assumes stars spread over the frame; in a tight cluster (the Pleiades,
    # the Hyades) chance matches are far likelier and roll is unconstrained. Ask the matched
    # stars to span a quarter of the image diagonal.
    m_uv = uv[final.matched_centroids]
    span = (
        float(np.max(np.linalg.norm(m_uv[:, None] - m_uv[None], axis=2))) if len(m_uv) > 1 else 0.0
    )
    if span < 0.25 * float(np.hypot(geometry.width, geometry.height)):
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
    )


def with_tried(found: Identification, tried: int) -> Identification:
    return replace(found, candidates_tried=tried)


def sigmas(config: LisConfig, sigma_px, n: int, geometry: CameraGeometry) -> np.ndarray:
    sig = config.centroid_sigma_px if sigma_px is None else sigma_px
    return np.broadcast_to(np.asarray(sig, dtype=float), (n,)) / geometry.fx


def angle_matrix(v: np.ndarray) -> np.ndarray:
    """Pairwise angles (rad) of unit vectors ``(n, 3)``, from chords (accurate when small)."""
    d = np.linalg.norm(v[:, None, :] - v[None, :, :], axis=2)
    return 2.0 * np.arcsin(np.clip(d / 2.0, 0.0, 1.0))
