"""Reference checks: PyMeshLab's filters beside our smoothing, and the error table.

Every distance in the table is divided by the reference's bounding-box diagonal.
The reference is the clean mesh where one exists (noise added to a clean mesh),
else the input itself (then the numbers say how far each method moved the mesh).
"""

from __future__ import annotations

import csv
import json
import logging
import time
from pathlib import Path

import numpy as np

from ._typing import FloatArray, PathType
from .io import atomic_path

__all__ = ["MESHLAB_METHODS", "mesh_metrics", "run_meshlab", "compare_meshes", "write_table", "COLUMNS"]

log = logging.getLogger(__name__)

#: PyMeshLab methods :func:`run_meshlab` knows.
MESHLAB_METHODS = ("rimls", "apss", "taubin", "laplacian", "two_step")

#: Columns of the table, in order.
COLUMNS = ("method", "seconds", "vertex_rms", "vertex_max", "out_to_ref_rms", "ref_to_out_rms", "surface_rms",
           "hausdorff", "normal_mean_deg", "normal_p95_deg", "sharp_normal_mean_deg", "sharp_faces")

#: Faces touching an edge of the reference whose dihedral angle exceeds this many degrees
#: are the "sharp" faces of the table (``sharp_normal_mean_deg``).
SHARP_ANGLE = 30.0


def mesh_metrics(vertices: FloatArray, reference: FloatArray, faces: np.ndarray, *,
                 out_faces: np.ndarray | None = None) -> dict:
    """Errors of ``vertices`` against ``reference``, relative to the reference's bbox diagonal:
    per-vertex distance (RMS, max; only where the connectivity matches), surface distance each
    way (RMS), both ways (RMS, Hausdorff), and face-normal angle error (mean, 95th
    percentile, degrees), over all faces and over the faces touching a sharp edge of the
    reference (dihedral angle > :data:`SHARP_ANGLE`; None where it has none).

    ``faces`` are the reference's. A result with other faces (``out_faces``, for example a
    remeshed one) has no per-vertex distance (None); its normal error is taken against the
    reference face closest to each of its faces' centroids."""
    from .metrics import (bbox_diagonal, closest_face_normal_errors, normal_angle_errors, sharp_edge_faces,
                          summarize, surface_distance, vertex_errors)

    diag = bbox_diagonal(reference)
    sharp_ref = sharp_edge_faces(reference, faces, angle=SHARP_ANGLE)
    same = out_faces is None or (np.array_equal(out_faces, faces) and np.shape(vertices) == np.shape(reference))
    if same:
        ve = summarize(vertex_errors(vertices, reference))
        sd = surface_distance(vertices, faces, reference, faces)
        errors = normal_angle_errors(vertices, reference, faces)
        sharp = sharp_ref
        vertex_rms, vertex_max = ve.rms / diag, ve.max / diag
    else:
        out_faces = np.asarray(out_faces, np.int64).reshape(-1, 3)
        sd = surface_distance(vertices, out_faces, reference, faces)
        errors, near = closest_face_normal_errors(vertices, out_faces, reference, faces)
        sharp = sharp_ref[near]
        vertex_rms = vertex_max = None
    ang = summarize(errors)
    return dict(vertex_rms=vertex_rms, vertex_max=vertex_max, out_to_ref_rms=sd.a_to_b.rms / diag,
                ref_to_out_rms=sd.b_to_a.rms / diag, surface_rms=sd.rms / diag, hausdorff=sd.hausdorff / diag,
                normal_mean_deg=ang.mean, normal_p95_deg=ang.p95,
                sharp_normal_mean_deg=float(errors[sharp].mean()) if sharp.any() else None,
                sharp_faces=int(sharp.sum()))


