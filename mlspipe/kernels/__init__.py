"""Numerical kernels: plain arrays in and out; no files, Open3D, OpenCV or plotting.

Modules
-------
imls
    Implicit MLS with a constant local fit: f, grad f, on CSR neighbour lists and
    on regular 2D grids.
rimls
    Robust implicit MLS (Öztireli et al. 2009): refits, projection, MeshLab's
    per-sample radius, a bilateral normal filter.
cellgrid
    Counting-sorted uniform cell grid and exact k-nearest-neighbour distances.
mesh
    Sums over a triangle mesh's faces per vertex (area-weighted normals).
parallel
    Work units claimed at run time by numba's threads (an atomic counter).
deform
    MLS image deformation (Schaefer et al. 2006): affine, similarity, rigid maps of
    point and line-segment handles, with the precomputation for fixed source handles.
"""

import os as _os

import numba as _numba

# Open3D ships an older TBB than numba accepts; prefer OpenMP, then numba's own
# work queue, so that numba neither warns nor picks TBB. An explicit
# NUMBA_THREADING_LAYER from the user wins.
if "NUMBA_THREADING_LAYER" not in _os.environ:
    _numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]
