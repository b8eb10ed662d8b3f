"""Centroid sets for lost-in-space tests and benchmarks: stars of a catalogue seen by a camera
at random attitudes, with centroid noise, dropped stars and false stars."""

from dataclasses import dataclass

import numpy as np

from citlalli.rotations import quat_normalize, quat_to_matrix
from citlalli.startracker.camera import CameraGeometry
from citlalli.startracker.catalog import StarCatalog


@dataclass
class Case:
    q_ic: np.ndarray
    uv: np.ndarray  # brightest first
    n_true: int


def make_cases(
    cat: StarCatalog,
    geometry: CameraGeometry,
    n: int,
    seed: int,
    noise_px=0.3,
    drop=0.1,
    false_stars=(2, 3),
    mag_limit=6.5,
) -> list[Case]:
    rng = np.random.default_rng(seed)
    out = []
    g = geometry
    for _ in range(n):
        q = quat_normalize(rng.standard_normal(4))
        R = quat_to_matrix(q)
        idx = cat.cone(R[:, 2], g.half_diagonal_rad)
        idx = idx[cat.mag[idx] <= mag_limit]
        uv, front = g.project(cat.u_i[idx] @ R)
        ok = front & g.in_image(np.where(front[:, None], uv, -1e9))
        uv, mag = uv[ok], cat.mag[idx][ok]
        uv = uv + rng.normal(0.0, noise_px, uv.shape)
        keep = rng.random(len(uv)) >= drop
        uv, mag = uv[keep], mag[keep]
        k = int(rng.integers(false_stars[0], false_stars[1] + 1))
        fuv = rng.uniform([0, 0], [g.width - 1, g.height - 1], (k, 2))
        fmag = rng.uniform(mag.min() if len(mag) else 3.0, mag_limit, k)
        uv = np.concatenate([uv, fuv])
        order = np.argsort(np.concatenate([mag, fmag]), kind="stable")
        out.append(Case(q, uv[order], int(keep.sum())))
    return out


def classify(q_true: np.ndarray, solution) -> str:
    """``"ok"`` or ``"false"`` for a returned attitude: false when the error is both beyond
    0.1 deg and beyond what its own covariance allows (chi-square(3) > 30.7, p = 1e-6), so a
    correct identification with a loose roll (few stars, 1 px noise) is not counted false."""
    from citlalli.rotations import attitude_error

    e = attitude_error(q_true, solution.q_ic)
    chi2 = float(e @ np.linalg.solve(solution.P_c, e))
    return "false" if (np.degrees(np.linalg.norm(e)) > 0.1 and chi2 > 30.7) else "ok"
