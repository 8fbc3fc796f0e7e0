"""Regular 2D grids around point sets, and the zero level set of a field on them."""

from __future__ import annotations

import numpy as np

from ._typing import ArrayLike, FloatArray
from ._validate import as_points

__all__ = ["grid_axes", "zero_level_set"]


def grid_axes(points: ArrayLike, *, resolution: int = 256, margin: float = 0.1) -> tuple[FloatArray, FloatArray]:
    """Node coordinates of a square-celled grid over the points' bounding box plus a margin.

    Parameters
    ----------
    points : (n, 2) array_like
    resolution : int, optional
        Number of nodes along the longer side of the box (default 256, >= 2).
    margin : float, optional
        Margin added on every side, as a fraction of the longer side (default 0.1).

    Returns
    -------
    x : (W,) float64 ndarray
    y : (H,) float64 ndarray
        Increasing, equally spaced, with the same spacing in x and y.
    """
    p = as_points(points, "points", dims=(2,))
    if int(resolution) != resolution or resolution < 2:
        raise ValueError(f"resolution must be an integer >= 2, got {resolution!r}")
    if not (np.isfinite(margin) and margin >= 0):
        raise ValueError(f"margin must be >= 0, got {margin!r}")
    lo, hi = p.min(axis=0), p.max(axis=0)
    span = float(max(hi - lo))
    if span == 0:
        span = 1.0
    lo = lo - margin * span
    hi = hi + margin * span
    step = float(max(hi - lo)) / (int(resolution) - 1)
    counts = np.maximum(np.ceil((hi - lo) / step - 1e-9).astype(int) + 1, 2)   # cover the whole box
    centre = (lo + hi) / 2
    axes = [centre[k] + (np.arange(counts[k]) - (counts[k] - 1) / 2) * step for k in range(2)]
    return axes[0], axes[1]


def zero_level_set(x: ArrayLike, y: ArrayLike, f: ArrayLike, defined: ArrayLike | None = None) -> list[FloatArray]:
    """Polylines where the gridded field crosses zero (marching squares, scikit-image).

    Parameters
    ----------
    x : (W,) array_like
    y : (H,) array_like
    f : (H, W) array_like
        ``f[j, i] = f(x[i], y[j])``.
    defined : (H, W) bool array_like, optional
        Nodes where f is defined; cells touching an undefined node are skipped.

    Returns
    -------
    list of (m, 2) float64 ndarray
        Each polyline as (x, y) rows in data coordinates.
    """
    from skimage.measure import find_contours

    x, y, f = (np.asarray(a, np.float64) for a in (x, y, f))
    if f.shape != (y.size, x.size):
        raise ValueError(f"f must have shape (len(y), len(x)) = {(y.size, x.size)}, got {f.shape}")
    mask = None if defined is None else np.asarray(defined, bool)
    lines = find_contours(f, 0.0, mask=mask)
    cols, rows = np.arange(x.size), np.arange(y.size)
    return [np.c_[np.interp(c[:, 1], cols, x), np.interp(c[:, 0], rows, y)] for c in lines]
