"""Compiled inner loops of lost-in-space identification, verification and tracking (Numba).

Lost-in-space time is dominated not by arithmetic but by the fixed cost of each NumPy call on
arrays of a few dozen elements: a verification is ~20 calls of ~2 us each. These loops do the
same work in one compiled call each; each is tested against a plain NumPy statement of what it
computes (``tests/test_kernels.py``):

* :func:`match_greedy`: one-to-one nearest matches of two point sets within a radius, greedy
  by distance (what :func:`citlalli.startracker.verify.match_points` documents).
* :func:`pinhole_view`: the catalogue stars in a pinhole camera's image, and their pixels,
  from the stars listed for the boresight's cell of a cube-face sky grid (:func:`cube_cell`).
* :func:`verify_pinhole`: the two above in one call, a verification's projection and match.
* :func:`window_peaks`: tracking's search windows: each window's median background, its
  brightest pixel and that pixel's second brightest neighbour.
* :func:`tetra_candidates`: the hashed 4-star pattern look-up of :mod:`.identify.tetra` (edge
  ratios, every key within the tolerance read as ranges of the sorted keys through a bucket
  index, exact ratio and scale check against the catalogue vectors), up to the first pattern
  with candidates, closest ratios first.
* :func:`focal_gauss_newton`: the focal-length refit of an approximate-FOV solve.
* :func:`pattern_focal`: a candidate pattern's focal length, from its longest edge.
* :func:`paste_windows`, :func:`gather_windows`, :func:`window_rings`,
  :func:`containing_window`: a windowed read-out's pixels into a full-size array, out of one,
  its windows' outer rings, the window that holds a position.
* :func:`span_without_one2`: the spread of the matched stars that survives losing any one of
  them (the confirmation's guard against a cluster plus one chance match).

Compiled once per machine and cached on disk (``cache=True``, next to this file or in
``NUMBA_CACHE_DIR``).
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.jit import njit
from citlalli.qkernels import qexp, qmatrix, qmatrix_scaled, qmul, qnormalize

#: The 6 pairs of a 4-star pattern (as ``database.PAIRS``).
_PA = np.array([0, 0, 0, 1, 1, 2])
_PB = np.array([1, 2, 3, 2, 3, 3])


@njit(cache=True)
def match_greedy(uv_a: np.ndarray, uv_b: np.ndarray, radius: float):
    """Index pairs ``(ia, ib)`` of one-to-one matches within ``radius``, closest pair first."""
    na, nb = uv_a.shape[0], uv_b.shape[0]
    r2 = radius * radius
    ia = np.empty(na * nb, np.intp)
    ib = np.empty(na * nb, np.intp)
    dd = np.empty(na * nb)
    n = 0
    for i in range(na):
        ua, va = uv_a[i, 0], uv_a[i, 1]
        for j in range(nb):
            dx = ua - uv_b[j, 0]
            dy = va - uv_b[j, 1]
            d = dx * dx + dy * dy
            if d <= r2:
                ia[n] = i
                ib[n] = j
                dd[n] = d
                n += 1
    order = np.argsort(dd[:n], kind="mergesort")  # stable, as the NumPy version
    used_a = np.zeros(na, np.bool_)
    used_b = np.zeros(nb, np.bool_)
    oa = np.empty(n, np.intp)
    ob = np.empty(n, np.intp)
    m = 0
    for k in order:
        a, b = ia[k], ib[k]
        if not used_a[a] and not used_b[b]:
            used_a[a] = True
            used_b[b] = True
            oa[m] = a
            ob[m] = b
            m += 1
    return oa[:m], ob[:m]


@njit(cache=True)
def verify_pinhole(
    q_ic: np.ndarray,
    uv_c: np.ndarray,
    u_i: np.ndarray,
    cell_start: np.ndarray,
    cell_stars: np.ndarray,
    cells_per_edge: int,
    cos_limit: float,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    width: int,
    height: int,
    max_stars: int,
    radius: float,
):
    """A verification's projection and matching in one call: the stars :func:`pinhole_view`
    finds for the attitude ``q_ic`` (its matrix as ``quat_to_matrix`` computes it) matched to
    the centroids ``uv_c`` by :func:`match_greedy`. Returns the matched centroids, their
    star-table rows and the number of stars predicted (the plain statement:
    :func:`citlalli.startracker.verify.verify` with ``compiled=False``)."""
    R_ic = qmatrix_scaled(q_ic)
    idx, uv = pinhole_view(
        u_i, cell_start, cell_stars, cells_per_edge, R_ic, cos_limit, fx, fy, cx, cy, width,
        height, max_stars,
    )  # fmt: skip
    if uv_c.shape[0] == 0 or idx.shape[0] == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp), idx.shape[0]
    ca, cb = match_greedy(uv_c, uv, radius)
    return ca, idx[cb], idx.shape[0]


@njit(cache=True)
def cube_cell(x: float, y: float, z: float, n: int) -> int:
    """Cell of the direction ``(x, y, z)`` on a cube-face grid, ``n x n`` cells a face
    (``6 n^2`` in all): the face of the largest component, then the other two components over
    it, each in [-1, 1], in ``n`` equal steps (gnomonic, so cell edges are great circles)."""
    ax, bx, cx = abs(x), abs(y), abs(z)
    if ax >= bx and ax >= cx:
        face, m, a, b = (0 if x > 0 else 1), ax, y, z
    elif bx >= cx:
        face, m, a, b = (2 if y > 0 else 3), bx, x, z
    else:
        face, m, a, b = (4 if z > 0 else 5), cx, x, y
    i = min(n - 1, max(0, int((a / m + 1.0) * 0.5 * n)))
    j = min(n - 1, max(0, int((b / m + 1.0) * 0.5 * n)))
    return (face * n + i) * n + j


@njit(cache=True)
def pinhole_view(
    u_i: np.ndarray,
    cell_start: np.ndarray,
    cell_stars: np.ndarray,
    cells_per_edge: int,
    R_ic: np.ndarray,
    cos_limit: float,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    width: int,
    height: int,
    max_stars: int,
):
    """Rows of the star table ``u_i`` (n, 3) within ``arccos(cos_limit)`` of the boresight that
    project inside the image (``-0.5 <= u <= W - 0.5``, same for ``v``), in table order (so
    brightest first for a table sorted so), at most ``max_stars`` (all if negative), and their
    pixels. Only the stars listed for the boresight's cell (:func:`cube_cell`) are looked at:
    ``cell_stars[cell_start[c]:cell_start[c + 1]]``, ascending, a superset of any cone of that
    radius centred in cell ``c``."""
    bx, by, bz = R_ic[0, 2], R_ic[1, 2], R_ic[2, 2]
    c = cube_cell(bx, by, bz, cells_per_edge)
    lo, hi = cell_start[c], cell_start[c + 1]
    cap = hi - lo if max_stars < 0 else min(hi - lo, max_stars)
    idx = np.empty(cap, np.intp)
    uv = np.empty((cap, 2))
    m = 0
    for k in range(lo, hi):
        if m == cap:
            break
        s = cell_stars[k]
        z = u_i[s, 0] * bx + u_i[s, 1] * by + u_i[s, 2] * bz
        if z < cos_limit or z <= 1e-9:
            continue
        x = u_i[s, 0] * R_ic[0, 0] + u_i[s, 1] * R_ic[1, 0] + u_i[s, 2] * R_ic[2, 0]
        y = u_i[s, 0] * R_ic[0, 1] + u_i[s, 1] * R_ic[1, 1] + u_i[s, 2] * R_ic[2, 1]
        u = fx * x / z + cx
        v = fy * y / z + cy
        if -0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5:
            idx[m] = s
            uv[m, 0] = u
            uv[m, 1] = v
            m += 1
    return idx[:m], uv[:m]


def cube_cells(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit centre ``(6 n^2, 3)`` of each :func:`cube_cell` cell and its angular radius (rad):
    the angle to its farthest corner (cells are bounded by great circles, so a corner is the
    farthest point)."""
    edges = -1.0 + 2.0 * np.arange(n + 1) / n
    mids = 0.5 * (edges[:-1] + edges[1:])
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    # (cell, point, 2): the centre, then the four corners, in face coordinates (a, b)
    pts = np.stack(
        [np.stack([mids[ii], mids[jj]], axis=1)]
        + [np.stack([edges[ii + di], edges[jj + dj]], axis=1) for di in (0, 1) for dj in (0, 1)],
        axis=1,
    )
    centres, radii = [], []
    for face in range(6):
        ax, sign = face // 2, 1.0 if face % 2 == 0 else -1.0
        v = np.insert(pts, ax, sign, axis=2)  # (cells, 5, 3)
        v /= np.linalg.norm(v, axis=2, keepdims=True)
        cos = np.clip(np.einsum("ck,cpk->cp", v[:, 0], v[:, 1:]), -1.0, 1.0)
        centres.append(v[:, 0])
        radii.append(np.arccos(cos).max(axis=1))
    return np.concatenate(centres), np.concatenate(radii)


