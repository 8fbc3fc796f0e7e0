"""Issue 4, item 3: on a noisy square and star with 5% outliers, the RIMLS zero level set
stays closer to the true polygon than IMLS's and keeps the corners; the CLI runs RIMLS."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from conftest import run_cli
from mlspipe.datasets import square, star
from mlspipe.grid import grid_axes, zero_level_set
from mlspipe.io import load_field, read_points
from mlspipe.mls import IMLSSurface, RIMLSSurface

H = 0.8
SQUARE = np.array([[-H, -H], [H, -H], [H, H], [-H, H]])
_ANG = np.pi / 2 + np.arange(10) * 2 * np.pi / 10
STAR = np.c_[np.where(np.arange(10) % 2 == 0, 0.95, 0.45) * np.cos(_ANG),
             np.where(np.arange(10) % 2 == 0, 0.95, 0.45) * np.sin(_ANG)]


def dense_polygon(v, n=4000):
    e = np.roll(v, -1, 0) - v
    cum = np.r_[0, np.cumsum(np.linalg.norm(e, axis=1))]
    s = np.linspace(0, cum[-1], n, endpoint=False)
    i = np.searchsorted(cum, s, side="right") - 1
    return v[i] + ((s - cum[i]) / (cum[i + 1] - cum[i]))[:, None] * e[i]


def curve_errors(field, corners):
    """Hausdorff distance, 95th percentile of both one-sided distances, and worst corner
    distance between the main zero-level curve (the polyline with most vertices; each
    isolated outlier adds a small separate loop) and the true polygon."""
    x, y, f, ok = field
    curve = max(zero_level_set(x, y, f, ok), key=len)
    truth = dense_polygon(corners)
    a, b = cKDTree(truth).query(curve)[0], cKDTree(curve).query(truth)[0]
    return max(a.max(), b.max()), np.percentile(np.r_[a, b], 95), cKDTree(curve).query(corners)[0].max()


def fields(points, normals):
    x, y = grid_axes(points, resolution=256, margin=0.15)
    rimls = RIMLSSurface(points, normals)  # library defaults: sigma = 2 spacings, sigma_n 0.4, sigma_r 0.5
    imls = IMLSSurface(points, normals, sigma=rimls.sigma)
    return (x, y, *rimls.grid(x, y)), (x, y, *imls.grid(x, y))


# The default Snakemake run uses these two data sets (config.yaml, curves.datasets).
@pytest.mark.parametrize("shape, corners, kwargs, measured", [
    ("square", SQUARE, dict(n=160, seed=3), (0.0089, 0.0319)),
    ("star", STAR, dict(n=200, seed=4), (0.0113, 0.0246)),
])
def test_rimls_curve_is_closer_to_the_polygon_than_imls(shape, corners, kwargs, measured):
    gen = square if shape == "square" else star
    points, normals = gen(noise=0.005, outliers=0.05, **kwargs)
    f_rimls, f_imls = fields(points, normals)
    h_r, p_r, c_r = curve_errors(f_rimls, corners)
    h_i, p_i, c_i = curve_errors(f_imls, corners)
    print(f"{shape}: Hausdorff RIMLS {h_r:.4f} IMLS {h_i:.4f}; p95 {p_r:.4f} {p_i:.4f}; corners {c_r:.4f} {c_i:.4f}")
    # measured Hausdorff (RIMLS, IMLS at the same sigma): square 0.0089, 0.0319; star 0.0113, 0.0246
    assert h_r <= 0.6 * h_i
    assert p_r <= 0.6 * p_i
    # corners kept: the curve passes within half a sample spacing of every true corner
    spacing = RIMLSSurface(points, normals).spacing
    assert c_r <= 0.5 * spacing and c_r <= 0.015


def test_rimls_curve_is_closer_in_the_95th_percentile_on_every_seed():
    # The Hausdorff distance is a maximum: on some seeds an outlier lying next to the
    # curve grows a spur of the zero set (for both methods, sometimes longer for RIMLS;
    # docs/rimls.md). The bulk of the curve is closer for RIMLS on every seed tried.
    for seed in range(1, 6):
        for gen, corners in ((square, SQUARE), (star, STAR)):
            points, normals = gen(noise=0.005, outliers=0.05, seed=seed)
            f_rimls, f_imls = fields(points, normals)
            p_r, p_i = curve_errors(f_rimls, corners)[1], curve_errors(f_imls, corners)[1]
            assert p_r <= 0.6 * p_i, (gen.__name__, seed, p_r, p_i)  # measured ratios 0.3-0.5


def test_field_cli_rimls(tmp_path):
    pts = tmp_path / "sq.csv"
    run_cli("generate-curve", "--shape", "square", "--noise", "0.005", "--outliers", "0.05", "--seed", "3",
            "-o", pts)
    out = tmp_path / "rimls.npz"
    proc = run_cli("field", pts, "-o", out, "--method", "rimls", "--kernel", "gaussian", "--sigma-n", "0.4",
                   "--sigma-r", "0.5", "--max-refit", "3", "--max-iters", "15", "--resolution", "64")
    assert "rimls field" in proc.stderr and "samples projected onto f = 0" in proc.stderr
    field = load_field(out)
    assert str(field["method"]) == "rimls" and str(field["kernel"]) == "gaussian"
    p, n = read_points(pts)
    x, y = field["x"], field["y"]
    f, ok = RIMLSSurface(p, n).grid(x, y)
    np.testing.assert_array_equal(field["f"], f)
    np.testing.assert_array_equal(field["defined"], ok)
    out2 = tmp_path / "meshlab.npz"
    run_cli("field", pts, "-o", out2, "--method", "rimls", "--kernel", "meshlab", "--filter-scale", "4",
            "--resolution", "64")
    assert float(load_field(out2)["filter_scale"]) == 4.0
    helptext = run_cli("field", "--help").stdout
    for flag in ("--kernel", "--filter-scale", "--sigma-n", "--sigma-r", "--max-refit", "--max-iters"):
        assert flag in helptext
    assert "(default 0.4)" in " ".join(helptext.split())


@pytest.mark.parametrize("args, message", [
    (["--method", "imls"], "--sigma is required with --method imls"),
    (["--method", "rimls", "--max-refit", "0"], "--max-refit must be >= 1"),
    (["--method", "rimls", "--sigma-n", "0"], "--sigma-n must be > 0"),
    (["--method", "rimls", "--sigma-r", "-1"], "--sigma-r must be >= 0"),
    (["--method", "rimls", "--filter-scale", "0", "--kernel", "meshlab"], "--filter-scale must be > 0"),
])
def test_field_cli_rejects_bad_options_without_output(tmp_path, args, message):
    pts = tmp_path / "sq.csv"
    run_cli("generate-curve", "--shape", "square", "-o", pts)
    out = tmp_path / "f.npz"
    proc = run_cli("field", pts, "-o", out, *args, check=False)
    assert proc.returncode != 0
    assert message in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()
