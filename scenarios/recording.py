"""A run's recording in rerun (0.41): 3D spacecraft, star frames, errors with 3-sigma, modes.

One ``.rrd`` per run, written as the run goes (``RecordingStream.save``), with a default
blueprint: the 3D view (bus, wheels, boresight, Sun and Earth directions, true and estimated
axes), the star image with centroids and identified HIP ids, time series of the attitude
error with the MEKF's +-3 sigma, the bias estimate against truth, wheel speeds and torques,
and the tracker's mode and reason. Star images are 8-bit JPEG (quality 80) and logged every
``image_every`` frames, so an hour at 5 Hz stays well under 500 MB.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb


def _xyzw(q: np.ndarray) -> list[float]:
    return [float(q[1]), float(q[2]), float(q[3]), float(q[0])]


class Recorder:
    """Writes one run to an ``.rrd`` file."""

    def __init__(
        self,
        path: str | Path,
        name: str,
        bus_size_m,
        wheel_axes_b: np.ndarray,
        R_bc: np.ndarray,
        wheel_mounts=None,
    ):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream("citlalli", recording_id=f"citlalli-{name}")
        blueprint = rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(
                    rrb.Spatial3DView(origin="/world", name="spacecraft"),
                    rrb.Spatial2DView(origin="/camera", name="star camera"),
                ),
                rrb.Vertical(
                    rrb.TimeSeriesView(
                        origin="/error", name="knowledge error (arcsec) and 3 sigma"
                    ),
                    rrb.TimeSeriesView(origin="/bias", name="gyro bias (deg/h)"),
                    rrb.TimeSeriesView(origin="/wheels", name="wheels"),
                    rrb.TextLogView(origin="/tracker", name="tracker mode and reason"),
                ),
            ),
            collapse_panels=True,
        )
        self.rec.save(str(self.path), default_blueprint=blueprint)
        rec = self.rec
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            "/world/bus/box",
            rr.Boxes3D(half_sizes=[np.asarray(bus_size_m) / 2], colors=[(90, 110, 170)]),
            static=True,
        )
        axes = np.asarray(wheel_axes_b).T
        rec.log(
            "/world/bus/wheel_axes",
            rr.Arrows3D(vectors=axes * 0.08, origins=np.zeros_like(axes), colors=[(230, 150, 60)]),
            static=True,
        )
        # Rotors: a flat box with a radial marker, turned by the hinge angle at every log.
        self.wheel_mounts = wheel_mounts or []
        for k, _ in enumerate(self.wheel_mounts):
            rec.log(
                f"/world/bus/wheel_{k + 1}/rotor",
                rr.Boxes3D(half_sizes=[[0.02, 0.02, 0.004]], colors=[(200, 130, 60)]),
                static=True,
            )
            rec.log(
                f"/world/bus/wheel_{k + 1}/marker",
                rr.Arrows3D(vectors=[[0.025, 0.0, 0.0]], colors=[(255, 255, 255)]),
                static=True,
            )
        rec.log(
            "/world/bus/boresight",
            rr.Arrows3D(
                vectors=[R_bc[:, 2] * 0.4], colors=[(255, 255, 255)], labels=["star tracker"]
            ),
            static=True,
        )
        eye = np.eye(3) * 0.25
        rec.log(
            "/world/bus/axes_true",
            rr.Arrows3D(vectors=eye, colors=[(255, 0, 0), (0, 255, 0), (0, 0, 255)]),
            static=True,
        )
        rec.log(
            "/world/estimate/axes",
            rr.Arrows3D(
                vectors=eye * 1.2, colors=[(255, 140, 140), (140, 255, 140), (140, 140, 255)]
            ),
            static=True,
        )

    def time(self, t: float) -> None:
        self.rec.set_time("sim_time", duration=float(t))

    def state(
        self,
        t,
        q_ib_true,
        q_ib_est,
        sun_b,
        earth_b,
        err_cross_arcsec,
        err_roll_arcsec,
        sig3_cross,
        sig3_roll,
        bias_est_deg_h,
        bias_true_deg_h,
        wheel_rpm,
        wheel_torque_mnm,
        wheel_angles_rad=None,
    ) -> None:
        rec = self.rec
        self.time(t)
        if wheel_angles_rad is not None:
            from citlalli.rotations import matrix_to_quat, quat_from_axis_angle, quat_multiply

            for k, (mount, ang) in enumerate(
                zip(self.wheel_mounts, wheel_angles_rad, strict=False)
            ):
                q = quat_multiply(
                    matrix_to_quat(mount.R_bs), quat_from_axis_angle([0.0, 0.0, 1.0], float(ang))
                )
                rec.log(
                    f"/world/bus/wheel_{k + 1}",
                    rr.Transform3D(translation=mount.p_b, quaternion=rr.Quaternion(xyzw=_xyzw(q))),
                )
        rec.log("/world/bus", rr.Transform3D(quaternion=rr.Quaternion(xyzw=_xyzw(q_ib_true))))
        if q_ib_est is not None:
            rec.log(
                "/world/estimate", rr.Transform3D(quaternion=rr.Quaternion(xyzw=_xyzw(q_ib_est)))
            )
        rec.log(
            "/world/bus/sun",
            rr.Arrows3D(vectors=[np.asarray(sun_b) * 0.6], colors=[(255, 220, 0)], labels=["Sun"]),
        )
        rec.log(
            "/world/bus/earth",
            rr.Arrows3D(
                vectors=[np.asarray(earth_b) * 0.6], colors=[(0, 160, 255)], labels=["Earth"]
            ),
        )
        if err_cross_arcsec is not None:
            rec.log("/error/cross", rr.Scalars([err_cross_arcsec]))
            rec.log("/error/roll", rr.Scalars([err_roll_arcsec]))
            rec.log("/error/cross_3sigma", rr.Scalars([sig3_cross]))
            rec.log("/error/roll_3sigma", rr.Scalars([sig3_roll]))
            for k, ax in enumerate("xyz"):
                rec.log(f"/bias/est_{ax}", rr.Scalars([bias_est_deg_h[k]]))
                rec.log(f"/bias/true_{ax}", rr.Scalars([bias_true_deg_h[k]]))
        for k, (w, tau) in enumerate(zip(wheel_rpm, wheel_torque_mnm, strict=True)):
            rec.log(f"/wheels/speed_rpm_{k + 1}", rr.Scalars([float(w)]))
            rec.log(f"/wheels/torque_mNm_{k + 1}", rr.Scalars([float(tau)]))

    def tracker(self, t, mode: str, reason: str) -> None:
        self.time(t)
        self.rec.log(
            "/tracker", rr.TextLog(f"{mode}: {reason}", level="INFO" if reason == "OK" else "WARN")
        )

    def frame(
        self,
        t,
        image: np.ndarray,
        centroids_uv: np.ndarray,
        matched_uv: np.ndarray,
        hip: np.ndarray,
        max_dn: float,
    ) -> None:
        self.time(t)
        img8 = np.clip(
            np.sqrt(np.clip(image.astype(np.float32), 0, None) / max_dn) * 255.0, 0, 255
        ).astype(np.uint8)
        self.rec.log("/camera/image", rr.Image(img8).compress(jpeg_quality=80))
        if len(centroids_uv):
            self.rec.log(
                "/camera/centroids", rr.Points2D(centroids_uv, radii=4.0, colors=[(255, 80, 80)])
            )
        if len(matched_uv):
            labels = [f"HIP {h}" for h in hip] if len(hip) == len(matched_uv) else None
            self.rec.log(
                "/camera/identified",
                rr.Points2D(matched_uv, radii=6.0, colors=[(80, 255, 80)], labels=labels),
            )

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
