"""Generated curves and grid helpers."""

from __future__ import annotations

import numpy as np
import pytest

from mlspipe import datasets
from mlspipe.grid import grid_axes, zero_level_set


@pytest.mark.parametrize("shape", sorted(datasets.CURVES))
def test_generators_are_seeded_and_unit(shape):
    a = datasets.make_curve(shape, noise=0.01, outliers=0.05, seed=7)
    b = datasets.make_curve(shape, noise=0.01, outliers=0.05, seed=7)
    c = datasets.make_curve(shape, noise=0.01, outliers=0.05, seed=8)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    assert np.allclose(np.linalg.norm(a[1], axis=1), 1)
    assert np.abs(a[0]).max() < 1.3


@pytest.mark.parametrize("shape", ["ellipse", "square", "star"])
def test_closed_curves_have_outward_normals(shape):
    pts, nrm = datasets.make_curve(shape)
    # outward: for these star-shaped curves around the origin, n . p > 0
    assert np.all(np.einsum("ij,ij->i", pts, nrm) > 0)


def test_square_samples_lie_on_the_square():
    pts, nrm = datasets.square(n=100, half=0.5)
    assert np.allclose(np.abs(pts).max(axis=1), 0.5)
    assert np.allclose(np.abs(nrm).max(axis=1), 1)            # axis-aligned edge normals


def test_outlier_fraction():
    clean, _ = datasets.ellipse(200, seed=3)
    noisy, _ = datasets.ellipse(200, outliers=0.05, seed=3)
    assert np.count_nonzero(np.any(clean != noisy, axis=1)) == 10


def test_grid_axes_square_cells_and_margin():
    pts = np.array([[0.0, 0.0], [2.0, 1.0]])
    x, y = grid_axes(pts, resolution=101, margin=0.1)
    assert x.size == 101
    assert np.allclose(np.diff(x), np.diff(x)[0]) and np.allclose(np.diff(y), np.diff(x)[0])
    assert x[0] == pytest.approx(-0.2) and x[-1] == pytest.approx(2.2)
    assert y[0] <= -0.2 + 1e-9 and y[-1] >= 1.2 - 1e-9
    with pytest.raises(ValueError, match="resolution"):
        grid_axes(pts, resolution=1)


def test_zero_level_set_of_a_circle():
    x = np.linspace(-1, 1, 201)
    X, Y = np.meshgrid(x, x)
    f = np.hypot(X, Y) - 0.5
    (line,) = zero_level_set(x, x, f)
    assert np.allclose(np.hypot(line[:, 0], line[:, 1]), 0.5, atol=1e-3)
    defined = X > 0
    halves = zero_level_set(x, x, f, defined)
    assert all(np.all(h[:, 0] >= -1e-12) for h in halves)
