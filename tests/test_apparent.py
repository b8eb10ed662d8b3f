"""Apparent places against astropy 8.0.3's GCRS with the observer's position and velocity
(tests/data/frames_astropy.json), their inverse, and the tracker's aberration correction."""

import json
from pathlib import Path

import numpy as np
import pytest

from citlalli.rotations import attitude_error, quat_exp, quat_to_matrix
from citlalli.sim import ephemeris as eph
from citlalli.startracker.aberration import corrected_attitude
from citlalli.startracker.apparent import (
    C_M_S,
    apparent_directions,
    catalog_directions,
    observer_velocity_i,
)
from citlalli.startracker.attitude import qmethod
from citlalli.timeutil import julian_date

ARCSEC = np.pi / 648000.0
RECORDS = json.loads((Path(__file__).parent / "data" / "frames_astropy.json").read_text())[
    "records"
]


def angle_arcsec(a, b) -> np.ndarray:
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, 1))) * 3600


def test_apparent_places_against_astropy_gcrs_with_observer_velocity():
    worst, shift = 0.0, []
    for r in RECORDS:
        v = observer_velocity_i(eph.earth_velocity_bcrs(julian_date(r["utc"])), r["observer_v_m_s"])
        u = np.array(r["stars_catalog_i"])
        a = apparent_directions(u, v)
        worst = max(worst, angle_arcsec(a, r["stars_apparent_i"]).max())
        shift.extend(angle_arcsec(a, u))
    assert worst < 0.1  # astropy adds light deflection (< 0.023" at >= 20 deg from the Sun)
    assert 15.0 < np.median(shift) and max(shift) < 27.0  # |v| / c = 20.5" + 5.2" at most


def test_aberration_is_the_relativistic_displacement():
    # 90 deg from the apex the displacement is asin(|V|) (special relativity), times 1 + 2e-8
    # (ERFA's term of the Sun's potential at 1 au, 2 GM / (c^2 au)).
    v = np.array([0.0, 0.0, 29.8e3])
    a = apparent_directions([[1.0, 0.0, 0.0]], v)[0]
    assert np.arctan2(a[2], a[0]) == pytest.approx(np.arcsin(29.8e3 / C_M_S), rel=5e-8)
    # Stars move towards the apex, by |V| sin(theta).
    th = np.radians(30.0)
    a = apparent_directions([[np.sin(th), 0.0, np.cos(th)]], v)[0]
    moved = th - np.arctan2(a[0], a[2])
    assert moved == pytest.approx(29.8e3 / C_M_S * np.sin(th), rel=1e-4)
    with pytest.raises(ValueError, match="observer velocity"):
        apparent_directions([[1.0, 0.0, 0.0]], [4e5, 0.0, 0.0])


