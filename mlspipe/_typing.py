"""Shared type aliases (in the manner of ``trimesh.typed``)."""

from __future__ import annotations

from os import PathLike
from typing import Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Anything ``numpy.asarray`` turns into a float array.
ArrayLike = ArrayLike
#: A float64 array.
FloatArray = NDArray[np.float64]
#: An int64 array (indices, CSR pointers).
IntArray = NDArray[np.int64]
#: A boolean array (masks).
BoolArray = NDArray[np.bool_]
#: A filesystem path.
PathType = Union[str, "PathLike[str]"]

__all__ = ["ArrayLike", "FloatArray", "IntArray", "BoolArray", "PathType"]
