"""Compiled per-pixel loops of the renderer: star stamps and the detector read-out.

The renderer's model (:mod:`citlalli.startracker.render`, Janesick, *Photon Transfer*, SPIE
2007, ch. 2 and 5) is unchanged; these loops only fuse its full-frame NumPy passes (background,
stray light, noise scaling, clipping, conversion: six passes over 4 MB arrays) into one, and
its per-star stamp arithmetic into one call:

* :func:`add_stamps`: pixel-integrated gaussian PSF stamps summed along each star's track,
  ``E_ij = sum_k (e / K) [Phi((u_j + 1/2 - u_k)/s) - Phi((u_j - 1/2 - u_k)/s)] [same in v]``.
* :func:`add_stamps_elliptical`: the same for an elliptical gaussian whose sigmas grow with
  the field radius (:class:`~citlalli.startracker.sensor.PsfShape`), pixel-integrated as the
  module's last paragraph says; :func:`stamps_elliptical_numpy` is its plain NumPy statement.
* :func:`read_out`: per pixel, the mean background
  ``b = min((dark + sky + stray) t_exp, full_well)`` (stray light as separable terms,
  :func:`citlalli.startracker.exclusion.stray_light_terms`), the gaussian approximation of its
  shot noise plus read noise ``sqrt(b + r^2) z``, ``DN = e / gain + black level``, rounded
  down after adding 0.5 and clipped to the ADC range.
* :func:`read_out_boxes`: :func:`read_out` of the pixels of a windowed read-out only.
* :func:`window_means` / :func:`write_windows`: the exact-Poisson spot windows (their means,
  then their counts written over the read-out).

The pixel integral of an elliptical gaussian (sigmas ``a`` >= ``b``, major axis at
``theta`` from +u towards +v): covariance ``S_uu = a^2 c^2 + b^2 s^2``, ``S_vv = a^2 s^2 + b^2
c^2``, ``S_uv = (a^2 - b^2) s c``. It factors into the marginal of ``v``, ``N(mu_v, S_vv)``, and
the conditional of ``u``, ``N(mu_u + beta (v - mu_v), sc^2)`` with ``beta = S_uv / S_vv`` and
``sc^2 = a^2 b^2 / S_vv``, so ``E_ij = int_row N(v) [Phi((u_j + 1/2 - m(v)) / sc) -
Phi((u_j - 1/2 - m(v)) / sc)] dv``: exact in ``u`` (erf), and in ``v`` 4-point Gauss-Legendre
on sub-intervals of each pixel row no wider than ``L = min(sqrt(S_vv), sc / |beta|)``, the
integrand's shortest scale: within 1.5e-7 of the peak pixel (the worst of 150 random
ellipses, sigmas 0.1-3 px, axis ratios up to 20, against the rule at 8 points and ``L / 4``;
typically 1e-9; tests/test_camera_model.py also checks SciPy's dblquad). An axis-aligned
ellipse (``S_uv = 0``, round ones included) is the separable product of :func:`add_stamps`,
exact. The sigmas at the sample's position are ``sigma0 (1 + growth rn^2)``, ``rn`` its
distance from ``(cx, cy)`` over ``r_corner``. Each sample's integral stops ``TAIL_SIGMAS`` = 6
sigmas away (< 2e-9 of its electrons left out a side), so that a smeared track costs its
samples' own neighbourhoods, not its whole box each.
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.jit import njit

_INV_SQRT2 = 1.0 / math.sqrt(2.0)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
#: :func:`add_stamps_elliptical` leaves out what lies beyond this many sigmas of a track
#: sample, in v and (per node) in u: < 2e-9 of its electrons each way (the 6-sigma tail).
TAIL_SIGMAS = 6.0
#: 4-point Gauss-Legendre nodes and weights on [-1, 1] (Abramowitz & Stegun 25.4.30).
GL_NODES = np.array([-0.8611363115940526, -0.3399810435848563, 0.3399810435848563,
                     0.8611363115940526])  # fmt: skip
GL_WEIGHTS = np.array([0.3478548451374538, 0.6521451548625461, 0.6521451548625461,
                       0.3478548451374538])  # fmt: skip


@njit(cache=True, inline="always")
def _add_separable(stamp, ex, ey, u0, v0, mu_u, mu_v, cu, cv, scale):
    """Add ``scale`` times the pixel integral of an axis-aligned gaussian centred at
    (``mu_u``, ``mu_v``) (``cu``, ``cv`` = 1 / (sqrt 2 sigma) per axis) into ``stamp``, whose
    top-left pixel is (``u0``, ``v0``): the product of the axes' erf differences (``ex``,
    ``ey`` are scratch rows of the stamp's width and height)."""
    nh, nw = stamp.shape
    prev = math.erf((u0 - 0.5 - mu_u) * cu)
    for j in range(nw):
        cur = math.erf((u0 + j + 0.5 - mu_u) * cu)
        ex[j] = 0.5 * (cur - prev)
        prev = cur
    prev = math.erf((v0 - 0.5 - mu_v) * cv)
    for i in range(nh):
        cur = math.erf((v0 + i + 0.5 - mu_v) * cv)
        ey[i] = 0.5 * (cur - prev) * scale
        prev = cur
    for i in range(nh):
        for j in range(nw):
            stamp[i, j] += ey[i] * ex[j]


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
            _add_separable(stamp, ex, ey, u0, v0, tracks[s, k, 0], tracks[s, k, 1], c, c, scale)
        for i in range(nh):
            for j in range(nw):
                image_e[v0 + i, u0 + j] += stamp[i, j]


