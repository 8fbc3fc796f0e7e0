r"""Implicit MLS with a constant local fit (exercise 1.1, ``docs/derivations.md``).

For samples :math:`p_i` with unit normals :math:`n_i` and Gaussian weights
:math:`\phi_i = \exp(-|x - p_i|^2/\sigma^2)`, truncated at ``cutoff * sigma``:

.. math::

    f(x) = \frac{\sum_i \phi_i\, n_i\cdot(x - p_i)}{\sum_i \phi_i}, \qquad
    \nabla f(x) = \frac{\sum_i \phi_i n_i + \sum_i \nabla\phi_i\,(g_i(x) - f(x))}{\sum_i \phi_i},

with :math:`g_i(x) = n_i\cdot(x - p_i)` and
:math:`\nabla\phi_i = -(2/\sigma^2)(x - p_i)\phi_i`.

A query with no sample strictly inside the cut-off radius has no defined value:
it is reported in the ``defined`` mask and gets ``f = 0``, ``grad f = 0``.

The loops are compiled with numba (parallel over queries or samples); the cut-off
test is made on distances recomputed here, so the result does not depend on the
rounding of the neighbour search (which may return a slightly larger set).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .._typing import BoolArray, FloatArray, IntArray

__all__ = ["imls_csr", "imls_grid"]


@numba.njit(parallel=True, cache=True)
def _imls_csr_kernel(queries, points, normals, indptr, indices, inv_s2, r2max, want_grad,
                     f, grad, defined):
    nq, d = queries.shape
    for q in numba.prange(nq):
        s1 = 0.0
        sg = 0.0
        for k in range(indptr[q], indptr[q + 1]):
            i = indices[k]
            r2 = 0.0
            g = 0.0
            for a in range(d):
                t = queries[q, a] - points[i, a]
                r2 += t * t
                g += normals[i, a] * t
            if r2 < r2max:
                w = math.exp(-r2 * inv_s2)
                s1 += w
                sg += w * g
        if s1 > 0.0:
            defined[q] = True
            fq = sg / s1
            f[q] = fq
            if want_grad:
                # Second pass with the exact residuals g_i - f (no cancellation).
                for k in range(indptr[q], indptr[q + 1]):
                    i = indices[k]
                    r2 = 0.0
                    g = 0.0
                    for a in range(d):
                        t = queries[q, a] - points[i, a]
                        r2 += t * t
                        g += normals[i, a] * t
                    if r2 < r2max:
                        w = math.exp(-r2 * inv_s2)
                        c = 2.0 * inv_s2 * (g - fq)
                        for a in range(d):
                            grad[q, a] += w * (normals[i, a] - c * (queries[q, a] - points[i, a]))
                for a in range(d):
                    grad[q, a] /= s1


def imls_csr(queries: FloatArray, points: FloatArray, normals: FloatArray,
             indptr: IntArray, indices: IntArray, *, sigma: float, cutoff: float = 3.0,
             gradient: bool = True) -> tuple[FloatArray, FloatArray | None, BoolArray]:
    """IMLS value and gradient at queries, given their candidate neighbours.

    Parameters
    ----------
    queries : (m, d) float64 ndarray
        Query points.
    points, normals : (n, d) float64 ndarray
        Samples and their unit normals.
    indptr : (m + 1,) int64 ndarray
    indices : (nnz,) int64 ndarray
        CSR candidate lists: every sample within ``cutoff * sigma`` of query ``q``
        must be in ``indices[indptr[q]:indptr[q + 1]]``; extra candidates are ignored.
    sigma : float
        Gaussian width.
    cutoff : float, optional
        Support radius in units of ``sigma`` (default 3).
    gradient : bool, optional
        Also compute the gradient (default True).

    Returns
    -------
    f : (m,) float64 ndarray
        Field values (0 where undefined).
    grad : (m, d) float64 ndarray or None
        Gradients (0 where undefined), None if ``gradient`` is False.
    defined : (m,) bool ndarray
        True where at least one sample lies within the cut-off.
    """
    m, d = queries.shape
    f = np.zeros(m)
    grad = np.zeros((m, d))
    defined = np.zeros(m, dtype=np.bool_)
    _imls_csr_kernel(np.ascontiguousarray(queries, np.float64), np.ascontiguousarray(points, np.float64),
                     np.ascontiguousarray(normals, np.float64), np.ascontiguousarray(indptr, np.int64),
                     np.ascontiguousarray(indices, np.int64), 1.0 / sigma**2, (cutoff * sigma) ** 2,
                     bool(gradient), f, grad, defined)
    return f, (grad if gradient else None), defined


#: Side of the square tiles of grid nodes processed together (two float64
#: accumulators of 64 x 64 nodes = 64 KiB, which stay in cache).
_TILE = 64


@numba.njit(cache=True)
def _bucket_samples(x, y, points, r, tile, tiles_x, tiles_y):
    """CSR lists of the samples whose disk of radius r may touch each tile."""
    n = points.shape[0]
    lo = np.empty((n, 2), np.int64)
    hi = np.empty((n, 2), np.int64)
    counts = np.zeros(tiles_x * tiles_y + 1, np.int64)
    for i in range(n):
        # one node of slack each side; the exact disk test in the kernel decides
        a0 = max(np.searchsorted(x, points[i, 0] - r) - 1, 0) // tile
        a1 = (min(np.searchsorted(x, points[i, 0] + r, side="right") + 1, x.size) - 1) // tile
        b0 = max(np.searchsorted(y, points[i, 1] - r) - 1, 0) // tile
        b1 = (min(np.searchsorted(y, points[i, 1] + r, side="right") + 1, y.size) - 1) // tile
        lo[i, 0], lo[i, 1], hi[i, 0], hi[i, 1] = a0, b0, a1, b1
        for tb in range(b0, b1 + 1):
            for ta in range(a0, a1 + 1):
                counts[tb * tiles_x + ta + 1] += 1
    ptr = np.cumsum(counts)
    fill = ptr[:-1].copy()
    members = np.empty(ptr[-1], np.int64)
    for i in range(n):                       # in sample order: a fixed summation order
        for tb in range(lo[i, 1], hi[i, 1] + 1):
            for ta in range(lo[i, 0], hi[i, 0] + 1):
                t = tb * tiles_x + ta
                members[fill[t]] = i
                fill[t] += 1
    return ptr, members


@numba.njit(parallel=True, cache=True)
def _imls_grid_kernel(x, y, points, normals, inv_s2, r2max, tile, tiles_x, ptr, members, num, den):
    ntiles = ptr.size - 1
    for t in numba.prange(ntiles):
        a0 = (t % tiles_x) * tile
        b0 = (t // tiles_x) * tile
        a1 = min(a0 + tile, x.size)
        b1 = min(b0 + tile, y.size)
        tn = np.zeros((b1 - b0, a1 - a0))
        td = np.zeros((b1 - b0, a1 - a0))
        ex = np.empty(a1 - a0)
        gx = np.empty(a1 - a0)
        tx2 = np.empty(a1 - a0)
        for k in range(ptr[t], ptr[t + 1]):
            i = members[k]
            px = points[i, 0]
            py = points[i, 1]
            nx = normals[i, 0]
            ny = normals[i, 1]
            for a in range(a0, a1):
                tx = x[a] - px
                tx2[a - a0] = tx * tx
                ex[a - a0] = math.exp(-tx * tx * inv_s2)
                gx[a - a0] = nx * tx
            for j in range(b0, b1):
                ty = y[j] - py
                ty2 = ty * ty
                if ty2 >= r2max:
                    continue
                ey = math.exp(-ty2 * inv_s2)
                gy = ny * ty
                row = j - b0
                for a in range(a1 - a0):
                    # the CSR kernel's own test: r2 = tx*tx + ty*ty < r2max
                    if tx2[a] + ty2 < r2max:
                        w = ex[a] * ey
                        td[row, a] += w
                        tn[row, a] += w * (gx[a] + gy)
        num[b0:b1, a0:a1] = tn
        den[b0:b1, a0:a1] = td


def imls_grid(x: FloatArray, y: FloatArray, points: FloatArray, normals: FloatArray, *,
              sigma: float, cutoff: float = 3.0) -> tuple[FloatArray, BoolArray]:
    """IMLS value on the regular 2D grid ``x`` × ``y``, by splatting each sample.

    Exactly the value of :func:`imls_csr` at the grid nodes (same cut-off test), but
    each sample adds its separable Gaussian to the nodes within reach, so no
    neighbour search is needed and the cost is about one multiply-add per pair. The
    grid is processed in tiles of 64 x 64 nodes, in parallel, each with the samples
    that reach it, in sample order: the result does not depend on the thread count.

    Parameters
    ----------
    x : (W,) float64 ndarray
    y : (H,) float64 ndarray
        Strictly increasing node coordinates.
    points, normals : (n, 2) float64 ndarray
        Samples and unit normals.
    sigma, cutoff : float
        As in :func:`imls_csr`.

    Returns
    -------
    f : (H, W) float64 ndarray
        ``f[j, i] = f(x[i], y[j])``, 0 where undefined.
    defined : (H, W) bool ndarray
    """
    x = np.ascontiguousarray(x, np.float64)
    y = np.ascontiguousarray(y, np.float64)
    points = np.ascontiguousarray(points, np.float64)
    normals = np.ascontiguousarray(normals, np.float64)
    r = cutoff * sigma
    tiles_x = -(-x.size // _TILE)
    tiles_y = -(-y.size // _TILE)
    ptr, members = _bucket_samples(x, y, points, r, _TILE, tiles_x, tiles_y)
    num = np.empty((y.size, x.size))
    den = np.empty((y.size, x.size))
    _imls_grid_kernel(x, y, points, normals, 1.0 / sigma**2, r * r, _TILE, tiles_x, ptr, members, num, den)
    defined = den > 0.0
    f = np.zeros_like(num)
    np.divide(num, den, out=f, where=defined)
    return f, defined
