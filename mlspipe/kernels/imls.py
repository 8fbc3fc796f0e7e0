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

__all__ = ["imls_csr", "imls_grid", "imls_project_cells"]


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


# --- projection onto the zero set: v <- v - f(v) grad f(v) ------------------------------

#: Largest r/sigma for which :func:`_expneg` is accurate to 1e-5 (relative): the
#: projection's kernels accept cutoffs up to this.
EXPNEG_MAX_CUTOFF = 6.0

# exp(-z) on [0, 36/64]: the degree-9 polynomial interpolating it at the Chebyshev nodes
# (computed in 40-digit arithmetic; error below 3e-15), then 36, 1/64 and 0, in double and in
# single precision: :func:`_expneg` computes in the precision of the constants it is given
_EXP_COEFFS = (0.9999999999999987, -0.9999999999995401, 0.499999999972985, -0.16666666605038913,
               0.0416666595170147, -0.008333285597061885, 0.0013886942682746904, -0.00019791906282923117,
               2.403721270939044e-05, -2.0838782607272764e-06, 36.0, 0.015625, 0.0)
_EXP64 = tuple(float(c) for c in _EXP_COEFFS)
_EXP32 = tuple(np.float32(c) for c in _EXP_COEFFS)
_F0 = np.float32(0.0)


@numba.njit(inline="always", fastmath=True, cache=True)
def _expneg(y, e):
    """exp(-y) for 0 <= y <= 36, branch-free and vectorisable, in the precision of ``e``
    (``_EXP64``: relative error below 1e-12, 4 lanes per AVX2 vector; ``_EXP32`` with a
    float32 y: below 1e-5, 8 lanes).

    exp(-y) = exp(-y/64)^64: a degree-9 polynomial at z = y/64 <= 0.5625 (the Chebyshev
    interpolant, error below 3e-15), then six squarings, which multiply the relative
    error by 64: in double 1.6e-13 at most, in single 9.5e-6 at most and 1.4e-6 median,
    measured over [0, 36] (5.2e-6 at most up to cut-off 3, y <= 9). numba has no vectorised
    exp here (no SVML), and this is several times faster than ``math.exp`` in the loops.
    """
    z = min(y, e[10]) * e[11]
    p = e[0] + z * (e[1] + z * (e[2] + z * (e[3] + z * (e[4] + z * (e[5] + z * (e[6] + z * (e[7] + z * (
        e[8] + z * e[9]))))))))
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p * p


@numba.njit(inline="always", fastmath=True, cache=True)
def _sphere_step(s0, sg, snx, sny, snz, stx, sty, stz, srr, spherical, inv_s2):
    r"""The APSS step: fit an algebraic sphere at x, return the move of x onto it.

    From the weighted sums over the samples with :math:`t_i = x - p_i` (the IMLS step's
    :math:`\sum\phi`, :math:`\sum\phi\, n\cdot t`, :math:`\sum\phi n`,
    :math:`\sum\phi t`, and :math:`\sum\phi |t|^2`), in coordinates centred on x, the
    sphere :math:`u_0 + u\cdot y + u_4 |y|^2 = 0` whose gradient best matches the normals
    (Guennebaud and Gross 2007, ``docs/derivations.md`` §5), ``u4`` scaled by
    ``spherical``; then the closest point of that sphere (or plane) to the origin.
    Returns ``(ok, dx, dy, dz)``; ok is False where the fit is undefined (normals that
    cancel out, or x at the centre of the fitted sphere).
    """
    inv = 1.0 / s0
    bx = -stx * inv  # weighted mean of p - x
    by = -sty * inv
    bz = -stz * inv
    nx = snx * inv  # weighted mean normal
    ny = sny * inv
    nz = snz * inv
    pp = srr * inv  # weighted mean of |p - x|^2
    den = pp - (bx * bx + by * by + bz * bz)
    num = -sg * inv - (bx * nx + by * ny + bz * nz)
    # den is the weighted variance of the positions: 0 only for a single point (a plane then)
    u4 = 0.5 * spherical * num / den if den > 1e-12 * pp else 0.0
    ux = nx - 2.0 * u4 * bx
    uy = ny - 2.0 * u4 * by
    uz = nz - 2.0 * u4 * bz
    u0 = -(ux * bx + uy * by + uz * bz) - u4 * pp
    uu = ux * ux + uy * uy + uz * uz
    if not uu > 0.0:
        return False, 0.0, 0.0, 0.0
    # a sphere while its centre stays within 5e8 sigma, else the plane u0 + u.y = 0
    if abs(u4) > 1e-9 * math.sqrt(uu * inv_s2):
        cx = -0.5 * ux / u4
        cy = -0.5 * uy / u4
        cz = -0.5 * uz / u4
        c2 = cx * cx + cy * cy + cz * cz
        k = u0 / u4  # |c|^2 - r^2
        r2 = c2 - k  # the weighted mean of |p - c|^2: negative only by rounding
        if r2 > 0.0:
            if not c2 > 0.0:
                return False, 0.0, 0.0, 0.0  # x at the centre: every sphere point is closest
            # the origin's closest sphere point c (1 - r/|c|), with 1 - r/|c| written
            # without cancellation for large, flat spheres
            s = k / (c2 + math.sqrt(c2 * r2))
            return True, cx * s, cy * s, cz * s
    t = -u0 / uu
    return True, t * ux, t * uy, t * uz


