r"""MLS image deformation (Schaefer, McPhail, Warren 2006) through ``cv2.remap``.

The MLS map :math:`f` (:mod:`mlspipe.kernels.deform`) takes the source image plane to
the deformed one: source handles :math:`p` go to targets :math:`q`. ``cv2.remap``
needs the *backward* map :math:`g` with ``dst(x) = src(g(x))``. Two inversions:

``exact`` (default)
    the paper's own result: :math:`f` is evaluated on a grid of source nodes (step
    ``grid`` pixels, 1 = every pixel, with one cell of margin around the image), each
    cell is split into two triangles, and the deformed triangles are rasterised into the
    output; barycentric coordinates give the source position of every output pixel
    they cover, so :math:`g` is the exact inverse of the piecewise-linear interpolant of
    :math:`f`. Where the deformed grid folds over itself, a pixel covered by several
    triangles takes its source from the first (lowest index, i.e. row-major source
    order) triangle that keeps its orientation, or, if all of them are flipped, the
    first flipped one; a pixel on a shared edge belongs to exactly one triangle (a
    half-open scanline rule on the edge's canonical crossing), so coverage counts are
    exact. Pixels that no triangle covers are filled.
``swap``
    the common shortcut: solve MLS from :math:`q` to :math:`p` and evaluate it at the
    output pixels (on a grid of step ``grid``, upsampled bilinearly). It interpolates
    the handles but is a different deformation from the paper's.

:class:`MLSDeformation` is the forward map, estimated once from the source handles at
fixed points; :class:`ImageWarper` precomputes it on the grid of one image size and
turns any set of target handles into a backward map or a warped image.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Sequence

import numba
import numpy as np

from ._optional import require
from ._typing import ArrayLike, BoolArray, FloatArray
from ._validate import as_points
from .kernels import deform as _deform
from .kernels.parallel import fetch_add

__all__ = ["METHODS", "INVERSES", "INTERPOLATIONS", "BORDERS", "MLSDeformation", "BackwardMap", "ImageWarper",
           "check_handles", "warp_image", "remap", "exact_inverse", "parse_fill"]

log = logging.getLogger(__name__)

METHODS = _deform.METHODS
#: Inversions of the forward map.
INVERSES = ("exact", "swap")
#: Interpolation names accepted by :func:`remap` (OpenCV flags resolved lazily).
INTERPOLATIONS = ("nearest", "linear", "cubic", "lanczos")
#: Border modes accepted by :func:`remap`.
BORDERS = ("constant", "replicate", "reflect", "reflect101", "wrap")
#: Largest weight exponent accepted: up to it every method reproduces exact maps within
#: 1e-6 px, next to handles too (tests/test_deform.py); beyond it the affine moments get
#: too ill-conditioned for float64 (the affine identity on a precomputed grid up to 2e-5 px
#: off at alpha 6, 1 px at 10), and the weights under/overflow soon after.
MAX_ALPHA = 5.0
#: Affine handles count as collinear when the smaller singular value of the centred control
#: points is at most this fraction of the larger (a spread off their best line of 1e-5 of
#: their extent). Below it the moment matrices' condition exceeds 1e10 and float64 keeps
#: too few digits of the map: against exact rational arithmetic, 4 handles 7e-6 off a line
#: gave errors up to 1.1e-5 of |f| (27 px, alpha 5), 7e-7 off up to 5e-5 (860 px), and at
#: 7e-8 (accepted with the bound of 1e-9 used before) most points fell back to similarity.
COLLINEAR = 1e-5
#: Largest precomputation ImageWarper keeps with precompute='auto' (bytes).
PRECOMPUTE_BYTES = 32 * 2**20
#: Handles, targets and evaluation points must lie within this many pixels of the origin.
#: Far beyond it every weight of a point underflows (at 1e40 px with alpha 5, 1e160 px with
#: alpha 1) and the map is 0/0; within it the weights stay above 1e-85 and the sums finite.
MAX_COORD = 1e8
#: OpenCV's remap needs image sides below this.
_MAX_SIDE = 32767


# --- validation ---------------------------------------------------------------------------


def _in_reach(arr: FloatArray, name: str) -> FloatArray:
    """``arr`` (finite) if all its coordinates are within ``MAX_COORD``, else ValueError."""
    if arr.size and np.abs(arr).max() > MAX_COORD:
        flat = arr.reshape(len(arr), -1)
        bad = int(np.flatnonzero((np.abs(flat) > MAX_COORD).any(axis=1))[0])
        raise ValueError(f"{name} must lie within {MAX_COORD:g} px of the origin (the MLS weights underflow "
                         f"farther out); row {bad} is {arr[bad].tolist()}")
    return arr


def _as_segments(value, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 2, 2))
    if arr.ndim != 3 or arr.shape[1:] != (2, 2):
        raise ValueError(f"{name} must have shape (k, 2, 2) (k segments [[ax, ay], [bx, by]]), got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr).reshape(len(arr), -1).all(axis=1))[0])
        raise ValueError(f"{name} must be finite; segment {bad} is {arr[bad].tolist()}")
    return _in_reach(np.ascontiguousarray(arr), name)


def _as_handles(value, name: str) -> FloatArray:
    if value is None:
        return np.zeros((0, 2))
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 2))
    if arr.ndim == 2 and arr.shape[1] == 2 and arr.flags.c_contiguous and np.abs(arr).max() <= MAX_COORD:
        # the common case in one reduction (NaN fails the comparison): checked once per
        # interactive update, where the two checks below took 15 us of some 2 ms
        return arr
    return _in_reach(as_points(arr, name, dims=(2,)), name)


def _first_duplicate(rows: np.ndarray) -> tuple[int, int] | None:
    """The indices (i < j) of two equal rows of a 2-D array, or None if all rows differ."""
    if len(rows) < 2:
        return None
    order = np.lexsort(rows.T[::-1])
    same = np.flatnonzero(np.all(rows[order[1:]] == rows[order[:-1]], axis=1))
    if not same.size:
        return None
    i, j = sorted((int(order[same[0]]), int(order[same[0] + 1])))
    return i, j


def check_handles(source: ArrayLike | None, target: ArrayLike | None = None, *,
                  segments: ArrayLike | None = None, target_segments: ArrayLike | None = None,
                  method: str = "rigid") -> tuple[FloatArray, FloatArray | None, FloatArray, FloatArray | None]:
    """Validate MLS handles; return them as float64 arrays.

    Parameters
    ----------
    source : (n, 2) array_like or None
        Source point handles, (x, y) in pixels.
    target : (n, 2) array_like, optional
        Target point handles (same number).
    segments, target_segments : (k, 2, 2) array_like, optional
        Source and target line-segment handles.
    method : {'affine', 'similarity', 'rigid'}

    Returns
    -------
    source, target, segments, target_segments : ndarray
        ``target`` and ``target_segments`` are None when not given.

    Raises
    ------
    ValueError
        Wrong shapes, non-finite values, coordinates farther than ``MAX_COORD`` (1e8 px)
        from the origin, mismatched counts, duplicate source handles, a
        point handle on a segment handle, a zero-length segment, too few handles (similarity
        and rigid need 2 distinct control points, affine 3 not on one line) or collinear
        handles for affine. The message names the argument.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    p = _as_handles(source, "source")
    s = _as_segments(segments, "segments") if segments is not None else np.zeros((0, 2, 2))
    q = None if target is None else _as_handles(target, "target")
    t = None
    if target_segments is not None or (target is not None and len(s)):
        t = _as_segments(target_segments if target_segments is not None else [], "target_segments")
    if q is not None and q.shape != p.shape:
        raise ValueError(f"target must have the shape of source, {p.shape}, got {q.shape}")
    if t is not None and t.shape != s.shape:
        raise ValueError(f"target_segments must have the shape of segments, {s.shape}, got {t.shape}")
    if len(p) + len(s) == 0:
        raise ValueError("source: no handles (give point handles, segments, or both)")
    pair = _first_duplicate(p)
    if pair:
        i, j = pair
        raise ValueError(f"source handles {i} and {j} coincide at {p[i].tolist()} (each source position "
                         f"may carry one handle)")
    if len(s):
        length = np.linalg.norm(s[:, 1] - s[:, 0], axis=1)
        zero = np.flatnonzero(length == 0)
        if zero.size:
            raise ValueError(f"segments: segment {zero[0]} has zero length (both ends at {s[zero[0], 0].tolist()})")
        # the same two ends in either order: each segment with its lexicographically smaller end first
        flip = (s[:, 0, 0] > s[:, 1, 0]) | ((s[:, 0, 0] == s[:, 1, 0]) & (s[:, 0, 1] > s[:, 1, 1]))
        pair = _first_duplicate(np.where(flip[:, None, None], s[:, ::-1], s).reshape(-1, 4))
        if pair:
            i, j = pair
            raise ValueError(f"segments: segments {i} and {j} coincide, from {s[i, 0].tolist()} to "
                             f"{s[i, 1].tolist()} (each source segment may carry one handle)")
        if len(p):
            _, on, _ = _deform.segment_weights(p, s[:, 0], s[:, 1])
            if on.any():
                i, j = (int(x[0]) for x in np.nonzero(on))
                raise ValueError(f"source handle {i} at {p[i].tolist()} lies on segment {j}")
    ctrl = _deform.control_points(p, s)
    centred = ctrl - ctrl.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False) if len(ctrl) > 1 else np.zeros(2)
    scale = max(float(np.abs(ctrl).max()), 1.0)
    distinct = len(np.unique(ctrl, axis=0))
    if method == "affine":
        if distinct < 3:
            raise ValueError(f"source: affine MLS needs at least 3 handles not on one line, got {distinct} distinct "
                             f"control point(s)")
        if sv[1] <= COLLINEAR * max(sv[0], 1e-300) or sv[1] <= 1e-12 * scale:
            raise ValueError(f"source: the {distinct} handles are collinear (their spread off the best line is "
                             f"{sv[1] / max(sv[0], 1e-300):.1e} of their extent, at most {COLLINEAR:g}); affine MLS "
                             f"needs at least 3 handles not on one line (use similarity or rigid, or move a handle "
                             f"off the line)")
    elif distinct < 2:
        raise ValueError(f"source: {method} MLS needs at least 2 distinct handles, got {distinct}")
    return p, q, s, t


