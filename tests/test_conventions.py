"""End to end: the MuJoCo camera mount, q_ib, and the pixel a known star lands on."""

import math

import numpy as np

from citlalli.random import stream
from citlalli.rotations import quat_conj, quat_from_axis_angle, quat_multiply
from citlalli.sim.model import build_model
from citlalli.startracker.camera import CameraMount, q_ic_from_pointing
from citlalli.startracker.catalog import CatalogConfig, build_catalog, unit_to_radec
from citlalli.startracker.render import StarRenderer
from citlalli.startracker.sensor import star_camera_preset


def test_vega_lands_where_the_conventions_say():
    sc = build_model()
    mount = CameraMount(sc.star_tracker.R_bs)
    cat = build_catalog(CatalogConfig(mag_limit=6.0))
    r = StarRenderer(star_camera_preset("narrow-10deg"), cat, stream(0, "camera_noise"), mount)
    k = cat.index_of(91262)  # Vega
    ra, dec = (math.degrees(x) for x in unit_to_radec(cat.u_i[k]))
    q_ic = q_ic_from_pointing(ra, dec, 20.0)
    q_ib = quat_multiply(q_ic, quat_conj(mount.q_bc))  # q_ib = q_ic ⊗ q_cb
    g = r.geometry
    j = np.flatnonzero(r.render_body(q_ib, noise=False).truth.hip == 91262)[0]
    f = r.render_body(q_ib, noise=False)
    assert abs(f.truth.u[j] - g.cx) < 0.01 and abs(f.truth.v[j] - g.cy) < 0.01
    # Turn the body by +0.5 deg about +Z_b, which is the camera's +y (image rows): the star
    # direction turns by -0.5 deg about y in c, so it moves to smaller columns, same row.
    eps = math.radians(0.5)
    q_ib2 = quat_multiply(q_ib, quat_from_axis_angle([0, 0, 1], eps))
    f2 = r.render_body(q_ib2, noise=False)
    j2 = np.flatnonzero(f2.truth.hip == 91262)[0]
    assert abs(f2.truth.u[j2] - (g.cx - g.fx * math.tan(eps))) < 1e-6
    assert abs(f2.truth.v[j2] - g.cy) < 1e-6
    # A body rate about +X_b (= x_c) smears along the rows.
    f3 = r.render_body(q_ib, w_b=(0.01, 0.0, 0.0), noise=False)
    assert f3.smear_px[j] > 5.0
