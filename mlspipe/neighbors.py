"""Radius neighbour search on Open3D's tensor KD-tree, returned as CSR arrays.

Open3D's ``open3d.core.nns.NearestNeighborSearch`` is the fastest general radius
query available here and uses all cores. Its ``fixed_radius_search`` returns
``(indices, squared distances, splits)``: already CSR, whatever its docstring says.
2D points are padded with a zero third coordinate.
"""

from __future__ import annotations

from typing import Iterator, NamedTuple

import numpy as np

from ._optional import require
from ._typing import ArrayLike, FloatArray, IntArray
from ._validate import as_points, positive

__all__ = ["Neighbors", "RadiusSearch"]


class Neighbors(NamedTuple):
    """Neighbour lists of a batch of queries in CSR form.

    Attributes
    ----------
    indptr : (m + 1,) int64 ndarray
        Neighbours of query ``q`` are ``indices[indptr[q]:indptr[q + 1]]``.
    indices : (nnz,) int64 ndarray
        Indices into the indexed points.
    sqdist : (nnz,) float64 ndarray
        Squared distances, as computed by Open3D.
    """

    indptr: IntArray
    indices: IntArray
    sqdist: FloatArray

    @property
    def counts(self) -> IntArray:
        """(m,) int64 ndarray: number of neighbours of each query."""
        return np.diff(self.indptr)


def _pad3(points: FloatArray) -> FloatArray:
    if points.shape[1] == 3:
        return points
    out = np.zeros((points.shape[0], 3))
    out[:, : points.shape[1]] = points
    return out


class RadiusSearch:
    """All indexed points within a radius of each query (Open3D tensor KD-tree).

    The index is built once, in the constructor, and queried many times.

    Parameters
    ----------
    points : (n, d) array_like
        Points to index, ``d`` = 2 or 3.
    radius : float
        Search radius (> 0), fixed at construction as Open3D requires.
    max_neighbors : int, optional
        If given, use Open3D's hybrid search: at most this many nearest neighbours
        within ``radius`` per query (less memory, but truncated lists). By default
        every neighbour within ``radius`` is returned.

    Examples
    --------
    >>> import numpy as np
    >>> search = RadiusSearch(np.array([[0.0, 0.0], [1.0, 0.0]]), radius=0.5)
    >>> nb = search.query(np.array([[0.1, 0.0], [5.0, 5.0]]))
    >>> nb.indptr.tolist(), nb.indices.tolist()
    ([0, 1, 1], [0])
    """

    def __init__(self, points: ArrayLike, *, radius: float, max_neighbors: int | None = None):
        self.points = as_points(points, "points")
        self.dim = self.points.shape[1]
        self.radius = positive(radius, "radius")
        if max_neighbors is not None and int(max_neighbors) < 1:
            raise ValueError(f"max_neighbors must be >= 1, got {max_neighbors!r}")
        self.max_neighbors = None if max_neighbors is None else int(max_neighbors)
        o3d = require("open3d", "neighbour search")
        self._o3c = o3d.core
        self._nns = o3d.core.nns.NearestNeighborSearch(o3d.core.Tensor(_pad3(self.points)))
        ok = (self._nns.fixed_radius_index(self.radius) if self.max_neighbors is None
              else self._nns.hybrid_index(self.radius))
        if not ok:  # pragma: no cover - Open3D reports failure by return value
            raise RuntimeError("Open3D failed to build the radius index")

    def query(self, queries: ArrayLike) -> Neighbors:
        """Neighbours of ``queries`` within ``radius``.

        Parameters
        ----------
        queries : (m, d) array_like
            Query points, same dimension as the indexed points.

        Returns
        -------
        Neighbors
            CSR arrays; neighbour order within a query is unspecified
            (nearest first with ``max_neighbors``).
        """
        q = as_points(queries, "queries", dims=(self.dim,), min_rows=0)
        if q.shape[0] == 0:
            return Neighbors(np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros(0))
        tq = self._o3c.Tensor(_pad3(q))
        if self.max_neighbors is None:
            idx, d2, splits = self._nns.fixed_radius_search(tq, self.radius, sort=False)
            return Neighbors(splits.numpy().astype(np.int64, copy=False),
                             idx.numpy().astype(np.int64, copy=False),
                             d2.numpy().astype(np.float64, copy=False))
        idx, d2, counts = self._nns.hybrid_search(tq, self.radius, self.max_neighbors)
        counts = counts.numpy().astype(np.int64)
        idx, d2 = idx.numpy(), d2.numpy()
        keep = np.arange(self.max_neighbors)[None, :] < counts[:, None]
        indptr = np.zeros(q.shape[0] + 1, np.int64)
        np.cumsum(counts, out=indptr[1:])
        return Neighbors(indptr, idx[keep].astype(np.int64), d2[keep].astype(np.float64))

    def query_chunks(self, queries: ArrayLike, *, target_pairs: int = 1 << 23,
                     first_chunk: int = 8192, max_chunk: int = 1 << 16) -> Iterator[tuple[slice, Neighbors]]:
        """Query in chunks so that memory stays bounded.

        Chunk sizes adapt so that each chunk holds about ``target_pairs``
        neighbour pairs (16 bytes each in the CSR arrays). A chunk is at most twice
        the previous one and at most ``max_chunk`` queries, so that a sparse stretch
        of queries (an empty corner of a grid) cannot make the next, dense chunk huge.

        Yields
        ------
        rows : slice
            The rows of ``queries`` this chunk answers.
        neighbors : Neighbors
            Their neighbours.
        """
        q = as_points(queries, "queries", dims=(self.dim,), min_rows=0)
        start, size = 0, max(1, int(first_chunk))
        while start < q.shape[0]:
            stop = min(q.shape[0], start + size)
            nb = self.query(q[start:stop])
            yield slice(start, stop), nb
            per_query = max(nb.indices.size / (stop - start), 1.0)
            size = int(np.clip(target_pairs / per_query, 256, min(2 * size, max_chunk)))
            start = stop
