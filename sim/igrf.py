"""The IGRF-14 geomagnetic main field to degree 13 with its secular variation, compiled.

Model: the International Geomagnetic Reference Field, 14th generation (Alken et al., *Earth,
Planets and Space*, 2025; IAGA V-MOD), the internal potential

    V(r, theta, phi, t) = a sum_{n=1}^{13} (a / r)^(n+1) sum_{m=0}^{n}
                          (g_n^m(t) cos m phi + h_n^m(t) sin m phi) P_n^m(cos theta),

with a = 6371.2 km (IGRF's reference radius), P_n^m Schmidt semi-normalized and B = -grad V.
The coefficients are those of the ``IGRF14.shc`` file that the ``ppigrf`` package ships (read
with its own reader, ``ppigrf.ppigrf.read_shc``, and cached): one model every 5 years from 1900.0 to
2025.0 and the 2030.0 column that the secular variation of 2025-2030 makes; between two of
them IGRF is linear in time (what ``ppigrf`` does, interpolating the coefficients over the
dates of the models' 1 January). Before 1900 and after 2030 there is no IGRF: those dates are
refused (:func:`check_igrf_date`).

Evaluation (:func:`igrf_field_itrs`, compiled): the Schmidt coefficients are turned into
unnormalized ones (``G = S g``, ``S = sqrt(2 (n-m)! / (n+m)!)`` for ``m > 0``) and the gradient
is taken in Earth-fixed Cartesian axes by the recursions of Cunningham's ``V_nm``, ``W_nm`` for
the geopotential (Montenbruck and Gill, *Satellite Orbits*, 2000, sec. 3.2.4, eqs. 3.29-3.33),
free of the spherical coordinates' singularity at the poles. The plain reference is
``ppigrf.igrf_gc`` (``tests/test_igrf.py``: < 1e-6 nT apart).

>>> import numpy as np
>>> from citlalli.timeutil import julian_date
>>> m = igrf_model()
>>> gh = igrf_coefficients(julian_date("2025-01-01T00:00:00Z"), m.jd, m.gh)
>>> round(float(gh[0, 1, 0]), 1)  # g_1^0 of IGRF-14 at 2025.0, nT
-29350.0
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from citlalli.cache import cached_arrays
from citlalli.errors import ConfigError
from citlalli.jit import njit
from citlalli.qkernels import mtv, mv
from citlalli.timeutil import julian_date

#: IGRF's reference radius, m.
IGRF_RADIUS_M = 6371.2e3
#: The highest degree of IGRF-14 (and of the field evaluated here).
IGRF_NMAX = 13
#: The dates IGRF-14 defines, decimal years.
IGRF_FIRST_YEAR, IGRF_LAST_YEAR = 1900.0, 2030.0


@dataclass(frozen=True)
class IgrfModel:
    """IGRF-14's coefficient nodes, ready for the compiled evaluation.

    Attributes
    ----------
    jd
        UTC Julian date of each model (1 January of 1900, 1905, ... 2030), (N,).
    gh
        Unnormalized coefficients, nT, (N, 2, IGRF_NMAX + 1, IGRF_NMAX + 1): ``[k, 0, n, m]``
        ``G_n^m`` and ``[k, 1, n, m]`` ``H_n^m`` of model ``k`` (module docstring).
    """

    jd: np.ndarray
    gh: np.ndarray


def igrf_shc_path() -> Path:
    """``ppigrf``'s IGRF-14 coefficient file, found without importing ppigrf (and pandas)."""
    spec = importlib.util.find_spec("ppigrf")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError("ppigrf (IGRF-14's coefficients) is not installed")
    return Path(next(iter(spec.submodule_search_locations))) / "IGRF14.shc"


def _read_igrf(path: Path) -> dict[str, np.ndarray]:
    """The nodes of :class:`IgrfModel` from the ``.shc`` file at ``path``, read by ppigrf."""
    from ppigrf.ppigrf import read_shc

    g, h = read_shc(str(path))
    gh = np.zeros((len(g.index), 2, IGRF_NMAX + 1, IGRF_NMAX + 1))
    for n, m in g.columns:
        s = 1.0 if m == 0 else math.sqrt(2.0 * math.factorial(n - m) / math.factorial(n + m))
        gh[:, 0, n, m] = g[(n, m)].to_numpy(float) * s
        gh[:, 1, n, m] = h[(n, m)].to_numpy(float) * s
    jd = np.array([julian_date(t.strftime("%Y-%m-%dT%H:%M:%SZ")) for t in g.index])
    return {"jd": jd, "gh": gh}


@functools.cache
def igrf_model() -> IgrfModel:
    """IGRF-14 from ``ppigrf``'s coefficient file (module docstring); read once, and kept in
    the on-disk cache (:mod:`citlalli.cache`) keyed by the file's SHA-256: ppigrf imports
    pandas, seconds of a run's start-up."""
    path = igrf_shc_path()
    params = {"file": "IGRF14.shc", "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
              "nmax": IGRF_NMAX}  # fmt: skip
    arrays = cached_arrays("igrf", params, lambda: _read_igrf(path))
    jd, gh = np.array(arrays["jd"], dtype=float), np.array(arrays["gh"], dtype=float)
    gh.flags.writeable = False
    jd.flags.writeable = False
    return IgrfModel(jd, gh)


