"""Mesh smoothing by MLS projection (exercise 1.3 and 1.4), and the meshes it is tested on.

The main entry point is :func:`smooth`: it takes a mesh as numpy arrays, an
``open3d.geometry.TriangleMesh``, a ``pymeshlab.Mesh`` or a
:class:`~mlspipe.io.TriMesh`, and returns the same kind with every vertex moved
``iterations`` times onto the MLS surface of the *original* vertices and normals: by
``v <- v - f(v) grad f(v)`` when σ is given, onto the sphere fitted at the vertex in
the automatic mode (``docs/derivations.md``). Connectivity is never changed.

Defaults (:func:`auto_parameters`), measured on the pymeshlab bunny with Gaussian
noise of 0.5% of the bounding-box diagonal (``docs/meshes.md``):

* σ = 2.5 mean edge lengths, 8 iterations, when σ is not given, and then the
  projection onto spheres fitted at each vertex (APSS, :data:`AUTO_METHOD`) instead of
  the exercise's constant fit (``method="imls"``, the default when σ is given): the
  same recipe with the constant fit ends 6% further from the clean bunny;
* normals: when σ is given, the file's normals if it has them (renormalised),
  else area-weighted face normals; when σ is not given, ``"refined"`` normals:
  face normals diffused over the mesh at a scale of 4 mean edge lengths, used
  for a first projection (σ = 2 edge lengths, 5 iterations), whose result's
  normals (diffused at 3 edge lengths) then define f for the real projection;
* bias correction (on with ``"refined"`` normals): the constant-fit IMLS
  surface of a curved shape lies outside it by about σ²H/2 (H the mean curvature),
  and noisy samples lie s²H outside it themselves (s the noise per axis); a sphere
  fit has no offset on spheres, but still smooths away detail and sees the
  samples' own offset. The offset is measured by projecting the smoothed mesh
  onto its own MLS surface at 1.6 σ, taken along the normal, scaled back by
  (1/1.6)², multiplied by 1 + 2s²/σ² (s estimated from the projection distances)
  and subtracted, clipped to 0.25 σ per vertex (:func:`_bias_offset`).

Method registry: :data:`METHODS` maps a name to a projection function with the
signature of :func:`project_imls`; the sphere fit is ``"apss"``, RIMLS ``"rimls"``.
"""

from __future__ import annotations

import logging
import math
from typing import Any, Callable, NamedTuple

import numpy as np

from ._typing import ArrayLike, BoolArray, FloatArray
from .io import TriMesh
from .kernels import mesh as _mesh

__all__ = ["MeshArrays", "SmoothResult", "as_arrays", "like", "mean_edge_length", "mesh_scale", "vertex_normals",
           "diffuse_normals", "auto_parameters", "smooth", "smooth_arrays", "project_imls", "project_apss",
           "project_rimls", "METHODS", "AUTO_METHOD", "default_method", "NORMAL_MODES", "add_noise",
           "make_primitive", "PRIMITIVES", "noisy_primitive"]

log = logging.getLogger(__name__)

#: How f's normals are obtained (see :func:`smooth_arrays`).
NORMAL_MODES = ("auto", "file", "faces", "smoothed", "refined")


class MeshArrays(NamedTuple):
    """A mesh as arrays: vertices (n, 3) float64, faces (m, 3) int64, normals (n, 3) or None."""

    vertices: FloatArray
    faces: np.ndarray
    normals: FloatArray | None


class SmoothResult(NamedTuple):
    """What :func:`smooth_arrays` returns.

    Attributes
    ----------
    vertices : (n, 3) float64 ndarray
        Smoothed positions (same order as the input).
    normals : (n, 3) float64 ndarray
        Unit normals of the smoothed mesh (area-weighted from the faces; the
        normals that defined f where the mesh has no faces); zero rows at vertices
        that have none (unreferenced, only on zero-area faces, no stored normal).
    info : dict
        Parameters used and counts: ``sigma``, ``iterations``, ``normals``,
        ``mean_edge``, ``undefined`` (vertices that stayed put because no sample
        was within reach), ``researched`` and ``relisted`` (queries searched again, and new
        local lists made without a search, :class:`mlspipe.mls.IMLSProjection`),
        ``bias_correction`` (as applied), ``method``, ``folded`` (faces of the result whose
        normal points against the normals that defined f at their corners; a warning
        is logged above 0.5% of the faces); ``welded`` where vertices at one
        position were merged for the computation (normals from the faces; the other
        counts are then of the merged positions).
    """

    vertices: FloatArray
    normals: FloatArray
    info: dict


# --- conversions ------------------------------------------------------------------------

