"""Validation of array arguments at the public boundary (``ValueError`` naming the argument)."""

from __future__ import annotations

import numpy as np

from ._typing import ArrayLike, FloatArray


def as_points(value: ArrayLike, name: str, *, dims: tuple[int, ...] = (2, 3), min_rows: int = 1) -> FloatArray:
    """Return ``value`` as a C-contiguous float64 ``(n, d)`` array, or raise ``ValueError``."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] not in dims:
        want = " or ".join(f"(n, {d})" for d in dims)
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if arr.shape[0] < min_rows:
        raise ValueError(f"{name} must have at least {min_rows} row(s), got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise ValueError(f"{name} must be finite; row {bad} is {arr[bad].tolist()}")
    return np.ascontiguousarray(arr)


def unit_normals(normals: ArrayLike, name: str = "normals", *, shape: tuple[int, int] | None = None) -> FloatArray:
    """Renormalise ``normals`` to unit length; zero-length rows raise ``ValueError``."""
    n = as_points(normals, name, dims=(shape[1],) if shape else (2, 3))
    if shape is not None and n.shape != shape:
        raise ValueError(f"{name} must have shape {shape} (one per point), got {n.shape}")
    length = np.linalg.norm(n, axis=1)
    zero = np.flatnonzero(~(length > 0))
    if zero.size:
        rows = ", ".join(str(i) for i in zero[:5]) + (" ..." if zero.size > 5 else "")
        raise ValueError(f"{name} has {zero.size} zero-length row(s): {rows}")
    return n / length[:, None]


def positive(value: float, name: str) -> float:
    """Return ``value`` as a float if finite and > 0, else raise ``ValueError``."""
    v = float(value)
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v
