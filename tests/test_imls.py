"""IMLS field and gradient (mls-math.md §1) against analytic truths and brute force."""

from __future__ import annotations

import numpy as np
import pytest

from mlspipe.kernels.imls import imls_csr, imls_grid
from mlspipe.mls import APSSSurface, IMLSSurface
from mlspipe.neighbors import RadiusSearch


def brute_force_imls(queries, points, normals, sigma, cutoff):
    """Reference: an explicit loop over queries, straight from the formulas."""
    m, d = queries.shape
    f = np.zeros(m)
    grad = np.zeros((m, d))
    defined = np.zeros(m, bool)
    for q in range(m):
        diff = queries[q] - points                       # x - p_i
        r2 = np.einsum("ij,ij->i", diff, diff)
        inside = r2 < (cutoff * sigma) ** 2
        if not inside.any():
            continue
        phi = np.exp(-r2[inside] / sigma**2)
        g = np.einsum("ij,ij->i", normals[inside], diff[inside])
        fq = np.sum(phi * g) / np.sum(phi)
        dphi = -(2 / sigma**2) * diff[inside] * phi[:, None]
        grad[q] = (np.sum(phi[:, None] * normals[inside], axis=0)
                   + np.sum(dphi * (g - fq)[:, None], axis=0)) / np.sum(phi)
        f[q], defined[q] = fq, True
    return f, grad, defined


def noisy_samples(rng, n, d):
    points = rng.uniform(-1, 1, size=(n, d))
    normals = rng.normal(size=(n, d))
    return points, normals / np.linalg.norm(normals, axis=1, keepdims=True)


@pytest.mark.parametrize("d", [2, 3])
def test_vectorised_equals_brute_force(rng, d):
    points, normals = noisy_samples(rng, 400, d)
    queries = rng.uniform(-1.3, 1.3, size=(700, d))
    sigma, cutoff = 0.15, 3.0
    surf = IMLSSurface(points, normals, sigma=sigma, cutoff=cutoff)
    res = surf(queries)
    f_ref, g_ref, ok_ref = brute_force_imls(queries, points, normals, sigma, cutoff)
    assert np.array_equal(res.defined, ok_ref)
    assert 0 < ok_ref.sum() < len(queries)            # both defined and undefined queries occur
    scale_f = np.abs(f_ref).max()
    scale_g = np.abs(g_ref).max()
    assert np.max(np.abs(res.value - f_ref)) <= 1e-10 * scale_f
    assert np.max(np.abs(res.gradient - g_ref)) <= 1e-10 * scale_g


def test_grid_splat_equals_brute_force(rng):
    points, normals = noisy_samples(rng, 150, 2)
    x = np.linspace(-1.2, 1.2, 41)
    y = np.linspace(-1.1, 1.3, 37)
    sigma = 0.12
    f, defined = imls_grid(x, y, points, normals, sigma=sigma, cutoff=3.0)
    X, Y = np.meshgrid(x, y)
    f_ref, _, ok_ref = brute_force_imls(np.c_[X.ravel(), Y.ravel()], points, normals, sigma, 3.0)
    assert np.array_equal(defined.ravel(), ok_ref)
    assert np.max(np.abs(f.ravel() - f_ref)) <= 1e-10 * np.abs(f_ref).max()
    # f[j, i] is f(x[i], y[j])
    j, i = 5, 30
    single = IMLSSurface(points, normals, sigma=sigma)(np.array([[x[i], y[j]]]))
    assert f[j, i] == pytest.approx(single.value[0], rel=1e-12, abs=1e-15)


def test_circle_matches_signed_distance_near_the_curve():
    # Dense samples of the unit circle: near the curve f is the signed distance
    # up to a curvature bias of order sigma^2 / R (derivations.md).
    R, sigma = 1.0, 0.05
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    points = R * np.c_[np.cos(t), np.sin(t)]
    surf = IMLSSurface(points, points / R, sigma=sigma)
    r = np.linspace(R - sigma, R + sigma, 21)
    ang = np.linspace(0, 2 * np.pi, 17, endpoint=False)
    rr, aa = np.meshgrid(r, ang)
    queries = np.c_[(rr * np.cos(aa)).ravel(), (rr * np.sin(aa)).ravel()]
    res = surf(queries)
    assert res.defined.all()
    sdf = rr.ravel() - R
    assert np.max(np.abs(res.value - sdf)) <= sigma**2 / R
    # and the gradient is the outward unit normal, to the same order
    radial = queries / np.linalg.norm(queries, axis=1, keepdims=True)
    assert np.max(np.linalg.norm(res.gradient - radial, axis=1)) <= 2 * sigma / R


