"""The pattern database of the default (``tetra``) lost-in-space method.

Built once per (FOV range, magnitude limit, epoch, settings), cached as ``.npz`` (no pickle)
keyed by its parameters, and rebuilt only when they change (``citlalli db build``).

Construction (after the lattice scheme of cedar-solve / tetra3, G. Pettersson 2020 and
S. Morgan 2023, with our own choices):

1. Stars: the catalogue to ``mag_limit`` with blends closer than ``blend_arcsec`` merged.
2. For each field size ``F`` in a geometric ladder from ``fov_min_deg`` to ``fov_max_deg`` (ratio
   1.3), field centres on a Fibonacci lattice spaced ``F / 2`` apart; in each field (radius
   ``F / 2``) the ``pattern_stars`` brightest stars and every 4-combination of them.
3. Each 4-star pattern: the 6 inter-star angles sorted; the 5 smaller divided by the largest
   are scale-free "edge ratios" (0, 1]; each is binned with width ``bin_width`` and the 5 bins
   packed into one int64 key. Keys are sorted once; a look-up is ``numpy.searchsorted``.
4. The pattern's stars are stored ordered by their distance from the pattern's centroid, so
   the same order on the image gives the correspondence.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass
from functools import cached_property
from itertools import combinations

import numpy as np

from citlalli.cache import cached_arrays
from citlalli.errors import check_choice, check_finite_fields, check_range
from citlalli.resources import check_memory
from citlalli.startracker.catalog import (
    CATALOG_SOURCES,
    GAIA_RAW_VERSION,
    SOURCE_BANDS,
    CatalogConfig,
    build_catalog,
)
from citlalli.startracker.startree import LazyTree

COMBOS = {}


def combos(n: int, k: int = 4) -> np.ndarray:
    if (n, k) not in COMBOS:
        COMBOS[(n, k)] = np.array(list(combinations(range(n), k)), dtype=np.intp).reshape(-1, k)
    return COMBOS[(n, k)]


#: The 6 pairs of a 4-star pattern.
PAIRS = np.array([(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)])


@dataclass(frozen=True)
class DatabaseConfig:
    """Parameters of a pattern database (all part of its cache key)."""

    fov_min_deg: float = 8.0
    fov_max_deg: float = 30.0
    mag_limit: float = 6.5
    pattern_stars: int = 10
    bin_width: float = 0.01
    blend_arcsec: float = 60.0
    epoch_utc: str = "2026-01-01T00:00:00Z"
    #: The catalogue's ``source`` (:class:`~citlalli.startracker.catalog.CatalogConfig`):
    #: ``hipparcos``, or ``gaia`` for narrow fields (magnitudes in G).
    catalog: str = "hipparcos"

    def __post_init__(self) -> None:
        check_finite_fields(self, "db")
        check_choice("db.catalog", self.catalog, CATALOG_SOURCES)
        check_range("db.fov_min_deg", self.fov_min_deg, 1.0, 90.0)
        check_range("db.fov_max_deg", self.fov_max_deg, self.fov_min_deg, 90.0)
        check_range("db.mag_limit", self.mag_limit, 2.0, 10.0)
        check_range("db.pattern_stars", self.pattern_stars, 4, 16)
        check_range("db.bin_width", self.bin_width, 0.001, 0.1)
        check_range("db.blend_arcsec", self.blend_arcsec, 0.0, 3600.0)

    @property
    def n_bins(self) -> int:
        return int(math.ceil(1.0 / self.bin_width)) + 1


def pattern_geometry(v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For patterns ``v`` (m, 4, 3) of unit vectors: edge ratios (m, 5), largest angle (m,),
    and the star order (m, 4) by distance from the pattern's centroid."""
    a = v[:, PAIRS[:, 0]]
    b = v[:, PAIRS[:, 1]]
    # Angles from chords (accurate for small separations): 2 asin(|a - b| / 2).
    d = a - b
    chord = np.sqrt(np.einsum("mpi,mpi->mp", d, d))
    ang = 2.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0))
    ang.sort(axis=1)
    largest = ang[:, 5]
    ratios = ang[:, :5] / largest[:, None]
    centre = v.mean(axis=1, keepdims=True)
    e = v - centre
    dist = np.einsum("msi,msi->ms", e, e)  # squared: the same order
    order = np.argsort(dist, axis=1, kind="stable")
    return ratios, largest, order