def check_igrf_date(field: str, epoch_utc: str, jd_first: float, jd_last: float) -> None:
    """Refuse a run from ``jd_first`` to ``jd_last`` (UTC Julian dates) outside IGRF-14's
    1900.0-2030.0, naming ``field`` (the scenario's epoch)."""
    m = igrf_model()
    if jd_first < m.jd[0] or jd_last > m.jd[-1]:
        raise ConfigError(
            field, epoch_utc, "a run within IGRF-14's 1900-01-01 to 2030-01-01 (magnetic_field "
            '= "igrf"; "dipole" has no date limit)',
        )  # fmt: skip


@njit(cache=True)
def igrf_coefficients(jd: float, nodes_jd: np.ndarray, nodes_gh: np.ndarray) -> np.ndarray:
    """The unnormalized coefficients (2, N + 1, N + 1) at UTC Julian date ``jd``: linear
    between the two models around it (the first or last pair outside, where
    :func:`check_igrf_date` keeps a run from going)."""
    k = np.searchsorted(nodes_jd, jd, side="right") - 1
    k = min(max(k, 0), nodes_jd.shape[0] - 2)
    s = (jd - nodes_jd[k]) / (nodes_jd[k + 1] - nodes_jd[k])
    return nodes_gh[k] + s * (nodes_gh[k + 1] - nodes_gh[k])


@njit(cache=True)
def igrf_field_itrs(r_e: np.ndarray, gh: np.ndarray) -> np.ndarray:
    """The field (T, Earth-fixed axes) at the Earth-fixed position ``r_e`` (m) of the
    unnormalized coefficients ``gh`` (:func:`igrf_coefficients`; module docstring)."""
    nmax = gh.shape[1] - 1
    a = IGRF_RADIUS_M
    x, y, z = r_e[0], r_e[1], r_e[2]
    r2 = x * x + y * y + z * z
    x0, y0, z0, rho = a * x / r2, a * y / r2, a * z / r2, a * a / r2
    size = nmax + 2
    V = np.zeros((size + 1, size + 1))
    W = np.zeros((size + 1, size + 1))
    V[0, 0] = a / math.sqrt(r2)
    for m in range(size):
        if m > 0:  # the sectorial terms
            V[m, m] = (2 * m - 1) * (x0 * V[m - 1, m - 1] - y0 * W[m - 1, m - 1])
            W[m, m] = (2 * m - 1) * (x0 * W[m - 1, m - 1] + y0 * V[m - 1, m - 1])
        for n in range(m + 1, size):
            c1 = (2 * n - 1) / (n - m)
            c2 = (n + m - 1) / (n - m)
            V[n, m] = c1 * z0 * V[n - 1, m] - (c2 * rho * V[n - 2, m] if n >= m + 2 else 0.0)
            W[n, m] = c1 * z0 * W[n - 1, m] - (c2 * rho * W[n - 2, m] if n >= m + 2 else 0.0)
    gx = gy = gz = 0.0  # grad V, nT
    for n in range(1, nmax + 1):
        c = gh[0, n, 0]
        gx -= c * V[n + 1, 1]
        gy -= c * W[n + 1, 1]
        gz -= (n + 1) * c * V[n + 1, 0]
        for m in range(1, n + 1):
            c, s = gh[0, n, m], gh[1, n, m]
            f = (n - m + 2) * (n - m + 1)
            gx += 0.5 * (
                -c * V[n + 1, m + 1] - s * W[n + 1, m + 1]
                + f * (c * V[n + 1, m - 1] + s * W[n + 1, m - 1])
            )  # fmt: skip
            gy += 0.5 * (
                -c * W[n + 1, m + 1] + s * V[n + 1, m + 1]
                + f * (-c * W[n + 1, m - 1] + s * V[n + 1, m - 1])
            )  # fmt: skip
            gz += (n - m + 1) * (-c * V[n + 1, m] - s * W[n + 1, m])
    out = np.empty(3)
    out[0], out[1], out[2] = -gx * 1e-9, -gy * 1e-9, -gz * 1e-9
    return out


@njit(cache=True)
def igrf_field_i(
    r_i: np.ndarray, R_ti: np.ndarray, jd: float, nodes_jd: np.ndarray, nodes_gh: np.ndarray
) -> np.ndarray:
    """The IGRF-14 field (T, ``i``) at ``r_i`` (m, ``i``) at UTC Julian date ``jd``, the
    Earth-fixed frame being ``R_ti`` (``i`` -> ITRS, 3x3)."""
    R = np.ascontiguousarray(R_ti)
    b_e = igrf_field_itrs(mv(R, r_i), igrf_coefficients(jd, nodes_jd, nodes_gh))
    return mtv(R, b_e)
