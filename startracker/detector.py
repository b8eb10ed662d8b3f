"""Compiled per-pixel loops of the renderer: star stamps and the detector read-out.

The renderer's model (:mod:`citlalli.startracker.render`, Janesick, *Photon Transfer*, SPIE
2007, ch. 2 and 5) is unchanged; these loops only fuse its full-frame NumPy passes (background,
stray light, noise scaling, clipping, conversion: six passes over 4 MB arrays) into one, and
its per-star stamp arithmetic into one call:

* :func:`add_stamps`: pixel-integrated gaussian PSF stamps summed along each star's track,
  ``E_ij = sum_k (e / K) [Phi((u_j + 1/2 - u_k)/s) - Phi((u_j - 1/2 - u_k)/s)] [same in v]``.
* :func:`read_out`: per pixel, the mean background
  ``b = min((dark + sky + stray) t_exp, full_well)`` (stray light as separable terms,
  :func:`citlalli.startracker.exclusion.stray_light_terms`), the gaussian approximation of its
  shot noise plus read noise ``sqrt(b + r^2) z``, ``DN = e / gain + black level``, rounded
  down after adding 0.5 and clipped to the ADC range.
* :func:`read_out_boxes`: :func:`read_out` of the pixels of a windowed read-out only.
* :func:`window_means` / :func:`write_windows`: the exact-Poisson spot windows (their means,
  then their counts written over the read-out).
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.jit import njit

_INV_SQRT2 = 1.0 / math.sqrt(2.0)


@njit(cache=True)
def add_stamps(
    image_e: np.ndarray,
    tracks: np.ndarray,
    electrons: np.ndarray,
    sigma: float,
    boxes: np.ndarray,
) -> None:
    """Add each star's stamp into ``image_e`` (H, W, e-): ``tracks`` (n, K, 2) pixel positions
    along its track, ``electrons`` (n), ``boxes`` (n, 4) ``(v0, v1, u0, u1)`` its clipped
    window (rows ``v0 .. v1 - 1``); a box with ``v0 >= v1`` is skipped."""
    n, K = tracks.shape[0], tracks.shape[1]
    c = _INV_SQRT2 / sigma
    for s in range(n):
        v0, v1, u0, u1 = boxes[s, 0], boxes[s, 1], boxes[s, 2], boxes[s, 3]
        if v0 >= v1 or u0 >= u1:
            continue
        nw, nh = u1 - u0, v1 - v0
        ex = np.empty(nw)
        ey = np.empty(nh)
        stamp = np.zeros((nh, nw))
        scale = electrons[s] / K
        for k in range(K):
            mu_u, mu_v = tracks[s, k, 0], tracks[s, k, 1]
            prev = math.erf((u0 - 0.5 - mu_u) * c)
            for j in range(nw):
                cur = math.erf((u0 + j + 0.5 - mu_u) * c)
                ex[j] = 0.5 * (cur - prev)
                prev = cur
            prev = math.erf((v0 - 0.5 - mu_v) * c)
            for i in range(nh):
                cur = math.erf((v0 + i + 0.5 - mu_v) * c)
                ey[i] = 0.5 * (cur - prev) * scale
                prev = cur
            for i in range(nh):
                for j in range(nw):
                    stamp[i, j] += ey[i] * ex[j]
        for i in range(nh):
            for j in range(nw):
                image_e[v0 + i, u0 + j] += stamp[i, j]


@njit(cache=True, inline="always")
def _background_e(dark, cols, rows, i, j, sky, t_exp, full_well):
    st = 0.0
    for s in range(cols.shape[0]):
        st += cols[s, i] * rows[s, j]
    b = (dark[i, j] + sky + st) * t_exp
    return full_well if b > full_well else b


@njit(cache=True, fastmath=True, inline="always")
def _row_background(dark, cols, rows, i, sky4, b, j0, j1) -> None:
    """Row ``i``'s dark + sky + stray-light rate (e-/px/s) into ``b[j0:j1]`` (vectorizable
    loops)."""
    for j in range(j0, j1):
        b[j] = dark[i, j] + sky4
    for s in range(cols.shape[0]):
        c = cols[s, i]
        for j in range(j0, j1):
            b[j] += c * rows[s, j]


@njit(cache=True, inline="always")
def _dn_constants(sky, t_exp, full_well, gain, black, read_noise_e, top_dn):
    """The read-out's constants in float32 (the maps are float32: twice the SIMD width of
    float64): sky rate, exposure, full well, read variance, 1 / gain, the ADC top, offset."""
    f4 = np.float32
    return (
        f4(sky), f4(t_exp), f4(full_well), f4(read_noise_e * read_noise_e), f4(1.0 / gain),
        f4(top_dn + 0.5 - 1e-3), f4(black + 0.5),
    )  # fmt: skip


@njit(cache=True, fastmath=True, inline="always")
def _dn(rate, z, t4, fw4, r2, inv_g, offset, hi, zero):
    """One pixel's DN from its background rate (e-/s) and a unit gaussian draw ``z``: the
    full-well clip, ``e / gain + black + 0.5`` plus the shot and read noise, the ADC clip
    (float32 throughout; :func:`read_out` and :func:`read_out_boxes` share it)."""
    e = min(rate * t4, fw4)
    x = e * inv_g + offset + np.sqrt(e + r2) * inv_g * z
    return int(min(max(x, zero), hi))


@njit(cache=True, fastmath=True, inline="always")
def _dn_mean(rate, t4, fw4, inv_g, offset, hi, zero):
    """:func:`_dn` without the noise (the noiseless expected frame)."""
    x = min(rate * t4, fw4) * inv_g + offset
    return int(min(max(x, zero), hi))


@njit(cache=True, fastmath=True)
def read_out(
    noise: np.ndarray,
    dark: np.ndarray,
    cols: np.ndarray,
    rows: np.ndarray,
    sky: float,
    t_exp: float,
    full_well: float,
    gain: float,
    black: float,
    read_noise_e: float,
    top_dn: float,
    use_noise: bool,
    out: np.ndarray,
) -> None:
    """The frame in DN (``out``, unsigned integer) from unit gaussian ``noise`` (H, W). Row
    by row, each step a loop over the row's pixels (so the compiler can vectorize it)."""
    H, W = dark.shape
    sky4, t4, fw4, r2, inv_g, hi, offset = _dn_constants(
        sky, t_exp, full_well, gain, black, read_noise_e, top_dn
    )
    zero = np.float32(0.0)
    b = np.empty(W, np.float32)
    for i in range(H):
        _row_background(dark, cols, rows, i, sky4, b, 0, W)
        if use_noise:
            for j in range(W):
                out[i, j] = _dn(b[j], noise[i, j], t4, fw4, r2, inv_g, offset, hi, zero)
        else:
            for j in range(W):
                out[i, j] = _dn_mean(b[j], t4, fw4, inv_g, offset, hi, zero)


