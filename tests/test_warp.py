"""Image warping through cv2.remap: identity, cv2.warpAffine equivalence, exact inversion, folds, fills, CLI."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from mlspipe.images import GINGER_JOINTS, checker, gingerbread
from mlspipe.io import InputError, read_handles, read_image, write_image
from mlspipe.kernels.deform import deform
from mlspipe.warp import (BackwardMap, ImageWarper, check_handles, covering_map, exact_inverse, mls_transform, remap,
                          warp_image)

from conftest import REPO, near_line_handles, run_cli


@pytest.fixture
def image(rng):
    """A smooth random RGB image (interpolation differences stay small)."""
    small = rng.uniform(0, 255, (24, 32, 3)).astype(np.uint8)
    return cv2.resize(small, (256, 192), interpolation=cv2.INTER_CUBIC)


@pytest.fixture
def handles16(rng):
    p = rng.uniform(30, 220, (16, 2))
    return p, p + rng.normal(0, 10, p.shape)


@pytest.mark.parametrize("inverse", ["exact", "swap"])
@pytest.mark.parametrize("grid", [1, 5])
@pytest.mark.parametrize("method", ["affine", "similarity", "rigid"])
def test_identity_is_exact(image, handles16, inverse, grid, method):
    p, _ = handles16
    out = warp_image(image, p, p, method=method, grid=grid, inverse=inverse)
    assert out.dtype == image.dtype and out.shape == image.shape
    assert np.array_equal(out, image)


def _exact_maps():
    th, s = 0.35, 1.15
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    return {"affine": np.array([[1.1, 0.3], [-0.2, 0.9]]), "similarity": s * R, "rigid": R}


@pytest.mark.parametrize("inverse", ["exact", "swap"])
@pytest.mark.parametrize("grid", [1, 5])
@pytest.mark.parametrize("method", ["affine", "similarity", "rigid"])
def test_exact_maps_reproduce_warpaffine(image, handles16, inverse, grid, method):
    """Handles related by an exact map give cv2.warpAffine of the image with that map.

    Tolerance: at most 1 grey level at every pixel whose source position lies at least
    2 px inside the source image (the two OpenCV paths interpolate differently: warpAffine
    in 1/32 px fixed point, remap with float maps in float on OpenCV 5); near the border of the source at most 1 level on 99% of
    the pixels (the inside/outside decision for the last half pixel can differ).
    """
    p, _ = handles16
    M = _exact_maps()[method]
    b = np.array([25.0, -15.0])
    q = p @ M.T + b
    h, w = image.shape[:2]
    ref = cv2.warpAffine(image, np.hstack([M, b[:, None]]), (w, h), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=(255, 255, 255))
    out = warp_image(image, p, q, method=method, grid=grid, inverse=inverse, fill="white")
    diff = np.abs(out.astype(int) - ref.astype(int)).max(axis=2)
    yy, xx = np.mgrid[0:h, 0:w]
    src = (np.stack([xx, yy], -1).reshape(-1, 2) - b) @ np.linalg.inv(M).T
    inside = ((src[:, 0] >= 2) & (src[:, 0] <= w - 3) & (src[:, 1] >= 2) & (src[:, 1] <= h - 3)).reshape(h, w)
    assert inside.mean() > 0.3
    assert diff[inside].max() <= 1
    assert (diff <= 1).mean() >= 0.99


@pytest.mark.parametrize("method", ["affine", "similarity", "rigid"])
@pytest.mark.parametrize("grid", [1, 5])
def test_exact_inverse_inverts_the_forward_map(handles16, method, grid):
    """|f(g(x)) - x| <= 0.05 px (median) over pixels away from fold-overs."""
    p, q = handles16
    warper = ImageWarper((256, 256), p, method=method, grid=grid)
    bmap = warper.map(q)
    regular = bmap.regular
    assert regular.mean() > 0.8
    yy, xx = np.nonzero(regular)
    g = np.stack([bmap.map_x[regular], bmap.map_y[regular]], axis=1).astype(np.float64)
    err = np.hypot(*(deform(g, p, q, method=method) - np.stack([xx, yy], 1)).T)
    assert np.median(err) <= 0.05
    # and g inverts the piecewise-linear interpolant of f at the grid nodes exactly (up to the
    # float32 maps): cells split along the (i, j)-(i+1, j+1) diagonal, f at the nodes from deform
    assert np.isfinite(bmap.map_x).all() and np.isfinite(bmap.map_y).all()
    np.testing.assert_allclose(_piecewise_linear(warper, p, q, method, g), np.stack([xx, yy], 1), atol=2e-3)


def _piecewise_linear(warper, p, q, method, pts):
    """Brute force: the piecewise-linear interpolant of f on the warper's triangulated grid, at pts."""
    x, y, s = warper.x, warper.y, warper.step
    X, Y = np.meshgrid(x, y)
    F = deform(np.stack([X.ravel(), Y.ravel()], 1), p, q, method=method).reshape(y.size, x.size, 2)
    i = np.clip(((pts[:, 0] - x[0]) // s).astype(int), 0, x.size - 2)
    j = np.clip(((pts[:, 1] - y[0]) // s).astype(int), 0, y.size - 2)
    u = (pts[:, 0] - x[i]) / s
    v = (pts[:, 1] - y[j]) / s
    f00, f10, f11, f01 = F[j, i], F[j, i + 1], F[j + 1, i + 1], F[j + 1, i]
    lower = (u >= v)[:, None]  # triangle (00, 10, 11), else (00, 11, 01)
    return np.where(lower, (1 - u)[:, None] * f00 + (u - v)[:, None] * f10 + v[:, None] * f11,
                    (1 - v)[:, None] * f00 + (v - u)[:, None] * f01 + u[:, None] * f11)


def test_swap_is_the_reverse_mls_map(handles16):
    """Brute force: at grid step 1 the swap map is MLS from q to p evaluated at every pixel."""
    p, q = handles16
    bmap = ImageWarper((60, 80), p, method="rigid", inverse="swap").map(q)
    yy, xx = np.mgrid[0:60, 0:80]
    pix = np.stack([xx.ravel(), yy.ravel()], 1).astype(float)
    ref = np.array([mls_transform(pt[None], q, p, method="rigid")[0] for pt in pix[::37]])
    got = np.stack([bmap.map_x.ravel()[::37], bmap.map_y.ravel()[::37]], 1)
    np.testing.assert_allclose(got, ref, atol=1e-3)  # float32 maps


def test_swap_grid_upsampling_error_is_small(handles16):
    p, q = handles16
    fine = ImageWarper((256, 256), p, method="rigid", inverse="swap").map(q)
    coarse = ImageWarper((256, 256), p, method="rigid", inverse="swap", grid=5).map(q)
    err = np.hypot(fine.map_x - coarse.map_x, fine.map_y - coarse.map_y)
    assert np.mean(err) < 0.2 and np.percentile(err, 99) < 1.0


@pytest.mark.parametrize("step", [1, 2, 5])
def test_every_pixel_covered_once_by_a_regular_tiling(step):
    """Top-left rule: pixels on shared edges and vertices belong to exactly one triangle."""
    x = np.arange(-step, 40 + step + 1, step, dtype=float)
    X, Y = np.meshgrid(x, x)
    for fx, fy, mirror in ((X, Y, False), (X + 3, Y - 2, False), (Y, X, True)):  # identity, shift, transpose
        _, _, count, flipped = exact_inverse(fx, fy, (41, 41), x0=x[0], y0=x[0], step=step)
        # pixels on the mesh's own bottom or right boundary are outside (top-left rule)
        inside = np.zeros((41, 41), bool)
        inside[max(0, int(np.ceil(fy.min()))):int(np.ceil(fy.max())),
               max(0, int(np.ceil(fx.min()))):int(np.ceil(fx.max()))] = True
        assert count[inside].min() == 1 and count.max() == 1
        assert (count[~inside] == 0).all()
        # the transpose is a mirror: every triangle is flipped, and still covers once
        assert (flipped[inside] == mirror).all()


def _orientations(fx, fy):
    """Signed doubled areas of the rasteriser's two triangles per cell (n00, n01, n11), (n00, n11, n10)."""
    a = np.stack([fx[:-1, :-1], fy[:-1, :-1]], -1)
    b = np.stack([fx[:-1, 1:], fy[:-1, 1:]], -1)
    c = np.stack([fx[1:, :-1], fy[1:, :-1]], -1)
    d = np.stack([fx[1:, 1:], fy[1:, 1:]], -1)

    def cross(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    return np.concatenate([cross(a, b, d).ravel(), cross(a, d, c).ravel()])


def test_nodes_on_pixel_centres_are_covered_once(rng):
    """A node exactly on a pixel centre, the lower end of an edge whose crossing of its own row
    rounds off the node (here -16 + (490 - 512) * (100 / -22) = 84.00000000000001): every edge
    leaving the node must cross that row at the node's x, or two triangles take the pixel."""
    fx = np.array([[1.0, 74.0, 170.0], [-16.0, 84.0, 143.0]])
    fy = np.array([[427.0, 447.0, 440.0], [512.0, 490.0, 527.0]])
    count = exact_inverse(fx, fy, (540, 200), x0=0, y0=0, step=64)[2]
    assert count[490, 84] == 1 and count.max() == 1
    # unfolded random grids with every node on a pixel centre (large cells: inexact slopes)
    step, n = 64, 6
    size = step * (n - 1)
    checked = 0
    for trial in range(80):
        X, Y = np.meshgrid(np.arange(n) * step + 0.0, np.arange(n) * step + 0.0)
        fx = X + rng.integers(-22, 23, X.shape)
        fy = Y + rng.integers(-22, 23, Y.shape)
        if trial % 2:  # mirrored: the node is the higher-index end of the edges below it
            fy = (size - 1) - fy
        o = _orientations(fx, fy)
        if not ((o > 0).all() or (o < 0).all()):
            continue
        checked += 1
        count = exact_inverse(fx, fy, (size, size), x0=0, y0=0, step=step)[2]
        assert (count[30:-30, 30:-30] == 1).all(), trial
    assert checked > 40


def _brute_force_raster(fx, fy, shape, x0, y0, step):
    """Per-pixel reference of the fold-over rule: first unflipped triangle, else first flipped."""
    ny, nx = fx.shape
    H, W = shape
    mx = np.full(shape, np.nan)
    my = np.full(shape, np.nan)
    count = np.zeros(shape, int)
    ambiguous = np.zeros(shape, bool)
    best = np.full(shape, -1)
    best_flipped = np.zeros(shape, bool)
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    t = 0
    for j in range(ny - 1):
        for i in range(nx - 1):
            n = [(j, i), (j, i + 1), (j + 1, i + 1), (j + 1, i)]
            for tri in ((n[0], n[1], n[2]), (n[0], n[2], n[3])):
                P = np.array([[fx[a], fy[a]] for a in tri])
                S = np.array([[x0 + step * a[1], y0 + step * a[0]] for a in tri])
                T = np.array([[P[1, 0] - P[0, 0], P[2, 0] - P[0, 0]], [P[1, 1] - P[0, 1], P[2, 1] - P[0, 1]]])
                det = np.linalg.det(T)
                if det == 0:
                    t += 1
                    continue
                lb, lc = np.linalg.solve(T, np.stack([xx.ravel() - P[0, 0], yy.ravel() - P[0, 1]]))
                la = 1 - lb - lc
                lam = np.stack([la, lb, lc]).reshape(3, H, W)
                inside = (lam >= -1e-9).all(axis=0)
                ambiguous |= inside & (lam <= 1e-9).any(axis=0)
                take = inside & ((best < 0) | (best_flipped & (det > 0)))
                src = np.tensordot(S.T, lam, axes=1)
                mx[take], my[take] = src[0][take], src[1][take]
                best[take] = t
                best_flipped[take] = det < 0
                count += inside
                t += 1
    return mx, my, count, ambiguous


def test_fold_overs_are_resolved_deterministically(rng):
    """A grid folded over itself: the raster matches the per-pixel reference, run after run."""
    step = 4
    x = np.arange(-step, 32 + step + 1, step, dtype=float)
    X, Y = np.meshgrid(x, x)
    fx = X + rng.normal(0, 0.4, X.shape)
    fy = Y + rng.normal(0, 0.4, Y.shape)
    fx[:, 5] += 2.5 * step  # a column pushed past its neighbour: its right cells flip over
    fy[4, :] -= 1.7 * step  # and a row past the one above
    maps = [exact_inverse(fx, fy, (33, 33), x0=x[0], y0=x[0], step=step) for _ in range(3)]
    for other in maps[1:]:
        for a, b in zip(maps[0], other):
            assert np.array_equal(a, b)
    mx, my, count, flipped = maps[0]
    assert (count >= 3).any()  # two unflipped layers and the flipped one between them
    rx, ry, rcount, ambiguous = _brute_force_raster(fx, fy, (33, 33), x[0], x[0], step)
    ok = ~ambiguous
    assert ok.mean() > 0.9
    np.testing.assert_array_equal(count[ok], rcount[ok])
    covered = ok & (rcount > 0)
    np.testing.assert_allclose(mx[covered], rx[covered], atol=1e-4)
    np.testing.assert_allclose(my[covered], ry[covered], atol=1e-4)


def test_the_raster_does_not_depend_on_the_threads(rng):
    """Bands of rows go to whichever thread is free: the maps are the same on one thread
    and on all, for a folded grid gathered into the top rows (where the second thread finds
    most of its bands empty and takes over the first one's)."""
    import numba

    step = 5
    x = np.arange(-step, 300 + step + 1, step, dtype=float)
    X, Y = np.meshgrid(x, x)
    fx = X + rng.normal(0, 1.0, X.shape)
    fy = 0.3 * Y + rng.normal(0, 1.0, Y.shape)  # the whole grid in rows 0..90 of 300
    fx[:, 20] += 2.5 * step  # a fold
    kwargs = dict(x0=x[0], y0=x[0], step=step)
    n_threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = exact_inverse(fx, fy, (300, 300), **kwargs)
    finally:
        numba.set_num_threads(n_threads)
    assert (one[2] >= 3).any() and (one[2][100:] == 0).all()
    for _ in range(20):
        for a, b in zip(one, exact_inverse(fx, fy, (300, 300), **kwargs)):
            assert np.array_equal(a, b)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_exact_inverse_refuses_non_finite_nodes(bad):
    for which in (0, 1):
        f = [np.zeros((3, 4)), np.zeros((3, 4))]
        f[which][2, 1] = bad
        with pytest.raises(ValueError, match="finite"):
            exact_inverse(*f, (4, 4), x0=0, y0=0, step=1)


def test_far_nodes_give_finite_maps_at_their_limit(rng):
    """Nodes 1e13 to 1e300 px away (finite, at most one per triangle): the maps stay finite,
    every covered pixel's source stays on the source grid, and the maps are those of the
    same nodes 1e11 px away in the same direction (to 2e-3 px; the edges to them then
    differ by < 1e-9 rad). (Before the far nodes were pulled in, a node 1e300 px away gave
    NaN positions.)"""
    step = 4
    x = np.arange(-step, 40 + step, step, dtype=float)
    X, Y = np.meshgrid(x, x)
    compared = 0
    for trial in range(40):
        fx = X + rng.normal(0, 0.3 * step, X.shape)
        fy = Y + rng.normal(0, 0.3 * step, X.shape)
        while True:  # two far nodes that share no triangle
            k = rng.choice(fx.size, 2, replace=False)
            (j0, j1), (i0, i1) = np.unravel_index(k, fx.shape)
            if max(abs(j0 - j1), abs(i0 - i1)) >= 2:
                break
        ang = rng.uniform(0, 2 * np.pi, 2)
        far = [fx.copy(), fy.copy()]
        near = [fx.copy(), fy.copy()]
        mag = 10.0 ** rng.uniform(13, 300, 2)
        far[0].flat[k], far[1].flat[k] = mag * np.cos(ang), mag * np.sin(ang)
        near[0].flat[k], near[1].flat[k] = 1e11 * np.cos(ang), 1e11 * np.sin(ang)
        mx, my, count, _ = exact_inverse(*far, (40, 40), x0=x[0], y0=x[0], step=step)
        nx_, ny_, count_near, _ = exact_inverse(*near, (40, 40), x0=x[0], y0=x[0], step=step)
        assert np.isfinite(mx).all() and np.isfinite(my).all()
        cov = count > 0
        assert (mx[cov] >= x[0] - 1e-6).all() and (mx[cov] <= x[-1] + 1e-6).all()
        assert (my[cov] >= x[0] - 1e-6).all() and (my[cov] <= x[-1] + 1e-6).all()
        same = count == count_near  # may differ only at pixels within ~1e-4 px of an edge
        assert same.mean() > 0.995
        both = cov & same
        compared += both.sum()
        np.testing.assert_allclose(mx[both], nx_[both], atol=2e-3)
        np.testing.assert_allclose(my[both], ny_[both], atol=2e-3)
    assert compared > 40 * 1000


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("border", ["constant", "replicate", "reflect101"])
def test_three_channel_remap_equals_its_channels_remapped_alone(rng, dtype, border):
    """A 3-channel image goes through cv2.remap with a fourth channel added (OpenCV 5 has a
    vectorised path for 4 channels only): every channel of the result equals that channel
    remapped on its own as a grey image, exactly, sources inside, outside and uncovered (-1)."""
    h, w = 61, 83
    top = {np.uint8: 255, np.uint16: 65535, np.float32: 1.0}[dtype]
    img = (rng.random((h, w, 3)) * top).astype(dtype)
    mx = rng.uniform(-3, w + 2, (h, w)).astype(np.float32)
    my = rng.uniform(-3, h + 2, (h, w)).astype(np.float32)
    mx[:5], my[:5] = -1.0, -1.0
    count = np.ones((h, w), np.uint16)
    count[:5] = 0
    bmap = BackwardMap(mx, my, count, np.zeros((h, w), bool))
    out = remap(img, bmap, border=border, fill="#204060")
    assert out.shape == img.shape and out.dtype == img.dtype
    for c, level in enumerate((0x20, 0x40, 0x60)):
        alone = remap(np.ascontiguousarray(img[..., c]), bmap, border=border, fill=level)
        np.testing.assert_array_equal(out[..., c], alone)
        np.testing.assert_allclose(out[:5, :, c], level * top / 255, rtol=1e-6)


@pytest.mark.parametrize("kind", ["rgb", "grey", "rgba", "transparent", "cubic", "uint16"])
def test_warp_equals_remap_of_the_map(image, handles16, kind):
    """warp() (reused map buffers and staging images) gives the pixels of
    remap(image, map(q)), or of covering_map's map with a border mode, for every kind of
    image and option, update after update."""
    p, q = handles16
    img, opts = image, {}
    if kind == "grey":
        img = image[..., 0].copy()
    elif kind == "rgba":
        img = np.dstack([image, np.full(image.shape[:2], 200, np.uint8)])
    elif kind == "transparent":
        opts = dict(fill="transparent")
    elif kind == "cubic":
        opts = dict(interpolation="cubic", border="replicate")
    elif kind == "uint16":
        img = image.astype(np.uint16) * 257
    warper = ImageWarper(img.shape, p, method="rigid", grid=5)
    results = []
    for target in (q, p, q + 1.5):
        bmap = covering_map(warper, target) if opts.get("border") else warper.map(target)
        want = remap(img, bmap, **opts)
        got = warper.warp(img, target, **opts)
        np.testing.assert_array_equal(got, want)
        results.append((got, got.copy()))
    # a result is the caller's: later updates (with another image too) leave it alone
    warper.warp(255 - img if img.dtype == np.uint8 else img[::-1].copy(), q, **opts)
    for got, kept in results:
        np.testing.assert_array_equal(got, kept)


def test_handles_outside_the_image(image, rng):
    h, w = image.shape[:2]
    p = np.array([[-40.0, -30.0], [w + 50.0, -20.0], [w + 30.0, h + 60.0], [-25.0, h + 10.0], [w / 2, h / 2]])
    q = p + rng.normal(0, 8, p.shape)
    for method in ("affine", "similarity", "rigid"):
        bmap = ImageWarper(image.shape, p, method=method).map(q)
        assert np.isfinite(bmap.map_x).all() and bmap.covered.mean() > 0.9
    # an exact map given only by handles outside the image still reproduces warpAffine inside
    M = _exact_maps()["rigid"]
    out = warp_image(image, p[:4], p[:4] @ M.T + 5.0, method="rigid", fill="white")
    ref = cv2.warpAffine(image, np.hstack([M, [[5.0], [5.0]]]), (w, h), borderValue=(255, 255, 255))
    assert (np.abs(out.astype(int) - ref).max(axis=2) <= 1).mean() > 0.99


def test_alpha_is_interpolated_premultiplied():
    img = np.zeros((64, 64, 4), np.uint8)
    img[..., 0] = 255  # red
    img[8:56, 8:56, 3] = 255  # opaque square on a transparent background
    p = np.array([[10.0, 10.0], [50.0, 12.0], [30.0, 50.0]])
    out = warp_image(img, p, p + [[3, 1], [-2, 4], [1, -3]], method="rigid", interpolation="cubic")
    seen = out[..., 3] > 0
    assert seen.any() and (out[..., 3] == 0).any()
    assert (out[seen, 0] >= 254).all() and (out[seen, 1:3] <= 1).all()  # no dark fringe


def _premultiplied_remap_reference(img, bmap, interpolation, border, colour):
    """Straight numpy: colour * alpha / top in float32, cv2.remap, divide by the interpolated
    alpha, fill the uncovered pixels (border modes other than constant), round (the code
    that mlspipe ran before its two fused passes). ``colour`` in the image's range."""
    flags = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC}
    modes = {"constant": cv2.BORDER_CONSTANT, "replicate": cv2.BORDER_REPLICATE}
    top = 1.0 if img.dtype == np.float32 else float(np.iinfo(img.dtype).max)
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[2] != 4:
        base = img if img.shape[2] == 3 else np.repeat(img, 3, axis=2)
        img = np.concatenate([base, np.full(img.shape[:2] + (1,), top, img.dtype)], axis=2)
    f = img.astype(np.float32)
    f[..., :3] *= f[..., 3:4] / top
    fill_pm = tuple(colour[i] * colour[3] / top for i in range(3)) + (colour[3],)
    out = cv2.remap(f, bmap.map_x, bmap.map_y, flags[interpolation], borderMode=modes[border], borderValue=fill_pm)
    alpha = np.clip(out[..., 3:4], 0, top)
    out[..., :3] = np.where(alpha > 0, out[..., :3] * (top / np.where(alpha > 0, alpha, 1.0)), 0.0)
    out[..., 3:4] = alpha
    if border != "constant":
        out[~bmap.covered] = colour
    if img.dtype != np.float32:
        return np.clip(np.rint(out), 0, top).astype(img.dtype)
    return np.nan_to_num(out)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_alpha_remap_equals_the_numpy_premultiplication(handles16, dtype):
    """The fused premultiply / divide passes give the pixels of the plain numpy expressions,
    bit for bit: RGBA with random alpha (a quarter fully transparent), and 3- and 1-channel
    images given a transparent or translucent fill; every interpolation and two border modes."""
    p, q = handles16
    rng = np.random.default_rng(11)
    h, w = 90, 120
    top = 1.0 if dtype == np.float32 else float(np.iinfo(dtype).max)
    rgba = rng.uniform(0, top, (h, w, 4))
    rgba[..., 3] *= rng.uniform(0, 1, (h, w)) > 0.25
    rgba = rgba.astype(dtype) if dtype == np.float32 else np.rint(rgba).astype(dtype)
    bmap = ImageWarper((h, w), p * 0.2, method="rigid", grid=3).map(q * 0.2 + [15.0, 0.0])
    assert 0.5 < bmap.covered.mean() < 1.0  # a band is uncovered
    for img, fill, colour in ((rgba, None, (0, 0, 0, 0)), (rgba, "#ff800080", (255, 128, 0, 128)),
                              (rgba[..., :3], "transparent", (0, 0, 0, 0)), (rgba[..., 0], "10,20,30,40", (10, 20, 30, 40))):
        colour = tuple(c * top / 255.0 for c in colour)
        for interpolation in ("nearest", "linear", "cubic"):
            for border in ("constant", "replicate"):
                got = remap(img, bmap, interpolation=interpolation, border=border, fill=fill)
                ref = _premultiplied_remap_reference(img, bmap, interpolation, border, colour)
                assert got.dtype == ref.dtype and got.shape == ref.shape
                np.testing.assert_array_equal(got, ref, err_msg=f"{img.shape} {fill} {interpolation} {border}")


def test_fills_borders_and_interpolations(image, handles16):
    p, q = handles16
    q = q + [60.0, 0.0]  # uncovers a band on the left
    warper = ImageWarper(image.shape, p, method="similarity")
    rgba = warper.warp(image, q, fill="transparent")
    assert rgba.shape[2] == 4 and (rgba[..., 3] == 0).any() and (rgba[..., 3] == 255).any()
    for fill, colour in (("black", (0, 0, 0)), ("#ff8000", (255, 128, 0)), ("10,20,30", (10, 20, 30))):
        out = warper.warp(image, q, fill=fill)
        assert tuple(out[100, 0]) == colour
    for interpolation in ("nearest", "linear", "cubic", "lanczos"):
        for border in ("constant", "replicate", "reflect", "reflect101", "wrap"):
            out = warper.warp(image, q, interpolation=interpolation, border=border)
            assert out.shape == image.shape
    grey = warper.warp(image[..., 0], q)
    assert grey.shape == image.shape[:2]
    f32 = warper.warp(image.astype(np.float32) / 255, q, interpolation="lanczos")
    assert np.isfinite(f32).all()
    with pytest.raises(ValueError, match="interpolation"):
        warper.warp(image, q, interpolation="bicubic")
    with pytest.raises(ValueError, match="fill"):
        warper.warp(image, q, fill="mauve-ish")


def test_warper_argument_errors(image, handles16):
    p, q = handles16
    with pytest.raises(ValueError, match="grid"):
        ImageWarper(image.shape, p, grid=0)
    with pytest.raises(ValueError, match="inverse"):
        ImageWarper(image.shape, p, inverse="approx")
    warper = ImageWarper(image.shape, p)
    with pytest.raises(ValueError, match="target must have the shape"):
        warper.map(q[:3])
    with pytest.raises(ValueError, match="image has size"):
        warper.warp(image[:10], q)


@pytest.mark.parametrize("method", ["affine", "similarity", "rigid"])
def test_segments_warp(image, method):
    """Segment handles through the warper: the exact map inverts f, the swap map is f from T to S."""
    S = np.array([[[40.0, 40.0], [200.0, 50.0]], [[60.0, 150.0], [190.0, 140.0]]])
    T = S + [[[0, 0], [0, 20.0]], [[0, 0], [0, -15.0]]]
    h, w = image.shape[:2]
    none = np.empty((0, 2))
    exact = ImageWarper((h, w), None, segments=S, method=method).map(None, target_segments=T)
    regular = exact.regular
    assert regular.mean() > 0.8
    yy, xx = np.nonzero(regular)
    g = np.stack([exact.map_x[regular], exact.map_y[regular]], 1).astype(np.float64)
    f = deform(g, none, none, method=method, p_segments=S, q_segments=T)
    assert np.median(np.hypot(*(f - np.stack([xx, yy], 1)).T)) <= 0.05
    swap = ImageWarper((h, w), None, segments=S, method=method, inverse="swap").map(None, target_segments=T)
    pix = np.stack([xx[::53], yy[::53]], 1).astype(np.float64)
    ref = deform(pix, none, none, method=method, p_segments=T, q_segments=S)
    got = np.stack([swap.map_x[yy[::53], xx[::53]], swap.map_y[yy[::53], xx[::53]]], 1)
    np.testing.assert_allclose(got, ref, atol=1e-3)  # float32 maps
    for inverse in ("exact", "swap"):
        out = warp_image(image, None, None, segments=S, target_segments=T, method=method, inverse=inverse)
        assert out.shape == image.shape and not np.array_equal(out, image)
    ident = warp_image(image, None, None, segments=S, target_segments=S, method=method)
    assert np.array_equal(ident, image)


# --- files and CLI ---------------------------------------------------------------------------


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_generated_images():
    g = gingerbread()
    assert g.shape == (404, 348, 4) and g.dtype == np.uint8
    assert np.array_equal(g, gingerbread())  # deterministic
    for name, (x, y) in GINGER_JOINTS.items():
        assert g[int(y), int(x), 3] == 255, name  # every joint is on the figure
    assert checker().shape == (400, 400, 3)


def test_handle_files_of_the_repository():
    for path in sorted((REPO / "data" / "handles").glob("*.json")):
        h = read_handles(path)
        assert len(h.source) + len(h.segments) >= 2, path
        for method in ("affine", "similarity", "rigid"):  # the pipeline warps every set with each
            check_handles(h.source, h.target, segments=h.segments, target_segments=h.target_segments, method=method)


@pytest.mark.parametrize("content, problem", [
    ("{not json", "not valid JSON (line 1"),
    ('{"source": [[0, 0]]}', "missing key(s) 'target'"),
    ('{"source": [[0, 0], [1, 2]], "target": [[0, 0]]}', "source has 2 handle(s) but target has 1"),
    ('{"source": [[0, 0, 1]], "target": [[0, 0, 1]]}', "source must be a list [[x, y], ...]"),
    ('{"source": [[0, 0], [0, 0]], "target": [[1, 1], [2, 2]]}', "coincide"),
    ('{"source": [[0, 0], ["a", 0]], "target": [[1, 1], [2, 2]]}', "of numbers"),
    ('{"source": [[0, 0], ["1", 0]], "target": [[1, 1], [2, 2]]}', 'of numbers; found "1"'),  # numpy takes "1"
    ('{"source": [[0, 0], [1, 0]], "target": [[1, 1], [true, 2]]}', "of numbers; found true"),
    ('{"source": [[0, 0], [null, 0]], "target": [[1, 1], [2, 2]]}', "of numbers; found null"),  # was "not finite"
    ('{"source": [[0, 0], [1, 0]], "target": [[1, 1], [1' + "0" * 400 + ', 2]]}', "integer too large"),
    ('{"source": [[0, 0], [1e300, 0]], "target": [[1, 1], [2, 2]]}', "within 1e+08 px of the origin"),
    ('{"source": [[0, 0], [1, 0]], "target": [[1, 1], [2, 2]], "handels": 1}', "unknown key(s) 'handels'"),
    ('{"source": [], "target": []}', "has no handles"),
    ('{"source": [], "target": [], "segments": {"source": [[[0, 0], [9, 1]], [[9, 1], [0, 0]]], '
     '"target": [[[0, 0], [9, 1]], [[0, 30], [9, 31]]]}}', "segments 0 and 1 coincide"),
    ('{"source": [[0, 0], [5, 5]], "target": [[0, 0], [5, 6]], "description": 5}', "description must be a string"),
    ('{"source": [[0, 0], [5, 5]], "target": [[0, 0], [5, 6]], "comment": ["a"]}', "comment must be a string"),
])
def test_bad_handle_files(tmp_path, content, problem):
    path = tmp_path / "h.json"
    path.write_text(content)
    with pytest.raises(InputError) as err:
        read_handles(path)
    assert str(err.value).startswith(str(path)) and problem in str(err.value)


@pytest.fixture
def files(tmp_path, image, handles16):
    img = tmp_path / "in.png"
    write_image(img, image)
    p, q = handles16
    h = tmp_path / "h.json"
    h.write_text(json.dumps({"source": p.tolist(), "target": q.tolist()}))
    return img, h


def test_cli_warp_and_figure(tmp_path, files):
    img, h = files
    before = (_sha(img), _sha(h))
    out = tmp_path / "out" / "rigid.png"
    proc = run_cli("warp", img, "--handles", h, "--method", "rigid", "--grid", "2", "-o", out)
    assert "done in" in proc.stderr
    warped = read_image(out)
    assert warped.shape == read_image(img).shape
    run_cli("warp", img, "--handles", h, "--method", "affine", "--inverse", "swap", "--fill", "transparent",
            "--interpolation", "cubic", "-o", tmp_path / "affine.png")
    assert read_image(tmp_path / "affine.png").shape[2] == 4
    fig = tmp_path / "fig.png"
    run_cli("warp-figure", img, "--handles", h, "--warped", f"rigid={out}", "-o", fig)
    assert fig.stat().st_size > 10_000
    assert (_sha(img), _sha(h)) == before  # inputs never modified


def test_cli_warp_names_affine_fallbacks(tmp_path):
    """`mlspipe warp --method affine` with handles nearly on one line says on stderr how many
    grid nodes took the similarity map (and still writes the image)."""
    p = near_line_handles()
    img, h, out = tmp_path / "in.png", tmp_path / "h.json", tmp_path / "out.png"
    write_image(img, checker(width=126, height=126))
    h.write_text(json.dumps({"source": p.tolist(), "target": (p + [[3, 0], [0, 3], [-3, 0]]).tolist()}))
    proc = run_cli("warp", img, "--handles", h, "--method", "affine", "--alpha", "5", "-o", out)
    assert "affine: the moment matrix is singular at 35 of 16384 points" in proc.stderr
    assert read_image(out).shape[:2] == (126, 126)
    proc = run_cli("warp", img, "--handles", h, "--method", "rigid", "--alpha", "5", "-o", out)
    assert "singular" not in proc.stderr


def test_cli_help_shows_defaults():
    for cmd in ("warp", "warp-figure", "make-image"):
        text = run_cli(cmd, "--help").stdout
        assert "default" in text
    text = run_cli("warp", "--help").stdout
    for flag in ("--alpha", "--grid", "--inverse", "--interpolation", "--border", "--fill", "--method"):
        assert flag in text


def _fails(tmp_path, *args) -> str:
    out = tmp_path / "never.png"
    proc = run_cli(*args, "-o", out, check=False)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert not out.exists() and not list(tmp_path.glob(".never*"))
    return lines[0]


def test_cli_errors(tmp_path, files):
    img, h = files
    msg = _fails(tmp_path, "warp", tmp_path / "missing.png", "--handles", h)
    assert "missing.png: no such file" in msg
    msg = _fails(tmp_path, "warp", img, "--handles", tmp_path / "nope.json")
    assert "nope.json: no such file" in msg
    bad = tmp_path / "bad.json"
    bad.write_text('{"source": [[1, 1], [5, 5], [9, 9]], "target": [[1, 1], [5, 5], [9, 10]]}')
    msg = _fails(tmp_path, "warp", img, "--handles", bad, "--method", "affine")
    assert str(bad) in msg and "collinear" in msg
    few = tmp_path / "few.json"
    few.write_text('{"source": [[1, 1], [5, 5]], "target": [[1, 1], [5, 6]]}')
    msg = _fails(tmp_path, "warp", img, "--handles", few, "--method", "affine")
    assert str(few) in msg and "at least 3" in msg
    broken = tmp_path / "broken.json"
    broken.write_text('{"source": [[1, 1], [5, 5]], "target": ')
    msg = _fails(tmp_path, "warp", img, "--handles", broken)
    assert str(broken) in msg and "not valid JSON" in msg
    notimg = tmp_path / "notimage.png"
    notimg.write_text("hello")
    msg = _fails(tmp_path, "warp", notimg, "--handles", h)
    assert "notimage.png: not a readable image" in msg
    msg = _fails(tmp_path, "warp", img, "--handles", h, "--alpha", "-1")
    assert "--alpha" in msg


def test_cli_errors_found_in_review(tmp_path, files):
    img, h = files
    # --fill is checked before the warp, and named as the option
    assert "--fill" in _fails(tmp_path, "warp", img, "--handles", h, "--fill", "mauve")
    # swap with coinciding targets: the message speaks of the targets
    p = json.loads(h.read_text())["source"]
    same = tmp_path / "same.json"
    same.write_text(json.dumps({"source": p, "target": [[30.0, 30.0]] * len(p)}))
    msg = _fails(tmp_path, "-q", "warp", img, "--handles", same, "--inverse", "swap")
    assert str(same) in msg and "target handles 0 and 1 coincide" in msg and "source handles" not in msg
    # a figure format matplotlib cannot write, and a --warped image of another size
    out = tmp_path / "fig.xyz"
    proc = run_cli("warp-figure", img, "--handles", h, "-o", out, check=False)
    assert proc.returncode == 1 and "-o" in proc.stderr and "fig.xyz" in proc.stderr and not out.exists()
    small = tmp_path / "small.png"
    write_image(small, np.zeros((12, 20, 3), np.uint8))
    msg = _fails(tmp_path, "-q", "warp-figure", img, "--handles", h, "--warped", f"rigid={small}")
    assert "small.png" in msg and "20 x 12" in msg


def test_exercise_gingerbread(shared_data, tmp_path):
    """The exercise's ginger.png with the project's handle sets: the joints lie on the figure."""
    img = shared_data / "images" / "ginger.png"
    image = read_image(img)
    assert image.shape == (404, 348, 3)
    # joints are on the figure (not the white background), checked against woody.obj too;
    # woody.obj has the same x but y pointing up: y_obj = 403 - y_image
    obj = (shared_data / "meshes" / "2d" / "woody.obj").read_text().split("\n")
    V = np.array([[float(x) for x in line.split()[1:3]] for line in obj if line.startswith("v ")])
    F = np.array([[int(x.split("/")[0]) - 1 for x in line.split()[1:4]] for line in obj if line.startswith("f ")])
    h = read_handles(REPO / "data" / "handles" / "ginger-raise-arm.json")
    for x, y_img in h.source:
        assert image[int(y_img), int(x)].min() < 240
        y = 403 - y_img
        a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        d = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        l1 = ((b[:, 0] - x) * (c[:, 1] - y) - (b[:, 1] - y) * (c[:, 0] - x)) / d
        l2 = ((c[:, 0] - x) * (a[:, 1] - y) - (c[:, 1] - y) * (a[:, 0] - x)) / d
        assert ((l1 >= 0) & (l2 >= 0) & (1 - l1 - l2 >= 0)).any(), (x, y_img)
    out = tmp_path / "arm.png"
    run_cli("warp", img, "--handles", REPO / "data" / "handles" / "ginger-raise-arm.json", "-o", out)
    warped = read_image(out)
    assert warped.shape == image.shape
    # the raised hand is now dough where the background was
    (hx, hy) = h.target[list(GINGER_JOINTS).index("right_hand")]
    assert image[int(hy), int(hx)].min() > 240 and warped[int(hy), int(hx)].min() < 240
    # both Fig. 1 sets in all three methods (as config/exercise.yaml runs them): every joint's
    # target shows the figure's dough, and each set moves some joint off it onto background
    for name in ("ginger-raise-arm", "ginger-bend-leg"):
        h = read_handles(REPO / "data" / "handles" / f"{name}.json")
        moved = np.flatnonzero(np.hypot(*(h.target - h.source).T) > 5)
        assert moved.size and any(image[int(y), int(x)].min() > 240 for x, y in h.target[moved]), name
        for method in ("affine", "similarity", "rigid"):
            warped = warp_image(image, h.source, h.target, method=method, grid=2)
            for x, y in h.target:
                assert warped[int(round(y)), int(round(x))].min() < 240, (name, method, x, y)


def test_remap_rejects_bad_images(handles16):
    p, q = handles16
    bmap = ImageWarper((20, 20), p[:3], method="rigid").map(q[:3])
    with pytest.raises(ValueError, match="uint8, uint16 or float32"):
        remap(np.zeros((20, 20), np.int64), bmap)
    with pytest.raises(ValueError, match="C in 1, 3, 4"):
        remap(np.zeros((20, 20, 2), np.uint8), bmap)


@pytest.mark.parametrize("grid", [1, 5])
@pytest.mark.parametrize("border, s", [("replicate", 0.6), ("reflect", 0.6), ("reflect101", 0.6),
                                       ("replicate", 0.2), ("reflect", 0.2)])
def test_border_modes_reach_every_pixel_with_the_exact_inverse(image, handles16, border, s, grid):
    """An exact similarity that shrinks the image leaves a frame whose source lies far
    outside it: with a border mode every pixel of it reads the border as cv2.warpAffine
    does (1 grey level: warpAffine rounds positions to 1/32 px, remap interpolates in
    float), whatever the grid step."""
    p, _ = handles16
    th = 0.35
    M = s * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    b = np.array([60.0, 40.0])
    h, w = image.shape[:2]
    flag = {"replicate": cv2.BORDER_REPLICATE, "reflect": cv2.BORDER_REFLECT, "reflect101": cv2.BORDER_REFLECT_101}
    ref = cv2.warpAffine(image, np.hstack([M, b[:, None]]), (w, h), flags=cv2.INTER_LINEAR, borderMode=flag[border])
    out = warp_image(image, p, p @ M.T + b, method="similarity", grid=grid, border=border, fill="black")
    assert np.abs(out.astype(int) - ref.astype(int)).max() <= 1
    # with the warper's own margin of one cell the frame is mostly fill: what the widening is for
    narrow = ImageWarper((h, w), p, method="similarity", grid=grid).map(p @ M.T + b)
    assert narrow.covered.mean() < 0.9
    # the interactive path covers the frame too, update after update (it used to reach only
    # its margin of one cell): the pixels of the covering map, and of cv2.warpAffine
    warper = ImageWarper((h, w), p, method="similarity", grid=grid)
    want = remap(image, covering_map(warper, p @ M.T + b), border=border, fill="black")
    for _ in range(2):
        got = warper.warp(image, p @ M.T + b, border=border, fill="black")
        np.testing.assert_array_equal(got, want)
        assert np.abs(got.astype(int) - ref.astype(int)).max() <= 1
    with pytest.raises(ValueError, match="margin must be an integer >= 1"):
        ImageWarper((h, w), p, margin=0)


def test_a_grey_fill_is_opaque_on_an_image_with_alpha():
    from mlspipe.warp import parse_fill

    assert parse_fill("128", 4) == (128.0, 128.0, 128.0, 255.0)
    assert parse_fill(0, 4) == (0.0, 0.0, 0.0, 255.0)  # black, not transparent
    assert parse_fill("128", 3) == (128.0,) * 3 and parse_fill("transparent", 4) is None


def test_a_one_pixel_side_warps_with_a_coarse_swap_grid():
    img = np.tile(np.arange(0, 250, 25, dtype=np.uint8)[None, :, None], (1, 1, 3))  # 1 x 10
    p = np.array([[2.0, 0.0], [8.0, 0.5], [5.0, 3.0]])
    q = p + [0.5, 0.0]
    fine = warp_image(img, p, q, method="rigid", inverse="swap")
    coarse = warp_image(img, p, q, method="rigid", inverse="swap", grid=3)
    assert coarse.shape == img.shape
    assert np.abs(coarse.astype(int) - fine.astype(int)).max() <= 2  # a translation: bilinear between nodes


def test_16_bit_images_are_not_written_to_8_bit_formats(tmp_path, files):
    img, h = files
    wide = tmp_path / "in16.png"
    write_image(wide, (read_image(img).astype(np.uint16) * 257))
    for ext in (".jpg", ".bmp", ".webp"):
        with pytest.raises(ValueError, match="holds 8 bits per channel"):
            write_image(tmp_path / f"x{ext}", np.zeros((4, 4, 3), np.uint16))
        out = tmp_path / f"w16{ext}"
        proc = run_cli("warp", wide, "--handles", h, "-o", out, check=False)
        assert proc.returncode == 1 and f"{out}: {ext} holds 8 bits" in proc.stderr.strip().splitlines()[-1]
        assert not out.exists()
    run_cli("warp", wide, "--handles", h, "-o", tmp_path / "w16.tif")
    assert read_image(tmp_path / "w16.tif").dtype == np.uint16


def test_image_size_errors_name_the_image(tmp_path, files):
    _, h = files
    wide = tmp_path / "wide.png"
    write_image(wide, np.zeros((4, 33000), np.uint8))
    proc = run_cli("warp", wide, "--handles", h, "-o", tmp_path / "o.png", check=False)
    last = proc.stderr.strip().splitlines()[-1]
    assert proc.returncode == 1 and last.startswith(f"mlspipe warp: error: {wide}: ") and "32767" in last


#: EXIF orientation -> how the stored pixels are turned to be shown (array rows, columns)
_EXIF_TURNS = {1: lambda a: a, 2: lambda a: a[:, ::-1], 3: lambda a: a[::-1, ::-1], 4: lambda a: a[::-1],
               5: lambda a: a.transpose(1, 0, 2), 6: lambda a: np.rot90(a, -1),
               7: lambda a: a[::-1, ::-1].transpose(1, 0, 2), 8: lambda a: np.rot90(a, 1)}


def test_jpeg_exif_orientation_is_applied(tmp_path):
    """Handles are picked on the image as viewers show it: a sideways-stored phone JPEG
    (orientation 6) is read upright, like cv2.imread's default and PIL's exif_transpose."""
    Image = pytest.importorskip("PIL.Image")
    ImageOps = pytest.importorskip("PIL.ImageOps")
    rng = np.random.default_rng(3)
    stored = cv2.resize(rng.uniform(0, 255, (8, 20, 3)).astype(np.uint8), (100, 40))
    stored[:10, :30] = (255, 0, 0)  # a corner that shows where the top left went
    ref = None
    for orientation in range(1, 9):
        path = tmp_path / f"o{orientation}.jpg"
        im = Image.fromarray(stored)
        exif = im.getexif()
        exif[0x0112] = orientation
        im.save(path, exif=exif.tobytes(), quality=95)
        got = read_image(path)
        if ref is None:
            ref = got  # the decoded stored pixels (orientation 1)
        np.testing.assert_array_equal(got, _EXIF_TURNS[orientation](ref))
        shown = np.asarray(ImageOps.exif_transpose(Image.open(path)).convert("RGB"))
        assert np.abs(got.astype(int) - shown.astype(int)).max() <= 2


def _png_with_exif(png: bytes, orientation: int) -> bytes:
    """A PNG file with an eXIf chunk holding only this orientation, after its IHDR chunk."""
    import struct
    import zlib

    tiff = b"II*\x00" + struct.pack("<IH", 8, 1) + struct.pack("<HHII", 0x0112, 3, 1, orientation) + b"\0" * 4
    chunk = struct.pack(">I", len(tiff)) + b"eXIf" + tiff + struct.pack(">I", zlib.crc32(b"eXIf" + tiff))
    return png[:33] + chunk + png[33:]  # 8-byte signature, 25-byte IHDR


def test_exif_orientation_is_applied_with_alpha(tmp_path):
    """OpenCV keeps alpha only by ignoring the orientation (IMREAD_UNCHANGED): read_image
    turns RGBA PNG and WebP images itself, 8- and 16-bit, and leaves TIFFs, which OpenCV's
    decoder turns already, alone. Checked against the stored pixels turned by the test's
    own table, which the JPEG test checks against OpenCV and Pillow."""
    Image = pytest.importorskip("PIL.Image")
    rng = np.random.default_rng(4)
    rgba = cv2.resize(rng.uniform(0, 255, (8, 20, 4)).astype(np.uint8), (100, 40))
    rgba[:10, :30] = (255, 0, 0, 255)  # the top left corner, opaque
    rgba[-10:, -30:, 3] = 0  # the bottom right corner, transparent
    deep = rgba.astype(np.uint16) * 257 + 3  # 16-bit, not a multiple of 257
    for orientation in range(1, 9):
        for kind in ("png", "webp", "png16", "tif"):
            path = tmp_path / f"o{orientation}_{kind}.{'png' if kind == 'png16' else kind}"
            if kind == "png16":
                ok, buf = cv2.imencode(".png", cv2.cvtColor(deep, cv2.COLOR_RGBA2BGRA))
                assert ok
                path.write_bytes(_png_with_exif(buf.tobytes(), orientation))
                want = _EXIF_TURNS[orientation](deep)
            else:
                im = Image.fromarray(rgba, "RGBA")
                exif = im.getexif()
                exif[0x0112] = orientation
                im.save(path, exif=exif.tobytes(), **({"lossless": True, "exact": True} if kind == "webp" else {}))
                want = _EXIF_TURNS[orientation](rgba)
            got = read_image(path)
            assert got.shape == want.shape and got.dtype == want.dtype, (kind, orientation)
            if kind == "tif":
                # OpenCV returns a TIFF's unassociated-alpha colours premultiplied: alpha only
                np.testing.assert_array_equal(got[..., 3], want[..., 3], err_msg=f"{kind} {orientation}")
            else:
                np.testing.assert_array_equal(got, want, err_msg=f"{kind} {orientation}")


def test_grey_panels_share_the_8_bit_range():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mlspipe.render import _show_image

    fig, ax = plt.subplots()
    _show_image(ax, np.full((8, 8), 140, np.uint8))
    norm = ax.images[0].norm
    assert (norm.vmin, norm.vmax) == (0, 255)  # not this panel's own min..max
    plt.close(fig)


def test_fill_scales_to_the_image_range(handles16):
    p, q = handles16
    warper = ImageWarper((64, 64), p[:4] / 4, method="rigid")
    q = p[:4] / 4 + [20.0, 0.0]
    for dtype, white in ((np.uint16, 65535), (np.float32, 1.0)):
        img = np.full((64, 64, 3), white / 2, dtype)
        out = warper.warp(img, q, fill="white")
        assert out.dtype == dtype and np.isclose(out[32, 0], white).all()


def test_precompute_or_not_gives_the_same_map(handles16):
    p, q = handles16
    for method in ("affine", "rigid"):
        a = ImageWarper((100, 120), p, method=method, grid=3, precompute=True)
        b = ImageWarper((100, 120), p, method=method, grid=3, precompute=False)
        assert a.precomputed and not b.precomputed
        ma, mb = a.map(q), b.map(q)
        np.testing.assert_allclose(ma.map_x, mb.map_x, atol=1e-3)
        assert np.array_equal(ma.count, mb.count) or (ma.count != mb.count).mean() < 1e-3


@pytest.mark.parametrize("inverse", ["exact", "swap"])
def test_output_pixel_at_a_target_shows_its_source(rng, inverse):
    """Integer handles, grid 1: the backward map sends each target pixel to its source handle."""
    p = rng.integers(20, 100, (6, 2)).astype(float)
    q = p + rng.integers(-6, 7, p.shape)
    bmap = ImageWarper((120, 120), p, method="rigid", inverse=inverse).map(q)
    qi = q.astype(int)
    got = np.stack([bmap.map_x[qi[:, 1], qi[:, 0]], bmap.map_y[qi[:, 1], qi[:, 0]]], 1)
    np.testing.assert_allclose(got, p, atol=1e-4)  # float32 maps