def ratio_keys(ratios: np.ndarray, bin_width: float, n_bins: int) -> np.ndarray:
    bins = np.minimum(np.floor(ratios / bin_width).astype(np.int64), n_bins - 1)
    mult = n_bins ** np.arange(5, dtype=np.int64)
    return bins @ mult


class PatternDatabase:
    """Sorted pattern keys, patterns (star-table rows), and the star table."""

    def __init__(self, config: DatabaseConfig, arrays: dict[str, np.ndarray]):
        self.config = config
        self.keys = arrays["keys"]
        self.patterns = arrays["patterns"]
        self.largest_rad = arrays["largest_rad"]
        self.u_i = arrays["u_i"]
        self.mag = arrays["mag"]
        self.hip = arrays["hip"]
        self.build_s = float(arrays["build_s"])

    def __len__(self) -> int:
        return len(self.keys)

    @cached_property
    def tree(self) -> LazyTree:
        """The star table's KD-tree, built on its first query (:mod:`..startree`)."""
        return LazyTree(self.u_i)

    @cached_property
    def buckets(self) -> tuple[np.ndarray, int]:
        """The keys' bucket index (:func:`.tetra_kernels.bucket_index`)."""
        from citlalli.startracker.identify.tetra_kernels import bucket_index

        return bucket_index(self.keys)

    @cached_property
    def key_bits(self) -> tuple[np.ndarray, int]:
        """The keys' bitmap (:func:`citlalli.startracker.identify.tetra_kernels.key_bitmap`)."""
        from citlalli.startracker.identify.tetra_kernels import key_bitmap

        return key_bitmap(self.keys)

    @property
    def size_bytes(self) -> int:
        return sum(
            a.nbytes
            for a in (self.keys, self.patterns, self.largest_rad, self.u_i, self.mag, self.hip)
        )


def _fibonacci_sphere(n: int) -> np.ndarray:
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(1.0 - z * z)
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _field_sizes(cfg: DatabaseConfig) -> list[float]:
    sizes = []
    f = cfg.fov_min_deg
    while f < cfg.fov_max_deg * 1.0001:
        sizes.append(f)
        f *= 1.3
    if sizes[-1] < cfg.fov_max_deg:
        sizes.append(cfg.fov_max_deg)
    return sizes


def _catalog(cfg: DatabaseConfig):
    return build_catalog(
        CatalogConfig(
            epoch_utc=cfg.epoch_utc,
            mag_limit=cfg.mag_limit,
            merge_separation_arcsec=cfg.blend_arcsec,
            source=cfg.catalog,
            magnitude_band=SOURCE_BANDS[cfg.catalog][0],
        )
    )


#: Peak memory of a build per 4-star pattern before duplicates are merged (bytes), and the
#: base (catalogue, tree, interpreter): measured with ``ru_maxrss`` on builds of 1.0 and
#: 4.4 million patterns (745 and 716 bytes), with a margin.
BUILD_BYTES_PER_PATTERN = 800
BUILD_BYTES_BASE = 200e6


