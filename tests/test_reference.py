"""PyMeshLab references: the smoothing filters move the vertices, a filter that moved
nothing is refused, and ``mlspipe compare`` writes its table and chart."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from mlspipe.io import write_mesh
from mlspipe.meshes import noisy_primitive, vertex_normals
from mlspipe.reference import ReferenceError, meshlab_mls_projection, meshlab_smoothing

from conftest import run_cli


@pytest.fixture(scope="module")
def noisy_sphere():
    return noisy_primitive("sphere", resolution=20, noise=0.005, seed=11)


@pytest.mark.parametrize("name", ["taubin", "laplacian", "two_step"])
def test_smoothing_filters_move_and_smooth(noisy_sphere, name):
    noisy, clean = noisy_sphere
    before = noisy.vertices.copy()
    out = meshlab_smoothing(noisy.vertices, noisy.faces, name)
    np.testing.assert_array_equal(noisy.vertices, before)  # input untouched
    assert out.shape == before.shape and np.isfinite(out).all()
    assert np.count_nonzero(np.any(out != before, axis=1)) > 0.9 * len(before)
    if name != "two_step":  # two-step (normal threshold 60°) roughens this coarse sphere: measured, not asserted
        assert np.std(np.linalg.norm(out, axis=1)) < np.std(np.linalg.norm(before, axis=1))


def test_wrapper_refuses_a_filter_that_moved_nothing(noisy_sphere):
    noisy, _ = noisy_sphere
    # zero smoothing steps: PyMeshLab runs and leaves every vertex where it was
    with pytest.raises(ReferenceError, match="moved 0 of"):
        meshlab_smoothing(noisy.vertices, noisy.faces, "laplacian", stepsmoothnum=0)
    with pytest.raises(ReferenceError, match="moved 0 of"):
        meshlab_smoothing(noisy.vertices, noisy.faces, "taubin", stepsmoothnum=0)
    # a result that differs from the input only by single-precision rounding moved nothing
    from mlspipe.reference import _checked

    v = noisy.vertices + 100.0  # away from the origin, where float32 rounding is larger
    with pytest.raises(ReferenceError, match="moved 0 of"):
        _checked("a float32 round trip", v.astype(np.float32), v, 1)
    nudged = v.copy()
    nudged[7] += 1e-3  # 1e-3 of the sphere's radius: a real move
    assert _checked("one vertex moved", nudged, v, 1) is not None
    # a real filter on the mesh far from the origin (a georeferenced scan) still counts
    far = noisy.vertices + 1e5
    out = meshlab_smoothing(far, noisy.faces, "taubin")
    assert np.abs(out - far).max() < 0.1  # smaller than 1e-6 of the coordinates
    # and it can be asked for more than moved
    with pytest.raises(ReferenceError, match="fewer than"):
        meshlab_smoothing(noisy.vertices, noisy.faces, "laplacian", min_moved=len(noisy.vertices) + 1)


def test_mls_filters_move_the_vertices(noisy_sphere):
    noisy, _ = noisy_sphere
    n, _ = vertex_normals(noisy.vertices, noisy.faces)
    for method in ("rimls", "apss"):
        out = meshlab_mls_projection(noisy.vertices, n, noisy.vertices, method=method, filter_scale=4)
        assert np.count_nonzero(np.any(out != noisy.vertices, axis=1)) > 0.5 * len(out)


def test_unknown_filter_and_bad_faces(noisy_sphere):
    noisy, _ = noisy_sphere
    with pytest.raises(ValueError, match="filter must be one of"):
        meshlab_smoothing(noisy.vertices, noisy.faces, "bilateral")
    with pytest.raises(ValueError, match="need faces"):
        meshlab_smoothing(noisy.vertices, np.zeros((0, 3), int))


def test_cli_compare_writes_table_json_and_chart(tmp_path, noisy_sphere):
    noisy, clean = noisy_sphere
    write_mesh(tmp_path / "noisy.ply", noisy.vertices, noisy.faces)
    write_mesh(tmp_path / "clean.ply", clean.vertices, clean.faces, clean.normals)
    run_cli("smooth", tmp_path / "noisy.ply", "-o", tmp_path / "ours.ply")
    run_cli("compare", tmp_path / "noisy.ply", "--clean", tmp_path / "clean.ply", "--result",
            f"ours={tmp_path / 'ours.ply'}", "-o", tmp_path / "t.csv")
    rows = list(csv.DictReader(open(tmp_path / "t.csv")))
    methods = [r["method"] for r in rows]
    assert methods[0] == "input (noisy)" and methods[-1] == "ours"
    assert {"meshlab taubin", "meshlab laplacian", "meshlab two_step"} <= set(methods)
    assert any(m.startswith("meshlab rimls") for m in methods) and any(m.startswith("meshlab apss") for m in methods)
    for r in rows:
        # a sphere has no sharp edge: that column is empty, never NaN
        assert r["sharp_faces"] == "0" and r["sharp_normal_mean_deg"] == ""
        for k, v in r.items():
            if k not in ("method", "seconds", "sharp_normal_mean_deg"):
                assert math.isfinite(float(v)), (r["method"], k, v)
    by = {r["method"]: r for r in rows}
    assert float(by["ours"]["out_to_ref_rms"]) < 0.6 * float(by["input (noisy)"]["out_to_ref_rms"])
    data = json.loads((tmp_path / "t.json").read_text())
    assert data["reference"] == "clean" and len(data["rows"]) == len(rows)
    assert "NaN" not in (tmp_path / "t.json").read_text()
    assert (tmp_path / "t.png").stat().st_size > 10_000


def test_cli_compare_rejects_mismatched_ground_truth(tmp_path, noisy_sphere):
    noisy, _ = noisy_sphere
    other, _ = noisy_primitive("sphere", resolution=12, noise=0.0)
    write_mesh(tmp_path / "noisy.ply", noisy.vertices, noisy.faces)
    write_mesh(tmp_path / "other.ply", other.vertices, other.faces)
    proc = run_cli("compare", tmp_path / "noisy.ply", "--clean", tmp_path / "other.ply", "-o", tmp_path / "t.csv",
                   check=False)
    assert proc.returncode == 1 and "other.ply" in proc.stderr.splitlines()[-1]
    assert not (tmp_path / "t.csv").exists()


def test_cli_render_writes_an_image(tmp_path, noisy_sphere):
    noisy, clean = noisy_sphere
    write_mesh(tmp_path / "noisy.ply", noisy.vertices, noisy.faces)
    write_mesh(tmp_path / "clean.ply", clean.vertices, clean.faces)
    run_cli("render", tmp_path / "noisy.ply", tmp_path / "clean.ply", "--error-of", tmp_path / "noisy.ply",
            "--error-kind", "vertex", "--size", "200", "-o", tmp_path / "r.png")
    import matplotlib.image as mpimg

    img = mpimg.imread(tmp_path / "r.png")
    assert img.shape[1] > 2 * img.shape[0]  # three panels side by side
    assert img[..., :3].std() > 0.05  # not a blank image
