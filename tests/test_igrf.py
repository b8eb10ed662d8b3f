"""The compiled IGRF-14 field (sim/igrf.py) against ppigrf, NOAA's calculator and IGRF's own
coefficients; the dipole against IGRF's degree 1; the figures docs/models.md quotes."""

import datetime as dt

import numpy as np
import pytest

from citlalli.errors import ConfigError
from citlalli.sim.environment import dipole_field_i, magnetic_field_i
from citlalli.sim.frames import geodetic_to_itrs, itrs_from_gcrs
from citlalli.sim.igrf import (
    IGRF_RADIUS_M,
    check_igrf_date,
    igrf_coefficients,
    igrf_field_itrs,
    igrf_model,
)
from citlalli.timeutil import julian_date

ppigrf = pytest.importorskip("ppigrf")


def _ppigrf_itrs(r_e: np.ndarray, when: dt.datetime) -> np.ndarray:
    """ppigrf's geocentric (r, theta, phi) components turned into Earth-fixed axes, nT."""
    r = np.linalg.norm(r_e)
    theta = np.arccos(r_e[2] / r)
    phi = np.arctan2(r_e[1], r_e[0])
    br, bt, bp = (
        float(np.squeeze(c))
        for c in ppigrf.igrf_gc(r / 1e3, np.degrees(theta), np.degrees(phi), when)
    )
    st, ct, sp, cp = np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)
    e_r = np.array([st * cp, st * sp, ct])
    e_t = np.array([ct * cp, ct * sp, -st])
    e_p = np.array([-sp, cp, 0.0])
    return br * e_r + bt * e_t + bp * e_p


def _utc(when: dt.datetime) -> str:
    return when.strftime("%Y-%m-%dT%H:%M:%SZ")


@pytest.mark.parametrize(
    "when",
    [
        dt.datetime(1965, 7, 1),  # a degree-10 model (IGRF before 2000)
        dt.datetime(2010, 1, 1),  # on a node
        dt.datetime(2026, 3, 20, 6, 30),  # between 2025 and 2030: the secular variation
        dt.datetime(2029, 12, 31, 23),
    ],
)
def test_compiled_field_equals_ppigrf_to_1e_3_nt(when):
    m = igrf_model()
    gh = igrf_coefficients(julian_date(_utc(when)), m.jd, m.gh)
    rng = np.random.default_rng(7)
    for _ in range(40):
        u = rng.normal(size=3)
        r_e = (IGRF_RADIUS_M + rng.uniform(0.0, 2000e3)) * u / np.linalg.norm(u)
        b = igrf_field_itrs(r_e, gh) * 1e9
        np.testing.assert_allclose(b, _ppigrf_itrs(r_e, when), rtol=0, atol=1e-3)


def test_compiled_field_is_finite_and_right_over_the_poles():
    m = igrf_model()
    when = dt.datetime(2026, 3, 20)
    gh = igrf_coefficients(julian_date(_utc(when)), m.jd, m.gh)
    for z in (6900e3, -6900e3):
        r_e = np.array([0.0, 0.0, z])
        np.testing.assert_allclose(
            igrf_field_itrs(r_e, gh) * 1e9, _ppigrf_itrs(r_e, when), rtol=0, atol=1e-3
        )


# NOAA NCEI's IGRF calculator, east component at 2010.0, 5 km above the WGS-84 ellipsoid
# (the grid ppigrf's tests ship: tests/data/dgrf-2010-01-01/b_e.csv of IAGA-VMOD/ppigrf):
# (latitude deg, longitude deg, B_east nT).
NCEI_2010_EAST = [(80.0, -179.0, 594.3), (80.0, -50.0, -3530.4), (80.0, 60.0, 3036.5)]


@pytest.mark.parametrize("lat, lon, b_east", NCEI_2010_EAST)
def test_compiled_field_equals_noaas_calculator(lat, lon, b_east):
    m = igrf_model()
    gh = igrf_coefficients(julian_date("2010-01-01T00:00:00Z"), m.jd, m.gh)
    b_e = igrf_field_itrs(geodetic_to_itrs(lat, lon, 5e3), gh) * 1e9
    east = np.array([-np.sin(np.radians(lon)), np.cos(np.radians(lon)), 0.0])
    assert float(b_e @ east) == pytest.approx(b_east, abs=0.1)  # its figures to 0.1 nT


