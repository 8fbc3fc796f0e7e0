"""MLS surfaces of oriented point sets: build once, evaluate anywhere.

:class:`IMLSSurface` (constant fit) and :class:`APSSSurface` (sphere fit) tie the
Open3D radius search (:mod:`mlspipe.neighbors`) to the numerical kernels
(:mod:`mlspipe.kernels.imls`), processing queries in chunks so that memory stays
bounded.
"""

from __future__ import annotations

import logging
from typing import NamedTuple

import numpy as np

from ._typing import ArrayLike, BoolArray, FloatArray
from ._validate import as_points, positive, unit_normals
from .kernels import imls as _imls
from .kernels.cellgrid import block_cells

__all__ = ["IMLSSurface", "APSSSurface", "MLSResult", "IMLSProjection", "RIMLSSurface", "Projection", "filter_normals",
           "rimls_smooth", "rimls_smoothing_surface", "MESHLAB_RIMLS"]

log = logging.getLogger(__name__)

# The search radius is widened by this factor; the kernels then apply the exact
# cut-off on distances they compute themselves.
_RADIUS_SLACK = 1.0 + 1e-9


def _grid_axes(x: ArrayLike, y: ArrayLike, dim: int) -> tuple[FloatArray, FloatArray]:
    """Check the node coordinates of a 2D grid evaluation; return them as float arrays."""
    if dim != 2:
        raise ValueError(f"grid evaluation needs 2D samples, these are {dim}D")
    xs, ys = (np.asarray(v, dtype=np.float64) for v in (x, y))
    for name, v in (("x", xs), ("y", ys)):
        if v.ndim != 1 or v.size < 2 or not np.all(np.diff(v) > 0):
            raise ValueError(f"{name} must be a strictly increasing 1D array of >= 2 values")
    return xs, ys


class MLSResult(NamedTuple):
    """Value of an MLS implicit function at query points.

    Attributes
    ----------
    value : (m,) float64 ndarray
        f at each query (0 where undefined).
    gradient : (m, d) float64 ndarray or None
        grad f at each query (0 where undefined).
    defined : (m,) bool ndarray
        True where at least one sample lies within the kernel's support.
    """

    value: FloatArray
    gradient: FloatArray | None
    defined: BoolArray


class IMLSProjection(NamedTuple):
    """Result of :meth:`IMLSSurface.project` and :meth:`APSSSurface.project` (field names as in
    :class:`Projection`).

    Attributes
    ----------
    positions : (m, d) float64 ndarray
        Projected positions (a query whose f was undefined stays where it was).
    defined : (m,) bool ndarray
        False where some step found no sample within the cut-off (the query was
        left where it was at that step).
    iterations : (m,) int64 ndarray
        Steps made per query (fewer than asked only where not ``defined``).
    researched : int
        Queries searched again (Open3D) because they moved beyond what their first
        candidate list covers.
    relisted : int
        Times a query moved farther than the margin and made a new local list from the
        candidate list it already had (no new search).
    """

    positions: FloatArray
    defined: BoolArray
    iterations: np.ndarray
    researched: int
    relisted: int = 0


class _Cells(NamedTuple):
    order: np.ndarray       # point indices sorted by group, then by cell
    cell_ptr: np.ndarray    # points of cell c: order[cell_ptr[c]:cell_ptr[c + 1]]
    centres: FloatArray     # (ncell, d) cell centres
    group_ptr: np.ndarray   # cells of group g: group_ptr[g]:group_ptr[g + 1]
    group_centres: FloatArray  # (ngroup, d)


def _cells(points: FloatArray, size: float, *, group: int = 2) -> _Cells:
    """Group points in cubic cells of side ``size``, and the cells in blocks of ``group``^d
    (:func:`mlspipe.kernels.cellgrid.block_cells`)."""
    return _Cells(*block_cells(points, size, group))


