"""Issue 4, item 4: RIMLS keeps sharp edges where IMLS rounds them (noisy cube, fandisk)."""

from __future__ import annotations

import numpy as np
import pytest

from mlspipe.datasets import noisy_cube
from mlspipe.io import read_mesh
from mlspipe.meshes import vertex_normals as mesh_vertex_normals
from mlspipe.metrics import normal_angle_errors, sharp_edge_faces, vertex_errors
from mlspipe.mls import IMLSSurface, RIMLSSurface, rimls_smooth


def vertex_normals(v, f):
    """Unit area-weighted vertex normals (the noisy mesh's own normals)."""
    return mesh_vertex_normals(v, f)[0]


def imls_projection(v, n, sigma, steps=15):
    """Plain IMLS projection v <- v - f grad f, f from the input samples (for comparison)."""
    return IMLSSurface(v, n, sigma=sigma).project(v, iterations=steps).positions


def test_noisy_cube_rimls_keeps_edges_imls_rounds_them():
    clean, noisy, faces = noisy_cube(16, noise=0.1, seed=1)
    n = vertex_normals(noisy, faces)
    sharp = sharp_edge_faces(clean, faces, angle=30)
    assert 300 < sharp.sum() <= 12 * 16 * 2  # about one triangle per cell on each side of the 12 edges

    def errors(p):
        e = normal_angle_errors(p, clean, faces)
        return e[sharp].mean(), e.mean(), vertex_errors(p, clean).mean()

    spacing = RIMLSSurface(noisy, n).spacing
    e_in = errors(noisy)
    e_imls = errors(imls_projection(noisy, n, spacing))
    e_rimls = errors(rimls_smooth(noisy, n)[0])
    print(f"sharp-edge faces: input {e_in[0]:.2f}, IMLS {e_imls[0]:.2f}, RIMLS {e_rimls[0]:.2f} deg")
    # measured: input 7.3, IMLS (sigma = 1 spacing) 12.0, RIMLS (defaults) 2.5 degrees
    assert e_rimls[0] <= 0.35 * e_imls[0]
    assert e_rimls[0] <= 4.0 and e_rimls[0] < 0.5 * e_in[0]
    assert e_rimls[1] < 0.5 * e_in[1]  # and over all faces
    assert e_rimls[2] < 0.5 * e_in[2]  # and per vertex


@pytest.mark.shared_data
def test_fandisk_defaults_within_4_degrees_on_sharp_faces(shared_data):
    clean = read_mesh(shared_data / "meshes/sharp/fandisk.off")
    noisy = read_mesh(shared_data / "meshes/sharp/fandisk_noisy0.1.off")
    faces = noisy.faces
    assert np.array_equal(faces, clean.faces)
    n = vertex_normals(noisy.vertices, faces)
    sharp = sharp_edge_faces(clean.vertices, faces, angle=30)
    out, info = rimls_smooth(noisy.vertices, n)  # library defaults, nothing tuned per mesh
    e = normal_angle_errors(out, clean.vertices, faces)
    e_in = normal_angle_errors(noisy.vertices, clean.vertices, faces)
    print(f"fandisk sharp-edge faces: input {e_in[sharp].mean():.2f}, RIMLS {e[sharp].mean():.2f} deg; "
          f"all faces {e.mean():.2f} deg")
    assert info.defined.all()
    # measured 3.81 (input 9.33; PyMeshLab's best RIMLS 5.08): the goal is <= 4
    assert e[sharp].mean() <= 4.0
    assert e.mean() <= 2.5
    assert vertex_errors(out, clean.vertices).mean() < 0.5 * vertex_errors(noisy.vertices, clean.vertices).mean()


def test_smooth_cli_rimls_is_the_library_and_keeps_the_cube_sharp(tmp_path):
    # `mlspipe smooth --method rimls` = rimls_smooth on the mesh's own (face) normals,
    # and in the comparison table its sharp-edge normal error beats IMLS's
    from conftest import run_cli
    from mlspipe.compare import mesh_metrics
    from mlspipe.io import read_mesh, write_mesh

    clean, noisy, faces = noisy_cube(12, noise=0.1, seed=5)
    write_mesh(tmp_path / "cube.off", noisy, faces)
    run_cli("smooth", tmp_path / "cube.off", "--method", "rimls", "-o", tmp_path / "r.off")
    run_cli("smooth", tmp_path / "cube.off", "--sigma-edges", "2", "--iterations", "5", "-o", tmp_path / "i.off")
    ours = read_mesh(tmp_path / "r.off").vertices
    n, _ = mesh_vertex_normals(noisy, faces)
    want, _ = rimls_smooth(noisy, n)
    np.testing.assert_allclose(ours, want, rtol=0, atol=1e-12)
    r = mesh_metrics(ours, clean, faces)
    i = mesh_metrics(read_mesh(tmp_path / "i.off").vertices, clean, faces)
    assert r["sharp_faces"] > 0 and r["sharp_normal_mean_deg"] < 0.5 * i["sharp_normal_mean_deg"]
    proc = run_cli("smooth", tmp_path / "cube.off", "--method", "rimls", "--normals", "smoothed",
                   "-o", tmp_path / "x.off", check=False)
    assert proc.returncode == 1 and "--method rimls takes --normals auto, file or faces" in proc.stderr
    assert not (tmp_path / "x.off").exists()
