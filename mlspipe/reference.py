"""PyMeshLab's own filters, called the way that works, as the reference to check against.

Pitfalls handled here (``../shared/reference/mls-math.md`` §3, PyMeshLab 2025.7):

* ``compute_mls_projection_rimls`` / ``_apss`` segfault when the control mesh is the
  proxy mesh. The control (sample) mesh goes in at id 0, a copy at id 1, and the
  filter runs with ``controlmesh=0, proxymesh=1`` while mesh 0 is current.
* The filters use vertex normals as stored, and must get unit normals (MeshLab's
  computed normals are not), or RIMLS silently leaves every vertex in place.
* ``pymeshlab.Mesh(V, F, v_normals_matrix=N)`` discards ``N``; a point cloud
  ``Mesh(vertex_matrix=V, v_normals_matrix=N)`` keeps it. The control mesh is
  therefore a point cloud; the proxy carries the faces, if any.
* A filter that moved nothing is reported as an error, never as a result.
* The RIMLS/APSS projection stop test is ``|f| < mAveragePointSpacing * ProjectionAccuracy``
  with ``mAveragePointSpacing`` never initialised (MeshLab's ``mlssurface.h``): in a
  fresh process that memory reads 0 and every point takes ``maxprojectioniters``
  steps, but once the process has used its heap for other work (our numba kernels,
  for one) it may hold anything, and MeshLab then stops early: up to 7x faster, with
  points up to 5e-5 bounding-box diagonals away. ``projection_accuracy=0`` makes the
  threshold exactly 0 whatever that memory holds: every point then takes all
  ``max_projection_iters`` steps, reproducibly. It is this wrapper's default, so the
  comparison tables of the workflow and every benchmark see the same MeshLab.
"""

from __future__ import annotations

import numpy as np

from ._optional import require
from ._typing import ArrayLike, FloatArray
from ._validate import as_points, unit_normals

__all__ = ["ReferenceError", "meshlab_mls_projection", "meshlab_smoothing", "SMOOTHING_FILTERS"]


class ReferenceError(RuntimeError):
    """A PyMeshLab filter did not do what it was asked (for example, moved nothing)."""


def _checked(what: str, result, given: FloatArray, min_moved: int) -> FloatArray:
    """A filter's output positions, refused unless it returned one finite point per input
    and moved at least ``min_moved`` of them. A point that came back equal to its input, or
    to its input rounded to single precision (a filter that only stored the positions as
    float32), did not move; any other change counts, however far the mesh is from the
    origin."""
    out = np.array(result, dtype=np.float64)
    if out.shape != given.shape:
        raise ReferenceError(f"{what} returned {out.shape[0]} points for {given.shape[0]}")
    with np.errstate(over="ignore"):
        rounded = given.astype(np.float32).astype(np.float64)
    still = np.all(out == given, axis=1) | np.all(out == rounded, axis=1)
    moved = int(np.count_nonzero(~still))
    if moved < min_moved:
        raise ReferenceError(f"{what} moved {moved} of {given.shape[0]} points "
                             f"(fewer than {min_moved}): its result is not a reference")
    if not np.isfinite(out).all():
        raise ReferenceError(f"{what} produced non-finite positions")
    return out