class _CellProjected:
    """Samples with normals, a Gaussian of width sigma and a projection by cells (the shared part
    of :class:`IMLSSurface` and :class:`APSSSurface`)."""

    #: the kernel's step: False the IMLS step x - f grad f, True the APSS sphere fit
    _sphere = False
    _spherical = 1.0

    #: radius indices kept per surface (:meth:`_index`): evaluation's and projection's
    _MAX_INDICES = 2

    def __init__(self, points: ArrayLike, normals: ArrayLike, *, sigma: float, cutoff: float = 3.0):
        # the surface's own copy: its indices are built from it once and reused, so a caller
        # that later changes its array in place must not change (or desynchronise) the surface
        self.points = as_points(points, "points").copy()
        self.normals = unit_normals(normals, "normals", shape=self.points.shape)
        self.sigma = positive(sigma, "sigma")
        self.cutoff = positive(cutoff, "cutoff")
        self.dim = self.points.shape[1]
        self._indices = {}

    @property
    def support(self) -> float:
        """Radius of the kernel's support, ``cutoff * sigma``."""
        return self.cutoff * self.sigma

    def _index(self, radius: float):
        """The :class:`~mlspipe.neighbors.RadiusSearch` over the samples with this radius,
        built on first use and kept (at most ``_MAX_INDICES``, the oldest dropped first)."""
        search = self._indices.get(radius)
        if search is None:
            from .neighbors import RadiusSearch

            if len(self._indices) >= self._MAX_INDICES:
                del self._indices[next(iter(self._indices))]
            search = self._indices[radius] = RadiusSearch(self.points, radius=radius)
        return search

    @property
    def search(self):
        """The :class:`~mlspipe.neighbors.RadiusSearch` over the samples within the support
        (built on first use)."""
        return self._index(self.support * _RADIUS_SLACK)

    def project(self, queries: ArrayLike, *, iterations: int = 1, margin: float | None = None,
                cell: float | None = None, target_pairs: int = 1 << 23, progress: bool = False) -> IMLSProjection:
        r"""Move queries onto the surface, ``iterations`` steps each.

        A step is ``x <- x - f(x) grad f(x)`` for :class:`IMLSSurface` and the move
        onto the sphere fitted at x for :class:`APSSSurface`. The fit always comes
        from this surface's samples (the original vertices and normals when
        smoothing a mesh), so each query moves independently of the others. A
        query with no sample within the cut-off at some step stays where it is
        then and is reported in ``undefined``.

        **Precision.** Each query's local list holds its samples' offsets from the point
        the list was made at, in units of sigma, as float32 (so any coordinate origin and
        scale keeps 7 significant digits). The IMLS step's weighted sums over it run in
        single precision, the APSS step's in double; the steps and the positions are
        double precision. Near the surface the result agrees with a double-precision
        evaluation to about 1e-7 sigma (IMLS on the bunny benchmark: median 1e-8 sigma, at
        most 5e-7; APSS: at most 1e-8). One IMLS step from far off the surface is a
        little less accurate: up to 1e-6 sigma from 2.5 sigma away, 2e-5 from 5 sigma at
        cutoff 6. A sample within about 1e-7 (relative) of the
        cut-off may count or not: its weight is exp(-cutoff^2) there. :meth:`__call__`
        (and :meth:`grid`) evaluate f in double precision. ``docs/meshes.md`` has the
        measurements.

        Queries are grouped in cubic cells of side ``cell``, and the cells in blocks
        of 2^d; each block is searched once (Open3D fixed-radius search around the
        block's centre, radius ``cutoff * sigma + margin + cell * sqrt(d)``) and all
        steps of its queries then run in one numba kernel on that candidate list:
        each query keeps the candidates within ``cutoff * sigma + margin`` of it,
        with the exact cut-off test on recomputed distances at every step. A query
        that moves farther than ``margin`` from where its list was made makes a new
        one from its block's candidates while they still hold every sample within
        reach, and is searched again from its new place otherwise. Blocks are
        processed in chunks of about ``target_pairs`` candidate pairs, so memory
        stays bounded. The samples' index for that radius is built in the first call
        and kept by the surface, so later calls with the same ``margin`` and ``cell``
        skip it (about 30 ms per 100k samples).

        Parameters
        ----------
        queries : (m, d) array_like
            Points to project.
        iterations : int
            Projection steps (>= 0).
        margin : float, optional
            Distance a query may move before its local list is made again
            (default ``sigma / 8``: a smaller list for every step, made again for the
            few queries that move farther; 0.95-0.97 of the time of ``sigma / 4`` on
            the bunny benchmark since new lists are made inside the kernel).
        cell : float, optional
            Side of the query cells (default ``2.5 * sigma``; larger cells search
            less but test more candidates per query). With the margin of ``sigma / 8``
            2.5 sigma took 0.95-0.96 of the time of 2 sigma at 28k-449k vertices on the
            bunny benchmark, 3 sigma about the same as 2.5.
        target_pairs : int
            Candidate pairs per chunk (memory bound, 16 bytes each).
        progress : bool
            Log each chunk at INFO level (default: DEBUG).

        Returns
        -------
        IMLSProjection
        """
        q = as_points(queries, "queries", dims=(self.dim,), min_rows=0)
        iterations = int(iterations)
        if iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {iterations}")
        margin = 0.125 * self.sigma if margin is None else positive(margin, "margin")
        _imls.check_projection_scales(self.sigma, margin)  # before the cells (their grid needs them too)
        cell = 2.5 * self.sigma if cell is None else positive(cell, "cell")
        out = q.copy()
        m = q.shape[0]
        undefined = np.zeros(m, dtype=bool)
        done = np.zeros(m, np.int64)
        if m == 0 or iterations == 0:
            return IMLSProjection(out, ~undefined, done, 0)
        group = 2
        # a block of group^d cells is searched once, around its centre; each cell then keeps
        # the block's candidates that can be within reach of its own queries (the kernel)
        covered = self.support + margin + 0.5 * group * cell * np.sqrt(self.dim)
        search = self._index(covered * _RADIUS_SLACK)  # built in the first call, then reused
        say = log.info if progress else log.debug
        todo = np.arange(m)
        relisted = np.zeros(m, np.int64)
        researched = 0
        rounds = 0
        while todo.size:
            first = rounds == 0  # every query, in order: the arrays themselves, no gathers
            start = q if first else out[todo]
            cells = _cells(start, cell, group=group)
            ngroup = cells.group_ptr.size - 1
            left = np.full(m, iterations, np.int64) if first else iterations - done[todo]
            sub_out = out if first else start.copy()
            sub_done = done if first else np.zeros(todo.size, np.int64)
            sub_status = np.zeros(todo.size, np.int8)
            sub_relisted = relisted if first else np.zeros(todo.size, np.int64)
            # each sample lies in the lists of about 7 blocks on a surface (14 in a volume), so
            # about 10 n / nblocks candidates per block: the first chunk takes a quarter of
            # target_pairs by that estimate (all blocks at once on the bunny up to 449k vertices);
            # later chunks follow the candidates counted
            per_block = 10.0 * self.points.shape[0] / ngroup
            first_chunk = int(np.clip(0.25 * target_pairs / per_block, 512, 1 << 16))
            for rows, nb in search.query_chunks(cells.group_centres, target_pairs=target_pairs,
                                                first_chunk=first_chunk):
                g_lo, g_hi = cells.group_ptr[rows.start], cells.group_ptr[rows.stop]
                c_ptr = cells.cell_ptr[g_lo:g_hi + 1]
                per_group = np.diff(cells.group_ptr[rows.start:rows.stop + 1])  # cells of each block
                groups = np.repeat(np.arange(rows.stop - rows.start), per_group)
                sel = cells.order[c_ptr[0]:c_ptr[-1]]
                _imls.imls_project_cells(
                    start, self.points, self.normals, sel, c_ptr - c_ptr[0],
                    nb.indptr, nb.indices, sigma=self.sigma, cutoff=self.cutoff, margin=margin,
                    iterations=left, out=sub_out, groups=groups, centres=cells.centres[g_lo:g_hi],
                    sphere=self._sphere, spherical=self._spherical, done=sub_done, status=sub_status,
                    list_centres=cells.group_centres[rows], list_radius=covered, relisted=sub_relisted)
                say("projection: cell blocks %d-%d of %d (%d queries, %.0f candidates per block)", rows.start,
                    rows.stop, ngroup, sel.size, nb.indices.size / max(rows.stop - rows.start, 1))
            if not first:
                out[todo] = sub_out
                done[todo] += sub_done
                relisted[todo] += sub_relisted
            undefined[todo[sub_status == 1]] = True
            todo = todo[sub_status == 2]
            researched += todo.size
            rounds += 1
            if todo.size:
                say("projection: %d queries moved more than the margin %.3g; searching again", todo.size, margin)
            if rounds > iterations + 1:  # pragma: no cover - each round makes at least one step per query
                raise RuntimeError("projection did not finish")
        return IMLSProjection(out, ~undefined, done, researched, int(relisted.sum()))


