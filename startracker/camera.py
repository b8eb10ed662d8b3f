"""The star camera's geometry: intrinsics, Brown-Conrady distortion, mount, pointing.

* Pinhole intrinsics ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` from a focal length and
  pixel pitch, or from a horizontal FOV and the resolution: ``fx = (W / 2) / tan(FOV_h / 2)``.
  ``(u, v)`` = (column, row) with the origin at the centre of the top-left pixel (OpenCV), so
  the optical centre of an ideal sensor is ``((W - 1) / 2, (H - 1) / 2)``.
* Distortion: Brown-Conrady ``(k1, k2, p1, p2, k3)`` exactly as OpenCV models it
  (``cv2.projectPoints``; inverted with ``cv2.undistortPoints``, iterated to convergence).
* Frames (``docs/conventions.md``): ``c`` is the OpenCV camera frame (+Z boresight, +X along
  columns, +Y along rows). The mount ``R_bc`` comes from the ``<camera>`` of the MuJoCo model
  (``citlalli.sim.model.camera_mount``) or is given; this module never imports MuJoCo.
* Pointing: ``(ra, dec, roll)`` <-> ``q_ic``. At roll 0 the boresight points at (ra, dec), image
  up (-v) is celestial north and image left (-u) is east, as the sky looks from inside the
  sphere. ``roll`` turns the camera right-handedly about its boresight:
  ``q_ic = q_ic(ra, dec, 0) ⊗ Exp(roll z)``, so the sky appears to turn by -roll in the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import cv2
import numpy as np

from citlalli import jit
from citlalli.errors import ConfigError, check_finite_fields, check_range, check_vector
from citlalli.jit import njit
from citlalli.rotations import (
    matrix_to_quat,
    quat_conj,
    quat_from_axis_angle,
    quat_multiply,
    quat_to_matrix,
)


@dataclass(frozen=True)
class CameraGeometry:
    """Intrinsics and distortion of a star camera. Build with :meth:`from_fov` or
    :meth:`from_focal_length`."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        check_finite_fields(self, "camera")
        check_range("camera.width", self.width, 1, 65536)
        check_range("camera.height", self.height, 1, 65536)
        check_range("camera.fx", self.fx, 0.0, None, lo_open=True)
        check_range("camera.fy", self.fy, 0.0, None, lo_open=True)
        check_vector("camera.distortion", self.distortion, 5)

    @classmethod
    def from_fov(
        cls,
        fov_deg: float,
        width: int,
        height: int,
        fov_v_deg: float | None = None,
        principal_offset_px: tuple[float, float] = (0.0, 0.0),
        distortion=(0.0, 0.0, 0.0, 0.0, 0.0),
    ) -> CameraGeometry:
        """From the horizontal FOV (deg); square pixels unless ``fov_v_deg`` is given."""
        check_range("fov_deg", fov_deg, 0.0, 180.0, lo_open=True, hi_open=True)
        _check_size(width, height)
        fx = (width / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
        if fov_v_deg is None:
            fy = fx
        else:
            check_range("fov_v_deg", fov_v_deg, 0.0, 180.0, lo_open=True, hi_open=True)
            fy = (height / 2.0) / math.tan(math.radians(fov_v_deg) / 2.0)
        return cls(
            width=int(width),
            height=int(height),
            fx=fx,
            fy=fy,
            cx=(width - 1) / 2.0 + principal_offset_px[0],
            cy=(height - 1) / 2.0 + principal_offset_px[1],
            distortion=tuple(float(x) for x in distortion),
        )

    @classmethod
    def from_focal_length(
        cls,
        focal_length_mm: float,
        pixel_pitch_um: float,
        width: int,
        height: int,
        principal_offset_px: tuple[float, float] = (0.0, 0.0),
        distortion=(0.0, 0.0, 0.0, 0.0, 0.0),
    ) -> CameraGeometry:
        """From the focal length (mm) and the pixel pitch (um)."""
        check_range("focal_length_mm", focal_length_mm, 0.0, None, lo_open=True)
        check_range("pixel_pitch_um", pixel_pitch_um, 0.0, None, lo_open=True)
        _check_size(width, height)
        f_px = focal_length_mm * 1e3 / pixel_pitch_um
        return cls(
            width=int(width),
            height=int(height),
            fx=f_px,
            fy=f_px,
            cx=(width - 1) / 2.0 + principal_offset_px[0],
            cy=(height - 1) / 2.0 + principal_offset_px[1],
            distortion=tuple(float(x) for x in distortion),
        )

    # derived ------------------------------------------------------------------------------
    @cached_property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """OpenCV order (k1, k2, p1, p2, k3)."""
        return np.asarray(self.distortion, dtype=float)

    @cached_property
    def has_distortion(self) -> bool:
        return any(d != 0.0 for d in self.distortion)

    @property
    def fov_deg(self) -> float:
        """Horizontal field of view (deg) of the pinhole model."""
        return math.degrees(2.0 * math.atan((self.width / 2.0) / self.fx))

    @property
    def fov_v_deg(self) -> float:
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.fy))

    @cached_property
    def half_diagonal_rad(self) -> float:
        """Angle from the boresight to the farthest image corner (rad), with a distortion margin."""
        if not self.has_distortion:  # pinhole: the corners' angles in closed form
            # (a lost-in-space solve with an unknown FOV asks this of hundreds of cameras)
            return pinhole_half_diagonal(self.fx, self.fy, self.cx, self.cy, self.width,
                                         self.height)  # fmt: skip
        corners = np.array(
            [
                [-0.5, -0.5],
                [self.width - 0.5, -0.5],
                [-0.5, self.height - 0.5],
                [self.width - 0.5, self.height - 0.5],
            ]
        )
        v = self.pixels_to_vectors(corners)
        return float(np.arccos(np.clip(v[:, 2], -1, 1)).max()) * 1.02

    @property
    def ifov_rad(self) -> float:
        """Instantaneous field of view of one pixel at the centre (rad)."""
        return 1.0 / self.fx

    def with_(self, **changes) -> CameraGeometry:
        return replace(self, **changes)

    def with_focal(self, fx: float, fy: float) -> CameraGeometry:
        """This camera with focal lengths ``fx``, ``fy`` (px): :meth:`with_` checking only
        the two (a lost-in-space solve with an unknown FOV makes hundreds of these)."""
        if not (math.isfinite(fx) and math.isfinite(fy) and fx > 0.0 and fy > 0.0):
            raise ConfigError("camera.fx, camera.fy", (fx, fy), "finite and > 0")
        out = object.__new__(CameraGeometry)
        d = out.__dict__  # the fields (a frozen dataclass's are plain instance attributes)
        for name in _FIELDS:
            d[name] = self.__dict__[name]
        d["fx"], d["fy"] = float(fx), float(fy)
        if "has_distortion" in self.__dict__:  # the one cached value the focal leaves alone
            d["has_distortion"] = self.__dict__["has_distortion"]
        return out

    # projection ---------------------------------------------------------------------------
    def project(self, v_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``(n, 2)`` of directions ``(n, 3)`` in ``c``, and a mask of those in front."""
        v = np.asarray(v_c, dtype=float).reshape(-1, 3)
        front = v[:, 2] > 1e-9
        uv = np.full((len(v), 2), np.nan)
        if front.any():
            pts = v[front]
            if self.has_distortion:
                img, _ = cv2.projectPoints(
                    pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.dist_coeffs
                )
                uv[front] = img.reshape(-1, 2)
            else:  # the same pinhole projection without OpenCV's per-call overhead
                uv[front, 0] = self.fx * pts[:, 0] / pts[:, 2] + self.cx
                uv[front, 1] = self.fy * pts[:, 1] / pts[:, 2] + self.cy
        return uv, front

    def pixels_to_vectors(self, uv: np.ndarray, compiled: bool = True) -> np.ndarray:
        """Unit vectors ``(n, 3)`` in ``c`` of pixel positions ``(n, 2)`` (undistorted). For
        a pinhole one compiled call (:func:`pinhole_rays`); ``compiled=False`` runs its
        NumPy statement (a test compares the two)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        if not self.has_distortion and compiled and jit.ENABLED:
            return pinhole_rays(uv, self.fx, self.fy, self.cx, self.cy)
        if self.has_distortion:
            crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
            xy = cv2.undistortPoints(
                uv.reshape(-1, 1, 2), self.K, self.dist_coeffs, None, None, None, crit
            )
            xy = xy.reshape(-1, 2)
        else:
            xy = (uv - (self.cx, self.cy)) / (self.fx, self.fy)
        v = np.ones((len(xy), 3))
        v[:, :2] = xy
        return v / np.sqrt(np.einsum("ij,ij->i", v, v))[:, None]

    def in_image(self, uv: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        u, v = uv[:, 0], uv[:, 1]
        with np.errstate(invalid="ignore"):
            return (
                (u >= -0.5 + margin_px)
                & (u <= self.width - 0.5 - margin_px)
                & (v >= -0.5 + margin_px)
                & (v <= self.height - 0.5 - margin_px)
            )


_FIELDS = tuple(f.name for f in fields(CameraGeometry))


@njit(cache=True)
def pinhole_half_diagonal(
    fx: float, fy: float, cx: float, cy: float, width: int, height: int
) -> float:
    """:attr:`CameraGeometry.half_diagonal_rad` of a pinhole camera: the angle (rad) from the
    boresight to the farthest corner of the image (pixel edges at ``-0.5`` and ``W - 0.5``),
    with a 2 % margin."""
    r = 0.0
    for x in (-0.5 - cx, width - 0.5 - cx):
        for y in (-0.5 - cy, height - 0.5 - cy):
            r = max(r, math.hypot(x / fx, y / fy))
    return math.atan(r) * 1.02


@njit(cache=True)
def pinhole_rays(uv: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Unit vectors ``(n, 3)`` of the pinhole rays through pixels ``uv`` (n, 2): ``(x, y, 1)``
    normalized, with ``x = (u - cx) / fx``, ``y = (v - cy) / fy``."""
    n = uv.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        x = (uv[k, 0] - cx) / fx
        y = (uv[k, 1] - cy) / fy
        r = math.sqrt(x * x + y * y + 1.0)
        out[k, 0], out[k, 1], out[k, 2] = x / r, y / r, 1.0 / r
    return out


def corner_radius_px(cx: float, cy: float, width: int, height: int) -> float:
    """The distance (px) from the principal point ``(cx, cy)`` to the farthest image corner,
    the corners taken at the pixel edges (``-0.5`` and ``W - 0.5``): the radius that
    normalizes a field position (vignetting, the PSF's growth).

    >>> corner_radius_px(1.5, 0.5, 4, 2)  # corners 2 px across and 1 px down: sqrt(5)
    2.23606797749979
    """
    return max(
        math.hypot(x, y)
        for x in (-0.5 - cx, width - 0.5 - cx)
        for y in (-0.5 - cy, height - 0.5 - cy)
    )


def _check_size(width: int, height: int) -> None:
    for name, value in (("width", width), ("height", height)):
        if not isinstance(value, int | np.integer) or isinstance(value, bool):
            check_range(name, value, 1, 65536)
        check_range(name, value, 1, 65536)


@dataclass(frozen=True)
class CameraMount:
    """Orientation of the camera frame ``c`` in the body frame: ``v_b = R_bc v_c``."""

    R_bc: np.ndarray = field(default_factory=lambda: np.eye(3))

    @classmethod
    def from_boresight(cls, boresight_b, up_b) -> CameraMount:
        """The mount whose boresight (``c`` +Z) is ``boresight_b`` and whose image's up
        (``c`` -Y) is ``up_b`` made orthogonal to it (body-frame vectors, normalized here):
        ``R_bc = [y × z, y, z]`` with ``z = boresight``, ``y = -up``."""
        z = np.asarray(boresight_b, dtype=float)
        z = z / np.linalg.norm(z)
        up = np.asarray(up_b, dtype=float)
        y = -(up - z * float(z @ up))
        y = y / np.linalg.norm(y)
        return cls(np.stack([np.cross(y, z), y, z], axis=1))

    @property
    def q_bc(self) -> np.ndarray:
        return matrix_to_quat(self.R_bc)

    def q_ic(self, q_ib: np.ndarray) -> np.ndarray:
        """Camera attitude from the body's: ``q_ic = q_ib ⊗ q_bc``."""
        return quat_multiply(q_ib, self.q_bc)

    def q_ib(self, q_ic: np.ndarray) -> np.ndarray:
        """Body attitude from the camera's: ``q_ib = q_ic ⊗ q_cb`` (reported with ``w >= 0``)."""
        q = quat_multiply(q_ic, quat_conj(self.q_bc))
        return q if q[0] >= 0 else -q

    def cov_b(self, P_c: np.ndarray) -> np.ndarray:
        """An attitude covariance about the camera axes, about the body axes."""
        return self.R_bc @ np.asarray(P_c) @ self.R_bc.T

    def w_c(self, w_b: np.ndarray) -> np.ndarray:
        return self.R_bc.T @ np.asarray(w_b, dtype=float)


def q_ic_from_pointing(ra_deg: float, dec_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """Camera attitude ``q_ic`` for a boresight at (ra, dec) and a roll (deg); see module doc."""
    check_range("ra_deg", ra_deg)
    check_range("dec_deg", dec_deg, -90.0, 90.0)
    check_range("roll_deg", roll_deg)
    a, d = math.radians(ra_deg), math.radians(dec_deg)
    z = np.array([math.cos(d) * math.cos(a), math.cos(d) * math.sin(a), math.sin(d)])
    north = np.array([-math.sin(d) * math.cos(a), -math.sin(d) * math.sin(a), math.cos(d)])
    if abs(dec_deg) == 90.0:  # at a pole, "north" is the direction towards ra on the sphere
        north = np.array(
            [
                -math.copysign(1.0, dec_deg) * math.cos(a),
                -math.copysign(1.0, dec_deg) * math.sin(a),
                0.0,
            ]
        )
    y = -north
    x = np.cross(y, z)
    q0 = matrix_to_quat(np.stack([x, y, z], axis=1))
    return quat_multiply(q0, quat_from_axis_angle([0.0, 0.0, 1.0], math.radians(roll_deg)))


def pointing_from_q_ic(q_ic: np.ndarray) -> tuple[float, float, float]:
    """``(ra_deg in [0, 360), dec_deg, roll_deg in (-180, 180])`` of a camera attitude."""
    (_, y0, z0), (_, y1, z1), (_, y2, z2) = quat_to_matrix(q_ic).tolist()
    a = math.atan2(z1, z0)
    dec = math.degrees(math.asin(max(-1.0, min(1.0, z2))))
    ra = math.degrees(a) % 360.0
    # The roll-0 frame's y axis (-north, as in q_ic_from_pointing), from the rounded angles.
    a = math.radians(ra)
    d = math.radians(dec)
    if abs(dec) == 90.0:
        s = math.copysign(1.0, dec)
        n0, n1, n2 = s * math.cos(a), s * math.sin(a), 0.0
    else:
        n0, n1, n2 = math.sin(d) * math.cos(a), math.sin(d) * math.sin(a), -math.cos(d)
    # roll: angle of y about z from the roll-0 frame's y
    c0, c1, c2 = n1 * y2 - n2 * y1, n2 * y0 - n0 * y2, n0 * y1 - n1 * y0
    roll = math.degrees(math.atan2(c0 * z0 + c1 * z1 + c2 * z2, n0 * y0 + n1 * y1 + n2 * y2))
    return ra, dec, roll
