"""The quaternion helpers against SciPy, and the conventions they encode."""

import numpy as np
from scipy.spatial.transform import Rotation

from citlalli.rotations import (
    attitude_error,
    matrix_to_quat,
    quat_canonical,
    quat_conj,
    quat_exp,
    quat_integrate,
    quat_log,
    quat_multiply,
    quat_to_matrix,
    rotate,
    skew,
)

RNG = np.random.default_rng(1)


def random_q(n=50):
    return quat_canonical(RNG.standard_normal((n, 4)))


def test_matrix_matches_scipy_scalar_first():
    q = random_q()
    r_ref = Rotation.from_quat(q, scalar_first=True).as_matrix()
    np.testing.assert_allclose(quat_to_matrix(q), r_ref, atol=1e-12)
    np.testing.assert_allclose(matrix_to_quat(r_ref), q, atol=1e-12)


def test_composition_order_q_ac_is_q_ab_times_q_bc():
    q_ab, q_bc = random_q(), random_q()
    q_ac = quat_multiply(q_ab, q_bc)
    np.testing.assert_allclose(
        quat_to_matrix(q_ac), quat_to_matrix(q_ab) @ quat_to_matrix(q_bc), atol=1e-12
    )
    ref = Rotation.from_quat(q_ab, scalar_first=True) * Rotation.from_quat(q_bc, scalar_first=True)
    np.testing.assert_allclose(
        quat_canonical(q_ac), quat_canonical(ref.as_quat(scalar_first=True)), atol=1e-12
    )


def test_rotate_maps_b_coordinates_into_a():
    # 90 deg about +Z: b's x axis is a's y axis.
    q_ab = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    np.testing.assert_allclose(rotate(q_ab, [1, 0, 0]), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rotate(quat_conj(q_ab), [0, 1, 0]), [1, 0, 0], atol=1e-15)


def test_exp_log_round_trip_and_scipy_rotvec():
    v = RNG.standard_normal((50, 3))
    v *= RNG.uniform(0.0, 3.1, (50, 1)) / np.linalg.norm(v, axis=1, keepdims=True)  # < pi
    q = quat_exp(v)
    np.testing.assert_allclose(q, Rotation.from_rotvec(v).as_quat(scalar_first=True), atol=1e-12)
    np.testing.assert_allclose(quat_log(q), v, atol=1e-12)
    np.testing.assert_allclose(quat_exp(np.zeros(3)), [1, 0, 0, 0])


def test_attitude_error_is_body_frame_right_perturbation():
    q_est = random_q(1)[0]
    dtheta = np.array([1e-4, -2e-4, 3e-4])
    q_true = quat_multiply(q_est, quat_exp(dtheta))
    np.testing.assert_allclose(attitude_error(q_true, q_est), dtheta, atol=1e-15)


def test_kinematics_dq_dt_is_half_q_times_w_body():
    # Integrate with tiny Euler steps and compare with the exact propagation.
    q0 = random_q(1)[0]
    w_b = np.array([0.1, -0.2, 0.3])
    q = q0.copy()
    for _ in range(10000):
        q = q + 0.5 * quat_multiply(q, np.concatenate([[0.0], w_b])) * 1e-4
        q /= np.linalg.norm(q)
    np.testing.assert_allclose(q, quat_integrate(q0, w_b, 1.0), atol=1e-6)
    # Body rate: R_ib(t) = R_ib(0) expm([w_b]x t)
    from scipy.linalg import expm

    np.testing.assert_allclose(
        quat_to_matrix(quat_integrate(q0, w_b, 1.0)),
        quat_to_matrix(q0) @ expm(skew(w_b)),
        atol=1e-12,
    )


def test_canonical_sign():
    q = quat_canonical([-0.5, 0.5, 0.5, 0.5])
    assert q[0] > 0


