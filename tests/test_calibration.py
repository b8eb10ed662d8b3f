"""Calibration recovers focal length and principal point from identified stars."""

import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.rotations import quat_exp, quat_multiply, quat_normalize, quat_to_matrix
from citlalli.startracker.calibration import calibrate_from_angles, refine_camera
from citlalli.startracker.camera import CameraGeometry
from citlalli.startracker.catalog import CatalogConfig, build_catalog

CAT = build_catalog(CatalogConfig(mag_limit=6.5))


def stars_seen(true_geom, q_ic, noise_px, rng):
    R = quat_to_matrix(q_ic)
    idx = CAT.cone(R[:, 2], true_geom.half_diagonal_rad)
    uv, front = true_geom.project(CAT.u_i[idx] @ R)
    ok = front & true_geom.in_image(np.where(front[:, None], uv, -1e9), margin_px=5)
    return uv[ok] + rng.normal(0, noise_px, (ok.sum(), 2)), CAT.u_i[idx][ok]


@pytest.mark.parametrize("method", ["angles", "reprojection"])
def test_recovers_one_percent_focal_error_and_5_px_principal_point(method):
    rng = np.random.default_rng(0)
    true = CameraGeometry.from_fov(20.0, 1024, 1024, principal_offset_px=(5.0, -5.0))
    nominal = CameraGeometry.from_fov(20.0, 1024, 1024).with_(fx=true.fx * 1.01, fy=true.fy * 1.01)
    # Several frames' identified stars, pooled (as a calibration pass on orbit would).
    uv_all, r_all, qs = [], [], []
    for _ in range(6):
        q = quat_normalize(rng.standard_normal(4))
        uv, r_i = stars_seen(true, q, 0.1, rng)
        uv_all.append(uv)
        r_all.append(r_i)
        qs.append(q)
    if method == "angles":
        fx = cy = cx = []
        cals = [
            calibrate_from_angles(u, r, nominal, fit=("f", "c"))
            for u, r in zip(uv_all, r_all, strict=True)
        ]
        fx = np.median([c.geometry.fx for c in cals])
        cx = np.median([c.geometry.cx for c in cals])
        cy = np.median([c.geometry.cy for c in cals])
    else:
        # Start from a slightly wrong attitude too; fit attitude, f and c per frame.
        cals = [
            refine_camera(
                u, r, quat_multiply(q, quat_exp([1e-4, -2e-4, 3e-4])), nominal, fit=("f", "c")
            )
            for u, r, q in zip(uv_all, r_all, qs, strict=True)
        ]
        fx = np.median([c.geometry.fx for c in cals])
        cx = np.median([c.geometry.cx for c in cals])
        cy = np.median([c.geometry.cy for c in cals])
        assert np.median([c.rms_px for c in cals]) < 0.2
    assert abs(fx / true.fx - 1) < 1e-3  # 1 % error brought to < 0.1 %
    assert abs(cx - true.cx) < 1.0 and abs(cy - true.cy) < 1.0  # 5 px brought to < 1 px


def test_recovers_k1():
    rng = np.random.default_rng(1)
    true = CameraGeometry.from_fov(25.0, 1024, 1024, distortion=(-0.08, 0, 0, 0, 0))
    nominal = CameraGeometry.from_fov(25.0, 1024, 1024)
    q = quat_normalize(rng.standard_normal(4))
    uv, r_i = stars_seen(true, q, 0.05, rng)
    cal = refine_camera(uv, r_i, q, nominal, fit=("f", "k1"))
    assert cal.geometry.distortion[0] == pytest.approx(-0.08, abs=0.01)


def test_bad_fit_parameter():
    with pytest.raises(ConfigError, match="calibration.fit"):
        calibrate_from_angles(
            np.zeros((4, 2)), np.eye(4, 3), CameraGeometry.from_fov(10, 64, 64), fit=("zoom",)
        )


def test_the_pinhole_focal_fit_equals_the_general_reprojection_fit():
    """``refine_focal`` (Gauss-Newton, analytic Jacobian; compiled and its NumPy statement)
    finds what ``refine_camera`` with ``fit=("f",)`` finds, from a FOV told 5 % off and an
    attitude 3 arcmin off."""
    from citlalli.rotations import quat_exp, quat_multiply, quat_normalize, quat_to_matrix
    from citlalli.startracker.calibration import refine_camera, refine_focal
    from citlalli.startracker.sensor import star_camera_preset

    g = star_camera_preset("lis-15deg").geometry()
    rng = np.random.default_rng(11)
    for _ in range(10):
        q = quat_normalize(rng.standard_normal(4))
        uv_true = rng.uniform(
            [40, 40], [g.width - 40, g.height - 40], (int(rng.integers(6, 30)), 2)
        )
        r_i = g.pixels_to_vectors(uv_true) @ quat_to_matrix(q).T
        uv = uv_true + rng.normal(0.0, 0.3, uv_true.shape)
        told = g.with_(fx=g.fx / 1.05, fy=g.fy / 1.05)
        q0 = quat_multiply(q, quat_exp(rng.normal(0.0, 1e-3, 3)))
        a, b = refine_focal(uv, r_i, q0, told), refine_camera(uv, r_i, q0, told)
        plain = refine_focal(uv, r_i, q0, told, compiled=False)
        assert a.geometry.fx == pytest.approx(plain.geometry.fx, rel=1e-12)
        np.testing.assert_allclose(a.q_ic, plain.q_ic, rtol=0, atol=1e-12)
        assert a.geometry.fx == pytest.approx(b.geometry.fx, rel=1e-9)
        assert a.geometry.fy / a.geometry.fx == pytest.approx(g.fy / g.fx, rel=1e-12)
        dq = quat_multiply(a.q_ic * np.array([1.0, -1.0, -1.0, -1.0]), b.q_ic)
        assert 2.0 * np.linalg.norm(dq[1:]) < 1e-9  # rad
        assert a.rms_px == pytest.approx(b.rms_px, rel=1e-6)
        assert a.geometry.fx == pytest.approx(g.fx, rel=2e-3)


def test_with_focal_is_with_checking_only_the_focal_lengths():
    from citlalli.startracker.sensor import star_camera_preset

    g = star_camera_preset("lis-15deg").geometry()
    assert g.with_focal(g.fx * 1.01, g.fy * 1.01) == g.with_(fx=g.fx * 1.01, fy=g.fy * 1.01)
    for bad in ((0.0, 1.0), (1.0, -2.0), (float("nan"), 1.0), (1.0, float("inf"))):
        with pytest.raises(ConfigError, match="camera.fx"):
            g.with_focal(*bad)
