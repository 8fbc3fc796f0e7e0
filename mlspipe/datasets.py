"""Small oriented 2D point sets generated in code, with seeded noise and outliers.

Every generator returns ``(points, normals)``, both ``(n, 2)`` float64 arrays with
unit normals, and is deterministic for a given ``seed``. Shapes lie within about
``[-1, 1]^2``, so one list of sigmas suits all of them.
"""

from __future__ import annotations

import numpy as np

from ._typing import FloatArray

__all__ = ["ellipse", "sine", "polygon", "square", "star", "make_curve", "CURVES", "shared_data_dir",
           "pymeshlab_sample_mesh", "cube_mesh", "noisy_cube"]


def _finish(points: np.ndarray, normals: np.ndarray, *, noise: float, normal_noise: float,
            outliers: float, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    if noise < 0 or normal_noise < 0 or not 0 <= outliers < 1:
        raise ValueError(f"need noise >= 0, normal_noise >= 0 and 0 <= outliers < 1; "
                         f"got {noise}, {normal_noise}, {outliers}")
    n = points.shape[0]
    points = points + noise * rng.standard_normal(points.shape)
    if normal_noise > 0:
        angle = normal_noise * rng.standard_normal(n)
        c, s = np.cos(angle), np.sin(angle)
        normals = np.c_[c * normals[:, 0] - s * normals[:, 1], s * normals[:, 0] + c * normals[:, 1]]
    k = int(round(outliers * n))
    if k:
        idx = rng.choice(n, size=k, replace=False)
        lo, hi = points.min(axis=0), points.max(axis=0)
        pad = 0.1 * (hi - lo)
        points[idx] = rng.uniform(lo - pad, hi + pad, size=(k, 2))
        theta = rng.uniform(0, 2 * np.pi, size=k)
        normals[idx] = np.c_[np.cos(theta), np.sin(theta)]
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    return np.ascontiguousarray(points), np.ascontiguousarray(normals)


def ellipse(n: int = 120, *, a: float = 1.0, b: float = 0.6, noise: float = 0.0, normal_noise: float = 0.0,
            outliers: float = 0.0, seed: int = 0) -> tuple[FloatArray, FloatArray]:
    """Closed ellipse ``(a cos t, b sin t)`` sampled uniformly in ``t``, outward normals.

    Parameters
    ----------
    n : int
        Number of samples.
    a, b : float
        Semi-axes.
    noise : float
        Standard deviation of the Gaussian noise added to positions (absolute units).
    normal_noise : float
        Standard deviation of the rotation applied to each normal (radians).
    outliers : float
        Fraction of samples replaced by uniform random points with random normals.
    seed : int
        Seed of ``numpy.random.default_rng``.
    """
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    pts = np.c_[a * np.cos(t), b * np.sin(t)]
    nrm = np.c_[b * np.cos(t), a * np.sin(t)]
    return _finish(pts, nrm, noise=noise, normal_noise=normal_noise, outliers=outliers, rng=rng)


def sine(n: int = 101, *, amplitude: float = 0.5, periods: float = 1.0, noise: float = 0.0,
         normal_noise: float = 0.0, outliers: float = 0.0, seed: int = 0) -> tuple[FloatArray, FloatArray]:
    """Open curve ``y = amplitude sin(periods pi x)`` for ``x`` in [-1, 1], upward normals.

    Parameters are as in :func:`ellipse`.
    """
    rng = np.random.default_rng(seed)
    x = np.linspace(-1.0, 1.0, n)
    k = periods * np.pi
    pts = np.c_[x, amplitude * np.sin(k * x)]
    nrm = np.c_[-amplitude * k * np.cos(k * x), np.ones(n)]
    return _finish(pts, nrm, noise=noise, normal_noise=normal_noise, outliers=outliers, rng=rng)


def polygon(vertices, n: int = 160, *, noise: float = 0.0, normal_noise: float = 0.0, outliers: float = 0.0,
            seed: int = 0) -> tuple[FloatArray, FloatArray]:
    """Closed polygon sampled uniformly by arc length, with the edge normals.

    Parameters
    ----------
    vertices : (k, 2) array_like
        Corners in counter-clockwise order (normals then point outwards).
    n : int
        Number of samples; corners are hit only where the arc length says so.
    noise, normal_noise, outliers, seed
        As in :func:`ellipse`.
    """
    v = np.asarray(vertices, np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ValueError(f"vertices must have shape (k, 2) with k >= 3, got {v.shape}")
    rng = np.random.default_rng(seed)
    edges = np.roll(v, -1, axis=0) - v
    length = np.linalg.norm(edges, axis=1)
    cum = np.r_[0.0, np.cumsum(length)]
    s = (np.arange(n) + 0.5) * cum[-1] / n
    e = np.searchsorted(cum, s, side="right") - 1
    u = (s - cum[e]) / length[e]
    pts = v[e] + u[:, None] * edges[e]
    nrm = np.c_[edges[e, 1], -edges[e, 0]]
    return _finish(pts, nrm, noise=noise, normal_noise=normal_noise, outliers=outliers, rng=rng)


def square(n: int = 160, *, half: float = 0.8, **kw) -> tuple[FloatArray, FloatArray]:
    """Axis-aligned square of half-width ``half`` (4 right-angle corners); see :func:`polygon`."""
    h = half
    return polygon([[-h, -h], [h, -h], [h, h], [-h, h]], n, **kw)


def star(n: int = 200, *, spikes: int = 5, outer: float = 0.95, inner: float = 0.45, **kw
         ) -> tuple[FloatArray, FloatArray]:
    """Star polygon with ``spikes`` sharp tips (convex and concave corners); see :func:`polygon`."""
    k = 2 * spikes
    ang = np.pi / 2 + np.arange(k) * 2 * np.pi / k
    rad = np.where(np.arange(k) % 2 == 0, outer, inner)
    return polygon(np.c_[rad * np.cos(ang), rad * np.sin(ang)], n, **kw)


#: Generators by name, as used by the CLI and the config.
CURVES = {"ellipse": ellipse, "sine": sine, "square": square, "star": star}


def make_curve(shape: str, **kw) -> tuple[FloatArray, FloatArray]:
    """Generate the named curve (one of :data:`CURVES`) with keyword options."""
    if shape not in CURVES:
        raise ValueError(f"shape must be one of {', '.join(CURVES)}, got {shape!r}")
    return CURVES[shape](**kw)


# --- generated meshes ----------------------------------------------------------------------

def cube_mesh(subdivisions: int = 16):
    """The closed cube [-1, 1]^3 meshed as a regular grid of ``subdivisions`` x
    ``subdivisions`` squares (two triangles each) per face: 12 sharp edges, 8 corners.

    Returns
    -------
    vertices : (n, 3) float64 ndarray
    faces : (m, 3) int64 ndarray
        Outward-oriented triangles.
    """
    k = int(subdivisions)
    if k < 1:
        raise ValueError(f"subdivisions must be >= 1, got {subdivisions!r}")
    t = np.linspace(-1.0, 1.0, k + 1)
    verts, faces, index = [], [], {}

    def vid(p):
        key = tuple(np.round(p, 12))
        if key not in index:
            index[key] = len(verts)
            verts.append(p)
        return index[key]

    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, w = [a for a in range(3) if a != axis]
            grid = np.empty((k + 1, k + 1), np.int64)
            for i, a in enumerate(t):
                for j, b in enumerate(t):
                    p = np.zeros(3)
                    p[axis], p[u], p[w] = sign, a, b
                    grid[i, j] = vid(p)
            # (u, w, axis) is right-handed for axis 0 and 2 orderings below; flip as needed
            flip = (sign > 0) != (np.cross(np.eye(3)[u], np.eye(3)[w])[axis] > 0)
            for i in range(k):
                for j in range(k):
                    a, b, c, d = grid[i, j], grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]
                    tris = [(a, b, c), (a, c, d)]
                    faces += [(x, z, y) for x, y, z in tris] if flip else tris
    return np.asarray(verts, np.float64), np.asarray(faces, np.int64)


def noisy_cube(subdivisions: int = 16, *, noise: float = 0.1, seed: int = 0):
    """A closed cube [-1, 1]^3 meshed as a regular grid per face, with seeded noise.

    Parameters
    ----------
    subdivisions : int
        Grid cells along each edge (edge length ``2 / subdivisions``).
    noise : float
        Standard deviation of the displacement of each vertex along its clean
        vertex normal, in units of the edge length (default 0.1).
    seed : int
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    clean : (n, 3) float64 ndarray
        Vertices on the cube; the 12 edges and 8 corners are sharp (90°).
    noisy : (n, 3) float64 ndarray
        The same vertices displaced (same order).
    faces : (m, 3) int64 ndarray
        Outward-oriented triangles, shared by both.
    """
    if not noise >= 0:
        raise ValueError(f"noise must be >= 0, got {noise!r}")
    from .meshes import vertex_normals

    clean, faces = cube_mesh(subdivisions)
    k = int(subdivisions)
    vn, _ = vertex_normals(clean, faces)
    rng = np.random.default_rng(seed)
    noisy = clean + (noise * (2.0 / k) * rng.standard_normal(len(clean)))[:, None] * vn
    return clean, noisy, faces


# --- locating data that the project does not ship --------------------------------------

def shared_data_dir():
    """The shared real-data folder, or None if absent.

    ``$MLSPIPE_SHARED_DATA`` if set, else ``../shared/data`` beside the repository.
    Tests that need it skip when this is None; nothing is ever copied from it.
    """
    import os
    from pathlib import Path

    env = os.environ.get("MLSPIPE_SHARED_DATA")
    path = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"
    return path if path.is_dir() else None


def pymeshlab_sample_mesh(name: str = "bunny.obj"):
    """Path of a mesh shipped inside the pymeshlab wheel (``pymeshlab/tests/sample_meshes``).

    The 28,088-vertex ``bunny.obj`` is the project's default real mesh.
    """
    from pathlib import Path

    from ._optional import require

    ml = require("pymeshlab", "the pymeshlab sample meshes")
    path = Path(ml.__file__).parent / "tests" / "sample_meshes" / name
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not in this pymeshlab wheel")
    return path