class IMLSSurface(_CellProjected):
    r"""Implicit MLS surface with a constant local fit and a truncated Gaussian.

    ``f(x) = sum_i phi_i n_i.(x - p_i) / sum_i phi_i`` with
    ``phi_i = exp(-|x - p_i|^2 / sigma^2)`` for ``|x - p_i| < cutoff * sigma``.

    Parameters
    ----------
    points : (n, d) array_like
        Sample positions, ``d`` = 2 or 3; copied (the surface keeps its own samples and
        the neighbour indices built over them, so treat ``.points`` as read-only).
    normals : (n, d) array_like
        Sample normals; renormalised to unit length (zero-length rows are an error).
    sigma : float
        Gaussian width, in the units of ``points``.
    cutoff : float, optional
        Support radius in units of ``sigma`` (default 3); :meth:`project` accepts at
        most 6 (``mlspipe.kernels.imls.EXPNEG_MAX_CUTOFF``).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    >>> circle = np.c_[np.cos(t), np.sin(t)]
    >>> surf = IMLSSurface(circle, circle, sigma=0.1)
    >>> res = surf(np.array([[1.05, 0.0]]))
    >>> bool(abs(res.value[0] - 0.05) < 1e-2), res.defined.tolist()
    (True, [True])
    """

    def __call__(self, queries: ArrayLike, *, gradient: bool = True) -> MLSResult:
        """Evaluate f (and grad f) at arbitrary query points.

        Parameters
        ----------
        queries : (m, d) array_like
            Query points, same dimension as the samples.
        gradient : bool, optional
            Also return grad f (default True).

        Returns
        -------
        MLSResult
        """
        q = as_points(queries, "queries", dims=(self.dim,), min_rows=0)
        m = q.shape[0]
        value = np.zeros(m)
        grad = np.zeros((m, self.dim)) if gradient else None
        defined = np.zeros(m, dtype=bool)
        for rows, nb in self.search.query_chunks(q):
            f, g, ok = _imls.imls_csr(q[rows], self.points, self.normals, nb.indptr, nb.indices,
                                      sigma=self.sigma, cutoff=self.cutoff, gradient=gradient)
            value[rows], defined[rows] = f, ok
            if gradient:
                grad[rows] = g
        return MLSResult(value, grad, defined)

    def grid(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, BoolArray]:
        """Evaluate f on the regular 2D grid ``x`` × ``y`` (2D samples only).

        Parameters
        ----------
        x : (W,) array_like
        y : (H,) array_like
            Strictly increasing node coordinates.

        Returns
        -------
        f : (H, W) float64 ndarray
            ``f[j, i] = f(x[i], y[j])``, 0 where undefined.
        defined : (H, W) bool ndarray
        """
        xs, ys = _grid_axes(x, y, self.dim)
        return _imls.imls_grid(xs, ys, self.points, self.normals, sigma=self.sigma, cutoff=self.cutoff)


