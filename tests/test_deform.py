"""MLS deformation kernels against truths: brute-force formulas, exact maps, quadrature, limits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from mlspipe.kernels.deform import METHODS, MLSCoefficients, deform, segment_weights
from mlspipe.warp import MAX_ALPHA, ImageWarper, MLSDeformation, check_handles, mls_transform

from conftest import near_line_handles


def _perp(a):
    return np.array([-a[1], a[0]])


def brute_force(v, p, q, method, alpha=1.0):
    """The paper's formulas, one point at a time, with explicit 2x2 matrices (mls-math.md §5)."""
    out = np.empty((len(v), 2))
    for m, x in enumerate(v):
        w = 1.0 / np.sum((p - x) ** 2, axis=1) ** alpha
        ps, qs = w @ p / w.sum(), w @ q / w.sum()
        ph, qh, d = p - ps, q - qs, x - ps
        if method == "affine":
            M = sum(w[i] * np.outer(ph[i], ph[i]) for i in range(len(p)))
            out[m] = d @ np.linalg.inv(M) @ sum(w[j] * np.outer(ph[j], qh[j]) for j in range(len(p))) + qs
            continue
        mu = sum(w[i] * ph[i] @ ph[i] for i in range(len(p)))
        total = np.zeros(2)
        for i in range(len(p)):
            A = w[i] * np.array([ph[i], -_perp(ph[i])]) @ np.array([d, -_perp(d)]).T
            total += qh[i] @ A
        out[m] = total / mu + qs if method == "similarity" else np.linalg.norm(d) * total / np.linalg.norm(total) + qs
    return out


def discretised_segments(v, a, b, c, d, method, n=4001):
    """Segments as many point handles with weights |p'| dt / |p(t) - v|^4 (composite Simpson)."""
    t = np.linspace(0, 1, n)
    simpson = np.ones(n)
    simpson[1:-1:2], simpson[2:-1:2] = 4, 2
    simpson /= 3 * (n - 1)
    out = np.empty((len(v), 2))
    for m, x in enumerate(v):
        P = np.concatenate([(1 - t)[:, None] * a[j] + t[:, None] * b[j] for j in range(len(a))])
        Q = np.concatenate([(1 - t)[:, None] * c[j] + t[:, None] * d[j] for j in range(len(a))])
        L = np.concatenate([np.full(n, np.linalg.norm(b[j] - a[j])) for j in range(len(a))])
        w = np.tile(simpson, len(a)) * L / np.sum((P - x) ** 2, axis=1) ** 2
        ps, qs = w @ P / w.sum(), w @ Q / w.sum()
        ph, qh, dd = P - ps, Q - qs, x - ps
        if method == "affine":
            M = (ph * w[:, None]).T @ ph
            out[m] = dd @ np.linalg.solve(M, (ph * w[:, None]).T @ qh) + qs
        else:
            z = np.sum(w * (np.conj(ph[:, 0] + 1j * ph[:, 1]) * (qh[:, 0] + 1j * qh[:, 1])))
            mu = np.sum(w * np.sum(ph * ph, axis=1))
            f = (dd[0] + 1j * dd[1]) * (z / mu if method == "similarity" else z / abs(z))
            if method == "rigid":
                f *= np.linalg.norm(dd) / abs(dd[0] + 1j * dd[1]) if np.linalg.norm(dd) > 0 else 0
            out[m] = [f.real + qs[0], f.imag + qs[1]]
    return out


@pytest.fixture
def handles(rng):
    p = rng.uniform(0, 200, (9, 2))
    q = p + rng.normal(0, 15, p.shape)
    return p, q


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("alpha", [1.0, 2.0, 1.5])
def test_matches_brute_force(rng, handles, method, alpha):
    p, q = handles
    v = rng.uniform(-50, 250, (200, 2))
    ref = brute_force(v, p, q, method, alpha)
    # coordinates ~100 px: 1e-7 px is 1e-9 relative (alpha = 2 makes M ill-conditioned near handles)
    np.testing.assert_allclose(deform(v, p, q, method=method, alpha=alpha), ref, atol=1e-7, rtol=0)
    coef = MLSCoefficients(v, p, method=method, alpha=alpha)
    np.testing.assert_allclose(coef.apply(q), ref, atol=1e-7, rtol=0)


