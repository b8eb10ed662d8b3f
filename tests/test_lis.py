"""Lost-in-space identification: success, no false solutions, speed-independent checks."""

import numpy as np
import pytest

from citlalli.random import stream
from citlalli.rotations import attitude_error, quat_normalize
from citlalli.scenarios.app.bench.lis_cases import classify, make_cases
from citlalli.startracker.catalog import CatalogConfig, build_catalog
from citlalli.startracker.centroid import CentroidConfig, Centroids
from citlalli.startracker.identify import LisConfig
from citlalli.startracker.identify.database import DatabaseConfig, load_database
from citlalli.startracker.reasons import Reason
from citlalli.startracker.render import StarRenderer
from citlalli.startracker.sensor import star_camera_preset
from citlalli.startracker.tracker import StarTracker, TrackerConfig

GEOM = star_camera_preset("lis-15deg").geometry()
CAT = build_catalog(CatalogConfig(mag_limit=6.5, merge_separation_arcsec=60.0))


def run(solver, cases):
    ok = false = 0
    for c in cases:
        res = solver.solve_centroids(Centroids.from_pixels(c.uv, (GEOM.height, GEOM.width)), GEOM)
        if res.ok:
            if classify(c.q_ic, res.attitude) == "ok":
                ok += 1
            else:
                false += 1
    return ok / len(cases), false


def test_lis_500_random_attitudes_10pc_dropped_2_3_false_stars(solver):
    cases = make_cases(CAT, GEOM, 500, seed=1, drop=0.10, false_stars=(2, 3))
    success, false = run(solver, cases)
    print(f"LIS success {success:.4f}, false solutions {false}")
    assert success >= 0.995
    assert false == 0


def test_lis_harsh_30pc_dropped_5_false_stars(solver):
    cases = make_cases(CAT, GEOM, 500, seed=2, drop=0.30, false_stars=(5, 5))
    success, false = run(solver, cases)
    print(f"LIS (30 % dropped, 5 false) success {success:.4f}, false {false}")
    assert success >= 0.99 and false == 0


def test_no_attitude_lies_far_outside_its_own_covariance(solver):
    """1 px centroid noise (told to the solver) and 2 false stars, 300 solves: the error of
    each returned attitude against the truth, roll included, stays within the chi-square
    99.99 % bound (21.1, 3 dof) of its own covariance, and the mean NEES is near 3. Before the
    wide re-match a solution fitted to a patch of the field came back 0.76 deg off in roll,
    at NEES 38."""
    from dataclasses import replace

    from citlalli.rotations import quat_multiply

    cases = make_cases(CAT, GEOM, 300, seed=11, noise_px=1.0, drop=0.1, false_stars=(2, 2))
    nees = []
    for c in cases:
        cents = Centroids.from_pixels(c.uv, (GEOM.height, GEOM.width))
        res = solver.solve_centroids(replace(cents, sigma_px=np.ones(len(c.uv))), GEOM)
        if not res.ok:
            continue
        dq = quat_multiply(np.array([1.0, -1.0, -1.0, -1.0]) * c.q_ic, res.q_ic)
        e = 2.0 * np.sign(dq[0]) * dq[1:]  # rad, camera axes
        nees.append(float(e @ np.linalg.solve(res.attitude.P_c, e)))
    nees = np.array(nees)
    assert len(nees) >= 297
    assert nees.max() < 21.1, np.sort(nees)[-5:]
    assert 2.6 < nees.mean() < 3.5


def test_pure_noise_is_rejected_without_a_false_attitude(solver):
    rng = np.random.default_rng(3)
    for _ in range(30):
        uv = rng.uniform([0, 0], [GEOM.width, GEOM.height], (int(rng.integers(5, 40)), 2))
        res = solver.solve_centroids(Centroids.from_pixels(uv, (GEOM.height, GEOM.width)), GEOM)
        assert not res.ok and res.reason in (Reason.NO_MATCH, Reason.TOO_FEW_STARS)