class APSSSurface(_CellProjected):
    r"""Algebraic point set surface: a sphere fitted at each point (Guennebaud and Gross 2007).

    At x the algebraic sphere :math:`u_0 + u\cdot y + u_4 |y|^2 = 0` is fitted to the
    samples within ``cutoff * sigma`` with the Gaussian weights of :class:`IMLSSurface`,
    its gradient matching their normals in the least-squares sense (closed form,
    ``docs/derivations.md`` §5), and a projection step moves x to the sphere's closest
    point. A sphere is reproduced exactly, whatever the noise-free sampling, where the
    constant fit of :class:`IMLSSurface` lies about σ²H/2 off a surface of mean
    curvature H. Only projection is offered (:meth:`project`).

    Parameters
    ----------
    points : (n, d) array_like
        Sample positions, ``d`` = 2 or 3; copied (the surface keeps its own samples and
        the neighbour indices built over them, so treat ``.points`` as read-only).
    normals : (n, d) array_like
        Sample normals; renormalised to unit length (zero-length rows are an error).
    sigma : float
        Gaussian width, in the units of ``points``.
    cutoff : float, optional
        Support radius in units of ``sigma`` (default 3); :meth:`project` accepts at
        most 6 (``mlspipe.kernels.imls.EXPNEG_MAX_CUTOFF``).
    spherical : float, optional
        Factor on the fitted curvature :math:`u_4` (MeshLab's "spherical parameter"):
        1 a sphere fit (default), 0 a plane fit.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    >>> circle = np.c_[np.cos(t), np.sin(t)]
    >>> res = APSSSurface(circle, circle, sigma=0.1).project(np.array([[1.05, 0.0]]), iterations=1)
    >>> bool(abs(np.hypot(*res.positions[0]) - 1) < 1e-12)
    True
    """

    _sphere = True

    def __init__(self, points: ArrayLike, normals: ArrayLike, *, sigma: float, cutoff: float = 3.0,
                 spherical: float = 1.0):
        super().__init__(points, normals, sigma=sigma, cutoff=cutoff)
        spherical = float(spherical)
        if not np.isfinite(spherical):
            raise ValueError(f"spherical must be finite, got {spherical}")
        self._spherical = spherical

    @property
    def spherical(self) -> float:
        """Factor on the fitted curvature (1 a sphere fit, 0 a plane fit)."""
        return self._spherical


# --- RIMLS ---------------------------------------------------------------------------


class Projection(NamedTuple):
    """Result of projecting points onto an MLS surface.

    Attributes
    ----------
    positions : (m, d) float64 ndarray
        Projected points; undefined queries keep their input position.
    gradient : (m, d) float64 ndarray
        grad f at the last evaluated position (0 where undefined).
    defined : (m,) bool ndarray
        False where the surface was undefined at the query or became undefined on
        the way (no sample within reach); such points are left where they were.
    converged : (m,) bool ndarray
        True where the last step was at most the tolerance (always False with
        ``tol = 0``, where every defined point makes ``max_iters`` steps).
    iterations : (m,) int32 ndarray
        Projection steps taken.
    """

    positions: FloatArray
    gradient: FloatArray
    defined: BoolArray
    converged: BoolArray
    iterations: np.ndarray