def _check_targets(source: FloatArray, segments: FloatArray, target, target_segments):
    """Targets matching validated source handles: (q, t), t None when there are no segments."""
    q = _as_handles(target, "target")
    if q.shape != source.shape:
        raise ValueError(f"target must have the shape of source, {source.shape}, got {q.shape}")
    t = None
    if len(segments):
        if target_segments is None:
            raise ValueError(f"target_segments must be given: there are {len(segments)} source segments")
        t = _as_segments(target_segments, "target_segments")
        if t.shape != segments.shape:
            raise ValueError(f"target_segments must have shape {segments.shape}, got {t.shape}")
    return q, t


def _check_alpha(alpha: float) -> float:
    a = float(alpha)
    if not (np.isfinite(a) and 0 < a <= MAX_ALPHA):
        raise ValueError(f"alpha must be a number in (0, {MAX_ALPHA:g}], got {alpha!r}")
    return a


def _check_step(grid: int) -> int:
    if isinstance(grid, (bool, np.bool_)) or int(grid) != grid or int(grid) < 1:
        raise ValueError(f"grid must be an integer >= 1 (the node spacing in pixels), got {grid!r}")
    return int(grid)


def _eval_points(points) -> FloatArray:
    """Evaluation points as (m, 2) float64, checked; an empty array of any shape is none."""
    if not np.size(points):
        return np.zeros((0, 2))
    return _in_reach(as_points(points, "points", dims=(2,), min_rows=0), "points")


def _warn_fallback(n: int, m: int, alpha: float) -> None:
    """Log that the affine map used the similarity solution at ``n`` of ``m`` points."""
    if n:
        log.warning("affine: the moment matrix is singular at %d of %d points (handles nearly on one line, "
                    "alpha=%g): the similarity map is used there, which shows as islands of it; use method "
                    "'similarity' or 'rigid', or a smaller alpha", n, m, alpha)


# --- forward map ----------------------------------------------------------------------------


class MLSDeformation:
    """The forward MLS map of fixed source handles, precomputed at fixed points.

    Parameters
    ----------
    source : (n, 2) array_like
        Source point handles, (x, y) pixel coordinates, sub-pixel floats allowed.
    points : (m, 2) array_like
        Where the map is evaluated (pixel centres, grid nodes, anything).
    method : {'affine', 'similarity', 'rigid'}, optional
        Default 'rigid'.
    alpha : float, optional
        Weight exponent of point handles, ``w = 1/|p - v|^(2 alpha)`` (default 1).
    segments : (k, 2, 2) array_like, optional
        Source line-segment handles; their weights are the paper's §3 integrals (alpha = 2).

    Examples
    --------
    >>> f = MLSDeformation(p, nodes, method="rigid")   # doctest: +SKIP
    >>> moved = f(q)                                     # doctest: +SKIP
    """

    def __init__(self, source: ArrayLike | None, points: ArrayLike, *, method: str = "rigid", alpha: float = 1.0,
                 segments: ArrayLike | None = None):
        p, _, s, _ = check_handles(source, segments=segments, method=method)
        self.source = p
        self.segments = s
        self.method = method
        self.alpha = _check_alpha(alpha)
        self.points = _eval_points(points)
        self._coef = _deform.MLSCoefficients(self.points, p, method=method, alpha=self.alpha,
                                             p_segments=s if len(s) else None)
        _warn_fallback(self._coef.n_fallback, len(self.points), self.alpha)

    @classmethod
    def from_estimate(cls, source: ArrayLike | None, points: ArrayLike, **kwargs) -> "MLSDeformation":
        """Same as the constructor (scikit-image style name)."""
        return cls(source, points, **kwargs)

    @property
    def nbytes(self) -> int:
        """Memory held by the precomputed coefficients, in bytes."""
        return self._coef.nbytes

    @property
    def n_fallback(self) -> int:
        """Points where the affine moment matrix is singular, which take the similarity map
        (logged as a warning; 0 for similarity and rigid)."""
        return self._coef.n_fallback

    def __call__(self, target: ArrayLike | None, *, target_segments: ArrayLike | None = None) -> FloatArray:
        """Deformed positions ``f(points)`` for the target handles: (m, 2) float64."""
        return self._apply(*_check_targets(self.source, self.segments, target, target_segments))

    def _apply(self, q: FloatArray, t: FloatArray | None) -> FloatArray:
        """:meth:`__call__` for targets already checked by :func:`_check_targets`."""
        return self._coef.apply(q, t)


def mls_transform(points: ArrayLike, source: ArrayLike | None, target: ArrayLike | None, *, method: str = "rigid",
                  alpha: float = 1.0, segments: ArrayLike | None = None,
                  target_segments: ArrayLike | None = None) -> FloatArray:
    """Evaluate the MLS map once at points, without keeping a precomputation.

    Parameters are those of :class:`MLSDeformation` and its call. Returns (m, 2) float64.
    """
    p, q, s, t = check_handles(source, target if target is not None else source, segments=segments,
                               target_segments=target_segments, method=method)
    v = _eval_points(points)
    q = p if q is None else q
    alpha = _check_alpha(alpha)
    f, n_fallback = _deform.deform(v, p, q, method=method, alpha=alpha, p_segments=s if len(s) else None,
                                   q_segments=t if len(s) else None, return_fallback=True)
    _warn_fallback(n_fallback, len(v), alpha)
    return f


__all__.append("mls_transform")


# --- exact inverse: rasterising the deformed grid ------------------------------------------------


@numba.njit(cache=True, error_model="numpy", inline="always")
def _edge(FXf, FYf, n1, n2, o):
    """Edge n1 -> n2 of a triangle of orientation o, in canonical form (lower node index first).

    Returns (x1, y1, dx, dy, s, ylo, yhi, xtop, slope): the triangle's edge function times
    o is s * (dx (py - y1) - dy (px - x1)), computed with the same operations by both
    triangles that share the edge; the edge spans rows ylo <= py < yhi, xtop is the x of
    its upper end (the one at ylo), and slope = dx / dy (0 for a horizontal edge, which is
    on no row).
    """
    if n1 < n2:
        a = n1
        b = n2
        s = o
    else:
        a = n2
        b = n1
        s = -o
    x1 = FXf[a]
    y1 = FYf[a]
    x2 = FXf[b]
    y2 = FYf[b]
    dx = x2 - x1
    dy = y2 - y1
    return x1, y1, dx, dy, s, min(y1, y2), max(y1, y2), x1 if y1 <= y2 else x2, dx / dy if dy != 0.0 else 0.0


