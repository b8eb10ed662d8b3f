"""The lens from the matched stars of all photos together: focal length, principal point and
Brown-Conrady distortion.

A star's catalogue direction ``u_i`` is seen at ``uv = project(K, d, R_ci,p u_i)``, OpenCV's
projection with intrinsics ``K`` (``fx = fy = f``: square pixels), distortion
``d = (k1, k2, p1, p2, k3)`` and photo ``p``'s attitude; every photo has its own attitude, the
camera is shared (the bundle adjustment of Hartley & Zisserman, *Multiple View Geometry*, 2nd
ed., 2004, ch. 18, for a camera at infinity from its targets). ``scipy.optimize.least_squares``
minimizes the pixel residuals (Huber loss at 3 sigma, for a wrong match); the 1-sigma errors
are ``sqrt(diag((J^T J)^-1) s^2)`` at the solution with ``s`` the residuals' RMS.

Which terms are fitted follows the stars: the focal length always, the principal point and
``k1`` from ``MIN_CENTRE_STARS``, ``k2`` from ``MIN_K2_STARS``, the tangential ``p1``, ``p2``
from ``MIN_TANGENTIAL_STARS`` (spread over the frame); ``k3`` is left 0 (a star camera's field
does not reach where it matters, and it trades with ``k2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from citlalli.errors import ConfigError
from citlalli.rotations import matrix_to_quat, quat_to_matrix
from citlalli.startracker.camera import CameraGeometry

MIN_FOCAL_STARS = 6
MIN_CENTRE_STARS = 20
MIN_K2_STARS = 150
MIN_TANGENTIAL_STARS = 300


@dataclass(frozen=True)
class GeometryFit:
    """The fitted lens, each photo's attitude ``q_ic``, errors (px; distortion unitless) and
    the residuals (px)."""

    geometry: CameraGeometry
    q_ic: tuple[np.ndarray, ...]
    fitted: tuple[str, ...]
    errors: dict[str, float]
    rms_px: float
    residuals_px: tuple[np.ndarray, ...]  # (n_p, 2) per photo
    n_stars: int


def fit_geometry(
    uv: list[np.ndarray],
    u_i: list[np.ndarray],
    q_ic: list[np.ndarray],
    start: CameraGeometry,
    terms: tuple[str, ...] | None = None,
) -> GeometryFit:
    """Fit the lens to matched stars (module docstring); ``terms`` overrides the choice of
    terms (any of ``f``, ``c``, ``k1``, ``k2``, ``p``; ``()``: the attitudes alone)."""
    from scipy.optimize import least_squares

    n = sum(len(x) for x in uv)
    if n < MIN_FOCAL_STARS:
        raise ConfigError(
            "geometry", f"{n} matched stars", f"at least {MIN_FOCAL_STARS} for the focal length"
        )
    if terms is None:
        terms = ("f",)
        if n >= MIN_CENTRE_STARS:
            terms += ("c", "k1")
        if n >= MIN_K2_STARS:
            terms += ("k2",)
        if n >= MIN_TANGENTIAL_STARS:
            terms += ("p",)
    n_p = len(uv)
    rvecs0 = []
    for q in q_ic:
        R_ci = quat_to_matrix(np.asarray(q, float)).T
        rvecs0.append(cv2.Rodrigues(R_ci)[0].ravel())
    names, x0 = [], []
    if "f" in terms:
        names.append("f")
        x0.append(start.fx)
    if "c" in terms:
        names += ["cx", "cy"]
        x0 += [start.cx, start.cy]
    for t in ("k1", "k2"):
        if t in terms:
            names.append(t)
            x0.append(start.distortion[0 if t == "k1" else 1])
    if "p" in terms:
        names += ["p1", "p2"]
        x0 += [start.distortion[2], start.distortion[3]]
    n_cam = len(names)
    x0 = np.concatenate([x0, np.concatenate(rvecs0)])
    ix = {k: i for i, k in enumerate(names)}
    pts = [np.asarray(u, float).reshape(-1, 1, 3) for u in u_i]
    obs = [np.asarray(x, float) for x in uv]

    def camera(x):
        f = x[ix["f"]] if "f" in ix else start.fx
        cx = x[ix["cx"]] if "cx" in ix else start.cx
        cy = x[ix["cy"]] if "cy" in ix else start.cy
        d = list(start.distortion)
        for k, j in (("k1", 0), ("k2", 1), ("p1", 2), ("p2", 3)):
            if k in ix:
                d[j] = x[ix[k]]
        return f, cx, cy, d

    def resid(x):
        f, cx, cy, d = camera(x)
        K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
        out = []
        for p in range(n_p):
            rv = x[n_cam + 3 * p : n_cam + 3 * p + 3]
            img, _ = cv2.projectPoints(pts[p], rv, np.zeros(3), K, np.asarray(d, float))
            out.append((img.reshape(-1, 2) - obs[p]).ravel())
        return np.concatenate(out)

    scale = np.concatenate(
        [[start.fx * 1e-3 if k == "f" else 1.0 for k in names], np.full(3 * n_p, 1e-4)]
    )
    res = least_squares(resid, x0, x_scale=scale, loss="huber", f_scale=1.0)
    s = 1.4826 * float(np.median(np.abs(res.fun)))
    res = least_squares(resid, res.x, x_scale=scale, loss="huber", f_scale=max(3 * s, 0.05))
    J = res.jac
    dof = max(len(res.fun) - len(res.x), 1)
    s2 = float(np.sum(res.fun**2) / dof)
    cov = np.linalg.pinv(J.T @ J) * s2
    err = np.sqrt(np.maximum(np.diag(cov), 0.0))
    f, cx, cy, d = camera(res.x)
    geometry = CameraGeometry(
        width=start.width, height=start.height, fx=float(f), fy=float(f), cx=float(cx),
        cy=float(cy), distortion=tuple(float(v) for v in d),
    )  # fmt: skip
    qs = []
    for p in range(n_p):
        R_ci, _ = cv2.Rodrigues(res.x[n_cam + 3 * p : n_cam + 3 * p + 3])
        q = matrix_to_quat(R_ci.T)
        qs.append(q if q[0] >= 0 else -q)
    errors = {k: float(err[i]) for k, i in ix.items()}
    r = res.fun.reshape(-1, 2)
    splits = np.cumsum([len(o) for o in obs])[:-1]
    return GeometryFit(
        geometry=geometry, q_ic=tuple(qs), fitted=tuple(names), errors=errors,
        rms_px=float(math.sqrt(np.mean(np.sum(r**2, axis=1)))),
        residuals_px=tuple(np.split(r, splits)), n_stars=n,
    )  # fmt: skip