def exact_map(x, p, q, method, alpha):
    """The paper's map at one point in exact rational arithmetic (integer alpha), rounded once
    at the end (rigid: its final normalisation in float64)."""
    from fractions import Fraction as Fr

    x = [Fr(float(t)) for t in x]
    P = [[Fr(float(t)) for t in r] for r in p]
    Q = [[Fr(float(t)) for t in r] for r in q]
    n = len(P)
    w = [1 / ((P[i][0] - x[0]) ** 2 + (P[i][1] - x[1]) ** 2) ** int(alpha) for i in range(n)]
    ps = [sum(w[i] * P[i][c] for i in range(n)) / sum(w) for c in (0, 1)]
    qs = [sum(w[i] * Q[i][c] for i in range(n)) / sum(w) for c in (0, 1)]
    ph = [[P[i][c] - ps[c] for c in (0, 1)] for i in range(n)]
    qh = [[Q[i][c] - qs[c] for c in (0, 1)] for i in range(n)]
    d = [x[0] - ps[0], x[1] - ps[1]]
    if method == "affine":
        M = [[sum(w[i] * ph[i][a] * ph[i][b] for i in range(n)) for b in (0, 1)] for a in (0, 1)]
        B = [[sum(w[i] * ph[i][a] * qh[i][b] for i in range(n)) for b in (0, 1)] for a in (0, 1)]
        det = M[0][0] * M[1][1] - M[0][1] * M[1][0]
        e = [(d[0] * M[1][1] - d[1] * M[1][0]) / det, (-d[0] * M[0][1] + d[1] * M[0][0]) / det]
        return np.array([float(e[0] * B[0][c] + e[1] * B[1][c] + qs[c]) for c in (0, 1)])
    sr = sum(w[i] * (qh[i][0] * ph[i][0] + qh[i][1] * ph[i][1]) for i in range(n))
    si = sum(w[i] * (qh[i][1] * ph[i][0] - qh[i][0] * ph[i][1]) for i in range(n))
    g = [sr * d[0] - si * d[1], sr * d[1] + si * d[0]]
    if method == "similarity":
        mu = sum(w[i] * (ph[i][0] ** 2 + ph[i][1] ** 2) for i in range(n))
        return np.array([float(g[c] / mu + qs[c]) for c in (0, 1)])
    gf = np.array([float(g[0]), float(g[1])])
    return gf * np.hypot(float(d[0]), float(d[1])) / np.linalg.norm(gf) + np.array([float(qs[0]), float(qs[1])])


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("alpha", [1.0, 2.0, 3.0, 5.0])
def test_both_paths_are_exact_next_to_handles(rng, handles, method, alpha):
    """Next to a handle its weight dwarfs the others (1e36 : 1 at 1e-9 px with alpha = 2) and
    p_k - p* is rounding noise; neither the direct sums (deform()) nor the precomputed
    coefficients may amplify it. Against exact rational arithmetic, 1e-10 to 1 px away, up
    to the largest alpha accepted (before the nearest handle's frame, affine was 1e-3 px off
    at alpha 3 and 11 px at 5, similarity and rigid through the coefficients 1e-4 px at 3)."""
    p, q = handles
    dist = np.repeat(10.0 ** -np.arange(0, 11), 2)
    ang = rng.uniform(0, 2 * np.pi, dist.size)
    k = rng.integers(0, len(p), dist.size)
    v = np.concatenate([p[k] + dist[:, None] * np.c_[np.cos(ang), np.sin(ang)], rng.uniform(-50, 250, (6, 2))])
    ref = np.array([exact_map(x, p, q, method, alpha) for x in v])
    direct = deform(v, p, q, method=method, alpha=alpha)
    coef = MLSCoefficients(v, p, method=method, alpha=alpha).apply(q)
    np.testing.assert_allclose(direct, ref, rtol=0, atol=1e-6)
    np.testing.assert_allclose(coef, ref, rtol=0, atol=1e-6)


