"""Mesh metrics on meshes with known displacements, rotations and offsets."""

from __future__ import annotations

import numpy as np
import pytest

from mlspipe.compare import mesh_metrics
from mlspipe.meshes import make_primitive
from mlspipe.metrics import (bbox_diagonal, normal_angle_errors, point_to_surface, sharp_edge_faces, summarize,
                             surface_distance, vertex_errors)


def grid_plane(n=21, size=2.0):
    """A flat square z = 0 triangulated on an n x n grid."""
    t = np.linspace(-size / 2, size / 2, n)
    x, y = np.meshgrid(t, t)
    v = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    f = np.r_[np.c_[a, b, d], np.c_[a, d, c]]
    return v, f


def test_vertex_errors_of_a_known_shift(rng):
    v = rng.standard_normal((100, 3))
    shift = np.array([0.3, -0.4, 0.0])  # length 0.5
    np.testing.assert_allclose(vertex_errors(v + shift, v), 0.5)
    s = summarize(vertex_errors(v + shift, v))
    assert s.mean == pytest.approx(0.5) and s.rms == pytest.approx(0.5) and s.max == pytest.approx(0.5)
    with pytest.raises(ValueError, match="correspond"):
        vertex_errors(v[:5], v)


def test_summary_of_known_values():
    s = summarize([3.0, 4.0])
    assert s.mean == 3.5 and s.rms == pytest.approx(np.sqrt(12.5)) and s.max == 4.0
    assert summarize(np.arange(101.0)).p95 == pytest.approx(95.0)


def test_point_to_surface_of_a_plane(rng):
    v, f = grid_plane()
    q = np.c_[rng.uniform(-0.9, 0.9, (200, 2)), rng.uniform(-0.3, 0.3, 200)]
    np.testing.assert_allclose(point_to_surface(q, v, f), np.abs(q[:, 2]), atol=1e-6)  # float32 inside Open3D
    # beyond the edge: distance to the border line
    d = point_to_surface(np.array([[2.0, 0.0, 0.0], [1.0, 1.0, 1.0]]), v, f)
    np.testing.assert_allclose(d, [1.0, 1.0], atol=1e-6)


def test_surface_distance_of_an_offset_plane():
    v, f = grid_plane()
    up = v + [0.0, 0.0, 0.05]
    sd = surface_distance(up, f, v, f)
    assert sd.a_to_b.rms == pytest.approx(0.05, abs=1e-6) and sd.b_to_a.rms == pytest.approx(0.05, abs=1e-6)
    assert sd.rms == pytest.approx(0.05, abs=1e-6) and sd.hausdorff == pytest.approx(0.05, abs=1e-6)


def test_sliding_within_the_surface_has_no_surface_error():
    sphere = make_primitive("sphere", resolution=30)
    v, f = sphere.vertices, sphere.faces
    # a rotation about z moves vertices but keeps them on the (faceted) sphere
    c, s = np.cos(0.01), np.sin(0.01)
    rot = v @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
    assert vertex_errors(rot, v).max() > 5e-3
    assert surface_distance(rot, f, v, f).hausdorff < 1e-3  # only the facets' sag


def test_normal_angle_error_of_a_known_rotation():
    v, f = grid_plane(5)
    angle = np.radians(10.0)
    r = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    np.testing.assert_allclose(normal_angle_errors(v @ r.T, v, f), 10.0, atol=1e-9)
    np.testing.assert_allclose(normal_angle_errors(v, v, f), 0.0, atol=1e-6)


def test_mesh_metrics_relative_to_the_diagonal():
    v, f = grid_plane()
    m = mesh_metrics(v + [0.0, 0.0, 0.02], v, f)
    diag = bbox_diagonal(v)
    assert diag == pytest.approx(2 * np.sqrt(2))
    assert m["vertex_rms"] == pytest.approx(0.02 / diag) and m["vertex_max"] == pytest.approx(0.02 / diag)
    assert m["out_to_ref_rms"] == pytest.approx(0.02 / diag, rel=1e-4)
    assert m["hausdorff"] == pytest.approx(0.02 / diag, rel=1e-4)
    assert m["normal_mean_deg"] == pytest.approx(0.0, abs=1e-6)


def test_sharp_edges_of_a_box():
    box = make_primitive("box", resolution=4)
    sharp = sharp_edge_faces(box.vertices, box.faces, angle=30)
    assert sharp.any() and not sharp.all()
    v, f = grid_plane(5)
    assert not sharp_edge_faces(v, f).any()


def test_remeshed_result_is_compared_by_surface_and_closest_face():
    """A result with other faces (item 6: per-vertex distance only where the connectivity
    matches): the sphere's midpoint subdivision is the same surface, so surface distances
    and normal errors are 0 and there is no per-vertex distance; the same vertices with
    other faces are not a per-vertex match either."""
    o3d = pytest.importorskip("open3d")
    from mlspipe.compare import compare_meshes

    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=10)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.triangles).astype(np.int64)
    fine = sphere.subdivide_midpoint(1)
    fv, ff = np.asarray(fine.vertices), np.asarray(fine.triangles).astype(np.int64)
    rows = compare_meshes(v, f, {"same": v.copy(), "remeshed": (fv, ff), "reordered": (v.copy(), f[:, [1, 2, 0]][::-1])},
                          filters=())
    by = {r["method"]: r for r in rows}
    assert by["same"]["vertex_rms"] == 0.0 and by["same"]["hausdorff"] < 1e-6
    for name in ("remeshed", "reordered"):
        r = by[name]
        assert r["vertex_rms"] is None and r["vertex_max"] is None
        assert r["surface_rms"] < 1e-6 and r["hausdorff"] < 1e-6  # float32 closest points
        assert r["normal_p95_deg"] < 1e-2


def test_closest_face_normal_errors_of_a_tilted_plane():
    from mlspipe.metrics import closest_face_normal_errors

    n = 8
    x, y = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    v = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]
    f = np.array([(j * n + i, j * n + i + 1, (j + 1) * n + i + 1) for j in range(n - 1) for i in range(n - 1)]
                 + [(j * n + i, (j + 1) * n + i + 1, (j + 1) * n + i) for j in range(n - 1) for i in range(n - 1)])
    t = np.radians(10.0)
    tilted = v @ np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]]).T
    small = tilted[:, :] * 0.5  # well inside the reference, every centroid over some face
    err, near = closest_face_normal_errors(small, f, v, f)
    np.testing.assert_allclose(err, 10.0, atol=1e-4)
    assert near.min() >= 0 and near.max() < len(f)