@njit(cache=True)
def _ratios(v: np.ndarray, ang: np.ndarray, ratios: np.ndarray) -> float:
    """Edge ratios (5, into ``ratios``) of one pattern ``v`` (4, 3), with ``ang`` (6) as
    scratch; returns the largest angle (rad). Same arithmetic as ``database.pattern_geometry``:
    the angles from the chords, sorted, the 5 smaller over the largest."""
    for p in range(6):
        a, b = _PA[p], _PB[p]
        d0 = v[a, 0] - v[b, 0]
        d1 = v[a, 1] - v[b, 1]
        d2 = v[a, 2] - v[b, 2]
        x = 2.0 * math.asin(min(0.5 * math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1.0))
        j = p  # insertion sort, in place
        while j > 0 and ang[j - 1] > x:
            ang[j] = ang[j - 1]
            j -= 1
        ang[j] = x
    largest = ang[5]
    for p in range(5):
        ratios[p] = ang[p] / largest
    return largest


@njit(cache=True)
def _order(v: np.ndarray, order: np.ndarray, dist: np.ndarray) -> None:
    """The pattern's stars by squared distance from its centroid (``database.pattern_geometry``'s
    stable order), into ``order`` (4), with ``dist`` (4) as scratch: an insertion sort, which
    is stable, as the argsort it stands for."""
    for s in range(4):
        e0 = v[s, 0] - (v[0, 0] + v[1, 0] + v[2, 0] + v[3, 0]) / 4.0
        e1 = v[s, 1] - (v[0, 1] + v[1, 1] + v[2, 1] + v[3, 1]) / 4.0
        e2 = v[s, 2] - (v[0, 2] + v[1, 2] + v[2, 2] + v[3, 2]) / 4.0
        d = e0 * e0 + e1 * e1 + e2 * e2
        j = s
        while j > 0 and dist[j - 1] > d:
            dist[j] = dist[j - 1]
            order[j] = order[j - 1]
            j -= 1
        dist[j] = d
        order[j] = s


