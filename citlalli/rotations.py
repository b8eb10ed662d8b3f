"""Quaternions and rotations, in the one convention the whole project uses.

Conventions (``docs/conventions.md``):

* Hamilton quaternions, scalar first, ``q = [w, x, y, z]`` (MuJoCo's order), unit norm.
* ``q_ab`` rotates a vector's coordinates from frame ``b`` into frame ``a``:
  ``v_a = R_ab @ v_b``; composition is ``q_ac = q_ab ⊗ q_bc``.
* Attitude error is a body-frame rotation vector ``dtheta`` with
  ``q_true = q_est ⊗ Exp(dtheta)``.
* Kinematics: ``dq_ib/dt = 0.5 q_ib ⊗ [0, w_b]``.

All functions accept a single quaternion of shape ``(4,)`` or a stack ``(..., 4)``. The
formulas are the standard ones (Sola, "Quaternion kinematics for the error-state Kalman
filter", 2017, eqs. 12, 101, 115); they are tested against ``scipy.spatial.transform``.

>>> import numpy as np
>>> q = quat_from_axis_angle([0, 0, 1], np.pi / 2)
>>> np.round(rotate(q, [1.0, 0.0, 0.0]), 12) + 0.0
array([0., 1., 0.])
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def quat_multiply(p: ArrayLike, q: ArrayLike) -> Array:
    """Hamilton product ``p ⊗ q`` (scalar first)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    if p.shape == (4,) and q.shape == (4,):  # one product: Python floats, no array temporaries
        pw, px, py, pz = p.tolist()
        qw, qx, qy, qz = q.tolist()
        return np.array(
            [
                pw * qw - px * qx - py * qy - pz * qz,
                pw * qx + px * qw + py * qz - pz * qy,
                pw * qy - px * qz + py * qw + pz * qx,
                pw * qz + px * qy - py * qx + pz * qw,
            ]
        )
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conj(q: ArrayLike) -> Array:
    """Conjugate (the inverse of a unit quaternion): ``q_ba`` from ``q_ab``."""
    q = np.array(q, dtype=float)
    if q.shape == (4,):
        w, x, y, z = q.tolist()
        return np.array([w, -x, -y, -z])
    q[..., 1:] *= -1.0
    return q


def quat_normalize(q: ArrayLike) -> Array:
    """Unit-norm copy of ``q``."""
    q = np.asarray(q, dtype=float)
    if q.shape == (4,):
        w, x, y, z = q.tolist()
        n = math.sqrt(w * w + x * x + y * y + z * z)
        return np.array([w / n, x / n, y / n, z / n])
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_canonical(q: ArrayLike) -> Array:
    """Normalized ``q`` with the sign chosen so that ``w >= 0`` (for reporting and logging)."""
    q = np.asarray(q, dtype=float)
    if q.shape == (4,):
        w, x, y, z = q.tolist()
        n = math.sqrt(w * w + x * x + y * y + z * z)
        n = -n if w < 0.0 else n
        return np.array([w / n, x / n, y / n, z / n])
    q = quat_normalize(q)
    sign = np.where(q[..., :1] < 0.0, -1.0, 1.0)
    return q * sign


