"""Distances and normal errors between meshes, for the comparison tables.

All functions take plain arrays. Distances are in the meshes' units; divide by
:func:`bbox_diagonal` of the reference to report them relative to its size.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._optional import require
from ._typing import ArrayLike, FloatArray

__all__ = ["bbox_diagonal", "face_normals", "vertex_errors", "point_to_surface", "surface_distance",
           "normal_angle_errors", "sharp_edge_faces", "Summary", "summarize"]


class Summary(NamedTuple):
    """Mean, RMS, 95th percentile and maximum of a set of non-negative errors."""

    mean: float
    rms: float
    p95: float
    max: float


def summarize(errors: ArrayLike) -> Summary:
    """:class:`Summary` of ``errors`` (1D)."""
    e = np.asarray(errors, np.float64).ravel()
    if e.size == 0:
        raise ValueError("errors must not be empty")
    return Summary(float(e.mean()), float(np.sqrt(np.mean(e**2))), float(np.percentile(e, 95)), float(e.max()))


def bbox_diagonal(vertices: ArrayLike) -> float:
    """Length of the diagonal of the axis-aligned bounding box."""
    v = np.asarray(vertices, np.float64)
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def face_normals(vertices: ArrayLike, faces: ArrayLike) -> FloatArray:
    """(m, 3) unit face normals (zero rows for degenerate faces)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def vertex_errors(vertices: ArrayLike, reference: ArrayLike) -> FloatArray:
    """(n,) distances between corresponding vertices (same connectivity and order)."""
    a, b = np.asarray(vertices, np.float64), np.asarray(reference, np.float64)
    if a.shape != b.shape:
        raise ValueError(f"vertices and reference must correspond one to one, got {a.shape} and {b.shape}")
    return np.linalg.norm(a - b, axis=1)


def point_to_surface(points: ArrayLike, vertices: ArrayLike, faces: ArrayLike) -> FloatArray:
    """(k,) unsigned distance from each point to the closest point of a triangle mesh.

    Uses Open3D's ``RaycastingScene.compute_distance`` (exact closest-point queries).
    """
    o3d, scene = _scene(vertices, faces, "point-to-surface distances")
    q = o3d.core.Tensor(np.asarray(points, np.float32))
    return scene.compute_distance(q).numpy().astype(np.float64)


def _scene(vertices: ArrayLike, faces: ArrayLike, what: str):
    """Open3D and a ``RaycastingScene`` of the triangle mesh (float32) for closest-point queries."""
    o3d = require("open3d", what)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(faces, np.uint32)))
    return o3d, scene


class SurfaceDistance(NamedTuple):
    """Vertex-to-surface distances both ways between meshes A and B."""

    a_to_b: Summary
    b_to_a: Summary
    rms: float        #: RMS over both directions' samples
    hausdorff: float  #: max of both directions' maxima


def surface_distance(vertices_a: ArrayLike, faces_a: ArrayLike, vertices_b: ArrayLike,
                     faces_b: ArrayLike) -> SurfaceDistance:
    """Distances from A's vertices to B's surface and from B's vertices to A's surface.

    Computed in float32 by Open3D: resolution about 1e-7 of the coordinates.
    """
    ab = point_to_surface(vertices_a, vertices_b, faces_b)
    ba = point_to_surface(vertices_b, vertices_a, faces_a)
    both = np.concatenate([ab, ba])
    return SurfaceDistance(summarize(ab), summarize(ba), float(np.sqrt(np.mean(both**2))),
                           float(max(ab.max(), ba.max())))


def normal_angle_errors(vertices: ArrayLike, reference: ArrayLike, faces: ArrayLike) -> FloatArray:
    """(m,) angle in degrees between the face normals of two meshes with the same faces."""
    na = face_normals(vertices, faces)
    nb = face_normals(reference, faces)
    cos = np.clip(np.einsum("ij,ij->i", na, nb), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def closest_faces(points: ArrayLike, vertices: ArrayLike, faces: ArrayLike) -> np.ndarray:
    """(k,) index of the face of a triangle mesh closest to each point (Open3D's
    ``RaycastingScene.compute_closest_points``, float32)."""
    o3d, scene = _scene(vertices, faces, "closest-face queries")
    hit = scene.compute_closest_points(o3d.core.Tensor(np.asarray(points, np.float32)))
    return hit["primitive_ids"].numpy().astype(np.int64)


def closest_face_normal_errors(vertices: ArrayLike, faces: ArrayLike, reference: ArrayLike,
                               reference_faces: ArrayLike) -> tuple[FloatArray, np.ndarray]:
    """For meshes with different faces: the angle in degrees between each face's normal and
    the normal of the reference face closest to its centroid; and that face's index."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    near = closest_faces(v[f].mean(axis=1), reference, reference_faces)
    cos = np.clip(np.einsum("ij,ij->i", face_normals(v, f), face_normals(reference, reference_faces)[near]),
                  -1.0, 1.0)
    return np.degrees(np.arccos(cos)), near


def sharp_edge_faces(vertices: ArrayLike, faces: ArrayLike, *, angle: float = 30.0) -> np.ndarray:
    """(m,) bool: faces touching an edge whose dihedral angle exceeds ``angle`` degrees.

    The dihedral angle here is the angle between the normals of the two faces that
    share the edge (0 for a flat edge). Boundary and non-manifold edges are ignored.
    """
    f = np.asarray(faces, np.int64)
    n = face_normals(vertices, f)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(len(f)), 3)
    key = edges[:, 0] * (edges.max() + 1) + edges[:, 1]
    order = np.argsort(key, kind="stable")
    key, owner = key[order], owner[order]
    same = np.flatnonzero(key[1:] == key[:-1])
    # keep manifold pairs only (an edge shared by exactly two faces)
    counts = np.diff(np.r_[0, np.flatnonzero(np.diff(key)) + 1, key.size])
    manifold_key = set(np.unique(key)[counts == 2].tolist())
    same = np.array([i for i in same if key[i] in manifold_key], dtype=np.int64)
    sharp = np.zeros(len(f), dtype=bool)
    if same.size:
        fa, fb = owner[same], owner[same + 1]
        cos = np.clip(np.einsum("ij,ij->i", n[fa], n[fb]), -1.0, 1.0)
        hit = np.degrees(np.arccos(cos)) > angle
        sharp[fa[hit]] = True
        sharp[fb[hit]] = True
    return sharp