def as_arrays(mesh: Any) -> MeshArrays:
    """Arrays of a mesh given as :class:`~mlspipe.io.TriMesh`, ``(V, F)`` or ``(V, F, N)``,
    ``open3d.geometry.TriangleMesh`` or ``pymeshlab.Mesh``.

    Normals are returned only where the object carries vertex normals that were set
    on purpose: a TriMesh's or tuple's ``N``, an Open3D mesh's ``vertex_normals``.
    A ``pymeshlab.Mesh`` always has (computed) vertex normals, so they are not used.
    """
    if isinstance(mesh, TriMesh):
        v, f, n = mesh
    elif isinstance(mesh, tuple) and len(mesh) in (2, 3):
        v, f = mesh[0], mesh[1]
        n = mesh[2] if len(mesh) == 3 else None
    elif type(mesh).__module__.startswith("open3d"):
        v = np.asarray(mesh.vertices)
        f = np.asarray(mesh.triangles)
        n = np.asarray(mesh.vertex_normals) if mesh.has_vertex_normals() else None
    elif type(mesh).__module__.startswith("pymeshlab"):
        v = mesh.vertex_matrix()
        f = mesh.face_matrix()
        n = None
    else:
        raise TypeError(f"unsupported mesh type {type(mesh).__name__}: give (V, F), (V, F, N), a TriMesh, "
                        "an open3d.geometry.TriangleMesh or a pymeshlab.Mesh")
    v = np.array(v, np.float64)
    f = np.array(f, np.int64).reshape(-1, 3)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise ValueError(f"vertices must have shape (n, 3) with n >= 1, got {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError("vertices must be finite")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"faces must index vertices 0..{len(v) - 1}")
    if n is not None:
        n = np.array(n, np.float64)
        if n.shape != v.shape:
            raise ValueError(f"normals must have shape {v.shape}, got {n.shape}")
    return MeshArrays(v, f, n)


def like(mesh: Any, vertices: FloatArray, normals: FloatArray | None = None):
    """A mesh of the same kind as ``mesh`` with new vertex positions (and normals).

    The input object is never modified.
    """
    if isinstance(mesh, TriMesh):
        return TriMesh(vertices, mesh.faces.copy(), normals)
    if isinstance(mesh, MeshArrays):
        return MeshArrays(vertices, np.array(mesh.faces, np.int64).reshape(-1, 3), normals)
    if isinstance(mesh, tuple):
        out = (vertices, np.array(mesh[1], np.int64).reshape(-1, 3).copy())
        return out + ((normals,) if len(mesh) == 3 else ())
    if type(mesh).__module__.startswith("open3d"):
        import open3d as o3d

        out = o3d.geometry.TriangleMesh(mesh)  # copy (colours, UVs kept)
        out.vertices = o3d.utility.Vector3dVector(vertices)
        if normals is not None:
            out.vertex_normals = o3d.utility.Vector3dVector(normals)
        if out.has_triangle_normals():  # the input's would describe the old geometry
            out.compute_triangle_normals()
        return out
    if type(mesh).__module__.startswith("pymeshlab"):
        import pymeshlab as ml

        kw = dict(vertex_matrix=vertices, face_matrix=np.asarray(mesh.face_matrix(), np.int32))
        return ml.Mesh(**kw)
    raise TypeError(f"unsupported mesh type {type(mesh).__name__}")


# --- mesh quantities ----------------------------------------------------------------------

def _is_mesh_object(obj: Any) -> bool:
    """A mesh :func:`as_arrays` takes, not a vertex array: an Open3D or PyMeshLab mesh, a
    TriMesh or MeshArrays, or a ``(V, F)`` / ``(V, F, N)`` tuple whose first item is 2-D
    (a tuple of points is vertices)."""
    if isinstance(obj, (TriMesh, MeshArrays)) or type(obj).__module__.startswith(("open3d", "pymeshlab")):
        return True
    return isinstance(obj, tuple) and len(obj) in (2, 3) and np.ndim(obj[0]) == 2


def _vertices_faces(vertices: Any, faces: Any) -> tuple[FloatArray, np.ndarray]:
    """``(vertices, faces)`` as arrays; with ``faces`` None, ``vertices`` is any mesh that
    :func:`as_arrays` takes."""
    if faces is None:
        if not _is_mesh_object(vertices):
            raise ValueError("faces: required when vertices is an array (or pass a mesh object alone)")
        m = as_arrays(vertices)
        return m.vertices, m.faces
    return np.asarray(vertices, np.float64), np.asarray(faces, np.int64).reshape(-1, 3)


def _sorted_unique(keys: np.ndarray) -> np.ndarray:
    """``np.unique`` of int64 keys by a sort and a mask (numpy 2.4's own took 1.65 s for
    2.7M keys here, this 0.04 s)."""
    keys = np.sort(keys)
    return keys[np.r_[True, keys[1:] != keys[:-1]]] if keys.size else keys


def _edge_keys(faces: np.ndarray, n: int) -> np.ndarray:
    """Each face side as one int64 key ``lo * n + hi`` of its two vertices (an edge shared by
    two faces appears twice; about 50x faster to deduplicate on 1M faces than
    ``np.unique(axis=0)`` on the sorted pairs)."""
    f = np.asarray(faces, np.int64)
    g = np.roll(f, -1, axis=1)
    return (np.minimum(f, g) * n + np.maximum(f, g)).ravel()


def mean_edge_length(vertices: ArrayLike, faces: ArrayLike | None = None) -> float:
    """Mean length of the mesh's edges (each undirected edge counted once).

    ``vertices`` (n, 3) and ``faces`` (m, 3), or a mesh object alone (Open3D, PyMeshLab,
    TriMesh, ``(V, F)``). Raises ``ValueError`` for a mesh without faces or with only
    degenerate edges.
    """
    v, f = _vertices_faces(vertices, faces)
    if f.size == 0:
        raise ValueError("the mesh has no faces, so no edge length to derive a scale from; give sigma")
    n = max(len(v), 1)
    a, b = np.divmod(_sorted_unique(_edge_keys(f, n)), n)  # each undirected edge once
    length = float(np.linalg.norm(v[a] - v[b], axis=1).mean())
    if not length > 0:
        raise ValueError("all edges have zero length")
    return length


def mesh_scale(vertices: ArrayLike, faces: ArrayLike | None = None, *, relax_steps: int = 3) -> float:
    """Mean edge length, robust to vertex noise: measured after ``relax_steps`` steps of
    uniform 1-ring averaging of the positions.

    Noise lengthens edges (by about 6 noise variances in the squared length: on the
    bunny with 0.5%-diagonal noise the raw mean edge is 2.0x the clean one); three
    averaging steps bring it back within 1-2% of the clean mean edge, and change a
    clean mesh's by 2%. Arrays or a mesh object alone, as :func:`mean_edge_length`.
    """
    v, f = _vertices_faces(vertices, faces)
    if f.size == 0:
        return mean_edge_length(v, f)
    a = _adjacency(len(v), f)
    deg = np.asarray(a.sum(axis=1)).ravel()
    x = v
    for _ in range(int(relax_steps)):
        x = (a @ x) / deg[:, None]
    return mean_edge_length(x, f)


def _scale_if_any(v: FloatArray, f: np.ndarray) -> float | None:
    """:func:`mesh_scale`, or the plain mean edge where the averaging collapses a tiny mesh
    (a single triangle or tetrahedron), or None without faces or non-zero edges: an
    explicit sigma needs no scale."""
    if not f.size:
        return None
    for scale in (mesh_scale, mean_edge_length):
        try:
            return scale(v, f)
        except ValueError:
            pass
    return None


def vertex_normals(vertices: ArrayLike, faces: ArrayLike | None = None) -> tuple[FloatArray, np.ndarray]:
    """Area-weighted unit vertex normals from the faces.

    Parameters
    ----------
    vertices : (n, 3) array_like, or a mesh object
        With ``faces`` None, any mesh :func:`as_arrays` takes (Open3D, PyMeshLab,
        TriMesh, ``(V, F)``); its own normals are not used.
    faces : (m, 3) array_like, optional

    Returns
    -------
    normals : (n, 3) float64 ndarray
        Zero rows where a vertex touches no face of non-zero area.
    valid : (n,) bool ndarray
        Where the normal is defined.
    """
    v, f = _vertices_faces(vertices, faces)
    v = np.ascontiguousarray(v)
    f = np.ascontiguousarray(f)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"faces must index the {len(v)} vertices, got indices {f.min()}..{f.max()}")
    n = np.zeros((len(v), 3))
    if f.size:
        _mesh.area_weighted_normal_sums(v, f, n)
    length = np.linalg.norm(n, axis=1)
    valid = length > 0
    n[valid] /= length[valid, None]
    return n, valid


