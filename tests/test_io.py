"""Readers and writers: accepted formats, renormalised normals, clear errors on bad files."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.io import savemat

from mlspipe.io import InputError, load_field, read_mesh, read_points, save_field, write_mesh, write_points


def write(path, text):
    path.write_text(text)
    return path


def test_csv_2d_and_3d_any_column_order(tmp_path):
    p2 = write(tmp_path / "a.csv", "x,y,nx,ny\n0,1,0,2\n1,2,3,0\n")
    pts, nrm = read_points(p2)
    assert pts.tolist() == [[0, 1], [1, 2]]
    assert nrm.tolist() == [[0, 1], [1, 0]]              # renormalised
    p3 = write(tmp_path / "b.csv", "nz,x,y,z,nx,ny\n5,1,2,3,0,0\n")
    pts, nrm = read_points(p3)
    assert pts.tolist() == [[1, 2, 3]] and nrm.tolist() == [[0, 0, 1]]


def test_write_then_read_is_exact(tmp_path, rng):
    pts = rng.normal(size=(50, 2))
    nrm = rng.normal(size=(50, 2))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    write_points(tmp_path / "p.csv", pts, nrm)
    back = read_points(tmp_path / "p.csv")
    assert np.array_equal(back[0], pts)
    assert np.allclose(back[1], nrm, rtol=0, atol=1e-15)


def test_mat_variables(tmp_path):
    savemat(tmp_path / "c.mat", {"xi": [[0.0, 1.0, 2.0]], "yi": [[1.0, 1.0, 1.0]],
                                 "nix": [[3.0, 0.0, 0.002]], "niy": [[4.0, 1.0, 0.0]]})
    pts, nrm = read_points(tmp_path / "c.mat")
    assert pts.shape == (3, 2)
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1)
    assert np.allclose(nrm[0], [0.6, 0.8])


def test_open3d_formats_with_normals(tmp_path, rng):
    import open3d as o3d

    pts = rng.normal(size=(30, 3))
    nrm = rng.normal(size=(30, 3))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    cloud.normals = o3d.utility.Vector3dVector(nrm)
    for ext in ("ply", "xyzn"):
        path = tmp_path / f"c.{ext}"
        assert o3d.io.write_point_cloud(str(path), cloud)
        got_p, got_n = read_points(path)
        assert np.allclose(got_p, pts, atol=1e-6)
        assert np.allclose(got_n, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), atol=1e-6)
    cloud.normals = o3d.utility.Vector3dVector(np.zeros((0, 3)))
    assert o3d.io.write_point_cloud(str(tmp_path / "bare.ply"), cloud)
    with pytest.raises(InputError, match="bare.ply: has no normals"):
        read_points(tmp_path / "bare.ply")


@pytest.mark.parametrize("name, text, message", [
    ("h.csv", "x,y,z\n1,2,3\n", "header 'x,y,z' is not"),
    ("e.csv", "", "is empty"),
    ("o.csv", "x,y,nx,ny\n", "contains no points"),
    ("s.csv", "x,y,nx,ny\n0,0,1,0\n1,2,3\n", "line 3: expected 4 values, got 3"),
    ("t.csv", "x,y,nx,ny\n0,0,1,zero\n", "line 2: not a number"),
    ("n.csv", "x,y,nx,ny\n0,nan,1,0\n", "point 0 has non-finite coordinates"),
    ("z.csv", "x,y,nx,ny\n0,0,1,0\n1,1,0,0\n", "1 zero-length normal"),
    ("p.xyz", "0 0 0\n", ".xyz files carry no normals"),
    ("q.txt", "0 0 0\n", "unknown point-set format '.txt'"),
    ("bad.mat", "not a mat file", "not a readable MATLAB file"),
    ("bad.ply", "garbage", "Open3D read no points"),
])
def test_malformed_point_files_name_file_and_problem(tmp_path, name, text, message):
    path = write(tmp_path / name, text)
    with pytest.raises(InputError) as err:
        read_points(path)
    assert str(err.value).startswith(str(path) + ": ")
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_mat_missing_and_mismatched_variables(tmp_path):
    savemat(tmp_path / "m.mat", {"xi": [[0.0]], "yi": [[0.0]], "nix": [[1.0]]})
    with pytest.raises(InputError, match="missing variable\\(s\\) niy"):
        read_points(tmp_path / "m.mat")
    savemat(tmp_path / "k.mat", {"xi": [[0.0, 1.0]], "yi": [[0.0]], "nix": [[1.0]], "niy": [[0.0]]})
    with pytest.raises(InputError, match="different lengths"):
        read_points(tmp_path / "k.mat")


def test_outputs_get_the_usual_permissions(tmp_path):
    import os
    import stat

    umask = os.umask(0o022)
    try:
        write_points(tmp_path / "p.csv", np.zeros((1, 2)), np.array([[0.0, 1.0]]))
    finally:
        os.umask(umask)
    assert stat.S_IMODE((tmp_path / "p.csv").stat().st_mode) == 0o644


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_points(tmp_path / "nope.csv")


def test_exercise_curves_have_non_unit_normals_and_read_unit(shared_data):
    for k in (1, 2, 3):
        mat = read_points(shared_data / "curves" / f"curve_data{k}.mat")
        csv = read_points(shared_data / "curves" / f"curve_data{k}.csv")
        assert mat[0].shape == (101, 2)
        assert np.allclose(np.linalg.norm(mat[1], axis=1), 1, atol=1e-14)
        assert np.allclose(mat[0], csv[0]) and np.allclose(mat[1], csv[1])


def test_field_round_trip_and_validation(tmp_path):
    x, y = np.linspace(0, 1, 4), np.linspace(0, 2, 3)
    f = np.arange(12.0).reshape(3, 4)
    defined = f > 2
    save_field(tmp_path / "f.npz", x, y, f, defined, sigma=0.5)
    back = load_field(tmp_path / "f.npz")
    assert np.array_equal(back["f"], f) and np.array_equal(back["defined"], defined)
    assert float(back["sigma"]) == 0.5
    with pytest.raises(ValueError, match="finite"):
        save_field(tmp_path / "g.npz", x, y, np.full((3, 4), np.nan), defined)
    assert not (tmp_path / "g.npz").exists()
    with pytest.raises(ValueError, match="shape"):
        save_field(tmp_path / "g.npz", x, y, f.T, defined.T)
    np.savez(tmp_path / "h.npz", x=x, y=y)
    with pytest.raises(InputError, match="missing array\\(s\\) f, defined"):
        load_field(tmp_path / "h.npz")


# --- meshes -----------------------------------------------------------------------------

def tetrahedron():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) + 0.123456789012345
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    n = v - v.mean(axis=0)
    return v, f, n / np.linalg.norm(n, axis=1, keepdims=True)


@pytest.mark.parametrize("ext", ["off", "ply", "obj"])
@pytest.mark.parametrize("with_normals", [True, False])
def test_mesh_round_trip_is_exact(tmp_path, ext, with_normals):
    v, f, n = tetrahedron()
    path = tmp_path / f"t.{ext}"
    write_mesh(path, v, f, n if with_normals else None)
    back = read_mesh(path)
    assert np.array_equal(back.vertices, v)
    assert np.array_equal(back.faces, f)
    if with_normals:
        assert np.allclose(back.normals, n, atol=1e-7)   # Open3D parses OFF normals in float32
    else:
        assert back.normals is None


def test_noff_normals_are_renormalised_and_order_kept(tmp_path):
    text = "NOFF\n4 2 0\n0 0 0 0 0 5\n1 0 0 0 0 2\n1 1 0 0 0 3\n0 1 0 0 0 9\n4 0 1 2 3\n3 0 2 3\n"
    m = read_mesh(write(tmp_path / "q.off", text))
    assert m.vertices[:, 0].tolist() == [0, 1, 1, 0]
    assert np.allclose(m.normals, [[0, 0, 1]] * 4)
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 3]]   # quad fan-triangulated
    one_line = write(tmp_path / "l.off", "NOFF 3 1 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n")
    assert read_mesh(one_line).faces.shape == (1, 3)


@pytest.mark.parametrize("text, message", [
    ("OFF\n3 1 0\n0 0 0\n1 0\n", "truncated"),
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n", "face indices out of range"),
    ("OFF\n3 1 0\n0 0 0\n1 x 0\n0 1 0\n3 0 1 2\n", "line 4: not a number"),
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n", "a face needs a count >= 3"),
    ("PLY\n", "not an OFF file"),
    ("NOFF\n1 0 0\n0 0 0 nan 0 1\n", "non-finite"),
])
def test_malformed_off(tmp_path, text, message):
    path = write(tmp_path / "bad.off", text)
    with pytest.raises(InputError, match=message) as err:
        read_mesh(path)
    assert str(err.value).startswith(str(path))


@pytest.mark.parametrize("name, text", [
    ("q.off", "OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n"),
    ("q.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n"),
    ("q.ply", "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
              "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
              "4 0 1 2 3\n"),
])
def test_polygons_are_triangulated_with_a_warning(tmp_path, caplog, name, text):
    """The connectivity is then not the file's: the reader says so, naming the file."""
    path = write(tmp_path / name, text)
    with caplog.at_level("WARNING", logger="mlspipe.io"):
        m = read_mesh(path)
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert f"{path}: of its 1 faces" in caplog.text and "fan-triangulated into 2 triangles" in caplog.text