def test_sphere_matches_signed_distance_near_the_surface(rng):
    R, sigma = 1.0, 0.08
    p = rng.normal(size=(30000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    surf = IMLSSurface(R * p, p, sigma=sigma)
    q = rng.normal(size=(500, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    dist = rng.uniform(-sigma, sigma, size=500)
    res = surf(q * (R + dist)[:, None])
    assert np.max(np.abs(res.value - dist)) <= 2 * sigma**2 / R


@pytest.mark.parametrize("d", [2, 3])
def test_gradient_matches_central_differences(rng, d):
    points, normals = noisy_samples(rng, 200, d)
    # A wide cut-off makes the truncation jump (exp(-36)) invisible to the stencil.
    surf = IMLSSurface(points, normals, sigma=0.3, cutoff=6.0)
    queries = rng.uniform(-1, 1, size=(50, d))
    res = surf(queries)
    h = 1e-6
    fd = np.zeros_like(queries)
    for a in range(d):
        e = np.zeros(d)
        e[a] = h
        fd[:, a] = (surf(queries + e, gradient=False).value - surf(queries - e, gradient=False).value) / (2 * h)
    assert np.max(np.abs(res.gradient - fd)) <= 1e-6 * max(1.0, np.abs(fd).max())


def test_undefined_queries_are_masked_not_nan():
    points = np.array([[0.0, 0.0], [0.1, 0.0]])
    normals = np.array([[0.0, 1.0], [0.0, 1.0]])
    surf = IMLSSurface(points, normals, sigma=0.1)
    res = surf(np.array([[0.05, 0.02], [5.0, 5.0], [0.0, 0.31]]))   # 0.31 > 3 sigma from both
    assert res.defined.tolist() == [True, False, False]
    assert np.isfinite(res.value).all() and np.isfinite(res.gradient).all()
    assert res.value[1] == 0 and np.all(res.gradient[1] == 0)
    assert res.value[0] == pytest.approx(0.02)
    f, defined = surf.grid(np.linspace(-1, 1, 5), np.linspace(2, 3, 4))
    assert not defined.any() and np.all(f == 0)


def test_line_is_reproduced_exactly(rng):
    # Samples on a straight line with its normal: f is the exact signed distance
    # (constant fit of a plane's offsets), for any sigma, wherever defined.
    x = np.sort(rng.uniform(-1, 1, 300))
    points = np.c_[x, 0.5 * x + 0.2]
    n = np.array([-0.5, 1.0]) / np.hypot(0.5, 1.0)
    surf = IMLSSurface(points, np.tile(n, (300, 1)), sigma=0.2)
    q = rng.uniform(-0.8, 0.8, size=(200, 2))
    res = surf(q)
    sd = (q - [0, 0.2]) @ n
    ok = res.defined
    assert ok.sum() > 100
    assert np.allclose(res.value[ok], sd[ok], atol=1e-12)
    assert np.allclose(res.gradient[ok], n, atol=1e-12)


def test_kernel_ignores_extra_candidates(rng):
    # imls_csr applies the exact cut-off itself: candidate lists may hold far samples.
    points, normals = noisy_samples(rng, 100, 3)
    queries = rng.uniform(-1, 1, size=(20, 3))
    everyone = np.tile(np.arange(100), 20)
    indptr = np.arange(0, 2001, 100)
    f_all, g_all, ok_all = imls_csr(queries, points, normals, indptr, everyone, sigma=0.2)
    f_ref, g_ref, ok_ref = brute_force_imls(queries, points, normals, 0.2, 3.0)
    assert np.array_equal(ok_all, ok_ref)
    assert np.allclose(f_all, f_ref, rtol=1e-12, atol=1e-15)
    assert np.allclose(g_all, g_ref, rtol=1e-12, atol=1e-15)


def test_surface_validates_its_arguments():
    pts = np.zeros((3, 2))
    nrm = np.tile([0.0, 1.0], (3, 1))
    with pytest.raises(ValueError, match="sigma"):
        IMLSSurface(pts, nrm, sigma=0)
    with pytest.raises(ValueError, match="normals"):
        IMLSSurface(pts, np.zeros((3, 2)), sigma=1)
    with pytest.raises(ValueError, match="normals must have shape"):
        IMLSSurface(pts, np.ones((4, 2)), sigma=1)
    with pytest.raises(ValueError, match="points must have shape"):
        IMLSSurface(np.zeros((3, 4)), np.ones((3, 4)), sigma=1)
    with pytest.raises(ValueError, match="queries"):
        IMLSSurface(pts, nrm, sigma=1)(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="strictly increasing"):
        IMLSSurface(pts, nrm, sigma=1).grid([0, 0, 1], [0, 1])


@pytest.mark.parametrize("cls", [IMLSSurface, APSSSurface])
def test_surface_keeps_its_own_samples(rng, cls):
    """A surface keeps its indices between calls, so it must not follow a caller's array
    that changes in place afterwards (it did: its cached index then no longer matched its
    samples, and f matched neither the old samples nor the new ones, off by 0.4)."""
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    pts = np.c_[np.cos(t), np.sin(t)]
    nrm = pts.copy()
    x = rng.uniform(-1.3, 1.3, size=(200, 2))
    surf = cls(pts, nrm, sigma=0.1)
    before = surf.project(x, iterations=3).positions
    value = surf(x).value if cls is IMLSSurface else None
    pts += 0.3
    nrm[:] = -nrm
    assert np.array_equal(surf.project(x, iterations=3).positions, before)
    if value is not None:
        assert np.array_equal(surf(x).value, value)
        # and it is still the surface of the original samples (brute force, as above)
        ref, _, _ = brute_force_imls(x, pts - 0.3, -nrm, 0.1, 3.0)
        assert np.allclose(value, ref, rtol=1e-12, atol=1e-14)


def test_projection_reuses_its_index(rng):
    """The samples' index of a projection is built once per radius and reused by later calls
    (same results); an index for another radius is built beside it, at most two are kept."""
    pts, nrm = noisy_samples(rng, 3000, 3)
    x = rng.uniform(-1, 1, size=(500, 3))
    surf = IMLSSurface(pts, nrm, sigma=0.1)
    first = surf.project(x, iterations=4)
    assert len(surf._indices) == 1
    index = next(iter(surf._indices.values()))
    again = surf.project(x, iterations=4)
    assert next(iter(surf._indices.values())) is index
    assert np.array_equal(first.positions, again.positions)
    surf(x[:10])  # evaluation: its own radius, the support
    assert len(surf._indices) == 2
    other = surf.project(x, iterations=4, margin=0.05)  # a third radius: the oldest is dropped
    assert len(surf._indices) == 2 and index not in surf._indices.values()
    fresh = IMLSSurface(pts, nrm, sigma=0.1).project(x, iterations=4, margin=0.05)
    assert np.array_equal(other.positions, fresh.positions)


@pytest.mark.parametrize("d", [2, 3])
def test_radius_search_matches_brute_force(rng, d):
    points = rng.uniform(size=(500, d))
    queries = rng.uniform(size=(300, d))
    radius = 0.12
    nb = RadiusSearch(points, radius=radius).query(queries)
    assert nb.indptr.shape == (301,) and nb.indptr[-1] == nb.indices.size == nb.sqdist.size
    d2 = ((queries[:, None, :] - points[None]) ** 2).sum(-1)
    for q in range(len(queries)):
        got = nb.indices[nb.indptr[q]:nb.indptr[q + 1]]
        want = np.flatnonzero(d2[q] < radius**2)
        # Open3D's own rounding may differ only for pairs within 1e-12 of the radius
        near_edge = np.flatnonzero(np.abs(d2[q] - radius**2) < 1e-12)
        assert set(got) ^ set(want) <= set(near_edge)
        assert np.allclose(nb.sqdist[nb.indptr[q]:nb.indptr[q + 1]], d2[q, got], atol=1e-12)


def test_hybrid_search_caps_and_keeps_nearest(rng):
    points = rng.uniform(size=(400, 3))
    queries = rng.uniform(size=(50, 3))
    nb = RadiusSearch(points, radius=0.3, max_neighbors=8).query(queries)
    d2 = ((queries[:, None, :] - points[None]) ** 2).sum(-1)
    assert nb.counts.max() <= 8
    for q in range(len(queries)):
        got = nb.indices[nb.indptr[q]:nb.indptr[q + 1]]
        inside = np.flatnonzero(d2[q] < 0.09)
        nearest = inside[np.argsort(d2[q, inside])][:8]
        assert set(got) == set(nearest)


def test_query_chunks_cover_every_query_once(rng):
    points = rng.uniform(size=(2000, 3))
    queries = rng.uniform(size=(5000, 3))
    search = RadiusSearch(points, radius=0.1)
    whole = search.query(queries)
    seen = np.zeros(5000, int)
    for rows, nb in search.query_chunks(queries, target_pairs=4000, first_chunk=300):
        seen[rows] += 1
        assert np.array_equal(np.sort(nb.counts), np.sort(whole.counts[rows]))
    assert np.all(seen == 1)
