r"""A uniform cell grid over 3D points, built and searched in numba.

The RIMLS kernels need, per query and per projection step, the samples whose own
support ball contains the query. Open3D's KD-tree costs 60-200 ns per neighbour
pair here, more than the whole RIMLS evaluation; a counting-sorted uniform grid
with the cell size of the largest search radius answers the same question with a
scan of 3 x 3 x 3 cells, a few ns per candidate, inside the compiled loops.

A grid is the tuple ``(lo, cell, dims, start, order)``:

``lo`` (3,) float64
    Corner of cell (0, 0, 0).
``cell`` float
    Edge length of the cubic cells.
``dims`` (3,) int64
    Number of cells along each axis.
``start`` (ncells + 1,) int64
    Points of linear cell ``c = i + dims[0] * (j + dims[1] * k)`` are
    ``order[start[c]:start[c + 1]]``.
``order`` (n,) int64
    Point indices sorted by cell.

2D points are handled by the callers with a zero third coordinate (one layer of
cells in z).

:func:`block_cells` groups the *queries* of the IMLS/APSS projection the same way
(cells, and blocks of cells that Open3D's KD-tree is searched around once); it returns
tables of the occupied cells only.
"""

from __future__ import annotations

import numba
import numpy as np

from .._typing import FloatArray

__all__ = ["build_grid", "block_cells", "knn_sqdist", "knn_cell_size"]

# Dense cell tables are capped at this many cells per point (plus a floor): beyond
# that the cell is enlarged, which only adds candidates, never loses neighbours.
_CELLS_PER_POINT = 8
_MIN_CELLS = 1 << 16


@numba.njit(cache=True)
def _cell_coord(x, lo, cell, dim):
    """Integer cell coordinate of ``x`` along one axis, clamped to [-1, dim]."""
    t = (x - lo) / cell
    if t < 0.0:
        return -1
    if t >= dim:
        return dim
    return int(t)


@numba.njit(cache=True)
def _bounds(points):
    """Per-axis minimum and maximum (numpy's ``min(axis=0)`` of an (n, 3) array is strided and slow)."""
    n, d = points.shape
    lo = points[0].copy()
    hi = points[0].copy()
    for p in range(1, n):
        for a in range(d):
            x = points[p, a]
            lo[a] = min(lo[a], x)
            hi[a] = max(hi[a], x)
    return lo, hi


@numba.njit(cache=True)
def _counting_order(key, nkeys):
    """Counting sort of integer keys in [0, nkeys), stable: ``(start, order)``, with the
    points of key c at ``order[start[c]:start[c + 1]]``."""
    start = np.zeros(nkeys + 1, np.int64)
    for k in key:
        start[k + 1] += 1
    for c in range(nkeys):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(key.size, np.int64)
    for p in range(key.size):
        k = key[p]
        order[fill[k]] = p
        fill[k] += 1
    return start, order


@numba.njit(cache=True)
def _counting_sort(points, lo, cell, dims):
    n = points.shape[0]
    cid = np.empty(n, np.int64)
    for p in range(n):
        i = min(max(_cell_coord(points[p, 0], lo[0], cell, dims[0]), 0), dims[0] - 1)
        j = min(max(_cell_coord(points[p, 1], lo[1], cell, dims[1]), 0), dims[1] - 1)
        k = min(max(_cell_coord(points[p, 2], lo[2], cell, dims[2]), 0), dims[2] - 1)
        cid[p] = i + dims[0] * (j + dims[1] * k)
    return _counting_order(cid, dims[0] * dims[1] * dims[2])


