"""Reading and writing what the pipeline exchanges: oriented point sets and fields.

Every reader validates what it reads and raises :class:`InputError` (a
``ValueError``) whose message starts with the file name and says what is wrong.
Writers write to a temporary file next to the target and rename it on success,
so a failed run never leaves a partial output. Inputs are never modified.
"""

from __future__ import annotations

import contextlib
import csv
import json
import logging
import math
import os
import tempfile
from pathlib import Path
from typing import Iterator, NamedTuple

import numpy as np

from ._optional import require
from ._typing import BoolArray, FloatArray, PathType

log = logging.getLogger(__name__)

__all__ = ["InputError", "read_points", "write_points", "save_field", "load_field", "atomic_path",
           "TriMesh", "read_mesh", "write_mesh", "POINT_FORMATS", "MESH_FORMATS",
           "IMAGE_FORMATS", "read_image", "write_image", "Handles", "read_handles", "write_handles"]

#: File extensions :func:`read_points` understands.
POINT_FORMATS = (".csv", ".mat", ".xyzn", ".ply", ".pcd")

#: File extensions :func:`read_mesh` and :func:`write_mesh` understand.
MESH_FORMATS = (".off", ".ply", ".obj")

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
        # mkstemp makes the file private (0600); give it the permissions any new file gets
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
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
    """Silence Open3D (and the C libraries it calls, which print to fd 2) while it
    reads or writes: failures are detected and reported by the callers, in one line."""
    level = o3d.utility.get_verbosity_level()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        o3d.utility.set_verbosity_level(level)


def _ply_counts(path: Path) -> dict[str, int]:
    """Element counts announced by a PLY header (to detect truncated files)."""
    counts: dict[str, int] = {}
    with open(path, "rb") as fh:
        if fh.readline().strip() != b"ply":
            raise InputError(path, "not a PLY file (first line must be 'ply')")
        for raw in fh:
            line = raw.decode("ascii", errors="replace").split()
            if line[:1] == ["element"] and len(line) == 3:
                try:
                    counts[line[1]] = int(line[2])
                except ValueError:
                    raise InputError(path, f"bad PLY header line {' '.join(line)!r}") from None
            elif line[:1] == ["end_header"]:
                return counts
    raise InputError(path, "PLY header has no end_header")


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


# --- triangle meshes --------------------------------------------------------------------

class TriMesh(NamedTuple):
    """A triangle mesh as plain arrays.

    Attributes
    ----------
    vertices : (n, 3) float64 ndarray
    faces : (m, 3) int64 ndarray
        Vertex indices; ``m`` may be 0 (a point cloud).
    normals : (n, 3) float64 ndarray or None
        Per-vertex unit normals from the file, None if it has none; zero rows where the
        file stores a zero normal (no normal at that vertex).
    """

    vertices: FloatArray
    faces: np.ndarray
    normals: FloatArray | None


