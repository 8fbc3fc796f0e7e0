r"""Robust implicit MLS (RIMLS; Öztireli, Guennebaud, Gross 2009), in numba.

Samples :math:`p_i` with unit normals :math:`n_i`, spatial weights
:math:`\phi_i(x)` with support radius :math:`R_i` and gradients
:math:`\nabla\phi_i = \phi'_i\,(x - p_i)`. At a fixed query :math:`x`, with
:math:`g_i = n_i\cdot(x - p_i)`, iteratively reweighted fits (refits)
:math:`k = 0, 1, \dots`:

.. math::

    \alpha_i^{k} = \exp\!\Big(-\frac{(g_i - f^{k-1})^2}{(\sigma_r s_i)^2}\Big)
                   \exp\!\Big(-\frac{|n_i - \nabla f^{k-1}|^2}{\sigma_n^2}\Big),
    \qquad \alpha_i^0 = 1,

    w_i = \alpha_i \phi_i, \quad
    f^k = \frac{\sum_i w_i g_i}{\sum_i w_i}, \quad
    \nabla f^k = \frac{\sum_i w_i n_i + \sum_i \alpha_i \nabla\phi_i\,(g_i - f^k)}{\sum_i w_i}

(the derivatives of :math:`\alpha` are ignored, as in the paper and MeshLab),
until :math:`|\nabla f^k - \nabla f^{k-1}|^2 <` ``refit_threshold`` or
``max_refit`` fits. ``sigma_r = 0`` (or inf) drops the residual factor,
``sigma_n = inf`` the normal factor; with both dropped this is plain IMLS.
:math:`s_i` is the kernel's scale: :math:`\sigma` for the Gaussian, the support
radius :math:`R_i` for the compact kernel.

Projection repeats ``x <- x - f grad f`` (``step='gradient'``, the paper's) or
``x <- x - f grad f / |grad f|`` (``step='normalized'``, MeshLab's) until the step
length is at most ``tol`` or after ``max_iters`` steps.

Kernels (``kind``):

``0`` Gaussian
    :math:`\phi = e^{-r^2/\sigma_i^2}` for :math:`r < R_i` (``R_i = cutoff \sigma_i``).
``1`` compact (MeshLab, the paper)
    :math:`\phi = (1 - r^2/R_i^2)^4` for :math:`r < R_i`; MeshLab's
    :math:`R_i = \text{FilterScale}\cdot h_i`, :math:`h_i` from :func:`meshlab_radius`.

A query with no sample inside any support ball (or whose weights all vanish) is
undefined: evaluation reports ``defined = False`` with ``f = 0``, ``grad f = 0``;
projection leaves it at its starting position (MeshLab does the same, even when
the point left the surface's domain after some steps). No NaN is produced.

Neighbours come from a counting-sorted uniform grid (:mod:`.cellgrid`) whose cell
is the largest support radius plus a margin: each query gathers its candidates
once and keeps them while it moves less than the margin, so every step's
neighbourhood is exact without a new search.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from .._typing import FloatArray, IntArray
from .cellgrid import _cell_coord, _counting_sort, build_grid, knn_sqdist

__all__ = ["GAUSSIAN", "COMPACT", "STEP_GRADIENT", "STEP_NORMALIZED", "OK", "NOT_CONVERGED", "UNDEFINED",
           "meshlab_radius", "mean_spacing", "bilateral_normals", "SampleGrid", "prepare_samples", "rimls_eval", "rimls_project"]

#: ``kind`` codes of the spatial kernels.
GAUSSIAN, COMPACT = 0, 1
#: ``step`` codes of the projection rules.
STEP_GRADIENT, STEP_NORMALIZED = 0, 1
#: ``status`` codes returned per query.
OK, NOT_CONVERGED, UNDEFINED = 0, 1, 2


def meshlab_radius(points: FloatArray, k: int = 16) -> FloatArray:
    """MeshLab's per-sample radius ``h_i = 2 sqrt(d_k^2 / k)``; ``d_16 / 2`` for ``k = 16``.

    ``d_k`` is the distance to the ``k``-th nearest sample counting the sample
    itself (MeshLab's ``computeVertexRadius``: a KD-tree k-query of the sample's
    own position, then ``2 sqrt(max squared distance / count)``).

    Parameters
    ----------
    points : (n, d) float64 ndarray
        ``d`` = 2 or 3.
    k : int, optional
        Neighbour count (MeshLab's default 16).

    Returns
    -------
    (n,) float64 ndarray
    """
    p = _pad3(np.asarray(points, np.float64))
    k_eff = min(int(k), p.shape[0])
    return 2.0 * np.sqrt(knn_sqdist(p, k_eff) / k_eff)


def mean_spacing(points: FloatArray, k: int = 16, *, dk: FloatArray | None = None) -> float:
    """Mean sample spacing of points on a curve (2D) or a surface (3D), from k-NN distances.

    With ``k`` samples within ``d_k`` of each sample, the spacing is ``2 d_k / k``
    on a curve (2D points) and ``d_k sqrt(pi / k)`` on a surface (3D points); both
    are exact for uniform sampling and, unlike the nearest-neighbour distance, are
    not shrunk by noise.

    Parameters
    ----------
    points : (n, d) float64 ndarray
    k : int, optional
        Neighbour count, the sample itself included (default 16).
    dk : (n,) float64 ndarray, optional
        Precomputed ``d_k``.
    """
    p = np.asarray(points, np.float64)
    k_eff = min(int(k), p.shape[0])
    if dk is None:
        dk = np.sqrt(knn_sqdist(_pad3(p), k_eff))
    factor = 2.0 / k_eff if p.shape[1] == 2 else math.sqrt(math.pi / k_eff)
    return float(np.mean(dk)) * factor


def _pad3(a: np.ndarray) -> np.ndarray:
    if a.shape[1] == 3:
        return np.ascontiguousarray(a, np.float64)
    out = np.zeros((a.shape[0], 3))
    out[:, : a.shape[1]] = a
    return out


class SampleGrid(NamedTuple):
    """Samples sorted into the search grid, ready for the kernels (built once).

    ``points``, ``normals``, ``support``, ``scale`` are in cell order; ``order``
    maps back (``points[j] == original[order[j]]``).
    """

    lo: FloatArray
    cell: float
    dims: IntArray
    start: IntArray
    order: IntArray
    points: FloatArray   #: (n, 3), 2D samples have z = 0
    normals: FloatArray  #: (n, 3) unit
    support: FloatArray  #: (n,) support radius R_i
    scale: FloatArray    #: (n,) sigma_i (Gaussian) or R_i (compact)
    kind: int
    margin: float
    dim: int
    sup2: FloatArray     #: (n,) R_i^2
    gat2: FloatArray     #: (n,) (R_i + margin)^2, the candidate test
    inv2: FloatArray     #: (n,) 1 / sigma_i^2 (Gaussian) or 1 / R_i^2 (compact)
    inv_scale: FloatArray  #: (n,) 1 / scale_i (residual normalisation)


def prepare_samples(points: FloatArray, normals: FloatArray, support: FloatArray, scale: FloatArray, *,
                    kind: int, margin: float | None = None) -> SampleGrid:
    """Sort samples into a grid whose cell is ``max(support) + margin``.

    Parameters
    ----------
    points, normals : (n, d) float64 ndarray
        Samples and unit normals, ``d`` = 2 or 3.
    support : (n,) float64 ndarray
        Support radius of each sample's kernel (> 0).
    scale : (n,) float64 ndarray
        Gaussian width (``kind = GAUSSIAN``) or the support radius (``COMPACT``).
    kind : int
        :data:`GAUSSIAN` or :data:`COMPACT`.
    margin : float, optional
        Candidate lists are gathered this much wider than the support and kept
        while a query moves less than it (default: a tenth of the median support).
    """
    dim = points.shape[1]
    p3, n3 = _pad3(points), _pad3(normals)
    support = np.ascontiguousarray(support, np.float64)
    scale = np.ascontiguousarray(scale, np.float64)
    if margin is None:
        margin = 0.1 * float(np.median(support))
    lo, cell, dims, start, order = build_grid(p3, float(support.max()) + margin)
    sup, sca = support[order].copy(), scale[order].copy()
    return SampleGrid(lo, cell, dims, start, order, np.ascontiguousarray(p3[order]),
                      np.ascontiguousarray(n3[order]), sup, sca, int(kind), float(margin), dim,
                      sup * sup, (sup + margin) ** 2, 1.0 / (sca * sca), 1.0 / sca)


# --- the compiled core ---------------------------------------------------------------


@numba.njit(cache=True)
def _gather(x0, x1, x2, lo, cell, dims, start, spts, sgat2, cand):
    """Candidates of position x: samples with |x - p_i| < R_i + margin (3x3x3 cells).

    Fills ``cand`` and returns the count, or ``-(count needed)`` if it is too small.
    """
    ci = _cell_coord(x0, lo[0], cell, dims[0])
    cj = _cell_coord(x1, lo[1], cell, dims[1])
    ck = _cell_coord(x2, lo[2], cell, dims[2])
    cap = cand.size
    nc = 0
    i0 = max(ci - 1, 0)
    i1 = min(ci + 1, dims[0] - 1)
    if i0 <= i1:
        for kk in range(max(ck - 1, 0), min(ck + 1, dims[2] - 1) + 1):
            for jj in range(max(cj - 1, 0), min(cj + 1, dims[1] - 1) + 1):
                row = dims[0] * (jj + dims[1] * kk)
                for s in range(start[row + i0], start[row + i1 + 1]):
                    d0 = x0 - spts[s, 0]
                    d1 = x1 - spts[s, 1]
                    d2 = x2 - spts[s, 2]
                    if d0 * d0 + d1 * d1 + d2 * d2 < sgat2[s]:
                        if nc < cap:
                            cand[nc] = s
                        nc += 1
    return nc if nc <= cap else -nc


@numba.njit(cache=True)
def _evaluate(x0, x1, x2, cand, nc, spts, snrm, ssup2, sinv2, sinvs, kind, inv_sn2, inv_sr, refit_thr,
              min_refit, max_refit, bw, bdw, bg, bpx, bn, out):
    """RIMLS f and grad f at x from the candidates; out = [f, g0, g1, g2, defined, refits].

    The neighbours' weights, offsets and normals are packed into the b* buffers, and
    the first (unweighted) fit is summed in the same loop.
    """
    nb = 0
    sw = 0.0
    sf = 0.0
    sn0 = 0.0
    sn1 = 0.0
    sn2 = 0.0
    sgw0 = 0.0
    sgw1 = 0.0
    sgw2 = 0.0
    sgf0 = 0.0
    sgf1 = 0.0
    sgf2 = 0.0
    for c in range(nc):
        s = cand[c]
        d0 = x0 - spts[s, 0]
        d1 = x1 - spts[s, 1]
        d2 = x2 - spts[s, 2]
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        if r2 < ssup2[s]:
            inv = sinv2[s]
            if kind == 0:
                w = math.exp(-r2 * inv)
                dw = -2.0 * inv * w
            else:
                t = 1.0 - r2 * inv
                t2 = t * t
                w = t2 * t2
                dw = -8.0 * inv * t2 * t
            n0 = snrm[s, 0]
            n1 = snrm[s, 1]
            n2 = snrm[s, 2]
            gi = d0 * n0 + d1 * n1 + d2 * n2
            bw[nb] = w
            bdw[nb] = dw
            bg[nb] = gi
            bpx[nb, 0] = d0
            bpx[nb, 1] = d1
            bpx[nb, 2] = d2
            bpx[nb, 3] = sinvs[s]
            bn[nb, 0] = n0
            bn[nb, 1] = n1
            bn[nb, 2] = n2
            nb += 1
            sw += w
            sf += w * gi
            sn0 += w * n0
            sn1 += w * n1
            sn2 += w * n2
            sgw0 += dw * d0
            sgw1 += dw * d1
            sgw2 += dw * d2
            sgf0 += dw * d0 * gi
            sgf1 += dw * d1 * gi
            sgf2 += dw * d2 * gi
    if nb == 0 or not sw > 0.0:
        out[4] = 0.0
        return
    inv = 1.0 / sw
    f = sf * inv
    g0 = (sgf0 - sgw0 * f + sn0) * inv
    g1 = (sgf1 - sgw1 * f + sn1) * inv
    g2 = (sgf2 - sgw2 * f + sn2) * inv
    k = 1
    # refits: the previous fit's |g|^2 > threshold is the test against grad_{-1} = 0
    dg = g0 * g0 + g1 * g1 + g2 * g2
    while not (k >= min_refit and (k >= max_refit or dg <= refit_thr)):
        pf = f
        p0 = g0
        p1 = g1
        p2 = g2
        sw = 0.0
        sf = 0.0
        sn0 = 0.0
        sn1 = 0.0
        sn2 = 0.0
        sgw0 = 0.0
        sgw1 = 0.0
        sgw2 = 0.0
        sgf0 = 0.0
        sgf1 = 0.0
        sgf2 = 0.0
        for i in range(nb):
            e = 0.0
            if inv_sn2 > 0.0:
                t0 = bn[i, 0] - p0
                t1 = bn[i, 1] - p1
                t2 = bn[i, 2] - p2
                e = (t0 * t0 + t1 * t1 + t2 * t2) * inv_sn2
            if inv_sr > 0.0:
                res = (bg[i] - pf) * inv_sr * bpx[i, 3]
                e += res * res
            a = math.exp(-e)
            w = a * bw[i]
            gw = a * bdw[i]
            gi = bg[i]
            sw += w
            sf += w * gi
            sn0 += w * bn[i, 0]
            sn1 += w * bn[i, 1]
            sn2 += w * bn[i, 2]
            gx = gw * bpx[i, 0]
            gy = gw * bpx[i, 1]
            gz = gw * bpx[i, 2]
            sgw0 += gx
            sgw1 += gy
            sgw2 += gz
            sgf0 += gx * gi
            sgf1 += gy * gi
            sgf2 += gz * gi
        if not sw > 0.0:
            out[4] = 0.0
            return
        inv = 1.0 / sw
        f = sf * inv
        g0 = (sgf0 - sgw0 * f + sn0) * inv
        g1 = (sgf1 - sgw1 * f + sn1) * inv
        g2 = (sgf2 - sgw2 * f + sn2) * inv
        k += 1
        t0 = g0 - p0
        t1 = g1 - p1
        t2 = g2 - p2
        dg = t0 * t0 + t1 * t1 + t2 * t2
    out[0] = f
    out[1] = g0
    out[2] = g1
    out[3] = g2
    out[4] = 1.0
    out[5] = k


@numba.njit(cache=True)
def _buffers(cap):
    """Scratch arrays of one thread for ``cap`` candidates: indices, weights, weight
    derivatives, offsets, (x - p, |x - p|^2) and normals."""
    return (np.empty(cap, np.int64), np.empty(cap), np.empty(cap), np.empty(cap), np.empty((cap, 4)),
            np.empty((cap, 3)))


@numba.njit(parallel=True, cache=True)
def _rimls_kernel(queries, qorder, lo, cell, dims, start, spts, snrm, sgat2, ssup2, sinv2, sinvs, kind, margin,
                  inv_sn2, inv_sr, refit_thr, min_refit, max_refit, max_iters, tol, step_rule, nblocks,
                  pos, fval, grad, status, iters):
    m = queries.shape[0]
    for b in numba.prange(nblocks):
        cap = 256
        cand, bw, bdw, bg, bpx, bn = _buffers(cap)
        out = np.zeros(6)
        for qq in range(b * m // nblocks, (b + 1) * m // nblocks):
            q = qorder[qq]
            s0 = queries[q, 0]
            s1 = queries[q, 1]
            s2 = queries[q, 2]
            x0 = s0
            x1 = s1
            x2 = s2
            c0 = x0
            c1 = x1
            c2 = x2
            nc = _gather(x0, x1, x2, lo, cell, dims, start, spts, sgat2, cand)
            if nc < 0:
                cap = 2 * (-nc)
                cand, bw, bdw, bg, bpx, bn = _buffers(cap)
                nc = _gather(x0, x1, x2, lo, cell, dims, start, spts, sgat2, cand)
            st = NOT_CONVERGED if max_iters > 0 else OK
            it = 0
            while True:
                out[4] = 0.0
                _evaluate(x0, x1, x2, cand, nc, spts, snrm, ssup2, sinv2, sinvs, kind, inv_sn2, inv_sr, refit_thr,
                          min_refit, max_refit, bw, bdw, bg, bpx, bn, out)
                if out[4] == 0.0:
                    st = UNDEFINED
                    x0 = s0
                    x1 = s1
                    x2 = s2
                    fval[q] = 0.0
                    grad[q, 0] = 0.0
                    grad[q, 1] = 0.0
                    grad[q, 2] = 0.0
                    break
                f = out[0]
                fval[q] = f
                grad[q, 0] = out[1]
                grad[q, 1] = out[2]
                grad[q, 2] = out[3]
                if it >= max_iters:
                    break
                if step_rule == 0:
                    sc = f
                    delta = abs(f) * math.sqrt(out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
                else:
                    gn = math.sqrt(out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
                    sc = f / gn if gn > 0.0 else 0.0
                    delta = abs(f)
                x0 -= sc * out[1]
                x1 -= sc * out[2]
                x2 -= sc * out[3]
                it += 1
                if delta <= tol:
                    st = OK
                    break
                if it >= max_iters:
                    break
                t0 = x0 - c0
                t1 = x1 - c1
                t2 = x2 - c2
                if t0 * t0 + t1 * t1 + t2 * t2 > margin * margin:
                    c0 = x0
                    c1 = x1
                    c2 = x2
                    nc = _gather(x0, x1, x2, lo, cell, dims, start, spts, sgat2, cand)
                    if nc < 0:
                        cap = 2 * (-nc)
                        cand, bw, bdw, bg, bpx, bn = _buffers(cap)
                        nc = _gather(x0, x1, x2, lo, cell, dims, start, spts, sgat2, cand)
            pos[q, 0] = x0
            pos[q, 1] = x1
            pos[q, 2] = x2
            status[q] = st
            iters[q] = it




def _query_order(q3: np.ndarray, grid: SampleGrid) -> np.ndarray:
    """Queries visited in cell order (neighbouring queries share cached samples)."""
    _, order = _counting_sort(q3, grid.lo, grid.cell, grid.dims)
    return order


def _run(queries: FloatArray, grid: SampleGrid, *, sigma_n: float, sigma_r: float, refit_threshold: float,
         min_refit: int, max_refit: int, max_iters: int, tol: float, step: int):
    q3 = _pad3(np.asarray(queries, np.float64))
    m = q3.shape[0]
    pos = np.empty((m, 3))
    fval = np.zeros(m)
    grad = np.zeros((m, 3))
    status = np.zeros(m, np.int8)
    iters = np.zeros(m, np.int32)
    if m:
        inv_sn2 = 0.0 if math.isinf(sigma_n) else 1.0 / sigma_n**2
        inv_sr = 0.0 if (sigma_r == 0 or math.isinf(sigma_r)) else 1.0 / sigma_r
        nblocks = max(1, min(m, 16 * numba.get_num_threads(), (m + 63) // 64))
        _rimls_kernel(q3, _query_order(q3, grid), grid.lo, grid.cell, grid.dims, grid.start, grid.points,
                      grid.normals, grid.gat2, grid.sup2, grid.inv2, grid.inv_scale, grid.kind, grid.margin,
                      inv_sn2, inv_sr,
                      float(refit_threshold), int(min_refit), int(max_refit), int(max_iters), float(tol),
                      int(step), nblocks, pos, fval, grad, status, iters)
    d = grid.dim
    return pos[:, :d].copy(), fval, grad[:, :d].copy(), status, iters


def rimls_eval(queries: FloatArray, grid: SampleGrid, *, sigma_n: float = 0.75, sigma_r: float = 0.0,
               refit_threshold: float = 1e-3, min_refit: int = 1, max_refit: int = 3
               ) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """RIMLS value and gradient at queries (no projection).

    Parameters
    ----------
    queries : (m, d) float64 ndarray
    grid : SampleGrid
        From :func:`prepare_samples`.
    sigma_n : float
        Width of the normal weight; ``inf`` drops it.
    sigma_r : float
        Width of the residual weight relative to each sample's scale; 0 or ``inf`` drops it.
    refit_threshold : float
        Refitting stops when ``|grad_k - grad_{k-1}|^2`` is at most this.
    min_refit, max_refit : int
        Bounds on the number of fits (the first, unweighted fit counts).

    Returns
    -------
    f : (m,) float64 ndarray
    grad : (m, d) float64 ndarray
    defined : (m,) bool ndarray
    """
    _, f, g, status, _ = _run(queries, grid, sigma_n=sigma_n, sigma_r=sigma_r, refit_threshold=refit_threshold,
                              min_refit=min_refit, max_refit=max_refit, max_iters=0, tol=0.0, step=0)
    return f, g, status != UNDEFINED


def rimls_project(queries: FloatArray, grid: SampleGrid, *, sigma_n: float = 0.75, sigma_r: float = 0.0,
                  refit_threshold: float = 1e-3, min_refit: int = 1, max_refit: int = 3, max_iters: int = 15,
                  tol: float = 0.0, step: int = STEP_GRADIENT):
    """Project queries onto the RIMLS surface.

    Parameters are those of :func:`rimls_eval`, and

    max_iters : int
        Projection steps at most (>= 1).
    tol : float
        Stop once a step is at most this long (0: always ``max_iters`` steps).
    step : int
        :data:`STEP_GRADIENT` (``x - f grad f``) or :data:`STEP_NORMALIZED`
        (``x - f grad f / |grad f|``).

    Returns
    -------
    positions : (m, d) float64 ndarray
        Projected points; undefined queries keep their input position.
    f : (m,) float64 ndarray
        f at the last evaluated position (before the last step).
    grad : (m, d) float64 ndarray
        grad f there.
    status : (m,) int8 ndarray
        :data:`OK` (converged), :data:`NOT_CONVERGED` (``max_iters`` reached; with
        ``tol = 0`` every defined query ends so) or :data:`UNDEFINED`.
    iterations : (m,) int32 ndarray
        Steps taken.
    """
    return _run(queries, grid, sigma_n=sigma_n, sigma_r=sigma_r, refit_threshold=refit_threshold,
                min_refit=min_refit, max_refit=max_refit, max_iters=max_iters, tol=tol, step=step)


# --- robust normal pre-filter ------------------------------------------------------------


@numba.njit(parallel=True, cache=True)
def _bilateral_kernel(lo, cell, dims, start, spts, sgat2, nin, inv_s2, inv_sn2, nblocks, nout):
    n = spts.shape[0]
    for b in numba.prange(nblocks):
        cand = np.empty(256, np.int64)
        for i in range(b * n // nblocks, (b + 1) * n // nblocks):
            x0 = spts[i, 0]
            x1 = spts[i, 1]
            x2 = spts[i, 2]
            nc = _gather(x0, x1, x2, lo, cell, dims, start, spts, sgat2, cand)
            if nc < 0:
                cand = np.empty(2 * (-nc), np.int64)
                nc = _gather(x0, x1, x2, lo, cell, dims, start, spts, sgat2, cand)
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            for c in range(nc):
                j = cand[c]
                d0 = spts[j, 0] - x0
                d1 = spts[j, 1] - x1
                d2 = spts[j, 2] - x2
                t0 = nin[j, 0] - nin[i, 0]
                t1 = nin[j, 1] - nin[i, 1]
                t2 = nin[j, 2] - nin[i, 2]
                w = math.exp(-(d0 * d0 + d1 * d1 + d2 * d2) * inv_s2 - (t0 * t0 + t1 * t1 + t2 * t2) * inv_sn2)
                a0 += w * nin[j, 0]
                a1 += w * nin[j, 1]
                a2 += w * nin[j, 2]
            norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
            if norm > 0.0:
                nout[i, 0] = a0 / norm
                nout[i, 1] = a1 / norm
                nout[i, 2] = a2 / norm
            else:
                nout[i, 0] = nin[i, 0]
                nout[i, 1] = nin[i, 1]
                nout[i, 2] = nin[i, 2]


def bilateral_normals(points: FloatArray, normals: FloatArray, *, sigma: float, sigma_n: float = 0.2,
                      iterations: int = 3, cutoff: float = 3.0) -> FloatArray:
    r"""Feature-preserving smoothing of sample normals (a bilateral filter on the point set).

    Each pass replaces every normal by the normalised average
    :math:`\sum_j e^{-|p_i - p_j|^2/\sigma^2} e^{-|n_i - n_j|^2/\sigma_n^2} n_j` over the
    samples within ``cutoff * sigma``: neighbours across a sharp edge (normals far
    apart) hardly count, so edges stay sharp while the noise averages out.

    Parameters
    ----------
    points, normals : (n, d) float64 ndarray
        Samples and unit normals, ``d`` = 2 or 3.
    sigma : float
        Spatial width.
    sigma_n : float, optional
        Width on the distance between unit normals (default 0.2, about 11°).
    iterations : int, optional
        Passes (default 3).
    cutoff : float, optional
        Spatial support in units of ``sigma`` (default 3).

    Returns
    -------
    (n, d) float64 ndarray
        Unit normals, in the input order.
    """
    n = points.shape[0]
    support = np.full(n, cutoff * sigma)
    grid = prepare_samples(points, normals, support, support, kind=GAUSSIAN, margin=0.0)
    cur = grid.normals.copy()
    nxt = np.empty_like(cur)
    nblocks = max(1, min(n, 16 * numba.get_num_threads()))
    for _ in range(int(iterations)):
        _bilateral_kernel(grid.lo, grid.cell, grid.dims, grid.start, grid.points, grid.gat2, cur,
                          1.0 / sigma**2, 1.0 / sigma_n**2, nblocks, nxt)
        cur, nxt = nxt, cur
    out = np.empty_like(cur)
    out[grid.order] = cur
    return np.ascontiguousarray(out[:, : points.shape[1]])
