"""MLS weight functions.

All functions take *squared* distances, the quantity neighbour searches return.
"""

from __future__ import annotations

import numpy as np

from .._typing import ArrayLike, FloatArray

__all__ = ["gaussian", "gaussian_support"]


def gaussian_support(sigma: float, cutoff: float = 3.0) -> float:
    """Radius beyond which the truncated Gaussian is zero: ``cutoff * sigma``."""
    return float(cutoff) * float(sigma)


def gaussian(r2: ArrayLike, sigma: float, *, cutoff: float = 3.0) -> FloatArray:
    """Truncated Gaussian weight ``phi(r) = exp(-r**2 / sigma**2)`` for ``r < cutoff * sigma``.

    Parameters
    ----------
    r2 : array_like
        Squared distances.
    sigma : float
        Kernel width.
    cutoff : float, optional
        Support in units of ``sigma`` (default 3: ``phi(3 sigma) = 1.2e-4``).

    Returns
    -------
    ndarray
        Weights, 0 at and beyond the cut-off.
    """
    r2 = np.asarray(r2, dtype=np.float64)
    w = np.exp(-r2 / sigma**2)
    return np.where(r2 < gaussian_support(sigma, cutoff) ** 2, w, 0.0)