def read_mesh(path: PathType) -> TriMesh:
    """Read a triangle mesh (``.off`` including NOFF, ``.ply``, ``.obj``).

    ``.ply`` is read with Open3D, ``.obj`` with PyMeshLab (Open3D renumbers OBJ
    vertices) and ``.off`` by a strict reader here (Open3D's accepts truncated
    files); vertex order is kept as in the file, polygons are fan-triangulated. Stored vertex normals, if any, are
    returned renormalised to unit length (the exercise's NOFF normals are not).

    Raises
    ------
    InputError
        Missing file, unknown format, no vertices, faces out of range, or non-finite
        values (coordinates or stored normals).

    Notes
    -----
    A stored normal of zero length means "no normal at this vertex": its row stays zero
    (with a warning); a file whose normals are all zero is read as one without normals.
    """
    path = Path(path)
    _check_exists(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_FORMATS:
        raise InputError(path, f"unknown mesh format {suffix!r} (known: {', '.join(MESH_FORMATS)})")
    if suffix == ".obj":
        vertices, faces, raw = _read_obj(path)
    elif suffix == ".off":
        vertices, faces, raw = _read_off(path)
    else:
        o3d = require("open3d", "reading meshes")
        with _quiet_open3d(o3d):
            mesh = o3d.io.read_triangle_mesh(str(path))
        vertices = np.asarray(mesh.vertices, np.float64).copy()
        faces = np.asarray(mesh.triangles, np.int64).reshape(-1, 3).copy()
        raw = np.asarray(mesh.vertex_normals, np.float64) if mesh.has_vertex_normals() else None
        announced = _ply_counts(path)
        nv, nf = announced.get("vertex", 0), announced.get("face", 0)
        if len(vertices) != nv or len(faces) < nf:
            raise InputError(path, f"truncated or malformed: header announces {nv} vertices and {nf} faces, "
                                   f"Open3D read {len(vertices)} and {len(faces)}")
        if len(faces) > nf:  # Open3D fan-triangulates polygons
            _polygons_triangulated(path, nf, None, len(faces))
    if vertices.shape[0] == 0:
        raise InputError(path, "Open3D read no vertices (malformed or empty file)")
    bad = np.flatnonzero(~np.isfinite(vertices).all(axis=1))
    if bad.size:
        raise InputError(path, f"vertex {bad[0]} has non-finite coordinates {vertices[bad[0]].tolist()}")
    if faces.size and (faces.min() < 0 or faces.max() >= vertices.shape[0]):
        raise InputError(path, f"face indices out of range 0..{vertices.shape[0] - 1}")
    normals = None
    if raw is not None:
        length = np.linalg.norm(raw, axis=1)
        bad = np.flatnonzero(~np.isfinite(length))
        if bad.size:
            raise InputError(path, f"{bad.size} stored vertex normal(s) are non-finite (first at vertex {bad[0]})")
        zero = length == 0
        if zero.all():
            log.warning("%s: every stored vertex normal is zero: read as a mesh without normals", path)
        else:
            if zero.any():
                log.warning("%s: %d stored vertex normal(s) are zero (first at vertex %d): those vertices have "
                            "no normal", path, int(zero.sum()), int(np.flatnonzero(zero)[0]))
            normals = raw / np.where(zero, 1.0, length)[:, None]
    return TriMesh(vertices, faces, normals)


def _polygons_triangulated(path: Path, faces: int, polygons: int | None, triangles: int) -> None:
    """Warn that the connectivity is not the file's: its polygons became triangles."""
    if polygons is None or polygons:
        which = "some are polygons" if polygons is None else f"{polygons} with more than 3 corners"
        log.warning("%s: of its %d faces %s; fan-triangulated into %d triangles, as outputs are written",
                    path, faces, which, triangles)


def _read_off(path: Path):
    """Strict OFF / NOFF reader (Open3D's returns uninitialised values for a truncated
    file). Accepts comments, the counts on the keyword's line, colours after the
    coordinates, and polygons (fan-triangulated)."""
    with open(path, encoding="utf-8", errors="replace") as fh:
        lines = [ln.split("#", 1)[0].split() for ln in fh]
    lines = [(no, t) for no, t in enumerate(lines, start=1) if t]
    if not lines or not lines[0][1][0].upper().endswith("OFF"):
        raise InputError(path, "not an OFF file (first keyword must be OFF, NOFF, COFF, ...)")
    keyword = lines[0][1][0].upper()
    has_normals = keyword.startswith("N") or keyword.startswith("CN")
    rest = lines[0][1][1:]
    pos = 1
    if not rest:
        if len(lines) < 2:
            raise InputError(path, "missing the line of counts (vertices faces edges)")
        rest, pos = lines[1][1], 2
    try:
        nv, nf = int(rest[0]), int(rest[1])
    except (ValueError, IndexError):
        raise InputError(path, f"bad counts line {' '.join(rest)!r} (expected: vertices faces edges)") from None
    if nv < 0 or nf < 0:
        raise InputError(path, f"negative counts {nv} {nf}")
    if len(lines) < pos + nv + nf:
        raise InputError(path, f"truncated: header announces {nv} vertices and {nf} faces, "
                               f"file has {len(lines) - pos} data lines")
    width = 6 if has_normals else 3
    data = np.empty((nv, width))
    for k in range(nv):
        no, tok = lines[pos + k]
        if len(tok) < width:
            raise InputError(path, f"line {no}: expected {width} numbers for a vertex, got {len(tok)}")
        try:
            data[k] = [float(t) for t in tok[:width]]
        except ValueError:
            raise InputError(path, f"line {no}: not a number in {' '.join(tok)!r}") from None
    tris = []
    polygons = 0
    for k in range(nf):
        no, tok = lines[pos + nv + k]
        try:
            count = int(tok[0])
            idx = [int(t) for t in tok[1:1 + count]]
        except ValueError:
            raise InputError(path, f"line {no}: bad face {' '.join(tok)!r}") from None
        if count < 3 or len(idx) != count:
            raise InputError(path, f"line {no}: a face needs a count >= 3 and that many indices")
        tris.extend((idx[0], idx[j], idx[j + 1]) for j in range(1, count - 1))
        polygons += count > 3
    faces = np.asarray(tris, np.int64).reshape(-1, 3)
    _polygons_triangulated(path, nf, polygons, len(faces))
    return data[:, :3].copy(), faces, (data[:, 3:6].copy() if has_normals else None)


def _read_obj(path: Path):
    """OBJ through PyMeshLab, which keeps the file's vertex order (Open3D's reader
    renumbers vertices by first use in the faces). Normals only if the file has ``vn``."""
    ml = require("pymeshlab", "reading .obj meshes")
    ms = ml.MeshSet()
    try:
        ms.load_new_mesh(str(path))
    except ml.PyMeshLabException as exc:
        detail = " ".join(str(exc).split())
        raise InputError(path, f"not a readable OBJ mesh ({detail})") from None
    m = ms.current_mesh()
    vertices = np.array(m.vertex_matrix(), np.float64)
    faces = np.array(m.face_matrix(), np.int64).reshape(-1, 3)
    # PyMeshLab cleans as it reads: it drops vertices with non-finite coordinates (and
    # renumbers the rest) and faces with out-of-range or repeated indices, silently; count
    # what the file holds and refuse what it did not keep
    n_v = n_vn = n_tri = n_poly = n_faces = 0
    with open(path, encoding="utf-8", errors="replace") as fh:
        for number, line in enumerate(fh, 1):
            if line.startswith("v "):
                xyz = line.split()[1:4]
                try:
                    ok = len(xyz) == 3 and all(math.isfinite(float(t)) for t in xyz)
                except ValueError:
                    ok = False
                if not ok:
                    raise InputError(path, f"line {number}: vertex {n_v} has no three finite coordinates")
                n_v += 1
            elif line.startswith("vn "):
                n_vn += 1
            elif line.startswith("f "):
                corners = len(line.split()) - 1
                n_tri += max(corners - 2, 0)  # a polygon of k corners: k - 2 triangles
                n_poly += corners > 3
                n_faces += 1
    if len(vertices) != n_v:
        raise InputError(path, f"holds {n_v} vertices, the reader kept {len(vertices)}")
    if len(faces) != n_tri:
        raise InputError(path, f"{n_tri - len(faces)} of its {n_tri} triangles were dropped by the reader "
                               "(vertex indices out of range, or a face repeating a vertex)")
    _polygons_triangulated(path, n_faces, n_poly, n_tri)
    raw = None
    if n_vn and n_vn != n_v:
        log.warning("%s: its %d normals are given per face corner, not per vertex (%d vertices): ignored",
                    path, n_vn, n_v)
    elif n_vn:
        raw = np.array(m.vertex_normal_matrix(), np.float64)
    return vertices, faces, raw


def _write_text_mesh(fh, suffix: str, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None):
    if suffix == ".off":
        fh.write("NOFF\n" if normals is not None else "OFF\n")
        fh.write(f"{len(vertices)} {len(faces)} 0\n")
        rows = vertices if normals is None else np.hstack([vertices, normals])
        np.savetxt(fh, rows, fmt="%.17g")
        if len(faces):
            np.savetxt(fh, np.hstack([np.full((len(faces), 1), 3), faces]), fmt="%d")
    else:  # .obj
        fh.write("# written by mlspipe\n")
        np.savetxt(fh, vertices, fmt="v %.17g %.17g %.17g")
        if normals is not None:
            np.savetxt(fh, normals, fmt="vn %.17g %.17g %.17g")
            np.savetxt(fh, np.repeat(faces + 1, 2, axis=1), fmt="f %d//%d %d//%d %d//%d")
        elif len(faces):
            np.savetxt(fh, faces + 1, fmt="f %d %d %d")


def write_mesh(path: PathType, vertices: FloatArray, faces: np.ndarray, normals: FloatArray | None = None) -> None:
    """Write a triangle mesh; the format follows the extension (``.off``, ``.ply``, ``.obj``).

    ``.off`` (NOFF when normals are given) and ``.obj`` are written here with 17
    significant digits (Open3D's writers keep only 6); ``.ply`` is Open3D's binary
    PLY with float64 coordinates. Connectivity is written as given.

    Raises
    ------
    ValueError
        Unknown extension, wrong shapes, face indices out of range or non-finite values.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_FORMATS:
        raise ValueError(f"{path}: unknown mesh format {suffix!r} (known: {', '.join(MESH_FORMATS)})")
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices must have shape (n, 3), got {vertices.shape}")
    if not np.isfinite(vertices).all():
        raise ValueError("vertices must be finite (refusing to write NaN or inf)")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"faces must index vertices 0..{len(vertices) - 1}")
    if normals is not None:
        normals = np.asarray(normals, np.float64)
        if normals.shape != vertices.shape or not np.isfinite(normals).all():
            raise ValueError(f"normals must be finite with shape {vertices.shape}, got {normals.shape}")
    with atomic_path(path) as tmp:
        if suffix == ".ply":
            o3d = require("open3d", "writing .ply meshes")
            mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices),
                                             o3d.utility.Vector3iVector(faces.astype(np.int32)))
            if normals is not None:
                mesh.vertex_normals = o3d.utility.Vector3dVector(normals)
            with _quiet_open3d(o3d):
                ok = o3d.io.write_triangle_mesh(str(tmp), mesh, write_ascii=False, compressed=False,
                                                write_vertex_normals=normals is not None,
                                                write_vertex_colors=False, write_triangle_uvs=False)
            if not ok:
                raise OSError(f"{path}: Open3D failed to write the mesh")
        else:
            with open(tmp, "w", encoding="ascii") as fh:
                _write_text_mesh(fh, suffix, vertices, faces, normals)


# --- images and MLS handles ------------------------------------------------------------------

#: Image file extensions :func:`read_image` and :func:`write_image` accept (through OpenCV).
IMAGE_FORMATS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
#: Formats that hold only 8 bits per channel (OpenCV would saturate 16-bit values to 255).
EIGHT_BIT_FORMATS = (".jpg", ".jpeg", ".bmp", ".webp")
_HANDLE_KEYS = ("source", "target", "segments", "description", "comment")


#: EXIF orientation (TIFF tag 274) -> how the stored pixels are turned to be shown, on
#: (rows, columns, ...) arrays: 2 mirrors left-right, 3 turns half round, 4 mirrors top to
#: bottom, 5 transposes, 6 turns a quarter clockwise, 7 transverses, 8 a quarter anticlockwise
#: (OpenCV's own turns of images without alpha, checked in the tests).
_EXIF_TURNS = {
    1: lambda a: a,
    2: lambda a: a[:, ::-1],
    3: lambda a: a[::-1, ::-1],
    4: lambda a: a[::-1],
    5: lambda a: a.swapaxes(0, 1),
    6: lambda a: np.rot90(a, -1),
    7: lambda a: a[::-1, ::-1].swapaxes(0, 1),
    8: lambda a: np.rot90(a, 1),
}


def _exif_orientation(path: Path) -> int:
    """The EXIF orientation of an image file, 1 where it has none, read by Pillow (which
    opens the file lazily: the header and the EXIF block, not the pixels where the format
    keeps them apart)."""
    Image = require("PIL.Image", "the EXIF orientation of images with alpha")
    try:
        with Image.open(path) as im:
            value = int(im.getexif().get(0x0112, 1))
    except (OSError, ValueError, TypeError, SyntaxError, Image.DecompressionBombError):
        return 1  # a file OpenCV decodes and Pillow does not: as stored, as before
    return value if value in _EXIF_TURNS else 1


def read_image(path: PathType) -> np.ndarray:
    """Read an image as ``(H, W)`` grey, ``(H, W, 3)`` RGB or ``(H, W, 4)`` RGBA (uint8 or uint16).

    Images are turned as their EXIF orientation says, as viewers show them. OpenCV keeps
    an alpha channel of a PNG or WebP image only by ignoring the orientation, so for those
    the orientation is read with Pillow and applied here. (A TIFF with unassociated alpha
    comes from OpenCV with its colours premultiplied by alpha; it is returned as decoded.)

    Raises
    ------
    InputError
        Missing file, unknown extension, or a file OpenCV cannot decode.
    """
    path = Path(path)
    _check_exists(path)
    if path.suffix.lower() not in IMAGE_FORMATS:
        raise InputError(path, f"unknown image format {path.suffix!r} (known: {', '.join(IMAGE_FORMATS)})")
    cv2 = require("cv2", "reading images")
    data = np.fromfile(path, dtype=np.uint8)
    # IMREAD_UNCHANGED keeps alpha but ignores the EXIF orientation, which every viewer
    # applies (a phone's portrait JPEG is stored sideways); the other flags apply it, so
    # that handles picked on the image as shown land where they were picked. Formats
    # without alpha are decoded once, with it; the others again where they had no alpha.
    shown_flags = cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR
    no_alpha = path.suffix.lower() in (".jpg", ".jpeg", ".bmp")
    image = cv2.imdecode(data, shown_flags if no_alpha else cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise InputError(path, "not a readable image (OpenCV could not decode it)")
    if not no_alpha and (image.ndim == 2 or image.shape[2] < 4):
        shown = cv2.imdecode(data, shown_flags)
        if shown is not None and shown.dtype == image.dtype and shown.ndim == image.ndim:
            image = shown
    elif image.ndim == 3 and image.shape[2] == 4 and path.suffix.lower() in (".png", ".webp"):
        # (a TIFF comes turned from OpenCV's decoder already, alpha and all: libtiff's RGBA
        # interface applies the orientation tag)
        image = _EXIF_TURNS[_exif_orientation(path)](image)
    if image.dtype not in (np.uint8, np.uint16):
        raise InputError(path, f"unsupported pixel type {image.dtype} (8- or 16-bit images only)")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    if image.ndim == 3:
        code = {3: cv2.COLOR_BGR2RGB, 4: cv2.COLOR_BGRA2RGBA}.get(image.shape[2])
        if code is None:
            raise InputError(path, f"unsupported number of channels {image.shape[2]} (1, 3 or 4)")
        image = cv2.cvtColor(image, code)
    return np.ascontiguousarray(image)


def check_image_format(path: PathType, dtype=np.uint8) -> None:
    """Refuse an image path whose format is unknown, or that cannot hold ``dtype``
    (16-bit images need .png or .tif): checked before any work by the commands."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in IMAGE_FORMATS:
        raise ValueError(f"{path}: unknown image format {path.suffix!r} (known: {', '.join(IMAGE_FORMATS)})")
    if np.dtype(dtype) == np.uint16 and suffix in EIGHT_BIT_FORMATS:
        raise ValueError(f"{path}: {path.suffix} holds 8 bits per channel and the image is 16-bit; "
                         "write .png or .tif to keep it")


def write_image(path: PathType, image: np.ndarray) -> None:
    """Write a grey, RGB or RGBA image (uint8 or uint16), atomically."""
    image = np.asarray(image)
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
        raise ValueError(f"image must be (H, W), (H, W, 3) or (H, W, 4), got {image.shape}")
    if image.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"image must be uint8 or uint16, got {image.dtype}")
    path = Path(path)
    check_image_format(path, image.dtype)
    cv2 = require("cv2", "writing images")
    if image.ndim == 3 and image.shape[2] == 4 and path.suffix.lower() in (".jpg", ".jpeg", ".bmp"):
        log.warning("%s: %s keeps no alpha channel; the transparency is dropped (write .png or .tif to keep it)",
                    path, path.suffix)
    if image.ndim == 3 and image.shape[2] in (3, 4):
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR if image.shape[2] == 3 else cv2.COLOR_RGBA2BGRA)
    with atomic_path(path) as tmp:
        ok, buf = cv2.imencode(path.suffix, image)
        if not ok:
            raise ValueError(f"{path}: OpenCV could not encode the image as {path.suffix}")
        buf.tofile(tmp)