@pytest.mark.parametrize("method", METHODS)
def test_direct_path_equals_the_coefficient_path(rng, handles, method):
    """deform() with point handles sums the targets in directly; the precomputation goes
    through per-handle coefficients. Same map (non-integer alpha, so no exact reference),
    also on handles, at the centroid and 10^6 px away (those points need the limits)."""
    p, q = handles
    v = np.concatenate([rng.uniform(-50, 250, (2000, 2)), p, p + 1e-4, p - 1e-13,
                        [p.mean(axis=0)], rng.uniform(-1e6, 1e6, (20, 2))])
    direct = deform(v, p, q, method=method, alpha=0.7)
    coef = MLSCoefficients(v, p, method=method, alpha=0.7).apply(q)
    assert np.isfinite(direct).all()
    np.testing.assert_allclose(direct, coef, rtol=1e-11, atol=1e-9)
    np.testing.assert_array_equal(direct[2000:2000 + len(p)], q)


@pytest.mark.parametrize("method", METHODS)
def test_handles_map_exactly_and_identity(rng, handles, method):
    p, q = handles
    # f(p_i) = q_i exactly, from the fused path and from the precomputation
    assert np.array_equal(deform(p, p, q, method=method), q)
    assert np.array_equal(MLSDeformation(p, p, method=method)(q), q)
    # q = p is the identity
    v = rng.uniform(-100, 300, (500, 2))
    np.testing.assert_allclose(mls_transform(v, p, p, method=method), v, atol=1e-9)


def test_exact_maps_are_reproduced(rng, handles):
    p, _ = handles
    v = rng.uniform(-100, 300, (400, 2))
    A = np.array([[1.2, 0.35], [-0.25, 0.8]])
    b = np.array([13.0, -7.5])
    th, s = 0.7, 1.3
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    for method, M in (("affine", A), ("similarity", s * R), ("rigid", R)):
        f = mls_transform(v, p, p @ M.T + b, method=method)
        np.testing.assert_allclose(f, v @ M.T + b, atol=1e-8)
    # rigid does not reproduce a scaling (it is rigid), similarity does not reproduce a shear
    assert np.abs(mls_transform(v, p, p @ (s * R).T, method="rigid") - v @ (s * R).T).max() > 1
    assert np.abs(mls_transform(v, p, p @ A.T, method="similarity") - v @ A.T).max() > 1


@pytest.mark.parametrize("method", METHODS)
def test_identity_up_to_the_largest_alpha(rng, handles, method):
    """q = p is the identity for every alpha accepted, on a precomputed grid and pixel by
    pixel, next to the handles too (the maps above MAX_ALPHA are refused)."""
    p, _ = handles
    for alpha in (3.0, 4.5, MAX_ALPHA):
        w = ImageWarper((200, 240), p, method=method, alpha=alpha, grid=3)
        np.testing.assert_allclose(w.forward(p).reshape(-1, 2), w.nodes, rtol=0, atol=1e-6)
        v = np.concatenate([p + 10.0 ** -rng.uniform(1, 9, (len(p), 1)) * rng.normal(size=p.shape),
                            rng.uniform(-50, 250, (300, 2))])
        np.testing.assert_allclose(mls_transform(v, p, p, method=method, alpha=alpha), v, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="alpha"):
        MLSDeformation(p, p, method=method, alpha=MAX_ALPHA * 1.01)


