"""Numerical kernels: plain arrays in and out; no files, Open3D, OpenCV or plotting.

Modules
-------
weights
    MLS weight functions (Gaussian with cut-off).
imls
    Implicit MLS with a constant local fit: f, grad f, on CSR neighbour lists and
    on regular 2D grids.
"""
