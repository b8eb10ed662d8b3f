"""What is in view: Sun, Earth and Moon exclusion angles, Earth occlusion, stray light.

A bright source closer to the boresight than its exclusion angle blinds the camera: the baffle
no longer attenuates its light enough. The stray-light model follows the usual description of
a baffle by its point-source transmittance falling log-linearly with off-axis angle (Liebe,
"Accuracy performance of star trackers - a tutorial", IEEE TAES 38(2), 2002, sec. on stray
light; Fernandez-Lopez et al. 2020 for CubeSat baffles): the background from a source at
off-axis angle ``theta`` is

    B(theta) = B_blind * 10 ** (-(theta - theta_excl) / decade_deg)   [e-/px/s]

with ``B_blind`` the rate that fills the full well in one exposure (the definition of being
blinded at the exclusion angle) and ``decade_deg`` the angle over which the baffle gains a
factor of ten. Across the image the background falls off away from the source at the same
rate per degree, so a source near the edge of exclusion leaves a gradient.

The Earth's angle is measured to its limb: ``theta_limb = angle(boresight, -r) - asin(R_E/|r|)``.
Stars within the Earth's disc (``angle(star, -r) < asin(R_E/|r|)``) are hidden behind it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citlalli.bounds import Range, bounded, check_bounds
from citlalli.errors import check_finite_fields
from citlalli.jit import njit
from citlalli.startracker.reasons import Reason

R_EARTH_M = 6378137.0


@dataclass(frozen=True)
class ExclusionConfig:
    """Exclusion half-angles (deg) from the boresight and the baffle's fall-off."""

    sun_deg: float = bounded(45.0, 0.0, 180.0)
    #: A scenario keeps the Earth's limb at least at the boresight's edge (a negative angle
    #: let it in).
    earth_limb_deg: float = bounded(25.0, -90.0, 180.0, scenario=Range(0.0, 180.0))
    moon_deg: float = bounded(12.0, 0.0, 180.0)
    decade_deg: float = bounded(4.0, 0.0, 90.0, lo_open=True)

    def __post_init__(self) -> None:
        check_finite_fields(self, "exclusion")
        check_bounds(self, "exclusion")


@dataclass(frozen=True)
class StraySource:
    """One bright source's geometry relative to the camera."""

    reason: Reason
    direction_c: np.ndarray  # unit vector to the source in c
    angle_deg: float  # off-axis angle (to the limb for the Earth)
    exclusion_deg: float

    @property
    def blinding(self) -> bool:
        return self.angle_deg < self.exclusion_deg


@dataclass(frozen=True)
class ViewGeometry:
    """Sources around the boresight and the Earth's disc, for one frame."""

    sources: tuple[StraySource, ...]
    earth_dir_c: np.ndarray | None  # unit vector to the Earth's centre in c
    earth_radius_rad: float

    @property
    def blinded_by(self) -> tuple[Reason, ...]:
        return tuple(s.reason for s in self.sources if s.blinding)

    def occluded(self, v_c: np.ndarray) -> np.ndarray:
        """Mask of directions (n, 3) in ``c`` hidden behind the Earth."""
        if self.earth_dir_c is None:
            return np.zeros(len(v_c), dtype=bool)
        return v_c @ self.earth_dir_c > math.cos(self.earth_radius_rad)


