"""MLS surfaces of oriented point sets: build once, evaluate anywhere.

:class:`IMLSSurface` ties the Open3D radius search (:mod:`mlspipe.neighbors`) to
the numerical kernels (:mod:`mlspipe.kernels.imls`), processing queries in chunks
so that memory stays bounded.
"""

from __future__ import annotations

import logging
from typing import NamedTuple

import numpy as np

from ._typing import ArrayLike, BoolArray, FloatArray
from ._validate import as_points, positive, unit_normals
from .kernels import imls as _imls

__all__ = ["IMLSSurface", "MLSResult", "Projection"]

log = logging.getLogger(__name__)

# The search radius is widened by this factor; the kernels then apply the exact
# cut-off on distances they compute themselves.
_RADIUS_SLACK = 1.0 + 1e-9


class MLSResult(NamedTuple):
    """Value of an MLS implicit function at query points.

    Attributes
    ----------
    value : (m,) float64 ndarray
        f at each query (0 where undefined).
    gradient : (m, d) float64 ndarray or None
        grad f at each query (0 where undefined).
    defined : (m,) bool ndarray
        True where at least one sample lies within the kernel's support.
    """

    value: FloatArray
    gradient: FloatArray | None
    defined: BoolArray


class Projection(NamedTuple):
    """Result of :meth:`IMLSSurface.project`.

    Attributes
    ----------
    points : (m, d) float64 ndarray
        Projected positions (a query whose f was undefined stays where it was).
    undefined : (m,) bool ndarray
        True where some step found no sample within the cut-off (the query was
        left where it was at that step).
    iterations : (m,) int64 ndarray
        Steps made per query (fewer than asked only where ``undefined``).
    researched : int
        Queries that moved farther than the search margin and were searched again.
    """

    points: FloatArray
    undefined: BoolArray
    iterations: np.ndarray
    researched: int


def _cells(points: FloatArray, size: float) -> tuple[np.ndarray, np.ndarray, FloatArray]:
    """Group points in cubic cells of side ``size``.

    Returns ``order`` (point indices sorted by cell), ``cell_ptr`` (the points of
    cell ``c`` are ``order[cell_ptr[c]:cell_ptr[c + 1]]``) and the cells' centres.
    """
    lo = points.min(axis=0)
    ijk = np.floor((points - lo) / size).astype(np.int64)
    span = ijk.max(axis=0) + 1
    key = np.ravel_multi_index(ijk.T, tuple(int(s) for s in span)) if np.prod(span.astype(float)) < 2**62 \
        else np.unique(ijk, axis=0, return_inverse=True)[1].ravel()
    order = np.argsort(key, kind="stable")
    sk = key[order]
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    cell_ptr = np.r_[starts, sk.size].astype(np.int64)
    centres = lo + (ijk[order[starts]] + 0.5) * size
    return order.astype(np.int64), cell_ptr, centres


