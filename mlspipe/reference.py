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
  ``max_projection_iters`` steps, reproducibly (the reference used by the RIMLS tests
  and benchmark).
"""

from __future__ import annotations

import numpy as np

from ._optional import require
from ._typing import ArrayLike, FloatArray
from ._validate import as_points, unit_normals

__all__ = ["ReferenceError", "meshlab_mls_projection"]


class ReferenceError(RuntimeError):
    """A PyMeshLab filter did not do what it was asked (for example, moved nothing)."""


def meshlab_mls_projection(points: ArrayLike, normals: ArrayLike, queries: ArrayLike | None = None, *,
                           method: str = "rimls", filter_scale: float = 2.0, sigma_n: float = 0.75,
                           max_refitting_iters: int = 3, max_projection_iters: int = 15,
                           projection_accuracy: float = 1e-4, spherical_parameter: float = 1.0,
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
        module notes), so only 0 has a defined effect: always ``max_projection_iters`` steps.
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
    out = np.array(ms.mesh(1).vertex_matrix(), dtype=np.float64)
    if out.shape != q.shape:
        raise ReferenceError(f"MeshLab {method} returned {out.shape[0]} points for {q.shape[0]} queries")
    moved = int(np.count_nonzero(np.any(out != q, axis=1)))
    if moved < min_moved:
        raise ReferenceError(f"MeshLab {method} moved {moved} of {q.shape[0]} points "
                             f"(fewer than {min_moved}): its result is not a reference")
    if not np.isfinite(out).all():
        raise ReferenceError(f"MeshLab {method} produced non-finite positions")
    return out

