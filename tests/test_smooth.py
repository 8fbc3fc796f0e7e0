"""IMLS projection and mesh smoothing: geometry checks, the kernel against a brute-force
loop, isolated vertices, object round trips and the ``mlspipe smooth`` command."""

from __future__ import annotations

import json
import numpy as np
import pytest

from mlspipe.io import read_mesh, write_mesh
from mlspipe.meshes import (add_noise, as_arrays, make_primitive, mean_edge_length, mesh_scale, noisy_primitive,
                            smooth, smooth_arrays, vertex_normals)
from mlspipe.mls import IMLSSurface

from conftest import run_cli
from test_imls import brute_force_imls


#: The projection's local lists are float32 offsets in units of sigma and its IMLS sums are
#: single precision (mlspipe/kernels/imls.py, _imls_sums; the APSS sums are double): near
#: the surface its positions agree with the double-precision brute-force loop to about 1e-7
#: sigma (at most 4e-7 sigma in these tests, 5e-7 on the bunny benchmark); the tests allow
#: 1e-6 sigma. Far from the surface see test_one_step_from_far_off_the_surface_....
F32_ATOL = 1e-6


def brute_force_projection(points, normals, x, *, sigma, cutoff, iterations):
    """The exercise's projection x <- x - f grad f, one query at a time, with f and grad f
    from the brute-force loop of test_imls (mls-math.md §1); stops where f is undefined."""
    x = np.array(x, dtype=np.float64)
    for _ in range(iterations):
        f, grad, defined = brute_force_imls(x[None], points, normals, sigma, cutoff)
        if not defined[0]:
            break
        x = x - f[0] * grad[0]
    return x