class IMLSSurface:
    r"""Implicit MLS surface with a constant local fit and a truncated Gaussian.

    ``f(x) = sum_i phi_i n_i.(x - p_i) / sum_i phi_i`` with
    ``phi_i = exp(-|x - p_i|^2 / sigma^2)`` for ``|x - p_i| < cutoff * sigma``.

    Parameters
    ----------
    points : (n, d) array_like
        Sample positions, ``d`` = 2 or 3.
    normals : (n, d) array_like
        Sample normals; renormalised to unit length (zero-length rows are an error).
    sigma : float
        Gaussian width, in the units of ``points``.
    cutoff : float, optional
        Support radius in units of ``sigma`` (default 3).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    >>> circle = np.c_[np.cos(t), np.sin(t)]
    >>> surf = IMLSSurface(circle, circle, sigma=0.1)
    >>> res = surf(np.array([[1.05, 0.0]]))
    >>> bool(abs(res.value[0] - 0.05) < 1e-2), res.defined.tolist()
    (True, [True])
    """

    def __init__(self, points: ArrayLike, normals: ArrayLike, *, sigma: float, cutoff: float = 3.0):
        self.points = as_points(points, "points")
        self.normals = unit_normals(normals, "normals", shape=self.points.shape)
        self.sigma = positive(sigma, "sigma")
        self.cutoff = positive(cutoff, "cutoff")
        self.dim = self.points.shape[1]
        self._search = None

    @property
    def support(self) -> float:
        """Radius of the kernel's support, ``cutoff * sigma``."""
        return self.cutoff * self.sigma

    @property
    def search(self):
        """The :class:`~mlspipe.neighbors.RadiusSearch` over the samples (built on first use)."""
        if self._search is None:
            from .neighbors import RadiusSearch

            self._search = RadiusSearch(self.points, radius=self.support * _RADIUS_SLACK)
        return self._search

    def __call__(self, queries: ArrayLike, *, gradient: bool = True) -> MLSResult:
        """Evaluate f (and grad f) at arbitrary query points.

        Parameters
        ----------
        queries : (m, d) array_like
            Query points, same dimension as the samples.
        gradient : bool, optional
            Also return grad f (default True).

        Returns
        -------
        MLSResult
        """
        q = as_points(queries, "queries", dims=(self.dim,), min_rows=0)
        m = q.shape[0]
        value = np.zeros(m)
        grad = np.zeros((m, self.dim)) if gradient else None
        defined = np.zeros(m, dtype=bool)
        for rows, nb in self.search.query_chunks(q):
            f, g, ok = _imls.imls_csr(q[rows], self.points, self.normals, nb.indptr, nb.indices,
                                      sigma=self.sigma, cutoff=self.cutoff, gradient=gradient)
            value[rows], defined[rows] = f, ok
            if gradient:
                grad[rows] = g
        return MLSResult(value, grad, defined)

    def project(self, queries: ArrayLike, *, iterations: int = 1, margin: float | None = None,
                cell: float | None = None, target_pairs: int = 1 << 23, progress: bool = False) -> Projection:
        r"""Move queries onto the zero set: ``x <- x - f(x) grad f(x)``, ``iterations`` times.

        f and grad f always come from this surface's samples (the original
        vertices and normals when smoothing a mesh), so each query moves
        independently of the others. A query with no sample within the cut-off
        at some step stays where it is then and is reported in ``undefined``.

        Queries are grouped in cubic cells of side ``cell``; each cell is searched
        once (Open3D fixed-radius search around the cell's centre, radius
        ``cutoff * sigma + margin + cell * sqrt(d) / 2``) and all steps of its
        queries then run in one numba kernel on that candidate list, with the
        exact cut-off test on recomputed distances. Queries that move farther
        than ``margin`` from where they were searched are searched again from
        their new place. Cells are processed in chunks of about ``target_pairs``
        candidate pairs, so memory stays bounded.

        Parameters
        ----------
        queries : (m, d) array_like
            Points to project.
        iterations : int
            Projection steps (>= 0).
        margin : float, optional
            Distance a query may move before it is searched again
            (default ``sigma / 4``).
        cell : float, optional
            Side of the query cells (default ``2 * sigma``; larger cells search
            less but test more candidates per query). The defaults were the fastest
            of cell 1.5/2/3 sigma x margin 0.25/0.5 sigma on the bunny benchmark.
        target_pairs : int
            Candidate pairs per chunk (memory bound, 16 bytes each).
        progress : bool
            Log each chunk at INFO level (default: DEBUG).

        Returns
        -------
        Projection
        """
        from .neighbors import RadiusSearch

        q = as_points(queries, "queries", dims=(self.dim,), min_rows=0)
        iterations = int(iterations)
        if iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {iterations}")
        margin = 0.25 * self.sigma if margin is None else positive(margin, "margin")
        cell = 2.0 * self.sigma if cell is None else positive(cell, "cell")
        out = q.copy()
        m = q.shape[0]
        undefined = np.zeros(m, dtype=bool)
        done = np.zeros(m, np.int64)
        if m == 0 or iterations == 0:
            return Projection(out, undefined, done, 0)
        radius = (self.support + margin + 0.5 * cell * np.sqrt(self.dim)) * _RADIUS_SLACK
        search = RadiusSearch(self.points, radius=radius)
        say = log.info if progress else log.debug
        todo = np.arange(m)
        researched = 0
        rounds = 0
        while todo.size:
            start = out[todo]
            order, cell_ptr, centres = _cells(start, cell)
            ncell = cell_ptr.size - 1
            left = iterations - done[todo]
            sub_out = start.copy()
            sub_done = np.zeros(todo.size, np.int64)
            sub_status = np.zeros(todo.size, np.int8)
            for rows, nb in search.query_chunks(centres, target_pairs=target_pairs, first_chunk=2048):
                c_ptr = cell_ptr[rows.start:rows.stop + 1]
                o, dn, st = _imls.imls_project_cells(
                    start, self.points, self.normals, order[c_ptr[0]:c_ptr[-1]], c_ptr - c_ptr[0],
                    nb.indptr, nb.indices, sigma=self.sigma, cutoff=self.cutoff, margin=margin,
                    iterations=left, out=sub_out)
                sel = order[c_ptr[0]:c_ptr[-1]]
                sub_done[sel], sub_status[sel] = dn[sel], st[sel]
                say("projection: cells %d-%d of %d (%d queries, %.0f candidates per cell)", rows.start,
                    rows.stop, ncell, sel.size, nb.indices.size / max(rows.stop - rows.start, 1))
            out[todo] = sub_out
            done[todo] += sub_done
            undefined[todo[sub_status == 1]] = True
            todo = todo[sub_status == 2]
            researched += todo.size
            rounds += 1
            if todo.size:
                say("projection: %d queries moved more than the margin %.3g; searching again", todo.size, margin)
            if rounds > iterations + 1:  # pragma: no cover - each round makes at least one step per query
                raise RuntimeError("projection did not finish")
        return Projection(out, undefined, done, researched)

    def grid(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, BoolArray]:
        """Evaluate f on the regular 2D grid ``x`` × ``y`` (2D samples only).

        Parameters
        ----------
        x : (W,) array_like
        y : (H,) array_like
            Strictly increasing node coordinates.

        Returns
        -------
        f : (H, W) float64 ndarray
            ``f[j, i] = f(x[i], y[j])``, 0 where undefined.
        defined : (H, W) bool ndarray
        """
        if self.dim != 2:
            raise ValueError(f"grid evaluation needs 2D samples, these are {self.dim}D")
        xs, ys = (np.asarray(v, dtype=np.float64) for v in (x, y))
        for name, v in (("x", xs), ("y", ys)):
            if v.ndim != 1 or v.size < 2 or not np.all(np.diff(v) > 0):
                raise ValueError(f"{name} must be a strictly increasing 1D array of >= 2 values")
        return _imls.imls_grid(xs, ys, self.points, self.normals, sigma=self.sigma, cutoff=self.cutoff)