def test_catalog_directions_invert_apparent_directions():
    rng = np.random.default_rng(1)
    u = rng.normal(size=(500, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.array([-2.9e4, 5.1e3, 7.2e3])
    back = catalog_directions(apparent_directions(u, v), v)
    assert angle_arcsec(back, u).max() < 1e-9


def _field(rng, q_ic, n=12, radius_deg=8.0):
    """Catalogue unit vectors of ``n`` stars in a camera's field."""
    R = quat_to_matrix(q_ic)
    x = rng.uniform(-1, 1, (n, 2)) * np.tan(np.radians(radius_deg))
    b = np.column_stack([x, np.ones(n)])
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    return b @ R.T


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_corrected_attitude_equals_the_truth(seed):
    rng = np.random.default_rng(seed)
    q_true = quat_exp(rng.normal(size=3))
    v = rng.normal(size=3)
    v = 37.0e3 * v / np.linalg.norm(v)  # Earth's 30 km/s + a LEO spacecraft's, worst case
    u = _field(rng, q_true)  # catalogue directions of the stars in the field
    b_c = apparent_directions(u, v) @ quat_to_matrix(q_true)  # what the camera sees
    q_solved = qmethod.solve(b_c, u).q_ic  # matched against the catalogue
    err_solved = np.linalg.norm(attitude_error(q_true, q_solved)) / ARCSEC
    assert 5.0 < err_solved < 30.0  # the uncorrected tracker's error (~20")
    q_fixed = corrected_attitude(q_solved, b_c, v)
    assert np.linalg.norm(attitude_error(q_true, q_fixed)) / ARCSEC < 0.01


def test_correction_with_noise_equals_the_solution_from_apparent_places():
    rng = np.random.default_rng(7)
    q_true = quat_exp([0.3, -1.2, 0.4])
    v = np.array([2.1e4, -2.2e4, 4.0e3])
    u = _field(rng, q_true, n=20)
    b_c = apparent_directions(u, v) @ quat_to_matrix(q_true)
    b_c = b_c + rng.normal(scale=5.0 * ARCSEC, size=b_c.shape)  # 5" centroid noise
    b_c /= np.linalg.norm(b_c, axis=1, keepdims=True)
    sigma = np.full(len(u), 5.0 * ARCSEC)
    q_ref = qmethod.solve(b_c, apparent_directions(u, v), sigma).q_ic
    q_fixed = corrected_attitude(qmethod.solve(b_c, u, sigma).q_ic, b_c, v, sigma)
    assert np.linalg.norm(attitude_error(q_ref, q_fixed)) / ARCSEC < 0.01
    with pytest.raises(ValueError, match="b_c has shape"):
        corrected_attitude(q_ref, b_c[:1], v)


def _spot_centroid(image, u0, v0, half=7):
    """First moment of a spot around (u0, v0) above the window's border level."""
    u0, v0 = int(round(u0)), int(round(v0))
    win = image[v0 - half : v0 + half + 1, u0 - half : u0 + half + 1].astype(float)
    border = np.concatenate([win[0], win[-1], win[:, 0], win[:, -1]])
    w = np.clip(win - np.median(border), 0.0, None)
    vv, uu = np.mgrid[-half : half + 1, -half : half + 1]
    return np.array([u0 + (w * uu).sum() / w.sum(), v0 + (w * vv).sum() / w.sum()])


def test_a_rendered_star_sits_at_its_apparent_place():
    from citlalli.random import stream
    from citlalli.startracker.camera import q_ic_from_pointing
    from citlalli.startracker.catalog import CatalogConfig, build_catalog, unit_to_radec
    from citlalli.startracker.render import StarRenderer
    from citlalli.startracker.sensor import SensorConfig, star_camera_preset

    cat = build_catalog(CatalogConfig(mag_limit=6.0))
    quiet = SensorConfig(prnu=0.0, dsnu_e_per_s=0.0, hot_pixel_fraction=0.0)
    cfg = star_camera_preset("narrow-10deg", sensor=quiet)
    k = cat.index_of(27989)  # Betelgeuse, off the boresight by ~2 deg
    ra, dec = (np.degrees(x) for x in unit_to_radec(cat.u_i[k]))
    q_ic = q_ic_from_pointing(ra + 2.0, dec - 1.0, 20.0)
    v = 29.8e3 * np.cross(cat.u_i[k], [0.0, 0.0, 1.0])  # ~90 deg from the apex: ~20" shift
    g = StarRenderer(cfg, cat, stream(1, "camera_noise")).geometry
    frames = [
        StarRenderer(cfg, cat, stream(1, "camera_noise")).render(q_ic, noise=False, v_obs_m_s=vel)
        for vel in (None, v)
    ]
    R_ic = quat_to_matrix(q_ic)
    at = [
        g.project(u[None] @ R_ic)[0][0]
        for u in (cat.u_i[k], apparent_directions(cat.u_i[k][None], v)[0])
    ]
    j = [int(np.flatnonzero(f.truth.hip == 27989)[0]) for f in frames]
    for f, jj, uv in zip(frames, j, at, strict=True):
        np.testing.assert_allclose([f.truth.u[jj], f.truth.v[jj]], uv, atol=1e-9)
    measured = [_spot_centroid(f.image, *uv) for f, uv in zip(frames, at, strict=True)]
    shift_px = np.linalg.norm(at[1] - at[0])
    assert shift_px > 0.4  # ~20" of aberration at the preset's ~35"/px
    # The centroid moves by the apparent place's move (its own sub-pixel bias cancels).
    np.testing.assert_allclose(measured[1] - measured[0], at[1] - at[0], atol=0.02)


def test_the_built_in_tracker_corrects_aberration(solver):
    """Frames rendered at apparent places: the tracker given the velocity is as good as on
    frames without aberration (same noise); without it, ~20" off."""
    from citlalli.random import stream
    from citlalli.startracker.camera import q_ic_from_pointing
    from citlalli.startracker.catalog import CatalogConfig, build_catalog
    from citlalli.startracker.centroid import CentroidConfig
    from citlalli.startracker.render import StarRenderer
    from citlalli.startracker.sensor import star_camera_preset
    from citlalli.startracker.tracker import StarTracker, TrackerConfig
    from citlalli.startracker.tracking import TrackingConfig

    cfg = star_camera_preset("lis-15deg")
    cat = build_catalog(CatalogConfig(mag_limit=7.0))
    gain = cfg.sensor.gain_e_per_dn
    tc = TrackerConfig(
        centroid=CentroidConfig(psf_sigma_px=0.8, gain_e_per_dn=gain),
        tracking=TrackingConfig(gain_e_per_dn=gain),
    )
    v = np.array([6.0e3, -2.0e3, 3.0e4])  # Earth's + a LEO spacecraft's, towards the pole
    err = {"plain": [], "corrected": [], "uncorrected": []}
    for k, (ra, dec, roll) in enumerate([(120, 10, 10), (250, -15, 80), (10, 20, 200)]):
        q = q_ic_from_pointing(ra, dec, roll)
        for case, v_render, v_tracker in (
            ("plain", None, None), ("corrected", v, v), ("uncorrected", v, None)
        ):  # fmt: skip
            r = StarRenderer(cfg, cat, stream(10 + k, "camera_noise"))
            st = StarTracker(r.geometry, solver, config=tc)
            out = st.process(r.render(q, v_obs_m_s=v_render).image, 0.0, v_obs_m_s=v_tracker)
            assert out.valid
            # Cross-boresight error (about c X, Y): where aberration acts; roll is noisier.
            err[case].append(np.linalg.norm(attitude_error(q, out.q_ic)[:2]) / ARCSEC)
    plain, corrected = np.array(err["plain"]), np.array(err["corrected"])
    # Within the tracker's noise (a few arcsec; the 0.6 px shift of every star changes how the
    # same noise falls on it, so frame by frame the two differ by a few arcsec).
    # Measured: plain 0.96 / 0.38 / 0.92", corrected 0.78 / 0.45 / 0.62", uncorrected 21.9 /
    # 20.6 / 18.7".
    assert np.sqrt(np.mean(corrected**2)) < np.sqrt(np.mean(plain**2)) + 0.5
    assert min(err["uncorrected"]) > 12.0  # the aberration's rotational part, ~20" here
    off = StarTracker(r.geometry, solver, config=replace_config(tc, aberration_correction=False))
    out = off.process(r.render(q, v_obs_m_s=v).image, 0.0, v_obs_m_s=v)
    assert np.linalg.norm(attitude_error(q, out.q_ic)[:2]) / ARCSEC > 12.0  # switched off


def replace_config(config, **changes):
    from dataclasses import replace

    return replace(config, **changes)