@njit(cache=True)
def _chord_angle(v: np.ndarray, a: int, b: int) -> float:
    """The angle (rad) between rows ``a`` and ``b`` of unit vectors ``v``, from the chord (the
    arithmetic of :func:`_ratios`)."""
    d0 = v[a, 0] - v[b, 0]
    d1 = v[a, 1] - v[b, 1]
    d2 = v[a, 2] - v[b, 2]
    return 2.0 * math.asin(min(0.5 * math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1.0))


@njit(cache=True)
def tetra_candidates(
    v_c: np.ndarray,
    pats: np.ndarray,
    tol: float,
    bin_width: float,
    n_bins: int,
    check_scale: bool,
    fov_tol: float,
    db_keys: np.ndarray,
    bucket_start: np.ndarray,
    bucket_shift: int,
    db_patterns: np.ndarray,
    u_i: np.ndarray,
    start: int,
    tol_scale: np.ndarray,
    tol_min: float,
    tol_base: float,
    key_bits: np.ndarray,
    key_bit_mask: int,
):
    """Candidates of the image patterns ``pats[start:]`` (k, 4) of centroid indices, up to and
    including the first pattern that has any (the caller tries them before looking further;
    looking further ahead in batches was slower, even on the hard sets).

    A pattern's ratio tolerance is ``tol_base`` (what an uncertain focal length does to the
    ratios) plus ``tol_scale`` (rad, per centroid: a multiple of its predicted error over the
    focal length) of its stars at their largest over the pattern's largest angle, kept between
    ``tol_min`` and ``tol`` (an edge ratio errs by about its ends' error over the longest
    edge: tight for a wide pattern of good centroids).

    ``bucket_start[b]`` is the first row of the sorted ``db_keys`` with ``key >> bucket_shift
    >= b`` (:func:`bucket_index`): a key's rows are found in its bucket with one memory access
    instead of a binary search's twenty. ``key_bits`` (:func:`key_bitmap`) has bit ``key &
    key_bit_mask`` set for every key of the database: a range none of whose keys has its bit
    set holds no row and is not read (most of an image pattern's ranges are empty: the bitmap,
    a few MB, is read instead of two of the look-up's scattered arrays).

    With ``check_scale``, a candidate's largest angle must be within ``fov_tol`` (relative)
    of the image pattern's (the focal length known to that).

    Returns the patterns with their stars in the canonical order (k, 4; rows from ``start`` to
    the last one looked at), the candidate (image pattern row, database row) pairs, closest
    ratios (largest absolute difference) first, and the row to continue from.
    """
    k = pats.shape[0]
    img = np.empty((k, 4), np.intp)
    ratios = np.empty(5)
    order = np.empty(4, np.intp)
    db_ratios = np.empty(5)
    ang = np.empty(6)
    v = np.empty((4, 3))
    w = np.empty((4, 3))
    lo = np.empty(5, np.int64)
    span = np.empty(5, np.int64)
    off = np.empty(5, np.int64)
    mult = np.empty(5, np.int64)
    mult[0] = 1
    for i in range(1, 5):
        mult[i] = mult[i - 1] * n_bins
    out_img = np.empty(64, np.intp)
    out_db = np.empty(64, np.intp)
    out_err = np.empty(64)
    dist = np.empty(4)
    # The angles between the centroids the patterns use, once (not six per pattern).
    m = pats[start:].max() + 1 if start < k else 0
    pair = np.empty((m, m))
    for a in range(m):
        for b in range(a + 1, m):
            pair[a, b] = pair[b, a] = _chord_angle(v_c, a, b)
    n_out = 0
    r = start
    while r < k and n_out == 0:
        for p in range(6):  # the pattern's six angles, sorted (as _ratios sorts them)
            x = pair[pats[r, _PA[p]], pats[r, _PB[p]]]
            j = p
            while j > 0 and ang[j - 1] > x:
                ang[j] = ang[j - 1]
                j -= 1
            ang[j] = x
        largest = ang[5]
        for p in range(5):
            ratios[p] = ang[p] / largest
        scale = 0.0
        for s in range(4):
            img[r, s] = pats[r, s]
            scale = max(scale, tol_scale[pats[r, s]])
        tol_p = min(tol, max(tol_min, tol_base + scale / largest)) if largest > 0.0 else tol
        for i in range(5):
            a = int(math.floor(min(max(ratios[i] - tol_p, 0.0), 1.0) / bin_width))
            b = int(math.floor(min(max(ratios[i] + tol_p, 0.0), 1.0) / bin_width))
            lo[i] = a
            span[i] = b - a
            off[i] = 0
        first = n_out
        # The keys within the tolerance: every combination of the bins of the three largest
        # ratios (an odometer; the key's most significant digits), and for each one range of
        # the sorted keys that holds every bin pair of the two smallest, read in order (one
        # bucket access for up to 4 keys; a row whose smallest ratio's bin is out of range is
        # skipped on its key alone).
        lo01 = lo[0] + lo[1] * mult[1]
        hi0 = min(lo[0] + span[0], n_bins - 1)
        hi1 = min(lo[1] + span[1], n_bins - 1)
        hi01 = hi0 + hi1 * mult[1]
        last_bucket = bucket_start.shape[0] - 2
        while True:
            base = 0
            for i in range(2, 5):
                base += min(lo[i] + off[i], n_bins - 1) * mult[i]
            key_lo = base + lo01
            key_hi = base + hi01
            occupied = False
            for b1 in range(lo[1], hi1 + 1):
                for b0 in range(lo[0], hi0 + 1):
                    bit = (base + b1 * n_bins + b0) & key_bit_mask
                    if key_bits[bit >> 3] & (1 << (bit & 7)):
                        occupied = True
                        break
                if occupied:
                    break
            row0 = row1 = 0
            if occupied:
                row0 = bucket_start[min(key_lo >> bucket_shift, last_bucket)]
                row1 = bucket_start[min(key_hi >> bucket_shift, last_bucket) + 1]
            for row in range(row0, row1):
                key = db_keys[row]
                if key < key_lo:
                    continue
                if key > key_hi:
                    break
                b0 = (key - base) % n_bins
                if b0 < lo[0] or b0 > hi0:
                    continue
                for s in range(4):
                    w[s, :] = u_i[db_patterns[row, s]]
                db_largest = _ratios(w, ang, db_ratios)
                err = 0.0
                for i in range(5):
                    err = max(err, abs(db_ratios[i] - ratios[i]))
                if err > tol_p:
                    continue
                if check_scale and abs(largest / db_largest - 1.0) > fov_tol:
                    continue
                if n_out == out_img.shape[0]:
                    grow = 2 * n_out
                    out_img = np.concatenate((out_img, np.empty(grow - n_out, np.intp)))
                    out_db = np.concatenate((out_db, np.empty(grow - n_out, np.intp)))
                    out_err = np.concatenate((out_err, np.empty(grow - n_out)))
                out_img[n_out] = r
                out_db[n_out] = row
                out_err[n_out] = err
                n_out += 1
            i = 2
            while i < 5:
                off[i] += 1
                if off[i] <= span[i]:
                    break
                off[i] = 0
                i += 1
            if i == 5:
                break
        if n_out > first:  # the pattern in the canonical order, only when it has candidates
            for s in range(4):
                v[s, :] = v_c[pats[r, s]]
            _order(v, order, dist)
            for s in range(4):
                img[r, s] = pats[r, order[s]]
        if n_out - first > 1:  # this pattern's candidates, closest ratios first
            srt = np.argsort(out_err[first:n_out], kind="mergesort") + first
            out_db[first:n_out] = out_db[srt].copy()
            out_err[first:n_out] = out_err[srt].copy()
        r += 1
    return img, out_img[:n_out], out_db[:n_out], r


