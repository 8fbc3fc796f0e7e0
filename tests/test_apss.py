"""APSS, the sphere-fit projection: the kernel against a least-squares fit written here,
exact on spheres and planes, undefined queries, and its place in mesh smoothing."""

from __future__ import annotations

import numpy as np
import pytest

from mlspipe.meshes import add_noise, make_primitive, noisy_primitive, smooth_arrays
from mlspipe.mls import APSSSurface, IMLSSurface

from conftest import run_cli
from test_smooth import F32_ATOL  # the projection's single-precision sums: 1e-6 sigma


def brute_force_apss_step(points, normals, x, *, sigma, cutoff, spherical=1.0):
    """One APSS step at x, as the least-squares problem of Guennebaud and Gross (2007):
    the algebraic sphere s(y) = u0 + u.y + u4 |y|^2 whose gradient u + 2 u4 p_i best matches
    the normals n_i (weighted least squares, solved by numpy), u4 scaled by ``spherical``
    (u then refitted), u0 such that the weighted mean of s(p_i) is 0; then x's closest point
    on that sphere. Returns None where no sample is within reach."""
    d = points - x
    r2 = np.einsum("ij,ij->i", d, d)
    near = r2 < (cutoff * sigma) ** 2
    if not near.any():
        return None
    p, n, w = d[near], normals[near], np.exp(-r2[near] / sigma**2)
    k = p.shape[1]
    # rows sqrt(w) [I, 2 p] (u, u4) = sqrt(w) n, one per coordinate of each sample
    a = np.zeros((len(p), k, k + 1))
    a[:, :, :k] = np.eye(k)
    a[:, :, k] = 2 * p
    sw = np.sqrt(w)[:, None, None]
    sol = np.linalg.lstsq((sw * a).reshape(-1, k + 1), (sw[..., 0] * n).reshape(-1), rcond=None)[0]
    u4 = spherical * sol[k]
    wn = w / w.sum()
    u = wn @ n - 2 * u4 * (wn @ p)
    u0 = -(u @ (wn @ p)) - u4 * (wn @ np.einsum("ij,ij->i", p, p))
    if abs(u4) < 1e-12:
        return x - u0 / (u @ u) * u  # the plane u0 + u.y = 0 (x is the origin)
    c = -u / (2 * u4)
    radius = np.sqrt(c @ c - u0 / u4)
    return x + c + radius * (-c) / np.linalg.norm(c)


