"""Reading and writing what the pipeline exchanges: oriented point sets and fields.

Every reader validates what it reads and raises :class:`InputError` (a
``ValueError``) whose message starts with the file name and says what is wrong.
Writers write to a temporary file next to the target and rename it on success,
so a failed run never leaves a partial output. Inputs are never modified.
"""

from __future__ import annotations

import contextlib
import csv
import os
import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np

from ._optional import require
from ._typing import BoolArray, FloatArray, PathType

__all__ = ["InputError", "read_points", "write_points", "save_field", "load_field", "atomic_path",
           "POINT_FORMATS"]

#: File extensions :func:`read_points` understands.
POINT_FORMATS = (".csv", ".mat", ".xyzn", ".ply", ".pcd")

_CSV_COLUMNS = {2: ("x", "y", "nx", "ny"), 3: ("x", "y", "z", "nx", "ny", "nz")}


class InputError(ValueError):
    """A file that cannot be used, with a message ``"<path>: <problem>"``."""

    def __init__(self, path: PathType, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


@contextlib.contextmanager
def atomic_path(path: PathType) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` if the block succeeds.

    The temporary name keeps the suffix, so format-sniffing writers (Open3D,
    OpenCV, matplotlib) see the right extension.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _check_exists(path: Path) -> None:
    if not path.exists():
        raise InputError(path, "no such file")
    if not path.is_file():
        raise InputError(path, "not a regular file")


def _finish_points(path: Path, points: np.ndarray, normals: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Common checks of every reader: non-empty, finite, unit normals."""
    if points.shape[0] == 0:
        raise InputError(path, "contains no points")
    for name, arr in (("coordinates", points), ("normals", normals)):
        bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        if bad.size:
            raise InputError(path, f"point {bad[0]} has non-finite {name}: {arr[bad[0]].tolist()}")
    length = np.linalg.norm(normals, axis=1)
    zero = np.flatnonzero(~(length > 0))
    if zero.size:
        listed = ", ".join(map(str, zero[:5])) + (" ..." if zero.size > 5 else "")
        raise InputError(path, f"{zero.size} zero-length normal(s), at point(s) {listed}")
    return np.ascontiguousarray(points, np.float64), np.ascontiguousarray(normals / length[:, None])


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(path, newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip().lower() for h in next(reader)]
        except StopIteration:
            raise InputError(path, "is empty (expected a header x,y,nx,ny or x,y,z,nx,ny,nz)") from None
        dim = next((d for d, cols in _CSV_COLUMNS.items() if sorted(header) == sorted(cols)), None)
        if dim is None:
            raise InputError(path, f"header {','.join(header)!r} is not x,y,nx,ny or x,y,z,nx,ny,nz")
        order = [header.index(c) for c in _CSV_COLUMNS[dim]]
        rows = []
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise InputError(path, f"line {lineno}: expected {len(header)} values, got {len(row)}")
            try:
                values = [float(c) for c in row]
            except ValueError:
                raise InputError(path, f"line {lineno}: not a number in {','.join(row)!r}") from None
            rows.append([values[i] for i in order])
    data = np.asarray(rows, dtype=np.float64).reshape(-1, 2 * dim)
    return data[:, :dim], data[:, dim:]


def _read_mat(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from scipy.io import loadmat

    try:
        mat = loadmat(path)
    except Exception as exc:  # scipy raises several types for a corrupt file
        raise InputError(path, f"not a readable MATLAB file ({exc})") from None
    names2, names3 = ("xi", "yi", "nix", "niy"), ("xi", "yi", "zi", "nix", "niy", "niz")
    names = names3 if all(k in mat for k in names3) else names2
    missing = [k for k in names if k not in mat]
    if missing:
        raise InputError(path, f"missing variable(s) {', '.join(missing)} (expected {', '.join(names2)})")
    cols = []
    for k in names:
        v = np.asarray(mat[k])
        if v.dtype.kind not in "fiu" or (v.ndim == 2 and min(v.shape) > 1) or v.ndim > 2:
            raise InputError(path, f"variable {k} must be a numeric vector, got {v.dtype} {v.shape}")
        cols.append(v.astype(np.float64).ravel())
    if len({c.size for c in cols}) != 1:
        sizes = ", ".join(f"{k}: {c.size}" for k, c in zip(names, cols))
        raise InputError(path, f"variables have different lengths ({sizes})")
    data = np.column_stack(cols)
    dim = len(names) // 2
    return data[:, :dim], data[:, dim:]


def _read_open3d(path: Path) -> tuple[np.ndarray, np.ndarray]:
    o3d = require("open3d", f"reading {path.suffix} files")
    fmt = "xyzn" if path.suffix.lower() == ".xyzn" else "auto"
    with _quiet_open3d(o3d):
        cloud = o3d.io.read_point_cloud(str(path), format=fmt)
    if not cloud.has_points():
        raise InputError(path, "Open3D read no points (malformed or empty file)")
    if not cloud.has_normals():
        raise InputError(path, "has no normals (an oriented point set needs nx, ny, nz per point)")
    return np.asarray(cloud.points, np.float64), np.asarray(cloud.normals, np.float64)


@contextlib.contextmanager
def _quiet_open3d(o3d):
    """Silence Open3D's own warnings while reading: we report failures ourselves."""
    level = o3d.utility.get_verbosity_level()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    try:
        yield
    finally:
        o3d.utility.set_verbosity_level(level)


def read_points(path: PathType) -> tuple[FloatArray, FloatArray]:
    """Read an oriented point set and renormalise its normals.

    Formats, by extension:

    ``.csv``
        A header ``x,y,nx,ny`` (2D) or ``x,y,z,nx,ny,nz`` (3D), columns in any order.
    ``.mat``
        MATLAB file with vectors ``xi, yi, nix, niy`` (the exercise's curves), or
        also ``zi, niz`` for 3D.
    ``.xyzn``, ``.ply``, ``.pcd``
        Read with Open3D; must carry normals.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    points : (n, d) float64 ndarray
    normals : (n, d) float64 ndarray
        Unit length.

    Raises
    ------
    InputError
        Missing file, unknown format, malformed content, non-finite values or
        zero-length normals; the message names the file.
    """
    path = Path(path)
    _check_exists(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        points, normals = _read_csv(path)
    elif suffix == ".mat":
        points, normals = _read_mat(path)
    elif suffix in (".xyzn", ".ply", ".pcd"):
        points, normals = _read_open3d(path)
    elif suffix == ".xyz":
        raise InputError(path, ".xyz files carry no normals; use .xyzn (x y z nx ny nz per line), .ply or .csv")
    else:
        raise InputError(path, f"unknown point-set format {suffix!r} (known: {', '.join(POINT_FORMATS)})")
    return _finish_points(path, points, normals)


def write_points(path: PathType, points: FloatArray, normals: FloatArray) -> None:
    """Write an oriented point set as CSV (header ``x,y,nx,ny`` or ``x,y,z,nx,ny,nz``).

    Values are written with 17 significant digits, so reading gives the same numbers.
    """
    points = np.asarray(points, np.float64)
    normals = np.asarray(normals, np.float64)
    if points.ndim != 2 or points.shape[1] not in _CSV_COLUMNS or normals.shape != points.shape:
        raise ValueError(f"points and normals must both be (n, 2) or (n, 3); got {points.shape}, {normals.shape}")
    if not (np.isfinite(points).all() and np.isfinite(normals).all()):
        raise ValueError("points and normals must be finite")
    header = ",".join(_CSV_COLUMNS[points.shape[1]])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, np.hstack([points, normals]), delimiter=",", header=header, comments="", fmt="%.17g")


def save_field(path: PathType, x: FloatArray, y: FloatArray, f: FloatArray, defined: BoolArray,
               **meta: float | str) -> None:
    """Save a field sampled on a grid as ``.npz``.

    The file holds ``x`` (W,), ``y`` (H,), ``f`` (H, W) with ``f[j, i] = f(x[i], y[j])``,
    ``defined`` (H, W, bool) and each ``meta`` entry as a 0-d array. Undefined
    nodes hold 0, never NaN.
    """
    x, y, f = (np.asarray(a, np.float64) for a in (x, y, f))
    defined = np.asarray(defined, bool)
    if f.shape != (y.size, x.size) or defined.shape != f.shape:
        raise ValueError(f"f and defined must have shape (len(y), len(x)) = {(y.size, x.size)}, "
                         f"got {f.shape} and {defined.shape}")
    if not np.isfinite(f).all():
        raise ValueError("f must be finite (undefined nodes are marked in `defined`, not with NaN)")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, x=x, y=y, f=f, defined=defined, **{k: np.asarray(v) for k, v in meta.items()})


def load_field(path: PathType) -> dict[str, np.ndarray]:
    """Load a field written by :func:`save_field`, checking its arrays."""
    path = Path(path)
    _check_exists(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            out = {k: data[k] for k in data.files}
    except Exception as exc:
        raise InputError(path, f"not a readable .npz field ({exc})") from None
    missing = [k for k in ("x", "y", "f", "defined") if k not in out]
    if missing:
        raise InputError(path, f"missing array(s) {', '.join(missing)}")
    x, y, f, d = out["x"], out["y"], out["f"], out["defined"]
    if x.ndim != 1 or y.ndim != 1 or f.shape != (y.size, x.size) or d.shape != f.shape:
        raise InputError(path, f"inconsistent shapes x{x.shape} y{y.shape} f{f.shape} defined{d.shape}")
    if not np.isfinite(f).all():
        raise InputError(path, "f contains non-finite values")
    return out