@njit(cache=True)
def _psf_moments(mu_u, mu_v, a0, b0, cos_t, sin_t, growth, cx, cy, inv_rc2):
    """The PSF at ``(mu_u, mu_v)`` as its factorization: ``sqrt(S_vv)``, ``beta``, ``sc``
    (see the module docstring)."""
    g = 1.0 + growth * ((mu_u - cx) ** 2 + (mu_v - cy) ** 2) * inv_rc2
    a2, b2 = (a0 * g) ** 2, (b0 * g) ** 2
    svv = a2 * sin_t * sin_t + b2 * cos_t * cos_t
    suv = (a2 - b2) * sin_t * cos_t
    return math.sqrt(svv), suv / svv, math.sqrt(a2 * b2 / svv)


@njit(cache=True)
def add_stamps_elliptical(
    image_e: np.ndarray,
    tracks: np.ndarray,
    electrons: np.ndarray,
    boxes: np.ndarray,
    sigma_major: float,
    sigma_minor: float,
    angle_rad: float,
    growth: float,
    cx: float,
    cy: float,
    r_corner: float,
) -> None:
    """:func:`add_stamps` for an elliptical, field-dependent gaussian PSF
    (the module docstring): ``sigma_major``, ``sigma_minor`` (px) at the principal point
    ``(cx, cy)``, the major axis at ``angle_rad`` from +u towards +v, both sigmas times
    ``1 + growth rn^2`` with ``rn = r / r_corner``."""
    n, K = tracks.shape[0], tracks.shape[1]
    cos_t, sin_t = math.cos(angle_rad), math.sin(angle_rad)
    inv_rc2 = 1.0 / (r_corner * r_corner)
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
            sv, beta, sc = _psf_moments(
                mu_u, mu_v, sigma_major, sigma_minor, cos_t, sin_t, growth, cx, cy, inv_rc2
            )
            cu = _INV_SQRT2 / sc
            if abs(beta) * sv < 1e-12 * sc:  # axis-aligned: the separable product, exact
                _add_separable(stamp, ex, ey, u0, v0, mu_u, mu_v, cu, _INV_SQRT2 / sv, scale)
                continue
            length = min(sv, sc / abs(beta))
            m = max(1, int(math.ceil(1.0 / length)))
            h = 1.0 / m
            # only the rows, and in each node's row the columns, within TAIL_SIGMAS
            i0 = max(0, int(math.floor(mu_v - TAIL_SIGMAS * sv + 0.5)) - v0)
            i1 = min(nh, int(math.ceil(mu_v + TAIL_SIGMAS * sv + 0.5)) - v0)
            for i in range(i0, i1):
                lo = v0 + i - 0.5
                for q in range(m):
                    a = lo + q * h
                    for p in range(4):
                        vq = a + 0.5 * h * (GL_NODES[p] + 1.0)
                        z = (vq - mu_v) / sv
                        if abs(z) > TAIL_SIGMAS:
                            continue
                        w = 0.5 * h * GL_WEIGHTS[p] * _INV_SQRT_2PI / sv * math.exp(-0.5 * z * z)
                        w *= 0.5 * scale
                        mq = mu_u + beta * (vq - mu_v)
                        j0 = max(0, int(math.floor(mq - TAIL_SIGMAS * sc + 0.5)) - u0)
                        j1 = min(nw, int(math.ceil(mq + TAIL_SIGMAS * sc + 0.5)) - u0)
                        if j0 >= j1:
                            continue
                        prev = math.erf((u0 + j0 - 0.5 - mq) * cu)
                        for j in range(j0, j1):
                            cur = math.erf((u0 + j + 0.5 - mq) * cu)
                            stamp[i, j] += w * (cur - prev)
                            prev = cur
        for i in range(nh):
            for j in range(nw):
                image_e[v0 + i, u0 + j] += stamp[i, j]


