"""Sums over the faces of a triangle mesh, per vertex."""

from __future__ import annotations

import numba


@numba.njit(cache=True, error_model="numpy")
def area_weighted_normal_sums(vertices, faces, out):
    """``out[i] = sum over the faces t at vertex i of (b - a) x (c - a)`` (t = a, b, c).

    Each term is the face's unit normal times twice its area. One pass over the faces
    (a scatter, so not parallel); ``faces`` must hold valid indices into ``vertices``.

    Parameters
    ----------
    vertices : (n, 3) float64 ndarray
    faces : (m, 3) int64 ndarray
    out : (n, 3) float64 ndarray
        Overwritten.
    """
    out[:] = 0.0
    for t in range(faces.shape[0]):
        a = faces[t, 0]
        b = faces[t, 1]
        c = faces[t, 2]
        e1x = vertices[b, 0] - vertices[a, 0]
        e1y = vertices[b, 1] - vertices[a, 1]
        e1z = vertices[b, 2] - vertices[a, 2]
        e2x = vertices[c, 0] - vertices[a, 0]
        e2y = vertices[c, 1] - vertices[a, 1]
        e2z = vertices[c, 2] - vertices[a, 2]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        for k in (a, b, c):
            out[k, 0] += nx
            out[k, 1] += ny
            out[k, 2] += nz