def view_geometry(
    R_ci: np.ndarray,
    config: ExclusionConfig,
    sun_i: np.ndarray | None = None,
    moon_i: np.ndarray | None = None,
    r_i: np.ndarray | None = None,
) -> ViewGeometry:
    """Angles of the Sun, Moon and Earth limb from the boresight.

    ``sun_i`` and ``moon_i`` are directions (any length) from the spacecraft, frame ``i``;
    ``r_i`` is the spacecraft's geocentric position (m). ``None`` leaves a source out.
    """
    sources = []
    for reason, vec, excl in (
        (Reason.SUN_IN_FOV, sun_i, config.sun_deg),
        (Reason.MOON_IN_FOV, moon_i, config.moon_deg),
    ):
        if vec is None:
            continue
        d = R_ci @ (np.asarray(vec, dtype=float) / np.linalg.norm(vec))
        sources.append(
            StraySource(reason, d, math.degrees(math.acos(max(-1.0, min(1.0, d[2])))), excl)
        )
    earth_dir = None
    earth_radius = 0.0
    if r_i is not None:
        r = np.asarray(r_i, dtype=float)
        rn = float(np.linalg.norm(r))
        earth_radius = math.asin(min(1.0, R_EARTH_M / rn))
        earth_dir = R_ci @ (-r / rn)
        limb = earth_limb_deg(np.ascontiguousarray(R_ci[2]), r)
        sources.append(StraySource(Reason.EARTH_IN_FOV, earth_dir, limb, config.earth_limb_deg))
    return ViewGeometry(tuple(sources), earth_dir, earth_radius)


@njit(cache=True)
def off_axis_deg(boresight_i: np.ndarray, v_i: np.ndarray) -> float:
    """Angle (deg) between the boresight and the direction ``v_i`` (any length)."""
    n = math.sqrt(v_i[0] ** 2 + v_i[1] ** 2 + v_i[2] ** 2)
    c = (boresight_i[0] * v_i[0] + boresight_i[1] * v_i[1] + boresight_i[2] * v_i[2]) / n
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


@njit(cache=True)
def earth_limb_deg(boresight_i: np.ndarray, r_i: np.ndarray) -> float:
    """Angle (deg) from the boresight to the Earth's limb, seen from geocentric ``r_i`` (m)."""
    rn = math.sqrt(r_i[0] ** 2 + r_i[1] ** 2 + r_i[2] ** 2)
    return off_axis_deg(boresight_i, -r_i) - math.degrees(math.asin(min(1.0, R_EARTH_M / rn)))


def stray_light_terms(
    view: ViewGeometry,
    config: ExclusionConfig,
    blind_rate_e_per_px_s: float,
    width: int,
    height: int,
    ifov_deg: float,
    cx: float,
    cy: float,
    negligible_e_per_px_s: float = 0.05,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Stray-light background (e-/px/s) as a sum of separable terms: pixel ``(row i, column
    j)`` gets ``sum_s cols[s, i] * rows[s, j]``, one term per source that is not below
    ``negligible_e_per_px_s`` everywhere in the frame. Each term is
    ``level 10^(k (u - cx) du) 10^(k (v - cy) dv)``: the baffle's attenuation falls by a decade
    every ``decade_deg`` off the exclusion angle, towards the source direction ``(du, dv)``.

    Returns ``cols`` (S, H), ``rows`` (S, W) (float32, S may be 0) and the value at the image
    centre.
    """
    cols, rows = [], []
    centre = 0.0
    half_span_deg = 0.5 * math.hypot(width, height) * ifov_deg
    u = np.arange(width, dtype=float)
    v = np.arange(height, dtype=float)
    for s in view.sources:
        level = blind_rate_e_per_px_s * 10.0 ** (
            -(s.angle_deg - s.exclusion_deg) / config.decade_deg
        )
        # Its brightest pixel is at most half the image diagonal closer to the source.
        if level * 10.0 ** (half_span_deg / config.decade_deg) < negligible_e_per_px_s:
            continue
        centre += level
        d = s.direction_c[:2]
        n = float(np.linalg.norm(d))
        if n < 1e-12:
            rows.append(np.ones(width))
            cols.append(np.full(height, level))
        else:
            du, dv = d / n
            k = ifov_deg / config.decade_deg  # decades per pixel towards the source
            rows.append(np.power(10.0, k * (u - cx) * du))
            cols.append(level * np.power(10.0, k * (v - cy) * dv))
    if not cols:
        return np.zeros((0, height), np.float32), np.zeros((0, width), np.float32), 0.0
    return np.array(cols, np.float32), np.array(rows, np.float32), centre
