"""Issue 4, item 5: in MeshLab-compatible mode our RIMLS projection of the pymeshlab bunny
agrees with PyMeshLab's ``compute_mls_projection_rimls`` (called the working way)."""

from __future__ import annotations

import numpy as np
import pytest

from mlspipe.datasets import pymeshlab_sample_mesh
from mlspipe.io import read_mesh
from mlspipe.metrics import bbox_diagonal
from mlspipe.mls import RIMLSSurface
from mlspipe.reference import meshlab_mls_projection


@pytest.fixture(scope="module")
def bunny():
    mesh = read_mesh(pymeshlab_sample_mesh("bunny.obj"))
    assert mesh.normals is not None  # renormalised by read_mesh
    return mesh.vertices, mesh.normals


@pytest.fixture(scope="module")
def meshlab_bunny(bunny):
    v, n = bunny
    # projection_accuracy=0: MeshLab's stop threshold is that times an uninitialised
    # member, so only 0 reliably gives its documented 15 steps (see mlspipe.reference)
    return meshlab_mls_projection(v, n, v, method="rimls", filter_scale=2.0, sigma_n=0.75,
                                  max_refitting_iters=3, max_projection_iters=15, projection_accuracy=0.0)


@pytest.mark.parametrize("tol", [0.0, None], ids=["all-15-steps", "default-tol"])
def test_meshlab_mode_agrees_with_pymeshlab_on_the_bunny(bunny, meshlab_bunny, tol):
    v, n = bunny
    surf = RIMLSSurface.meshlab(v, n) if tol is None else RIMLSSurface.meshlab(v, n, tol=tol)
    ours = surf.project(v)
    diag = bbox_diagonal(v)
    err = np.linalg.norm(ours.positions - meshlab_bunny, axis=1) / diag
    moved = np.linalg.norm(meshlab_bunny - v, axis=1) / diag
    assert np.median(moved) > 1e-5  # the reference really moved the vertices
    # the goal: <= 1e-4 diagonal for >= 99% of the vertices. Measured here: every vertex
    # within 2e-16 (all 15 steps) or 4e-10 (default tol) diagonals: the same algorithm.
    print(f"tol={tol}: within 1e-4 diag {np.mean(err <= 1e-4):.4f}, p99 {np.quantile(err, 0.99):.1e}, "
          f"max {err.max():.1e} diagonals")
    assert np.mean(err <= 1e-4) >= 0.99
    assert np.quantile(err, 0.99) <= 1e-8
    assert ours.defined.all()