_KERNELS = ("gaussian", "meshlab")
_STEPS = ("gradient", "normalized")


class RIMLSSurface:
    r"""Robust implicit MLS surface (RIMLS, Öztireli, Guennebaud, Gross 2009).

    IMLS with iteratively reweighted refits: at each query, samples whose normal
    disagrees with the current gradient (weight ``exp(-|n_i - grad f|^2 / sigma_n^2)``)
    or whose offset disagrees with the current value (weight
    ``exp(-((g_i - f) / (sigma_r s_i))^2)``) lose influence, which keeps sharp
    features and ignores outliers. See :mod:`mlspipe.kernels.rimls` and ``docs/rimls.md``.

    Parameters
    ----------
    points : (n, d) array_like
        Sample positions, ``d`` = 2 or 3.
    normals : (n, d) array_like
        Sample normals; renormalised to unit length (zero-length rows are an error).
    kernel : {'gaussian', 'meshlab'}, optional
        ``'gaussian'`` (default): ``phi = exp(-r^2/sigma^2)`` with one global
        ``sigma``, cut at ``cutoff * sigma``. ``'meshlab'``: MeshLab's compact
        ``phi_i = (1 - r^2/R_i^2)^4`` with a radius per sample,
        ``R_i = filter_scale * h_i`` and ``h_i = d_k / 2`` (``d_k``: distance to the
        ``radius_neighbors``-th nearest sample, itself included).
    sigma : float, optional
        Gaussian width. Default: ``sigma_spacing`` times the mean sample spacing
        (:func:`~mlspipe.kernels.rimls.mean_spacing`: ``2 d_16 / 16`` on 2D curves,
        ``d_16 sqrt(pi / 16)`` on 3D surfaces), so the default needs no tuning per
        data set.
    sigma_spacing : float, optional
        Factor of the default ``sigma`` (default 2).
    cutoff : float, optional
        Gaussian support in units of ``sigma`` (default 3).
    filter_scale : float, optional
        MeshLab's FilterScale, support radius in units of ``h_i`` (default 2,
        MeshLab's default).
    radius_neighbors : int, optional
        ``k`` of the per-sample radius (default 16, as MeshLab).
    sigma_n : float, optional
        Width of the normal weight, on the distance between unit vectors
        (default 0.4; MeshLab's default is 0.75, "0.5 sharp ... 2 smooth"; ``inf``
        drops it).
    sigma_r : float, optional
        Width of the residual weight, relative to the kernel scale (``sigma`` for
        the Gaussian, ``R_i`` for the MeshLab kernel); default 0.5, as the paper
        suggests. 0 or ``inf`` drops the residual weight, as MeshLab does.
    max_refit : int, optional
        Fits per evaluation at most, the first unweighted fit included (default 3).
    refit_threshold : float, optional
        Refitting stops when ``|grad f_k - grad f_{k-1}|^2`` is at most this
        (default 1e-3, MeshLab's).
    max_iters : int, optional
        Projection steps per point at most (default 15, MeshLab's MaxProjectionIters).
    tol : float, optional
        Projection stops when a step is at most ``tol`` long. Default ``1e-6``
        times the median support radius (about 1e-8 of the bunny's diagonal, where
        it changes MeshLab-mode results by at most 4e-10 diagonals); most points
        stop after 2-4 steps. 0 makes every point take ``max_iters`` steps,
        exactly as MeshLab does.
    step : {'gradient', 'normalized'}, optional
        ``'gradient'`` (default, the paper's): ``x - f grad f``; ``'normalized'``
        (MeshLab's): ``x - f grad f / |grad f|``.

    Notes
    -----
    **MeshLab-compatible preset** (:meth:`meshlab`): ``kernel='meshlab'``,
    ``filter_scale=2``, ``sigma_n=0.75``, ``sigma_r=0``, ``max_refit=3``,
    ``max_iters=15``, ``step='normalized'``: the algorithm of PyMeshLab's
    ``compute_mls_projection_rimls`` with its defaults (``tests/test_rimls_meshlab.py``
    checks the agreement on the pymeshlab bunny).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    >>> circle = np.c_[np.cos(t), np.sin(t)]
    >>> surf = RIMLSSurface(circle, circle, sigma=0.1)
    >>> p = surf.project(np.array([[1.05, 0.0]]))
    >>> bool(abs(np.linalg.norm(p.positions[0]) - 1.0) < 1e-2), p.defined.tolist()
    (True, [True])
    """

    def __init__(self, points: ArrayLike, normals: ArrayLike, *, kernel: str = "gaussian",
                 sigma: float | None = None, sigma_spacing: float = 2.0, cutoff: float = 3.0,
                 filter_scale: float = 2.0, radius_neighbors: int = 16, sigma_n: float = 0.4,
                 sigma_r: float = 0.5, max_refit: int = 3, refit_threshold: float = 1e-3, max_iters: int = 15,
                 tol: float | None = None, step: str = "gradient"):
        from .kernels import rimls as _rimls

        self.points = as_points(points, "points")
        self.normals = unit_normals(normals, "normals", shape=self.points.shape)
        self.dim = self.points.shape[1]
        if kernel not in _KERNELS:
            raise ValueError(f"kernel must be one of {', '.join(_KERNELS)}, got {kernel!r}")
        if step not in _STEPS:
            raise ValueError(f"step must be one of {', '.join(_STEPS)}, got {step!r}")
        if int(radius_neighbors) != radius_neighbors or radius_neighbors < 1:
            raise ValueError(f"radius_neighbors must be an integer >= 1, got {radius_neighbors!r}")
        self.sigma_n = _positive_or_inf(sigma_n, "sigma_n")
        self.sigma_r = float(sigma_r)
        if not (self.sigma_r >= 0):
            raise ValueError(f"sigma_r must be >= 0 (0 or inf drops the residual weight), got {sigma_r!r}")
        self.max_refit = _int_at_least(max_refit, 1, "max_refit")
        self.refit_threshold = float(refit_threshold)
        if not (np.isfinite(self.refit_threshold) and self.refit_threshold >= 0):
            raise ValueError(f"refit_threshold must be a finite number >= 0, got {refit_threshold!r}")
        self.max_iters = _int_at_least(max_iters, 1, "max_iters")
        self.kernel = kernel
        self.step = step
        self.cutoff = positive(cutoff, "cutoff")
        self.filter_scale = positive(filter_scale, "filter_scale")
        self.radius_neighbors = int(radius_neighbors)
        n = self.points.shape[0]
        self._radius = None
        self._spacing = None
        if kernel == "gaussian":
            # the k-NN pass (radius, spacing) only runs when something needs it
            self.sigma = (positive(sigma_spacing, "sigma_spacing") * self.spacing if sigma is None
                          else positive(sigma, "sigma"))
            if not self.sigma > 0:
                raise ValueError("sigma from the sample spacing is 0 (all samples coincide); give sigma")
            support = np.full(n, self.cutoff * self.sigma)
            scale = np.full(n, self.sigma)
            kind = _rimls.GAUSSIAN
        else:
            self.sigma = None
            support = self.filter_scale * self.radius
            if not np.all(support > 0):
                raise ValueError("some samples have a zero MeshLab radius (more than radius_neighbors "
                                 "coincident points); remove duplicates or raise radius_neighbors")
            scale = support
            kind = _rimls.COMPACT
        #: (n,) support radius of each sample's kernel
        self.support = support
        self.tol = (1e-6 * float(np.median(support)) if tol is None else float(tol))
        if not (np.isfinite(self.tol) and self.tol >= 0):
            raise ValueError(f"tol must be a finite number >= 0, got {tol!r}")
        self._grid = _rimls.prepare_samples(self.points, self.normals, support, scale, kind=kind)

    @property
    def radius(self) -> FloatArray:
        """(n,) MeshLab's per-sample radius ``h_i = 2 sqrt(d_k^2 / k)`` (``d_16 / 2``)."""
        if self._radius is None:
            from .kernels import rimls as _rimls

            self._radius = _rimls.meshlab_radius(self.points, min(self.radius_neighbors, len(self.points)))
        return self._radius

    @property
    def spacing(self) -> float:
        """Mean sample spacing estimated from ``d_k`` (see ``sigma``)."""
        if self._spacing is None:
            from .kernels import rimls as _rimls

            k = min(self.radius_neighbors, len(self.points))
            self._spacing = _rimls.mean_spacing(self.points, k, dk=self.radius * np.sqrt(k) / 2.0)
        return self._spacing

    @classmethod
    def meshlab(cls, points: ArrayLike, normals: ArrayLike, **overrides) -> "RIMLSSurface":
        """The MeshLab-compatible preset (PyMeshLab ``compute_mls_projection_rimls`` defaults).

        ``kernel='meshlab'``, ``filter_scale=2``, ``sigma_n=0.75``, ``sigma_r=0``,
        ``max_refit=3``, ``max_iters=15``, ``step='normalized'``; any of them (and
        ``tol``) can be overridden by keyword.
        """
        options = dict(MESHLAB_RIMLS)
        options.update(overrides)
        return cls(points, normals, **options)

    def _options(self):
        return dict(sigma_n=self.sigma_n, sigma_r=self.sigma_r, refit_threshold=self.refit_threshold,
                    min_refit=1, max_refit=self.max_refit)

    def __call__(self, queries: ArrayLike, *, gradient: bool = True) -> MLSResult:
        """Evaluate f (and grad f) at arbitrary query points.

        Parameters
        ----------
        queries : (m, d) array_like
            Query points, same dimension as the samples.
        gradient : bool, optional
            Also return grad f (default True).

        Returns
        -------
        MLSResult
            ``value`` and ``gradient`` are 0 where ``defined`` is False.
        """
        from .kernels import rimls as _rimls

        q = as_points(queries, "queries", dims=(self.dim,), min_rows=0)
        f, g, ok = _rimls.rimls_eval(q, self._grid, **self._options())
        return MLSResult(f, g if gradient else None, ok)

    def project(self, queries: ArrayLike, *, max_iters: int | None = None, tol: float | None = None,
                step: str | None = None) -> Projection:
        """Project points onto the zero set of f (each step refits at the new position).

        Parameters
        ----------
        queries : (m, d) array_like
            Points to project.
        max_iters, tol, step : optional
            Override the surface's settings for this call.

        Returns
        -------
        Projection
        """
        from .kernels import rimls as _rimls

        q = as_points(queries, "queries", dims=(self.dim,), min_rows=0)
        iters = self.max_iters if max_iters is None else _int_at_least(max_iters, 1, "max_iters")
        tol = self.tol if tol is None else float(tol)
        if not (np.isfinite(tol) and tol >= 0):
            raise ValueError(f"tol must be a finite number >= 0, got {tol!r}")
        step = self.step if step is None else step
        if step not in _STEPS:
            raise ValueError(f"step must be one of {', '.join(_STEPS)}, got {step!r}")
        code = _rimls.STEP_GRADIENT if step == "gradient" else _rimls.STEP_NORMALIZED
        pos, _, g, status, it = _rimls.rimls_project(q, self._grid, max_iters=iters, tol=tol, step=code,
                                                     **self._options())
        undefined = status == _rimls.UNDEFINED
        if undefined.any():
            log.info("%d of %d points have no sample within reach: left where they were",
                     int(undefined.sum()), len(q))
        return Projection(pos, g, ~undefined, status == _rimls.OK, it)

    def grid(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, BoolArray]:
        """Evaluate f on the regular 2D grid ``x`` × ``y`` (2D samples only).

        RIMLS is not separable, so every node is evaluated as a query.

        Parameters
        ----------
        x : (W,) array_like
        y : (H,) array_like
            Strictly increasing node coordinates.

        Returns
        -------
        f : (H, W) float64 ndarray
            ``f[j, i] = f(x[i], y[j])``, 0 where undefined.
        defined : (H, W) bool ndarray
        """
        xs, ys = _grid_axes(x, y, self.dim)
        gx, gy = np.meshgrid(xs, ys)
        res = self(np.c_[gx.ravel(), gy.ravel()], gradient=False)
        return res.value.reshape(gy.shape), res.defined.reshape(gy.shape)