def test_single_quaternion_fast_paths_equal_the_stacked_ones():
    """Each function's scalar path (one quaternion) gives what its vectorized path gives,
    including near-identity, near-180-degree and unnormalized inputs and every Shepperd branch."""
    q = np.concatenate(
        [
            random_q(200),
            [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0], [1.0, 1e-13, 0, 0]],
            3.0 * random_q(5),
            -random_q(5),
        ]
    )
    p = random_q(len(q))
    v = RNG.standard_normal((len(q), 3)) * np.r_[np.ones(len(q) - 3), 1e-10, 0.0, 1e-7][:, None]
    for k in range(len(q)):
        np.testing.assert_allclose(quat_multiply(p[k], q[k]), quat_multiply(p, q)[k], atol=1e-14)
        np.testing.assert_allclose(quat_conj(q[k]), quat_conj(q)[k], atol=0)
        np.testing.assert_allclose(quat_canonical(q[k]), quat_canonical(q)[k], atol=1e-15)
        np.testing.assert_allclose(quat_to_matrix(q[k]), quat_to_matrix(q)[k], atol=1e-14)
        r = quat_to_matrix(q)[k]
        np.testing.assert_allclose(matrix_to_quat(r), matrix_to_quat(r[None])[0], atol=1e-13)
        np.testing.assert_allclose(quat_exp(v[k]), quat_exp(v)[k], atol=1e-15)
        np.testing.assert_allclose(quat_log(q[k]), quat_log(q)[k], atol=1e-13)


def test_compiled_quaternion_kernels_equal_the_numpy_versions():
    from citlalli import qkernels as qk

    p, q = random_q(20), random_q(20)
    v = RNG.standard_normal((20, 3)) * 0.7
    for k in range(20):
        np.testing.assert_allclose(qk.qmul(p[k], q[k]), quat_multiply(p[k], q[k]), atol=1e-15)
        np.testing.assert_allclose(qk.qexp(v[k]), quat_exp(v[k]), atol=1e-15)
        np.testing.assert_allclose(qk.qlog(q[k]), quat_log(q[k]), atol=1e-14)
        np.testing.assert_allclose(qk.qlog(-q[k]), quat_log(q[k]), atol=1e-14)
        np.testing.assert_allclose(qk.qmatrix(q[k]), quat_to_matrix(q[k]), atol=1e-15)
        np.testing.assert_array_equal(qk.qmatrix_scaled(3.0 * q[k]), quat_to_matrix(3.0 * q[k]))
        np.testing.assert_allclose(qk.qerror(p[k], q[k]), attitude_error(p[k], q[k]), atol=1e-14)


def test_compiled_small_linear_algebra_equals_numpy():
    from citlalli import qkernels as qk

    A, B = RNG.standard_normal((6, 4)), RNG.standard_normal((4, 5))
    C, x = RNG.standard_normal((5, 4)), RNG.standard_normal(4)
    np.testing.assert_allclose(qk.mm(A, B), A @ B, atol=1e-14)
    np.testing.assert_allclose(qk.mmt(A, C), A @ C.T, atol=1e-14)
    np.testing.assert_allclose(qk.mv(A, x), A @ x, atol=1e-14)
    np.testing.assert_allclose(qk.mtv(B, x), B.T @ x, atol=1e-14)
    M = RNG.standard_normal((3, 3))
    S = M @ M.T + np.eye(3) * 0.1
    np.testing.assert_allclose(qk.inv3(M), np.linalg.inv(M), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(qk.chol(S), np.linalg.cholesky(S), atol=1e-14)
    assert np.isnan(qk.inv3(np.zeros((3, 3)))).all()


def test_compiled_rotate_equals_the_matrix():
    from citlalli import qkernels as qk

    q, v = random_q(10), RNG.standard_normal((10, 3))
    for k in range(10):
        np.testing.assert_allclose(qk.qrotate(q[k], v[k]), quat_to_matrix(q[k]) @ v[k], atol=1e-14)


def test_compiled_cross_and_spd_inverse_equal_numpy():
    from citlalli import qkernels as qk

    a, b = RNG.standard_normal(3), RNG.standard_normal(3)
    np.testing.assert_allclose(qk.cross(a, b), np.cross(a, b), atol=1e-15)
    assert qk.dot(a, b) == np.dot(a, b)
    for n in (1, 3, 9):
        M = RNG.standard_normal((n, n))
        S = M @ M.T + np.eye(n) * 0.1
        np.testing.assert_allclose(qk.spd_inv(S), np.linalg.inv(S), rtol=1e-10, atol=1e-10)
    assert np.isnan(qk.spd_inv(-np.eye(3))).all()