def test_attitude_errors_from_rendered_frames_match_the_reported_covariance(solver):
    cfg = star_camera_preset("lis-15deg")
    r = StarRenderer(cfg, build_catalog(CatalogConfig(mag_limit=7.0)), stream(8, "camera_noise"))
    tracker = StarTracker(
        r.geometry,
        solver,
        config=TrackerConfig(
            centroid=CentroidConfig(psf_sigma_px=0.8, gain_e_per_dn=cfg.sensor.gain_e_per_dn)
        ),
    )
    rng = np.random.default_rng(9)
    chi2 = []
    for _ in range(60):
        q = quat_normalize(rng.standard_normal(4))
        out = tracker.process(r.render(q).image, 0.0)
        tracker.reset()
        assert out.valid
        e = attitude_error(q, out.q_ic)
        chi2.append(e @ np.linalg.solve(out.P_c, e))
    # chi^2 with 3 degrees of freedom: mean 3, and the 95 % band of the mean of 60 is ~ +-0.9
    print(f"mean chi2 {np.mean(chi2):.2f} over 60 frames")
    assert 2.0 < np.mean(chi2) < 4.2


def test_database_builds_reproducibly_and_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("CITLALLI_CACHE_DIR", str(tmp_path))
    cfg = DatabaseConfig(fov_min_deg=14.0, fov_max_deg=16.0, mag_limit=5.5)
    a = load_database(cfg)
    b = load_database(cfg, refresh=True)
    np.testing.assert_array_equal(a.keys, b.keys)
    np.testing.assert_array_equal(a.patterns, b.patterns)
    assert len(list(tmp_path.glob("patterns-*.npz"))) == 1
    c = load_database(cfg)
    np.testing.assert_array_equal(a.keys, c.keys)


def test_lis_config_is_used(solver):
    """The solver's ``LisConfig`` decides: the covariance scales with the square of its
    ``centroid_sigma_px`` (QUEST's covariance is linear in the measurement variance), a match
    radius far below the centroids' error matches nothing, and a mismatch threshold below the
    accepted solution's mismatch probability refuses it."""
    from citlalli.startracker.solver import Solver

    cases = make_cases(CAT, GEOM, 5, seed=4, drop=0.0, false_stars=(0, 0))
    cents = Centroids.from_pixels(cases[0].uv, (GEOM.height, GEOM.width))
    res = solver.solve_centroids(cents, GEOM)
    assert res.ok and res.mismatch_probability < LisConfig().mismatch_threshold
    assert classify(cases[0].q_ic, res.attitude) == "ok"

    wide = Solver(solver.db, lis=LisConfig(centroid_sigma_px=2 * LisConfig().centroid_sigma_px))
    res2 = wide.solve_centroids(cents, GEOM)
    assert res2.ok
    np.testing.assert_array_equal(res2.matched_hip, res.matched_hip)
    np.testing.assert_allclose(res2.attitude.P_c, 4.0 * res.attitude.P_c, rtol=1e-9)

    blind = Solver(solver.db, lis=LisConfig(match_radius_px=1e-4))
    assert blind.solve_centroids(cents, GEOM).reason is Reason.NO_MATCH

    strict = Solver(solver.db, lis=LisConfig(mismatch_threshold=res.mismatch_probability / 10))
    assert not strict.solve_centroids(cents, GEOM).ok


@pytest.mark.slow
def test_an_identifier_that_does_not_fit_the_focal_length_gets_it_fitted(solver):
    """A scale-free identifier (``needs_focal_length = False``, as a plugin may be) whose
    result leaves the focal length as the candidate's estimate: the solver refits it and
    matches again (``Solver._refine``), to the FOV the tetra path's own fit gives and an
    attitude within one sigma of its (the refit keeps every match; the tetra path's robust
    fit may drop one), from a FOV told 5 % off."""
    from dataclasses import replace

    from citlalli.startracker.solver import Solver

    class Unfitted:
        name, needs_focal_length = "unfitted", False

        def __init__(self, inner):
            self.inner = inner

        def identify(self, *args, **kwargs):
            ident = self.inner.identify(*args, **kwargs)
            if not ident.ok:
                return ident
            # the candidate pattern's focal length, 0.3 % off, and no fit
            return replace(ident, focal_px=ident.focal_px * 1.003, focal_fitted=False)

    plain = Solver(solver.db)
    plain.identifier = Unfitted(solver.identifier)
    shape = (GEOM.height, GEOM.width)
    for c in make_cases(CAT, GEOM, 20, seed=7, drop=0.1, false_stars=(1, 2)):
        cents = Centroids.from_pixels(c.uv, shape)
        a = solver.solve_centroids_fov(cents, shape, GEOM.fov_deg * 1.05)
        b = plain.solve_centroids_fov(cents, shape, GEOM.fov_deg * 1.05)
        assert a.ok and b.ok and classify(c.q_ic, b.attitude) == "ok"
        assert b.fov_deg == pytest.approx(a.fov_deg, rel=2e-4)
        d = attitude_error(a.q_ic, b.q_ic)  # well inside one sigma of either fit
        assert d @ np.linalg.solve(a.attitude.P_c, d) < 1.0


