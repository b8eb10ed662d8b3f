"""The seeds' identification methods behind the lost-in-space interface."""

import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.scenarios.app.bench.lis_cases import classify, make_cases
from citlalli.startracker.catalog import CatalogConfig, build_catalog
from citlalli.startracker.identify import LisConfig
from citlalli.startracker.identify.registry import ALGORITHMS, make_identifier
from citlalli.startracker.sensor import star_camera_preset

GEOM = star_camera_preset("lis-15deg").geometry()
CAT = build_catalog(CatalogConfig(mag_limit=6.5, merge_separation_arcsec=60.0))
CASES = make_cases(CAT, GEOM, 200, seed=21, noise_px=0.2, drop=0.0, false_stars=(0, 0))


#: Cases a strategy is tried on: all 200, or the first 100 for the quasi-equilateral method,
#: whose Python search takes ~0.1 s a frame (23 s of a CI run for 200).
N_CASES = {"quasi-equilateral": 100}


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_each_strategy_identifies_clean_15_deg_frames_without_false_attitudes(solver, algorithm):
    ident = make_identifier(algorithm, solver.db, fov_max_deg=16.0)
    ok = false = 0
    cases = CASES[: N_CASES.get(algorithm, len(CASES))]
    for c in cases:
        res = ident.identify(GEOM.pixels_to_vectors(c.uv), c.uv, GEOM, LisConfig())
        if res.ok:
            if classify(c.q_ic, res.solution) == "ok":
                ok += 1
            else:
                false += 1
    print(f"{algorithm}: {ok / len(cases):.3f} success, {false} false")
    assert ok / len(cases) >= 0.99
    assert false == 0


def test_databases_build_reproducibly(solver, tmp_path, monkeypatch):
    import math

    from citlalli.startracker.identify.pairs import build_pairs
    from citlalli.startracker.identify.planar import build_triangles
    from citlalli.startracker.identify.quasi_equilateral import build_qe

    db = solver.db
    key = {"table": "test"}
    results = []
    for run in range(2):
        monkeypatch.setenv("CITLALLI_CACHE_DIR", str(tmp_path / f"c{run}"))
        results.append(
            (
                build_pairs(db.u_i, db.tree, math.radians(8.0), key),
                build_triangles(db, math.radians(8.0), key),
                build_qe(db, math.radians(8.0), key),
            )
        )
    (p1, t1, q1), (p2, t2, q2) = results
    np.testing.assert_array_equal(p1.i, p2.i)
    np.testing.assert_array_equal(p1.angle, p2.angle)
    np.testing.assert_array_equal(t1.tri, t2.tri)
    np.testing.assert_array_equal(t1.area, t2.area)
    np.testing.assert_array_equal(q1.roles, q2.roles)
    np.testing.assert_array_equal(q1.phi_m, q2.phi_m)
    assert len(q1.roles) > 1000 and len(t1.tri) > 1000
    # The thesis' uniformity check of the quasi-uniform catalogue: eigenvalues near 1/3, and
    # closer to it than the table's (from a mag 6.5 table phi_min = 1 deg thins only the
    # densest regions: measured 0.272, 0.357, 0.372; the thesis' mag 8 gives 0.31-0.35).
    from citlalli.startracker.catalog import uniformity_eigenvalues

    ev = q1.uniform_eigenvalues
    np.testing.assert_allclose(ev, 1 / 3, atol=0.07)
    table = uniformity_eigenvalues(db.u_i)
    assert ev.max() - ev.min() < table.max() - table.min()


def test_kvector_range_equals_a_scan():
    from citlalli.startracker.identify.kvector import KVector

    rng = np.random.default_rng(0)
    v = rng.gamma(2.0, 1.0, 5000)
    kv = KVector(v)
    for _ in range(200):
        a, b = np.sort(rng.uniform(v.min() - 0.5, v.max() + 0.5, 2))
        got = np.sort(kv.order[kv.range(a, b)])
        np.testing.assert_array_equal(got, np.flatnonzero((v >= a) & (v <= b)))


def test_heron_area_and_polar_moment():
    from citlalli.startracker.identify.planar import area_moment

    area, j = area_moment(np.array([[3.0, 4.0, 5.0]]))
    assert area[0] == pytest.approx(6.0) and j[0] == pytest.approx(6.0 * 50 / 36)


def test_unknown_algorithm_and_solve_needs_a_fov(tmp_path, capsys):
    from citlalli.scenarios.app.cli import main

    with pytest.raises(ConfigError, match="algorithm.*tetra, pyramid"):
        make_identifier("lost-in-time", None)
    img = tmp_path / "x.png"
    import cv2

    cv2.imwrite(str(img), np.full((64, 64), 10, np.uint8))
    assert main(["solve", str(img), "--algorithm", "pyramid"]) == 2
    assert "--fov-deg" in capsys.readouterr().err


def test_a_cluster_with_one_chance_match_far_away_is_not_an_attitude(solver):
    """Regression (``citlalli bench id``, planar-triangle, 1 px noise, case 226 of seed 7): 13
    genuine stars in a cluster and one chance match 900 px away passed the span test with a
    roll 1.3 deg off. The matched stars must span the frame without any one of them."""
    from citlalli.startracker.camera import CameraGeometry

    g = CameraGeometry.from_fov(15.0, 1024, 1024)
    case = make_cases(CAT, g, 227, 7, noise_px=1.0, drop=0.0, false_stars=(0, 0))[226]
    ident = make_identifier("planar-triangle", solver.db, fov_max_deg=16.0)
    res = ident.identify(g.pixels_to_vectors(case.uv), case.uv, g, LisConfig(centroid_sigma_px=1.0))
    assert not res.ok or classify(case.q_ic, res.solution) == "ok"