def test_projection_equals_least_squares_fit(rng):
    p = rng.standard_normal((500, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    n = p + 0.15 * rng.standard_normal(p.shape)  # noisy, non-unit normals: renormalised
    p = p * (1 + 0.03 * rng.standard_normal((500, 1)))
    q = p[:60] * rng.uniform(0.9, 1.1, (60, 1))
    for spherical in (1.0, 0.5, 0.0):
        surf = APSSSurface(p, n, sigma=0.25, spherical=spherical)
        for iterations in (1, 3):
            got = surf.project(q, iterations=iterations, margin=0.02, cell=0.1)  # searched again on the way
            want = q.copy()
            for _ in range(iterations):
                want = np.array([brute_force_apss_step(p, surf.normals, x, sigma=0.25, cutoff=3.0,
                                                       spherical=spherical) for x in want])
            np.testing.assert_allclose(got.positions, want, rtol=0, atol=F32_ATOL * 0.25)
            assert got.defined.all() and (got.iterations == iterations).all()


@pytest.mark.parametrize("dim", [2, 3])
def test_spheres_and_planes_are_reproduced_exactly(rng, dim):
    """A sphere (circle) fit to samples of a sphere is that sphere, whatever the sampling:
    queries off it land on it in one step, where the constant fit stays about σ²H/2 off."""
    p = rng.standard_normal((400, dim))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    centre, radius = np.arange(1.0, dim + 1), 0.7
    q = p[:50] * rng.uniform(0.85, 1.15, (50, 1))
    got = APSSSurface(centre + radius * p, p, sigma=0.3).project(centre + radius * q, iterations=1).positions
    np.testing.assert_allclose(np.linalg.norm(got - centre, axis=1), radius, rtol=0, atol=F32_ATOL * 0.3)
    imls = IMLSSurface(centre + radius * p, p, sigma=0.3).project(centre + radius * q, iterations=8).positions
    assert np.abs(np.linalg.norm(imls - centre, axis=1) - radius).max() > 1e-3
    # a nearly flat sphere (R = 1e7, a patch of it): no cancellation in the closest point
    big = 1e7
    xy = rng.uniform(-1, 1, (400, 2))
    lift = -(xy**2).sum(1) / (big + np.sqrt(big**2 - (xy**2).sum(1)))  # the sphere's height, stably
    nrm = np.c_[xy, big + lift] / big
    if dim == 3:
        got = APSSSurface(np.c_[xy, lift], nrm, sigma=0.3).project(np.c_[xy[:20], lift[:20] + 0.05],
                                                                   iterations=1).positions
        r2 = (got[:, :2] ** 2).sum(1)
        height = got[:, 2] + r2 / (big + np.sqrt(big**2 - r2))
        assert np.abs(height).max() < F32_ATOL * 0.3
    # a plane (and the plane fit, spherical = 0) keeps points on it and projects the others onto it
    plane = np.c_[rng.uniform(-1, 1, (800, dim - 1)), np.zeros(800)]
    up = np.tile(np.eye(dim)[-1], (800, 1))
    for spherical in (1.0, 0.0):
        surf = APSSSurface(plane, up, sigma=0.2, spherical=spherical)
        np.testing.assert_allclose(surf.project(plane[:100], iterations=3).positions, plane[:100],
                                   atol=F32_ATOL * 0.2)
        off = plane[:100] + 0.05 * np.eye(dim)[-1]
        np.testing.assert_allclose(surf.project(off, iterations=1).positions, plane[:100], atol=F32_ATOL * 0.2)


def test_a_small_cluster_seen_from_afar_is_fitted_as_in_double_precision(rng):
    """A few samples bunched on a patch of a sphere (0.005-0.05 sigma wide) seen from 1-2.8
    sigma away: their weighted variance is 2e-6 to 1e-3 of their mean squared distance from
    the query, and in single precision it cancels. Review found 0.1-0.7 sigma errors while
    the sphere fit's sums were float32; they are double precision now (from the float32
    offsets), within 1e-6 sigma of the brute force (measured at most 4.3e-7)."""
    for radius in (0.5, 2.0):
        for spread in (0.005, 0.05):
            for dist in (1.0, 2.8):
                for k in (3, 30):
                    u = rng.standard_normal((k, 3)) * np.array([spread / radius, spread / radius, 0]) + [0, 0, 1]
                    u /= np.linalg.norm(u, axis=1, keepdims=True)
                    q = np.array([[0.3 * dist, 0.0, radius + dist * np.sqrt(0.91)]])
                    want = brute_force_apss_step(radius * u, u, q[0], sigma=1.0, cutoff=3.0)
                    got = APSSSurface(radius * u, u, sigma=1.0).project(q, iterations=1).positions[0]
                    np.testing.assert_allclose(got, want, rtol=0, atol=F32_ATOL)


def test_queries_out_of_reach_stay_put(rng):
    p = rng.standard_normal((200, 3))
    surf = APSSSurface(p, p, sigma=0.1)
    far = np.array([[50.0, 0.0, 0.0]])
    res = surf.project(np.r_[far, p[:3]], iterations=3)
    np.testing.assert_array_equal(res.positions[0], far[0])
    assert res.defined.tolist() == [False, True, True, True]
    # normals that cancel out around the query (u = 0): no sphere, the query stays put
    e = np.eye(3)
    res = APSSSurface(np.r_[e, -e], np.r_[e, -e], sigma=1.0).project(np.zeros((1, 3)), iterations=2)
    assert not res.defined[0] and np.array_equal(res.positions, np.zeros((1, 3)))
    with pytest.raises(ValueError, match="spherical"):
        APSSSurface(p, p, sigma=0.1, spherical=np.nan)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_single_sample_in_reach_gives_its_tangent_plane(rng, dim):
    """With one sample within the cut-off no sphere is determined (its weighted variance is 0;
    the least-squares problem above is underdetermined and lstsq picks a minimum-norm sphere):
    the step goes onto the plane through the sample with its normal (kernels/imls.py,
    _sphere_step). The samples are 10 sigma apart, so each query sees only its own."""
    p = 10.0 * np.eye(dim)[:dim]
    n = rng.standard_normal((dim, dim))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    q = p + rng.uniform(-1.0, 1.0, p.shape)
    got = APSSSurface(p, n, sigma=1.0).project(q, iterations=2)
    want = q - np.einsum("ij,ij->i", q - p, n)[:, None] * n
    np.testing.assert_allclose(got.positions, want, rtol=0, atol=F32_ATOL * 1.0)
    assert got.defined.all()


def test_automatic_smoothing_uses_the_sphere_fit():
    """Without sigma, smooth_arrays projects with APSS; ``method='imls'`` gives the constant fit
    of the same recipe. On a noisy sphere the sphere fit ends closer to the radius."""
    noisy, clean = noisy_primitive("sphere", resolution=30, noise=0.005, seed=0)
    auto = smooth_arrays(noisy.vertices, noisy.faces)
    imls = smooth_arrays(noisy.vertices, noisy.faces, method="imls")
    assert auto.info["method"] == "apss" and imls.info["method"] == "imls"
    err = [np.sqrt(np.mean((np.linalg.norm(r.vertices, axis=1) - 1) ** 2)) for r in (auto, imls)]
    noise = np.sqrt(np.mean((np.linalg.norm(noisy.vertices, axis=1) - 1) ** 2))
    assert err[0] < err[1] < noise / 2
    # with a sigma the exercise's projection is the default
    assert smooth_arrays(noisy.vertices, noisy.faces, sigma=0.1, iterations=2).info["method"] == "imls"


def test_cli_method_choice(tmp_path):
    import json

    from mlspipe.io import write_mesh

    m = make_primitive("sphere", resolution=16)
    src = tmp_path / "s.ply"
    write_mesh(src, add_noise(m.vertices, 0.01, seed=1), m.faces)
    for method in ("auto", "apss", "imls"):
        out = tmp_path / f"{method}.ply"
        info = tmp_path / f"{method}.json"
        proc = run_cli("smooth", str(src), "-o", str(out), "--method", method, "--info", str(info))
        want = "imls" if method == "imls" else "apss"
        assert json.loads(info.read_text())["method"] == want and want.upper() in proc.stderr