def key_bitmap(keys: np.ndarray) -> tuple[np.ndarray, int]:
    """``(bits, mask)``: a bitmap (uint8, little-endian bit order) with bit ``key & mask`` set
    for each of ``keys``, of ``2**k >= 16 len(keys)`` bits (5 % of them set for the default
    database's keys: a range of keys none of whose bits is set holds no key)."""
    n_bits = 1 << max(16, min(34, int(16 * max(len(keys), 1) - 1).bit_length()))
    occupied = np.zeros(n_bits, dtype=bool)
    occupied[keys & (n_bits - 1)] = True
    return np.packbits(occupied, bitorder="little"), n_bits - 1


def bucket_index(keys: np.ndarray, bits: int = 22) -> tuple[np.ndarray, int]:
    """``(bucket_start, shift)`` of sorted non-negative ``keys``: ``2**bits`` buckets or fewer,
    ``bucket_start[b]`` the first row whose ``key >> shift`` is ``b`` or more."""
    top = int(keys[-1]) if len(keys) else 0
    shift = max(0, top.bit_length() - bits)
    counts = np.bincount(keys >> shift, minlength=(top >> shift) + 1)
    start = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=start[1:])
    return start, shift


@njit(cache=True)
def span_without_one2(uv: np.ndarray) -> float:
    """The squared span of the points ``uv`` (n, 2) that survives losing any one of them:
    ``min_k max_{i, j != k} |uv_i - uv_j|^2``. Only the diameter's two ends can lower it, so
    it is the smaller of the diameters without each end (0 for fewer than three points)."""
    n = uv.shape[0]
    if n < 3:
        return 0.0
    best, a, b = -1.0, 0, 1
    for i in range(n):
        for j in range(i + 1, n):
            dx = uv[i, 0] - uv[j, 0]
            dy = uv[i, 1] - uv[j, 1]
            d = dx * dx + dy * dy
            if d > best:
                best, a, b = d, i, j
    out = best
    for skip in (a, b):
        m = 0.0
        for i in range(n):
            if i == skip:
                continue
            for j in range(i + 1, n):
                if j == skip:
                    continue
                dx = uv[i, 0] - uv[j, 0]
                dy = uv[i, 1] - uv[j, 1]
                m = max(m, dx * dx + dy * dy)
        out = min(out, m)
    return out