def _positive_or_inf(value: float, name: str) -> float:
    v = float(value)
    if not v > 0:
        raise ValueError(f"{name} must be > 0 (inf drops the weight), got {value!r}")
    return v


def _int_at_least(value, low: int, name: str) -> int:
    if int(value) != value or int(value) < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def filter_normals(points: ArrayLike, normals: ArrayLike, *, sigma: float | None = None,
                   sigma_spacing: float = 2.5, sigma_n: float = 0.25, iterations: int = 3) -> FloatArray:
    """Denoise sample normals without rounding sharp edges (bilateral filter on the points).

    Each pass averages every normal with its neighbours' normals, weighted by
    ``exp(-|p_i - p_j|^2 / sigma^2) exp(-|n_i - n_j|^2 / sigma_n^2)``; normals from
    the other side of a sharp edge hardly count (:func:`mlspipe.kernels.rimls.bilateral_normals`).

    Parameters
    ----------
    points : (n, d) array_like
    normals : (n, d) array_like
        Renormalised to unit length.
    sigma : float, optional
        Spatial width; default ``sigma_spacing`` times the mean sample spacing.
    sigma_spacing : float, optional
        Factor of the default ``sigma`` (default 2.5).
    sigma_n : float, optional
        Width on the distance between unit normals (default 0.25, about 14°).
    iterations : int, optional
        Passes (default 3).

    Returns
    -------
    (n, d) float64 ndarray
        Unit normals.
    """
    from .kernels import rimls as _rimls

    p = as_points(points, "points")
    n = unit_normals(normals, "normals", shape=p.shape)
    if sigma is None:
        sigma = positive(sigma_spacing, "sigma_spacing") * _rimls.mean_spacing(p, min(16, len(p)))
        if not sigma > 0:
            raise ValueError("the sample spacing is 0 (all samples coincide); give sigma")
    sigma = positive(sigma, "sigma")
    sigma_n = positive(sigma_n, "sigma_n")
    iterations = _int_at_least(iterations, 0, "iterations")
    return _rimls.bilateral_normals(p, n, sigma=sigma, sigma_n=sigma_n, iterations=iterations)


