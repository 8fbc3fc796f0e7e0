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


@numba.njit(parallel=True, cache=True)
def _imls_grid_kernel(x, y, points, normals, inv_s2, r, r2max, bounds, num, den):
    nchunks = bounds.shape[0] - 1
    nx_nodes = x.size
    for c in numba.prange(nchunks):
        ex = np.empty(nx_nodes)
        gx = np.empty(nx_nodes)
        for i in range(bounds[c], bounds[c + 1]):
            px = points[i, 0]
            py = points[i, 1]
            nx = normals[i, 0]
            ny = normals[i, 1]
            # one node of slack each side; the exact disk test below decides
            i0 = max(np.searchsorted(x, px - r) - 1, 0)
            i1 = min(np.searchsorted(x, px + r, side="right") + 1, nx_nodes)
            j0 = max(np.searchsorted(y, py - r) - 1, 0)
            j1 = min(np.searchsorted(y, py + r, side="right") + 1, y.size)
            for a in range(i0, i1):
                t = x[a] - px
                ex[a] = math.exp(-t * t * inv_s2)
                gx[a] = nx * t
            for j in range(j0, j1):
                ty = y[j] - py
                ty2 = ty * ty
                if ty2 >= r2max:
                    continue
                # nodes of this row inside the disk: a contiguous run; find its ends with
                # the same test as the CSR kernel (tx*tx + ty*ty < r2max), then no branch
                half = math.sqrt(r2max - ty2)
                lo = max(np.searchsorted(x, px - half) - 1, i0)
                hi = min(np.searchsorted(x, px + half, side="right") + 1, i1)
                while lo < hi and not ((x[lo] - px) * (x[lo] - px) + ty2 < r2max):
                    lo += 1
                while hi > lo and not ((x[hi - 1] - px) * (x[hi - 1] - px) + ty2 < r2max):
                    hi -= 1
                ey = math.exp(-ty2 * inv_s2)
                gy = ny * ty
                for a in range(lo, hi):
                    w = ex[a] * ey
                    den[c, j, a] += w
                    num[c, j, a] += w * (gx[a] + gy)


def imls_grid(x: FloatArray, y: FloatArray, points: FloatArray, normals: FloatArray, *,
              sigma: float, cutoff: float = 3.0) -> tuple[FloatArray, BoolArray]:
    """IMLS value on the regular 2D grid ``x`` × ``y``, by splatting each sample.

    Exactly the value of :func:`imls_csr` at the grid nodes (same cut-off test), but
    each sample adds its separable Gaussian to the window of nodes within reach, so
    no neighbour search is needed and the cost is one multiply-add per pair.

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
    nthreads = numba.get_num_threads()
    n = points.shape[0]
    nchunks = max(1, min(nthreads, n))
    bounds = np.linspace(0, n, nchunks + 1).astype(np.int64)
    num = np.zeros((nchunks, y.size, x.size))
    den = np.zeros((nchunks, y.size, x.size))
    r = cutoff * sigma
    _imls_grid_kernel(x, y, np.ascontiguousarray(points, np.float64), np.ascontiguousarray(normals, np.float64),
                      1.0 / sigma**2, r, r * r, bounds, num, den)
    num = num.sum(axis=0)
    den = den.sum(axis=0)
    defined = den > 0.0
    f = np.zeros_like(num)
    np.divide(num, den, out=f, where=defined)
    return f, defined