class Handles(NamedTuple):
    """MLS handles read from a JSON file (x, y pixel coordinates).

    Attributes
    ----------
    source, target : (n, 2) float64 ndarray
        Point handles ``p_i -> q_i`` (n may be 0 when there are segments).
    segments, target_segments : (k, 2, 2) float64 ndarray
        Line-segment handles ``[[ax, ay], [bx, by]] -> [[cx, cy], [dx, dy]]`` (k may be 0).
    """

    source: FloatArray
    target: FloatArray
    segments: FloatArray
    target_segments: FloatArray


def _first_non_number(value) -> tuple | None:
    """The first element of nested lists that is not a JSON number, as a 1-tuple (it may be
    null, i.e. None; true and false are not numbers either, nor are strings, which numpy
    would convert), or None if there is none."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, list):
            stack.extend(reversed(v))
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            return (v,)
    return None


def _json_array(path: Path, value, where: str, shape_tail: tuple[int, ...]) -> np.ndarray:
    want = "[[x, y], ...]" if shape_tail == (2,) else "[[[ax, ay], [bx, by]], ...]"
    if not isinstance(value, list):
        raise InputError(path, f"{where} must be a list {want}, got {type(value).__name__}")
    bad = _first_non_number(value)
    if bad is not None:
        raise InputError(path, f"{where} must be a list {want} of numbers; found {json.dumps(bad[0])[:40]}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except OverflowError:
        raise InputError(path, f"{where} holds an integer too large for a float") from None
    except (ValueError, TypeError):  # ragged lists
        raise InputError(path, f"{where} must be a list {want} of numbers") from None
    if arr.size == 0:
        return np.zeros((0,) + shape_tail)
    if arr.shape[1:] != shape_tail:
        raise InputError(path, f"{where} must be a list {want}; got an array of shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1))
    if bad.size:
        raise InputError(path, f"{where}[{bad[0]}] is not finite: {arr[bad[0]].tolist()}")
    return np.ascontiguousarray(arr)


def read_handles(path: PathType) -> Handles:
    """Read MLS handles from JSON.

    The file is ``{"source": [[x, y], ...], "target": [[x, y], ...]}`` with an optional
    ``"segments": {"source": [[[x, y], [x, y]], ...], "target": [...]}`` and optional
    ``"description"``/``"comment"`` strings. Coordinates are pixels, x to the right,
    y down, the centre of the top-left pixel at (0, 0); sub-pixel values and positions
    outside the image are allowed.

    Raises
    ------
    InputError
        Missing file, invalid JSON, unknown keys, wrong shapes, coordinates that are not
        numbers (strings, true, false), non-finite or too large numbers,
        mismatched source/target counts, duplicate source handles or segments,
        zero-length segments, a description or comment that is not a string, or no
        handle at all.
    """
    path = Path(path)
    _check_exists(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise InputError(path, "not a UTF-8 text file") from None
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    if not isinstance(data, dict):
        raise InputError(path, f"must hold a JSON object with 'source' and 'target', got {type(data).__name__}")
    unknown = sorted(set(data) - set(_HANDLE_KEYS))
    if unknown:
        raise InputError(path, f"unknown key(s) {', '.join(map(repr, unknown))} (known: {', '.join(_HANDLE_KEYS)})")
    for key in ("description", "comment"):
        if key in data and not isinstance(data[key], str):
            raise InputError(path, f"{key} must be a string, got {type(data[key]).__name__}")
    if "segments" not in data:
        missing = [k for k in ("source", "target") if k not in data]
        if missing:
            raise InputError(path, f"missing key(s) {', '.join(map(repr, missing))}")
    p = _json_array(path, data.get("source", []), "source", (2,))
    q = _json_array(path, data.get("target", []), "target", (2,))
    if p.shape != q.shape:
        raise InputError(path, f"source has {len(p)} handle(s) but target has {len(q)}")
    s = t = np.zeros((0, 2, 2))
    if "segments" in data:
        seg = data["segments"]
        if not isinstance(seg, dict) or set(seg) != {"source", "target"}:
            raise InputError(path, "segments must be an object {\"source\": [...], \"target\": [...]}")
        s = _json_array(path, seg["source"], "segments.source", (2, 2))
        t = _json_array(path, seg["target"], "segments.target", (2, 2))
        if s.shape != t.shape:
            raise InputError(path, f"segments.source has {len(s)} segment(s) but segments.target has {len(t)}")
    if len(p) + len(s) == 0:
        raise InputError(path, "has no handles (source is empty and there are no segments)")
    from .warp import check_handles

    try:
        check_handles(p, q, segments=s, target_segments=t, method="rigid")
    except ValueError as exc:
        raise InputError(path, str(exc)) from None
    return Handles(p, q, s, t)


def write_handles(path: PathType, handles: Handles, *, description: str | None = None) -> None:
    """Write handles as JSON (the format :func:`read_handles` reads), atomically."""
    p, q, s, t = (np.asarray(a, np.float64) for a in handles)
    data: dict = {}
    if description:
        data["description"] = description
    data["source"] = p.reshape(-1, 2).tolist()
    data["target"] = q.reshape(-1, 2).tolist()
    if s.size:
        data["segments"] = {"source": s.reshape(-1, 2, 2).tolist(), "target": t.reshape(-1, 2, 2).tolist()}
    def rows(values, indent):  # one handle per line
        if not values:
            return "[]"
        pad = " " * indent
        return "[\n" + ",\n".join(pad + "  " + json.dumps(v) for v in values) + "\n" + pad + "]"

    parts = [f'  "description": {json.dumps(description)}'] if description else []
    parts += [f'  "source": {rows(data["source"], 2)}', f'  "target": {rows(data["target"], 2)}']
    if "segments" in data:
        seg = data["segments"]
        parts.append(f'  "segments": {{\n    "source": {rows(seg["source"], 4)},\n'
                     f'    "target": {rows(seg["target"], 4)}\n  }}')
    with atomic_path(path) as tmp:
        tmp.write_text("{\n" + ",\n".join(parts) + "\n}\n", encoding="utf-8")
