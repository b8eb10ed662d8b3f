"""Compiled inner loops of a windowed read-out (:mod:`.readout`, Numba).

* :func:`paste_windows`, :func:`gather_windows`, :func:`window_rings`,
  :func:`containing_window`: a windowed read-out's pixels into a full-size array, out of one,
  its windows' outer rings, the window that holds a position.

Compiled once per machine and cached on disk (``cache=True``, in ``NUMBA_CACHE_DIR``); each is
tested against a plain NumPy statement of what it computes (``tests/test_kernels.py``).
"""

from __future__ import annotations

import numpy as np

from citlalli.jit import njit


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
