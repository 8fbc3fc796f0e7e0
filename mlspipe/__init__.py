"""mlspipe: Moving Least Squares geometry processing on curves, meshes and images.

The top-level namespace is light: heavy dependencies (Open3D, PyMeshLab, OpenCV,
matplotlib) are imported only by the functions that need them.

Public names
------------
IMLSSurface
    Implicit MLS surface (constant local fit) of oriented points, built once,
    evaluated anywhere (``mlspipe.mls``).
APSSSurface
    Algebraic point set surface (a sphere fitted at each point; Guennebaud and Gross
    2007): projection onto it (``mlspipe.mls``).
RIMLSSurface, rimls_smooth
    Robust, feature-preserving implicit MLS (Öztireli et al. 2009): evaluation,
    projection, a MeshLab-compatible preset, and mesh smoothing (``mlspipe.mls``).
smooth
    Mesh smoothing by MLS projection; numpy arrays, Open3D and PyMeshLab meshes in,
    the same kind out (``mlspipe.meshes``).
MLSDeformation, ImageWarper, warp_image
    MLS image deformation: the map estimated once from source handles, the backward
    warp through ``cv2.remap`` (``mlspipe.warp``).
RadiusSearch, Neighbors
    Open3D KD-tree radius search returning CSR arrays (``mlspipe.neighbors``).
read_points, write_points, read_mesh, write_mesh
    Oriented point sets from CSV, .mat, .xyzn, .ply; meshes from .off, .ply, .obj
    (``mlspipe.io``).
"""

import os as _os

__version__ = "0.1.0"

# numba's OpenMP threads (libgomp) spin after each parallel loop, by default for about as
# long as the next library call takes: on two cores that worker holds the core that
# cv2.remap or Open3D's search then wants (bench_warp: one 512² update plus remap 3.6 ms
# spinning, 2.4 ms passive; mesh kernels and MeshLab's own filters unchanged). libgomp
# has read this once numba's first parallel loop has run (an earlier `import pymeshlab`,
# which ships a libgomp, was measured not to fix it), so it is set here, before any
# submodule; a value the user set wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "passive")

__all__ = ["IMLSSurface", "APSSSurface", "MLSResult", "RIMLSSurface", "rimls_smooth", "smooth", "MLSDeformation",
           "ImageWarper", "warp_image", "RadiusSearch", "Neighbors", "read_points", "write_points", "read_mesh",
           "write_mesh", "__version__"]

_LAZY = {
    "IMLSSurface": "mlspipe.mls",
    "APSSSurface": "mlspipe.mls",
    "MLSResult": "mlspipe.mls",
    "RIMLSSurface": "mlspipe.mls",
    "rimls_smooth": "mlspipe.mls",
    "smooth": "mlspipe.meshes",
    "MLSDeformation": "mlspipe.warp",
    "ImageWarper": "mlspipe.warp",
    "warp_image": "mlspipe.warp",
    "RadiusSearch": "mlspipe.neighbors",
    "Neighbors": "mlspipe.neighbors",
    "read_points": "mlspipe.io",
    "write_points": "mlspipe.io",
    "read_mesh": "mlspipe.io",
    "write_mesh": "mlspipe.io",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mlspipe' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