def _adjacency(n: int, faces: np.ndarray, *, itself: bool = True):
    """(n, n) CSR matrix of ones: each vertex's 1-ring, and with ``itself`` the vertex."""
    import scipy.sparse as sp

    # each pair once (an edge shared by two faces counts once): one int64 key row * n + col
    # per directed pair, deduplicated, is already CSR order (about 2x faster than scipy's
    # COO conversion with duplicates)
    f = faces.ravel()
    g = np.roll(faces, -1, axis=1).ravel()
    own = np.arange(n) if itself else np.zeros(0, np.int64)
    rows, cols = np.divmod(_sorted_unique(np.concatenate([f * n + g, g * n + f, own * n + own])), n)
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    return sp.csr_matrix((np.ones(cols.size), cols, indptr), shape=(n, n))


def diffuse_normals(normals: ArrayLike, faces: ArrayLike, *, scale: float, mean_edge: float,
                    valid: np.ndarray | None = None) -> FloatArray:
    """Smooth vertex normals over the mesh at a given length scale.

    Repeated averaging over each vertex and its 1-ring (uniform weights) is a
    discrete diffusion; ``ceil(1.2 (scale / mean_edge)^2)`` steps give about the
    spread of the Gaussian ``exp(-r^2/scale^2)`` (each step adds a variance of
    about 0.43 mean edge lengths squared per axis). Cost: linear in the mesh
    size per step, no neighbour search. Rows not ``valid`` neither contribute
    nor change.
    """
    n = np.array(normals, np.float64)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    if f.size == 0 or scale <= 0:
        return n
    steps = int(math.ceil(1.2 * (scale / mean_edge) ** 2))
    a = _adjacency(len(n), f)
    ok = np.ones(len(n), bool) if valid is None else np.asarray(valid, bool)
    out = np.where(ok[:, None], n, 0.0)
    for _ in range(steps):
        out = a @ out
        length = np.linalg.norm(out, axis=1)
        good = length > 0
        out[good] /= length[good, None]
    # rows that are not valid, or that cancelled out, keep what they had
    keep = ~ok | ~(np.linalg.norm(out, axis=1) > 0)
    out[keep] = n[keep]
    return out


# --- projection methods -------------------------------------------------------------------

def project_imls(points: FloatArray, normals: FloatArray, queries: FloatArray, *, sigma: float,
                 iterations: int, cutoff: float = 3.0, progress: bool = False, **_unused):
    """Project ``queries`` onto the IMLS surface of ``points``/``normals``
    (:meth:`mlspipe.mls.IMLSSurface.project`). Returns its ``IMLSProjection``."""
    from .mls import IMLSSurface

    return IMLSSurface(points, normals, sigma=sigma, cutoff=cutoff).project(
        queries, iterations=iterations, progress=progress)


def project_apss(points: FloatArray, normals: FloatArray, queries: FloatArray, *, sigma: float,
                 iterations: int, cutoff: float = 3.0, progress: bool = False, spherical: float = 1.0, **_unused):
    """Project ``queries`` onto the APSS surface (sphere fits) of ``points``/``normals``
    (:meth:`mlspipe.mls.APSSSurface.project`). Returns its ``IMLSProjection``."""
    from .mls import APSSSurface

    return APSSSurface(points, normals, sigma=sigma, cutoff=cutoff, spherical=spherical).project(
        queries, iterations=iterations, progress=progress)


def project_rimls(points: FloatArray, normals: FloatArray, queries: FloatArray, *, sigma: float | None = None,
                  iterations: int = 1, cutoff: float = 3.0, progress: bool = False, max_iters: int | None = None,
                  normal_filter: bool | dict = True, **options):
    """Project ``queries`` onto the RIMLS surface of ``points``/``normals``
    (:func:`mlspipe.mls.rimls_smoothing_surface`): ``iterations`` passes of at most
    ``max_iters`` steps each. ``sigma`` None is RIMLS's data-scaled default (2 mean
    spacings). Returns the last pass's :class:`~mlspipe.mls.Projection`."""
    from .mls import rimls_smoothing_surface

    surf = rimls_smoothing_surface(points, normals, normal_filter=normal_filter, sigma=sigma, cutoff=cutoff,
                                   **options)
    cur = queries
    last = None
    for k in range(max(1, int(iterations))):
        last = surf.project(cur, max_iters=max_iters)
        cur = last.positions
        if progress:
            log.info("RIMLS pass %d: %d of %d converged", k + 1, int(last.converged.sum()), len(cur))
    return last


#: Projection methods by name: ``fn(points, normals, queries, *, sigma, iterations, **options)``
#: returning an object with ``positions`` and ``defined`` (as :class:`mlspipe.mls.Projection`
#: and :class:`mlspipe.mls.IMLSProjection`; ``researched`` is optional). For ``imls`` and
#: ``apss`` ``iterations`` are projection steps; for ``rimls`` they are passes over the
#: vertices (each of at most ``max_iters`` steps, MeshLab's MaxProjectionIters).
METHODS: dict[str, Callable[..., Any]] = {"imls": project_imls, "apss": project_apss, "rimls": project_rimls}

#: The projection of the automatic mode (no sigma given) when ``method`` is not given.
AUTO_METHOD = "apss"


def default_method(method: str | None, *, automatic: bool) -> str:
    """The projection :func:`smooth` runs: ``method``, or if it is None :data:`AUTO_METHOD`
    in the automatic mode (no sigma given) and ``"imls"`` otherwise."""
    if method is not None:
        return method
    return AUTO_METHOD if automatic else "imls"


class AutoParameters(NamedTuple):
    sigma: float
    iterations: int
    normal_scale: float
    mean_edge: float


#: Defaults relative to the mean edge length (see the module docstring).
SIGMA_EDGES = 2.5
ITERATIONS = 8
NORMAL_SCALE_EDGES = 4.0
FIRST_SIGMA_EDGES = 2.0
FIRST_ITERATIONS = 5
REFINE_SCALE_EDGES = 3.0
BIAS_SCALE_EDGES = 2.0
#: Largest bias correction, in units of sigma.
BIAS_CLIP_SIGMA = 0.25
#: The bias offset is measured at this many times sigma and scaled back by the square.
BIAS_SIGMA_FACTOR = 1.6