@njit(cache=True, fastmath=True)
def read_out_boxes(
    noise: np.ndarray,
    dark: np.ndarray,
    cols: np.ndarray,
    rows: np.ndarray,
    sky: float,
    t_exp: float,
    full_well: float,
    gain: float,
    black: float,
    read_noise_e: float,
    top_dn: float,
    use_noise: bool,
    boxes: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`read_out` of the pixels of ``boxes`` only (a windowed read-out), the same
    arithmetic pixel for pixel, from unit gaussian ``noise`` (flat, box by box, row by row,
    as :func:`window_means` orders pixels)."""
    sky4, t4, fw4, r2, inv_g, hi, offset = _dn_constants(
        sky, t_exp, full_well, gain, black, read_noise_e, top_dn
    )
    zero = np.float32(0.0)
    b = np.empty(dark.shape[1], np.float32)
    k = 0
    for s in range(boxes.shape[0]):
        u0, u1 = boxes[s, 2], boxes[s, 3]
        for i in range(boxes[s, 0], boxes[s, 1]):
            _row_background(dark, cols, rows, i, sky4, b, u0, u1)
            for j in range(u0, u1):
                if use_noise:
                    out[i, j] = _dn(b[j], noise[k], t4, fw4, r2, inv_g, offset, hi, zero)
                else:
                    out[i, j] = _dn_mean(b[j], t4, fw4, inv_g, offset, hi, zero)
                k += 1


@njit(cache=True, fastmath=True)
def background_dn(
    dark: np.ndarray,
    cols: np.ndarray,
    rows: np.ndarray,
    sky: float,
    t_exp: float,
    full_well: float,
    gain: float,
    black: float,
) -> np.ndarray:
    """The noiseless mean background (DN, + 0.5 for the rounding) that :func:`read_out` adds
    the noise to (the same arithmetic)."""
    H, W = dark.shape
    out = np.empty((H, W), np.float32)
    f4 = np.float32
    sky4, t4, fw4 = f4(sky), f4(t_exp), f4(full_well)
    inv_g = f4(1.0 / gain)
    offset = f4(black + 0.5)
    b = np.empty(W, np.float32)
    for i in range(H):
        _row_background(dark, cols, rows, i, sky4, b, 0, W)
        for j in range(W):
            out[i, j] = min(b[j] * t4, fw4) * inv_g + offset
    return out


@njit(cache=True)
def window_means(
    image_e: np.ndarray,
    prnu: np.ndarray,
    dark: np.ndarray,
    cols: np.ndarray,
    rows: np.ndarray,
    sky: float,
    t_exp: float,
    full_well: float,
    boxes: np.ndarray,
) -> np.ndarray:
    """Mean photoelectrons ``signal * PRNU + background`` of the window pixels, box by box,
    row by row (a flat array); the windows are then cleared from ``image_e``."""
    total = 0
    for s in range(boxes.shape[0]):
        total += (boxes[s, 1] - boxes[s, 0]) * (boxes[s, 3] - boxes[s, 2])
    out = np.empty(total)
    k = 0
    for s in range(boxes.shape[0]):
        for i in range(boxes[s, 0], boxes[s, 1]):
            for j in range(boxes[s, 2], boxes[s, 3]):
                out[k] = image_e[i, j] * prnu[i, j] + _background_e(
                    dark, cols, rows, i, j, sky, t_exp, full_well
                )
                k += 1
    for s in range(boxes.shape[0]):  # after all are read: boxes may overlap
        image_e[boxes[s, 0] : boxes[s, 1], boxes[s, 2] : boxes[s, 3]] = 0.0
    return out


@njit(cache=True)
def write_windows(
    frame: np.ndarray,
    counts_e: np.ndarray,
    boxes: np.ndarray,
    full_well: float,
    gain: float,
    black: float,
    top_dn: float,
) -> None:
    """Write the window counts (e-, flat, in :func:`window_means` order) into ``frame`` (DN):
    full-well clip, ``e / gain + black``, rounded down after adding 0.5, ADC clip. Where boxes
    overlap, the later box's count wins."""
    hi = top_dn + 0.5 - 1e-3
    k = 0
    for s in range(boxes.shape[0]):
        for i in range(boxes[s, 0], boxes[s, 1]):
            for j in range(boxes[s, 2], boxes[s, 3]):
                e = min(counts_e[k], full_well)
                x = e / gain + black + 0.5
                if x < 0.0:
                    x = 0.0
                elif x > hi:
                    x = hi
                frame[i, j] = int(x)
                k += 1
