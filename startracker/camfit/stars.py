"""The catalogue stars of a photo: solve it, then match a deep catalogue to its spots.

The lost-in-space solve (:class:`~citlalli.startracker.solver.Solver`) gives the attitude and a
pinhole focal length from the brightest spots. A 5-sigma detection finds every spot; each is
matched to the brightest catalogue star projected within ``match_radius_px`` of it, and the
attitude, focal length, principal point and ``k1`` are refitted to those matches
(:func:`~citlalli.startracker.calibration.refine_camera`) before a second, tighter match.
Spots with another catalogue star within ``blend_px`` and ``blend_dmag`` magnitudes are marked
blended: their flux and shape are not one star's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from citlalli.errors import ConfigError
from citlalli.rotations import quat_to_matrix
from citlalli.startracker.calibration import refine_camera
from citlalli.startracker.camera import CameraGeometry
from citlalli.startracker.camfit.photo import Photo
from citlalli.startracker.catalog import StarCatalog
from citlalli.startracker.centroid import CentroidConfig, Centroids, find_centroids
from citlalli.startracker.solver import Solver

#: Fewest matched stars for a photo to be used at all.
MIN_MATCHED = 8


@dataclass(frozen=True)
class MatchedStars:
    """Spots of one photo matched to catalogue stars (arrays of equal length).

    ``uv`` are the detection's centroids (px); ``u_i`` the catalogue unit vectors (``i``);
    ``mag`` and ``colour`` the catalogue magnitude and colour index; ``saturated`` and
    ``blended`` flag spots whose flux or shape is not a clean star's.
    """

    photo: Photo
    q_ic: np.ndarray
    geometry: CameraGeometry
    centroids: Centroids
    spot: np.ndarray  # index into centroids
    uv: np.ndarray
    u_i: np.ndarray
    mag: np.ndarray
    colour: np.ndarray
    star_id: np.ndarray
    saturated: np.ndarray
    blended: np.ndarray
    #: Catalogue stars projected into the image (for the completeness of the detection and
    #: forced photometry): position (px), magnitude, colour index, whether a spot was matched
    #: to them, and whether another star within ``blend_px`` and ``blend_dmag`` blends them.
    field_uv: np.ndarray
    field_mag: np.ndarray
    field_colour: np.ndarray
    field_detected: np.ndarray
    field_blended: np.ndarray

    def __len__(self) -> int:
        return len(self.uv)


def detect(photo: Photo, sigma_k: float = 5.0, psf_sigma_px: float = 0.8) -> Centroids:
    """Every spot of ``photo`` at ``sigma_k`` sigma (the solver's detection, no cap), its
    hot-pixel test set for a PSF of ``psf_sigma_px`` (a star's neighbours hold a share of its
    peak that falls with the PSF's width: detected with too wide a PSF, sharp stars are taken
    for hot pixels)."""
    cfg = CentroidConfig(
        sigma_k=sigma_k, saturation_dn=photo.saturation_dn, psf_sigma_px=psf_sigma_px
    )
    return find_centroids(photo.dn, cfg)


def solve_photo(photo: Photo, solver: Solver, fov_deg: float | None = None):
    """The lost-in-space solution of a photo, or a :class:`ConfigError` naming it."""
    res = solver.solve_image(photo.dn, fov_deg=fov_deg)
    if not res.ok:
        raise ConfigError(
            "photo",
            photo.name,
            f"a photo that solves (lost in space: {res.reason.value}, {res.n_centroids} spots)",
        )
    return res


def match_catalog(
    photo: Photo,
    catalog: StarCatalog,
    q_ic: np.ndarray,
    geometry: CameraGeometry,
    centroids: Centroids,
    match_radius_px: float = 2.5,
    blend_px: float = 4.0,
    blend_dmag: float = 2.5,
    refit: bool = True,
) -> MatchedStars:
    """Match the spots to the catalogue at the solved attitude (see the module docstring)."""
    from scipy.spatial import cKDTree

    def project(q, g):
        R = quat_to_matrix(q)
        idx = catalog.cone(R[:, 2], g.half_diagonal_rad + 2.0 * blend_px / g.fx)
        uv, front = g.project(catalog.u_i[idx] @ R)
        keep = front & g.in_image(np.where(front[:, None], uv, -1e9), margin_px=-blend_px)
        return idx[keep], uv[keep]

    def match(q, g, radius):
        idx, uv = project(q, g)
        if len(idx) == 0 or len(centroids) == 0:
            return idx, uv, np.zeros(0, np.intp), np.zeros(0, np.intp)
        tree = cKDTree(uv)
        spots, stars = [], []
        for j, near in enumerate(tree.query_ball_point(centroids.uv, radius)):
            if near:  # the brightest (catalogue order is brightest first)
                spots.append(j)
                stars.append(min(near))
        spots, stars = np.asarray(spots, np.intp), np.asarray(stars, np.intp)
        # One spot per star: the nearest.
        if len(stars):
            d = np.linalg.norm(centroids.uv[spots] - uv[stars], axis=1)
            order = np.lexsort((d, stars))
            first = order[np.r_[True, stars[order][1:] != stars[order][:-1]]]
            spots, stars = spots[first], stars[first]
        return idx, uv, spots, stars

    q, g = np.asarray(q_ic, float), geometry
    idx, uv, spots, stars = match(q, g, 2.0 * match_radius_px)
    if refit and len(spots) >= 12:
        fit = ("f", "c", "k1") if len(spots) >= 20 else ("f",)
        cal = refine_camera(centroids.uv[spots], catalog.u_i[idx[stars]], q, g, fit=fit)
        q, g = cal.q_ic, cal.geometry
        idx, uv, spots, stars = match(q, g, match_radius_px)
    if len(spots) < MIN_MATCHED:
        raise ConfigError(
            "photo",
            photo.name,
            f"at least {MIN_MATCHED} spots matched to catalogue stars (found {len(spots)})",
        )
    # Blends: another catalogue star within blend_px and blend_dmag of one.
    tree = cKDTree(uv)
    mag_all = catalog.mag[idx]
    blended_all = np.zeros(len(idx), bool)
    for k, near in enumerate(tree.query_ball_point(uv, blend_px)):
        others = [n for n in near if n != k]
        if others and mag_all[others].min() < mag_all[k] + blend_dmag:
            blended_all[k] = True
    blended = blended_all[stars]
    detected = np.zeros(len(idx), bool)
    detected[stars] = True
    in_img = g.in_image(uv)
    colour = getattr(catalog, "colour", None)
    col = np.zeros(len(catalog.mag)) if colour is None else np.asarray(colour, float)
    col = np.nan_to_num(col)
    cat_idx = idx[stars]
    return MatchedStars(
        photo=photo,
        q_ic=q,
        geometry=g,
        centroids=centroids,
        spot=spots,
        uv=centroids.uv[spots],
        u_i=catalog.u_i[cat_idx],
        mag=catalog.mag[cat_idx],
        colour=col[cat_idx],
        star_id=catalog.hip[cat_idx],
        saturated=centroids.saturated[spots].astype(bool),
        blended=blended,
        field_uv=uv[in_img],
        field_mag=mag_all[in_img],
        field_colour=col[idx][in_img],
        field_detected=detected[in_img],
        field_blended=blended_all[in_img],
    )


def with_geometry(m: MatchedStars, q_ic: np.ndarray, geometry: CameraGeometry) -> MatchedStars:
    """The same matches with a refitted attitude and camera."""
    return replace(m, q_ic=np.asarray(q_ic, float), geometry=geometry)