@numba.njit(inline="always", cache=True)
def _scan_limit2(x, y, z, ox, oy, oz, reach, slack):
    """(reach + |x - o|)^2, a little enlarged: no sample within reach of x is farther from o."""
    return (reach + math.sqrt((x - ox) ** 2 + (y - oy) ** 2 + (z - oz) ** 2)) ** 2 * slack


@numba.njit(inline="always", cache=True)
def _shell_of(d2, inv_shell, nshell):
    """The shell (of ``nshell`` equal widths in squared distance) that holds squared distance d2."""
    return min(int(d2 * inv_shell), nshell - 1)


#: Largest margin of the projection, in units of sigma (its lists' offsets are float32)
_MAX_MARGIN = 1000.0

#: Local lists are padded to a multiple of this (the float32 lanes of an AVX2 vector)
_LANES = 8


@numba.njit(inline="always", cache=True)
def _pad_list(m, lpx, lpy, lpz, lnx, lny, lnz, pad):
    """Pad a local list of m entries to a multiple of ``_LANES`` with samples at offset
    (pad, 0, 0) and normal 0, beyond the cut-off (weight 0, every term 0); returns the
    padded length. The sums' loop then has no scalar remainder: with float32 lists that
    remainder (3.5 entries per query on average) cost about as much as 4 of the ~18 vector
    iterations."""
    mp = -(-m // _LANES) * _LANES
    for t in range(m, mp):
        lpx[t] = pad
        lpy[t] = 0.0
        lpz[t] = 0.0
        lnx[t] = 0.0
        lny[t] = 0.0
        lnz[t] = 0.0
    return mp


@numba.njit(inline="always", fastmath=True, cache=True)
def _compact(x, y, z, nscan, cpx, cpy, cpz, cnx, cny, cnz, reach2, lpx, lpy, lpz, lnx, lny, lnz, kept, inv_s, pad):
    """Copy the first ``nscan`` candidates that lie within sqrt(reach2) of (x, y, z) to the
    front of the ``l*`` arrays, in their order, as float32: positions as offsets
    (p - (x, y, z)) / sigma (``inv_s`` = 1 / sigma), and normals; then pad the list
    (:func:`_pad_list`) and return its padded length. Four loops, none with a branch (a
    branch here mispredicts half the time): the distance test of every candidate (in
    double precision), a vectorisable loop, into ``kept``; the kept candidates' places,
    compacted in ``kept`` itself (place m <= j is written after flag j is read); then their
    positions, then their normals (a copy of six arrays in one loop took 1.3-1.4x as long
    as these two, stand-alone).
    """
    for j in range(nscan):
        tx = x - cpx[j]
        ty = y - cpy[j]
        tz = z - cpz[j]
        kept[j] = np.int64(tx * tx + ty * ty + tz * tz < reach2)
    m = 0
    for j in range(nscan):
        inside = kept[j]
        kept[m] = j
        m += inside
    for t in range(m):
        j = kept[t]
        lpx[t] = np.float32((cpx[j] - x) * inv_s)
        lpy[t] = np.float32((cpy[j] - y) * inv_s)
        lpz[t] = np.float32((cpz[j] - z) * inv_s)
    for t in range(m):
        j = kept[t]
        lnx[t] = np.float32(cnx[j])
        lny[t] = np.float32(cny[j])
        lnz[t] = np.float32(cnz[j])
    return _pad_list(m, lpx, lpy, lpz, lnx, lny, lnz, pad)


@numba.njit(inline="always", fastmath=True, cache=True)
def _compact_indexed(x, y, z, idx, points, normals, reach2, lpx, lpy, lpz, lnx, lny, lnz, inv_s, pad):
    """:func:`_compact` over the samples ``idx`` of ``points`` and ``normals``."""
    m = 0
    for i in idx:
        tx = x - points[i, 0]
        ty = y - points[i, 1]
        tz = z - points[i, 2]
        lpx[m] = np.float32((points[i, 0] - x) * inv_s)
        lpy[m] = np.float32((points[i, 1] - y) * inv_s)
        lpz[m] = np.float32((points[i, 2] - z) * inv_s)
        lnx[m] = np.float32(normals[i, 0])
        lny[m] = np.float32(normals[i, 1])
        lnz[m] = np.float32(normals[i, 2])
        m += np.int64(tx * tx + ty * ty + tz * tz < reach2)
    return _pad_list(m, lpx, lpy, lpz, lnx, lny, lnz, pad)


@numba.njit(inline="always", fastmath=True, cache=True)
def _weighted_pair(x, y, z, px, py, pz, nx, ny, nz, cut2, e):
    """One sample's terms, in units of sigma: t = x - p, |t|^2, its weight w = exp(-|t|^2)
    (0 from the cut-off |t|^2 >= cut2 on) and w n.t, in the precision of ``e``."""
    tx = x - px
    ty = y - py
    tz = z - pz
    r2 = tx * tx + ty * ty + tz * tz
    w = _expneg(r2, e)
    w = w if r2 < cut2 else e[12]
    return tx, ty, tz, r2, w, w * (nx * tx + ny * ty + nz * tz)


@numba.njit(inline="always", fastmath=True, cache=True)
def _add_moments(s, w, wg, nx, ny, nz, tx, ty, tz):
    """The eight sums both steps share, (sum w, sum w g, sum w n, sum w t), plus one sample's terms."""
    return (s[0] + w, s[1] + wg, s[2] + w * nx, s[3] + w * ny, s[4] + w * nz, s[5] + w * tx, s[6] + w * ty,
            s[7] + w * tz)


@numba.njit(inline="always", fastmath=True, cache=True)
def _imls_sums(x, y, z, m, lpx, lpy, lpz, lnx, lny, lnz, cut2):
    """The IMLS step's Gaussian-weighted sums over the local list, in units of sigma, with
    t = x - p_j and h = n_j . t - c: sum w, w h, w n, w t and w h t, returned as float64
    with c, the first sample's n . t (m >= 1).

    x and the list's positions are offsets from the point the list was made at, divided by
    sigma (float32: 7 significant digits whatever the coordinates' origin and scale, and
    no overflow or underflow), and the sums run in single precision: one branch-free loop,
    8 pairs per AVX2 vector (0.8x of the whole projection's time). The gradient needs
    sum w (g - f) t = sum w h t - (f - c) sum w t: with g itself (every g close to f far from
    the surface) that difference cancelled, and one step from 2.5 sigma off was 1e-5 sigma
    off the double-precision one; centred on c, only the spread of g around it is summed."""
    c = lnx[0] * (x - lpx[0]) + lny[0] * (y - lpy[0]) + lnz[0] * (z - lpz[0])
    s = (_F0, _F0, _F0, _F0, _F0, _F0, _F0, _F0)
    shx = _F0
    shy = _F0
    shz = _F0
    for j in range(m):
        tx, ty, tz, r2, w, wg = _weighted_pair(x, y, z, lpx[j], lpy[j], lpz[j], lnx[j], lny[j], lnz[j], cut2, _EXP32)
        wh = wg - w * c
        s = _add_moments(s, w, wh, lnx[j], lny[j], lnz[j], tx, ty, tz)
        shx += wh * tx
        shy += wh * ty
        shz += wh * tz
    f = np.float64  # numba's float() of a float32 stays float32
    return (f(c), f(s[0]), f(s[1]), f(s[2]), f(s[3]), f(s[4]), f(s[5]), f(s[6]), f(s[7]), f(shx), f(shy),
            f(shz))


@numba.njit(inline="always", fastmath=True, cache=True)
def _sphere_sums(x, y, z, m, lpx, lpy, lpz, lnx, lny, lnz, cut2):
    """The APSS step's sums (:func:`_imls_sums`' first eight and w |t|^2 instead of w g t),
    in double precision from the same float32 offsets: the sphere fit needs the weighted
    variance of the positions, pp - |b|^2, which cancels in single precision when the
    samples in reach are bunched far from x (0.1-0.7 sigma errors, found in review)."""
    s = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    srr = 0.0
    for j in range(m):
        nx = np.float64(lnx[j])
        ny = np.float64(lny[j])
        nz = np.float64(lnz[j])
        px = np.float64(lpx[j])  # numba's float() of a float32 stays float32
        py = np.float64(lpy[j])
        pz = np.float64(lpz[j])
        tx, ty, tz, r2, w, wg = _weighted_pair(x, y, z, px, py, pz, nx, ny, nz, cut2, _EXP64)
        s = _add_moments(s, w, wg, nx, ny, nz, tx, ty, tz)
        srr += w * r2
    return s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], srr


