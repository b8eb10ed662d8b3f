"""Compiled single-quaternion arithmetic for the compiled loops (numba).

The same conventions and formulas as :mod:`citlalli.rotations` (scalar-first Hamilton
quaternions, ``q_ab`` maps frame ``b`` to frame ``a``, ``Exp``/``Log`` the rotation-vector maps),
on length-4 and length-3 arrays, for code that runs inside ``@njit`` functions, where the NumPy
versions cannot be called. ``tests/test_rotations.py`` checks each against its NumPy twin.
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.jit import njit


@njit(cache=True)
def qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q``."""
    out = np.empty(4)
    out[0] = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3]
    out[1] = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2]
    out[2] = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1]
    out[3] = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]
    return out


@njit(cache=True)
def qconj(q: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = q[0], -q[1], -q[2], -q[3]
    return out


@njit(cache=True)
def qnormalize(q: np.ndarray) -> np.ndarray:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q / n


@njit(cache=True)
def qexp(v: np.ndarray) -> np.ndarray:
    """``Exp(v)``: the unit quaternion of rotation vector ``v`` (rad)."""
    ang = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    f = 0.5 - ang * ang / 48.0 if ang < 1e-8 else math.sin(0.5 * ang) / ang
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = math.cos(0.5 * ang), f * v[0], f * v[1], f * v[2]
    return out


@njit(cache=True)
def qlog(q: np.ndarray) -> np.ndarray:
    """``Log(q)``: the rotation vector (rad) of a unit quaternion, the short way round."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        k = 2.0 / (w if w != 0.0 else 1.0)
    else:
        k = 2.0 * math.atan2(s, min(1.0, w)) / s
    out = np.empty(3)
    out[0], out[1], out[2] = k * x, k * y, k * z
    return out


@njit(cache=True)
def qmatrix_scaled(q: np.ndarray) -> np.ndarray:
    """:func:`qmatrix` of ``q`` normalized on the way (``s = 2 / |q|^2``): the arithmetic of
    :func:`citlalli.rotations.quat_to_matrix` for one quaternion, to the bit."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    s = 2.0 / (w * w + x * x + y * y + z * z)
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)
    R[1, 0], R[1, 1], R[1, 2] = s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)
    R[2, 0], R[2, 1], R[2, 2] = s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)
    return R


@njit(cache=True)
def qmatrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix ``R_ab`` of ``q_ab`` (``v_a = R_ab v_b``)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


@njit(cache=True)
def qrotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(q) v`` (frame ``b`` to ``a`` for ``q_ab``) without forming the matrix."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    # v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    cx, cy, cz = y * v[2] - z * v[1], z * v[0] - x * v[2], x * v[1] - y * v[0]
    out = np.empty(3)
    out[0] = v[0] + 2.0 * (w * cx + y * cz - z * cy)
    out[1] = v[1] + 2.0 * (w * cy + z * cx - x * cz)
    out[2] = v[2] + 2.0 * (w * cz + x * cy - y * cx)
    return out


@njit(cache=True)
def qerror(q_true: np.ndarray, q_est: np.ndarray) -> np.ndarray:
    """``Log(q_est^-1 ⊗ q_true)``: the attitude error (rad, body axes) of
    :func:`citlalli.rotations.attitude_error`."""
    return qlog(qmul(qconj(q_est), q_true))


# Small dense linear algebra (loops: numba's ``@`` calls BLAS, whose per-call overhead is
# several times the arithmetic of a 3 x 3 or 6 x 6 product).
@njit(cache=True)
def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B``."""
    n, k, m = A.shape[0], A.shape[1], B.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for p in range(k):
            a = A[i, p]
            if a != 0.0:
                for j in range(m):
                    out[i, j] += a * B[p, j]
    return out


@njit(cache=True)
def mmt(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B.T``."""
    n, k, m = A.shape[0], A.shape[1], B.shape[0]
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            s = 0.0
            for p in range(k):
                s += A[i, p] * B[j, p]
            out[i, j] = s
    return out


@njit(cache=True)
def mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A @ x``."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(A.shape[1]):
            s += A[i, j] * x[j]
        out[i] = s
    return out


@njit(cache=True)
def mtv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A.T @ x``."""
    out = np.zeros(A.shape[1])
    for i in range(A.shape[0]):
        xi = x[i]
        for j in range(A.shape[1]):
            out[j] += A[i, j] * xi
    return out


@njit(cache=True)
def inv3(A: np.ndarray) -> np.ndarray:
    """Inverse of a 3 x 3 matrix (adjugate); NaN if singular."""
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 0], A[1, 1], A[1, 2]
    g, h, k = A[2, 0], A[2, 1], A[2, 2]
    co0, co1, co2 = e * k - f * h, f * g - d * k, d * h - e * g
    det = a * co0 + b * co1 + c * co2
    out = np.empty((3, 3))
    if det == 0.0:
        out[:] = np.nan
        return out
    r = 1.0 / det
    out[0, 0], out[0, 1], out[0, 2] = co0 * r, (c * h - b * k) * r, (b * f - c * e) * r
    out[1, 0], out[1, 1], out[1, 2] = co1 * r, (a * k - c * g) * r, (c * d - a * f) * r
    out[2, 0], out[2, 1], out[2, 2] = co2 * r, (b * g - a * h) * r, (a * e - b * d) * r
    return out


@njit(cache=True)
def chol(A: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a symmetric positive-definite matrix; NaN if it is not."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = A[j, j]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not s > 0.0:
            return np.full((n, n), np.nan)
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = A[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            L[i, j] = s / L[j, j]
    return L


@njit(cache=True)
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` of 3-vectors."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(cache=True)
def dot(a: np.ndarray, b: np.ndarray) -> float:
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@njit(cache=True)
def spd_inv(A: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive-definite matrix (Cholesky, any size); NaN if it is
    not positive definite."""
    n = A.shape[0]
    L = chol(A)
    if np.isnan(L[0, 0]):
        return L
    # inv(L) by forward substitution, then inv(A) = inv(L)^T inv(L).
    Li = np.zeros((n, n))
    for c in range(n):
        Li[c, c] = 1.0 / L[c, c]
        for i in range(c + 1, n):
            s = 0.0
            for p in range(c, i):
                s -= L[i, p] * Li[p, c]
            Li[i, c] = s / L[i, i]
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for p in range(i, n):
                s += Li[p, i] * Li[p, j]
            out[i, j] = s
            out[j, i] = s
    return out