@njit(cache=True)
def window_peaks(
    img: np.ndarray, cu0: np.ndarray, cv0: np.ndarray, radii: np.ndarray, R: int, limits: np.ndarray
):
    """For each search window (centre pixel ``(cu0, cv0)``, the pixels of the ``(2R + 1)^2``
    box within ``radii + 2`` of the centre and inside its ``limits`` ``(v0, v1, u0, u1)``: the
    image, or the read-out window that holds the prediction): the median of its pixels (the
    background), its brightest pixel ``(pu, pv)`` and that pixel's value above the
    background, and the second brightest of its four neighbours above the background (a star
    lights one along each axis; a hot pixel, even smeared by a lossy codec, one at the most).
    A window with no pixel gets ``peak = -inf``."""
    n = cu0.shape[0]
    pu = np.empty(n, np.int64)
    pv = np.empty(n, np.int64)
    bg = np.empty(n)
    peak = np.empty(n)
    nb = np.empty(n)
    vals = np.empty((2 * R + 1) ** 2)
    for k in range(n):
        v_lo, v_hi, u_lo, u_hi = limits[k, 0], limits[k, 1], limits[k, 2], limits[k, 3]
        lim = (radii[k] + 2.0) ** 2
        m = 0
        best = -np.inf
        bu, bv = cu0[k], cv0[k]
        for dv in range(-R, R + 1):
            v = cv0[k] + dv
            if v < v_lo or v >= v_hi:
                continue
            for du in range(-R, R + 1):
                u = cu0[k] + du
                if u < u_lo or u >= u_hi or du * du + dv * dv > lim:
                    continue
                x = float(img[v, u])
                vals[m] = x
                m += 1
                if x > best:
                    best, bu, bv = x, u, v
        if m == 0:
            pu[k], pv[k], bg[k], peak[k], nb[k] = cu0[k], cv0[k], 0.0, -np.inf, -np.inf
            continue
        b = np.median(vals[:m])
        top = second = -np.inf
        for dv, du in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            v = min(max(bv + dv, v_lo), v_hi - 1)
            u = min(max(bu + du, u_lo), u_hi - 1)
            x = float(img[v, u])
            if x > top:
                top, second = x, top
            elif x > second:
                second = x
        pu[k], pv[k], bg[k], peak[k], nb[k] = bu, bv, b, best - b, second - b
    return pu, pv, bg, peak, nb


