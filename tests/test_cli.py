"""The mlspipe command: help everywhere, a full round trip, one-line errors without output."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import run_cli
from mlspipe.cli import build_parser
from mlspipe.io import load_field, read_points
from mlspipe.mls import IMLSSurface


def subcommands():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return sorted(action.choices)


def test_console_script_is_installed():
    exe = Path(sys.executable).parent / "mlspipe"
    assert exe.exists() or shutil.which("mlspipe"), "the mlspipe console script is not installed"


@pytest.mark.parametrize("command", subcommands())
def test_every_subcommand_has_help(command):
    # in-process: argparse prints help and exits 0
    with pytest.raises(SystemExit) as done:
        build_parser().parse_args([command, "--help"])
    assert done.value.code == 0


def test_top_level_help_lists_curves_commands():
    out = run_cli("--help").stdout
    for cmd in ("generate-curve", "load-points", "field", "plot-field", "plot-fields"):
        assert cmd in out


def test_round_trip_generate_load_field_plot(tmp_path):
    raw, pts, fld, fig = (tmp_path / n for n in ("raw.csv", "pts.csv", "f.npz", "f.png"))
    run_cli("generate-curve", "--shape", "ellipse", "--n", "80", "--noise", "0.01", "--seed", "4", "-o", raw)
    run_cli("load-points", raw, "-o", pts)
    run_cli("field", pts, "-o", fld, "--sigma", "0.1", "--resolution", "40", "--margin", "0.2")
    run_cli("plot-field", fld, "--points", pts, "-o", fig)
    points, normals = read_points(pts)
    field = load_field(fld)
    x, y, f, defined = field["x"], field["y"], field["f"], field["defined"]
    assert x.size == 40 and f.shape == (y.size, x.size) and defined.dtype == bool
    assert float(field["sigma"]) == 0.1
    # margin 0.2 of the longer side around the bounding box
    span = np.ptp(points, axis=0).max()
    assert x[0] == pytest.approx(points[:, 0].min() - 0.2 * span, abs=1e-9)
    # the stored grid equals evaluating the library at the nodes: f[j, i] = f(x[i], y[j])
    X, Y = np.meshgrid(x, y)
    res = IMLSSurface(points, normals, sigma=0.1)(np.c_[X.ravel(), Y.ravel()])
    assert np.array_equal(res.defined.reshape(f.shape), defined)
    assert np.allclose(res.value.reshape(f.shape), f, rtol=1e-12, atol=1e-14)
    assert fig.stat().st_size > 10_000 and fig.read_bytes()[:4] == b"\x89PNG"


def test_plot_fields_side_by_side(tmp_path):
    pts = tmp_path / "p.csv"
    run_cli("generate-curve", "--shape", "square", "--n", "60", "-o", pts)
    fields = []
    for s in ("0.1", "0.2"):
        fields.append(tmp_path / f"f{s}.npz")
        run_cli("field", pts, "-o", fields[-1], "--sigma", s, "--resolution", "32")
    run_cli("plot-fields", *fields, "--points", pts, "--title", "sweep", "-o", tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 10_000


@pytest.mark.parametrize("args, message", [
    (["field", "{d}/missing.csv", "-o", "{d}/out.npz", "--sigma", "0.1"], "missing.csv: no such file"),
    (["field", "{d}/bad.csv", "-o", "{d}/out.npz", "--sigma", "0.1"], "bad.csv: line 3: expected 4 values"),
    (["field", "{d}/p3.csv", "-o", "{d}/out.npz", "--sigma", "0.1"], "p3.csv: needs 2D points"),
    (["field", "{d}/good.csv", "-o", "{d}/out.npz", "--sigma", "-1"], "sigma must be a finite number > 0"),
    (["load-points", "{d}/zero.csv", "-o", "{d}/out.csv"], "zero.csv: 1 zero-length normal"),
    (["plot-field", "{d}/good.csv", "-o", "{d}/out.png"], "good.csv: not a readable .npz field"),
])
def test_bad_input_gives_one_line_and_no_output(tmp_path, args, message):
    (tmp_path / "bad.csv").write_text("x,y,nx,ny\n0,0,1,0\n1,1\n")
    (tmp_path / "good.csv").write_text("x,y,nx,ny\n0,0,1,0\n1,0,1,0\n")
    (tmp_path / "zero.csv").write_text("x,y,nx,ny\n0,0,0,0\n")
    (tmp_path / "p3.csv").write_text("x,y,z,nx,ny,nz\n0,0,0,1,0,0\n")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    proc = run_cli(*[a.format(d=tmp_path) for a in args], check=False)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and message in lines[0], proc.stderr
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after == before          # no output, no temporary file, inputs untouched


@pytest.mark.parametrize("args, message", [
    (["smooth", "{d}/s.off", "-o", "{d}/s.off", "--sigma", "0.2"], "-o {d}/s.off: is the input {d}/s.off"),
    (["smooth", "{d}/s.off", "-o", "{d}/sub/../s.off", "--sigma", "0.2"], "is the input"),
    (["smooth", "{d}/s.off", "-o", "{d}/o.off", "--info", "{d}/afile/i.json", "--sigma", "0.2"],
     "--info {d}/afile/i.json: {d}/afile is not a directory"),
    (["smooth", "{d}/s.off", "-o", "{d}/o.off", "--info", "{d}/./o.off", "--sigma", "0.2"],
     "the same file as -o {d}/o.off"),
    (["add-noise", "{d}/s.off", "-o", "{d}/s.off", "--level", "0.01"], "is the input"),
    (["compare", "{d}/s.off", "--result", "x={d}/s.off", "--meshlab", "", "-o", "{d}/t.csv", "--chart", "{d}/s.off"],
     "is the input"),
    (["warp", "{d}/i.png", "--handles", "{d}/h.json", "-o", "{d}/i.png", "--method", "rigid"], "is the input"),
    (["warp", "{d}/i.png", "--handles", "{d}/h.json", "-o", "{d}", "--method", "rigid"], "is a directory"),
    (["compare", "{d}/s.off", "--meshlab", "", "-o", "{d}/t.json"], "--json {d}/t.json: the same file as -o"),
    (["compare", "{d}/s.off", "--meshlab", "", "-o", "{d}/t.png"], "--chart {d}/t.png: the same file as -o"),
])
def test_outputs_are_checked_before_any_work(tmp_path, args, message):
    """An output that is an input, collides with another output or cannot be written in its
    folder: one line naming the option, exit 1, every file as it was."""
    from mlspipe.io import Handles, write_handles, write_image, write_mesh
    from mlspipe.meshes import make_primitive

    m = make_primitive("sphere", resolution=8)
    write_mesh(tmp_path / "s.off", m.vertices, m.faces)
    (tmp_path / "afile").write_text("a file, not a folder")
    write_image(tmp_path / "i.png", np.full((20, 30, 3), 100, np.uint8))
    p = np.array([[2.0, 2.0], [20.0, 3.0], [10.0, 15.0]])
    write_handles(tmp_path / "h.json", Handles(p, p + 1.0, np.zeros((0, 2, 2)), np.zeros((0, 2, 2))))
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    proc = run_cli(*[a.format(d=tmp_path) for a in args], check=False)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and message.format(d=tmp_path) in lines[0], proc.stderr
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_an_input_path_with_an_equals_sign_is_only_that_path(tmp_path):
    """Only LABEL=PATH options are split at '=': 'noise=1.off' is a file name, and writing
    1.off beside it (twice) overwrites no input."""
    from mlspipe.io import write_mesh
    from mlspipe.meshes import make_primitive

    m = make_primitive("sphere", resolution=8)
    write_mesh(tmp_path / "noise=1.off", m.vertices, m.faces)
    for _ in range(2):
        run_cli("add-noise", tmp_path / "noise=1.off", "-o", tmp_path / "1.off", "--level", "0.01")
    assert (tmp_path / "1.off").exists()


def test_usage_errors_exit_nonzero(tmp_path):
    proc = run_cli("field", "x.csv", check=False)
    assert proc.returncode == 2 and "required" in proc.stderr
    proc = run_cli("generate-curve", "--shape", "circle", "-o", tmp_path / "c.csv", check=False)
    assert proc.returncode == 2 and "invalid choice" in proc.stderr


def test_exercise_curve_field(shared_data, tmp_path):
    out = tmp_path / "f.npz"
    run_cli("field", shared_data / "curves" / "curve_data1.mat", "-o", out, "--sigma", "0.2", "--resolution", "64")
    field = load_field(out)
    assert field["defined"].mean() > 0.5 and np.isfinite(field["f"]).all()


def _plane(path, n=12):
    x, y = np.meshgrid(np.arange(n), np.arange(n))
    v = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]
    f = [(a, a + 1, a + n + 1) for j in range(n - 1) for a in range(j * n, j * n + n - 1)]
    f += [(a, a + n + 1, a + n) for j in range(n - 1) for a in range(j * n, j * n + n - 1)]
    path.write_text(f"OFF\n{len(v)} {len(f)} 0\n" + "".join(f"{r[0]} {r[1]} {r[2]}\n" for r in v)
                    + "".join(f"3 {a} {b} {c}\n" for a, b, c in f))
    return path


def _one_line_error(proc, *needles):
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_mesh_commands_fail_in_one_line_before_writing(tmp_path):
    mesh = tmp_path / "s.ply"
    run_cli("-q", "get-mesh", "primitive:sphere", "--resolution", "8", "-o", mesh)
    # an unwritable chart format: refused before the tables are written
    _one_line_error(run_cli("-q", "compare", mesh, "--meshlab", "taubin", "--chart", tmp_path / "c.txt",
                            "-o", tmp_path / "e" / "t.csv", check=False), "--chart", "c.txt")
    assert not (tmp_path / "e").exists()
    # --info naming a directory: refused before the mesh is written
    (tmp_path / "info.json").mkdir()
    _one_line_error(run_cli("-q", "smooth", mesh, "-o", tmp_path / "p" / "out.off", "--info", tmp_path / "info.json",
                            check=False), "--info", "is a directory")
    assert not (tmp_path / "p").exists()
    _one_line_error(run_cli("-q", "render", mesh, "--size", "0", "-o", tmp_path / "r.png", check=False), "--size")
    for option, value in (("--normal-scale", "-1"), ("--normal-scale", "nan"), ("--tangential", "-2")):
        _one_line_error(run_cli("-q", "smooth", mesh, "-o", tmp_path / "n.off", option, value, check=False), option)
    assert not (tmp_path / "n.off").exists()
    assert not (tmp_path / "r.png").exists()
    # a MeshLab filter that moves nothing (RIMLS on a plane) is refused in one line, not a traceback
    plane = _plane(tmp_path / "plane.off")
    _one_line_error(run_cli("-q", "compare", plane, "--meshlab", "rimls", "-o", tmp_path / "c.csv", check=False),
                    "rimls moved 0")
    assert not (tmp_path / "c.csv").exists()


def test_smooth_with_sigma_needs_no_edge_scale(tmp_path):
    # a tetrahedron: three steps of 1-ring averaging collapse it to a point, so the mesh
    # scale is 0; with --sigma given none is needed
    tet = tmp_path / "tet.off"
    tet.write_text("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")
    run_cli("-q", "smooth", tet, "-o", tmp_path / "t.off", "--sigma", "0.5")
    assert (tmp_path / "t.off").exists()


def test_compare_takes_a_remeshed_result(tmp_path):
    o3d = pytest.importorskip("open3d")
    from mlspipe.io import write_mesh

    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=10)
    fine = sphere.subdivide_midpoint(1)
    write_mesh(tmp_path / "in.ply", np.asarray(sphere.vertices), np.asarray(sphere.triangles))
    write_mesh(tmp_path / "fine.ply", np.asarray(fine.vertices), np.asarray(fine.triangles))
    run_cli("-q", "compare", tmp_path / "in.ply", "--meshlab", "", "--result", f"fine={tmp_path / 'fine.ply'}",
            "-o", tmp_path / "t.csv")
    import json

    row = json.loads((tmp_path / "t.json").read_text())["rows"][0]
    assert row["method"] == "fine" and row["vertex_rms"] is None and row["hausdorff"] < 1e-6