def test_secular_variation_is_igrf_14s_linear_one():
    # IGRF-14's g_1^0: -29350.0 nT at 2025.0 with SV +12.6 nT/yr to 2030.0 (the .shc's last
    # column is 2025.0 + 5 SV = -29287.0); halfway in time, halfway in value.
    m = igrf_model()
    jd25, jd30 = julian_date("2025-01-01T00:00:00Z"), julian_date("2030-01-01T00:00:00Z")
    assert igrf_coefficients(jd25, m.jd, m.gh)[0, 1, 0] == pytest.approx(-29350.0)
    g_mid = igrf_coefficients(0.5 * (jd25 + jd30), m.jd, m.gh)[0, 1, 0]
    assert g_mid == pytest.approx(-29350.0 + 2.5 * 12.6, abs=1e-9)


def test_dipole_is_igrf_degree_one_at_2025_with_igrfs_radius():
    m = igrf_model()
    jd = julian_date("2025-01-01T00:00:00Z")
    gh = igrf_coefficients(jd, m.jd, m.gh).copy()
    gh[:, 2:, :] = 0.0  # degree 1 only
    rng = np.random.default_rng(3)
    for _ in range(10):
        u = rng.normal(size=3)
        r_e = 6878e3 * u / np.linalg.norm(u)
        np.testing.assert_allclose(
            dipole_field_i(r_e, np.eye(3)), igrf_field_itrs(r_e, gh), rtol=1e-12, atol=1e-18
        )


def test_a_run_outside_igrf_14_is_refused_naming_the_epoch():
    jd = julian_date("2029-12-20T00:00:00Z")
    check_igrf_date("epoch_utc", "2029-12-20T00:00:00Z", jd, jd + 10)
    with pytest.raises(ConfigError, match="epoch_utc.*1900-01-01 to 2030-01-01"):
        check_igrf_date("epoch_utc", "2029-12-20T00:00:00Z", jd, jd + 13)
    with pytest.raises(ConfigError, match="epoch_utc"):
        jd = julian_date("1899-06-01T00:00:00Z")
        check_igrf_date("epoch_utc", "1899-06-01T00:00:00Z", jd, jd)


def dipole_vs_igrf(alt_m: float = 500e3, when: str = "2026-03-20T00:00:00Z"):
    """Direction error (deg) and magnitude ratio of the dipole against IGRF-14 on a 2-degree
    latitude-longitude grid at ``alt_m`` above the WGS-84 ellipsoid (area-weighted)."""
    jd = julian_date(when)
    R_it = itrs_from_gcrs(jd).T
    ang, ratio, weight = [], [], []
    for lat in np.arange(-89.0, 90.0, 2.0):
        for lon in np.arange(-180.0, 180.0, 2.0):
            r_i = R_it @ geodetic_to_itrs(lat, lon, alt_m)
            b_ig = magnetic_field_i(r_i, jd, "igrf")
            b_di = magnetic_field_i(r_i, jd, "dipole")
            c = b_ig @ b_di / (np.linalg.norm(b_ig) * np.linalg.norm(b_di))
            ang.append(np.degrees(np.arccos(min(1.0, c))))
            ratio.append(np.linalg.norm(b_di) / np.linalg.norm(b_ig))
            weight.append(np.cos(np.radians(lat)))
    ang, ratio, w = np.array(ang), np.array(ratio), np.array(weight)
    rms = float(np.sqrt(np.sum(w * ang**2) / np.sum(w)))
    return rms, float(ang.max()), float(ratio.min()), float(ratio.max())


def test_dipole_against_igrf_at_500_km_the_issues_figures():
    # Issue #31 measured 11.1 deg RMS, 35 deg worst, magnitude 0.71-1.74x (dipole / IGRF).
    rms, worst, lo, hi = dipole_vs_igrf()
    assert 10.0 < rms < 12.5
    assert 30.0 < worst < 40.0
    assert 0.65 < lo < 0.8 and 1.6 < hi < 1.9


if __name__ == "__main__":  # the figures of docs/models.md
    rms, worst, lo, hi = dipole_vs_igrf()
    print(f"dipole vs IGRF-14 at 500 km, 2026-03-20: RMS {rms:.2f} deg, worst {worst:.2f} deg,"
          f" |B| ratio {lo:.3f}-{hi:.3f}")  # fmt: skip