def rimls_smooth(vertices: ArrayLike, normals: ArrayLike, *, iterations: int = 1, max_iters: int | None = None,
                 normal_filter: bool | dict = True, **options) -> tuple[FloatArray, Projection]:
    """Feature-preserving smoothing: project vertices onto the RIMLS surface of themselves.

    The surface is built once from the *input* vertices and normals (after the
    normal pre-filter, if on); each of the ``iterations`` passes projects the
    current vertices onto it with at most ``max_iters`` steps per vertex. This is
    the entry point for ``mlspipe smooth --method rimls`` (``--iterations`` are the
    passes, ``--max-iters`` the steps per vertex within one pass).

    Parameters
    ----------
    vertices : (n, 3) array_like
        Mesh vertices (or any oriented point set, 2D or 3D).
    normals : (n, 3) array_like
        Their normals (the mesh's own vertex normals), renormalised.
    iterations : int, optional
        Passes over the vertices (default 1; more passes only matter when a
        pass stops before convergence).
    max_iters : int, optional
        Projection steps per vertex and pass (default: the surface's, 15).
    normal_filter : bool or dict, optional
        Denoise the normals with :func:`filter_normals` first (default True);
        a dict passes its options. False uses the normals as given, as MeshLab does.
    **options
        :class:`RIMLSSurface` keyword options (kernel, sigma, sigma_n, sigma_r, ...).
        With the defaults no parameter depends on the mesh: every length scales
        with its mean sample spacing.

    Returns
    -------
    vertices : (n, d) float64 ndarray
        Smoothed positions; vertices with no sample within reach stay put.
    last : Projection
        The last pass's projection (``defined``, ``converged``, ``iterations``,
        ``gradient`` usable as new normals).

    Examples
    --------
    MeshLab's own RIMLS filter (``compute_mls_projection_rimls`` with its defaults):

    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> v = np.c_[rng.uniform(0, 1, (500, 2)), 0.01 * rng.standard_normal(500)]
    >>> n = np.tile([0.0, 0.0, 1.0], (500, 1))
    >>> out, info = rimls_smooth(v, n, normal_filter=False, **MESHLAB_RIMLS)
    >>> bool(np.abs(out[:, 2]).mean() < np.abs(v[:, 2]).mean()), bool(info.defined.all())
    (True, True)
    """
    v = as_points(vertices, "vertices")
    iterations = _int_at_least(iterations, 1, "iterations")
    surf = rimls_smoothing_surface(v, normals, normal_filter=normal_filter, **options)
    cur = v
    last = None
    for _ in range(iterations):
        last = surf.project(cur, max_iters=max_iters)
        cur = last.positions
    return cur, last


