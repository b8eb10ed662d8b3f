"""Lost in space on frames with a lit foreground (issue #28): more bright false spots than
stars, bunched in one part of the frame (scenarios/app/bench/foreground.py), solved by spreading the
pattern stars over the frame (startracker.centroid.spread_order in Solver.solve_image)."""

import math

import numpy as np
import pytest

from citlalli.random import stream
from citlalli.rotations import quat_to_matrix
from citlalli.scenarios.app.bench.foreground import add_lit_foreground, foreground_frames
from citlalli.startracker.catalog import CatalogConfig, build_catalog, radec_to_unit
from citlalli.startracker.centroid import find_centroids, spread_order
from citlalli.startracker.render import StarRenderer
from citlalli.startracker.sensor import star_camera_preset


def test_spread_order_takes_the_brightest_of_each_cell_first():
    # 100 x 100 frame, 2 x 2 cells: spots 0-3 in the top-left cell, 4 top-right, 5 bottom-left.
    uv = np.array([[10, 10], [20, 20], [30, 30], [40, 40], [80, 10], [10, 80]], float)
    order = spread_order(uv, (100, 100), cells=2)
    assert order.tolist() == [0, 4, 5, 1, 2, 3]
    assert sorted(order.tolist()) == list(range(len(uv)))  # a permutation
    # One cell: brightness order kept.
    assert spread_order(uv, (100, 100), cells=1).tolist() == list(range(6))
    with pytest.raises(ValueError, match="cells"):
        spread_order(uv, (100, 100), cells=0)


def test_the_foreground_lights_only_its_band_and_keeps_the_dtype():
    img = np.full((200, 300), 100, np.uint16)
    out = add_lit_foreground(img, 50, np.random.default_rng(0), 3000.0, height_fraction=0.3)
    assert out.dtype == np.uint16 and out.shape == img.shape
    # The band's top edge is at most 0.3 * (1 + 0.5) of the height from the bottom.
    assert np.array_equal(out[: 200 - 90 - 1], img[: 200 - 90 - 1])
    assert out[-20:].mean() > img[-20:].mean() + 100  # glow and blobs at the bottom
    with pytest.raises(ValueError, match="image"):
        add_lit_foreground(img.astype(float), 5, np.random.default_rng(0), 1.0)
    with pytest.raises(ValueError, match="height_fraction"):
        add_lit_foreground(img, 5, np.random.default_rng(0), 1.0, height_fraction=1.5)


def _off_arcsec(res, q_ic) -> float:
    b = radec_to_unit(math.radians(res.ra_deg), math.radians(res.dec_deg))
    return math.degrees(math.acos(min(1.0, float(quat_to_matrix(q_ic)[:, 2] @ b)))) * 3600.0


def test_a_frame_with_twice_as_many_false_spots_as_stars_is_solved(solver):
    cfg = star_camera_preset("lis-15deg")
    r = StarRenderer(cfg, build_catalog(CatalogConfig(mag_limit=7.0)), stream(11, "camera_noise"))
    fov = r.geometry.fov_deg
    frames = foreground_frames(
        r, lambda img: len(find_centroids(img.astype(np.float64), solver.centroid)), (0.67,), 3, 11
    )[0.67]
    solved = 0
    for fr in frames:
        assert fr.n_false >= 2 * fr.n_star_spots - 1  # twice as many false spots as stars
        res = solver.solve_image(fr.image, fov_deg=fov * 1.05)
        if res.ok:
            assert _off_arcsec(res, fr.q_ic) < 30.0  # never a false solution
            solved += 1
        # Brightest first alone (what the retry adds to): the false spots hide the stars.
        cents = find_centroids(fr.image.astype(np.float64), solver.centroid)
        assert not solver.solve_centroids_fov(cents, fr.image.shape, fov * 1.05).ok
    assert solved >= 2
