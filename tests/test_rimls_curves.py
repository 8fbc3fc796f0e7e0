"""Issue 4, item 3: on a noisy square and star with 5% outliers, the RIMLS zero level set
stays closer to the true polygon than IMLS's and keeps the corners; the CLI runs RIMLS."""

from __future__ import annotations

import functools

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


def fields(points, normals):
    x, y = grid_axes(points, resolution=256, margin=0.15)
    rimls = RIMLSSurface(points, normals)  # library defaults: sigma = 2 spacings, sigma_n 0.4, sigma_r 0.5
    imls = IMLSSurface(points, normals, sigma=rimls.sigma)
    return (x, y, *rimls.grid(x, y)), (x, y, *imls.grid(x, y))


SEEDS = range(1, 11)
SHAPES = {"square": (square, SQUARE, 160), "star": (star, STAR, 200)}


@functools.lru_cache(maxsize=None)
def errors(shape, seed):
    """(RIMLS, IMLS) errors of one seeded noisy polygon with 5% outliers, each a dict with
    the two one-sided maxima, their maximum (Hausdorff), p95 and the worst corner."""
    gen, corners, n = SHAPES[shape]
    points, normals = gen(n, noise=0.005, outliers=0.05, seed=seed)
    truth = dense_polygon(corners)
    out = []
    for field in fields(points, normals):
        x, y, f, ok = field
        curve = max(zero_level_set(x, y, f, ok), key=len)
        to_truth = cKDTree(truth).query(curve)[0]     # reconstruction -> polygon
        to_curve = cKDTree(curve).query(truth)[0]     # polygon -> reconstruction
        out.append(dict(to_truth=to_truth.max(), to_curve=to_curve.max(),
                        hausdorff=max(to_truth.max(), to_curve.max()),
                        p95=np.percentile(np.r_[to_truth, to_curve], 95),
                        corner=cKDTree(curve).query(corners)[0].max()))
    return tuple(out)


# Measured over seeds 1-10 (docs/rimls.md): RIMLS / IMLS at the same sigma.
@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_true_polygon_is_closer_to_the_rimls_curve_on_every_seed(shape):
    # how far the true polygon is from the reconstruction: ratio 0.33-0.81 measured
    for seed in SEEDS:
        r, i = errors(shape, seed)
        assert r["to_curve"] <= 0.85 * i["to_curve"], (shape, seed, r, i)


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_rimls_curve_is_closer_in_the_95th_percentile_on_every_seed(shape):
    # the bulk of the curve, both ways: ratio 0.28-0.50 measured
    for seed in SEEDS:
        r, i = errors(shape, seed)
        assert r["p95"] <= 0.55 * i["p95"], (shape, seed, r, i)


def test_square_hausdorff_is_smaller_with_rimls_on_every_seed():
    # ratio 0.28-0.93 measured
    for seed in SEEDS:
        r, i = errors("square", seed)
        assert r["hausdorff"] < i["hausdorff"], (seed, r, i)


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_rimls_keeps_the_corners(shape):
    # every true corner within 0.023 of the RIMLS curve (sample spacing about 0.03-0.04)
    for seed in SEEDS:
        r, _ = errors(shape, seed)
        assert r["corner"] <= 0.025, (shape, seed, r)


def test_the_configured_examples_hausdorff_is_smaller_with_rimls():
    # The default run's figures (config.yaml: curves.datasets square_outliers and
    # star_outliers, drawn by the rimls stage). Over other seeds the star's Hausdorff
    # distance is not always smaller (see the xfail below); the seeds here are the
    # config's, read from it, not chosen by this test.
    import yaml

    from conftest import REPO

    cfg = yaml.safe_load((REPO / "config.yaml").read_text())
    names = cfg["rimls"]["curves"]["datasets"]
    assert sorted(names) == ["square_outliers", "star_outliers"]
    for name in names:
        gen = cfg["curves"]["datasets"][name]["generate"]
        shape = gen.pop("shape")
        assert gen.pop("noise") == 0.005 and gen.pop("outliers") == 0.05
        assert gen.pop("n") == SHAPES[shape][2]
        r, i = errors(shape, gen.pop("seed"))
        assert not gen
        assert r["hausdorff"] < 0.6 * i["hausdorff"], (name, r, i)   # measured 0.28 (square), 0.46 (star)


@pytest.mark.xfail(strict=True, reason=(
    "known limitation: an outlier lying next to the star grows a spur of the zero set; on "
    "seeds 5, 7-10 the spur joins the main RIMLS curve and the two-sided Hausdorff distance "
    "is larger than IMLS's (0.05-0.23 against 0.025-0.14), although the polygon-to-curve "
    "distance and p95 are better on every seed. See docs/rimls.md."))
def test_star_hausdorff_is_smaller_with_rimls_on_every_seed():
    for seed in SEEDS:
        r, i = errors("star", seed)
        assert r["hausdorff"] < i["hausdorff"], (seed, r, i)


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