@njit(cache=True)
def focal_gauss_newton(uv, r_i, q, fx, fy, cx, cy, iterations):
    """The Gauss-Newton iterations of :func:`citlalli.startracker.calibration.refine_focal`
    (its NumPy statement with ``compiled=False``): attitude ``q`` (scalar first) and the
    focal lengths of a pinhole camera fitted to the pixels ``uv`` of the stars ``r_i``
    (frame ``i``). Returns ``(q, fx, fy)``."""
    n = uv.shape[0]
    for _ in range(iterations):
        R = qmatrix(q)
        JtJ = np.zeros((4, 4))
        Jtr = np.zeros(4)
        row = np.empty(4)
        for k in range(n):
            c0 = r_i[k, 0] * R[0, 0] + r_i[k, 1] * R[1, 0] + r_i[k, 2] * R[2, 0]
            c1 = r_i[k, 0] * R[0, 1] + r_i[k, 1] * R[1, 1] + r_i[k, 2] * R[2, 1]
            c2 = r_i[k, 0] * R[0, 2] + r_i[k, 1] * R[1, 2] + r_i[k, 2] * R[2, 2]
            iz = 1.0 / c2
            a, b = c0 * iz, c1 * iz
            for axis in range(2):
                if axis == 0:  # d u / d c = fx (iz, 0, -a iz), times [c x]
                    d0, d1, d2 = fx * iz, 0.0, -fx * a * iz
                    res = uv[k, 0] - (fx * a + cx)
                    row[3] = fx * a
                else:  # d v / d c = fy (0, iz, -b iz)
                    d0, d1, d2 = 0.0, fy * iz, -fy * b * iz
                    res = uv[k, 1] - (fy * b + cy)
                    row[3] = fy * b
                # d . [c x] with [c x] rows (0, -c2, c1), (c2, 0, -c0), (-c1, c0, 0)
                row[0] = d1 * c2 - d2 * c1
                row[1] = -d0 * c2 + d2 * c0
                row[2] = d0 * c1 - d1 * c0
                for i in range(4):
                    Jtr[i] += row[i] * res
                    for j in range(4):
                        JtJ[i, j] += row[i] * row[j]
        step = np.linalg.solve(JtJ, Jtr)
        q = qnormalize(qmul(q, qexp(step[:3].copy())))
        fx, fy = fx * (1.0 + step[3]), fy * (1.0 + step[3])
        if np.abs(step).max() < 1e-11:
            break
    # The fit's pixel RMS, for the last attitude and focal lengths.
    R = qmatrix(q)
    ss = 0.0
    for k in range(n):
        c0 = r_i[k, 0] * R[0, 0] + r_i[k, 1] * R[1, 0] + r_i[k, 2] * R[2, 0]
        c1 = r_i[k, 0] * R[0, 1] + r_i[k, 1] * R[1, 1] + r_i[k, 2] * R[2, 1]
        c2 = r_i[k, 0] * R[0, 2] + r_i[k, 1] * R[1, 2] + r_i[k, 2] * R[2, 2]
        du = uv[k, 0] - (fx * c0 / c2 + cx)
        dv = uv[k, 1] - (fy * c1 / c2 + cy)
        ss += du * du + dv * dv
    rms = math.sqrt(ss / n) if n > 0 else 0.0
    return q, fx, fy, rms