def stamps_elliptical_numpy(
    shape: tuple[int, int],
    tracks: np.ndarray,
    electrons: np.ndarray,
    boxes: np.ndarray,
    sigma_major: float,
    sigma_minor: float,
    angle_rad: float,
    growth: float,
    cx: float,
    cy: float,
    r_corner: float,
) -> np.ndarray:
    """The plain NumPy statement of :func:`add_stamps_elliptical` (every sample through the
    Gauss-Legendre rule, no separable shortcut): the stamps summed into a new (H, W) image."""
    from scipy.special import erf

    out = np.zeros(shape)
    xg, wg = GL_NODES, GL_WEIGHTS
    c, sn = math.cos(angle_rad), math.sin(angle_rad)
    for s in range(len(tracks)):
        v0, v1, u0, u1 = (int(x) for x in boxes[s])
        if v0 >= v1 or u0 >= u1:
            continue
        edges = np.arange(u0, u1 + 1) - 0.5
        K = tracks.shape[1]
        for k in range(K):
            mu_u, mu_v = tracks[s, k]
            g = 1.0 + growth * ((mu_u - cx) ** 2 + (mu_v - cy) ** 2) / r_corner**2
            a2, b2 = (sigma_major * g) ** 2, (sigma_minor * g) ** 2
            svv = a2 * sn * sn + b2 * c * c
            beta = (a2 - b2) * sn * c / svv
            sv, sc = math.sqrt(svv), math.sqrt(a2 * b2 / svv)
            length = min(sv, sc / abs(beta)) if beta != 0.0 else sv
            m = max(1, math.ceil(1.0 / length))
            h = 1.0 / m
            # nodes of every row (rows, m * 4)
            starts = (np.arange(v0, v1) - 0.5)[:, None] + h * np.arange(m)[None, :]
            vq = (starts[:, :, None] + 0.5 * h * (xg + 1.0)).reshape(v1 - v0, -1)
            w = (0.5 * h * np.tile(wg, m))[None, :] * np.exp(-0.5 * ((vq - mu_v) / sv) ** 2)
            w /= sv * math.sqrt(2.0 * math.pi)
            mq = mu_u + beta * (vq - mu_v)
            e = 0.5 * erf((edges[None, None, :] - mq[:, :, None]) / (math.sqrt(2.0) * sc))
            row = (w[:, :, None] * np.diff(e, axis=2)).sum(axis=1)
            out[v0:v1, u0:u1] += electrons[s] / K * row
    return out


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
            # the branch outside the pixel loop, which the compiler then vectorizes
            if use_noise:
                for j in range(u0, u1):
                    out[i, j] = _dn(b[j], noise[k + j - u0], t4, fw4, r2, inv_g, offset, hi, zero)
            else:
                for j in range(u0, u1):
                    out[i, j] = _dn_mean(b[j], t4, fw4, inv_g, offset, hi, zero)
            k += u1 - u0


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
