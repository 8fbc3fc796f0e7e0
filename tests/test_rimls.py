"""RIMLS against truths: a brute-force loop, IMLS as a limit, fixed points, outliers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mlspipe.kernels.rimls import meshlab_radius
from mlspipe.mls import MESHLAB_RIMLS, IMLSSurface, RIMLSSurface, filter_normals, rimls_smooth


# --- a brute-force RIMLS, one query at a time, straight from the paper's pseudo-code ----

def brute_rimls(x, points, normals, support, scale, *, compact, sigma_n, sigma_r, max_refit,
                refit_threshold=1e-3):
    """f and grad f at one query by plain loops over all samples (no search structure)."""
    d = x - points                                 # (n, dim)
    r2 = np.einsum("ij,ij->i", d, d)
    inside = r2 < support**2
    if not inside.any():
        return None
    d, r2, nrm, R, s = d[inside], r2[inside], normals[inside], support[inside], scale[inside]
    if compact:
        t = 1.0 - r2 / R**2
        phi = t**4
        dphi = -8.0 / R**2 * t**3                  # grad phi = dphi * (x - p)
    else:
        phi = np.exp(-r2 / s**2)
        dphi = -2.0 / s**2 * phi
    g = np.einsum("ij,ij->i", d, nrm)
    f, grad = 0.0, np.zeros(x.size)
    for k in range(max_refit):
        prev_f, prev_grad = f, grad
        if k == 0:
            alpha = np.ones_like(phi)
        else:
            alpha = np.ones_like(phi)
            if math.isfinite(sigma_n):
                alpha *= np.exp(-np.sum((nrm - prev_grad) ** 2, axis=1) / sigma_n**2)
            if sigma_r > 0 and math.isfinite(sigma_r):
                alpha *= np.exp(-(((g - prev_f) / (sigma_r * s)) ** 2))
        w = alpha * phi
        gw = (alpha * dphi)[:, None] * d
        f = np.sum(w * g) / np.sum(w)
        grad = (np.sum(w[:, None] * nrm, axis=0) + np.sum(gw * (g - f)[:, None], axis=0)) / np.sum(w)
        if k >= 0 and np.sum((grad - prev_grad) ** 2) <= refit_threshold:
            break
    return f, grad


def noisy_sphere(rng, n, dim, noise=0.02):
    p = rng.standard_normal((n, dim))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    nrm = p + 0.2 * rng.standard_normal((n, dim))
    return p + noise * rng.standard_normal((n, dim)), nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", ["gaussian", "meshlab"])
@pytest.mark.parametrize("sigma_r", [0.0, 0.5])
def test_matches_brute_force_loop(rng, dim, kernel, sigma_r):
    points, normals = noisy_sphere(rng, 300 if dim == 2 else 1500, dim)
    surf = RIMLSSurface(points, normals, kernel=kernel, sigma=0.15, sigma_n=0.6, sigma_r=sigma_r,
                        max_refit=4)
    queries = points[:40] + 0.05 * rng.standard_normal((40, dim))
    res = surf(queries)
    if kernel == "meshlab":
        k = 16
        dk = cKDTree(points).query(points, k)[0][:, -1]
        support = 2.0 * (2.0 * np.sqrt(dk**2 / k))
        scale = support
    else:
        support = np.full(len(points), 3.0 * 0.15)
        scale = np.full(len(points), 0.15)
    np.testing.assert_allclose(surf.support, support, rtol=1e-12)
    for q, f, g, ok in zip(queries, res.value, res.gradient, res.defined):
        ref = brute_rimls(q, points, normals, support, scale, compact=kernel == "meshlab", sigma_n=0.6,
                          sigma_r=sigma_r, max_refit=4)
        assert ok and ref is not None
        assert abs(f - ref[0]) <= 1e-10 * max(1.0, abs(ref[0]))
        np.testing.assert_allclose(g, ref[1], rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("dim", [2, 3])
def test_projection_matches_brute_force_steps(rng, dim):
    points, normals = noisy_sphere(rng, 300 if dim == 2 else 1500, dim)
    queries = points[:20] + 0.05 * rng.standard_normal((20, dim))
    for step in ("gradient", "normalized"):
        surf = RIMLSSurface(points, normals, sigma=0.15, sigma_n=0.75, sigma_r=0.0, step=step, max_iters=6,
                            tol=0.0)
        out = surf.project(queries)
        support = np.full(len(points), 0.45)
        scale = np.full(len(points), 0.15)
        for q, p in zip(queries, out.positions):
            x = q.copy()
            for _ in range(6):
                f, g = brute_rimls(x, points, normals, support, scale, compact=False, sigma_n=0.75, sigma_r=0.0,
                                   max_refit=3)
                x = x - f * (g if step == "gradient" else g / np.linalg.norm(g))
            np.testing.assert_allclose(p, x, rtol=0, atol=1e-10)
        assert out.defined.all() and (out.iterations == 6).all() and not out.converged.any()


@pytest.mark.parametrize("dim", [2, 3])
def test_without_robust_weights_equals_imls(rng, dim):
    points, normals = noisy_sphere(rng, 400 if dim == 2 else 2000, dim, noise=0.03)
    queries = 1.2 * rng.uniform(-1, 1, size=(500, dim))
    imls = IMLSSurface(points, normals, sigma=0.12)(queries)
    for kw in (dict(sigma_n=math.inf, sigma_r=0.0), dict(sigma_n=math.inf, sigma_r=math.inf), dict(max_refit=1)):
        res = RIMLSSurface(points, normals, sigma=0.12, **kw)(queries)
        np.testing.assert_array_equal(res.defined, imls.defined)
        np.testing.assert_allclose(res.value, imls.value, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(res.gradient, imls.gradient, rtol=1e-12, atol=1e-12)
    assert (~imls.defined).any() and imls.defined.any()  # both cases are exercised


def test_meshlab_radius_is_half_d16(rng):
    points = rng.random((3000, 3))
    d16 = cKDTree(points).query(points, 16)[0][:, -1]
    np.testing.assert_allclose(meshlab_radius(points), d16 / 2, rtol=1e-12)
    # clustered points plus a few far away: the best-first scan's fallback path
    mixed = np.r_[0.01 * rng.random((3000, 3)), 10 * rng.random((30, 3))]
    d16 = cKDTree(mixed).query(mixed, 16)[0][:, -1]
    np.testing.assert_allclose(meshlab_radius(mixed), d16 / 2, rtol=1e-12)
    few = rng.random((5, 2))
    dmax = cKDTree(few).query(few, 5)[0][:, -1]
    np.testing.assert_allclose(meshlab_radius(few), 2 * np.sqrt(dmax**2 / 5), rtol=1e-12)


@pytest.mark.parametrize("kernel", ["gaussian", "meshlab"])
def test_plane_and_line_are_fixed_points(rng, kernel):
    # a jittered grid on the plane z = 0 with normals +z: every sample is a fixed point,
    # and queries above or below project straight down onto the plane
    g = np.stack(np.meshgrid(np.arange(40.0), np.arange(40.0)), -1).reshape(-1, 2) * 0.05
    pts = np.c_[g + 0.01 * rng.uniform(-1, 1, g.shape), np.zeros(len(g))]
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    surf = RIMLSSurface(pts, nrm, kernel=kernel, sigma=0.06)
    out = surf.project(pts)
    np.testing.assert_allclose(out.positions, pts, atol=1e-15)
    q = np.c_[0.5 + rng.uniform(0, 1, (50, 2)), 0.04 * rng.uniform(-1, 1, 50)]
    out = surf.project(q)
    np.testing.assert_allclose(out.positions[:, :2], q[:, :2], atol=1e-12)
    np.testing.assert_allclose(out.positions[:, 2], 0.0, atol=1e-12)
    assert out.converged.all()
    # the same in 2D: the line y = 0
    line = np.c_[np.linspace(0, 2, 80), np.zeros(80)]
    surf2 = RIMLSSurface(line, np.tile([0.0, 1.0], (80, 1)), kernel=kernel, sigma=0.06)
    q2 = np.c_[rng.uniform(0.3, 1.7, 30), 0.04 * rng.uniform(-1, 1, 30)]
    out2 = surf2.project(q2)
    np.testing.assert_allclose(out2.positions, np.c_[q2[:, 0], np.zeros(30)], atol=1e-12)


def test_outliers_are_ignored(rng):
    # a noisy plane z = 0 with two kinds of outliers: 10% scattered 0-0.15 above it with
    # random normals, and 10% in a ghost layer at z = 0.06 with normals +z
    n = 4000
    pts = np.c_[rng.uniform(0, 2, (n, 2)), 0.003 * rng.standard_normal(n)]
    nrm = np.tile([0.0, 0.0, 1.0], (n, 1))
    k = n // 10
    pts[:k, 2] = rng.uniform(0.0, 0.15, k)
    rnd = rng.standard_normal((k, 3))
    nrm[:k] = rnd / np.linalg.norm(rnd, axis=1, keepdims=True)
    pts[k:2 * k, 2] = 0.06 + 0.003 * rng.standard_normal(k)
    q = np.c_[rng.uniform(0.4, 1.6, (300, 2)), 0.05 * rng.uniform(-1, 1, 300)]
    imls = RIMLSSurface(pts, nrm, sigma=0.08, sigma_n=math.inf, sigma_r=0.0).project(q)
    rimls = RIMLSSurface(pts, nrm, sigma=0.08, sigma_n=0.5, sigma_r=0.5).project(q)
    err_imls = np.abs(imls.positions[:, 2]).mean()
    err_rimls = np.abs(rimls.positions[:, 2]).mean()
    print(f"mean |z| after projection: IMLS {err_imls:.2e}, RIMLS {err_rimls:.2e}")
    # measured: IMLS 4.2e-3 (pulled towards the ghost layer), RIMLS 6.5e-4
    assert err_rimls < 0.3 * err_imls
    assert err_rimls < 3e-3


def test_undefined_queries_stay_put_and_are_reported(rng):
    pts, nrm = noisy_sphere(rng, 500, 3, noise=0.0)
    q = np.array([[0.0, 0.0, 1.05], [10.0, 0.0, 0.0], [0.0, -7.0, 3.0]])
    for surf in (RIMLSSurface(pts, nrm, sigma=0.1), RIMLSSurface.meshlab(pts, nrm)):
        res = surf(q)
        assert res.defined.tolist() == [True, False, False]
        assert np.isfinite(res.value).all() and np.isfinite(res.gradient).all()
        assert (res.value[1:] == 0).all() and (res.gradient[1:] == 0).all()
        out = surf.project(q)
        assert out.defined.tolist() == [True, False, False]
        np.testing.assert_array_equal(out.positions[1:], q[1:])
        assert np.isfinite(out.positions).all()
        assert abs(np.linalg.norm(out.positions[0]) - 1.0) < 0.01
    empty = RIMLSSurface(pts, nrm, sigma=0.1).project(np.zeros((0, 3)))
    assert empty.positions.shape == (0, 3)


def test_grid_equals_pointwise_evaluation(rng):
    pts, nrm = noisy_sphere(rng, 200, 2)
    surf = RIMLSSurface(pts, nrm, kernel="meshlab", filter_scale=3.0)
    x, y = np.linspace(-1.3, 1.3, 31), np.linspace(-1.2, 1.2, 27)
    f, ok = surf.grid(x, y)
    gx, gy = np.meshgrid(x, y)
    res = surf(np.c_[gx.ravel(), gy.ravel()])
    np.testing.assert_array_equal(f.ravel(), res.value)
    np.testing.assert_array_equal(ok.ravel(), res.defined)
    with pytest.raises(ValueError, match="x must be"):
        surf.grid(x[::-1], y)


@pytest.mark.parametrize("kwargs, match", [
    (dict(kernel="box"), "kernel"), (dict(step="newton"), "step"), (dict(sigma=-1.0), "sigma"),
    (dict(sigma_n=0.0), "sigma_n"), (dict(sigma_r=-0.5), "sigma_r"), (dict(max_refit=0), "max_refit"),
    (dict(max_iters=0), "max_iters"), (dict(tol=-1.0), "tol"), (dict(filter_scale=0), "filter_scale"),
    (dict(radius_neighbors=0), "radius_neighbors"),
])
def test_bad_options_name_the_argument(rng, kwargs, match):
    pts, nrm = noisy_sphere(rng, 50, 3)
    with pytest.raises(ValueError, match=match):
        RIMLSSurface(pts, nrm, **kwargs)


def test_defaults_scale_with_the_data(rng):
    pts, nrm = noisy_sphere(rng, 2000, 3, noise=0.0)
    a = RIMLSSurface(pts, nrm)
    b = RIMLSSurface(1000.0 * pts, nrm)
    assert b.sigma == pytest.approx(1000.0 * a.sigma, rel=1e-9)
    q = pts[:50] * 1.03
    np.testing.assert_allclose(b.project(1000.0 * q).positions, 1000.0 * a.project(q).positions, rtol=1e-7)


def test_cli_defaults_match_the_library():
    import inspect

    from mlspipe.cli.rimls_options import RIMLS_DEFAULTS

    params = inspect.signature(RIMLSSurface.__init__).parameters
    for key, value in RIMLS_DEFAULTS.items():
        assert params[key].default == value, key


def test_normal_filter_denoises_without_rounding_an_edge(rng):
    # two half-planes meeting at a right angle along the y axis, normals noisy by ~10 degrees
    g = np.stack(np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41)), -1).reshape(-1, 2)
    left, right = g[g[:, 0] < 0], g[g[:, 0] >= 0]
    pts = np.r_[np.c_[left[:, 0], left[:, 1], np.zeros(len(left))],
                np.c_[np.zeros(len(right)), right[:, 1], -right[:, 0]]]
    true = np.r_[np.tile([0.0, 0.0, 1.0], (len(left), 1)), np.tile([1.0, 0.0, 0.0], (len(right), 1))]
    noisy = true + 0.18 * rng.standard_normal(true.shape)
    noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
    out = filter_normals(pts, noisy)
    angle = lambda a: np.degrees(np.arccos(np.clip(np.sum(a * true, axis=1), -1, 1)))  # noqa: E731
    near_edge = np.abs(pts[:, 0]) + np.abs(pts[:, 2]) < 0.15
    assert angle(out).mean() < 0.3 * angle(noisy).mean()
    assert angle(out)[near_edge].mean() < 0.5 * angle(noisy)[near_edge].mean()  # not averaged across
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, rtol=1e-12)


def test_rimls_smooth_and_the_meshlab_preset(rng):
    pts, nrm = noisy_sphere(rng, 3000, 3, noise=0.02)
    a = RIMLSSurface.meshlab(pts, nrm).project(pts)
    b, info = rimls_smooth(pts, nrm, normal_filter=False, **MESHLAB_RIMLS)
    np.testing.assert_allclose(a.positions, b, rtol=0, atol=1e-12)  # normals renormalised twice: 1 ulp
    assert info.defined.all()
    # passes: the surface stays the one of the input points; a second pass starts from
    # (mostly) converged points and barely moves them
    one, first = rimls_smooth(pts, nrm, iterations=1)
    two, last = rimls_smooth(pts, nrm, iterations=2)
    moved = np.linalg.norm(two - one, axis=1)
    assert np.median(moved) < 1e-7 and moved.max() < 1e-4
    assert first.converged.mean() > 0.99
    err_in = np.abs(np.linalg.norm(pts, axis=1) - 1).mean()
    err_out = np.abs(np.linalg.norm(two, axis=1) - 1).mean()
    print(f"sphere radius error: input {err_in:.4f}, smoothed {err_out:.4f}")
    assert err_out < 0.5 * err_in
    with pytest.raises(ValueError, match="iterations"):
        rimls_smooth(pts, nrm, iterations=0)