@njit(cache=True)
def pattern_focal(uv, ci, r_i, fx, fy, cx, cy):
    """The focal length ``fx`` (px) of a pinhole camera (aspect ``fy / fx`` and principal
    point kept) under which the pattern's longest pixel edge (centroids ``ci`` (4) of ``uv``)
    spans the angle of its catalogue stars ``r_i`` (4, 3), or -1.0. The plain statement:
    :func:`citlalli.startracker.identify.tetra.pattern_focal_reference`.

    First order ``f = d / angle`` (~1 % off for a 10 deg edge), then Newton on the pinhole's
    own angle between the edge's two rays ``(p_a, f)`` and ``(p_b, f)`` from the principal
    point, in units where the pixels are square."""
    best, k_a, k_b = -1.0, 0, 1
    for a in range(4):
        for b in range(a + 1, 4):
            du = uv[ci[a], 0] - uv[ci[b], 0]
            dv = uv[ci[a], 1] - uv[ci[b], 1]
            d = math.sqrt(du * du + dv * dv)
            if d > best:
                best, k_a, k_b = d, a, b
    e0 = r_i[k_a, 0] - r_i[k_b, 0]
    e1 = r_i[k_a, 1] - r_i[k_b, 1]
    e2 = r_i[k_a, 2] - r_i[k_b, 2]
    ang = 2.0 * math.asin(min(1.0, math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) / 2.0))
    if not ang > 0.0:
        return -1.0
    f = best / ang
    ratio = fy / fx
    xa, ya = uv[ci[k_a], 0] - cx, (uv[ci[k_a], 1] - cy) / ratio
    xb, yb = uv[ci[k_b], 0] - cx, (uv[ci[k_b], 1] - cy) / ratio
    dot, na2, nb2 = xa * xb + ya * yb, xa * xa + ya * ya, xb * xb + yb * yb
    target = math.cos(ang)
    for _ in range(4):
        f2 = f * f
        den = math.sqrt((na2 + f2) * (nb2 + f2))
        c = (dot + f2) / den
        dc = (2.0 * f * den - (dot + f2) * f * (na2 + nb2 + 2.0 * f2) / den) / (den * den)
        if dc == 0.0:
            break
        step = (c - target) / dc
        f -= step
        if not f > 0.0 or abs(step) < 1e-9 * f:
            break
    if not (f > 0.0 and math.isfinite(f)):
        return -1.0
    return f