def test_each_pattern_gets_the_ratio_tolerance_its_centroids_allow(solver):
    """The ratio tolerance follows the centroids' predicted errors: 2 px centroid noise told
    to the solver still solves (as the fixed tolerance does: 299 of 300 either way, measured),
    and the settings are checked."""
    from dataclasses import replace

    from citlalli.errors import ConfigError
    from citlalli.startracker.solver import Solver

    cases = make_cases(CAT, GEOM, 60, seed=11, noise_px=2.0, drop=0.1, false_stars=(2, 2))
    fixed = Solver(solver.db, lis=LisConfig(ratio_sigmas=0.0))
    shape = (GEOM.height, GEOM.width)
    ok = {"adaptive": 0, "fixed": 0}
    for c in cases:
        cents = replace(Centroids.from_pixels(c.uv, shape), sigma_px=np.full(len(c.uv), 2.0))
        for name, s in (("adaptive", solver), ("fixed", fixed)):
            r = s.solve_centroids(cents, GEOM)
            ok[name] += bool(r.ok and classify(c.q_ic, r.attitude) == "ok")
    assert ok["adaptive"] >= 59 and ok["fixed"] >= 59, ok
    with pytest.raises(ConfigError, match="lis.ratio_tolerance_min"):
        LisConfig(ratio_tolerance_min=0.01)
    with pytest.raises(ConfigError, match="lis.ratio_sigmas"):
        LisConfig(ratio_sigmas=-1.0)


def test_a_6_deg_camera_solves_with_a_database_sized_to_its_hint():
    """Below the default database's 8 deg: a 6.1 deg camera told its FOV 5 % off gets a
    database whose fields span the hint's tolerance (``solve_cli.database_for``, as
    ``citlalli solve --fov-deg`` builds it; here to magnitude 7 and 7 pattern stars a field,
    ~3 s to build). Rendered frames hold 3-13 stars to magnitude 7, so some have too few to
    solve; those that solve are right, with the FOV fitted to 0.5 %."""
    from dataclasses import replace

    from citlalli.scenarios.app.solve_cli import database_for
    from citlalli.startracker.sensor import OpticsConfig
    from citlalli.startracker.solver import Solver

    hint = 6.1 * 1.05
    db_cfg = database_for(hint, 7.0)
    assert db_cfg.fov_min_deg < 6.1 < db_cfg.fov_max_deg < 8.0
    solver = Solver(load_database(replace(db_cfg, pattern_stars=7)))
    cfg = star_camera_preset("narrow-10deg", fov_deg=6.1, width=1024, height=768,
                             render_mag_limit=7.0,
                             optics=OpticsConfig(aperture_mm=30.0, exposure_s=0.2))  # fmt: skip
    r = StarRenderer(cfg, build_catalog(CatalogConfig(mag_limit=7.0)), stream(4, "camera_noise"))
    rng = np.random.default_rng(7)
    solved = 0
    for _ in range(8):
        q = quat_normalize(rng.standard_normal(4))
        res = solver.solve_image(r.render(q).image, fov_deg=hint)
        if res.ok:
            solved += 1
            assert classify(q, res.attitude) == "ok"
            assert res.fov_deg == pytest.approx(6.1, rel=0.005)
        else:
            assert res.reason in (Reason.TOO_FEW_STARS, Reason.NO_MATCH)
    assert solved >= 4