def run_meshlab(name: str, vertices: FloatArray, faces: np.ndarray, *, filter_scale: float = 4.0) -> FloatArray:
    """One PyMeshLab method on a mesh; raises :class:`~mlspipe.reference.ReferenceError` if it moved nothing.

    The MLS filters project the vertices onto the MLS surface of the vertices with
    their unit area-weighted normals (MeshLab's own are not unit length).
    """
    from .meshes import vertex_normals
    from .reference import meshlab_mls_projection, meshlab_smoothing

    if name in ("rimls", "apss"):
        n, ok = vertex_normals(vertices, faces)
        if not ok.all():
            n[~ok] = (0.0, 0.0, 1.0)
        return meshlab_mls_projection(vertices, n, vertices, method=name, filter_scale=filter_scale)
    if name in ("taubin", "laplacian", "two_step"):
        return meshlab_smoothing(vertices, faces, name)
    raise ValueError(f"unknown PyMeshLab method {name!r} (known: {', '.join(MESHLAB_METHODS)})")


def compare_meshes(vertices, faces: np.ndarray | None = None, results: dict | None = None, *,
                   clean=None, filters=MESHLAB_METHODS, filter_scale: float = 4.0) -> list[dict]:
    """Rows of the comparison table: the input (when there is a clean mesh), each PyMeshLab
    filter in ``filters`` (timed), and each of ``results``.

    Parameters
    ----------
    vertices : (n, 3) array_like, or a mesh object
        The input; with ``faces`` None any mesh :func:`mlspipe.meshes.as_arrays` takes
        (``open3d.geometry.TriangleMesh``, ``pymeshlab.Mesh``, TriMesh, ``(V, F)``).
    faces : (m, 3) array_like, optional
        The input's faces, when ``vertices`` is an array.
    results : dict, optional
        Label -> vertices with the input's faces, a ``(vertices, faces)`` pair, or a mesh
        object; one with other faces than the input gets no per-vertex distance
        (:func:`mesh_metrics`).
    clean : (n, 3) array_like or mesh object, optional
        The noise-free mesh (same faces as the input): the reference of every row. Without
        it the input is the reference.
    """
    from .meshes import _is_mesh_object, _vertices_faces, as_arrays

    vertices, faces = _vertices_faces(vertices, faces)
    if _is_mesh_object(clean):
        clean = as_arrays(clean).vertices
    ref = vertices if clean is None else np.asarray(clean, np.float64)
    if ref.shape != vertices.shape:
        raise ValueError(f"clean: {ref.shape[0]} vertices, the input has {vertices.shape[0]}")
    results = {} if results is None else results
    rows = []
    if clean is not None:
        rows.append(dict(method="input (noisy)", seconds=0.0, **mesh_metrics(vertices, ref, faces)))
    for name in filters:
        t0 = time.perf_counter()
        out = run_meshlab(name, vertices, faces, filter_scale=filter_scale)
        dt = time.perf_counter() - t0
        label = f"meshlab {name}" + (f" (scale {filter_scale:g})" if name in ("rimls", "apss") else "")
        rows.append(dict(method=label, seconds=dt, **mesh_metrics(out, ref, faces)))
        log.info("%s: %.2f s", label, dt)
    for label, out in results.items():
        # vertices with the input's faces, or a (vertices, faces) pair, TriMesh, Open3D or PyMeshLab mesh
        out_v, out_f = as_arrays(out)[:2] if _is_mesh_object(out) else (out, None)
        rows.append(dict(method=label, seconds=float("nan"),
                         **mesh_metrics(np.asarray(out_v, np.float64), ref, faces, out_faces=out_f)))
        if rows[-1]["vertex_rms"] is None:
            log.info("%s: other connectivity than the input: no per-vertex distance, normals against the "
                     "closest face", label)
    for r in rows:
        for k, v in r.items():
            if isinstance(v, float) and not np.isfinite(v):
                r[k] = None  # no NaN in the output files
    return rows


def write_table(csv_path: PathType, json_path: PathType, rows: list[dict], *, meta: dict | None = None) -> None:
    """Write the rows as CSV (17 significant digits, empty cells for unknown values) and JSON."""
    with atomic_path(csv_path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(COLUMNS)
            for r in rows:
                w.writerow(["" if r.get(c) is None else (f"{r[c]:.17g}" if isinstance(r[c], float) else r[c])
                            for c in COLUMNS])
    with atomic_path(json_path) as tmp:
        Path(tmp).write_text(json.dumps(dict(meta or {}, units="distances / bbox diagonal of the reference; angles "
                                                                "in degrees", rows=rows), indent=2) + "\n")