@njit(cache=True)
def containing_window(boxes: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """For each position ``uv`` (n, 2), the box of ``boxes`` (m, 4) ``(v0, v1, u0, u1)``
    that holds its nearest pixel with the widest margin (the first of equals), or -1 (the
    plain reference: :meth:`citlalli.startracker.readout.WindowedImage.window_containing`
    with ``compiled=False``)."""
    out = np.full(uv.shape[0], -1, np.int64)
    for i in range(uv.shape[0]):
        u, v = np.rint(uv[i, 0]), np.rint(uv[i, 1])
        best = -1.0
        for s in range(boxes.shape[0]):
            m = min(v - boxes[s, 0], boxes[s, 1] - 1 - v, u - boxes[s, 2], boxes[s, 3] - 1 - u)
            if m >= 0.0 and (out[i] < 0 or m > best):
                out[i], best = s, m
    return out


@njit(cache=True)
def gather_windows(image: np.ndarray, boxes: np.ndarray, out: np.ndarray) -> None:
    """Copy the windows ``boxes`` (n, 4) ``(v0, v1, u0, u1)`` of ``image`` into the flat
    ``out``, box by box, row by row (the layout :func:`paste_windows` reads; the plain
    reference: :meth:`citlalli.startracker.readout.WindowedImage.cut` with
    ``compiled=False``)."""
    k = 0
    for s in range(boxes.shape[0]):
        v0, v1, u0, u1 = boxes[s, 0], boxes[s, 1], boxes[s, 2], boxes[s, 3]
        for i in range(v0, v1):
            for j in range(u0, u1):
                out[k] = image[i, j]
                k += 1


@njit(cache=True)
def window_rings(values: np.ndarray, boxes: np.ndarray, width: int, out: np.ndarray) -> int:
    """The pixels of each window's outer ``width`` px ring (a whole window no wider than
    ``2 width``) from the flat ``values`` (the layout of :func:`paste_windows`) into ``out``,
    in the order of :meth:`citlalli.startracker.readout.WindowedImage.border_values` with
    ``compiled=False`` (top rows, bottom rows, then the left and right columns between them).
    Returns how many were written."""
    k = 0
    n = 0
    for s in range(boxes.shape[0]):
        h, w = boxes[s, 1] - boxes[s, 0], boxes[s, 3] - boxes[s, 2]
        if min(h, w) <= 2 * width:
            for i in range(h * w):
                out[n] = values[k + i]
                n += 1
        else:
            for i in range(width):
                for j in range(w):
                    out[n] = values[k + i * w + j]
                    n += 1
            for i in range(h - width, h):
                for j in range(w):
                    out[n] = values[k + i * w + j]
                    n += 1
            for i in range(width, h - width):
                for j in range(width):
                    out[n] = values[k + i * w + j]
                    n += 1
            for i in range(width, h - width):
                for j in range(w - width, w):
                    out[n] = values[k + i * w + j]
                    n += 1
        k += h * w
    return n


@njit(cache=True)
def paste_windows(out: np.ndarray, boxes: np.ndarray, values: np.ndarray, pad: int) -> None:
    """Paste a windowed read-out into the full-size ``out``: ``values`` the windows' pixels
    (flat, box by box, row by row), ``boxes`` (n, 4) ``(v0, v1, u0, u1)``; with ``pad`` > 0
    each window's edge pixels are first repeated ``pad`` px beyond it (the plain reference:
    :meth:`citlalli.startracker.readout.WindowedImage.to_full` with ``compiled=False``)."""
    h, w = out.shape
    n = boxes.shape[0]
    if pad > 0:
        k = 0
        for s in range(n):
            v0, v1, u0, u1 = boxes[s, 0], boxes[s, 1], boxes[s, 2], boxes[s, 3]
            nw = u1 - u0
            for i in range(max(v0 - pad, 0), min(v1 + pad, h)):
                ii = min(max(i, v0), v1 - 1) - v0
                for j in range(max(u0 - pad, 0), min(u1 + pad, w)):
                    jj = min(max(j, u0), u1 - 1) - u0
                    out[i, j] = values[k + ii * nw + jj]
            k += (v1 - v0) * nw
    k = 0
    for s in range(n):
        v0, v1, u0, u1 = boxes[s, 0], boxes[s, 1], boxes[s, 2], boxes[s, 3]
        for i in range(v0, v1):
            for j in range(u0, u1):
                out[i, j] = values[k]
                k += 1