def build_grid(points: FloatArray, cell: float):
    """Counting-sort ``points`` (n, 3) into cubic cells of edge ``cell`` (or larger).

    Returns
    -------
    lo, cell, dims, start, order
        See the module docstring. ``cell`` may come back larger than asked when
        the dense table would exceed ``8 n`` cells.
    """
    points = np.ascontiguousarray(points, np.float64)
    n = points.shape[0]
    lo, hi = _bounds(points)
    span = hi - lo
    cell = float(cell)
    if not (np.isfinite(cell) and cell > 0):
        raise ValueError(f"cell must be a finite number > 0, got {cell!r}")
    cap = max(_CELLS_PER_POINT * n, _MIN_CELLS)
    while True:
        dims = np.floor(span / cell).astype(np.int64) + 1
        if int(np.prod(dims)) <= cap:
            break
        cell *= 1.25 * (float(np.prod(dims)) / cap) ** (1.0 / 3.0)
    start, order = _counting_sort(points, lo, cell, dims)
    return lo, cell, dims, start, order


@numba.njit(cache=True)
def _block_keys(points, lo, size, shift, span):
    """Sort key of each (3D) point: its block of 2^shift cells a side in row-major order, then its cell in it."""
    n = points.shape[0]
    mask = (1 << shift) - 1
    key = np.empty(n, np.int64)
    for p in range(n):
        b = 0
        c = 0
        for a in range(3):
            t = np.int64((points[p, a] - lo[a]) / size)  # floor: lo is the minimum
            b = b * span[a] + (t >> shift)
            c = (c << shift) | (t & mask)
        key[p] = (b << (3 * shift)) | c
    return key


@numba.njit(cache=True)
def _block_tables(points, order, key, lo, size, shift):
    """Cell and block tables of the points sorted by :func:`_block_keys`."""
    n, d = points.shape
    bshift = 3 * shift
    ncell = 0
    nblock = 0
    prev = -1
    for k in range(n):
        kk = key[order[k]]
        if kk != prev:
            ncell += 1
            if prev < 0 or (kk >> bshift) != (prev >> bshift):
                nblock += 1
        prev = kk
    cell_ptr = np.empty(ncell + 1, np.int64)
    centres = np.empty((ncell, d))
    group_ptr = np.empty(nblock + 1, np.int64)
    group_centres = np.empty((nblock, d))
    c = -1
    b = -1
    prev = -1
    for k in range(n):
        q = order[k]
        kk = key[q]
        if kk == prev:
            continue
        c += 1
        cell_ptr[c] = k
        new_block = prev < 0 or (kk >> bshift) != (prev >> bshift)
        prev = kk
        if new_block:
            b += 1
            group_ptr[b] = c
        for a in range(d):
            t = np.floor((points[q, a] - lo[a]) / size)  # the cell of the keys, as a float
            centres[c, a] = lo[a] + (t + 0.5) * size
            if new_block:
                group_centres[b, a] = lo[a] + (np.floor(t / (1 << shift)) + 0.5) * (size * (1 << shift))
    cell_ptr[ncell] = n
    group_ptr[nblock] = ncell
    return cell_ptr, centres, group_ptr, group_centres