def auto_parameters(vertices: ArrayLike, faces: ArrayLike) -> AutoParameters:
    """σ, iterations and the normal smoothing scale chosen from the mean edge length."""
    e = mesh_scale(vertices, faces)
    return AutoParameters(SIGMA_EDGES * e, ITERATIONS, NORMAL_SCALE_EDGES * e, e)


TANGENTIAL_ROUNDS = 4
TANGENTIAL_WEIGHT = 0.5
#: a boundary vertex is a corner where the boundary turns by more than 60 degrees (cos 0.5)
#: both between its boundary neighbours and between the boundary vertices this many edges
#: away on either side (the first test alone makes noise corners, the second small holes)
_BOUNDARY_CORNER_COS = 0.5
_BOUNDARY_CORNER_STEPS = 3
TANGENTIAL_ITERATIONS = 3


def _boundary_neighbours(n: int, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The open boundary: its edges are those of a single face.

    Returns ``(on, pairs, pinned)``: the boundary vertices with exactly two boundary
    neighbours, those two neighbours (an (m, 2) array), and the other boundary vertices
    (where boundaries meet, or a boundary edge dangles).
    """
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]  # degenerate faces bound nothing
    keys = np.sort(_edge_keys(f, n))
    if keys.size == 0:
        empty = np.zeros(0, np.int64)
        return empty, np.zeros((0, 2), np.int64), empty
    first = np.r_[True, keys[1:] != keys[:-1]]
    starts = np.flatnonzero(first)
    counts = np.diff(np.r_[starts, keys.size])
    lo, hi = np.divmod(keys[starts[counts == 1]], n)
    ends = np.concatenate([lo, hi])
    other = np.concatenate([hi, lo])
    order = np.argsort(ends, kind="stable")
    ends, other = ends[order], other[order]
    degree = np.bincount(ends, minlength=n)
    first_of = np.searchsorted(ends, np.arange(n))
    on = np.flatnonzero(degree == 2)
    pairs = np.c_[other[first_of[on]], other[first_of[on] + 1]]
    pinned = np.flatnonzero((degree > 0) & (degree != 2))
    return on, pairs, pinned


def _along_boundary(n: int, on: np.ndarray, pairs: np.ndarray, steps: int) -> np.ndarray:
    """For each vertex ``on[i]``, the boundary vertices ``steps`` edges away on either side
    (``pairs[i]`` for one step): an (m, 2) array. A walk stops early at a vertex that is
    not between exactly two boundary neighbours."""
    where = np.full(n, -1, np.int64)
    where[on] = np.arange(on.size)
    ends = np.empty((on.size, 2), np.int64)
    for side in (0, 1):
        prev = on.copy()
        cur = pairs[:, side].copy()
        for _ in range(steps - 1):
            k = where[cur]
            go = k >= 0
            a = np.where(go, pairs[np.maximum(k, 0), 0], cur)
            b = np.where(go, pairs[np.maximum(k, 0), 1], cur)
            nxt = np.where(a == prev, b, a)
            prev, cur = np.where(go, cur, prev), np.where(go, nxt, cur)
        ends[:, side] = cur
    return ends


def _turns(u: FloatArray, w: FloatArray) -> BoolArray:
    """Where the direction turns from ``u`` to ``w`` by more than the corner angle (or one is 0)."""
    return np.einsum("ij,ij->i", u, w) <= _BOUNDARY_CORNER_COS * np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1)


def _face_cross(x: FloatArray, faces: np.ndarray) -> FloatArray:
    """Each face's (b - a) x (c - a): its normal times twice its area (zero if degenerate)."""
    a = x[faces]
    return np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0])


def _tangent_part(d: FloatArray, nrm: FloatArray) -> FloatArray:
    """The part of each row of ``d`` in the plane orthogonal to the unit normal in ``nrm``."""
    return d - np.einsum("ij,ij->i", d, nrm)[:, None] * nrm


def _folded(x: FloatArray, faces: np.ndarray, up: FloatArray) -> BoolArray:
    """Faces whose normal points against ``up`` (one vector per face), or of zero area."""
    return np.einsum("ij,ij->i", _face_cross(x, faces), up) <= 0.0


#: Share of folded faces above which :func:`smooth_arrays` warns (the noisy bunny: 0.05%).
_FOLDED_WARN = 0.005


def _count_folded(out: FloatArray, v: FloatArray, faces: np.ndarray, nrm: FloatArray, info: dict, *,
                  warn: bool) -> None:
    """Count the faces of the result folded against the normals that defined f (the sum of
    their corners'), skipping faces without such a normal or of zero area in the input;
    store it in ``info["folded"]`` and, with ``warn``, warn when it is more than
    ``_FOLDED_WARN`` of them."""
    if not faces.size:
        info["folded"] = 0
        return
    up = nrm[faces].sum(axis=1)
    counted = (np.einsum("ij,ij->i", up, up) > 0) & np.any(_face_cross(v, faces) != 0, axis=1)
    folded = int(np.count_nonzero(_folded(out, faces, up) & counted))
    info["folded"] = folded
    if warn and folded > _FOLDED_WARN * max(int(counted.sum()), 1):
        log.warning("%d of %d faces (%.1f%%) of the result are folded against the surface's normals (detail of "
                    "about sigma in size smoothed away, or noise left folded); on a clean mesh try a smaller sigma",
                    folded, int(counted.sum()), 100.0 * folded / counted.sum())


