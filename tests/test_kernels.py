"""The compiled loops (``startracker/*_kernels.py`` and the compiled attitude helpers) against
plain NumPy statements of what they compute."""

import math

import numpy as np
import pytest

from citlalli.rotations import quat_canonical, quat_to_matrix
from citlalli.scenarios.app.bench.lis_cases import make_cases
from citlalli.startracker.attitude import fisher_covariance_w, residuals, svd
from citlalli.startracker.attitude.quest import quaternion
from citlalli.startracker.camera import CameraGeometry, q_ic_from_pointing
from citlalli.startracker.catalog import CatalogConfig, build_catalog
from citlalli.startracker.identify.database import pattern_geometry
from citlalli.startracker.identify.tetra import _patterns_up_to
from citlalli.startracker.sensor import star_camera_preset
from citlalli.startracker.verify import project_stars
from citlalli.startracker.verify_kernels import cube_cell, cube_cells, match_greedy

RNG = np.random.default_rng(5)


def greedy_reference(uv_a, uv_b, radius):
    d = np.linalg.norm(uv_a[:, None, :] - uv_b[None, :, :], axis=2)
    ia, ib = np.nonzero(d <= radius)
    used_a, used_b, out = set(), set(), []
    for k in np.argsort(d[ia, ib], kind="stable"):
        a, b = int(ia[k]), int(ib[k])
        if a not in used_a and b not in used_b:
            used_a.add(a)
            used_b.add(b)
            out.append((a, b))
    return out