def test_rigid_with_all_targets_at_one_point_goes_there():
    """Every q_k equal: q^_k = 0, so vec f = 0 and the 0/0 limit is q*. Through the
    coefficients vec f was the rounding noise of sum c_k q_k, normalised to length |d|."""
    p = np.array([[0.0, 0.0], [10.0, 0.0], [3.0, 7.0]])
    q = np.full_like(p, 3.0)
    v = np.array([[2.0, 0.0], [5.0, 5.0], [-4.0, 1.0]])
    np.testing.assert_allclose(MLSDeformation(p, v, method="rigid")(q), np.full_like(v, 3.0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(mls_transform(v, p, q, method="rigid"), np.full_like(v, 3.0), rtol=0, atol=1e-12)


def test_rigid_zero_over_zero_gives_centroid():
    # mirror move: q = -p about the origin; at the origin vec f = 0 by symmetry, answer q* = 0
    p = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    q = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    v = np.array([[0.0, 0.0], [1e-300, 0.0]])
    for f in (deform(v, p, q, method="rigid"), MLSCoefficients(v, p, method="rigid").apply(q)):
        assert np.isfinite(f).all()
        np.testing.assert_allclose(f[0], [0.0, 0.0], atol=1e-12)


def test_never_nan_near_handles(rng, handles):
    p, q = handles
    tiny = np.array([0.0, 1e-13, 1e-9, 1e-6, 1e-3])
    v = np.concatenate([p + t * rng.normal(size=p.shape) for t in tiny])
    for method in METHODS:
        for alpha in (1.0, 2.0, 4.0):
            f = deform(v, p, q, method=method, alpha=alpha)
            assert np.isfinite(f).all()
            # continuity towards the handle
            near = f[len(p):2 * len(p)]
            np.testing.assert_allclose(near, q, atol=1e-6)


def test_far_handles_and_points_stay_finite_or_are_refused():
    """Handles, targets and points anywhere within MAX_COORD (1e8 px) give finite maps for
    every method and alpha up to 5 (the weights stay above 1e-85); beyond it they are refused,
    naming the argument (at 1e160 px with alpha 1 every weight underflowed and the map came
    out NaN, found in review)."""
    from mlspipe.warp import MAX_COORD

    B = MAX_COORD
    p = np.array([[B, B], [-B, B], [B, -B], [0.0, 0.5]])
    q = p[::-1] * [1.0, -1.0]
    v = np.array([[-B, -B], [0.0, 0.0], [B, B], [B, 0.0], [3.0, 7.0], [-B, B * 0.999]])
    for method in METHODS:
        for alpha in (1.0, 5.0):
            assert np.isfinite(mls_transform(v, p, q, method=method, alpha=alpha)).all(), (method, alpha)
            assert np.isfinite(MLSDeformation(p, v, method=method, alpha=alpha)(q)).all(), (method, alpha)
    far = np.array([[1e160, 0.0], [0.0, 1e160], [1e160, 1e160]])
    with pytest.raises(ValueError, match=r"source must lie within 1e\+08 px of the origin .* row 0"):
        MLSDeformation(far, v)
    with pytest.raises(ValueError, match=r"target must lie within"):
        MLSDeformation(p, v)(q * 2)
    with pytest.raises(ValueError, match=r"points must lie within .* row 1"):
        mls_transform([[0.0, 0.0], [2e8, 0.0]], p, q)
    with pytest.raises(ValueError, match=r"segments must lie within"):
        check_handles(None, segments=[[[0.0, 0.0], [0.0, 1e9]]])


# --- line segments -----------------------------------------------------------------------


def _quadrature(v, a, b):
    L = np.linalg.norm(b - a)
    t_star = np.clip(np.dot(v - a, b - a) / L**2, 0, 1)

    def w(t):
        return L / np.sum(((1 - t) * a + t * b - v) ** 2) ** 2

    kw = dict(epsabs=0, epsrel=1e-12, limit=400, points=[t_star] if 0 < t_star < 1 else None)
    return np.array([quad(lambda t: w(t) * (1 - t) ** 2, 0, 1, **kw)[0],
                     quad(lambda t: w(t) * (1 - t) * t, 0, 1, **kw)[0],
                     quad(lambda t: w(t) * t * t, 0, 1, **kw)[0]])


def test_segment_closed_forms_against_quadrature(rng):
    a, b = np.array([10.0, 20.0]), np.array([60.0, 35.0])
    e = (b - a) / np.linalg.norm(b - a)
    n = np.array([-e[1], e[0]])
    cases = [rng.uniform(-20, 90, 2) for _ in range(20)]
    # on the line of the segment, outside it (the collinear branch; both sides, near and far)
    cases += [a - 5 * e, a - 0.5 * e, b + 7 * e, b + 100 * e, a - 300 * e]
    # nearly on the line: where the general closed form cancels
    cases += [a - 5 * e + h * n for h in (1e-12, 1e-9, 1e-6, 1e-4, 1e-2)]
    cases += [b + 3 * e - 1e-3 * n]
    # close to the segment's interior and its end points
    cases += [a + 0.4 * (b - a) + 0.5 * n, a + 0.5 * (b - a) - 2 * n, b + 0.3 * n]
    v = np.array(cases)
    delta, on, _ = segment_weights(v, a[None], b[None])
    assert not on.any()
    for k, x in enumerate(v):
        ref = _quadrature(x, a, b)
        np.testing.assert_allclose(delta[k, 0], ref, rtol=1e-9, err_msg=f"v = {x}")


def test_segment_collinear_closed_form(rng):
    # delta00 = L^5/(3 y x^3), delta01 = L^5/(6 y^2 x^2), delta11 = L^5/(3 y^3 x) on the line
    a, b = np.array([0.0, 0.0]), np.array([4.0, 0.0])
    for xv in (-3.0, -0.25, 4.5, 11.0):
        v = np.array([xv, 0.0])
        L = 4.0
        x = np.dot(v - a, b - a)
        y = np.dot(v - b, b - a)
        want = [L**5 / (3 * y * x**3), L**5 / (6 * y**2 * x**2), L**5 / (3 * y**3 * x)]
        got, on, _ = segment_weights(v[None], a[None], b[None])
        np.testing.assert_allclose(got[0, 0], want, rtol=1e-13)
        assert (np.array(want) > 0).all()


def test_points_on_a_segment_map_to_the_target_segment(rng):
    S = np.array([[[10.0, 10.0], [90.0, 30.0]], [[20.0, 80.0], [70.0, 60.0]]])
    T = S + rng.normal(0, 8, S.shape)
    t = np.array([0.0, 0.25, 0.5, 1.0])
    v = (1 - t)[:, None] * S[0, 0] + t[:, None] * S[0, 1]
    want = (1 - t)[:, None] * T[0, 0] + t[:, None] * T[0, 1]
    for method in METHODS:
        f = mls_transform(v, None, None, segments=S, target_segments=T, method=method)
        np.testing.assert_allclose(f, want, atol=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_segments_match_discretised_points(rng, method):
    S = np.array([[[10.0, 10.0], [90.0, 30.0]], [[20.0, 80.0], [70.0, 60.0]], [[100.0, 90.0], [110.0, 20.0]]])
    T = S + rng.normal(0, 8, S.shape)
    v = rng.uniform(0, 120, (6, 2))
    got = mls_transform(v, None, None, segments=S, target_segments=T, method=method)
    ref = discretised_segments(v, S[:, 0], S[:, 1], T[:, 0], T[:, 1], method)
    np.testing.assert_allclose(got, ref, atol=1e-6)


def test_segment_handles_reproduce_exact_maps(rng):
    S = np.array([[[10.0, 10.0], [90.0, 30.0]], [[20.0, 80.0], [70.0, 60.0]]])
    v = rng.uniform(-20, 120, (100, 2))
    th = 0.4
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    A = np.array([[1.1, 0.3], [0.1, 0.7]])
    for method, M in (("affine", A), ("similarity", 1.5 * R), ("rigid", R)):
        T = S @ M.T + 5.0
        f = mls_transform(v, None, None, segments=S, target_segments=T, method=method)
        np.testing.assert_allclose(f, v @ M.T + 5.0, atol=1e-8)


def test_segment_handles_reproduce_exact_maps_next_to_the_segments(rng):
    """Points from 1e-12 to 10 px off a segment's interior (either side): the exact maps come
    out within 1e-9 px from 1e-6 px out and within 1e-6 px nearer. In image coordinates
    the segment's huge weights had swamped the moments across it (affine up to 9 px wrong
    at 1e-6 px, similarity and rigid 5e-6 px)."""
    S = np.array([[[10.0, 10.0], [90.0, 30.0]], [[20.0, 80.0], [70.0, 60.0]], [[100.0, 90.0], [110.0, 20.0]]])
    j = rng.integers(0, 3, 400)
    a, e = S[j, 0], S[j, 1] - S[j, 0]
    normal = np.c_[-e[:, 1], e[:, 0]] / np.linalg.norm(e, axis=1)[:, None]
    dist = 10.0 ** rng.uniform(-12, 1, 400)
    v = a + rng.uniform(0.02, 0.98, 400)[:, None] * e + (rng.choice([-1.0, 1.0], 400) * dist)[:, None] * normal
    th = 0.4
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    for method, M in (("affine", np.array([[1.1, 0.3], [0.1, 0.7]])), ("similarity", 1.5 * R), ("rigid", R)):
        T = S @ M.T + 5.0
        f = mls_transform(v, None, None, segments=S, target_segments=T, method=method)
        err = np.linalg.norm(f - (v @ M.T + 5.0), axis=1)
        assert np.all(np.isfinite(f))
        assert err[dist >= 1e-6].max() <= 1e-9, method
        assert err[dist < 1e-6].max() <= 1e-6, method


def test_mixed_points_and_segments_precompute_equals_fused(rng):
    p = rng.uniform(0, 100, (4, 2))
    q = p + rng.normal(0, 5, p.shape)
    S = np.array([[[10.0, 10.0], [90.0, 30.0]]])
    T = S + 3.0
    v = np.concatenate([rng.uniform(0, 100, (300, 2)), p, S[0]])
    for method in METHODS:
        fused = mls_transform(v, p, q, segments=S, target_segments=T, method=method)
        pre = MLSDeformation(p, v, segments=S, method=method)(q, target_segments=T)
        np.testing.assert_allclose(pre, fused, atol=1e-9)
        np.testing.assert_array_equal(fused[300:304], q)
        np.testing.assert_allclose(fused[304:], T[0], atol=1e-12)


# --- handle errors -------------------------------------------------------------------------


@pytest.mark.parametrize("source, method, match", [
    ([[0, 0], [1, 1]], "affine", "at least 3"),
    ([[0, 0], [1, 1], [2, 2], [5, 5]], "affine", "collinear"),
    ([[0, 0]], "rigid", "at least 2"),
    ([[0, 0], [3, 4], [0, 0]], "similarity", "handles 0 and 2 coincide"),
    ([[0, 0], [1, np.nan]], "rigid", "finite"),
    ([[0, 0, 0]], "rigid", r"shape \(n, 2\)"),
])
def test_bad_handles(source, method, match):
    with pytest.raises(ValueError, match=match):
        check_handles(source, method=method)


@pytest.mark.parametrize("alpha", [1, 2, 5])
def test_nearly_collinear_affine_handles(alpha):
    """Handles 0.01 px off a 316 px line (spread 7e-5 of the extent) are accepted, and both paths
    match exact rational arithmetic within 1e-6 of |f| (measured: 7e-8 at alpha 5; the map
    reaches 5e5 px); 0.001 px off (7e-6) they count as collinear: float64 kept only 5 digits
    of such maps and the old bound of 1e-9 accepted handles whose maps were mostly wrong."""
    rng = np.random.default_rng(5)
    t = np.array([0.0, 0.3, 0.55, 1.0])
    line = np.stack([100 + 300 * t, 200 + 100 * t], axis=1)
    zigzag = np.array([[0, 1], [0, -1], [0, 1], [0, -1]])
    p = line + 0.01 * zigzag
    q = p + rng.normal(0, 20, p.shape)
    v = rng.uniform(0, 512, (30, 2))
    truth = np.array([exact_map(x, p, q, "affine", alpha) for x in v])
    tol = 1e-6 * np.abs(truth).max()
    np.testing.assert_allclose(mls_transform(v, p, q, method="affine", alpha=alpha), truth, rtol=0, atol=tol)
    np.testing.assert_allclose(MLSDeformation(p, v, method="affine", alpha=alpha)(q), truth, rtol=0, atol=tol)
    with pytest.raises(ValueError, match=r"source: the 4 handles are collinear \(their spread .* 7\.0e-06"):
        MLSDeformation(line + 0.001 * zigzag, v, method="affine", alpha=alpha)
    check_handles(line + 0.001 * zigzag, method="similarity")  # only affine needs the spread


def test_affine_fallbacks_are_counted_and_logged(caplog):
    """Where the affine moment matrix is singular the similarity map is used: every path counts
    those points alike and logs one warning; they are exactly the points where the affine and
    the similarity results agree (to 1e-9 px; the next nearest differ by 0.1 px)."""
    p = near_line_handles()
    q = p + np.random.default_rng(1).normal(0, 10, p.shape)
    ax = np.arange(0.0, 128.0)
    v = np.stack(np.meshgrid(ax, ax), -1).reshape(-1, 2)
    with caplog.at_level("WARNING", logger="mlspipe.warp"):
        pre = MLSDeformation(p, v, method="affine", alpha=5)
        fused = mls_transform(v, p, q, method="affine", alpha=5)
        warper = ImageWarper((126, 126), p, method="affine", alpha=5, precompute=False)  # nodes -1 .. 126: v
        assert warper.n_fallback is None  # counted by the first update
        warper.map(q)
        warper.map(q)
    similar = np.hypot(*(fused - mls_transform(v, p, q, method="similarity", alpha=5)).T) < 1e-9
    assert pre.n_fallback == similar.sum() > 0
    assert warper.n_fallback == pre.n_fallback
    _, n = deform(v, p, q, method="affine", alpha=5.0, return_fallback=True)
    assert n == pre.n_fallback
    # beside the islands the moment matrices are just regular (condition up to 1e13): the two
    # paths agree to 3e-5 of |f| (which reaches 1.2e5 px) there, 5e-9 at alpha 1 and 2
    np.testing.assert_allclose(pre(q), fused, rtol=0, atol=1e-4 * np.abs(fused).max())
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 3 and all(f"singular at {pre.n_fallback} of {len(v)} points" in m for m in msgs)
    assert all(m == msgs[0] for m in msgs)  # once per object, not per update
    caplog.clear()
    # swap solves q -> p: its handles are the targets, so near-line targets are what count
    spread = np.array([[10.0, 10.0], [110.0, 20.0], [60.0, 100.0]])
    swap = ImageWarper((128, 128), spread, method="affine", alpha=5, inverse="swap")
    with caplog.at_level("WARNING", logger="mlspipe.warp"):
        swap.map(p)
        swap.map(p)
    assert swap.n_fallback == pre.n_fallback and len(caplog.records) == 1
    caplog.clear()
    with caplog.at_level("WARNING", logger="mlspipe.warp"):
        assert MLSDeformation(p, v, method="affine", alpha=1).n_fallback == 0  # alpha 1: regular everywhere
        for method in ("similarity", "rigid"):
            assert MLSDeformation(p, v, method=method, alpha=5).n_fallback == 0
        spread = np.vstack([spread, [30.0, 70.0]])
        assert MLSDeformation(spread, v, method="affine", alpha=5).n_fallback == 0
        mls_transform(v, spread, spread + 3, method="affine", alpha=5)
    assert not caplog.records


def test_no_points_give_no_positions():
    """An empty points array (any shape) gives (0, 2) from both entry points."""
    p = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]
    for empty in ([], np.zeros((0, 2)), np.zeros(0)):
        assert mls_transform(empty, p, p).shape == (0, 2)
        assert MLSDeformation(p, empty)(p).shape == (0, 2)


def test_bad_targets_and_segments():
    p = [[0, 0], [10, 0], [0, 10]]
    with pytest.raises(ValueError, match="target must have the shape"):
        check_handles(p, [[0, 0]])
    with pytest.raises(ValueError, match="zero length"):
        check_handles(None, segments=[[[1, 1], [1, 1]], [[0, 0], [5, 5]]])
    with pytest.raises(ValueError, match="lies on segment 0"):
        check_handles([[2, 2], [9, 0]], segments=[[[0, 0], [5, 5]]])
    with pytest.raises(ValueError, match="alpha"):
        MLSDeformation(p, [[1, 1]], alpha=0)
    with pytest.raises(ValueError, match="method"):
        MLSDeformation(p, [[1, 1]], method="projective")
    # one segment plus a point off its line is enough for affine
    check_handles([[0, 9]], segments=[[[0, 0], [5, 5]]], method="affine")