def test_zero_stored_normals_mean_no_normal(tmp_path, caplog):
    """A zero normal is read as "no normal at this vertex" (zero row, a warning naming the
    file), not refused; all zero is a file without normals."""
    text = "NOFF\n4 1 0\n0 0 0 0 0 3\n1 0 0 0 0 0\n0 1 0 0 0 2\n5 5 5 0 0 0\n3 0 1 2\n"
    path = write(tmp_path / "z.off", text)
    with caplog.at_level("WARNING", logger="mlspipe.io"):
        m = read_mesh(path)
    np.testing.assert_array_equal(m.normals, [[0, 0, 1], [0, 0, 0], [0, 0, 1], [0, 0, 0]])
    assert f"{path}: 2 stored vertex normal(s) are zero (first at vertex 1)" in caplog.text
    none = read_mesh(write(tmp_path / "n.off", "NOFF\n3 1 0\n0 0 0 0 0 0\n1 0 0 0 0 0\n0 1 0 0 0 0\n3 0 1 2\n"))
    assert none.normals is None


def test_truncated_ply_is_detected(tmp_path):
    v, f, _ = tetrahedron()
    write_mesh(tmp_path / "t.ply", v, f)
    raw = (tmp_path / "t.ply").read_bytes()
    (tmp_path / "cut.ply").write_bytes(raw[: len(raw) - 20])
    with pytest.raises(InputError, match="truncated or malformed"):
        read_mesh(tmp_path / "cut.ply")