def test_match_greedy_equals_the_greedy_pass_even_with_conflicts():
    for n in (0, 1, 5, 40, 120):
        # dense points in a small square: many points claim the same neighbour
        a = RNG.uniform(0, 60, (n, 2))
        b = np.concatenate(
            [a[: n // 2] + RNG.normal(0, 1.0, (n // 2, 2)), RNG.uniform(0, 60, (n, 2))]
        )
        ia, ib = match_greedy(a, b, 3.0)
        assert list(zip(ia.tolist(), ib.tolist(), strict=True)) == greedy_reference(a, b, 3.0)


def brute_force_view(q_ic, u_i, geometry, max_stars):
    R = quat_to_matrix(q_ic)
    v = u_i @ R
    z = v[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = v[:, :2] / z[:, None] * (geometry.fx, geometry.fy) + (geometry.cx, geometry.cy)
    ok = (
        (z > 1e-9)
        & (z >= math.cos(geometry.half_diagonal_rad))
        & (uv >= -0.5).all(axis=1)
        & (uv <= (geometry.width - 0.5, geometry.height - 0.5)).all(axis=1)
    )
    idx = np.nonzero(ok)[0]
    return idx[:max_stars], uv[idx[:max_stars]]


@pytest.mark.parametrize("fov_deg", [8.0, 15.0, 30.0])
def test_cell_lists_select_exactly_the_stars_a_full_scan_selects(solver, fov_deg):
    db = solver.db
    g = CameraGeometry.from_fov(fov_deg, 1024, 768)
    # random attitudes, plus boresights on cube-face edges and corners
    q = list(quat_canonical(RNG.standard_normal((200, 4))))
    for z in ([1, 1, 0], [1, 1, 1], [-1, 0, 1e-12], [0, 0, -1]):
        z = np.asarray(z, float) / np.linalg.norm(z)
        q.append(
            q_ic_from_pointing(math.degrees(math.atan2(z[1], z[0])), math.degrees(math.asin(z[2])))
        )
    for qk in q:
        for max_stars in (None, 15):
            idx, uv = project_stars(qk, db.u_i, db.tree, g, max_stars)
            ref_idx, ref_uv = brute_force_view(qk, db.u_i, g, max_stars)
            np.testing.assert_array_equal(idx, ref_idx)
            np.testing.assert_allclose(uv, ref_uv, atol=1e-9)


def test_compiled_verification_equals_the_step_by_step_one(solver):
    """``verify``'s one compiled call against projection then matching: true attitudes of
    rendered centroid sets (many matches) and random ones (few or none)."""
    from citlalli.startracker.verify import verify

    db = solver.db
    g = star_camera_preset("lis-15deg").geometry()
    cat = build_catalog(CatalogConfig(mag_limit=6.5, merge_separation_arcsec=60.0))
    cases = make_cases(cat, g, 20, 9, drop=0.2, false_stars=(2, 4))
    trials = [(c.q_ic, c.uv) for c in cases]
    trials += [(quat_canonical(RNG.standard_normal(4)), c.uv) for c in cases]
    trials += [(cases[0].q_ic, np.zeros((0, 2)))]
    for q, uv in trials:
        a = verify(q, uv, db.u_i, db.tree, g, 3.0)
        b = verify(q, uv, db.u_i, db.tree, g, 3.0, compiled=False)
        np.testing.assert_array_equal(a.matched_centroids, b.matched_centroids)
        np.testing.assert_array_equal(a.matched_stars, b.matched_stars)
        assert (a.n_predicted, a.mismatch_probability, a.accepted) == (
            b.n_predicted, b.mismatch_probability, b.accepted,
        )  # fmt: skip
    assert sum(verify(q, uv, db.u_i, db.tree, g, 3.0).accepted for q, uv in trials) >= 18


def test_cube_cells_contain_their_centres_and_radii_bound_them():
    centres, radii = cube_cells(8)
    cells = [cube_cell(*c, 8) for c in centres]
    assert cells == list(range(6 * 64))
    # random directions: the angle to their cell's centre is within the cell's radius
    v = RNG.standard_normal((5000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for x in v:
        c = cube_cell(*x, 8)
        assert math.acos(min(1.0, float(x @ centres[c]))) <= radii[c] + 1e-12


def reference_candidates(
    v_c, pats, tol, fov_tol, db_ratios, db_largest, by_first, tol_scale=None, tol_min=0.0,
    tol_base=0.0,
):  # fmt: skip
    """Candidates of the first pattern that has any, by brute force over every DB pattern
    (narrowed by the first ratio through ``by_first``, the rows sorted on it); with
    ``tol_scale`` each pattern's tolerance is its stars' largest over its largest angle,
    between ``tol_min`` and ``tol``."""
    first = db_ratios[by_first, 0]
    ratios, largest, order = pattern_geometry(v_c[pats])
    tol_max = tol
    for r in range(len(pats)):
        if tol_scale is not None:
            tol = min(tol_max, max(tol_min, tol_base + tol_scale[pats[r]].max() / largest[r]))
        lo, hi = np.searchsorted(first, [ratios[r, 0] - tol, ratios[r, 0] + tol])
        rows = np.sort(by_first[lo:hi])
        err = np.abs(db_ratios[rows] - ratios[r]).max(axis=1)
        ok = (err <= tol) & (np.abs(largest[r] / db_largest[rows] - 1.0) <= fov_tol)
        rows, err = rows[ok], err[ok]
        if len(rows):
            return r, pats[r][order[r]], rows[np.argsort(err, kind="stable")]
    return None, None, np.zeros(0, int)


@pytest.fixture(scope="module")
def db_geometry(solver):
    """Every DB pattern's ratios and largest angle, and the rows by the first ratio (once: a
    few seconds for 847,000 patterns)."""
    all_ratios, all_largest, _ = pattern_geometry(solver.db.u_i[solver.db.patterns])
    return all_ratios, all_largest, np.argsort(all_ratios[:, 0], kind="stable")


@pytest.mark.parametrize("adaptive", [False, True])
def test_tetra_candidates_equal_a_brute_force_search_of_the_database(solver, db_geometry, adaptive):
    """The look-up against every DB pattern, with the fixed ratio tolerance and with each
    pattern's own (its centroids' errors over its longest edge; per-centroid errors from 0.1
    to 2 px)."""
    cfg = solver.lis
    all_ratios, all_largest, by_first = db_geometry
    geometry = star_camera_preset("lis-15deg").geometry()
    cat = build_catalog(CatalogConfig(mag_limit=6.5, merge_separation_arcsec=60.0))
    cases = make_cases(cat, geometry, 8, seed=11, drop=0.1, false_stars=(2, 3))
    pats = _patterns_up_to(8)
    ident = solver.identifier
    for c in cases:
        v_c = geometry.pixels_to_vectors(c.uv)
        scale, base = None, 0.0
        if adaptive:
            scale = cfg.ratio_sigmas * RNG.uniform(0.1, 2.0, len(v_c)) / geometry.fx
            base = RNG.uniform(0.0, 0.002)
        start = 0
        while start < len(pats):
            img, img_rows, db_rows, nxt = ident.candidates(
                v_c, cfg, True, pats, start, tol_scale=scale, tol_base=base
            )
            r, img_ref, rows_ref = reference_candidates(
                v_c,
                pats[start:],
                cfg.ratio_tolerance,
                cfg.fov_tolerance,
                all_ratios,
                all_largest,
                by_first,
                scale,
                cfg.ratio_tolerance_min,
                base,
            )
            if r is None:
                assert len(img_rows) == 0 and nxt == len(pats)
                break
            assert nxt == start + r + 1
            assert set(img_rows.tolist()) == {start + r}
            np.testing.assert_array_equal(img[start + r], img_ref)
            # same rows; the order (closest ratios first) agrees up to ties
            assert sorted(db_rows.tolist()) == sorted(rows_ref.tolist())
            err = np.abs(all_ratios[db_rows] - pattern_geometry(v_c[img_ref][None])[0]).max(axis=1)
            assert (np.diff(err) >= -1e-15).all()
            start = nxt


def test_compiled_attitude_helpers_equal_their_numpy_statements():
    for n in (3, 4, 30):
        b = RNG.standard_normal((n, 3))
        b /= np.linalg.norm(b, axis=1, keepdims=True)
        w = RNG.uniform(0.5, 2.0, n) * 1e10
        F = np.eye(3) * w.sum() - (w[:, None] * b).T @ b
        np.testing.assert_allclose(fisher_covariance_w(b, w), np.linalg.inv(F), rtol=1e-9)
        q = quat_canonical(RNG.standard_normal(4))
        r = b @ quat_to_matrix(q)  # r_i with R_ci r = b exactly ...
        r = r + RNG.normal(0, 1e-5, r.shape)  # ... then perturbed
        r /= np.linalg.norm(r, axis=1, keepdims=True)
        pred = r @ quat_to_matrix(q)
        ref = np.arctan2(np.linalg.norm(np.cross(pred, b), axis=1), np.sum(pred * b, axis=1))
        np.testing.assert_allclose(residuals(q, b, r), ref, rtol=1e-7, atol=1e-15)
        # compiled QUEST agrees with the SVD reference
        q_svd = svd.solve(b, r, 1.0 / np.sqrt(w)).q_ic
        np.testing.assert_allclose(quaternion(b, r, w), q_svd, atol=1e-9)
    with pytest.raises(np.linalg.LinAlgError):
        fisher_covariance_w(np.array([[0.0, 0.0, 1.0]]), np.array([1.0]))


def test_span_without_one_ignores_a_single_far_point():
    from citlalli.startracker.verify_kernels import span_without_one2

    cluster = RNG.normal([560.0, 990.0], 30.0, (13, 2))
    one_far = np.vstack([cluster, [[276.0, 135.0]]])
    assert math.sqrt(span_without_one2(one_far)) < 200.0  # the cluster's own size
    two_far = np.vstack([one_far, [[900.0, 100.0]]])
    assert math.sqrt(span_without_one2(two_far)) > 600.0
    spread = RNG.uniform(0, 1024, (30, 2))
    d = np.sqrt(((spread[:, None] - spread[None]) ** 2).sum(axis=2))
    loo = min(np.delete(np.delete(d, k, 0), k, 1).max() for k in range(30))
    assert math.sqrt(span_without_one2(spread)) == pytest.approx(loo)
    assert span_without_one2(spread[:2]) == 0.0


def test_sky_cell_radius_classes_give_the_same_views(solver):
    """The cell lists are built per radius class (a superset of each radius's stars): every
    view is what the exact radius's lists give."""
    import math

    from citlalli.rotations import quat_normalize, quat_to_matrix
    from citlalli.startracker.verify import CELLS_PER_EDGE, radius_class, sky_cells
    from citlalli.startracker.verify import _sky_cells as exact_cells
    from citlalli.startracker.verify_kernels import pinhole_view

    assert [radius_class(k) for k in (1, 4, 5, 6, 7, 15, 16, 17)] == [4, 4, 6, 6, 8, 16, 16, 23]
    tree, u_i = solver.db.tree, solver.db.u_i
    from citlalli.startracker.verify import sky_cells_dense

    for steps in (4, 16):  # the tree's ball queries list what the dense test lists
        fast, dense = exact_cells(tree, steps), sky_cells_dense(tree, steps)
        np.testing.assert_array_equal(fast[0], dense[0])
        np.testing.assert_array_equal(fast[1], dense[1])
    rng = np.random.default_rng(0)
    for steps in (9, 15, 21):
        half = steps * math.radians(0.5)
        classed, exact = sky_cells(tree, steps), exact_cells(tree, steps)
        assert len(classed[1]) >= len(exact[1])
        for _ in range(50):
            R = quat_to_matrix(quat_normalize(rng.standard_normal(4)))
            args = (R, math.cos(half), 800.0, 800.0, 511.5, 511.5, 1024, 1024, 25)
            a = pinhole_view(u_i, *classed, CELLS_PER_EDGE, *args)
            b = pinhole_view(u_i, *exact, CELLS_PER_EDGE, *args)
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[1], b[1])


def test_pattern_focal_equals_its_plain_statement_and_recovers_the_camera():
    """The candidate's focal length from its longest edge, compiled and plain, on patterns
    of a 15 deg camera told its FOV 5 % off; the exact pinhole angle gives the true focal
    length back from noiseless pixels."""
    from citlalli.startracker.identify.tetra import pattern_focal_reference
    from citlalli.startracker.identify.tetra_kernels import pattern_focal

    g = CameraGeometry.from_fov(15.0, 1024, 768, principal_offset_px=(6.0, -4.0))
    told = g.with_(fx=g.fx / 1.05, fy=g.fy / 1.05)
    rng = np.random.default_rng(2)
    for _ in range(50):
        uv = rng.uniform([0, 0], [g.width, g.height], (9, 2))
        ci = rng.choice(9, 4, replace=False).astype(np.intp)
        q = quat_canonical(rng.standard_normal(4))
        r_i = g.pixels_to_vectors(uv[ci]) @ quat_to_matrix(q).T
        f = pattern_focal(uv, ci, r_i, told.fx, told.fy, told.cx, told.cy)
        assert f == pytest.approx(pattern_focal_reference(told, uv, ci, r_i), rel=1e-12)
        assert f == pytest.approx(g.fx, rel=1e-9)
    same = np.zeros((4, 3))
    same[:, 2] = 1.0  # a degenerate pattern: no angle, no focal length
    uv = rng.uniform(0, 100, (4, 2))
    ci = np.arange(4, dtype=np.intp)
    assert pattern_focal(uv, ci, same, g.fx, g.fy, g.cx, g.cy) == -1.0
    assert pattern_focal_reference(g, uv, ci, same) is None


def test_binomial_tail_equals_scipys_bdtrc():
    """The verification's mismatch probability without ``scipy.special``: against
    ``bdtrc(k - 1, n, p)`` from 1 to 2,000 trials, tails down to 1e-300."""
    from scipy.special import bdtrc

    from citlalli.startracker.verify import binomial_tail

    for n in (1, 2, 5, 17, 40, 150, 2000):
        for p in (1e-9, 1e-4, 0.01, 0.2, 0.5, 0.93, 1.0):
            for k in sorted({0, 1, 2, n // 3, n // 2, n - 1, n, n + 1}):
                ref = float(bdtrc(k - 1, n, p)) if 0 < k <= n else (1.0 if k <= 0 else 0.0)
                got = binomial_tail(k, n, p)
                if ref > 1e-300:
                    assert got == pytest.approx(ref, rel=1e-10), (k, n, p)
                else:
                    assert got < 1e-290


def test_the_candidate_screen_equals_its_plain_statement():
    from citlalli.startracker.attitude import quest
    from citlalli.startracker.identify.common import candidate_fit

    rng = np.random.default_rng(13)
    for _ in range(100):
        n = int(rng.integers(3, 8))
        b = rng.normal(size=(n, 3)) * [0.1, 0.1, 1.0]
        b /= np.linalg.norm(b, axis=1, keepdims=True)
        q0 = quat_canonical(rng.standard_normal(4))
        r = (b + rng.normal(0.0, 1e-4, b.shape)) @ quat_to_matrix(q0).T
        w = rng.uniform(1e6, 1e8, n)
        q, worst = candidate_fit(b, r, w)
        qp = quest.quaternion(b, r, w, compiled=False)
        assert np.abs(q - qp).max() < 1e-12
        assert worst == pytest.approx(np.abs(r @ quat_to_matrix(qp) - b).max(), rel=1e-9)


def test_the_grid_match_equals_the_compiled_greedy_match():
    """``match_grid`` (what kernels-as-Python use) against ``match_greedy``: dense sets full of
    conflicts, sparse ones, ties on a lattice, and radii from a fraction of a cell to many."""
    from citlalli.startracker.verify import match_grid

    for n, m, box, radius in ((5, 9, 20.0, 3.0), (300, 600, 200.0, 3.0), (40, 80, 30.0, 7.5),
                              (200, 150, 1000.0, 0.5)):  # fmt: skip
        a = RNG.uniform(-box, box, (n, 2))
        b = np.concatenate(
            [a[: n // 2] + RNG.normal(0, 1.0, (n // 2, 2)), RNG.uniform(-box, box, (m - n // 2, 2))]
        )
        ga, gb = match_grid(a, b, radius)
        ka, kb = match_greedy(a, b, radius)
        np.testing.assert_array_equal(ga, ka)
        np.testing.assert_array_equal(gb, kb)
    lattice = np.array([[x, y] for x in range(6) for y in range(6)], float)
    ga, gb = match_grid(lattice, lattice + 0.5, 1.0)  # four neighbours at the same distance
    ka, kb = match_greedy(lattice, lattice + 0.5, 1.0)
    np.testing.assert_array_equal(ga, ka)
    np.testing.assert_array_equal(gb, kb)


def test_the_compiled_confirmation_equals_its_plain_statement(solver, monkeypatch):
    """Every candidate the look-up proposes on hard sets (30 % dropped, 5 false stars; 8 and
    15 deg cameras; the focal length known, and told 5 % off so that it is fitted) is
    confirmed or refused alike by the compiled call and by the plain calls, with the same
    stars, attitude, covariance, focal length and mismatch probability."""
    from citlalli.scenarios.app.bench.fov import hinted_geometry
    from citlalli.startracker.centroid import Centroids
    from citlalli.startracker.identify import common, tetra

    calls = []

    def recording(*args, **kwargs):
        calls.append((args, kwargs))
        return common.confirm(*args, **kwargs)

    monkeypatch.setattr(tetra, "confirm", recording)
    monkeypatch.setattr(tetra.TetraIdentifier, "_compiled_run", lambda *a: None)
    cat = build_catalog(CatalogConfig(mag_limit=6.5, merge_separation_arcsec=60.0))
    base = star_camera_preset("lis-15deg").geometry()
    for fov in (8.0, 15.0):
        g = base.from_fov(fov, base.width, base.height)
        shape = (g.height, g.width)
        for c in make_cases(cat, g, 8, seed=int(fov), drop=0.3, false_stars=(5, 5)):
            cents = Centroids.from_pixels(c.uv, shape)
            solver.solve_centroids(cents, g)
            solver.solve_centroids_fov(cents, shape, hinted_geometry(g, 0.05).fov_deg)
    assert len(calls) > 30
    confirmed = fitted = 0
    for args, kwargs in calls:
        a = common.confirm(*args, **{**kwargs, "compiled": True})
        b = common.confirm(*args, **{**kwargs, "compiled": False})
        assert (a is None) == (b is None)
        if a is None:
            continue
        confirmed += 1
        fitted += b.focal_fitted
        np.testing.assert_array_equal(a.matched_centroids, b.matched_centroids)
        np.testing.assert_array_equal(a.matched_stars, b.matched_stars)
        np.testing.assert_array_equal(a.matched_hip, b.matched_hip)
        np.testing.assert_allclose(a.solution.q_ic, b.solution.q_ic, rtol=0, atol=1e-13)
        np.testing.assert_allclose(a.solution.P_c, b.solution.P_c, rtol=1e-10)
        np.testing.assert_allclose(a.solution.residuals_rad, b.solution.residuals_rad,
                                   rtol=1e-8, atol=1e-14)  # fmt: skip
        assert a.focal_px == pytest.approx(b.focal_px, rel=1e-13)
        assert a.focal_fitted == b.focal_fitted
        assert a.mismatch_probability == pytest.approx(b.mismatch_probability, rel=1e-12)
    assert confirmed >= 12 and fitted >= 6


def test_the_compiled_confirmation_leaves_a_field_wider_than_its_cells_undecided(solver):
    """Status 2 (the plain statement decides) when the sky cells given are narrower than the
    field, and ``confirm`` then answers as the plain statement does."""
    from citlalli.startracker.identify.common import confirm, confirm_pinhole

    g = star_camera_preset("lis-15deg").geometry()
    cat = build_catalog(CatalogConfig(mag_limit=6.5, merge_separation_arcsec=60.0))
    db, cfg = solver.db, solver.lis
    c = make_cases(cat, g, 1, seed=5, drop=0.0, false_stars=(0, 0))[0]
    v_c = g.pixels_to_vectors(c.uv)
    sigma = np.full(len(v_c), cfg.centroid_sigma_px / g.fx)
    found = solver.identifier.identify(v_c, c.uv, g, cfg)
    ci, si = found.matched_centroids[:4], found.matched_stars[:4]
    start, stars = np.zeros(6 * 16 * 16 + 1, np.int64), np.zeros(0, np.int64)
    status = confirm_pinhole(ci, si, v_c, True, np.ascontiguousarray(c.uv, float), g.fx, g.fy,
                             g.cx, g.cy, g.width, g.height, db.u_i, start, stars, 0.01, 3.0,
                             1e-5, 4, sigma, False)[0]  # fmt: skip
    assert status == 2
    a = confirm(ci, si, v_c, c.uv, g, db.u_i, db.tree, db.hip, cfg, sigma)
    b = confirm(ci, si, v_c, c.uv, g, db.u_i, db.tree, db.hip, cfg, sigma, compiled=False)
    np.testing.assert_array_equal(a.matched_stars, b.matched_stars)


def test_the_compiled_candidate_runs_equal_the_plain_identification(solver, monkeypatch):
    """Identification with the candidates tried in compiled runs
    (:func:`~citlalli.startracker.identify.tetra.try_candidates`) and one by one through the
    plain calls: the same answer, stars, attitude, focal length and number of candidates
    tried, on hard 8 and 15 deg sets with the focal length known and told 5 % off, and with
    a budget of candidates that runs out."""
    from dataclasses import replace

    from citlalli.scenarios.app.bench.fov import hinted_geometry
    from citlalli.startracker.identify import common, tetra

    plain_confirm = common.confirm
    cat = build_catalog(CatalogConfig(mag_limit=6.5, merge_separation_arcsec=60.0))
    base = star_camera_preset("lis-15deg").geometry()
    ident = solver.identifier
    runs = 0
    for fov in (8.0, 15.0):
        g = base.from_fov(fov, base.width, base.height)
        hinted = base.from_fov(hinted_geometry(g, 0.05).fov_deg, base.width, base.height)
        for c in make_cases(cat, g, 10, seed=3 + int(fov), drop=0.3, false_stars=(5, 5)):
            one = replace(solver.lis, max_candidates=1)
            for geom, known, cfg in ((g, True, solver.lis), (hinted, False, solver.lis),
                                     (hinted, False, one)):  # fmt: skip
                v_c = geom.pixels_to_vectors(c.uv)
                kw = {} if known else {"focal_tolerance": 0.14}
                a = ident.identify(v_c, c.uv, geom, cfg, focal_known=known, **kw)
                with monkeypatch.context() as m:
                    m.setattr(tetra.TetraIdentifier, "_compiled_run", lambda *a: None)
                    m.setattr(tetra, "confirm", lambda *a, **k: plain_confirm(
                        *a, **{**k, "compiled": False}))  # fmt: skip
                    b = ident.identify(v_c, c.uv, geom, cfg, focal_known=known, **kw)
                runs += a.ok
                assert (a.reason, a.candidates_tried) == (b.reason, b.candidates_tried)
                if a.ok:
                    np.testing.assert_array_equal(a.matched_stars, b.matched_stars)
                    np.testing.assert_array_equal(a.matched_centroids, b.matched_centroids)
                    np.testing.assert_allclose(a.solution.q_ic, b.solution.q_ic, atol=1e-13)
                    np.testing.assert_allclose(a.solution.P_c, b.solution.P_c, rtol=1e-10)
                    assert a.focal_px == pytest.approx(b.focal_px, rel=1e-13)
                    assert a.focal_fitted == b.focal_fitted
    assert runs >= 25


def test_window_peaks_equal_their_numpy_statement_and_tell_a_smeared_hot_pixel_from_a_star():
    """Tracking's window search (:func:`~.tracking_kernels.window_peaks`) against
    a NumPy statement of it, on random windows clipped by read-out limits; and its second
    brightest neighbour: below ``psf_hot_ratio`` of the peak for a hot pixel smeared into one
    neighbour (what JPEG leaves), above it for a star of that PSF."""
    from citlalli.startracker.centroid import psf_hot_ratio
    from citlalli.startracker.tracking_kernels import window_peaks

    rng = np.random.default_rng(4)
    img = rng.normal(100.0, 3.0, (120, 160)).astype(np.float32)
    n = 40
    cu0 = rng.integers(0, 160, n)
    cv0 = rng.integers(0, 120, n)
    radii = rng.uniform(2.0, 9.0, n)
    R = int(math.ceil(radii.max())) + 2
    limits = np.stack([np.maximum(cv0 - rng.integers(0, 12, n), 0),
                       np.minimum(cv0 + rng.integers(1, 12, n), 120),
                       np.maximum(cu0 - rng.integers(0, 12, n), 0),
                       np.minimum(cu0 + rng.integers(1, 12, n), 160)], axis=1)  # fmt: skip
    pu, pv, bg, peak, nb = window_peaks(img, cu0, cv0, radii, R, limits.astype(np.int64))
    for k in range(n):
        v0, v1, u0, u1 = limits[k]
        vv, uu = np.mgrid[-R : R + 1, -R : R + 1]
        vv, uu = vv + cv0[k], uu + cu0[k]
        inside = ((vv - cv0[k]) ** 2 + (uu - cu0[k]) ** 2 <= (radii[k] + 2.0) ** 2) & (
            (vv >= v0) & (vv < v1) & (uu >= u0) & (uu < u1)
        )
        vals = img[vv[inside], uu[inside]].astype(float)  # row-major: the kernel's scan order
        j = int(np.argmax(vals))
        bv, bu = vv[inside][j], uu[inside][j]
        b = np.median(vals)
        nbs = sorted(float(img[min(max(bv + dv, v0), v1 - 1), min(max(bu + du, u0), u1 - 1)])
                     for dv, du in ((-1, 0), (1, 0), (0, -1), (0, 1)))  # fmt: skip
        assert (pu[k], pv[k]) == (bu, bv)
        assert bg[k] == pytest.approx(b) and peak[k] == pytest.approx(vals[j] - b)
        assert nb[k] == pytest.approx(nbs[2] - b)
    frame = np.full((60, 60), 100.0, np.float32)
    frame[20, 20] += 150.0
    frame[20, 21] += 52.0  # the codec's smear
    yy, xx = np.mgrid[0:60, 0:60]
    frame += 300.0 * np.exp(-((xx - 40.3) ** 2 + (yy - 40.4) ** 2) / (2 * 0.8**2))
    centres = np.array([20, 40])
    lim = np.tile(np.array([0, 60, 0, 60], np.int64), (2, 1))
    _, _, _, peak, nb = window_peaks(frame, centres, centres, np.array([4.0, 4.0]), 6, lim)
    ratio = psf_hot_ratio(0.8)
    assert nb[0] < ratio * peak[0] and nb[1] > ratio * peak[1]