@numba.njit(inline="always", cache=True)
def _empty6(n, dtype):
    """Six arrays of length n: positions and normals, one array per coordinate (float64 for
    a cell's candidates, float32 for a local list's offsets and normals)."""
    return (np.empty(n, dtype), np.empty(n, dtype), np.empty(n, dtype), np.empty(n, dtype), np.empty(n, dtype),
            np.empty(n, dtype))


@numba.njit(parallel=True, cache=True, fastmath=True)
def _imls_project_cells_kernel(queries, points, normals, order, cell_ptr, groups, cand_ptr, cand_idx, centres,
                               nshell, sigma, cutoff, margin, iters, out, done, status, sphere, spherical,
                               list_centres, list_radius, relisted):
    """Project the queries of each cell, all steps at once, on the cell's candidates (3D).

    Each step is the IMLS step ``x - f grad f`` or, with ``sphere``, the projection onto
    the algebraic sphere fitted at x (APSS, :func:`_sphere_step`; ``spherical`` scales its
    curvature: 1 a sphere fit, 0 a plane fit). Both come from the same weighted sums.

    Cell ``c`` takes candidate list ``groups[c]``. With ``nshell > 0`` it keeps only
    those that can be within reach (``cutoff * sigma + margin``) of one of its queries,
    sorted into ``nshell`` shells of equal width in squared distance to ``centres[c]``;
    a query at distance delta from the centre then compacts only the shells that can
    hold a sample within reach of it (triangle inequality: d <= reach + delta).

    With ``list_radius > 0`` (list ``g`` holds every sample within ``list_radius`` of
    ``list_centres[g]``), a query that moves farther than ``margin`` from where its local
    list was made, with steps left, makes a new local list (counted in ``relisted``): from
    the cell's shells while they hold every sample within reach of it (it is no farther
    from the centre than the cell's farthest query was, and list ``g`` reaches that far
    around the centre), else from the whole list ``g`` while that does. Without it the
    lists are only known to hold the samples within reach of the starting points.

    ``status``: 0 finished, 1 undefined at some step (kept where it was then),
    2 moved beyond what its candidate list covers with steps left (needs a new search).
    The loops are branch-free so that LLVM vectorises them (fastmath allows the
    reordered sums; all values are finite).
    """
    ncell = cell_ptr.size - 1
    reach = cutoff * sigma + margin
    reach2 = reach * reach
    margin2 = margin * margin
    # the local lists hold offsets in units of sigma (float32: no overflow or underflow at any
    # scale): the sums' kernel is exp(-r^2) cut at r^2 < cutoff^2, and each step is computed in
    # those units, its displacement scaled back by sigma
    inv_s = 1.0 / sigma
    cut2 = np.float32(cutoff * cutoff)
    cut64 = np.float64(cut2)  # the same cut-off in both precisions (numba's float() keeps float32)
    pad = np.float32(4.0 * reach * inv_s)  # a list's padding: |x - p| >= 4 reach - margin, beyond the cut-off
    slack = 1.0 + 1e-9
    for c in numba.prange(ncell):
        g = groups[c]
        c0 = cand_ptr[g]
        ncand = cand_ptr[g + 1] - c0
        ns = max(nshell, 1)
        shell = np.zeros(ncand, np.int64)
        shell_end = np.zeros(ns + 2, np.int64)  # the last slot counts the dropped ones
        inv_shell = 0.0
        ox = 0.0
        oy = 0.0
        oz = 0.0
        big2 = 0.0
        if nshell > 0:
            ox = centres[c, 0]
            oy = centres[c, 1]
            oz = centres[c, 2]
            dmax2 = 0.0
            for k in range(cell_ptr[c], cell_ptr[c + 1]):
                q = order[k]
                dmax2 = max(dmax2, (queries[q, 0] - ox) ** 2 + (queries[q, 1] - oy) ** 2 + (queries[q, 2] - oz) ** 2)
            big2 = (reach + math.sqrt(dmax2)) ** 2 * slack
            inv_shell = nshell / big2
            for j in range(ncand):
                i = cand_idx[c0 + j]
                d2 = (points[i, 0] - ox) ** 2 + (points[i, 1] - oy) ** 2 + (points[i, 2] - oz) ** 2
                s = nshell if d2 > big2 else _shell_of(d2, inv_shell, nshell)
                shell[j] = s
                shell_end[s + 1] += 1
        else:
            shell_end[1] = ncand
        for s in range(ns):
            shell_end[s + 1] += shell_end[s]
        nc = shell_end[ns]
        slot = shell_end[:ns].copy()
        # the cell's candidates, contiguous and by shell; then, per query, those within reach
        cpx, cpy, cpz, cnx, cny, cnz = _empty6(nc, np.float64)
        for j in range(ncand):
            s = shell[j]
            if s >= ns:
                continue
            i = cand_idx[c0 + j]
            k = slot[s]
            slot[s] = k + 1
            cpx[k] = points[i, 0]
            cpy[k] = points[i, 1]
            cpz[k] = points[i, 2]
            cnx[k] = normals[i, 0]
            cny[k] = normals[i, 1]
            cnz[k] = normals[i, 2]
        nl = ncand if list_radius > 0.0 else nc  # a new local list may take any of the candidates
        lpx, lpy, lpz, lnx, lny, lnz = _empty6(nl + _LANES, np.float32)  # offsets from where the list was made
        kept = np.empty(nc, np.int64)  # _compact's scratch: the kept candidates' places
        bx = list_centres[g, 0]
        by = list_centres[g, 1]
        bz = list_centres[g, 2]
        # the cell's shells hold every sample within sqrt(big2) of its centre only if list g
        # holds every sample that near (it does around the starting points, by contract)
        shells_cover = (nshell > 0 and list_radius > 0.0 and math.sqrt(big2 / slack)
                        + math.sqrt((ox - bx) ** 2 + (oy - by) ** 2 + (oz - bz) ** 2) <= list_radius)
        for k in range(cell_ptr[c], cell_ptr[c + 1]):
            q = order[k]
            x0 = queries[q, 0]
            y0 = queries[q, 1]
            z0 = queries[q, 2]
            nscan = nc
            if nshell > 0:
                nscan = shell_end[_shell_of(_scan_limit2(x0, y0, z0, ox, oy, oz, reach, slack), inv_shell, nshell) + 1]
            m = _compact(x0, y0, z0, nscan, cpx, cpy, cpz, cnx, cny, cnz, reach2, lpx, lpy, lpz, lnx, lny, lnz,
                         kept, inv_s, pad)
            x = x0
            y = y0
            z = z0
            st_q = 0
            it = 0
            nrel = 0
            while it < iters[q]:
                # the local list holds every sample within reach of x only while |x - x0| <= margin
                if (x - x0) ** 2 + (y - y0) ** 2 + (z - z0) ** 2 > margin2:
                    # a new one around x, from the cell's shells while they hold every sample
                    # within reach of x, else from the whole candidate list while that does
                    lim2 = _scan_limit2(x, y, z, ox, oy, oz, reach, slack)
                    if shells_cover and lim2 <= big2:
                        nscan = shell_end[_shell_of(lim2, inv_shell, nshell) + 1]
                        m = _compact(x, y, z, nscan, cpx, cpy, cpz, cnx, cny, cnz, reach2, lpx, lpy, lpz, lnx, lny,
                                     lnz, kept, inv_s, pad)
                    elif math.sqrt((x - bx) ** 2 + (y - by) ** 2 + (z - bz) ** 2) + reach <= list_radius:
                        if nshell == 0:  # the cell's arrays hold the whole list
                            m = _compact(x, y, z, nc, cpx, cpy, cpz, cnx, cny, cnz, reach2, lpx, lpy, lpz, lnx, lny,
                                         lnz, kept, inv_s, pad)
                        else:
                            m = _compact_indexed(x, y, z, cand_idx[c0:c0 + ncand], points, normals, reach2, lpx,
                                                 lpy, lpz, lnx, lny, lnz, inv_s, pad)
                    else:
                        st_q = 2
                        break
                    x0 = x
                    y0 = y
                    z0 = z
                    nrel += 1
                # the step in units of sigma (1 / sigma^2 = 1 there), its displacement scaled back
                dx0 = np.float32((x - x0) * inv_s)
                dy0 = np.float32((y - y0) * inv_s)
                dz0 = np.float32((z - z0) * inv_s)
                if sphere:
                    s0, sg, snx, sny, snz, stx, sty, stz, srr = _sphere_sums(
                        np.float64(dx0), np.float64(dy0), np.float64(dz0), m, lpx, lpy, lpz, lnx, lny, lnz, cut64)
                    if not s0 > 0.0:
                        st_q = 1
                        break
                    ok, dx, dy, dz = _sphere_step(s0, sg, snx, sny, snz, stx, sty, stz, srr, spherical, 1.0)
                    if not ok:
                        st_q = 1
                        break
                    x += sigma * dx
                    y += sigma * dy
                    z += sigma * dz
                else:
                    if m == 0:
                        st_q = 1
                        break
                    gref, s0, sh, snx, sny, snz, stx, sty, stz, shx, shy, shz = _imls_sums(
                        dx0, dy0, dz0, m, lpx, lpy, lpz, lnx, lny, lnz, cut2)
                    if not s0 > 0.0:
                        st_q = 1
                        break
                    fc = sh / s0  # f - gref
                    f = gref + fc
                    gx = (snx - 2.0 * (shx - fc * stx)) / s0
                    gy = (sny - 2.0 * (shy - fc * sty)) / s0
                    gz = (snz - 2.0 * (shz - fc * stz)) / s0
                    x -= sigma * f * gx
                    y -= sigma * f * gy
                    z -= sigma * f * gz
                it += 1
            out[q, 0] = x
            out[q, 1] = y
            out[q, 2] = z
            done[q] = it
            status[q] = st_q
            relisted[q] = nrel