def block_cells(points: FloatArray, size: float, group: int = 2):
    """Group points in cubic cells of side ``size``, and the cells in blocks of ``group``^d cells.

    Cells are numbered block by block (blocks in row-major order of their grid
    coordinates), so that the cells of one block are consecutive.

    Parameters
    ----------
    points : (n, d) float64 ndarray
        Finite points, ``n >= 1``, ``d`` = 2 or 3.
    size : float
        Cell side (> 0).
    group : int
        Cells per block along each axis, a power of two (default 2).

    Returns
    -------
    order : (n,) int64 ndarray
        Point indices sorted by block, then by cell (by index within a cell).
    cell_ptr : (ncell + 1,) int64 ndarray
        The points of cell c are ``order[cell_ptr[c]:cell_ptr[c + 1]]``.
    centres : (ncell, d) float64 ndarray
        Cell centres.
    group_ptr : (nblock + 1,) int64 ndarray
        The cells of block g are ``group_ptr[g]:group_ptr[g + 1]``.
    group_centres : (nblock, d) float64 ndarray
        Block centres.
    """
    points = np.ascontiguousarray(points, np.float64)
    n, d = points.shape
    if d not in (2, 3) or n < 1:
        raise ValueError(f"points must be (n, 2) or (n, 3) with n >= 1, got {points.shape}")
    group = int(group)
    if group < 1 or group & (group - 1):
        raise ValueError(f"group must be a power of two, got {group}")
    shift = group.bit_length() - 1
    size = float(size)
    p3 = points if d == 3 else np.ascontiguousarray(np.c_[points, np.zeros(n)])  # one layer of cells in z
    lo, hi = _bounds(p3)
    blocks = np.floor(np.floor((hi - lo) / size) / group) + 1  # per axis, as floats
    nkeys = float(np.prod(blocks)) * group ** 3
    if nkeys <= _CELLS_PER_POINT * n + _MIN_CELLS:
        key = _block_keys(p3, lo, size, shift, blocks.astype(np.int64))
        order = _counting_order(key, int(nkeys))[1]
    else:
        # a sparse table (outliers far away, or astronomically many cells): the occupied
        # blocks numbered in the same order, so the keys stay below n group^3
        t = np.floor((p3 - lo) / size)
        g = np.floor(t / group)
        sub = ((t - g * group).astype(np.int64) << np.array([2 * shift, shift, 0])).sum(axis=1)
        block = np.unique(g, axis=0, return_inverse=True)[1].ravel()
        key = (block << (3 * shift)) | sub
        order = _counting_order(key, int(block.max() + 1) << (3 * shift))[1]
    return (order,) + _block_tables(points, order, key, lo[:d].copy(), size, shift)


@numba.njit(cache=True)
def _occupied(points, lo, cell, dims):
    ncell = dims[0] * dims[1] * dims[2]
    seen = np.zeros(ncell, np.bool_)
    m = 0
    for p in range(points.shape[0]):
        i = min(max(_cell_coord(points[p, 0], lo[0], cell, dims[0]), 0), dims[0] - 1)
        j = min(max(_cell_coord(points[p, 1], lo[1], cell, dims[1]), 0), dims[1] - 1)
        k = min(max(_cell_coord(points[p, 2], lo[2], cell, dims[2]), 0), dims[2] - 1)
        c = i + dims[0] * (j + dims[1] * k)
        if not seen[c]:
            seen[c] = True
            m += 1
    return m


def knn_cell_size(points: FloatArray, k: int) -> float:
    """A cell edge that holds about ``k`` points per occupied cell (a few O(n) passes).

    Only a speed hint for :func:`knn_sqdist`, which is exact for any cell size.
    """
    points = np.ascontiguousarray(points, np.float64)
    n = points.shape[0]
    lo = points.min(axis=0)
    span = points.max(axis=0) - lo
    extent = float(span.max())
    if extent == 0.0 or n <= k:
        return max(extent, 1.0)
    # intrinsic dimension: 3 minus the number of flat axes, at least 1
    flat = int(np.sum(span <= 1e-12 * extent))
    dim = max(1, 3 - flat)
    cell = extent * (k / n) ** (1.0 / dim)
    cap = max(_CELLS_PER_POINT * n, _MIN_CELLS)
    for _ in range(3):
        dims = np.floor(span / cell).astype(np.int64) + 1
        if int(np.prod(dims)) > cap:
            cell *= 1.25 * (float(np.prod(dims)) / cap) ** (1.0 / 3.0)
            continue
        per_cell = n / _occupied(points, lo, cell, dims)
        # points per occupied cell grow like cell**d on a d-dimensional set; assume 2
        cell *= min(4.0, max(0.25, (k / per_cell) ** 0.5))
    return cell


@numba.njit(cache=True)
def _insert_k(best, found, r2, k):
    """Insert r2 into the ascending k-best list best[:found]; return the new count."""
    if found < k:
        pos = found
        found += 1
    elif r2 < best[k - 1]:
        pos = k - 1
    else:
        return found
    while pos > 0 and best[pos - 1] > r2:
        best[pos] = best[pos - 1]
        pos -= 1
    best[pos] = r2
    return found