def meshlab_mls_projection(points: ArrayLike, normals: ArrayLike, queries: ArrayLike | None = None, *,
                           method: str = "rimls", filter_scale: float = 2.0, sigma_n: float = 0.75,
                           max_refitting_iters: int = 3, max_projection_iters: int = 15,
                           projection_accuracy: float = 0.0, spherical_parameter: float = 1.0,
                           accurate_normal: bool = True, min_moved: int = 1) -> FloatArray:
    """Project points onto MeshLab's MLS surface of oriented samples (RIMLS or APSS).

    Parameters
    ----------
    points : (n, 3) array_like
        Samples defining the surface (MeshLab's control mesh).
    normals : (n, 3) array_like
        Their normals; renormalised to unit length.
    queries : (m, 3) array_like, optional
        Points to project (the proxy mesh); default: ``points`` themselves.
    method : {'rimls', 'apss'}
        MeshLab filter: ``compute_mls_projection_rimls`` or ``_apss``.
    filter_scale : float
        MeshLab's FilterScale: support = filter_scale × per-sample radius (default 2).
    sigma_n : float
        RIMLS normal-weight width (default 0.75).
    max_refitting_iters : int
        RIMLS refits per projection step (default 3).
    max_projection_iters : int
        Projection steps per point (default 15). ``projection_accuracy`` has no effect
        in PyMeshLab 2025.7, so this many steps are always made.
    projection_accuracy : float
        Passed through; MeshLab multiplies it by an uninitialised spacing (see the
        module notes), so only 0 has a defined effect: always ``max_projection_iters``
        steps. Default 0 (MeshLab's own default, 1e-4, makes results and timings depend
        on what the process's heap held before).
    spherical_parameter, accurate_normal
        APSS options, passed through.
    min_moved : int
        Raise :class:`ReferenceError` if fewer queries than this moved.

    Returns
    -------
    (m, 3) float64 ndarray
        Projected positions.
    """
    ml = require("pymeshlab", "the MeshLab reference")
    p = as_points(points, "points", dims=(3,))
    n = unit_normals(normals, "normals", shape=p.shape)
    q = p if queries is None else as_points(queries, "queries", dims=(3,))
    if method not in ("rimls", "apss"):
        raise ValueError(f"method must be 'rimls' or 'apss', got {method!r}")
    ms = ml.MeshSet()
    ms.add_mesh(ml.Mesh(vertex_matrix=p, v_normals_matrix=n), "control")
    ms.add_mesh(ml.Mesh(vertex_matrix=q.copy()), "proxy")
    ms.set_current_mesh(0)
    common = dict(controlmesh=0, proxymesh=1, selectiononly=False, filterscale=float(filter_scale),
                  projectionaccuracy=float(projection_accuracy), maxprojectioniters=int(max_projection_iters))
    if method == "rimls":
        ms.compute_mls_projection_rimls(**common, sigman=float(sigma_n), maxrefittingiters=int(max_refitting_iters))
    else:
        ms.compute_mls_projection_apss(**common, sphericalparameter=float(spherical_parameter),
                                       accuratenormal=bool(accurate_normal))
    return _checked(f"MeshLab {method}", ms.mesh(1).vertex_matrix(), q, min_moved)


#: PyMeshLab 2025.7 smoothing filters by short name, with the defaults used here
#: (MeshLab's own defaults unless noted).
SMOOTHING_FILTERS = {
    "taubin": ("apply_coord_taubin_smoothing", dict(lambda_=0.5, mu=-0.53, stepsmoothnum=10)),
    "laplacian": ("apply_coord_laplacian_smoothing", dict(stepsmoothnum=3, boundary=True, cotangentweight=False)),
    "two_step": ("apply_coord_two_steps_smoothing", dict(stepsmoothnum=3, normalthr=60.0, stepnormalnum=20,
                                                          stepfitnum=20)),
}


def meshlab_smoothing(vertices: ArrayLike, faces: ArrayLike, filter: str = "taubin", *, min_moved: int = 1,
                      **params) -> FloatArray:
    """Smooth a triangle mesh with one of PyMeshLab's coordinate-smoothing filters.

    Parameters
    ----------
    vertices : (n, 3) array_like
    faces : (m, 3) array_like
        Triangles (m >= 1); vertex order is kept.
    filter : {'taubin', 'laplacian', 'two_step'}
        ``apply_coord_taubin_smoothing`` (λ 0.5, μ −0.53, 10 steps),
        ``apply_coord_laplacian_smoothing`` (3 steps, uniform weights here,
        boundary smoothed) or ``apply_coord_two_steps_smoothing`` (3 steps,
        normal threshold 60°, 20 normal and 20 fitting steps).
    **params
        Overrides of the filter's parameters, by PyMeshLab's names (``stepsmoothnum``, ...).
    min_moved : int
        Raise :class:`ReferenceError` if fewer vertices than this moved.

    Returns
    -------
    (n, 3) float64 ndarray
        Smoothed vertex positions.
    """
    ml = require("pymeshlab", "the MeshLab reference")
    v = as_points(vertices, "vertices", dims=(3,))
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    if f.size == 0:
        raise ValueError("smoothing filters need faces")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"faces must index vertices 0..{len(v) - 1}")
    if filter not in SMOOTHING_FILTERS:
        raise ValueError(f"filter must be one of {', '.join(SMOOTHING_FILTERS)}, got {filter!r}")
    name, defaults = SMOOTHING_FILTERS[filter]
    args = {**defaults, **params}
    ms = ml.MeshSet()
    ms.add_mesh(ml.Mesh(vertex_matrix=v, face_matrix=f.astype(np.int32)), "input")
    getattr(ms, name)(**args)
    return _checked(f"MeshLab {name}", ms.current_mesh().vertex_matrix(), v, min_moved)
