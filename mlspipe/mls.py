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

__all__ = ["IMLSSurface", "MLSResult"]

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