def _relax_tangentially(vertices, faces, movable, *, rounds, weight, reproject):
    """Even out the vertices within the surface, then put them back on it.

    Projection removes the normal part of the noise only; the tangential part stays
    and folds triangles. Each round moves every movable vertex by ``weight`` times the
    tangential part of (mean of its neighbours - itself), then projects it onto the
    MLS surface again (``reproject``), so the surface itself is not smoothed further.
    A vertex of an open boundary moves towards the midpoint of its two boundary
    neighbours instead, within the surface: the mean of its 1-ring lies inside the
    surface, and moving there pulled boundaries in by about 0.6 mean edges in 4 rounds.
    At a corner (the boundary turns by more than 60 degrees both between its two boundary
    neighbours and between the boundary vertices 3 edges away on either side: noise makes
    the first alone turn, small holes the second) it only slides along the boundary;
    where boundaries meet it makes no tangential move. The corners of a face that is
    folded at the start of a round (its normal against its corners' vertex normals) keep
    the 1-ring move, which unfolds it, and a boundary vertex whose move folded a face
    that touches the boundary goes back to where the round found it.
    """
    n = len(vertices)
    adj = _adjacency(n, faces, itself=False)
    degree = np.asarray(adj.sum(axis=1)).ravel()
    has = degree > 0
    on, pairs, pinned = _boundary_neighbours(n, faces)
    reach = _along_boundary(n, on, pairs, _BOUNDARY_CORNER_STEPS)
    boundary = np.zeros(n, bool)
    boundary[on] = True
    boundary[pinned] = True
    near = faces[boundary[faces].any(axis=1)]  # the faces the fold guard watches
    out = vertices.copy()
    move = np.zeros(n, bool)
    move[movable] = True
    move &= has
    for _ in range(rounds):
        nrm, ok = vertex_normals(out, faces)
        d = np.zeros_like(out)
        d[has] = (adj @ out)[has] / degree[has, None] - out[has]
        d = _tangent_part(d, nrm)
        if near.size:  # an open boundary
            start = out.copy()
            up = nrm[near].sum(axis=1)
            folded_before = _folded(out, near, up)
            # the corners of a folded face keep the 1-ring move, which unfolds it
            unfold = np.zeros(n, bool)
            unfold[near[folded_before].ravel()] = True
        if on.size:
            # the boundary curve smoothed within the surface (its straight stretches do not
            # shrink); at corners only a slide along it
            b0, b1 = out[pairs[:, 0]], out[pairs[:, 1]]
            to_mid = 0.5 * (b0 + b1) - out[on]
            corner = _turns(out[on] - b0, b1 - out[on]) & _turns(out[on] - out[reach[:, 0]], out[reach[:, 1]] - out[on])
            t = b1 - b0
            length = np.linalg.norm(t, axis=1, keepdims=True)
            t = np.divide(t, length, out=np.zeros_like(t), where=length > 0)
            to_mid[corner] = np.einsum("ij,ij->i", to_mid[corner], t[corner])[:, None] * t[corner]
            keep_ring = unfold[on]
            d[on[~keep_ring]] = _tangent_part(to_mid, nrm[on])[~keep_ring]
        if pinned.size:
            d[pinned[~unfold[pinned]]] = 0.0
        sel = np.flatnonzero(move & ok)
        moved = out[sel] + weight * d[sel]
        res = reproject(moved)
        keep = res.defined
        out[sel[keep]] = res.positions[keep]
        if near.size:
            for _ in range(3):
                new = _folded(out, near, up) & ~folded_before
                if not new.any():
                    break
                back = near[new].ravel()
                back = back[boundary[back]]
                out[back] = start[back]
    log.info("tangential relaxation: %d rounds (weight %g), each followed by a projection", rounds, weight)
    return out


def _normal_source(normal_mode: str, *, automatic: bool, has_file: bool) -> str:
    """What defines f's normals: ``normal_mode``, with 'auto' resolved ('refined' in the
    automatic mode, else the file's normals if the mesh has them, else the faces')."""
    if normal_mode != "auto":
        return normal_mode
    if automatic:
        return "refined"
    return "file" if has_file else "faces"