@numba.njit(cache=True, error_model="numpy", inline="always")
def _clip_row(lo, hi, py, x1, y1, slope, left, ylo, yhi, xtop, W):
    """Narrow the row's span [lo, hi] by one edge if the edge is on the row.

    x is the edge's crossing of the row, from its canonical form, so the two triangles
    that share the edge see the same x: the one it bounds on the left takes px >= x, the
    other px < x, and every pixel goes to exactly one of them. On the row of the edge's
    upper end (rows are half-open, so the only node an active edge can have on the row)
    x is that node's own x, so that all the edges leaving a node cross its row at the
    same x. Clamped to [-1, W] before rounding (finite but huge coordinates).
    """
    if ylo <= py and py < yhi:
        xc = xtop if py == ylo else x1 + (py - y1) * slope
        xe = math.ceil(min(max(xc, -1.0), float(W)))
        if left:
            lo = max(lo, xe)
        else:
            hi = min(hi, xe - 1)
    return lo, hi


@numba.njit(cache=True, error_model="numpy", inline="always")
def _tri(FXf, FYf, A, B, C, r0, r1, W):
    """A triangle's rows ylo..yhi within the band r0 <= row < r1, twice its signed area,
    its orientation, and whether it can hold a pixel centre (rows and columns in range,
    non-zero area). Bounds are clamped before rounding: finite but huge coordinates must
    not overflow."""
    xa = FXf[A]
    ya = FYf[A]
    xb = FXf[B]
    yb = FYf[B]
    xc = FXf[C]
    yc = FYf[C]
    # rows ymin <= py < ymax (half-open, like the columns)
    ylo = max(math.ceil(max(min(ya, yb, yc), r0 - 1.0)), r0)
    yhi = min(math.ceil(min(max(ya, yb, yc), float(r1))) - 1, r1 - 1)
    ok = yhi >= ylo
    if ok:  # and a pixel column (most triangles of a per-pixel grid hold no pixel centre)
        ok = (max(math.ceil(max(min(xa, xb, xc), -1.0)), 0)
              <= min(math.floor(min(max(xa, xb, xc), float(W))), W - 1))
    area2 = (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)
    ok = ok and area2 != 0.0
    return ok, int(ylo), int(yhi), area2, 1.0 if area2 > 0.0 else -1.0


@numba.njit(cache=True, error_model="numpy", inline="always")
def _affine(bx1, by1, bdx, bdy, bsg, cx1, cy1, cdx, cdy, csg, area2, sxa, sya, sxb, syb, sxc, syc):
    """The triangle's backward map, source = M (px, py) + K, from its barycentric coordinates:
    la from edge BC, lb from edge CA (canonical forms), lc = 1 - la - lb; (sxa, sya) ... are
    the source positions of its nodes A, B, C."""
    inv_area = 1.0 / abs(area2)
    la_x = -bsg * bdy * inv_area
    la_y = bsg * bdx * inv_area
    la_0 = bsg * (bdy * bx1 - bdx * by1) * inv_area
    lb_x = -csg * cdy * inv_area
    lb_y = csg * cdx * inv_area
    lb_0 = csg * (cdy * cx1 - cdx * cy1) * inv_area
    mxx = la_x * (sxa - sxc) + lb_x * (sxb - sxc)
    mxy = la_y * (sxa - sxc) + lb_y * (sxb - sxc)
    mx0 = la_0 * (sxa - sxc) + lb_0 * (sxb - sxc) + sxc
    myx = la_x * (sya - syc) + lb_x * (syb - syc)
    myy = la_y * (sya - syc) + lb_y * (syb - syc)
    my0 = la_0 * (sya - syc) + lb_0 * (syb - syc) + syc
    return mxx, mxy, mx0, myx, myy, my0


@numba.njit(cache=True, error_model="numpy", inline="always")
def _split_span(py_i, lo, split, hi, ra, rb, ax, ay, sa, sb, bx, by, tri_flipped, map_x, map_y, count, flipped):
    """Pixels lo..hi of row py_i, covered by two triangles of one orientation side by side:
    lo..split-1 take the map (ra + ax px, rb + ay px), split..hi (sa + bx px, sb + by px).
    The first triangle at a pixel sets its source position, a later one only replaces a
    flipped one by an unflipped one; every triangle counts (saturating at 65535). One loop
    with a select, not two short ones: their exits are what a row costs. The indices are
    unsigned (they are never negative here): numba then skips its negative-index wraparound
    on each of the four arrays, which took 7 % of the raster at step 5."""
    r = np.uintp(py_i)
    for px_s in range(lo, hi + 1):
        px_i = np.uintp(px_s)
        c = count[r, px_i]
        if c == 0 or (flipped[r, px_i] and not tri_flipped):
            px = float(px_s)
            left = px_s < split
            r0 = ra if left else sa
            r1 = rb if left else sb
            m0 = ax if left else bx
            m1 = ay if left else by
            map_x[r, px_i] = r0 + m0 * px
            map_y[r, px_i] = r1 + m1 * px
            flipped[r, px_i] = tri_flipped
        if c < 65535:
            count[r, px_i] = c + 1


@numba.njit(cache=True, error_model="numpy", inline="always")
def _span(py_i, lo, hi, rx, ry, mxx, myx, tri_flipped, map_x, map_y, count, flipped):
    """Pixels lo..hi of row py_i, covered by one triangle (:func:`_split_span` with one map;
    the selects cost nothing measurable)."""
    _split_span(py_i, lo, hi + 1, hi, rx, ry, mxx, myx, rx, ry, mxx, myx, tri_flipped, map_x, map_y, count, flipped)


@numba.njit(inline="always", cache=True)
def _clip_edge(lo, hi, py, e, W):
    """:func:`_clip_row` by an edge from :func:`_edge`: the inside,
    s (dx (py - y1) - dy (px - x1)) >= 0, lies at larger px (a left boundary) where s dy < 0."""
    return _clip_row(lo, hi, py, e[0], e[1], e[8], e[4] * e[3] < 0.0, e[5], e[6], e[7], W)


@numba.njit(inline="always", cache=True)
def _tri_row(py_i, e1, e2, e3, ready, m, area2, corners, tri_flipped, map_x, map_y, count, flipped):
    """Fill row ``py_i`` of the triangle with edges e1 -> e2 -> e3 (A->B, B->C, C->A) and source
    corners ``corners`` (A, B, C as x, y pairs). Its affine map ``m`` is set up at its first row
    with pixels (``ready``); returns the two for the next row."""
    W = count.shape[1]
    py = float(py_i)
    lo, hi = _clip_edge(0, W - 1, py, e1, W)
    lo, hi = _clip_edge(lo, hi, py, e2, W)
    lo, hi = _clip_edge(lo, hi, py, e3, W)
    if lo <= hi:
        if not ready:
            m = _affine(e2[0], e2[1], e2[2], e2[3], e2[4], e3[0], e3[1], e3[2], e3[3], e3[4], area2,
                        corners[0], corners[1], corners[2], corners[3], corners[4], corners[5])
            ready = True
        mxx, mxy, mx0, myx, myy, my0 = m
        _span(py_i, lo, hi, mxy * py + mx0, myy * py + my0, mxx, myx, tri_flipped, map_x, map_y, count, flipped)
    return ready, m


@numba.njit(inline="always", cache=True)
def _convex(FXf, FYf, n00, n10, n11, n01):
    """Whether n00 and n11 lie strictly on opposite sides of the line n10 -> n01: with the
    cell's two triangles of one orientation (n10 and n01 on opposite sides of the diagonal
    n00 -> n11) the cell is then a convex quadrilateral, and a row meets it in one span."""
    xa = FXf[n10]
    ya = FYf[n10]
    ux = FXf[n01] - xa
    uy = FYf[n01] - ya
    c1 = ux * (FYf[n00] - ya) - uy * (FXf[n00] - xa)
    c2 = ux * (FYf[n11] - ya) - uy * (FXf[n11] - xa)
    return c1 * c2 < 0.0