def unit_sphere_points(rng, n):
    p = rng.standard_normal((n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def test_projection_equals_brute_force_loop(rng):
    p = unit_sphere_points(rng, 600)
    n = p + 0.1 * rng.standard_normal(p.shape)  # noisy, non-unit normals: renormalised by IMLSSurface
    p = p + 0.02 * rng.standard_normal(p.shape)
    q = p[:80] * rng.uniform(0.9, 1.1, size=(80, 1)) + 0.03 * rng.standard_normal((80, 3))
    surf = IMLSSurface(p, n, sigma=0.2, cutoff=3.0)
    nu = surf.normals
    for iterations in (1, 4):
        # small margin and cells: many queries are searched again, which must not change anything
        for margin, cell in ((None, None), (0.01, 0.05)):
            got = surf.project(q, iterations=iterations, margin=margin, cell=cell)
            want = np.array([brute_force_projection(p, nu, x, sigma=0.2, cutoff=3.0, iterations=iterations)
                             for x in q])
            np.testing.assert_allclose(got.positions, want, rtol=0, atol=F32_ATOL * 0.2)
            assert got.defined.all()
            assert (got.iterations == iterations).all()
    # both ways of following a query that left its margin were taken above: a new local list
    # from its block's candidates, and a new search where those no longer cover it
    res = surf.project(q, iterations=3, margin=0.005, cell=0.05)
    assert res.researched > 0 and res.relisted > 0


def test_projection_is_invariant_to_scale_and_origin(rng):
    """The single-precision sums use offsets in units of sigma from the query: scaled data
    (down to 1e-30, up to 1e30) and data far from the origin project to the scaled and
    moved result, to the same 1e-6 sigma."""
    from mlspipe.mls import APSSSurface

    p = unit_sphere_points(rng, 400)
    n = p + 0.2 * rng.standard_normal(p.shape)
    q = 1.05 * p[:50]
    for cls in (IMLSSurface, APSSSurface):
        ref = cls(p, n, sigma=0.2).project(q, iterations=3).positions
        for scale, origin in ((1e-30, 0.0), (1e30, 0.0), (1.0, 1e6), (1e-3, -1e5)):
            got = cls(scale * p + origin, n, sigma=0.2 * scale).project(scale * q + origin, iterations=3).positions
            np.testing.assert_allclose((got - origin) / scale, ref, rtol=0, atol=F32_ATOL * 0.2)
    with pytest.raises(ValueError, match="sigma must be in"):
        IMLSSurface(p, n, sigma=1e-160).project(q)


def test_one_step_from_far_off_the_surface_is_within_its_stated_error(rng):
    """The IMLS sums are single precision; far from the surface every g = n.t is close to
    f, and the gradient's sum w (g - f) t cancels unless the sums are centred (on the first
    sample's g): one step from 2.5 sigma off within 2e-6 sigma (measured 8e-7; 7.7e-6 before
    the centring), from 5 sigma off at cutoff 6 within 5e-5 sigma (measured 1.8e-5; 5e-5)."""
    p = unit_sphere_points(rng, 600)
    n = p + 0.1 * rng.standard_normal(p.shape)
    for sigma, cutoff, off, tol in ((0.1, 3.0, 2.5, 2e-6), (0.05, 6.0, 5.0, 5e-5)):
        surf = IMLSSurface(p, n, sigma=sigma, cutoff=cutoff)
        q = (1.0 + off * sigma) * unit_sphere_points(rng, 40)
        got = surf.project(q, iterations=1)
        want = np.array([brute_force_projection(p, surf.normals, x, sigma=sigma, cutoff=cutoff, iterations=1)
                         for x in q])
        assert got.defined.mean() > 0.8  # the others stay put, as in the brute force
        np.testing.assert_allclose(got.positions, want, rtol=0, atol=tol * sigma)
    with pytest.raises(ValueError, match="margin must be at most"):
        IMLSSurface(p, n, sigma=0.1).project(p[:3], margin=200.0)


def test_kernel_exp_is_accurate_over_its_range():
    """The projection's branch-free exp (a degree-9 polynomial and six squarings) against
    numpy's, for every exponent up to 36 (cutoff 6): in double precision (the APSS sums)
    relative error below 1e-12; in single precision (the IMLS sums) below 1e-5, and 6e-6
    up to 9 (cutoff 3)."""
    import numba

    from mlspipe.kernels.imls import _EXP32, _EXP64, EXPNEG_MAX_CUTOFF, _expneg

    @numba.njit(fastmath=True)
    def evaluate(y, e):
        out = np.empty_like(y)
        for i in range(y.size):
            out[i] = _expneg(y[i], e)
        return out

    y = np.r_[np.linspace(0.0, EXPNEG_MAX_CUTOFF**2, 1_000_001), 1e-300, 0.5 ** 60]
    rel = np.abs(evaluate(y, _EXP64) / np.exp(-y) - 1.0)
    assert rel.max() < 1e-12  # measured 1.5e-13
    y32 = y.astype(np.float32)
    got = evaluate(y32, _EXP32)
    assert got.dtype == np.float32
    rel = np.abs(got / np.exp(-y32.astype(np.float64)) - 1.0)
    assert rel.max() < 1e-5  # measured 9.5e-6
    assert rel[y32 <= 9.0].max() < 6e-6  # measured 5.2e-6


@pytest.mark.parametrize("cutoff", [1.5, 5.0, 6.0])
def test_projection_equals_brute_force_at_other_cutoffs(rng, cutoff):
    """Cutoffs beyond 4 sigma used to clamp the kernel's exp at exp(-16) (errors of 4e-7 at
    cutoff 4.5); up to 6 they are exact now, and beyond that the projection refuses."""
    p = unit_sphere_points(rng, 500)
    n = p + 0.2 * rng.standard_normal(p.shape)
    q = 1.05 * unit_sphere_points(rng, 40)
    surf = IMLSSurface(p, n, sigma=0.1, cutoff=cutoff)
    got = surf.project(q, iterations=2)
    want = np.array([brute_force_projection(p, surf.normals, x, sigma=0.1, cutoff=cutoff, iterations=2) for x in q])
    np.testing.assert_allclose(got.positions, want, rtol=0, atol=F32_ATOL * 0.1)
    with pytest.raises(ValueError, match="cutoff"):
        IMLSSurface(p, n, sigma=0.1, cutoff=6.5).project(q)


def test_cell_kernel_shared_lists_and_shells_change_nothing(rng):
    """Cells sharing one candidate list, each keeping only the shells of candidates that can
    reach its queries, give the same steps as the full list: for any point given as the
    cells' centres (the pruning rests only on the triangle inequality)."""
    from mlspipe.kernels.imls import imls_project_cells

    p = unit_sphere_points(rng, 500)
    n = p + 0.1 * rng.standard_normal(p.shape)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    q = p[:60] * rng.uniform(0.9, 1.1, size=(60, 1))
    order = rng.permutation(60)
    cell_ptr = np.array([0, 7, 8, 30, 31, 60])  # 5 cells, two of one query
    everything = np.arange(500)
    want = np.array([brute_force_projection(p, n, x, sigma=0.3, cutoff=3.0, iterations=3) for x in q])
    kw = dict(sigma=0.3, cutoff=3.0, margin=0.15, iterations=3)  # reach 1.05: about a third of the samples
    full, full_done, full_status = imls_project_cells(q, p, n, order, cell_ptr, np.array([0, 500]), everything,
                                                      groups=np.zeros(5, np.int64), **kw)
    ok = full_status == 0
    assert ok.mean() > 0.8
    np.testing.assert_allclose(full[ok], want[ok], rtol=0, atol=F32_ATOL * 0.3)
    for centres in (q[order[cell_ptr[:-1]]], rng.uniform(-2, 2, (5, 3)), np.zeros((5, 3))):
        for shells in (1, 3, 16):
            got, done, status = imls_project_cells(q, p, n, order, cell_ptr, np.array([0, 500]), everything,
                                                   groups=np.zeros(5, np.int64), centres=centres, shells=shells, **kw)
            # the same samples, in another order (by shell): single-precision sums differ by rounding
            np.testing.assert_allclose(got, full, rtol=0, atol=F32_ATOL * 0.3)
            assert (done == full_done).all() and (status == full_status).all()
    with pytest.raises(ValueError, match="groups"):
        imls_project_cells(q, p, n, order, cell_ptr, np.array([0, 500]), everything, groups=np.ones(5, np.int64),
                           **kw)


def test_cell_kernel_makes_new_lists_only_where_its_lists_cover_them(rng):
    """A query that leaves its margin gets a new local list inside the kernel only where the
    caller says (``list_centres``, ``list_radius``) that its candidate list holds every sample
    that near; with a list of just the samples within reach of the starting points it stops
    with status 2 instead. (Review found the cell's shells used for that without the check;
    queries finished with wrong positions then, and this test failed.)"""
    from mlspipe.kernels.imls import imls_project_cells

    p = rng.uniform(-2.0, 2.0, (3000, 3))
    n = 0.3 * rng.standard_normal((3000, 3)) + np.array([0.0, 0.0, 1.0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    q = rng.uniform(-0.6, 0.6, (30, 3))
    kw = dict(sigma=0.3, cutoff=3.0, margin=0.01, iterations=4, centres=np.zeros((1, 3)))
    reach = 0.9 + 0.01
    want = np.array([brute_force_projection(p, n, x, sigma=0.3, cutoff=3.0, iterations=4) for x in q])
    order, cell_ptr = np.arange(30), np.array([0, 30])
    near = np.flatnonzero((np.linalg.norm(p[None] - q[:, None], axis=2) < reach).any(axis=0))
    radius = 2.0
    ball = np.flatnonzero(np.linalg.norm(p, axis=1) <= radius)
    for cand, lists in ((near, {}), (ball, dict(list_centres=np.zeros((1, 3)), list_radius=radius))):
        relisted = np.zeros(30, np.int64)
        got, done, status = imls_project_cells(q, p, n, order, cell_ptr, np.array([0, cand.size]), cand,
                                               relisted=relisted, **kw, **lists)
        ok = status == 0
        np.testing.assert_allclose(got[ok], want[ok], rtol=0, atol=F32_ATOL * 0.3)
        if lists:
            assert ok.all() and (relisted > 0).sum() > 10  # most queries move farther than the margin
        else:
            assert (status == 2).sum() > 10 and not relisted.any()


def _brute_force_blocks(points, size, group):
    """Reference grouping: every point's cell and block from floor((p - lo) / size), in Python."""
    lo = points.min(axis=0)
    cells = {}
    for i, x in enumerate(points):
        ijk = tuple(int(v) for v in np.floor((x - lo) / size))
        cells.setdefault(ijk, []).append(i)
    # blocks in row-major order of their coordinates, cells by their offset in the block
    keyed = sorted(cells, key=lambda c: (tuple(v // group for v in c), tuple(v % group for v in c)))
    return lo, keyed, cells


@pytest.mark.parametrize("case", ["surface", "outlier", "plane"])
def test_block_cells_equal_a_brute_force_grouping(rng, case):
    """The projection's query cells (numba keys and a counting sort; with a far outlier the
    occupied blocks are numbered instead of the bounding box's): the same cells, members,
    centres and blocks as the grouping written out in Python."""
    from mlspipe.kernels.cellgrid import block_cells

    points = unit_sphere_points(rng, 3000)
    if case == "outlier":  # 1e14 cells along x: far too many for a dense table
        points[17] = [1e13, -3.0, 2.0]
    if case == "plane":
        points = points[:, :2]
    size, group = 0.1, 2
    order, cell_ptr, centres, group_ptr, group_centres = block_cells(points, size, group)
    lo, keyed, cells = _brute_force_blocks(points, size, group)
    assert sorted(order.tolist()) == list(range(len(points)))
    assert len(cell_ptr) - 1 == len(keyed)
    for c, ijk in enumerate(keyed):
        assert sorted(order[cell_ptr[c]:cell_ptr[c + 1]].tolist()) == cells[ijk]
        np.testing.assert_allclose(centres[c], lo + (np.array(ijk) + 0.5) * size, rtol=1e-15, atol=0)
    blocks = [tuple(v // group for v in ijk) for ijk in keyed]
    starts = [c for c in range(len(keyed)) if c == 0 or blocks[c] != blocks[c - 1]]
    assert group_ptr.tolist() == starts + [len(keyed)]
    for b, c in enumerate(starts):
        np.testing.assert_allclose(group_centres[b], lo + (np.array(blocks[c]) + 0.5) * size * group, rtol=1e-15)
    with pytest.raises(ValueError, match="power of two"):
        block_cells(points, size, 3)


def test_projection_agrees_with_field_evaluation(rng):
    p = unit_sphere_points(rng, 400)
    surf = IMLSSurface(p, p, sigma=0.25)
    q = 1.07 * unit_sphere_points(rng, 50)
    res = surf(q)
    step = q - res.value[:, None] * res.gradient  # the field's evaluation is double precision
    np.testing.assert_allclose(surf.project(q, iterations=1).positions, step, atol=F32_ATOL * 0.25)


def test_noisy_sphere_projects_onto_its_radius(rng):
    # unit sphere, 2,000 samples with exact normals and radial noise of 0.01
    p = unit_sphere_points(rng, 2000)
    noisy = p * (1 + 0.01 * rng.standard_normal((len(p), 1)))
    surf = IMLSSurface(noisy, p, sigma=0.1)
    start = 1.05 * p[:500]  # 0.05 outside the sphere
    out = surf.project(start, iterations=8).positions
    r = np.linalg.norm(out, axis=1)
    # constant-fit IMLS on a sphere sits about sigma^2 / (2R) = 0.005 outside it;
    # the noise averages out to well below its 0.01 level
    assert abs(np.median(r) - 1.0) < 0.008
    assert np.abs(r - 1.0).max() < 0.02
    assert np.abs(r - 1.0).mean() < 0.2 * 0.05  # from 0.05 off to within a fifth of that


def test_plane_is_a_fixed_point(rng):
    xy = rng.uniform(-1, 1, size=(3000, 2))
    p = np.c_[xy, np.zeros(len(xy))]
    n = np.tile([0.0, 0.0, 1.0], (len(p), 1))
    surf = IMLSSurface(p, n, sigma=0.08)
    out = surf.project(p, iterations=5)
    np.testing.assert_allclose(out.positions, p, atol=F32_ATOL * 0.08)
    np.testing.assert_array_equal(out.positions[:, 2], 0.0)  # f is exactly 0 on the plane
    # points off the plane go straight onto it in one step (along the normal up to the
    # single-precision rounding of the gradient's tangential part)
    q = p[:100] + np.c_[np.zeros((100, 2)), rng.uniform(-0.05, 0.05, 100)]
    np.testing.assert_allclose(surf.project(q, iterations=1).positions, p[:100], atol=F32_ATOL * 0.08)


def test_isolated_vertices_stay_put(rng):
    p = unit_sphere_points(rng, 500)
    surf = IMLSSurface(p, p, sigma=0.1)
    far = np.array([[5.0, 0.0, 0.0], [0.0, -4.0, 2.0]])
    q = np.vstack([1.05 * p[:10], far])
    res = surf.project(q, iterations=4)
    np.testing.assert_array_equal(res.positions[-2:], far)
    assert res.defined.tolist() == [True] * 10 + [False, False]
    assert np.isfinite(res.positions).all()


def test_isolated_mesh_vertex_is_not_moved():
    sphere = make_primitive("sphere", resolution=16)
    v = np.vstack([add_noise(sphere.vertices, 0.01, seed=3), [[3.0, 3.0, 3.0]]])  # unreferenced vertex
    res = smooth_arrays(v, sphere.faces, sigma=0.3, iterations=3)
    np.testing.assert_array_equal(res.vertices[-1], v[-1])
    assert res.info["without_normal"] == 1
    assert np.isfinite(res.vertices).all() and np.isfinite(res.normals).all()
    np.testing.assert_array_equal(res.normals[-1], 0.0)  # no normal, not a made-up one


@pytest.mark.parametrize("method", ["imls", "rimls"])
def test_a_vertex_without_a_stored_normal_takes_its_face_normal(tmp_path, method):
    """A zero row in the file's normals is no normal there: the vertex takes its face normal
    (the rest of f still from the file), and an unreferenced vertex is written back with a
    zero normal, which reads back as none."""
    sphere = make_primitive("sphere", resolution=16)
    v = np.vstack([add_noise(sphere.vertices, 0.01, seed=3), [[3.0, 3.0, 3.0]]])
    f = sphere.faces
    face_n, _ = vertex_normals(v, f)
    stored = np.vstack([sphere.normals * 2.0, [[0.0, 0.0, 0.0]]])
    stored[5] = 0.0
    filled = stored / np.maximum(np.linalg.norm(stored, axis=1), 1e-300)[:, None]
    filled[5] = face_n[5]
    kw = dict(sigma=0.3, iterations=2, method=method)
    got = smooth_arrays(v, f, stored, **kw)
    want = smooth_arrays(v, f, np.vstack([filled[:-1], [[0.0, 0.0, 0.0]]]), **kw)
    np.testing.assert_allclose(got.vertices, want.vertices, atol=1e-12)  # renormalised in another order
    assert got.info["without_normal"] == 1  # only the unreferenced vertex
    np.testing.assert_array_equal(got.vertices[-1], v[-1])
    with_file = smooth_arrays(v, f, np.vstack([filled[:-1], [[0.0, 0.0, 0.0]]]), normal_mode="faces", **kw)
    assert not np.array_equal(with_file.vertices, got.vertices)  # the file's normals do define f

    src = tmp_path / "in.off"
    write_mesh(src, v, f, stored)
    out = tmp_path / "out.off"
    run_cli("smooth", src, "-o", out, "--sigma", "0.3", "--iterations", "2", "--method", method)
    back = read_mesh(out)
    np.testing.assert_allclose(back.vertices, got.vertices, atol=1e-12)
    np.testing.assert_array_equal(back.normals[-1], 0.0)


def test_a_triangle_soup_is_smoothed_like_its_welded_mesh():
    """Vertices at one position are one surface point for the mesh-based steps: the soup of a
    noisy sphere (each face with its own three vertices) gives the welded mesh's result at
    every corner, where the relaxation used to shrink every triangle to a point."""
    noisy, _ = noisy_primitive("sphere", resolution=20, noise=0.01, seed=1)
    v, f = noisy.vertices, noisy.faces
    soup_v, soup_f = v[f.ravel()], np.arange(3 * len(f)).reshape(-1, 3)
    for kw in ({}, dict(sigma=0.2, iterations=3)):
        mesh = smooth_arrays(v, f, **kw)
        soup = smooth_arrays(soup_v, soup_f, **kw)
        # the same samples in another order: the projection's single-precision sums round differently
        np.testing.assert_allclose(soup.vertices, mesh.vertices[f.ravel()], atol=1e-7)
        np.testing.assert_allclose(soup.normals, mesh.normals[f.ravel()], atol=1e-5)
        assert soup.info["welded"] == len(soup_v) - len(v) and "welded" not in mesh.info
    # with the file's normals each copy keeps its own (split normals at a crease stay split)
    n = np.tile([0.0, 0.0, 1.0], (len(soup_v), 1))
    assert "welded" not in smooth_arrays(soup_v, soup_f, n, sigma=0.2).info
    # an unreferenced vertex on a referenced one's position is not merged: it stays put
    extra = np.vstack([v, v[:1]])
    res = smooth_arrays(extra, f)
    assert "welded" not in res.info
    np.testing.assert_array_equal(res.vertices[-1], v[0])
    np.testing.assert_array_equal(res.normals[-1], 0.0)
    soup_extra = smooth_arrays(np.vstack([soup_v, v[:1]]), soup_f)
    np.testing.assert_array_equal(soup_extra.vertices[-1], v[0])
    np.testing.assert_allclose(soup_extra.vertices[:-1], smooth_arrays(v, f).vertices[f.ravel()], atol=1e-7)


def test_zero_iterations_leave_the_mesh_unchanged_in_every_mode():
    noisy, _ = noisy_primitive("sphere", resolution=16, noise=0.01, seed=2)
    v, f = noisy.vertices, noisy.faces
    for kw in ({}, dict(sigma=0.3, normal_mode="refined"), dict(sigma=0.3)):
        res = smooth_arrays(v, f, iterations=0, **kw)
        np.testing.assert_array_equal(res.vertices, v)
        assert res.info["tangential"] == 0 and res.info["bias_correction"] is False
    # asked for explicitly, the relaxation still runs
    assert not np.array_equal(smooth_arrays(v, f, iterations=0, tangential=2).vertices, v)


def test_default_method_is_the_sphere_fit_only_in_the_automatic_mode():
    from mlspipe.meshes import AUTO_METHOD, default_method

    assert AUTO_METHOD == "apss"
    assert default_method(None, automatic=True) == "apss"
    assert default_method(None, automatic=False) == "imls"
    assert default_method("rimls", automatic=True) == "rimls"


def test_vertex_normals_against_a_loop_and_the_sphere():
    m = make_primitive("sphere", resolution=24)
    n, ok = vertex_normals(m.vertices, m.faces)
    # area-weighted face normals summed per vertex, by a plain loop
    ref = np.zeros_like(m.vertices)
    for a, b, c in m.faces:
        ref[[a, b, c]] += np.cross(m.vertices[b] - m.vertices[a], m.vertices[c] - m.vertices[a])
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert ok.all()
    np.testing.assert_allclose(n, ref, atol=1e-12)
    # on a sphere about the origin they point outwards, within a few degrees at this resolution
    radial = m.vertices / np.linalg.norm(m.vertices, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip((n * radial).sum(axis=1), -1, 1))).max() < 3
    # a vertex of no face, and bad indices
    n2, ok2 = vertex_normals(np.r_[m.vertices, [[5.0, 5, 5]]], m.faces)
    assert not ok2[-1] and (n2[-1] == 0).all() and ok2[:-1].all()
    with pytest.raises(ValueError, match="faces must index"):
        vertex_normals(m.vertices, np.r_[m.faces, [[0, 1, len(m.vertices)]]])


def test_adjacency_holds_each_1_ring_pair_once():
    from mlspipe.meshes import _adjacency

    faces = np.array([[0, 1, 2], [0, 2, 3]])  # the diagonal 0-2 is shared
    ring = np.array([[0, 1, 1, 1], [1, 0, 1, 0], [1, 1, 0, 1], [1, 0, 1, 0]], float)
    np.testing.assert_array_equal(_adjacency(4, faces, itself=False).toarray(), ring)
    np.testing.assert_array_equal(_adjacency(5, faces).toarray()[:4, :4], ring + np.eye(4))
    assert _adjacency(5, faces)[4, 4] == 1  # a vertex of no face: itself only


def test_mean_edge_length_counts_each_edge_once(rng):
    # two triangles of the unit square: four sides of length 1 and the diagonal, once each
    square = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    assert mean_edge_length(square, [[0, 1, 2], [0, 2, 3]]) == pytest.approx((4 + np.sqrt(2)) / 5, rel=1e-15)
    # a random mesh against a loop over a set of edges
    m, _ = noisy_primitive("sphere", resolution=9, noise=0.05, seed=4)
    edges = {tuple(sorted((int(a), int(b)))) for t in m.faces for a, b in zip(t, np.roll(t, -1))}
    ref = np.mean([np.linalg.norm(m.vertices[a] - m.vertices[b]) for a, b in edges])
    assert mean_edge_length(m.vertices, m.faces) == pytest.approx(ref, rel=1e-12)


def test_projection_2d_and_edge_cases(rng):
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    c = np.c_[np.cos(t), np.sin(t)]
    surf = IMLSSurface(c, c, sigma=0.1)
    out = surf.project(1.05 * c[:20], iterations=6).positions
    assert out.shape == (20, 2)
    assert np.abs(np.linalg.norm(out, axis=1) - 1).max() < 0.01
    assert surf.project(np.zeros((0, 2)), iterations=3).positions.shape == (0, 2)
    np.testing.assert_array_equal(surf.project(c[:3] * 2, iterations=0).positions, c[:3] * 2)
    with pytest.raises(ValueError, match="iterations"):
        surf.project(c, iterations=-1)


def test_mesh_scale_is_robust_to_noise():
    sphere = make_primitive("sphere", resolution=30)
    e = mean_edge_length(sphere.vertices, sphere.faces)
    noisy = add_noise(sphere.vertices, 0.015, seed=1)  # about half an edge length per axis
    assert mean_edge_length(noisy, sphere.faces) > 1.4 * e
    assert abs(mesh_scale(noisy, sphere.faces) / e - 1) < 0.1


def test_noisy_sphere_mesh_denoised_by_default():
    (noisy, clean) = noisy_primitive("sphere", resolution=40, noise=0.005, seed=2)
    out, info = smooth((noisy.vertices, noisy.faces), return_info=True)
    r_in = np.abs(np.linalg.norm(noisy.vertices, axis=1) - 1)
    r_out = np.abs(np.linalg.norm(out[0], axis=1) - 1)
    assert info["normals"] == "refined" and info["bias_correction"]
    assert np.sqrt(np.mean(r_out**2)) < 0.35 * np.sqrt(np.mean(r_in**2))
    np.testing.assert_array_equal(out[1], noisy.faces)


def test_tangential_relaxation_unfolds_and_stays_on_the_surface():
    # Projection removes the normal part of the noise only; without relaxation the
    # tangential jitter leaves folded triangles. Measured on this sphere (resolution 40,
    # noise 0.5% of the diagonal): mean face-normal error 17.1 deg without, 1.5 with;
    # 522 faces flipped without, none with; radius RMS 0.00307 without, 0.00323 with.
    from mlspipe.metrics import face_normals, normal_angle_errors

    (noisy, clean) = noisy_primitive("sphere", resolution=40, noise=0.005, seed=2)
    plain = smooth_arrays(noisy.vertices, noisy.faces, tangential=0)
    relaxed = smooth_arrays(noisy.vertices, noisy.faces)
    assert relaxed.info["tangential"] == 4 and plain.info["tangential"] == 0
    err_plain = normal_angle_errors(plain.vertices, clean.vertices, clean.faces).mean()
    err_relaxed = normal_angle_errors(relaxed.vertices, clean.vertices, clean.faces).mean()
    assert err_relaxed < 3.0 and err_relaxed < 0.2 * err_plain
    # no face turned inside out (outward normals of the unit sphere: n . centroid > 0)
    centroids = relaxed.vertices[clean.faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", face_normals(relaxed.vertices, clean.faces), centroids) > 0)
    # and the radius is as good as without relaxation (the surface itself is not smoothed further)
    rms = lambda v: np.sqrt(np.mean((np.linalg.norm(v, axis=1) - 1) ** 2))  # noqa: E731
    assert rms(relaxed.vertices) <= 1.1 * rms(plain.vertices)
    # the result's folded faces are counted: none after relaxation, about those turned
    # against the sphere's own normals without it (the refined normals are ~radial)
    turned = np.einsum("ij,ij->i", face_normals(plain.vertices, clean.faces), plain.vertices[clean.faces].mean(axis=1))
    assert relaxed.info["folded"] == 0
    assert abs(plain.info["folded"] - np.count_nonzero(turned <= 0)) <= 0.05 * np.count_nonzero(turned <= 0)
    with pytest.raises(ValueError, match="tangential"):
        smooth_arrays(noisy.vertices, noisy.faces, tangential=-1)


def _grid_mesh(n=40):
    """A flat n x n grid of the unit square in z = 0, two triangles per cell."""
    xs = np.linspace(0.0, 1.0, n)
    X, Y = np.meshgrid(xs, xs)
    v = np.c_[X.ravel(), Y.ravel(), np.zeros(n * n)]
    a = (np.arange(n - 1)[None, :] + n * np.arange(n - 1)[:, None]).ravel()
    f = np.r_[np.c_[a, a + 1, a + n + 1], np.c_[a, a + n + 1, a + n]]
    return v, f


def test_folded_faces_are_counted_and_warned_about(caplog):
    from mlspipe.meshes import _count_folded

    def turned(x):  # brute force: the faces of this +z grid whose normal does not point up
        a = x[f]
        return np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0])[:, 2] <= 0

    v, f = _grid_mesh(21)  # 800 faces, all facing +z; the warning starts above 4 folded
    up = np.tile([0.0, 0.0, 1.0], (len(v), 1))
    out = v.copy()
    out[[100, 220, 300], 0] += 0.12  # each past its right neighbour (0.05 away): 6 faces turn over
    assert np.count_nonzero(turned(out)) == 6
    info = {}
    with caplog.at_level("WARNING", logger="mlspipe"):
        _count_folded(out, v, f, up, info, warn=True)
    assert info["folded"] == 6 and "6 of 800 faces" in caplog.text
    caplog.clear()
    # not counted: faces without a normal at any corner, and faces of zero area in the input
    nrm = up.copy()
    nrm[f[turned(out)][:2].ravel()] = 0.0  # the first two turned faces lose their corners' normals
    _count_folded(out, v, f, nrm, info, warn=False)
    counted = np.any(nrm[f] != 0, axis=(1, 2))
    assert info["folded"] == np.count_nonzero(turned(out) & counted) == 4
    flat = v.copy()
    flat[f[turned(out)][0], 2] = 0.0
    flat[f[turned(out)][0]] = flat[f[turned(out)][0][0]]  # the input's first turned face collapsed to a point
    a = flat[f]
    degenerate = ~np.any(np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0]) != 0, axis=1)
    _count_folded(out, flat, f, up, info, warn=False)
    assert info["folded"] == np.count_nonzero(turned(out) & ~degenerate) < 6
    # two folds in 800 faces are counted but under the warning's 0.5%
    out = v.copy()
    out[0, :2] = [0.1, 0.1]
    with caplog.at_level("WARNING", logger="mlspipe"):
        _count_folded(out, v, f, up, info, warn=True)
    assert info["folded"] == 2 and not caplog.text


def test_boundary_neighbours():
    from mlspipe.meshes import _boundary_neighbours

    # a quad of two triangles: four boundary vertices, each between two others
    on, pairs, pinned = _boundary_neighbours(4, np.array([[0, 1, 2], [0, 2, 3]]))
    assert on.tolist() == [0, 1, 2, 3] and pinned.size == 0
    assert [sorted(p) for p in pairs.tolist()] == [[1, 3], [0, 2], [1, 3], [0, 2]]
    # two triangles touching at vertex 0 (a bow tie): 0 has four boundary neighbours, pinned
    on, pairs, pinned = _boundary_neighbours(5, np.array([[0, 1, 2], [0, 3, 4]]))
    assert on.tolist() == [1, 2, 3, 4] and pinned.tolist() == [0]
    # a degenerate face (a repeated corner) bounds nothing
    on, pairs, pinned = _boundary_neighbours(4, np.array([[0, 1, 2], [0, 2, 3], [1, 1, 2]]))
    assert on.tolist() == [0, 1, 2, 3] and pinned.size == 0 and not np.any(pairs == on[:, None])
    # three edges along the boundary of a 5 x 5 grid (rows of 5 vertices), both ways
    from mlspipe.meshes import _along_boundary

    v, f = _grid_mesh(5)
    on, pairs, pinned = _boundary_neighbours(len(v), f)
    ends = {int(a): sorted(b.tolist()) for a, b in zip(on, _along_boundary(len(v), on, pairs, 3))}
    assert ends[2] == [5, 9] and ends[0] == [3, 15] and ends[10] == [1, 21] and 12 not in ends
    # a closed surface has no boundary
    sphere = make_primitive("sphere", resolution=10)
    on, pairs, pinned = _boundary_neighbours(len(sphere.vertices), sphere.faces)
    assert on.size == 0 and pinned.size == 0


def test_automatic_mode_keeps_open_boundaries_in_place():
    # The relaxation moved every vertex towards the mean of its 1-ring, which for a boundary
    # vertex lies inside the surface: the automatic mode pulled open boundaries in by
    # 0.63 mean edges (max 0.78) on this grid, and the hemisphere's rim up by 0.77 edges.
    # Boundary vertices now move towards the midpoint of their boundary neighbours, and
    # corners only slide: measured -0.0007 (max 0.014) edges here, 0.062 for the rim.
    v, f = _grid_mesh()
    e = mean_edge_length(v, f)
    rng = np.random.default_rng(3)
    noisy = v + np.c_[np.zeros((len(v), 2)), rng.normal(scale=0.3 * e, size=len(v))]  # along z only
    out = smooth_arrays(noisy, f).vertices
    edge = np.flatnonzero((v[:, 0] == 0) | (v[:, 0] == 1) | (v[:, 1] == 0) | (v[:, 1] == 1))
    inward = np.minimum.reduce([out[edge, 0], 1 - out[edge, 0], out[edge, 1], 1 - out[edge, 1]])
    assert inward.mean() < 0.05 * e and np.abs(inward).max() < 0.15 * e
    assert np.sqrt(np.mean(out[:, 2] ** 2)) < 0.3 * np.sqrt(np.mean(noisy[:, 2] ** 2))  # and it still denoises
    # with noise in every direction no face folds over (z-normals stay positive), also at
    # the boundary, whose vertices' jitter across it is smoothed along the boundary curve
    noisy = v + rng.normal(scale=0.3 * e, size=v.shape)
    out = smooth_arrays(noisy, f).vertices
    fn = np.cross(out[f[:, 1]] - out[f[:, 0]], out[f[:, 2]] - out[f[:, 0]])
    assert np.all(fn[:, 2] > 0)
    # an open hemisphere: its rim stays at the equator (pulled up by 0.76 edges before)
    s = make_primitive("sphere", resolution=40)
    keep = s.vertices[:, 2] > 0.0
    index = np.cumsum(keep) - 1
    hv, hf = s.vertices[keep], index[s.faces[keep[s.faces].all(axis=1)]]
    he = mean_edge_length(hv, hf)
    out = smooth_arrays(hv + np.random.default_rng(6).normal(scale=0.3 * he, size=hv.shape), hf).vertices
    rim = np.flatnonzero(hv[:, 2] < 0.5 * he)
    assert abs(out[rim, 2].mean() - hv[rim, 2].mean()) < 0.1 * he


def test_automatic_mode_at_a_jagged_hole():
    # A round hole cut out of a clean grid has a staircase boundary with "ear" triangles
    # (a boundary vertex in one face only). Moving every boundary vertex towards its
    # boundary neighbours' midpoint alone folded 4 of them (all three corners converge);
    # the fold guard sends such moves back. The old 1-ring rule folded none but widened
    # the hole by 0.36 mean edges. Measured now: no fold, the hole's rim -0.058 edges.
    v, f = _grid_mesh()
    f = f[np.linalg.norm(v[f].mean(axis=1)[:, :2] - 0.5, axis=1) > 4.5 / 39]
    used = np.unique(f)
    v, f = v[used], np.searchsorted(used, f)
    e = mean_edge_length(v, f)
    out = smooth_arrays(v, f).vertices
    normal_z = np.cross(out[f[:, 1]] - out[f[:, 0]], out[f[:, 2]] - out[f[:, 0]])[:, 2]
    assert np.all(normal_z > 0)
    rim = np.flatnonzero(np.linalg.norm(v[:, :2] - 0.5, axis=1) < 6 / 39)
    radial = np.linalg.norm(out[rim, :2] - 0.5, axis=1) - np.linalg.norm(v[rim, :2] - 0.5, axis=1)
    assert abs(radial.mean()) < 0.15 * e


def test_given_sigma_uses_exactly_the_file_normals(rng):
    plane = np.c_[rng.uniform(-1, 1, (400, 2)), np.zeros(400)]
    from scipy.spatial import Delaunay

    faces = Delaunay(plane[:, :2]).simplices
    tilted = np.tile([0.0, 0.3, 4.0], (len(plane), 1))  # non-unit, tilted: must be used as given (renormalised)
    res = smooth_arrays(plane, faces, tilted, sigma=0.2, iterations=1)
    surf = IMLSSurface(plane, tilted, sigma=0.2)
    np.testing.assert_allclose(res.vertices, surf.project(plane, iterations=1).positions, atol=1e-14)
    assert res.info["normals"] == "file"
    # asking for face normals ignores the file's
    res2 = smooth_arrays(plane, faces, tilted, sigma=0.2, iterations=1, normal_mode="faces")
    np.testing.assert_allclose(res2.vertices, plane, atol=1e-12)


def test_open3d_and_pymeshlab_round_trips():
    import open3d as o3d
    import pymeshlab as ml

    noisy, _ = noisy_primitive("sphere", resolution=20, noise=0.005, seed=4)
    want = smooth_arrays(noisy.vertices, noisy.faces, sigma=0.2, iterations=2).vertices

    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(noisy.vertices),
                                  o3d.utility.Vector3iVector(noisy.faces.astype(np.int32)))
    before = np.asarray(m.vertices).copy()
    out = smooth(m, sigma=0.2, iterations=2)
    assert isinstance(out, o3d.geometry.TriangleMesh)
    np.testing.assert_allclose(np.asarray(out.vertices), want, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(out.triangles), noisy.faces)
    np.testing.assert_array_equal(np.asarray(m.vertices), before)  # input untouched

    pm = ml.Mesh(vertex_matrix=noisy.vertices, face_matrix=noisy.faces.astype(np.int32))
    out = smooth(pm, sigma=0.2, iterations=2)
    assert isinstance(out, ml.Mesh)
    np.testing.assert_allclose(out.vertex_matrix(), want, atol=1e-12)
    np.testing.assert_array_equal(out.face_matrix(), noisy.faces)

    arrays = as_arrays((noisy.vertices, noisy.faces))
    out = smooth((arrays.vertices, arrays.faces), sigma=0.2, iterations=2)
    assert isinstance(out, tuple) and len(out) == 2
    np.testing.assert_allclose(out[0], want, atol=1e-12)
    with pytest.raises(TypeError, match="unsupported mesh type"):
        smooth("not a mesh")


def test_mesh_quantities_noise_and_comparison_take_open3d_and_pymeshlab_meshes():
    """Not only smooth: the scale, normals, noise and comparison helpers take the mesh objects
    too (the same numbers as on the arrays), and add_noise returns the same kind."""
    import open3d as o3d
    import pymeshlab as ml

    from mlspipe.compare import compare_meshes

    clean = make_primitive("sphere", resolution=16)
    v, f = clean.vertices, clean.faces
    o3m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f.astype(np.int32)))
    pmm = ml.Mesh(vertex_matrix=v, face_matrix=f.astype(np.int32))
    want_normals, want_valid = vertex_normals(v, f)
    for mesh in (o3m, pmm, (v, f)):
        assert mean_edge_length(mesh) == mean_edge_length(v, f)
        assert mesh_scale(mesh) == mesh_scale(v, f)
        n, valid = vertex_normals(mesh)
        np.testing.assert_array_equal(n, want_normals)
        np.testing.assert_array_equal(valid, want_valid)
    with pytest.raises(ValueError, match="faces: required"):
        mean_edge_length(v)

    want = add_noise(v, 0.01, seed=3)
    o3_noisy = add_noise(o3m, 0.01, seed=3)
    assert isinstance(o3_noisy, o3d.geometry.TriangleMesh)
    np.testing.assert_array_equal(np.asarray(o3_noisy.vertices), want)
    np.testing.assert_array_equal(np.asarray(o3_noisy.triangles), f)
    np.testing.assert_array_equal(np.asarray(o3m.vertices), v)  # input untouched
    for own in (clean, (v, f)):  # the library's own mesh kinds come back as they went in
        back = add_noise(own, 0.01, seed=3)
        assert type(back) is type(own)
        np.testing.assert_array_equal(back[0], want)
        np.testing.assert_array_equal(back[1], f)
    pm_noisy = add_noise(pmm, 0.01, seed=3)
    assert isinstance(pm_noisy, ml.Mesh)
    np.testing.assert_array_equal(pm_noisy.vertex_matrix(), want)
    np.testing.assert_array_equal(pmm.vertex_matrix(), v)
    # an Open3D mesh with vertex normals gets those of the noisy surface, not the clean ones
    o3m.compute_vertex_normals()
    with_normals = add_noise(o3m, 0.01, seed=3)
    np.testing.assert_allclose(np.asarray(with_normals.vertex_normals), vertex_normals(want, f)[0], atol=1e-12)

    rows = compare_meshes(v + 0.0, f, {"noisy": want}, clean=v, filters=())
    rows_o = compare_meshes(o3m, results={"noisy": o3_noisy}, clean=pmm, filters=())
    assert [r["method"] for r in rows_o] == ["input (noisy)", "noisy"]
    for a, b in zip(rows, rows_o):
        assert a == b
    assert rows_o[1]["vertex_rms"] > 0 and rows_o[0]["vertex_rms"] == 0


# --- the command ---------------------------------------------------------------------------

@pytest.fixture
def small_mesh(tmp_path):
    noisy, clean = noisy_primitive("sphere", resolution=16, noise=0.004, seed=5)
    n, _ = vertex_normals(clean.vertices, clean.faces)
    return noisy.vertices, noisy.faces, 3.7 * n  # non-unit normals, like the exercise's NOFF bunny


@pytest.mark.parametrize("ext", [".off", ".ply", ".obj"])
def test_cli_smooth_round_trip(tmp_path, small_mesh, ext):
    v, f, n = small_mesh
    src = tmp_path / f"in{ext}"
    write_mesh(src, v, f, n)
    before = src.read_bytes()
    out = tmp_path / f"out{ext}"
    proc = run_cli("smooth", src, "-o", out, "--sigma", "0.25", "--iterations", "3")
    assert src.read_bytes() == before
    got = read_mesh(out)
    np.testing.assert_array_equal(got.faces, f)
    want = IMLSSurface(v, n, sigma=0.25).project(v, iterations=3).positions  # the file's normals define f
    np.testing.assert_allclose(got.vertices, want, atol=1e-12)
    assert np.isfinite(got.vertices).all()
    assert "0 vertices undefined" in proc.stderr


def test_cli_smooth_format_from_output_extension(tmp_path, small_mesh):
    v, f, n = small_mesh
    src = tmp_path / "in.off"
    write_mesh(src, v, f, n)
    run_cli("smooth", src, "-o", tmp_path / "out.obj", "--sigma-edges", "2", "--iterations", "2",
            "--info", tmp_path / "info.json")
    assert read_mesh(tmp_path / "out.obj").vertices.shape == v.shape
    import json

    info = json.loads((tmp_path / "info.json").read_text())
    assert info["normals"] == "file" and info["iterations"] == 2


def test_cli_smooth_auto_defaults(tmp_path):
    noisy, _ = noisy_primitive("sphere", resolution=20, noise=0.005, seed=6)
    src = tmp_path / "noisy.ply"
    write_mesh(src, noisy.vertices, noisy.faces)
    proc = run_cli("smooth", src, "-o", tmp_path / "out.ply")
    assert "normals refined" in proc.stderr and "2.5 mean edge lengths" in proc.stderr
    assert "projection: cell blocks" in proc.stderr  # progress per chunk


@pytest.mark.parametrize("content, needle", [
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n", "truncated"),
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "out of range"),
    ("NOFF\n3 1 0\n0 0 0 0 nan 0\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n", "non-finite"),
    ("hello\n", "not an OFF file"),
])
def test_cli_smooth_bad_input(tmp_path, content, needle):
    src = tmp_path / "bad.off"
    src.write_text(content)
    out = tmp_path / "out.off"
    proc = run_cli("smooth", src, "-o", out, "--sigma", "0.1", check=False)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert lines[-1].startswith("mlspipe smooth: error: ") and str(src) in lines[-1] and needle in lines[-1]
    assert not out.exists() and not list(tmp_path.glob(".out*"))


@pytest.mark.parametrize("content, args, needle", [
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n", ["smooth", "--sigma", "0.5"], "no vertex has a usable normal"),
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n", ["smooth"], "no vertex has a usable normal"),
    ("OFF\n3 1 0\n1 1 1\n1 1 1\n1 1 1\n3 0 1 2\n", ["smooth", "--sigma-edges", "2"], "all edges have zero length"),
    ("OFF\n3 1 0\n1 1 1\n1 1 1\n1 1 1\n3 0 1 2\n", ["render"], "no face of non-zero area"),
    # a content error whose message starts with a parameter's name still names the file
    ("OFF\n3 1 0\n1 1 1\n1 1 1\n1 1 1\n3 0 1 2\n", ["smooth", "--sigma", "0.5", "--normals", "smoothed"],
     "need an edge length scale"),
])
def test_mesh_content_errors_name_the_file(tmp_path, content, args, needle):
    src = tmp_path / "degenerate.off"
    src.write_text(content)
    out = tmp_path / ("out.png" if args[0] == "render" else "out.off")
    proc = run_cli(args[0], src, "-o", out, *args[1:], check=False)
    last = proc.stderr.strip().splitlines()[-1]
    assert proc.returncode == 1 and last.startswith(f"mlspipe {args[0]}: error: {src}: ") and needle in last
    assert not out.exists()


def test_cli_smooth_usage_errors(tmp_path, small_mesh):
    v, f, _ = small_mesh
    src = tmp_path / "in.ply"
    write_mesh(src, v, f)
    for args, needle in (([src, "-o", tmp_path / "o.ply", "--normals", "file", "--sigma", "0.2"], "no vertex normals"),
                         ([tmp_path / "missing.off", "-o", tmp_path / "o.ply"], "no such file"),
                         ([src, "-o", tmp_path / "o.stl"], "unknown mesh format"),
                         ([src, "-o", tmp_path / "o.ply", "--sigma", "-1"], "sigma")):
        proc = run_cli("smooth", *args, check=False)
        assert proc.returncode == 1, args
        assert needle in proc.stderr.strip().splitlines()[-1]
    assert not list(tmp_path.glob("o.*"))


def test_cli_help_lists_defaults():
    for cmd in ("smooth", "compare", "render", "add-noise", "get-mesh"):
        proc = run_cli(cmd, "--help")
        assert "default" in proc.stdout


@pytest.mark.shared_data
def test_cli_smooth_exercise_bunny(tmp_path, shared_data):
    src = shared_data / "meshes" / "exercise" / "bunny.off"
    out = tmp_path / "bunny_smoothed.off"
    proc = run_cli("smooth", src, "-o", out, "--sigma-edges", "2", "--iterations", "3")
    assert ", 0 faces folded" in proc.stderr and "folded against" not in proc.stderr
    m_in, m_out = read_mesh(src), read_mesh(out)
    np.testing.assert_array_equal(m_out.faces, m_in.faces)
    moved = np.linalg.norm(m_out.vertices - m_in.vertices, axis=1)
    e = mean_edge_length(m_in.vertices, m_in.faces)
    assert 0 < np.median(moved) < 0.5 * e  # smoothed, not blown up by the non-unit normals
    assert out.read_text().startswith("NOFF")


def test_cli_smooth_warns_when_a_clean_scan_folds(tmp_path, shared_data):
    # a clean 12.5k-vertex scan: the automatic (denoising) mode smooths away detail of
    # about sigma and folds 3-4% of the faces there (docs/meshes.md); a smaller sigma does not
    src = shared_data / "meshes" / "scans" / "hound.off"
    info = tmp_path / "info.json"
    proc = run_cli("smooth", src, "-o", tmp_path / "auto.off", "--info", info)
    folded, faces = json.loads(info.read_text())["folded"], len(read_mesh(src).faces)
    assert folded > 0.02 * faces
    assert f"{folded} of {faces} faces" in proc.stderr and "try a smaller sigma" in proc.stderr
    proc = run_cli("smooth", src, "-o", tmp_path / "small.off", "--sigma-edges", "2", "--iterations", "5")
    assert "folded against" not in proc.stderr


def test_bias_correction_measures_the_noise_and_centres_the_sphere():
    # The samples' own offset (s^2 H outside a surface of mean curvature H, for noise s per
    # axis) is added to the IMLS offset by the gain 1 + 2 s^2 / sigma^2, with s estimated from
    # the projection distances. On a unit sphere (19,802 vertices, noise 0.5% of the
    # diagonal = 0.0173 per axis, seeded) the estimate is within 10% of the true s (measured 0.0170 for 0.0173) and the
    # mean radius error stays below a tenth of the IMLS offset sigma^2 / (2R) that the
    # correction removes (measured: gain 1.10, mean radius - 1 = +2e-5; +0.0031 without).
    (noisy, clean) = noisy_primitive("sphere", resolution=100, noise=0.005, seed=1)
    res = smooth_arrays(noisy.vertices, noisy.faces, method="imls")  # the automatic recipe, constant fit
    s = 0.005 * np.sqrt(12.0)  # the bbox diagonal of the unit sphere is 2 sqrt(3)
    sigma = res.info["sigma"]
    assert abs(res.info["noise"] / s - 1) < 0.1
    assert abs(res.info["bias_gain"] - (1 + 2 * res.info["noise"] ** 2 / sigma**2)) < 1e-12
    mean_offset = np.mean(np.linalg.norm(res.vertices, axis=1) - 1)
    assert abs(mean_offset) < 0.1 * sigma**2 / 2
    # without the correction the vertices sit outside by about that offset
    plain = smooth_arrays(noisy.vertices, noisy.faces, bias_correction=False, method="imls")
    assert np.mean(np.linalg.norm(plain.vertices, axis=1) - 1) > 0.5 * sigma**2 / 2
    # the sphere fit of the automatic mode has no such offset, even without the correction
    sphere_fit = smooth_arrays(noisy.vertices, noisy.faces, bias_correction=False)
    assert sphere_fit.info["method"] == "apss"
    assert abs(np.mean(np.linalg.norm(sphere_fit.vertices, axis=1) - 1)) < 0.1 * sigma**2 / 2


def test_open3d_result_has_its_own_triangle_normals():
    # the input's triangle normals describe the input's geometry, not the smoothed one
    o3d = pytest.importorskip("open3d")
    mesh = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=12)
    rng = np.random.default_rng(3)
    mesh.vertices = o3d.utility.Vector3dVector(np.asarray(mesh.vertices) * rng.uniform(0.7, 1.3, (len(mesh.vertices), 1)))
    mesh.compute_triangle_normals()
    out = smooth(mesh, sigma=0.4, iterations=3)
    want = o3d.geometry.TriangleMesh(out)
    want.compute_triangle_normals()
    np.testing.assert_allclose(np.asarray(out.triangle_normals), np.asarray(want.triangle_normals), atol=1e-12)
