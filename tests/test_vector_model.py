"""The vector-level star tracker: its noise against its own covariance, modes and reasons."""

import math

import numpy as np

from citlalli.rotations import attitude_error, quat_to_matrix
from citlalli.startracker.camera import CameraMount, q_ic_from_pointing
from citlalli.startracker.reasons import Reason
from citlalli.startracker.sensor import star_camera_preset
from citlalli.startracker.tracker import Mode, TrackerConfig
from citlalli.startracker.vector_model import VectorStarTracker


def make(solver, seed=0):
    db = solver.db
    return VectorStarTracker(
        star_camera_preset("narrow-10deg"), db.u_i, db.mag, db.tree, np.random.default_rng(seed),
        CameraMount(), TrackerConfig(),
    )  # fmt: skip


def test_attitude_noise_matches_its_covariance(solver):
    tr = make(solver)
    mount = tr.mount
    rng = np.random.default_rng(4)
    chi2, n_stars, roll_ratio = [], [], []
    for _ in range(400):
        q_ic = q_ic_from_pointing(rng.uniform(0, 360), rng.uniform(-80, 80), rng.uniform(0, 360))
        q_ib = mount.q_ib(q_ic)
        out = tr.process_truth(q_ib, np.zeros(3), 0.0)
        if not out.valid:
            assert out.reason is Reason.TOO_FEW_STARS
            continue
        e_c = mount.R_bc.T @ attitude_error(q_ib, out.q_ib)
        chi2.append(e_c @ np.linalg.solve(out.P_c, e_c))
        n_stars.append(out.matched)
        roll_ratio.append(math.sqrt(out.P_c[2, 2] / out.P_c[0, 0]))
        assert out.mode in (Mode.LOST_IN_SPACE, Mode.TRACKING)
    assert len(chi2) > 300
    assert 2.7 < np.mean(chi2) < 3.3  # chi-square with 3 dof
    # Roll is the weak axis: its sigma is several times the cross-boresight ones.
    assert np.median(roll_ratio) > 3.0
    assert 4 <= min(n_stars) and max(n_stars) <= 25


def test_reasons_and_mode_changes(solver):
    tr = make(solver)
    mount = tr.mount
    q_ib = mount.q_ib(q_ic_from_pointing(0.0, 60.0))
    out = tr.process_truth(q_ib, np.zeros(3), 0.0)
    assert out.valid and out.mode is Mode.LOST_IN_SPACE and tr.mode is Mode.TRACKING
    # The Sun 30 deg off the boresight (exclusion 45 deg): blinded, and lost after 3 frames.
    R_ic = quat_to_matrix(mount.q_ic(q_ib))
    sun_i = 1.5e11 * (R_ic @ [math.sin(math.radians(30.0)), 0.0, math.cos(math.radians(30.0))])
    for _ in range(3):
        out = tr.process_truth(q_ib, np.zeros(3), 0.0, sun_i=sun_i)
        assert out.reason is Reason.SUN_IN_FOV
    assert tr.mode is Mode.LOST_IN_SPACE and tr.handoffs_tracking_to_lis == 1
    # 3 deg/s across the boresight smears 60 px in a 0.1 s exposure: too fast.
    w_b = mount.R_bc @ np.radians([3.0, 0.0, 0.0])
    assert tr.process_truth(q_ib, w_b, 0.0).reason is Reason.RATE_TOO_HIGH
    assert tr.process_truth(q_ib, np.zeros(3), 0.0).valid
    assert tr.handoffs_lis_to_tracking == 2