def _pad_z(a):
    a = np.asarray(a, np.float64)
    return np.ascontiguousarray(np.c_[a, np.zeros(a.shape[0])])


def check_projection_scales(sigma: float, margin: float) -> None:
    """Raise ValueError unless :func:`imls_project_cells` can work at this sigma and margin:
    sigma in (1e-150, 1e150), so that sigma^2 and 1 / sigma^2 are finite and nonzero, and
    0 < margin <= ``_MAX_MARGIN`` sigma (its local lists hold float32 offsets in units of sigma)."""
    if not 1e-150 < sigma < 1e150:
        raise ValueError(f"sigma must be in (1e-150, 1e150) for the projection, got {sigma}")
    if not 0.0 < margin <= _MAX_MARGIN * sigma:
        raise ValueError(f"margin must be at most {_MAX_MARGIN:g} sigma ({_MAX_MARGIN * sigma:g}) and positive "
                         f"for the projection, got {margin}")


def imls_project_cells(queries: FloatArray, points: FloatArray, normals: FloatArray, order: IntArray,
                       cell_ptr: IntArray, cand_ptr: IntArray, cand_idx: IntArray, *, sigma: float,
                       cutoff: float, margin: float, iterations, out: FloatArray | None = None,
                       groups: IntArray | None = None, centres: FloatArray | None = None,
                       shells: int = 16, sphere: bool = False, spherical: float = 1.0,
                       done: IntArray | None = None, status: np.ndarray | None = None,
                       list_centres: FloatArray | None = None, list_radius: float = 0.0,
                       relisted: IntArray | None = None) -> tuple[FloatArray, IntArray, np.ndarray]:
    r"""Project queries onto the IMLS zero set (or the APSS surface), several steps per query in one call.

    Each step is :math:`x \leftarrow x - f(x)\,\nabla f(x)` with f, grad f of
    :func:`imls_csr` (the same cut-off test, on single-precision distances, computed in
    one fused pass per step:
    :math:`\sum\phi`, :math:`\sum\phi g`, :math:`\sum\phi n`,
    :math:`\sum\phi t` and :math:`\sum\phi t g` with :math:`t = x - p_i`).

    Queries are grouped in cells that share one candidate list: the queries of
    cell ``c`` are ``order[cell_ptr[c]:cell_ptr[c + 1]]`` and its candidates are
    ``cand_idx[cand_ptr[g]:cand_ptr[g + 1]]`` with ``g = groups[c]`` (default
    ``g = c``), which must contain every sample within ``cutoff * sigma + margin``
    of each of its queries' starting points. Several cells may share a list (a
    list searched around a block of cells); given ``centres``, each cell keeps only
    the candidates that can be within reach of its queries, sorted into ``shells``
    shells by distance to its centre, and each query compacts only the shells that
    can hold a sample within reach of it (the others are farther by the triangle
    inequality): the same result, fewer candidates touched.
    A query that moves farther than ``margin`` from its start while steps remain
    stops there with status 2 (the caller searches again from there), unless
    ``list_centres`` and ``list_radius`` say that its candidate list still holds every
    sample within reach of it: it then makes a new local list from the cell's shells or
    from that whole list and goes on (counted in ``relisted``).

    With ``sphere`` each step instead moves x onto the algebraic sphere fitted at x
    to the samples within the cut-off, with the same Gaussian weights (APSS,
    :func:`_sphere_step`); the sums are the same, plus :math:`\sum\phi |t|^2`.

    The IMLS sums are single precision (:func:`_imls_sums`), the APSS sums double
    (:func:`_sphere_sums`), both over float32 offsets in units of sigma: near the surface
    positions within about 1e-7 sigma of a double-precision evaluation
    (:meth:`mlspipe.mls.IMLSSurface.project` gives the bounds).

    Parameters
    ----------
    queries : (m, d) float64 ndarray
        Starting points.
    points, normals : (n, d) float64 ndarray
        Samples and unit normals defining f.
    order, cell_ptr, cand_ptr, cand_idx : int64 ndarrays
        The cells, as above. Queries not listed in ``order`` are left untouched.
    sigma, cutoff : float
        Kernel width and support in units of sigma (``cutoff`` at most
        ``EXPNEG_MAX_CUTOFF`` = 6, the range of the kernel's exp).
    margin : float
        How far a query may move before its candidate list is no longer valid.
    iterations : int or (m,) int array
        Steps per query.
    out : (m, d) float64 ndarray, optional
        Output positions (default: a copy of ``queries``).
    groups : (ncell,) int64 ndarray, optional
        Candidate list of each cell (default: its own, ``arange(ncell)``).
    centres : (ncell, d) float64 ndarray, optional
        A point in each cell (its centre) to sort its candidates by distance from.
    shells : int
        Number of distance shells with ``centres`` (default 16).
    sphere : bool
        APSS steps (algebraic sphere fit) instead of IMLS steps (default False).
    spherical : float
        With ``sphere``: factor on the fitted curvature (1 a sphere fit, default;
        0 a plane fit through the weighted mean with the weighted mean normal).
    done, status : (m,) int64 and int8 ndarrays, optional
        Output arrays for the two counts below (default: new zero arrays); only the
        queries listed in ``order`` are written, so one pair serves several calls.
    list_centres : (nlist, d) float64 ndarray, optional
        With ``list_radius > 0``: candidate list ``g`` holds every sample within
        ``list_radius`` of ``list_centres[g]`` (a radius search around it).
    list_radius : float
        See ``list_centres`` (default 0: a query that leaves its margin stops with status 2).
    relisted : (m,) int64 ndarray, optional
        Output: how often each listed query made a new local list from its candidate list.

    Returns
    -------
    out : (m, d) float64 ndarray
        Positions after the steps made.
    done : (m,) int64 ndarray
        Steps made per query.
    status : (m,) int8 ndarray
        0 all steps made; 1 stopped where the step was undefined (no sample within
        the cut-off, or with ``sphere`` no sphere fit: the query stays where it was);
        2 moved beyond ``margin``.
    """
    if not 0.0 < cutoff <= EXPNEG_MAX_CUTOFF:
        raise ValueError(f"cutoff must be in (0, {EXPNEG_MAX_CUTOFF:g}] for the projection (its exp), got {cutoff}")
    check_projection_scales(sigma, margin)
    q = np.ascontiguousarray(queries, np.float64)
    m, d = q.shape
    if d == 2:  # the 3D kernel with z = 0 everywhere is exactly the 2D computation
        o3, dn, st = imls_project_cells(_pad_z(q), _pad_z(points), _pad_z(normals), order, cell_ptr, cand_ptr,
                                        cand_idx, sigma=sigma, cutoff=cutoff, margin=margin,
                                        iterations=iterations, out=None if out is None else _pad_z(out),
                                        groups=groups, centres=None if centres is None else _pad_z(centres),
                                        shells=shells, sphere=sphere, spherical=spherical, done=done,
                                        status=status,
                                        list_centres=None if list_centres is None else _pad_z(list_centres),
                                        list_radius=list_radius, relisted=relisted)
        if out is None:
            out = o3[:, :2].copy()
        else:
            out[:] = o3[:, :2]
        return out, dn, st
    iters = np.asarray(iterations, np.int64)
    iters = np.full(m, iters) if iters.ndim == 0 else np.ascontiguousarray(iters)
    if iters.shape != (m,):
        raise ValueError(f"iterations must be an int or ({m},) ints, got shape {iters.shape}")
    if out is None:
        out = q.copy()
    done = np.zeros(m, np.int64) if done is None else done
    status = np.zeros(m, np.int8) if status is None else status
    if done.shape != (m,) or done.dtype != np.int64 or status.shape != (m,) or status.dtype != np.int8:
        raise ValueError(f"done and status must be ({m},) int64 and int8 arrays")
    ncell = len(cell_ptr) - 1
    groups = np.arange(ncell) if groups is None else np.ascontiguousarray(groups, np.int64)
    if groups.shape != (ncell,) or (ncell and (groups.min() < 0 or groups.max() >= len(cand_ptr) - 1)):
        raise ValueError(f"groups must be ({ncell},) indices of the {len(cand_ptr) - 1} candidate lists")
    list_radius = float(list_radius)
    if list_radius > 0.0:
        list_centres = np.ascontiguousarray(list_centres, np.float64)
        if list_centres.shape != (len(cand_ptr) - 1, 3):
            raise ValueError(f"list_centres must be ({len(cand_ptr) - 1}, {d}), got {list_centres.shape}")
    else:
        list_radius, list_centres = 0.0, np.zeros((len(cand_ptr) - 1, 3))
    relisted = np.zeros(m, np.int64) if relisted is None else relisted
    if relisted.shape != (m,) or relisted.dtype != np.int64:
        raise ValueError(f"relisted must be an ({m},) int64 array")
    if centres is None:
        nshell, centres = 0, np.zeros((1, 3))
    else:
        centres = np.ascontiguousarray(centres, np.float64)
        if centres.shape != (ncell, 3):
            raise ValueError(f"centres must be ({ncell}, {d}), got {centres.shape}")
        nshell = int(shells)
        if nshell < 1:
            raise ValueError(f"shells must be >= 1, got {shells}")
    _imls_project_cells_kernel(q, np.ascontiguousarray(points, np.float64), np.ascontiguousarray(normals, np.float64),
                               np.ascontiguousarray(order, np.int64), np.ascontiguousarray(cell_ptr, np.int64),
                               groups, np.ascontiguousarray(cand_ptr, np.int64),
                               np.ascontiguousarray(cand_idx, np.int64), centres, nshell,
                               float(sigma), float(cutoff), float(margin), iters, out, done, status,
                               bool(sphere), float(spherical), list_centres, list_radius, relisted)
    return out, done, status