def rimls_smoothing_surface(vertices: ArrayLike, normals: ArrayLike, *, normal_filter: bool | dict = True,
                            **options) -> "RIMLSSurface":
    """The RIMLS surface :func:`rimls_smooth` projects onto: the input vertices with their
    normals, pre-filtered by :func:`filter_normals` unless ``normal_filter`` is False
    (parameters as in :func:`rimls_smooth`)."""
    v = as_points(vertices, "vertices")
    n = unit_normals(normals, "normals", shape=v.shape)
    spacing = None
    if normal_filter:
        from .kernels import rimls as _rimls

        nf = dict(normal_filter) if isinstance(normal_filter, dict) else {}
        if nf.get("sigma") is None:
            # one k-NN pass for both the filter's and the surface's data-scaled widths
            spacing = _rimls.mean_spacing(v, min(16, len(v)))
            nf["sigma"] = positive(nf.pop("sigma_spacing", 2.5), "sigma_spacing") * spacing
        n = filter_normals(v, n, **nf)
    if (spacing is not None and options.get("kernel", "gaussian") == "gaussian" and options.get("sigma") is None
            and options.get("radius_neighbors", 16) == 16):
        options = dict(options)
        options["sigma"] = positive(options.pop("sigma_spacing", 2.0), "sigma_spacing") * spacing
    return RIMLSSurface(v, n, **options)


#: Options of :class:`RIMLSSurface` that reproduce MeshLab's RIMLS filter with its defaults
#: (``RIMLSSurface(points, normals, **MESHLAB_RIMLS)`` is ``RIMLSSurface.meshlab(points, normals)``).
MESHLAB_RIMLS = dict(kernel="meshlab", filter_scale=2.0, sigma_n=0.75, sigma_r=0.0, max_refit=3, max_iters=15,
                     step="normalized")