def _weld(v: FloatArray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices of the faces at exactly the same position, merged: one vertex of each
    position (``rep``) and every vertex's index among them (``v[rep][inverse] == v``), or
    None where no two of them coincide. Unreferenced vertices are never merged (they stay
    put and have no normal).

    Equal positions have an equal 1-D key, so the common case (no duplicate) costs one sort
    of floats; only keys that repeat are compared coordinate by coordinate.
    """
    used = np.zeros(len(v), bool)
    used[f.ravel()] = True
    idx = np.flatnonzero(used)
    key = v[idx] @ np.array([1.0, 0.7548776662466927, 0.5698402909980532])  # any fixed mix
    key.sort()
    if not np.any(key[1:] == key[:-1]):
        return None
    sub = v[idx]
    lex = np.lexsort((sub[:, 2], sub[:, 1], sub[:, 0]))
    sv = sub[lex]
    first = np.r_[True, np.any(sv[1:] != sv[:-1], axis=1)]
    if first.all():
        return None  # only a coincidence of the keys
    group = np.empty(len(idx), np.int64)
    group[lex] = np.cumsum(first) - 1
    ngroups = int(first.sum())
    inverse = np.empty(len(v), np.int64)
    inverse[idx] = group
    inverse[~used] = ngroups + np.arange(int((~used).sum()))  # each its own, after the groups
    rep = np.empty(ngroups + int((~used).sum()), np.int64)
    rep[group] = idx
    rep[ngroups:] = np.flatnonzero(~used)
    return rep, inverse


def _file_normals(normals: ArrayLike, v: FloatArray, f: np.ndarray) -> tuple[FloatArray, np.ndarray]:
    """The mesh's own normals, renormalised, and where they are defined. A zero or
    non-finite row is no normal: the vertex takes its area-weighted face normal if it has
    one, else the row is zero and ``valid`` False."""
    nrm = np.array(normals, np.float64)
    length = np.linalg.norm(nrm, axis=1)
    valid = np.isfinite(length) & (length > 0)
    nrm[valid] /= length[valid, None]
    nrm[~valid] = 0.0
    if not valid.all() and f.size:
        fn, fok = vertex_normals(v, f)
        fill = ~valid & fok
        nrm[fill] = fn[fill]
        valid |= fill
        log.info("%d vertices without a stored normal take their face normal", int(fill.sum()))
    return nrm, valid


def _smooth_rimls(v, f, normals, *, sigma, iterations, normal_mode, cutoff, progress, tangential,
                  bias_correction, **options) -> SmoothResult:
    """The RIMLS recipe of :func:`smooth_arrays`: the mesh's own normals (the file's, else
    area-weighted), RIMLS's bilateral normal pre-filter, one pass of projections. No
    normal diffusion or bias correction (both would round the features RIMLS keeps) and
    no tangential relaxation unless asked (it slides vertices across creases)."""
    if bias_correction:
        raise ValueError("bias_correction is an IMLS/APSS option; RIMLS keeps sharp features without it")
    if normal_mode not in ("auto", "file", "faces"):
        raise ValueError(f"method 'rimls' takes normals 'auto', 'file' or 'faces', got {normal_mode!r}")
    mode = _normal_source(normal_mode, automatic=False, has_file=normals is not None)
    if mode == "file":
        if normals is None:
            raise ValueError("normals 'file' asked for, but the mesh has no vertex normals")
        nrm, valid = _file_normals(normals, v, f)
    else:
        if not f.size:
            raise ValueError("normals 'faces' need faces; this mesh has none (give normals)")
        nrm, valid = vertex_normals(v, f)
    samples = np.flatnonzero(valid)
    if samples.size == 0:
        raise ValueError("no vertex has a usable normal (all faces degenerate?)")
    iterations = 1 if iterations is None else int(iterations)
    if iterations < 1:
        raise ValueError(f"iterations (passes) must be >= 1 for rimls, got {iterations}")
    tangential = 0 if tangential is None else tangential
    if int(tangential) != tangential or tangential < 0:
        raise ValueError(f"tangential must be an integer >= 0, got {tangential!r}")
    from .mls import rimls_smoothing_surface

    surf = rimls_smoothing_surface(v[samples], nrm[samples], sigma=sigma, cutoff=cutoff, **options)
    max_iters = options.get("max_iters")
    log.info("RIMLS: %d samples, %s kernel, sigma %.4g, %d pass(es)", samples.size, surf.kernel,
             surf.sigma if surf.sigma is not None else float("nan"), iterations)
    out = v.copy()
    cur = v[samples]
    last = None
    for k in range(iterations):
        last = surf.project(cur, max_iters=max_iters)
        cur = last.positions
        if progress:
            log.info("RIMLS pass %d: %d of %d converged", k + 1, int(last.converged.sum()), len(cur))
    out[samples] = cur
    if tangential and f.size:
        out = _relax_tangentially(out, f, samples, rounds=int(tangential), weight=TANGENTIAL_WEIGHT,
                                  reproject=lambda q: surf.project(q, max_iters=max_iters))
    info = dict(method="rimls", sigma=None if surf.sigma is None else float(surf.sigma), iterations=iterations,
                normals=mode, mean_edge=mean_edge_length(v, f) if f.size else None, bias_correction=False,
                without_normal=int(len(v) - samples.size), undefined=int(np.count_nonzero(~last.defined)),
                researched=0, relisted=0, tangential=int(tangential), kernel=surf.kernel,
                converged=int(last.converged.sum()))
    if info["undefined"]:
        log.info("%d vertices had no sample within reach and stayed where they were", info["undefined"])
    _count_folded(out, v, f, nrm, info, warn=True)
    out_n, ok = vertex_normals(out, f) if f.size else (nrm.copy(), valid)
    if not ok.all():
        out_n[~ok] = 0.0  # no normal (zero rows), not a made-up one
    return SmoothResult(out, out_n, info)


def _bias_offset(points, normals, *, sigma, noise2, reproject):
    """The correction of the MLS offset at ``points`` (a smoothed surface).

    The IMLS surface at width σ lies about σ²H/2 outside a surface of mean curvature H
    (``docs/derivations.md`` §4), and the noisy samples themselves lie s²H outside it on
    average (a sample moved tangentially by t sits κt²/2 above the surface; s² is the noise
    variance per axis). The offset is measured as ``points - P(points)``, P the projection
    onto the MLS surface of ``points`` themselves at the wider ``BIAS_SIGMA_FACTOR * sigma``
    (less noise in the estimate), taken along ``normals``, scaled back to σ by (σ/σ_b)², and
    multiplied by ``1 + 2 s²/σ²`` for the samples' own offset. The result is clipped to
    ``BIAS_CLIP_SIGMA * sigma`` per point: the estimate is first order, and where P moves
    far (thin parts, sheets close to each other) it is not an offset of the surface any more.

    Parameters
    ----------
    points, normals : (k, 3) float64 ndarrays
        The smoothed positions and their unit normals.
    sigma : float
        Width of the projection being corrected.
    noise2 : float
        Estimated noise variance per axis of the original samples (0 for none).
    reproject : callable
        ``reproject(points, normals, sigma)`` projecting ``points`` onto their own MLS surface.

    Returns
    -------
    offset : (k, 3) float64 ndarray
        What to add to ``points`` (zero where P was not defined).
    gain : float
        The factor ``1 + 2 s²/σ²`` that was applied.
    """
    sigma_b = BIAS_SIGMA_FACTOR * sigma
    again = reproject(points, normals, sigma_b)
    fine = again.defined
    along = np.einsum("ij,ij->i", points[fine] - again.positions[fine], normals[fine]) * (sigma / sigma_b) ** 2
    gain = 1.0 + 2.0 * noise2 / sigma**2
    limit = BIAS_CLIP_SIGMA * sigma
    offset = np.zeros_like(points)
    offset[fine] = np.clip(gain * along, -limit, limit)[:, None] * normals[fine]
    log.info("bias correction: offset measured at sigma %.4g, gain %.3f (noise %.4g)", sigma_b, gain,
             math.sqrt(noise2))
    return offset, gain


def smooth_arrays(vertices: ArrayLike, faces: ArrayLike, normals: ArrayLike | None = None, *,
                  sigma: float | None = None, iterations: int | None = None, normal_mode: str = "auto",
                  normal_scale: float | None = None, bias_correction: bool | None = None,
                  method: str | None = None, cutoff: float = 3.0, progress: bool = False,
                  tangential: int | None = None, **method_options) -> SmoothResult:
    """Smooth a mesh given as arrays; see :func:`smooth` for the parameters."""
    from ._validate import positive

    v = np.array(vertices, np.float64)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    method = default_method(method, automatic=sigma is None)
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if normal_mode not in NORMAL_MODES:
        raise ValueError(f"normal_mode must be one of {', '.join(NORMAL_MODES)}, got {normal_mode!r}")
    project = METHODS[method]
    has_file = normals is not None
    mode = _normal_source(normal_mode, automatic=sigma is None and method != "rimls", has_file=has_file)
    # normals from the faces (not the file's): a vertex that shares its position with another
    # (a triangle soup, a seam) is one point of the surface, so the mesh-based steps (scale,
    # normals, their diffusion, the relaxation) see the faces around it all; a soup's
    # triangles would otherwise each be a separate patch, and the relaxation shrinks them
    welded = _weld(v, f) if mode != "file" and f.size else None
    if welded is not None:
        rep, inverse = welded
        log.info("%d vertices share their position with another: each position is smoothed as one vertex",
                 len(v) - len(rep))
        res = smooth_arrays(v[rep], inverse[f], None, sigma=sigma, iterations=iterations, normal_mode=normal_mode,
                            normal_scale=normal_scale, bias_correction=bias_correction, method=method, cutoff=cutoff,
                            progress=progress, tangential=tangential, **method_options)
        return SmoothResult(res.vertices[inverse], res.normals[inverse], dict(res.info, welded=len(v) - len(rep)))
    if method == "rimls":
        return _smooth_rimls(v, f, normals, sigma=sigma, iterations=iterations, normal_mode=normal_mode,
                             cutoff=cutoff, progress=progress, tangential=tangential,
                             bias_correction=bias_correction, **method_options)
    e = _scale_if_any(v, f)
    if sigma is None:
        if e is None:
            raise ValueError("a mesh without faces (or with only zero-length edges) needs an explicit sigma")
        sigma = SIGMA_EDGES * e
    else:
        sigma = positive(sigma, "sigma")
    iterations = int(ITERATIONS if iterations is None else iterations)
    if iterations < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")
    if bias_correction is None:
        bias_correction = mode == "refined"
    if normal_scale is None and e is not None:
        normal_scale = NORMAL_SCALE_EDGES * e
    if mode in ("faces", "smoothed", "refined") and not f.size:
        raise ValueError(f"normals {mode!r} need faces; this mesh has none (give normals or use 'file')")
    if mode in ("smoothed", "refined") and e is None:
        raise ValueError(f"normals {mode!r} need an edge length scale; every edge of this mesh has zero length")

    # the samples' normals
    if mode == "file":
        if not has_file:
            raise ValueError("normals 'file' asked for, but the mesh has no vertex normals")
        nrm, valid = _file_normals(normals, v, f)
    else:
        nrm, valid = vertex_normals(v, f)
        if mode in ("smoothed", "refined"):
            nrm = diffuse_normals(nrm, f, scale=normal_scale, mean_edge=e, valid=valid)
    samples = np.flatnonzero(valid)
    if samples.size == 0:
        raise ValueError("no vertex has a usable normal (all faces degenerate?)")
    opts = dict(cutoff=cutoff, progress=progress, **method_options)
    info: dict = dict(method=method, sigma=float(sigma), iterations=iterations, normals=mode,
                      mean_edge=e, bias_correction=bool(bias_correction), without_normal=int(len(v) - samples.size))
    if mode == "refined":
        log.info("normals: face normals diffused at %.4g, then a first projection (sigma %.4g, %d iterations)",
                 normal_scale, FIRST_SIGMA_EDGES * e, FIRST_ITERATIONS)
        # the first projection only re-estimates the normals: the constant fit at the
        # smaller sigma, whatever the final method (measured best; docs/meshes.md)
        first = project_imls(v[samples], nrm[samples], v[samples], sigma=FIRST_SIGMA_EDGES * e,
                             iterations=FIRST_ITERATIONS, **opts)
        v1 = v.copy()
        v1[samples] = first.positions
        n1, ok1 = vertex_normals(v1, f)
        nrm = diffuse_normals(n1, f, scale=REFINE_SCALE_EDGES * e, mean_edge=e, valid=ok1 & valid)
        nrm[~(ok1 & valid)] = 0.0
        samples = np.flatnonzero(ok1 & valid)
    queries = samples  # vertices without a normal are not moved (counted in info)
    log.info("projecting %d vertices (%s, sigma %.4g, %d iterations, %d samples)", queries.size, method,
             sigma, iterations, samples.size)
    res = project(v[samples], nrm[samples], v[queries], sigma=sigma, iterations=iterations, **opts)
    out = v.copy()
    out[queries] = res.positions
    info["undefined"] = int(np.count_nonzero(~res.defined))
    info["researched"] = int(getattr(res, "researched", 0))
    info["relisted"] = int(getattr(res, "relisted", 0))
    if tangential is None:  # zero iterations leave the mesh as it is, unless asked otherwise
        tangential = TANGENTIAL_ROUNDS if mode == "refined" and iterations > 0 else 0
    elif int(tangential) != tangential or tangential < 0:
        raise ValueError(f"tangential must be an integer >= 0, got {tangential!r}")
    if tangential and f.size:
        out = _relax_tangentially(out, f, queries, rounds=int(tangential), weight=TANGENTIAL_WEIGHT,
                                  reproject=lambda q: project(v[samples], nrm[samples], q, sigma=sigma,
                                                              iterations=TANGENTIAL_ITERATIONS, **opts))
    info["tangential"] = int(tangential or 0)
    if bias_correction and iterations > 0:
        n2, ok2 = vertex_normals(out, f) if f.size else (nrm, valid)
        if f.size and e is not None:
            n2 = diffuse_normals(n2, f, scale=min(BIAS_SCALE_EDGES * e, sigma), mean_edge=e, valid=ok2)
        keep = np.flatnonzero(ok2 & np.isin(np.arange(len(v)), queries))
        # noise variance along the normal: the projection moved each vertex along the normal
        noise2 = float(np.mean(np.sum((v[queries] - res.positions) ** 2, axis=1))) if queries.size else 0.0
        offset, gain = _bias_offset(out[keep], n2[keep], sigma=sigma, noise2=noise2,
                                    reproject=lambda p, n, s: project(p, n, p, sigma=s, iterations=iterations,
                                                                      **opts))
        out[keep] += offset
        info["bias_gain"] = gain
        info["noise"] = math.sqrt(noise2)
    info["bias_correction"] = bool(bias_correction and iterations > 0)  # what was applied
    if info["undefined"]:
        log.info("%d vertices had no sample within %.4g and stayed where they were", info["undefined"],
                 cutoff * sigma)
    if info["without_normal"]:
        log.info("%d vertices have no normal (isolated or on degenerate faces) and were not moved",
                 info["without_normal"])
    _count_folded(out, v, f, nrm, info, warn=iterations > 0 or bool(tangential))
    out_n, ok = vertex_normals(out, f)
    if not ok.all():
        out_n[~ok] = nrm[~ok]  # the normal that defined f there, or a zero row: none (not made up)
    return SmoothResult(out, out_n, info)


def smooth(mesh: Any, *, sigma: float | None = None, iterations: int | None = None, normals: str = "auto",
           normal_scale: float | None = None, bias_correction: bool | None = None, method: str | None = None,
           cutoff: float = 3.0, tangential: int | None = None, return_info: bool = False, **method_options):
    """Smooth a triangle mesh by MLS projection of its vertices onto the surface of its
    original vertices and normals.

    Parameters
    ----------
    mesh : (V, F) or (V, F, N) tuple, TriMesh, open3d.geometry.TriangleMesh or pymeshlab.Mesh
        The input; it is not modified.
    sigma : float, optional
        Gaussian width in the mesh's units. Default: 2.5 mean edge lengths.
    iterations : int, optional
        Projection steps per vertex (default 8).
    normals : {'auto', 'file', 'faces', 'smoothed', 'refined'}
        Normals defining f. ``file``: the mesh's own vertex normals, renormalised;
        ``faces``: area-weighted normals of the faces; ``smoothed``: those diffused
        over ``normal_scale``; ``refined``: smoothed, then re-estimated from a first
        projection. ``auto``: ``file`` (or ``faces`` if the mesh carries none) when
        ``sigma`` is given, ``refined`` when it is not.
    normal_scale : float, optional
        Length scale of the normal smoothing (default 4 mean edge lengths).
    bias_correction : bool, optional
        Remove the MLS offset on curved parts, measured on the result (default: on for
        ``refined`` normals only).
    method : {'imls', 'apss', 'rimls'}, optional
        Projection method, a key of :data:`METHODS`: ``imls`` the exercise's constant
        fit ``v - f grad f``, ``apss`` a sphere fit, ``rimls`` robust. Default:
        ``apss`` (:data:`AUTO_METHOD`) in the automatic mode (no ``sigma``), else ``imls``.
    cutoff : float
        Kernel support in units of σ (default 3).
    tangential : int, optional
        Rounds of tangential relaxation after the projection: each vertex moves half
        way to its neighbours' mean within its tangent plane and is projected onto the
        MLS surface again. Projection removes only the normal part of the noise; the
        tangential part left behind folds triangles. Default: 4 with ``refined``
        normals (the automatic mode), else 0 (the exercise's plain projection), and 0
        with ``iterations=0`` (the mesh is then returned unchanged).
    return_info : bool
        Also return the ``info`` dict of :class:`SmoothResult`.

    Returns
    -------
    The same kind as ``mesh`` (and ``info`` if asked). Vertex order and faces are
    unchanged.
    """
    arr = as_arrays(mesh)
    res = smooth_arrays(arr.vertices, arr.faces, arr.normals, sigma=sigma, iterations=iterations,
                        normal_mode=normals, normal_scale=normal_scale, bias_correction=bias_correction,
                        tangential=tangential,
                        method=method, cutoff=cutoff, **method_options)
    out = like(mesh, res.vertices, res.normals)
    return (out, res.info) if return_info else out


# --- noise and generated meshes -------------------------------------------------------------

def add_noise(vertices: Any, level: float, *, seed: int = 0, relative: bool = True):
    """Vertices plus i.i.d. Gaussian noise on each axis.

    Parameters
    ----------
    vertices : (n, 3) array_like, or a mesh object
        Positions, or an ``open3d.geometry.TriangleMesh``, ``pymeshlab.Mesh`` or
        :class:`~mlspipe.io.TriMesh`, which is not modified.
    level : float
        Standard deviation per axis; a fraction of the bounding-box diagonal if
        ``relative`` (default), else absolute.
    seed : int
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    (n, 3) float64 ndarray for positions; for a mesh object, a mesh of the same kind with
    the noisy positions and the same faces (its vertex normals, if it had any, are those
    of the noisy faces).
    """
    from .metrics import bbox_diagonal

    arr = as_arrays(vertices) if _is_mesh_object(vertices) else None
    v = arr.vertices if arr is not None else np.asarray(vertices, np.float64)
    if not (np.isfinite(level) and level >= 0):
        raise ValueError(f"level: the noise level must be >= 0, got {level!r}")
    std = level * bbox_diagonal(v) if relative else level
    noisy = v + std * np.random.default_rng(seed).standard_normal(v.shape)
    if arr is None:
        return noisy
    normals = None
    if arr.normals is not None:  # the old normals would describe the clean surface
        normals, ok = vertex_normals(noisy, arr.faces)
        normals[~ok] = arr.normals[~ok]
    return like(vertices, noisy, normals)


def _sphere(resolution: int):
    import open3d as o3d

    return o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=resolution)


def _torus(resolution: int):
    import open3d as o3d

    return o3d.geometry.TriangleMesh.create_torus(torus_radius=1.0, tube_radius=0.4,
                                                  radial_resolution=2 * resolution, tubular_resolution=resolution)


def _box(resolution: int):
    """The cube [-1, 1]^3, a regular grid of resolution/2 squares along each edge
    (:func:`mlspipe.datasets.cube_mesh`): 12 sharp edges for the RIMLS checks."""
    import open3d as o3d

    from .datasets import cube_mesh

    v, f = cube_mesh(max(1, resolution // 2))
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f.astype(np.int32)))


#: Generated shapes (Open3D): ``name -> fn(resolution) -> TriangleMesh``.
PRIMITIVES = {"sphere": _sphere, "torus": _torus, "box": _box}


def make_primitive(name: str, *, resolution: int = 40) -> MeshArrays:
    """A clean generated mesh with exact unit normals where known (sphere: radius 1 at the origin).

    Vertices shared by several faces are merged, so the mesh is watertight.
    """
    if name not in PRIMITIVES:
        raise ValueError(f"primitive must be one of {', '.join(PRIMITIVES)}, got {name!r}")
    if int(resolution) < 4:
        raise ValueError(f"resolution must be >= 4, got {resolution}")
    m = PRIMITIVES[name](int(resolution))
    m.remove_duplicated_vertices()
    v = np.asarray(m.vertices, np.float64).copy()
    f = np.asarray(m.triangles, np.int64).copy()
    if name == "sphere":
        n = v / np.linalg.norm(v, axis=1, keepdims=True)
    else:
        n, _ = vertex_normals(v, f)
    return MeshArrays(v, f, n)


def noisy_primitive(name: str, *, resolution: int = 40, noise: float = 0.005, seed: int = 0
                    ) -> tuple[MeshArrays, MeshArrays]:
    """A generated mesh with seeded Gaussian vertex noise (fraction of the diagonal).

    Returns ``(noisy, clean)``; the noisy mesh carries no normals.
    """
    clean = make_primitive(name, resolution=resolution)
    noisy = MeshArrays(add_noise(clean.vertices, noise, seed=seed), clean.faces.copy(), None)
    return noisy, clean