def quat_to_matrix(q: ArrayLike) -> Array:
    """Rotation matrix ``R_ab`` of ``q_ab`` (so ``v_a = R_ab @ v_b``)."""
    q = np.asarray(q, dtype=float)
    if q.shape == (4,):  # one matrix: Python floats (a fifth of the vectorized path's time)
        w, x, y, z = q.tolist()
        s = 2.0 / (w * w + x * x + y * y + z * z)
        return np.array(
            [
                [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
                [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
                [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)],
            ]
        )
    q = quat_normalize(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def matrix_to_quat(r: ArrayLike) -> Array:
    """Quaternion ``q_ab`` (``w >= 0``) of a rotation matrix ``R_ab`` (via SciPy; one matrix by
    Shepperd's method, J. Guid. Control 1(3), 1978, the branch on the largest diagonal term)."""
    r = np.asarray(r, dtype=float)
    if r.shape == (3, 3):
        return _matrix_to_quat_one(r)
    from scipy.spatial.transform import Rotation  # ~0.3 s to import: only for batches

    q = Rotation.from_matrix(r.reshape(-1, 3, 3)).as_quat(scalar_first=True)
    return quat_canonical(q).reshape(r.shape[:-2] + (4,))


def _matrix_to_quat_one(r: Array) -> Array:
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = r.tolist()
    tr = m00 + m11 + m22
    big = max(tr, m00, m11, m22)
    if big == tr:
        w = 0.5 * math.sqrt(max(0.0, 1.0 + tr))
        f = 0.25 / w
        q = (w, (m21 - m12) * f, (m02 - m20) * f, (m10 - m01) * f)
    elif big == m00:
        x = 0.5 * math.sqrt(max(0.0, 1.0 + m00 - m11 - m22))
        f = 0.25 / x
        q = ((m21 - m12) * f, x, (m01 + m10) * f, (m02 + m20) * f)
    elif big == m11:
        y = 0.5 * math.sqrt(max(0.0, 1.0 - m00 + m11 - m22))
        f = 0.25 / y
        q = ((m02 - m20) * f, (m01 + m10) * f, y, (m12 + m21) * f)
    else:
        z = 0.5 * math.sqrt(max(0.0, 1.0 - m00 - m11 + m22))
        f = 0.25 / z
        q = ((m10 - m01) * f, (m02 + m20) * f, (m12 + m21) * f, z)
    return quat_canonical(np.array(q))


def rotate(q_ab: ArrayLike, v_b: ArrayLike) -> Array:
    """Coordinates in frame ``a`` of a vector given in frame ``b``: ``R_ab @ v_b``."""
    return np.einsum("...ij,...j->...i", quat_to_matrix(q_ab), np.asarray(v_b, dtype=float))


def quat_from_axis_angle(axis: ArrayLike, angle_rad: float) -> Array:
    """Quaternion of a right-handed rotation by ``angle_rad`` about the unit ``axis``."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    h = 0.5 * angle_rad
    return np.concatenate([[np.cos(h)], np.sin(h) * axis])


def quat_exp(dtheta: ArrayLike) -> Array:
    """``Exp(dtheta)``: unit quaternion of the rotation vector ``dtheta`` (rad)."""
    v = np.asarray(dtheta, dtype=float)
    if v.shape == (3,):
        x, y, z = v.tolist()
        angle = math.sqrt(x * x + y * y + z * z)
        k = 0.5 - angle * angle / 48.0 if angle < 1e-8 else math.sin(0.5 * angle) / angle
        return np.array([math.cos(0.5 * angle), k * x, k * y, k * z])
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle with its series near zero.
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)
    return np.concatenate([np.cos(half), k * v], axis=-1)


def quat_log(q: ArrayLike) -> Array:
    """``Log(q)``: rotation vector (rad) of a unit quaternion, the short way round."""
    q = quat_canonical(q)
    if q.shape == (4,):
        w, x, y, z = q.tolist()
        s = math.sqrt(x * x + y * y + z * z)
        if s < 1e-12:
            k = 2.0 / (w if w != 0 else 1.0)
        else:
            k = 2.0 * math.atan2(s, min(1.0, w)) / s
        return np.array([k * x, k * y, k * z])
    w = np.clip(q[..., :1], -1.0, 1.0)
    xyz = q[..., 1:]
    s = np.linalg.norm(xyz, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-12
    k = np.where(small, 2.0 / np.where(w == 0, 1.0, w), angle / np.where(small, 1.0, s))
    return k * xyz


def attitude_error(q_true: ArrayLike, q_est: ArrayLike) -> Array:
    """Body-frame error rotation vector ``dtheta`` with ``q_true = q_est ⊗ Exp(dtheta)`` (rad)."""
    return quat_log(quat_multiply(quat_conj(q_est), q_true))


def quat_integrate(q_ib: ArrayLike, w_b: ArrayLike, dt: float) -> Array:
    """Exact propagation of ``dq/dt = 0.5 q ⊗ [0, w_b]`` for ``w_b`` constant over ``dt``."""
    return quat_normalize(quat_multiply(q_ib, quat_exp(np.asarray(w_b, dtype=float) * dt)))


def skew(v: ArrayLike) -> Array:
    """Cross-product matrix ``[v]x`` with ``skew(a) @ b == cross(a, b)``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