@numba.njit(cache=True)
def _scan_knn(spts, s0, s1, x0, x1, x2, best, found, k):
    """Insert the cell-sorted points spts[s0:s1] into the sorted k-best list; return the new count."""
    for s in range(s0, s1):
        d0 = spts[s, 0] - x0
        d1 = spts[s, 1] - x1
        d2 = spts[s, 2] - x2
        found = _insert_k(best, found, d0 * d0 + d1 * d1 + d2 * d2, k)
    return found


@numba.njit(cache=True)
def _knn_rings_one(spts, q, k, lo, cell, dims, start, out):
    """Exact k-th squared distance of point q by rings of cells (any cell size)."""
    best = np.empty(k)
    x0 = spts[q, 0]
    x1 = spts[q, 1]
    x2 = spts[q, 2]
    ci = min(max(_cell_coord(x0, lo[0], cell, dims[0]), 0), dims[0] - 1)
    cj = min(max(_cell_coord(x1, lo[1], cell, dims[1]), 0), dims[1] - 1)
    ck = min(max(_cell_coord(x2, lo[2], cell, dims[2]), 0), dims[2] - 1)
    found = 0
    ring = 0
    maxring = dims[0] + dims[1] + dims[2]
    while True:
        # the cells at Chebyshev distance exactly `ring` from (ci, cj, ck)
        i0 = max(ci - ring, 0)
        i1 = min(ci + ring, dims[0] - 1)
        for kk in range(max(ck - ring, 0), min(ck + ring, dims[2] - 1) + 1):
            for jj in range(max(cj - ring, 0), min(cj + ring, dims[1] - 1) + 1):
                row = dims[0] * (jj + dims[1] * kk)
                if abs(kk - ck) == ring or abs(jj - cj) == ring:
                    found = _scan_knn(spts, start[row + i0], start[row + i1 + 1], x0, x1, x2, best, found, k)
                else:
                    if ci - ring >= 0:
                        c = row + ci - ring
                        found = _scan_knn(spts, start[c], start[c + 1], x0, x1, x2, best, found, k)
                    if ring > 0 and ci + ring <= dims[0] - 1:
                        c = row + ci + ring
                        found = _scan_knn(spts, start[c], start[c + 1], x0, x1, x2, best, found, k)
        # every point closer to x than the boundary of the scanned block of cells
        # has been seen: that distance is at least ring * cell
        reach = min(x0 - (lo[0] + (ci - ring) * cell), lo[0] + (ci + ring + 1) * cell - x0,
                    x1 - (lo[1] + (cj - ring) * cell), lo[1] + (cj + ring + 1) * cell - x1,
                    x2 - (lo[2] + (ck - ring) * cell), lo[2] + (ck + ring + 1) * cell - x2)
        if (found == k and best[k - 1] <= reach * reach) or ring > maxring:
            break
        ring += 1
    out[0] = best[found - 1] if found > 0 else 0.0


