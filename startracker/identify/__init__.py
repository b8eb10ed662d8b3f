"""Lost-in-space star identification: a small strategy interface and its implementations.

An identifier turns centroids (unit vectors in ``c`` and pixels) into star identities and an
attitude with no prior. Every strategy shares the same verification
(:mod:`citlalli.startracker.verify`) and attitude solver (:mod:`citlalli.startracker.attitude`):
a strategy only proposes candidate correspondences.

Strategies: ``tetra`` (default: hashed 4-star patterns, :mod:`.tetra`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from citlalli.errors import check_finite_fields, check_range
from citlalli.startracker.attitude import AttitudeSolution
from citlalli.startracker.reasons import Reason


@dataclass(frozen=True)
class LisConfig:
    """Settings of lost-in-space identification common to the strategies."""

    # Brightest centroids patterns are formed from (in order of their faintest member, so
    # the 13th-16th are reached only when the 12 brightest give nothing: on the hard sets,
    # 30 % dropped and 5 false, 12 left 1-2 frames in 500 unsolved at 15-30 deg).
    pattern_stars: int = 16
    ratio_tolerance: float = 0.006  # max error of an edge ratio
    #: A pattern's ratio tolerance: this many times its centroids' predicted error (px) over
    #: its longest edge (px), between ``ratio_tolerance_min`` and ``ratio_tolerance`` (0: the
    #: fixed ``ratio_tolerance``). An edge ratio errs by ~1.6 sigma / edge; 5 covers the
    #: largest of the five at ~3 sigma (a few true patterns in a hundred are missed; a solve
    #: needs one). Against 7 and 0.003: the same success in every ``bench lis`` row, 2 px
    #: noise 299 / 300 either way, the 8 deg hard set 14 % faster at the median.
    ratio_sigmas: float = 5.0
    ratio_tolerance_min: float = 0.002
    fov_tolerance: float = 0.12  # relative, when the focal length is known
    match_radius_px: float = 3.0
    mismatch_threshold: float = 1e-5
    max_candidates: int = 400  # verification attempts before giving up
    centroid_sigma_px: float = 0.3  # per-axis centroid noise assumed for the covariance

    def __post_init__(self) -> None:
        check_finite_fields(self, "lis")
        check_range("lis.pattern_stars", self.pattern_stars, 4, 64)
        check_range("lis.ratio_tolerance", self.ratio_tolerance, 0.0, 0.5, lo_open=True)
        check_range("lis.ratio_sigmas", self.ratio_sigmas, 0.0, 100.0)
        check_range("lis.ratio_tolerance_min", self.ratio_tolerance_min, 0.0, self.ratio_tolerance)
        check_range("lis.fov_tolerance", self.fov_tolerance, 0.0, 1.0)
        check_range("lis.match_radius_px", self.match_radius_px, 0.0, 1000.0, lo_open=True)
        check_range("lis.mismatch_threshold", self.mismatch_threshold, 0.0, 1.0, lo_open=True)
        check_range("lis.max_candidates", self.max_candidates, 1, 10**7)
        check_range("lis.centroid_sigma_px", self.centroid_sigma_px, 0.0, 100.0, lo_open=True)


@dataclass(frozen=True)
class Identification:
    """What lost-in-space found (or why not)."""

    reason: Reason
    solution: AttitudeSolution | None = None
    matched_centroids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.intp))
    matched_stars: np.ndarray = field(
        default_factory=lambda: np.zeros(0, np.intp)
    )  # star-table rows
    matched_hip: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    mismatch_probability: float = 1.0
    candidates_tried: int = 0
    focal_px: float | None = None
    #: True if ``focal_px`` was fitted to every matched star (and the matches made with it),
    #: not only estimated from the candidate pattern.
    focal_fitted: bool = False

    @property
    def ok(self) -> bool:
        return self.reason is Reason.OK


class Identifier(Protocol):
    """A lost-in-space strategy."""

    name: str
    #: True if it needs the focal length: its look-up keys are angular distances, so an
    #: approximate FOV is treated as calibrated. False for scale-invariant keys (tetra's edge
    #: ratios), which also estimate the FOV.
    needs_focal_length: bool

    def identify(
        self, v_c: np.ndarray, uv: np.ndarray, geometry, config: LisConfig, focal_known: bool = True
    ) -> Identification: ...