@numba.njit(cache=True, error_model="numpy")
def _affine_called(bx1, by1, bdx, bdy, bsg, cx1, cy1, cdx, cdy, csg, area2, sxa, sya, sxb, syb, sxc, syc):
    """:func:`_affine`, called rather than inlined into numba's IR (LLVM still inlines it): two
    inlined copies in :func:`_cell_rows` trip the array analysis of the parallel kernel (an
    assertion on tuple shapes, numba 0.68)."""
    return _affine(bx1, by1, bdx, bdy, bsg, cx1, cy1, cdx, cdy, csg, area2, sxa, sya, sxb, syb, sxc, syc)


@numba.njit(inline="always", cache=True)
def _cell_rows(ylo0, yhi0, ylo1, yhi1, ea, eb, ec, ed, ee, eg, area0, area1, corners0, corners1, fl,
               map_x, map_y, count, flipped):
    """Both triangles of a convex cell of one orientation, row by row: the row's span from
    the cell's four sides, split at the diagonal's crossing. The same crossings, rounding
    and order of triangles on a pixel as :func:`_tri_row` for each triangle (identical
    maps), with one span per row instead of two."""
    W = count.shape[1]
    mxx0, mxy0, mx00, myx0, myy0, my00 = _affine_called(
        eb[0], eb[1], eb[2], eb[3], eb[4], ec[0], ec[1], ec[2], ec[3], ec[4], area0,
        corners0[0], corners0[1], corners0[2], corners0[3], corners0[4], corners0[5])
    mxx1, mxy1, mx01, myx1, myy1, my01 = _affine_called(
        ee[0], ee[1], ee[2], ee[3], ee[4], eg[0], eg[1], eg[2], eg[3], eg[4], area1,
        corners1[0], corners1[1], corners1[2], corners1[3], corners1[4], corners1[5])
    m0 = (mxx0, mxy0, mx00, myx0, myy0, my00)
    m1 = (mxx1, mxy1, mx01, myx1, myy1, my01)
    t0_right = ec[4] * ec[3] < 0.0  # the diagonal bounds triangle 0 on its left
    for py_i in range(min(ylo0, ylo1), max(yhi0, yhi1) + 1):
        py = float(py_i)
        lo, hi = _clip_edge(0, W - 1, py, ea, W)
        lo, hi = _clip_edge(lo, hi, py, eb, W)
        lo, hi = _clip_edge(lo, hi, py, ee, W)
        lo, hi = _clip_edge(lo, hi, py, eg, W)
        if lo > hi:
            continue
        in0 = ylo0 <= py_i and py_i <= yhi0
        in1 = ylo1 <= py_i and py_i <= yhi1
        ra = mxy0 * py + mx00
        rb = myy0 * py + my00
        sa = mxy1 * py + mx01
        sb = myy1 * py + my01
        if ec[5] <= py and py < ec[6]:  # the diagonal is on the row: _clip_row's crossing
            xc = ec[7] if py == ec[5] else ec[0] + (py - ec[1]) * ec[8]
            split = min(max(math.ceil(min(max(xc, -1.0), float(W))), lo), hi + 1)
            if t0_right:
                _split_span(py_i, lo, split, hi, sa, sb, mxx1, myx1, ra, rb, mxx0, myx0, fl, map_x, map_y, count,
                            flipped)
            else:
                _split_span(py_i, lo, split, hi, ra, rb, mxx0, myx0, sa, sb, mxx1, myx1, fl, map_x, map_y, count,
                            flipped)
        elif in0 and not in1:
            _span(py_i, lo, hi, ra, rb, mxx0, myx0, fl, map_x, map_y, count, flipped)
        elif in1 and not in0:
            _span(py_i, lo, hi, sa, sb, mxx1, myx1, fl, map_x, map_y, count, flipped)
        else:  # both triangles on a row the diagonal is not on (a tie at a node's row): one by one
            _tri_row(py_i, ea, eb, ec, True, m0, area0, corners0, fl, map_x, map_y, count, flipped)
            _tri_row(py_i, ed, ee, eg, True, m1, area1, corners1, fl, map_x, map_y, count, flipped)


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _raster_kernel(FXf, FYf, nx, ny, x0, y0, step, row_lo, row_hi, nbands, n_threads, map_x, map_y, count, flipped):
    H, W = count.shape
    # each thread takes the next band of rows not yet taken (kernels.parallel): a deformation
    # that gathers the image in some rows, or a core the host slows, no longer leaves the
    # other thread waiting at the end
    claimed = np.zeros(1, np.int64)
    for _ in numba.prange(n_threads):
        while True:
            band = fetch_add(claimed, 0, 1)
            if band >= nbands:
                break
            r0 = band * H // nbands
            r1 = (band + 1) * H // nbands
            if r1 <= r0:
                continue
            # each band owns its rows: no triangle yet, not flipped, no source position (-1), all
            # set here, in one pass that also brings the rows into this core's cache (unsigned
            # indices: see _split_span)
            for rs in range(r0, r1):
                r = np.uintp(rs)
                for cs in range(W):
                    c = np.uintp(cs)
                    count[r, c] = 0
                    flipped[r, c] = False
                    map_x[r, c] = -1.0
                    map_y[r, c] = -1.0
            for j in range(ny - 1):
                if row_hi[j] < r0 or row_lo[j] > r1 - 1:
                    continue
                for i in range(nx - 1):
                    # the cell's two triangles, in one loop over their rows: triangle 0 is
                    # n00 -> n10 -> n11, triangle 1 n00 -> n11 -> n01 (edges A->B, B->C, C->A).
                    # On each row triangle 0 comes before triangle 1, so every pixel sees the
                    # triangles in row-major source order, as if they were rasterised one by one
                    n00 = j * nx + i
                    n10 = n00 + 1
                    n01 = n00 + nx
                    n11 = n01 + 1
                    ok0, ylo0, yhi0, area0, o0 = _tri(FXf, FYf, n00, n10, n11, r0, r1, W)
                    ok1, ylo1, yhi1, area1, o1 = _tri(FXf, FYf, n00, n11, n01, r0, r1, W)
                    if not (ok0 or ok1):
                        continue
                    if not ok0:
                        ylo0, yhi0 = r1, r0 - 1
                    if not ok1:
                        ylo1, yhi1 = r1, r0 - 1
                    ea = _edge(FXf, FYf, n00, n10, o0)  # (x1, y1, dx, dy, sign, ylo, yhi, xtop, slope)
                    eb = _edge(FXf, FYf, n10, n11, o0)
                    ec = _edge(FXf, FYf, n11, n00, o0)
                    ed = _edge(FXf, FYf, n00, n11, o1)  # ec with the other orientation
                    ee = _edge(FXf, FYf, n11, n01, o1)
                    eg = _edge(FXf, FYf, n01, n00, o1)
                    fl0 = area0 < 0.0
                    fl1 = area1 < 0.0
                    sx0 = x0 + step * i  # source position of n00
                    sy0 = y0 + step * j
                    corners0 = (sx0, sy0, sx0 + step, sy0, sx0 + step, sy0 + step)  # n00, n10, n11
                    corners1 = (sx0, sy0, sx0 + step, sy0 + step, sx0, sy0 + step)  # n00, n11, n01
                    if ok0 and ok1 and o0 == o1 and _convex(FXf, FYf, n00, n10, n11, n01):
                        # the common case: one loop over the cell's rows, each split at the diagonal
                        _cell_rows(ylo0, yhi0, ylo1, yhi1, ea, eb, ec, ed, ee, eg, area0, area1, corners0, corners1,
                                   fl0, map_x, map_y, count, flipped)
                        continue
                    ready0 = False  # the affine maps, set up at each triangle's first row with pixels
                    ready1 = False
                    m0 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                    m1 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                    for py_i in range(min(ylo0, ylo1), max(yhi0, yhi1) + 1):
                        if ylo0 <= py_i and py_i <= yhi0:
                            ready0, m0 = _tri_row(py_i, ea, eb, ec, ready0, m0, area0, corners0, fl0,
                                                  map_x, map_y, count, flipped)
                        if ylo1 <= py_i and py_i <= yhi1:
                            ready1, m1 = _tri_row(py_i, ed, ee, eg, ready1, m1, area1, corners1, fl1,
                                                  map_x, map_y, count, flipped)


#: exact_inverse moves nodes farther than this from the origin (px) in to this distance
_FAR_NODE = 1e12