@numba.njit(parallel=True, cache=True)
def _knn_block(spts, k, lo, cell, dims, start, nblocks, out, unsure):
    n = spts.shape[0]
    for b in numba.prange(nblocks):
        cap = 1024
        buf = np.empty(cap)
        small = np.empty(cap)
        best = np.empty(k)
        prev = -1.0
        for q in range(b * n // nblocks, (b + 1) * n // nblocks):
            x0 = spts[q, 0]
            x1 = spts[q, 1]
            x2 = spts[q, 2]
            ci = min(max(_cell_coord(x0, lo[0], cell, dims[0]), 0), dims[0] - 1)
            cj = min(max(_cell_coord(x1, lo[1], cell, dims[1]), 0), dims[1] - 1)
            ck = min(max(_cell_coord(x2, lo[2], cell, dims[2]), 0), dims[2] - 1)
            i0 = max(ci - 1, 0)
            i1 = min(ci + 1, dims[0] - 1)
            m = 0
            for kk in range(max(ck - 1, 0), min(ck + 1, dims[2] - 1) + 1):
                for jj in range(max(cj - 1, 0), min(cj + 1, dims[1] - 1) + 1):
                    row = dims[0] * (jj + dims[1] * kk)
                    s0 = start[row + i0]
                    s1 = start[row + i1 + 1]
                    if m + s1 - s0 > cap:
                        cap = 2 * (m + s1 - s0)
                        bigger = np.empty(cap)
                        bigger[:m] = buf[:m]
                        buf = bigger
                        small = np.empty(cap)
                    for s in range(s0, s1):
                        d0 = spts[s, 0] - x0
                        d1 = spts[s, 1] - x1
                        d2 = spts[s, 2] - x2
                        buf[m] = d0 * d0 + d1 * d1 + d2 * d2
                        m += 1
            if m < k:
                unsure[q] = True
                out[q] = 0.0
                continue
            # candidates below a guess of the answer (the previous point's, widened)
            c = 0
            if prev > 0.0:
                thr = 1.5 * prev
                for i in range(m):
                    if buf[i] <= thr:
                        small[c] = buf[i]
                        c += 1
            if c >= k:
                found = 0
                for i in range(c):
                    found = _insert_k(best, found, small[i], k)
            else:
                found = 0
                for i in range(m):
                    found = _insert_k(best, found, buf[i], k)
            kth = best[k - 1]
            prev = kth
            reach = min(x0 - (lo[0] + (ci - 1) * cell), lo[0] + (ci + 2) * cell - x0,
                        x1 - (lo[1] + (cj - 1) * cell), lo[1] + (cj + 2) * cell - x1,
                        x2 - (lo[2] + (ck - 1) * cell), lo[2] + (ck + 2) * cell - x2)
            out[q] = kth
            unsure[q] = kth > reach * reach


@numba.njit(parallel=True, cache=True)
def _knn_rings_subset(spts, rows, k, lo, cell, dims, start, out):
    for r in numba.prange(rows.size):
        one = np.empty(1)
        _knn_rings_one(spts, rows[r], k, lo, cell, dims, start, one)
        out[r] = one[0]


def knn_sqdist(points: FloatArray, k: int) -> FloatArray:
    """Squared distance from each point to its ``k``-th nearest point, itself included.

    Exact: the squared distances to the points of the 3 x 3 x 3 cells around each
    point are gathered, the ``k``-th smallest is selected among those below a
    threshold guessed from the previous point (points are visited in cell order),
    and accepted if it is closer than the block's boundary; the other points
    (sparse spots) are finished by a ring search. With fewer than ``k`` points,
    the farthest one is used.

    Parameters
    ----------
    points : (n, 3) float64 ndarray
    k : int
        Number of neighbours counting the point itself (MeshLab uses 16).

    Returns
    -------
    (n,) float64 ndarray
    """
    points = np.ascontiguousarray(points, np.float64)
    n = points.shape[0]
    k = int(min(k, n))
    # cells of about the k-th distance: the 3 x 3 x 3 block around a point then
    # usually holds its k nearest, among some 50 candidates
    lo, cell, dims, start, order = build_grid(points, 0.5 * knn_cell_size(points, k))
    spts = np.ascontiguousarray(points[order])
    sorted_out = np.empty(n)
    unsure = np.zeros(n, np.bool_)
    nblocks = max(1, min(n, 8 * numba.get_num_threads()))
    _knn_block(spts, k, lo, cell, dims, start, nblocks, sorted_out, unsure)
    if unsure.any():
        # sparse spots: exact ring search for those points only
        redo = np.flatnonzero(unsure)
        sub = np.empty(redo.size)
        _knn_rings_subset(spts, redo, k, lo, cell, dims, start, sub)
        sorted_out[redo] = sub
    out = np.empty(n)
    out[order] = sorted_out
    return out