def estimate_build(cfg: DatabaseConfig) -> tuple[int, float]:
    """The number of 4-star patterns a build enumerates (before merging duplicates) and its
    estimated peak memory (bytes). Counting takes tens of milliseconds: it is the build's
    field look-up with counts only."""
    from scipy.spatial import cKDTree

    u = _catalog(cfg).u_i
    tree = cKDTree(u)
    n = 0
    for s in _field_sizes(cfg):
        radius = math.radians(s / 2)
        centres = _fibonacci_sphere(int(4 * math.pi / radius**2) + 1)
        counts = tree.query_ball_point(centres, 2 * math.sin(radius / 2), return_length=True)
        m = np.minimum(counts, cfg.pattern_stars).astype(np.int64)
        n += int((m * (m - 1) * (m - 2) * (m - 3) // 24).sum())
    return n, BUILD_BYTES_BASE + BUILD_BYTES_PER_PATTERN * n


def check_build_memory(cfg: DatabaseConfig) -> None:
    """Refuse, before it starts, a build that would not fit in the memory available now."""
    n, need = estimate_build(cfg)
    check_memory(
        "db",
        f"fov {cfg.fov_min_deg:g}-{cfg.fov_max_deg:g} deg, mag_limit {cfg.mag_limit:g}, "
        f"pattern_stars {cfg.pattern_stars}",
        need,
        f"this database has {n:,} patterns and",
        "narrow the FOV range, or lower mag_limit or pattern_stars",
    )


def _build(cfg: DatabaseConfig, progress: bool) -> dict[str, np.ndarray]:
    from scipy.spatial import cKDTree

    t0 = time.perf_counter()
    cat = _catalog(cfg)
    u = cat.u_i
    tree = cKDTree(u)
    sizes = _field_sizes(cfg)
    pats = []
    p = cfg.pattern_stars
    total_fields = sum(int(4 * math.pi / math.radians(s / 2) ** 2) + 1 for s in sizes)
    done = 0
    for s in sizes:
        radius = math.radians(s / 2)
        n_fields = int(4 * math.pi / radius**2) + 1
        centres = _fibonacci_sphere(n_fields)
        chord = 2 * math.sin(radius / 2)
        for members in tree.query_ball_point(centres, chord):
            done += 1
            if len(members) >= 4:
                top = np.sort(np.asarray(members))[:p]  # the table is brightest first
                pats.append(top[combos(len(top))])
            if progress and (done % 200 == 0 or done == total_fields):
                _bar(done, total_fields, t0)
    patterns = np.unique(np.sort(np.concatenate(pats), axis=1), axis=0)
    ratios, largest, order = pattern_geometry(u[patterns])
    patterns = np.take_along_axis(patterns, order, axis=1).astype(np.int32)
    keys = ratio_keys(ratios, cfg.bin_width, cfg.n_bins)
    srt = np.argsort(keys, kind="stable")
    if progress:
        print(file=sys.stderr)
    return {
        "keys": keys[srt],
        "patterns": patterns[srt],
        "largest_rad": largest[srt].astype(np.float32),
        "u_i": u,
        "mag": cat.mag,
        "hip": cat.hip.astype(np.int64),
        "build_s": np.float64(time.perf_counter() - t0),
    }


def _bar(done: int, total: int, t0: float) -> None:
    frac = done / total
    n = int(30 * frac)
    print(
        f"\rbuilding pattern database [{'#' * n}{'.' * (30 - n)}] {100 * frac:5.1f}% "
        f"{time.perf_counter() - t0:6.1f} s",
        end="",
        file=sys.stderr,
        flush=True,
    )


def load_database(
    config: DatabaseConfig | None = None, progress: bool = False, refresh: bool = False
) -> PatternDatabase:
    """The database for ``config``: from the cache, or built (and cached) now. It is read-only,
    so a process loads it once and shares it (a Monte Carlo worker flies many runs)."""
    cfg = config or DatabaseConfig()
    if not refresh and cfg in _LOADED:
        return _LOADED[cfg]

    def build() -> dict[str, np.ndarray]:
        check_build_memory(cfg)
        return _build(cfg, progress)

    params = {**asdict(cfg), "version": 1}
    if cfg.catalog == "hipparcos":  # the key it had before there was a choice
        del params["catalog"]
    else:  # how the Gaia file is read is part of what the patterns come from
        params["gaia_raw"] = GAIA_RAW_VERSION
    arrays = cached_arrays("patterns", params, build, refresh)
    _LOADED[cfg] = db = PatternDatabase(cfg, arrays)
    return db


_LOADED: dict[DatabaseConfig, PatternDatabase] = {}