@numba.njit(cache=True)
def _node_extents(fx, fy):
    """Per grid row of cells, the lowest and highest node y; whether all nodes are finite; the
    largest |coordinate| (one pass instead of a dozen numpy reductions per warp). Serial: about
    2 ns a node, less than waking the second thread costs (about 40 us with libgomp's passive
    wait) up to grids of some 50k nodes, and 2 ms at a per-pixel 1024^2 grid."""
    ny, nx = fx.shape
    rmin = np.empty(ny)
    rmax = np.empty(ny)
    rok = np.empty(ny, np.bool_)
    rbig = np.empty(ny)
    for j in range(ny):
        a = np.inf
        b = -np.inf
        ok = True
        big = 0.0
        for i in range(nx):
            x = fx[j, i]
            y = fy[j, i]
            ok &= (abs(x) < np.inf) & (abs(y) < np.inf)  # False for NaN too
            big = max(big, abs(x), abs(y))
            a = min(a, y)
            b = max(b, y)
        rmin[j] = a
        rmax[j] = b
        rok[j] = ok
        rbig[j] = big
    return np.minimum(rmin[:-1], rmin[1:]), np.maximum(rmax[:-1], rmax[1:]), rok.all(), rbig.max()


def _pull_in(fx: FloatArray, fy: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Nodes farther than ``_FAR_NODE`` from the origin, moved in to that distance along their direction.

    The raster's arithmetic involves products of two node coordinates and its edge
    crossings are anchored at an edge's first node: far nodes (finite, but 1e150 px away)
    would overflow a triangle's area to inf and its map to NaN, and anchors 1e16 px away
    keep no digit below a pixel. At 1e12 px, an edge from a node within 32767 px of the
    origin turns by less than 5e-8 rad (2e-3 px across such an image) and an anchor keeps
    about 1e-4 px. (An edge between two far nodes moves, though: its triangle's shape is
    not kept.)
    """
    r = np.hypot(fx, fy)
    s = np.where(r > _FAR_NODE, _FAR_NODE / np.maximum(r, _FAR_NODE), 1.0)
    return fx * s, fy * s


def exact_inverse(fx: FloatArray, fy: FloatArray, shape: tuple[int, int], *, x0: float, y0: float,
                  step: float, out: tuple | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, BoolArray]:
    """Invert a forward map sampled on a regular grid by rasterising its deformed triangles.

    Parameters
    ----------
    fx, fy : (ny, nx) float64 ndarray
        Deformed positions of the source nodes ``(x0 + i step, y0 + j step)``; must be
        finite. Nodes farther than 1e12 px from the origin are moved in to that distance
        along their direction, which keeps the arithmetic finite; where a triangle has
        at most one such node the maps stay within about 2e-3 px of the limit.
    shape : (H, W)
        Output size; output pixel ``(r, c)`` sits at ``(x, y) = (c, r)``.
    x0, y0, step : float
        Source grid origin and spacing.

    Returns
    -------
    map_x, map_y : (H, W) float32 ndarray
        Source position of every covered output pixel (-1 where uncovered).
    count : (H, W) uint16 ndarray
        Number of deformed triangles covering each pixel (0 uncovered, 1 regular, more
        in fold-overs); exact thanks to the half-open scanline rule.
    flipped : (H, W) bool ndarray
        True where the chosen triangle is flipped (det J < 0).

    Other parameters
    ----------------
    out : tuple of 4 ndarrays, optional
        The four arrays returned, of the shapes and dtypes above, overwritten and
        returned (for repeated updates without new allocations).
    """
    fx = np.ascontiguousarray(fx, np.float64)
    fy = np.ascontiguousarray(fy, np.float64)
    if fx.shape != fy.shape or fx.ndim != 2 or min(fx.shape) < 2:
        raise ValueError(f"fx and fy must be equal (ny, nx) arrays with ny, nx >= 2, got {fx.shape}, {fy.shape}")
    lo, hi, finite, reach = _node_extents(fx, fy)
    if not finite:
        raise ValueError("fx and fy must be finite")
    if reach > _FAR_NODE:
        fx, fy = _pull_in(fx, fy)
        lo, hi, _, _ = _node_extents(fx, fy)
    H, W = (int(v) for v in shape)
    ny, nx = fx.shape
    layout = _map_layout(H, W)
    if out is None:
        out = tuple(np.empty(s, d) for s, d in layout)
    if len(out) != 4 or any(a.shape != s or a.dtype != d or not a.flags.c_contiguous
                            for a, (s, d) in zip(out, layout)):
        raise ValueError("out: 4 C-contiguous arrays of " + ", ".join(f"{s} {np.dtype(d).name}" for s, d in layout))
    map_x, map_y, count, flipped = out
    # bands of at most 64 rows (their rows stay in one core's cache), at least 4 per thread
    n_threads = numba.get_num_threads()
    nbands = max(1, min(H, max(4 * n_threads, -(-H // 64))))
    _raster_kernel(fx.ravel(), fy.ravel(), nx, ny, float(x0), float(y0), float(step), lo, hi, nbands, n_threads,
                   map_x, map_y, count, flipped)
    return map_x, map_y, count, flipped


def _map_layout(H: int, W: int) -> tuple:
    """Shapes and dtypes of :func:`exact_inverse`'s four outputs."""
    return ((H, W), np.float32), ((H, W), np.float32), ((H, W), np.uint16), ((H, W), np.bool_)


# --- swap: bilinear upsampling of a grid map -----------------------------------------------------


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _upsample_kernel(gx, gy, step, map_x, map_y):
    H, W = map_x.shape
    ny, nx = gx.shape
    inv = 1.0 / step
    for r in numba.prange(H):
        t = r * inv
        j = min(int(t), ny - 2)
        ty = t - j
        for c in range(W):
            s = c * inv
            i = min(int(s), nx - 2)
            tx = s - i
            a = (1.0 - tx) * gx[j, i] + tx * gx[j, i + 1]
            b = (1.0 - tx) * gx[j + 1, i] + tx * gx[j + 1, i + 1]
            map_x[r, c] = (1.0 - ty) * a + ty * b
            a = (1.0 - tx) * gy[j, i] + tx * gy[j, i + 1]
            b = (1.0 - tx) * gy[j + 1, i] + tx * gy[j + 1, i + 1]
            map_y[r, c] = (1.0 - ty) * a + ty * b


def upsample(gx: FloatArray, gy: FloatArray, shape: tuple[int, int], step: int) -> tuple[FloatArray, FloatArray]:
    """Bilinear interpolation of a map given at nodes ``(i step, j step)`` to every pixel.

    The grid must reach the last pixel: ``(nx - 1) step >= W - 1`` and likewise in y.
    Returns float32 ``(H, W)`` maps.
    """
    H, W = shape
    ny, nx = gx.shape
    if (nx - 1) * step < W - 1 or (ny - 1) * step < H - 1 or nx < 2 or ny < 2:
        raise ValueError(f"a ({ny}, {nx}) grid of step {step} does not cover {shape}")
    map_x = np.empty((H, W), np.float32)
    map_y = np.empty((H, W), np.float32)
    _upsample_kernel(np.ascontiguousarray(gx, np.float64), np.ascontiguousarray(gy, np.float64), float(step),
                     map_x, map_y)
    return map_x, map_y


__all__ += ["upsample", "covering_map"]


# --- backward maps ----------------------------------------------------------------------------


@dataclass
class BackwardMap:
    """A backward map for ``cv2.remap``: ``dst[r, c] = src(map_y[r, c], map_x[r, c])``.

    Attributes
    ----------
    map_x, map_y : (H, W) float32 ndarray
        Source coordinates (x = column, y = row) of each output pixel.
    count : (H, W) uint16 ndarray
        Deformed triangles covering each pixel (``exact``); 1 everywhere for ``swap``.
    flipped : (H, W) bool ndarray
        True where the pixel's source triangle is flipped (``exact``).
    """

    map_x: np.ndarray
    map_y: np.ndarray
    count: np.ndarray
    flipped: np.ndarray

    @property
    def covered(self) -> BoolArray:
        """Pixels that have a source position."""
        return self.count > 0

    @property
    def regular(self) -> BoolArray:
        """Pixels covered exactly once by an unflipped triangle (away from fold-overs)."""
        return (self.count == 1) & ~self.flipped


def _axis(n: int, step: int, margin: int) -> FloatArray:
    """Node coordinates from -margin*step to at least (n - 1) + margin*step."""
    k = max(-(-(n - 1) // step) + 2 * margin, 1)  # cells (at least one: a 1-px side needs two nodes)
    return -margin * step + step * np.arange(k + 1, dtype=np.float64)


class ImageWarper:
    """MLS warps of one image size: precompute once from the source handles, warp for any targets.

    Parameters
    ----------
    shape : (H, W) or (H, W, C)
        Image size (a trailing channel count is ignored).
    source : (n, 2) array_like or None
        Source point handles, (x, y) pixels; may lie outside the image.
    method : {'affine', 'similarity', 'rigid'}, optional
        Default 'rigid'.
    alpha : float, optional
        Weight exponent (default 1).
    segments : (k, 2, 2) array_like, optional
        Source line-segment handles.
    grid : int, optional
        Node spacing in pixels (default 1, every pixel).
    inverse : {'exact', 'swap'}, optional
        How the backward map is made (default 'exact', see the module docstring).
        ``swap`` cannot precompute (its source handles are the targets).
    precompute : {'auto', True, False}, optional
        Keep the target-independent coefficients of every node (``exact`` only). 'auto'
        (default) does so while they take at most ``PRECOMPUTE_BYTES`` (coarse grids, the
        interactive case); for per-pixel grids of large images evaluating the map afresh
        at each update is faster than streaming hundreds of MB of coefficients.
    margin : int, optional
        Cells of the source grid outside the image on each side (``exact`` only, default
        1). Output pixels beyond the deformed grid have no source position in
        :meth:`map`; :meth:`warp` with a border mode other than 'constant' gives them
        one with :func:`covering_map`.

    Notes
    -----
    A warper reuses its buffers from one :meth:`warp` to the next (the results are fresh
    arrays): use one warper per thread.
    """

    def __init__(self, shape: Sequence[int], source: ArrayLike | None, *, method: str = "rigid",
                 alpha: float = 1.0, segments: ArrayLike | None = None, grid: int = 1, inverse: str = "exact",
                 precompute: bool | str = "auto", margin: int = 1):
        if len(shape) < 2 or int(shape[0]) < 1 or int(shape[1]) < 1:
            raise ValueError(f"shape must be (H, W) with H, W >= 1, got {tuple(shape)}")
        self.shape = (int(shape[0]), int(shape[1]))
        if max(self.shape) >= _MAX_SIDE:
            raise ValueError(f"shape: OpenCV's remap needs sides below {_MAX_SIDE}, got {self.shape}")
        if inverse not in INVERSES:
            raise ValueError(f"inverse must be one of {', '.join(INVERSES)}, got {inverse!r}")
        self.inverse = inverse
        self.step = _check_step(grid)
        self.method = method
        self.alpha = _check_alpha(alpha)
        p, _, s, _ = check_handles(source, segments=segments, method=method)
        self.source, self.segments = p, s
        H, W = self.shape
        if isinstance(margin, bool) or int(margin) != margin or margin < 1:
            raise ValueError(f"margin must be an integer >= 1 (grid cells), got {margin!r}")
        self.margin = int(margin)
        if inverse == "exact":
            self.x = _axis(W, self.step, self.margin)
            self.y = _axis(H, self.step, self.margin)
        else:
            self.x = _axis(W, self.step, 0)
            self.y = _axis(H, self.step, 0)
        nodes = np.stack(np.meshgrid(self.x, self.y), axis=-1).reshape(-1, 2)
        self.nodes = nodes
        if precompute not in ("auto", True, False):
            raise ValueError(f"precompute must be 'auto', True or False, got {precompute!r}")
        n_ctrl = len(p) + 2 * len(s)
        if precompute == "auto":
            # stored coefficients pay off while they stay small; beyond that, reading them
            # back costs more memory traffic than computing the map again
            precompute = nodes.shape[0] * n_ctrl * 24 <= PRECOMPUTE_BYTES
        self.precomputed = bool(precompute) and inverse == "exact"
        self._forward = (MLSDeformation(p, nodes, method=method, alpha=self.alpha, segments=s)
                         if self.precomputed else None)
        #: grid nodes where the affine map takes the similarity solution (see MLSDeformation.n_fallback):
        #: known at once when precomputed, else after the first update (None until then); with
        #: inverse='swap' that of the last update (its handles are the targets)
        self.n_fallback = self._forward.n_fallback if self.precomputed else None
        self._log_fallback = True  # covering_map's helper warpers leave the warning to their warper
        self._buffers = None  # reused by warp(); map() returns fresh arrays
        self._scratch = {}  # remap's staging images, reused by warp()

    def _forward_map(self, q, t):
        """f at the grid nodes, (ny, nx, 2): from the precomputation, or evaluated afresh."""
        if self._forward is not None:
            f = self._forward._apply(q, t)  # q, t checked by _targets
        else:
            f, n = _deform.deform(self.nodes, self.source, q, method=self.method, alpha=self.alpha,
                                  p_segments=self.segments if len(self.segments) else None, q_segments=t,
                                  return_fallback=True)
            self._record_fallback(n)
        return f.reshape(self.y.size, self.x.size, 2)

    def _record_fallback(self, n: int) -> None:
        """Keep an update's fallback count; log it when there were none before (the exact map's
        count depends on the source handles only, swap's on the targets)."""
        if n and not self.n_fallback and self._log_fallback:
            _warn_fallback(n, len(self.nodes), self.alpha)
        self.n_fallback = n

    def _targets(self, target, target_segments):
        return _check_targets(self.source, self.segments, target, target_segments)

    def forward(self, target: ArrayLike | None, *, target_segments: ArrayLike | None = None) -> FloatArray:
        """Deformed grid nodes: ``(ny, nx, 2)`` positions ``f(x[i], y[j])`` (``exact`` only)."""
        if self.inverse != "exact":
            raise ValueError("forward: inverse='swap' has no forward grid")
        q, t = self._targets(target, target_segments)
        return self._forward_map(q, t)

    def map(self, target: ArrayLike | None, *, target_segments: ArrayLike | None = None) -> BackwardMap:
        """The backward map for the target handles.

        Parameters
        ----------
        target : (n, 2) array_like
            Target point handles.
        target_segments : (k, 2, 2) array_like, optional
            Target segments (required when there are source segments).

        Returns
        -------
        BackwardMap
        """
        return self._map(target, target_segments, out=None)

    def _map(self, target, target_segments, *, out):
        q, t = self._targets(target, target_segments)
        H, W = self.shape
        if self.inverse == "exact":
            f = self._forward_map(q, t)
            ma, mb, count, flipped = exact_inverse(f[..., 0], f[..., 1], self.shape, x0=self.x[0], y0=self.y[0],
                                                   step=self.step, out=out)
            return BackwardMap(ma, mb, count, flipped)
        # swap: the MLS map from q to p, at the output nodes; the targets are its handles
        try:
            check_handles(q, self.source, segments=t if t is not None else None,
                          target_segments=self.segments if len(self.segments) else None, method=self.method)
        except ValueError as exc:
            raise ValueError("target: inverse='swap' needs targets that can serve as the handles of the reverse "
                             f"map: {str(exc).replace('source', 'target')}") from None
        g, n = _deform.deform(self.nodes, q, self.source, method=self.method, alpha=self.alpha, p_segments=t,
                              q_segments=self.segments if len(self.segments) else None, return_fallback=True)
        self._record_fallback(n)
        g = g.reshape(self.y.size, self.x.size, 2)
        if self.step == 1:
            mx = np.ascontiguousarray(g[:H, :W, 0], np.float32)
            my = np.ascontiguousarray(g[:H, :W, 1], np.float32)
        else:
            mx, my = upsample(g[..., 0], g[..., 1], self.shape, self.step)
        return BackwardMap(mx, my, np.ones((H, W), np.uint16), np.zeros((H, W), np.bool_))

    def warp(self, image: np.ndarray, target: ArrayLike | None, *, target_segments: ArrayLike | None = None,
             interpolation: str = "linear", border: str = "constant", fill=None) -> np.ndarray:
        """Warp ``image`` (of this warper's size) to the target handles; see :func:`remap`.

        With ``inverse='exact'`` and a border mode other than 'constant' the map is
        :func:`covering_map`'s, so that the border mode reaches every output pixel, as in
        :func:`warp_image`.
        """
        image = np.asarray(image)
        if image.shape[:2] != self.shape:
            raise ValueError(f"image has size {image.shape[:2]}, the warper was built for {self.shape}")
        if self.inverse != "exact":
            bmap = self._map(target, target_segments, out=None)
        elif border != "constant":
            # a border mode reads the source beyond the image: every output pixel needs a source
            # position, also those beyond this warper's margin (made afresh, a few ms more)
            bmap = covering_map(self, target, target_segments=target_segments)
        else:
            # the map is used at once and not returned: this warper's buffers are reused
            # (fresh arrays of this size each update cost more than the raster on some
            # machines, in page faults), and so are remap's staging images
            if self._buffers is None:
                self._buffers = tuple(np.empty(s, d) for s, d in _map_layout(*self.shape))
            bmap = self._map(target, target_segments, out=self._buffers)
        return _remap(image, bmap, interpolation=interpolation, border=border, fill=fill, scratch=self._scratch)


# --- remap -----------------------------------------------------------------------------------


def parse_fill(value, channels: int) -> tuple[float, ...] | None:
    """A fill colour as a tuple of channel values, or None for "transparent".

    Accepts None / "auto" (transparent for 4-channel images, white otherwise),
    "transparent", "none", a name "white" / "black", "#rrggbb[aa]", "r,g,b[,a]"
    (0-255), a number (grey; opaque on an RGBA image) or a sequence of numbers.
    """
    if value is None or (isinstance(value, str) and value.strip().lower() == "auto"):
        return None if channels == 4 else (255.0,) * max(channels, 1)
    if isinstance(value, str):
        v = value.strip().lower()
        if v in ("transparent", "none"):
            return None
        named = {"white": (255, 255, 255), "black": (0, 0, 0), "grey": (128, 128, 128), "gray": (128, 128, 128)}
        if v in named:
            rgb = named[v]
        elif v.startswith("#") and len(v) in (7, 9):
            try:
                rgb = tuple(int(v[i:i + 2], 16) for i in range(1, len(v), 2))
            except ValueError:
                raise ValueError(f"fill: {value!r} is not a #rrggbb or #rrggbbaa colour") from None
        else:
            try:
                rgb = tuple(float(x) for x in v.split(","))
            except ValueError:
                raise ValueError(f"fill: {value!r} is not a colour (use 'transparent', 'white', '#rrggbb', "
                                 f"'r,g,b' or 'r,g,b,a')") from None
        values = tuple(float(x) for x in rgb)
    elif np.isscalar(value):
        values = (float(value),)
    else:
        values = tuple(float(x) for x in value)
    if not all(np.isfinite(values)) or not values:
        raise ValueError(f"fill must be finite channel values, got {value!r}")
    if len(values) == 1:  # a grey level: opaque on an image with alpha
        values = values * 3 + (255.0,) if channels == 4 else values * channels
    if channels in (1, 3) and len(values) == 4:
        if values[3] < 255:
            return None if values[3] == 0 else values  # alpha requested: handled by the caller
        values = values[:3]
    if channels == 1 and len(values) == 3:
        values = (0.299 * values[0] + 0.587 * values[1] + 0.114 * values[2],)
    if channels == 4 and len(values) == 3:
        values = values + (255.0,)
    if len(values) != channels and not (channels in (1, 3) and len(values) == 4):
        raise ValueError(f"fill has {len(values)} value(s) for an image with {channels} channel(s)")
    return values


def _cv_flags(cv2, interpolation: str, border: str) -> tuple[int, int]:
    interp = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC,
              "lanczos": cv2.INTER_LANCZOS4}
    borders = {"constant": cv2.BORDER_CONSTANT, "replicate": cv2.BORDER_REPLICATE, "reflect": cv2.BORDER_REFLECT,
               "reflect101": cv2.BORDER_REFLECT_101, "wrap": cv2.BORDER_WRAP}
    if interpolation not in interp:
        raise ValueError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {interpolation!r}")
    if border not in borders:
        raise ValueError(f"border must be one of {', '.join(BORDERS)}, got {border!r}")
    return interp[interpolation], borders[border]


def remap(image: np.ndarray, bmap: BackwardMap, *, interpolation: str = "linear", border: str = "constant",
          fill=None) -> np.ndarray:
    """Apply a backward map with ``cv2.remap``.

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray
        uint8, uint16 or float32 image, C in 1, 3, 4 (4 = with alpha, last channel).
    bmap : BackwardMap
        Same (H, W) as the output.
    interpolation : {'nearest', 'linear', 'cubic', 'lanczos'}, optional
        Default 'linear'.
    border : {'constant', 'replicate', 'reflect', 'reflect101', 'wrap'}, optional
        How source positions outside the image are read (default 'constant': the fill).
        Pixels the map leaves uncovered take the fill whatever the border mode: an
        ``exact`` map of :class:`ImageWarper` has source positions up to ``margin`` grid
        cells outside the image; :meth:`ImageWarper.warp`, :func:`warp_image` and
        ``mlspipe warp`` with another mode use :func:`covering_map`, which gives the
        pixels beyond it source positions from a coarse grid with a wide margin.
        ``swap`` maps every output pixel.
    fill : optional
        Colour of pixels outside the source image and of pixels no deformed triangle
        covers; see :func:`parse_fill`. Default: transparent for images with alpha, white
        otherwise. "transparent" on an image without alpha adds an alpha channel. Colours
        are given in 8-bit units (0-255) and scaled to uint16 or float32 ([0, 1]) images.

    Returns
    -------
    ndarray
        Same dtype; same channels (plus alpha when a transparent fill was asked for an
        image without one). Images with alpha are interpolated premultiplied, so no
        dark fringe appears where they are transparent.
    """
    return _remap(image, bmap, interpolation=interpolation, border=border, fill=fill, scratch=None)


def _staging(scratch: dict | None, key: str, shape: tuple, dtype) -> np.ndarray:
    """A work image of this shape and dtype: kept in ``scratch`` (a warper's) for the next call."""
    if scratch is None:
        return np.empty(shape, dtype)
    buf = scratch.get(key)
    if buf is None or buf.shape != shape or buf.dtype != dtype:
        buf = scratch[key] = np.empty(shape, dtype)
    return buf


@numba.njit(parallel=True, cache=True)
def _premultiply_kernel(src, top, out):
    """(H, W, C) image, C in 1, 3, 4, to float32 (H, W, 4) with its colour times alpha / top:
    one pass instead of numpy's astype, divide and multiply (and the alpha channel added
    for C < 4, opaque). Rounds as numpy does in float32: c * (alpha / top)."""
    H, W, C = src.shape
    t = np.float32(top)
    for r in numba.prange(H):
        for c in range(W):
            a = np.float32(src[r, c, 3]) if C == 4 else t
            s = a / t
            for k in range(3):
                out[r, c, k] = np.float32(src[r, c, k if C > 1 else 0]) * s
            out[r, c, 3] = a


@numba.njit(cache=True, inline="always")
def _store(x, integer, t, big):
    """One output channel value: integer dtypes rounded half to even and clipped to [0, t];
    float32 freed of NaN and infinities as by np.nan_to_num."""
    if integer:
        return min(max(np.rint(x), np.float32(0.0)), t)
    if x != x:
        return np.float32(0.0)
    return min(max(x, -big), big)


@numba.njit(parallel=True, cache=True)
def _unpremultiply_kernel(res, top, covered, use_mask, colour, integer, out):
    """cv2.remap's premultiplied float32 (H, W, 4) result back to straight alpha in ``out``
    (the image's dtype): alpha clipped to [0, top], colour times top / alpha (0 where alpha
    is 0), ``colour`` where ``covered`` is False (with ``use_mask``), then :func:`_store`.
    The float32 arithmetic of the numpy expressions it replaces, in one pass."""
    H, W = res.shape[:2]
    t = np.float32(top)
    big = np.float32(3.4028234663852886e38)
    zero = np.float32(0.0)
    for r in numba.prange(H):
        for c in range(W):
            a = res[r, c, 3]
            a = zero if a < zero else (t if a > t else a)  # np.clip: NaN stays NaN
            s = t / a if a > zero else zero
            # where a is 0 the colour is 0 (or NaN from a non-finite source, which _store makes
            # 0 as well: only float32 images have such values)
            out[r, c, 0] = _store(res[r, c, 0] * s, integer, t, big)
            out[r, c, 1] = _store(res[r, c, 1] * s, integer, t, big)
            out[r, c, 2] = _store(res[r, c, 2] * s, integer, t, big)
            out[r, c, 3] = _store(a, integer, t, big)
        if use_mask:
            for c in range(W):
                if not covered[r, c]:
                    for k in range(4):
                        out[r, c, k] = _store(colour[k], integer, t, big)


def _remap_settings(cv2, channels, dtype, squeeze, interpolation, border, fill):
    """OpenCV's flags, the channels remapped, whether to squeeze, the image's full scale and
    the fill in its units, for :func:`_remap` (kept per warper: parsing them each update
    took some 10 us)."""
    flag, bmode = _cv_flags(cv2, interpolation, border)
    top = 1.0 if dtype == np.float32 else float(np.iinfo(dtype).max)
    colour = parse_fill(fill, channels)  # 8-bit units, None = transparent
    if channels != 4 and (colour is None or len(colour) == 4):
        # a transparent (or translucent) outside on an image without alpha: an opaque alpha is
        # added (by the premultiplication below)
        channels = 4
        squeeze = False
    if colour is None:
        colour = (0.0, 0.0, 0.0, 0.0)
    colour = tuple(c * top / 255.0 for c in colour)  # to the image's range (uint16, float32 in [0, 1])
    return flag, bmode, channels, squeeze, top, colour


def _remap(image, bmap, *, interpolation, border, fill, scratch):
    cv2 = require("cv2", "MLS image warping")
    image = np.asarray(image)
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
        raise ValueError(f"image must be (H, W) or (H, W, C) with C in 1, 3, 4, got {image.shape}")
    if image.dtype not in (np.uint8, np.uint16, np.float32):
        raise ValueError(f"image must be uint8, uint16 or float32, got {image.dtype}")
    if max(image.shape[:2]) >= _MAX_SIDE:
        raise ValueError(f"image: OpenCV's remap needs sides below {_MAX_SIDE}, got {image.shape[:2]}")
    if bmap.map_x.shape != bmap.map_y.shape or bmap.map_x.ndim != 2:
        raise ValueError("bmap: map_x and map_y must be equal (H, W) arrays")
    squeeze = image.ndim == 2
    img = image[..., None] if squeeze else image
    key = ("settings", interpolation, border, fill, squeeze, img.shape[2], img.dtype)
    keep = scratch is not None
    settings = None
    if keep:
        try:
            settings = scratch.get(key)
        except TypeError:  # an unhashable fill (a list): parsed each time
            keep = False
    if settings is None:
        settings = _remap_settings(cv2, img.shape[2], img.dtype, squeeze, interpolation, border, fill)
        if keep:
            scratch[key] = settings
    flag, bmode, channels, squeeze, top, colour = settings
    mx, my = bmap.map_x, bmap.map_y
    # Uncovered pixels hold the map value -1: with a constant border OpenCV reads them as
    # the border colour (the fill) already, for every interpolation (at an integer
    # position all weight is on that pixel); other borders need the explicit pass.
    covered = None if bmode == cv2.BORDER_CONSTANT else bmap.count > 0
    if channels == 4:
        # premultiplied alpha: interpolate colour * alpha, then divide (two numba passes around
        # the float32 remap; numpy's seven passes took 16 ms at 512², the remap 0.25 ms)
        f = _staging(scratch, "premultiplied", img.shape[:2] + (4,), np.float32)
        _premultiply_kernel(img, top, f)
        fill_pm = tuple(colour[i] * colour[3] / top for i in range(3)) + (colour[3],)
        res = cv2.remap(f, mx, my, flag, dst=_staging(scratch, "remapped", mx.shape + (4,), np.float32),
                        borderMode=bmode, borderValue=fill_pm)
        out = np.empty(mx.shape + (4,), img.dtype)
        mask = covered if covered is not None else np.ones((1, 1), np.bool_)
        _unpremultiply_kernel(res, top, mask, covered is not None, np.asarray(colour, np.float32),
                              img.dtype != np.float32, out)
    else:
        src = img[..., 0] if channels == 1 else img
        border_value = tuple(colour) + (0,) * (4 - len(colour))
        if channels == 3 and interpolation == "linear":
            # OpenCV 5's bilinear remap with float maps is vectorised for 1 and 4 channels
            # only: with an unused fourth channel added and dropped again, 3-channel images
            # take 0.5 ms instead of 1.3 (1.1 with fixed-point maps; 512², 2 threads;
            # OpenCV 4.12 shows no difference). The
            # pixels are those of an exact bilinear interpolation, rounded.
            four = _staging(scratch, "in", src.shape[:2] + (4,), src.dtype)
            cv2.cvtColor(src, cv2.COLOR_BGR2BGRA, dst=four)
            warped = cv2.remap(four, mx, my, flag, dst=_staging(scratch, "out", mx.shape + (4,), src.dtype),
                               borderMode=bmode, borderValue=border_value)
            out = cv2.cvtColor(warped, cv2.COLOR_BGRA2BGR)
        else:
            out = cv2.remap(src, mx, my, flag, borderMode=bmode, borderValue=border_value)
        if out.ndim == 2:
            out = out[..., None]
        if covered is not None and not covered.all():
            out[~covered] = np.asarray(colour, np.float64).astype(out.dtype)
    if np.issubdtype(out.dtype, np.floating):
        np.nan_to_num(out, copy=False)
    return out[..., 0] if squeeze and out.shape[2] == 1 else out


def warp_image(image: np.ndarray, source: ArrayLike | None, target: ArrayLike | None, *, method: str = "rigid",
               alpha: float = 1.0, segments: ArrayLike | None = None, target_segments: ArrayLike | None = None,
               grid: int = 1, inverse: str = "exact", interpolation: str = "linear", border: str = "constant",
               fill=None) -> np.ndarray:
    """Deform an image so that the source handles move to the target handles.

    One-shot form of :class:`ImageWarper` (``ImageWarper(image.shape, source, ...).warp(image, target)``);
    see there and :func:`remap` for the parameters.
    """
    image = np.asarray(image)
    warper = ImageWarper(image.shape, source, method=method, alpha=alpha, segments=segments, grid=grid,
                         inverse=inverse)
    return warper.warp(image, target, target_segments=target_segments, interpolation=interpolation, border=border,
                       fill=fill)


def covering_map(warper: ImageWarper, target: ArrayLike | None, *,
                 target_segments: ArrayLike | None = None) -> BackwardMap:
    """The exact backward map of ``warper`` with a source position at every output pixel, for border modes.

    With the grid's usual margin of one cell, output pixels beyond the deformed grid have
    no source position, so a border mode other than 'constant' would only show within one
    cell of the image. Those pixels take their source position from a second exact map on
    a coarse grid (step ``max(grid, side / 64)``, ``side`` the larger image side) whose
    margin is widened, 1/2, 1, 2, ... up to 64 times ``side`` around the image, until it
    covers them: far from the image the map is smooth, so the coarse grid costs little
    accuracy there, and at most about 1.7M nodes. Pixels still uncovered (a shrink by more
    than about 1/129, or fold-overs) take the fill. The coarse maps are made afresh at each
    call (their margin depends on the targets).
    """
    if warper.inverse != "exact":
        raise ValueError("warper: covering_map needs an exact-inverse warper (swap maps every pixel)")
    bmap = warper.map(target, target_segments=target_segments)
    missing = ~bmap.covered
    if not missing.any():
        return bmap
    H, W = warper.shape
    side = max(H, W)
    coarse_step = max(warper.step, -(-side // 64))
    kw = dict(method=warper.method, alpha=warper.alpha, segments=warper.segments, precompute=False)
    factor = 0.5
    while True:
        margin = max(1, int(math.ceil(factor * side / coarse_step)))
        coarse = ImageWarper((H, W), warper.source, grid=coarse_step, margin=margin, **kw)
        coarse._log_fallback = False  # a helper of the warper, which has said it already
        coarse = coarse.map(target, target_segments=target_segments)
        if coarse.covered[missing].all() or factor >= 64:
            break
        factor *= 2
    take = missing & coarse.covered
    for mine, theirs in ((bmap.map_x, coarse.map_x), (bmap.map_y, coarse.map_y), (bmap.count, coarse.count),
                         (bmap.flipped, coarse.flipped)):
        mine[take] = theirs[take]
    return bmap
