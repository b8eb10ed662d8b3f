"""The star tracker's messages: the frame the camera reads out, and the tracker's answer.

They are the contract between the simulator and any star tracker, built-in or a plugin
(``docs/plugins.md``), and what the recording logs. Frames and units follow
``docs/conventions.md``: ``i`` inertial (ICRF), ``b`` body, ``c`` camera (OpenCV: +Z boresight,
+X along columns, +Y along rows); quaternions Hamilton, scalar first, ``q_ab`` maps ``b``
coordinates into ``a``; pixels ``(u, v)`` = (column, row) from the centre of the top-left pixel.
Times are seconds since the scenario's epoch.

The same content crosses a process boundary in the wire protocol of
:mod:`citlalli.startracker.wire`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from citlalli.startracker.camera import CameraGeometry, CameraMount
from citlalli.startracker.modes import Mode
from citlalli.startracker.reasons import Reason


@dataclass(frozen=True)
class StarFrame:
    """One read-out of the star camera, with what the spacecraft knows as it arrives.

    Attributes
    ----------
    t
        Time of validity: mid-exposure (s).
    exposure_s
        Exposure time (s); the exposure runs over ``[t_start, t_end]``.
    image
        ``(height, width)`` pixels, uint16, in DN (after the ADC, bias included).
    gain_e_per_dn
        Conversion gain (electrons per DN).
    saturation_dn
        The top of the pixels' range (DN): full well or ADC, whichever comes first.
    camera
        Intrinsics and distortion as calibrated (what a tracker should assume; the true optics
        may differ by the scenario's dispersions).
    mount
        Camera mount on the body as calibrated (``R_bc``).
    w_b
        The gyro's latest measured body rate (rad/s, ``b``; its bias is not removed), or None.
    prior_q_ib, prior_P_b
        The estimator's attitude at ``t`` and its covariance (rad^2, about ``b`` axes), or
        None before the estimator has started. A tracker may use them or ignore them.
    sun_i, moon_i
        Directions (any length) of the Sun and the Moon from the spacecraft, ``i``, or None.
    r_i
        The spacecraft's geocentric position (m, ``i``), or None.
    v_obs_i_m_s
        The observer's barycentric velocity (m/s, ``i`` axes: the Earth's plus the
        spacecraft's), for the aberration correction, or None (not corrected).
    """

    t: float
    exposure_s: float
    image: np.ndarray
    gain_e_per_dn: float
    saturation_dn: float
    camera: CameraGeometry
    mount: CameraMount
    w_b: np.ndarray | None = None
    prior_q_ib: np.ndarray | None = None
    prior_P_b: np.ndarray | None = None
    sun_i: np.ndarray | None = None
    moon_i: np.ndarray | None = None
    r_i: np.ndarray | None = None
    v_obs_i_m_s: np.ndarray | None = None

    @property
    def t_start(self) -> float:
        """Start of the exposure (s)."""
        return self.t - 0.5 * self.exposure_s

    @property
    def t_end(self) -> float:
        """End of the exposure (s)."""
        return self.t + 0.5 * self.exposure_s


@dataclass(frozen=True)
class TrackerOutput:
    """One frame's answer.

    Attributes
    ----------
    t
        Time of validity (s): the frame's mid-exposure.
    mode
        The mode that processed this frame (the tracker's ``mode`` attribute tells the mode
        it is in afterwards).
    reason
        Why the frame gave an attitude (``Reason.OK``) or did not.
    q_ic, q_ib
        The measured camera and body attitudes (``q_ib = q_ic ⊗ q_cb``), or None.
    P_c
        The attitude covariance (rad^2) about the camera axes: cross-boresight x, y and roll
        z, of the error ``q_true = q_meas ⊗ Exp(dtheta_c)``; or None.
    matched
        Number of identified stars; ``matched_hip`` their Hipparcos numbers (or the catalogue
        ids a plugin uses), ``matched_uv`` their centroids (px).
    centroids_uv
        Every centroid the tracker extracted (px), for the recording.
    rms_arcsec
        RMS residual of the matched stars (arcsec), or None.
    process_ms
        The tracker's compute time for this frame (ms).
    latency_s
        The delay after ``t`` at which the loop applies this output (s); None (the default):
        the scenario's ``[star_tracker] latency_s``. The loop clips it to the tracker's
        ``max_latency_s`` (``citlalli.scenarios.interfaces.DeclaresMaxLatency``) and says so.
    """

    t: float
    mode: Mode
    reason: Reason
    q_ic: np.ndarray | None = None
    q_ib: np.ndarray | None = None
    P_c: np.ndarray | None = None
    matched: int = 0
    matched_hip: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    centroids_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    matched_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    rms_arcsec: float | None = None
    process_ms: float = 0.0
    latency_s: float | None = None

    @property
    def valid(self) -> bool:
        return self.reason is Reason.OK

    @classmethod
    def solution(
        cls,
        frame: StarFrame,
        mode: Mode,
        q_ic: np.ndarray,
        P_c: np.ndarray,
        latency_s: float,
        process_ms: float = 0.0,
        **kw,
    ) -> TrackerOutput:
        """A valid output for ``frame`` from a camera attitude (``q_ib`` from its mount)."""
        q_ic = np.asarray(q_ic, float)
        return cls(
            frame.t,
            mode,
            Reason.OK,
            q_ic,
            frame.mount.q_ib(q_ic),
            np.asarray(P_c, float),
            process_ms=process_ms,
            latency_s=latency_s,
            **kw,
        )
