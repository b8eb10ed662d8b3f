"""Camera calibration from identified stars (seed IUST paper; Samaan, Mortari & Junkins 2001).

Two estimators of the intrinsics (focal length ``f``, principal point ``(cx, cy)``, radial
``k1``):

* :func:`calibrate_from_angles`, attitude-free, the IUST note's method: the angle between two
  stars does not depend on the attitude, so the measured directions ``W_i`` (from pixels through
  the intrinsics) must satisfy ``W_i . W_j = V_i . V_j`` for the catalogue directions ``V``.
  The intrinsics minimize ``sum_{i<j} (W_i . W_j - V_i . V_j)^2``.
* :func:`refine_camera`, reprojection: attitude and intrinsics together minimize the pixel
  residuals between the centroids and the projected catalogue stars.
* :func:`refine_focal`, the same reprojection fit for the focal length of a pinhole camera by
  Gauss-Newton with the analytic Jacobian (what a lost-in-space solve with an approximate
  FOV runs after every identification: ~0.2 ms, against ~5 ms for the general fit).

Both use ``scipy.optimize.least_squares``. With few or clustered stars the principal point and
``k1`` are poorly observable: fit only ``f`` (the default) unless there are >= 10 stars spread
over the frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from citlalli.errors import ConfigError
from citlalli.rotations import quat_exp, quat_multiply, quat_normalize, quat_to_matrix
from citlalli.startracker.camera import CameraGeometry

PARAMS = ("f", "c", "k1")


@dataclass(frozen=True)
class Calibration:
    """A fitted camera and how well it fits."""

    geometry: CameraGeometry
    q_ic: np.ndarray | None
    rms_px: float
    n_stars: int


def _apply(geometry: CameraGeometry, x: np.ndarray, fit: tuple[str, ...]) -> CameraGeometry:
    k = 0
    changes = {}
    if "f" in fit:
        s = x[k]
        changes.update(fx=geometry.fx * s, fy=geometry.fy * s)
        k += 1
    if "c" in fit:
        changes.update(cx=geometry.cx + x[k], cy=geometry.cy + x[k + 1])
        k += 2
    if "k1" in fit:
        d = list(geometry.distortion)
        d[0] = x[k]
        changes.update(distortion=tuple(d))
    return geometry.with_(**changes)


def _x0(geometry: CameraGeometry, fit: tuple[str, ...]) -> list[float]:
    x = []
    if "f" in fit:
        x.append(1.0)
    if "c" in fit:
        x += [0.0, 0.0]
    if "k1" in fit:
        x.append(geometry.distortion[0])
    return x


def _check_fit(fit) -> tuple[str, ...]:
    fit = tuple(fit)
    for p in fit:
        if p not in PARAMS:
            raise ConfigError("calibration.fit", p, "a subset of f, c, k1")
    return fit


def calibrate_from_angles(
    uv: np.ndarray, r_i: np.ndarray, geometry: CameraGeometry, fit=("f", "c")
) -> Calibration:
    """Intrinsics from inter-star angles (``W_i . W_j = V_i . V_j``), no attitude needed."""
    fit = _check_fit(fit)
    uv, r_i = np.asarray(uv, float), np.asarray(r_i, float)
    iu, ju = np.triu_indices(len(uv), 1)
    ref = np.sum(r_i[iu] * r_i[ju], axis=1)

    def resid(x):
        w = _apply(geometry, x, fit).pixels_to_vectors(uv)
        # 1 - cos is ~ angle^2 / 2: scale by the angle so residuals are ~ radians.
        return (np.sum(w[iu] * w[ju], axis=1) - ref) / np.sqrt(np.maximum(1.0 - ref, 1e-12))

    from scipy.optimize import least_squares  # ~0.15 s to import: only where it runs

    res = least_squares(resid, _x0(geometry, fit), method="lm" if len(iu) > 3 else "trf")
    g = _apply(geometry, res.x, fit)
    rms_rad = float(np.sqrt(np.mean(res.fun**2)))
    return Calibration(g, None, rms_rad * g.fx, len(uv))


#: Gauss-Newton iterations of a focal-length refit (:func:`refine_focal`).
FOCAL_ITERATIONS = 8


def refine_focal(
    uv: np.ndarray,
    r_i: np.ndarray,
    q_ic: np.ndarray,
    geometry: CameraGeometry,
    iterations: int = FOCAL_ITERATIONS,
    compiled: bool = True,
) -> Calibration:
    """:func:`refine_camera` with ``fit=("f",)`` for a pinhole ``geometry`` (no distortion):
    the attitude and a common scale of ``fx, fy`` minimizing the pixel residuals, by
    Gauss-Newton. With ``c = R_ic^T r`` the star in the camera frame, ``u = fx c_x / c_z +
    cx``, ``v = fy c_y / c_z + cy``; a small rotation ``dtheta`` of the attitude changes ``c``
    by ``[c x] dtheta`` and the scale ``s`` multiplies ``fx``, ``fy``. The test compares it with
    :func:`refine_camera`; ``compiled=False`` runs the NumPy statement of the compiled
    iterations (the test compares those too)."""
    if geometry.has_distortion:
        return refine_camera(uv, r_i, q_ic, geometry, fit=("f",))
    uv, r_i = np.asarray(uv, float), np.asarray(r_i, float)
    q = np.asarray(q_ic, float)
    fx, fy, cx, cy = geometry.fx, geometry.fy, geometry.cx, geometry.cy
    if compiled:
        from citlalli.startracker.calibration_kernels import focal_gauss_newton

        q, fx, fy, rms = focal_gauss_newton(
            np.ascontiguousarray(uv), np.ascontiguousarray(r_i), q.copy(), fx, fy, cx, cy,
            int(iterations),
        )  # fmt: skip
        return Calibration(geometry.with_focal(fx, fy), q, float(rms), len(uv))
    n = len(uv)
    J = np.zeros((2 * n, 4))
    for _ in range(iterations):
        c = r_i @ quat_to_matrix(q)
        iz = 1.0 / c[:, 2]
        a, b = c[:, 0] * iz, c[:, 1] * iz
        res = np.concatenate([uv[:, 0] - (fx * a + cx), uv[:, 1] - (fy * b + cy)])
        # d(u, v)/dc, then dc/dtheta = [c x]: rows (0, -cz, cy), (cz, 0, -cx), (-cy, cx, 0).
        du = np.stack([fx * iz, np.zeros(n), -fx * a * iz], axis=1)
        dv = np.stack([np.zeros(n), fy * iz, -fy * b * iz], axis=1)
        cxm = np.zeros((n, 3, 3))
        cxm[:, 0, 1], cxm[:, 0, 2] = -c[:, 2], c[:, 1]
        cxm[:, 1, 0], cxm[:, 1, 2] = c[:, 2], -c[:, 0]
        cxm[:, 2, 0], cxm[:, 2, 1] = -c[:, 1], c[:, 0]
        J[:n, :3] = np.einsum("nk,nkj->nj", du, cxm)
        J[n:, :3] = np.einsum("nk,nkj->nj", dv, cxm)
        J[:n, 3], J[n:, 3] = fx * a, fy * b  # d/ds of s fx a, s fy b at s = 1
        step = np.linalg.solve(J.T @ J, J.T @ res)  # 4 x 4 normal equations
        q = quat_normalize(quat_multiply(q, quat_exp(step[:3])))
        fx, fy = fx * (1.0 + step[3]), fy * (1.0 + step[3])
        if np.abs(step).max() < 1e-11:  # 1e-11 rad, a 1e-11 scale: converged
            break
    g = geometry.with_focal(fx, fy)
    pred, _ = g.project(r_i @ quat_to_matrix(q))
    rms = float(np.sqrt(np.mean(np.sum((pred - uv) ** 2, axis=1))))
    return Calibration(g, q, rms, n)


def refine_camera(
    uv: np.ndarray, r_i: np.ndarray, q_ic: np.ndarray, geometry: CameraGeometry, fit=("f",)
) -> Calibration:
    """Attitude and intrinsics minimizing the reprojection error (pixels)."""
    fit = _check_fit(fit)
    uv, r_i = np.asarray(uv, float), np.asarray(r_i, float)
    n_att = 3

    def model(x):
        q = quat_multiply(q_ic, quat_exp(x[:n_att]))
        g = _apply(geometry, x[n_att:], fit)
        pred, _ = g.project(r_i @ quat_to_matrix(q))
        return pred, q, g

    def resid(x):
        pred, _, _ = model(x)
        return (pred - uv).ravel()

    x0 = np.concatenate([np.zeros(3), _x0(geometry, fit)])
    from scipy.optimize import least_squares

    res = least_squares(resid, x0, method="lm" if 2 * len(uv) > len(x0) else "trf")
    _, q, g = model(res.x)
    rms = float(np.sqrt(np.mean(res.fun.reshape(-1, 2) ** 2) * 2))
    return Calibration(g, quat_normalize(q), rms, len(uv))