def test_write_mesh_refuses_nan_and_leaves_nothing(tmp_path):
    v, f, _ = tetrahedron()
    v[0, 0] = np.nan
    for ext in ("off", "ply", "obj"):
        with pytest.raises(ValueError, match="finite"):
            write_mesh(tmp_path / f"x.{ext}", v, f)
    assert list(tmp_path.iterdir()) == []


def test_obj_keeps_file_vertex_order():
    # Open3D's OBJ reader renumbers vertices by first use; ours must not.
    import pymeshlab

    from mlspipe.datasets import pymeshlab_sample_mesh

    path = pymeshlab_sample_mesh("bunny.obj")
    ours = read_mesh(path)
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(path))
    assert np.array_equal(ours.vertices, ms.current_mesh().vertex_matrix())
    assert ours.vertices.shape == (28088, 3) and ours.normals is not None


@pytest.mark.parametrize("body, message", [
    ("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 1 0\nf 1 2 4\n", "line 3: vertex 2 has no three finite coordinates"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 9\n", "1 of its 2 triangles were dropped"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 3 3\n", "1 of its 2 triangles were dropped"),
])
def test_obj_that_the_reader_would_clean_is_refused(tmp_path, body, message):
    # PyMeshLab drops such vertices (renumbering the rest) and faces without a word
    path = write(tmp_path / "bad.obj", body)
    with pytest.raises(InputError, match=message):
        read_mesh(path)


def test_obj_per_corner_normals_are_not_taken_for_vertex_normals(tmp_path):
    # one "vn" for every corner: PyMeshLab's per-vertex normals would be its own, not the file's
    path = write(tmp_path / "corner.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 1 0 0\n"
                                          "f 1//1 2//1 3//1\nf 2//1 4//1 3//1\n")
    m = read_mesh(path)
    assert m.normals is None and m.faces.shape == (2, 3)
    quad = read_mesh(write(tmp_path / "quad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n"))
    assert quad.faces.shape == (2, 3)  # a polygon of k corners is k - 2 triangles


def test_writing_alpha_to_jpeg_says_it_is_dropped(tmp_path, caplog):
    from mlspipe.io import read_image, write_image

    rgba = np.zeros((8, 8, 4), np.uint8)
    rgba[..., 3] = 128
    with caplog.at_level("WARNING", logger="mlspipe.io"):
        write_image(tmp_path / "a.jpg", rgba)
    assert "alpha" in caplog.text and read_image(tmp_path / "a.jpg").shape[2] == 3
    caplog.clear()
    with caplog.at_level("WARNING", logger="mlspipe.io"):
        write_image(tmp_path / "a.png", rgba)
    assert not caplog.text
