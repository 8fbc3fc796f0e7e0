r"""Moving-least-squares deformations of the plane (Schaefer, McPhail, Warren 2006).

Points are row vectors :math:`(x, y)`; :math:`\perp(x, y) = (-y, x)`. The handles are
*control points* :math:`p_k \to q_k`: point handles, and the two end points of each
line-segment handle. At an evaluation point :math:`v` every control point gets

* a weight :math:`\omega_k` of the centroids, :math:`p^* = \sum_k \omega_k p_k`,
  :math:`q^* = \sum_k \omega_k q_k` (:math:`\sum_k \omega_k = 1`);
* a weighted vector :math:`u_k` with :math:`\sum_k u_k = 0`, for which the weighted
  sums of the paper are :math:`\sum_i w_i \hat p_i^T \hat q_i = \sum_k u_k^T \hat q_k`
  and :math:`\sum_i w_i \hat p_i^T \hat p_i = \sum_k u_k^T \hat p_k`.

For a point handle, :math:`u_i = w_i \hat p_i` with :math:`w_i = |p_i - v|^{-2\alpha}`.
For a segment :math:`a b \to c d` (paper §3, :math:`\alpha = 2`) the integrals
:math:`\delta_{00}, \delta_{01}, \delta_{11}` of :func:`segment_weights` give
:math:`u_a = \delta_{00}\hat a + \delta_{01}\hat b` and
:math:`u_b = \delta_{01}\hat a + \delta_{11}\hat b`. With :math:`d = v - p^*`:

affine
    :math:`f(v) = d\,M^{-1} \sum_k u_k^T \hat q_k + q^*`, :math:`M = \sum_k u_k^T \hat p_k`.
similarity
    in complex numbers, :math:`c_k = \overline{u_k}\, d` (the paper's
    :math:`A_i = w_i [\hat p_i; -\hat p_i^\perp][d; -d^\perp]^T` acting on a row vector is
    multiplication by :math:`c_i`), :math:`f(v) = \sum_k \hat q_k c_k / \mu_s + q^*`,
    :math:`\mu_s = \sum_k u_k \cdot \hat p_k`.
rigid
    :math:`\vec f = \sum_k \hat q_k c_k`, :math:`f(v) = |d|\,\vec f / |\vec f| + q^*`.

Because :math:`\sum_k u_k = 0` every method is linear in the targets (rigid up to the
final normalisation), which is what the precomputation uses: everything that does not
depend on :math:`q` is computed once per evaluation point (:class:`MLSCoefficients`).
Without a precomputation and with point handles only, :func:`deform` sums the targets in
directly: with :math:`S = \sum_k w_k \hat q_k \overline{\hat p_k}`, similarity is
:math:`S d / \mu_s + q^*` and rigid :math:`|d|\, S d / |S d| + q^*` (two passes over the
handles, no per-handle coefficients); the points that need one of the limits below go
through the coefficients.

Next to a handle its weight dwarfs the others and :math:`\hat p_k` is rounding noise.
The direct sums use centred targets :math:`\hat q_k`, which are as small there; the
coefficients multiply :math:`q_k` itself, so :math:`\sum_k u_k = 0` is made to hold in
floating point too (the control point of largest weight takes minus the sum of the
others). Both stay within 1e-6 px of the exact map from 1e-10 to 1 px from a handle
(tested with alpha 1 and 2). Next to a segment handle (within 1% of its length) the
coefficients are computed in the segment's own frame (:func:`_scalar_column`).

Limits (never NaN): a point within ``SNAP`` of a point handle maps to its target; a
point on a segment handle maps to the matching point of the target segment; in rigid,
:math:`\vec f = 0` or :math:`d = 0` (0/0) gives :math:`q^*`; where the affine moment
matrix is numerically singular at one point, that point uses the similarity solution.

Plain float64 arrays in and out; the loops are numba-compiled, parallel over points.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .._typing import FloatArray

__all__ = ["METHODS", "SNAP", "segment_weights", "deform", "MLSCoefficients", "control_points"]

#: The three deformations, in the paper's order.
METHODS = ("affine", "similarity", "rigid")
_CODE = {m: i for i, m in enumerate(METHODS)}

#: A point closer than this (squared: ``SNAP**2``) to a point handle is on the handle.
SNAP = 1e-12
_SNAP2 = SNAP * SNAP
#: A point is on a segment if it is between its ends and sin(angle) below this.
_SEG_SNAP = 1e-14
#: Below this angle (radians) the segment integrals use their series (no cancellation).
_SERIES_PHI = 0.5
#: Points nearer to a segment handle than this times its length are redone in the
#: segment's frame (_scalar_column): in image coordinates the affine map's error there grows
#: like 1e-16 L (L / dist)^2, so this keeps it below about 1e-12 L.
_FRAME_NEAR = 1e-2


# --- line segments --------------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy", inline="always")
def _x_minus_sin(x):
    """x - sin x without cancellation."""
    if x > 1.0:
        return x - math.sin(x)
    # alternating series sum_{n>=1} (-1)^(n+1) x^(2n+1) / (2n+1)!; 11 terms reach 1e-17 at x = 1
    term = x * x * x / 6.0
    total = term
    x2 = x * x
    for n in range(2, 13):
        term *= -x2 / ((2 * n) * (2 * n + 1))
        total += term
    return total


@numba.njit(cache=True, error_model="numpy", inline="always")
def _sin_minus_xcos(x):
    """sin x - x cos x without cancellation."""
    if x > _SERIES_PHI:
        return math.sin(x) - x * math.cos(x)
    # sum_{n>=1} (-1)^(n+1) 2n x^(2n+1) / (2n+1)!
    x2 = x * x
    fact = 6.0  # (2n+1)! for n = 1
    power = x * x2
    total = 2.0 * power / fact
    sign = -1.0
    for n in range(2, 12):
        fact *= (2 * n) * (2 * n + 1)
        power *= x2
        total += sign * 2.0 * n * power / fact
        sign = -sign
    return total


@numba.njit(cache=True, error_model="numpy")
def _segment_deltas(vx, vy, ax, ay, bx, by):
    """delta00, delta01, delta11 of segment ab at v; on_segment, t of v on it.

    With phi the angle at v between a - v and b - v, r_a = |a - v|, r_b = |b - v|,
    s = sin(phi), L = |b - a|, the closed forms of mls-math.md §5 are

        delta00 = L (2 phi - sin 2 phi) / (4 r_a^3 r_b s^3)
        delta01 = L (sin phi - phi cos phi) / (2 r_a^2 r_b^2 s^3)
        delta11 = L (2 phi - sin 2 phi) / (4 r_a r_b^3 s^3)

    (the same as L/(2 Delta^2) (beta01/beta00 + beta11 phi/|Delta|) etc.), evaluated
    with series near phi = 0 so that the collinear limit (L/(3 r_a^3 r_b), ...) is
    reached smoothly without a branch.
    """
    pax = ax - vx
    pay = ay - vy
    pbx = bx - vx
    pby = by - vy
    ra2 = pax * pax + pay * pay
    rb2 = pbx * pbx + pby * pby
    cross = pax * pby - pay * pbx
    dot = pax * pbx + pay * pby
    ra = math.sqrt(ra2)
    rb = math.sqrt(rb2)
    ex = bx - ax
    ey = by - ay
    ll2 = ex * ex + ey * ey
    if dot <= 0.0 and abs(cross) <= _SEG_SNAP * ra * rb:
        # on the closed segment (includes v = a or v = b)
        t = ((vx - ax) * ex + (vy - ay) * ey) / ll2
        t = min(max(t, 0.0), 1.0)
        return 0.0, 0.0, 0.0, True, t
    L = math.sqrt(ll2)
    phi = math.atan2(abs(cross), dot)
    if phi < 1e-4:
        # collinear outside the segment, or nearly: two terms of the series in phi
        # (error ~phi^4 < 1e-16); the limits are the collinear closed forms
        p2 = phi * phi
        g0 = 2.0 / 3.0 + p2 / 5.0
        g1 = 1.0 / 3.0 + 2.0 * p2 / 15.0
    else:
        # sin(phi) from phi keeps numerator and denominator consistent near 0; near pi
        # the cross product is the accurate one
        s = math.sin(phi) if phi < _SERIES_PHI else abs(cross) / (ra * rb)
        s3 = s * s * s
        g0 = _x_minus_sin(2.0 * phi) / (2.0 * s3)
        g1 = _sin_minus_xcos(phi) / s3
    d00 = L * g0 / (2.0 * ra2 * ra * rb)
    d01 = L * g1 / (2.0 * ra2 * rb2)
    d11 = L * g0 / (2.0 * ra * rb2 * rb)
    return d00, d01, d11, False, 0.0


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _segment_weights_kernel(v, a, b, out, on, t):
    m = v.shape[0]
    k = a.shape[0]
    for i in numba.prange(m):
        for j in range(k):
            d00, d01, d11, snapped, tt = _segment_deltas(v[i, 0], v[i, 1], a[j, 0], a[j, 1], b[j, 0], b[j, 1])
            out[i, j, 0] = d00
            out[i, j, 1] = d01
            out[i, j, 2] = d11
            on[i, j] = snapped
            t[i, j] = tt


def segment_weights(v: FloatArray, a: FloatArray, b: FloatArray) -> tuple[FloatArray, np.ndarray, FloatArray]:
    r"""Closed-form weight integrals of line segments at evaluation points.

    For the segment :math:`p(t) = (1-t)a + t b` and :math:`w(t) = |p'(t)|/|p(t) - v|^4`:
    :math:`\delta_{00} = \int_0^1 w (1-t)^2`, :math:`\delta_{01} = \int_0^1 w (1-t) t`,
    :math:`\delta_{11} = \int_0^1 w t^2`.

    Parameters
    ----------
    v : (m, 2) float64 ndarray
        Evaluation points.
    a, b : (k, 2) float64 ndarray
        Segment end points (``a != b``).

    Returns
    -------
    delta : (m, k, 3) float64 ndarray
        ``delta00, delta01, delta11``; 0 where ``v`` lies on the segment.
    on_segment : (m, k) bool ndarray
        True where ``v`` lies on the closed segment (the integrals diverge).
    t : (m, k) float64 ndarray
        Parameter of ``v`` on the segment where ``on_segment``, else 0.
    """
    v, a, b = (np.ascontiguousarray(x, np.float64) for x in (v, a, b))
    out = np.empty((v.shape[0], a.shape[0], 3))
    on = np.empty((v.shape[0], a.shape[0]), np.bool_)
    t = np.empty((v.shape[0], a.shape[0]))
    _segment_weights_kernel(v, a, b, out, on, t)
    return out, on, t


# --- one evaluation point ------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy", inline="always")
def _weight(r2, alpha):
    """A point handle's weight ``|p - v|^(-2 alpha)`` from ``r2 = |p - v|^2`` (finite at 0)."""
    if alpha == 1.0:
        return 1.0 / max(r2, _TINY)
    if alpha == 2.0:
        r2 = max(r2, _TINY)
        return 1.0 / (r2 * r2)
    return max(r2, _TINY) ** (-alpha)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _needs_limit(minr2, inv, psx, psy):
    """Whether a point of the block kernels goes to the scalar path: on a point handle
    (squared distance ``minr2`` within SNAP), or weights and centroid not finite."""
    return minr2 <= _SNAP2 or not (math.isfinite(inv) and inv > 0.0 and math.isfinite(psx)
                                   and math.isfinite(psy))


#: a point whose nearest point handle leaves less than this share of the weight to the
#: other controls goes to the scalar path, in that handle's frame (:func:`_point_frame`)
_DOMINANT = 1e-8


@numba.njit(cache=True, error_model="numpy", inline="always")
def _point_dominates(minr2, alpha, tot):
    """Whether the nearest point handle (squared distance ``minr2``) holds all but
    ``_DOMINANT`` of the total raw weight ``tot``: there p_k - p* is below the rounding of
    image coordinates, and in them its term of the moments would be noise times w_k."""
    w = _weight(minr2, alpha)
    return tot - w <= _DOMINANT * w


@numba.njit(cache=True, error_model="numpy")
def _node(vx, vy, P, n_pts, alpha, omega, u):
    """Fill omega (K,) and u (K, 2) at v; return (snapped, px*, py*, dx, dy).

    ``P`` holds the n_pts point handles, then the segment ends a_0, b_0, a_1, b_1, ...
    When v is on a handle, omega holds the interpolation weights of the target
    (one-hot, or 1 - t, t on a segment), u is 0 and snapped is True.
    """
    K = P.shape[0]
    nseg = (K - n_pts) // 2
    for k in range(n_pts):
        dx = P[k, 0] - vx
        dy = P[k, 1] - vy
        r2 = dx * dx + dy * dy
        if r2 <= _SNAP2:
            for kk in range(K):
                omega[kk] = 0.0
                u[kk, 0] = 0.0
                u[kk, 1] = 0.0
            omega[k] = 1.0
            return True, P[k, 0], P[k, 1], 0.0, 0.0
        omega[k] = _weight(r2, alpha)
    for j in range(nseg):
        ka = n_pts + 2 * j
        d00, d01, d11, on, t = _segment_deltas(vx, vy, P[ka, 0], P[ka, 1], P[ka + 1, 0], P[ka + 1, 1])
        if on:
            for kk in range(K):
                omega[kk] = 0.0
                u[kk, 0] = 0.0
                u[kk, 1] = 0.0
            omega[ka] = 1.0 - t
            omega[ka + 1] = t
            return (True, (1.0 - t) * P[ka, 0] + t * P[ka + 1, 0], (1.0 - t) * P[ka, 1] + t * P[ka + 1, 1],
                    0.0, 0.0)
        # keep the three deltas in u for now: u[ka] = (d00, d01), u[ka+1] = (d11, -)
        omega[ka] = d00 + d01
        omega[ka + 1] = d01 + d11
        u[ka, 0] = d00
        u[ka, 1] = d01
        u[ka + 1, 0] = d11
    total = 0.0
    sx = 0.0
    sy = 0.0
    for k in range(K):
        total += omega[k]
        sx += omega[k] * P[k, 0]
        sy += omega[k] * P[k, 1]
    inv = 1.0 / total
    psx = sx * inv
    psy = sy * inv
    for k in range(n_pts):
        w = omega[k]
        u[k, 0] = w * (P[k, 0] - psx)
        u[k, 1] = w * (P[k, 1] - psy)
        omega[k] = w * inv
    for j in range(nseg):
        ka = n_pts + 2 * j
        d00 = u[ka, 0]
        d01 = u[ka, 1]
        d11 = u[ka + 1, 0]
        hax = P[ka, 0] - psx
        hay = P[ka, 1] - psy
        hbx = P[ka + 1, 0] - psx
        hby = P[ka + 1, 1] - psy
        u[ka, 0] = d00 * hax + d01 * hbx
        u[ka, 1] = d00 * hay + d01 * hby
        u[ka + 1, 0] = d01 * hax + d11 * hbx
        u[ka + 1, 1] = d01 * hay + d11 * hby
        omega[ka] *= inv
        omega[ka + 1] *= inv
    # sum_k u_k = 0 in floating point too (see _block_coefficients)
    kmax = 0
    s0 = 0.0
    s1 = 0.0
    for k in range(K):
        s0 += u[k, 0]
        s1 += u[k, 1]
        if omega[k] > omega[kmax]:
            kmax = k
    u[kmax, 0] -= s0
    u[kmax, 1] -= s1
    return False, psx, psy, vx - psx, vy - psy


@numba.njit(cache=True, error_model="numpy", inline="always")
def _affine_factor(dx, dy, m00, m01, m11, frame):
    """``(ok, ex, ey)``: the row vector d times M^-1, M = [[m00, m01], [m01, m11]] the affine
    moments; ok is False where M is numerically singular (that point then takes the
    similarity map), and (ex, ey) are then finite but meaningless.

    In image coordinates every entry carries rounding of order 1e-16 (m00 + m11), so M
    counts as singular below det = 1e-13 (m00 + m11)^2. In a segment's frame
    (``frame``, :func:`_segment_frame`) each entry is accurate relative to itself even
    where m00 dwarfs m11 next to the segment (m00 grows like 1/dist: det / (m00 + m11)^2
    is 1e-7 at 1e-5 px from the segment of the tests), so there only det below
    1e-13 m00 m11 (data on one line) is singular. Nearer than about 1e-6 px m00, a central
    moment of weights peaked at the segment, loses its digits to cancellation; a
    non-positive diagonal then also counts as singular."""
    mu = m00 + m11
    det = m00 * m11 - m01 * m01
    if frame:
        ok = m00 > 0.0 and m11 > 0.0 and det > 1e-13 * m00 * m11
    else:
        ok = det > 1e-13 * mu * mu and mu > 0.0
    if not ok:
        det = 1.0
    return ok, (dx * m11 - dy * m01) / det, (-dx * m01 + dy * m00) / det


@numba.njit(cache=True, error_model="numpy")
def _coefficients(P, psx, psy, dx, dy, u, method, a_out, c_out, frame):
    """Per-control-point coefficients at one point (not on a handle).

    affine: a_out[k] = d M^-1 u_k (real), returns True. similarity: c_out[k] =
    conj(u_k) d / mu_s; rigid: c_out[k] = conj(u_k) d; both return False. Where the
    affine M is singular, c_out holds the similarity coefficients and False is returned.
    """
    K = P.shape[0]
    m00 = 0.0
    m01 = 0.0
    m11 = 0.0
    mu = 0.0
    for k in range(K):
        hx = P[k, 0] - psx
        hy = P[k, 1] - psy
        m00 += u[k, 0] * hx
        m01 += 0.5 * (u[k, 0] * hy + u[k, 1] * hx)
        m11 += u[k, 1] * hy
    mu = m00 + m11
    if method == 0:
        ok, ex, ey = _affine_factor(dx, dy, m00, m01, m11, frame)
        if ok:
            for k in range(K):
                a_out[k] = ex * u[k, 0] + ey * u[k, 1]
            return True
    if method == 2:
        scale = 1.0
    else:
        scale = 1.0 / mu if mu > 0.0 else 0.0
    for k in range(K):
        # conj(u) * d
        c_out[k, 0] = (u[k, 0] * dx + u[k, 1] * dy) * scale
        c_out[k, 1] = (u[k, 0] * dy - u[k, 1] * dx) * scale
    return False


# --- blocks of evaluation points ------------------------------------------------------------
#
# The loops below run over a block of B evaluation points in the innermost position,
# so that LLVM vectorises them without reassociating any sum (no fastmath): results are
# the same as the scalar path of _node/_coefficients up to rounding. Points that need a
# limit (on a handle, singular affine moment matrix, non-finite sums) are redone with
# the scalar path.

_B = 64
#: Reassociation and contraction only: NaN/inf semantics (isfinite) are kept.
_FAST = {"reassoc", "contract", "nsz", "arcp"}
_TINY = 1e-300


@numba.njit(cache=True, error_model="numpy", inline="always")
def _segment_dist2(vx, vy, ax, ay, ex, ey):
    """Squared distance from v to the segment from a to a + e."""
    t = min(max(((vx - ax) * ex + (vy - ay) * ey) / (ex * ex + ey * ey), 0.0), 1.0)
    gx = ax + t * ex - vx
    gy = ay + t * ey - vy
    return gx * gx + gy * gy


@numba.njit(cache=True, error_model="numpy")
def _segment_frame(vx, vy, P, n_pts, Pf):
    """Write to Pf the control points in the frame of the segment handle nearest to v
    (origin at its start a, x axis along b - a, its end set to exactly (|b - a|, 0));
    return v in that frame and its squared distance to that segment. Every coefficient is
    invariant under this rigid motion."""
    K = P.shape[0]
    best = np.inf
    kb = n_pts
    for ka in range(n_pts, K, 2):
        ax = P[ka, 0]
        ay = P[ka, 1]
        g2 = _segment_dist2(vx, vy, ax, ay, P[ka + 1, 0] - ax, P[ka + 1, 1] - ay)
        if g2 < best:
            best = g2
            kb = ka
    ax = P[kb, 0]
    ay = P[kb, 1]
    ex = P[kb + 1, 0] - ax
    ey = P[kb + 1, 1] - ay
    length = math.sqrt(ex * ex + ey * ey)
    cx = ex / length
    cy = ey / length
    for k in range(K):
        X = P[k, 0] - ax
        Y = P[k, 1] - ay
        Pf[k, 0] = X * cx + Y * cy
        Pf[k, 1] = Y * cx - X * cy
    Pf[kb, 0] = 0.0
    Pf[kb, 1] = 0.0
    Pf[kb + 1, 0] = length
    Pf[kb + 1, 1] = 0.0
    X = vx - ax
    Y = vy - ay
    return X * cx + Y * cy, Y * cx - X * cy, best


@numba.njit(cache=True, error_model="numpy")
def _point_frame(vx, vy, P, n_pts, Pf):
    """Write to Pf the control points translated so that the point handle nearest to v is
    at the origin, exactly; return v in that frame and its squared distance to that handle.
    Every coefficient is invariant under the translation."""
    K = P.shape[0]
    best = np.inf
    kn = 0
    for k in range(n_pts):
        ex = P[k, 0] - vx
        ey = P[k, 1] - vy
        r2 = ex * ex + ey * ey
        if r2 < best:
            best = r2
            kn = k
    ox = P[kn, 0]
    oy = P[kn, 1]
    for k in range(K):
        Pf[k, 0] = P[k, 0] - ox
        Pf[k, 1] = P[k, 1] - oy
    Pf[kn, 0] = 0.0
    Pf[kn, 1] = 0.0
    return vx - ox, vy - oy, best


@numba.njit(cache=True, error_model="numpy")
def _scalar_column(vx, vy, P, n_pts, alpha, method, omega, u, a, cc, CR, CI, OM, DN, j):
    """The coefficients of one point by the scalar path, written to column j of CR, CI, OM and DN.

    With segment handles it works in the frame of the nearest segment
    (:func:`_segment_frame`). Next to a segment its weights, of order 1/dist^3, dwarf the
    others, and in image coordinates their rounding (1e-16 of them) swamps the components
    across the segment that decide the map: an exact affine map came out up to 9 px wrong
    at 1e-6 px from a segment, similarity and rigid 5e-6 px. In its own frame the
    segment's terms along it stay on one axis (now within 1e-13 px from 1e-6 px out, and
    within 1e-6 px nearer, where the moments along the segment lose their digits: the
    points there are pinned to the target segment by their weight)."""
    Pf = np.empty_like(P)
    if n_pts > 0:
        # next to a point handle the same happens with its weight |p - v|^(-2 alpha): in image
        # coordinates p_k - p* is rounding noise (1e-16 of the coordinates) while its true
        # value is the others' share of the weight times their distance, and the noise,
        # multiplied by w_k, swamped the affine moments (an exact affine map 11 px wrong at
        # 1e-3 px from a handle with alpha = 5, 1e-3 px with alpha = 3; similarity and rigid
        # through the coefficients 1e-4 px at alpha = 3). In the frame of the nearest point
        # handle p_k - p* = -p* is accurate.
        fx, fy, r2 = _point_frame(vx, vy, P, n_pts, Pf)
        if P.shape[0] > n_pts:
            Ps = np.empty_like(P)
            gx, gy, g2 = _segment_frame(vx, vy, P, n_pts, Ps)
            if g2 <= r2:  # a segment is the nearest control: its frame
                fx, fy, Pf = gx, gy, Ps
        return _scalar_column_at(fx, fy, Pf, n_pts, alpha, method, omega, u, a, cc, CR, CI, OM, DN, j, True)
    fx, fy, _ = _segment_frame(vx, vy, P, n_pts, Pf)
    return _scalar_column_at(fx, fy, Pf, n_pts, alpha, method, omega, u, a, cc, CR, CI, OM, DN, j, True)


@numba.njit(cache=True, error_model="numpy")
def _scalar_column_at(vx, vy, P, n_pts, alpha, method, omega, u, a, cc, CR, CI, OM, DN, j, frame):
    """:func:`_scalar_column` in the coordinates given (``frame``: a segment's)."""
    K = P.shape[0]
    snapped, psx, psy, dx, dy = _node(vx, vy, P, n_pts, alpha, omega, u)
    if method == 2:
        for k in range(K):
            OM[k, j] = omega[k]
    if snapped:
        DN[j] = 0.0
        for k in range(K):
            CR[k, j] = omega[k] if method != 2 else 0.0
            CI[k, j] = 0.0
        return False
    DN[j] = math.sqrt(dx * dx + dy * dy)
    if _coefficients(P, psx, psy, dx, dy, u, method, a, cc, frame):
        for k in range(K):
            CR[k, j] = a[k] + omega[k]
            CI[k, j] = 0.0
        return False
    for k in range(K):
        CR[k, j] = cc[k, 0] + (omega[k] if method != 2 else 0.0)
        CI[k, j] = cc[k, 1]
    return method == 0  # affine fell back to similarity


@numba.njit(cache=True, error_model="numpy")
def _block_coefficients(V, i0, nb, P, n_pts, alpha, method, CR, CI, OM, DN, U0, U1, R, fix, omega, u, a, cc):
    """Coefficients of points V[i0:i0+nb] into columns 0..nb-1 of CR, CI, OM (K, B) and DN (B,).

    CR + i CI per control point and point: affine A_k + omega_k, similarity
    c_k / mu + omega_k, rigid c_k (then OM = omega and DN = |d|). U0, U1 (K, B) and
    R (14, B) are scratch; fix (B,) is set where the scalar path was used. Returns the
    number of affine points that fell back to similarity.
    """
    K = P.shape[0]
    nseg = (K - n_pts) // 2
    tot = R[0]
    sx = R[1]
    sy = R[2]
    minr2 = R[3]
    m00 = R[4]
    m01 = R[5]
    m11 = R[6]
    dd = R[7]
    vx = R[8]
    vy = R[9]
    for b in range(nb):
        vx[b] = V[i0 + b, 0]
        vy[b] = V[i0 + b, 1]
    for b in range(nb):
        tot[b] = 0.0
        sx[b] = 0.0
        sy[b] = 0.0
        minr2[b] = np.inf
        m00[b] = 0.0
        m01[b] = 0.0
        m11[b] = 0.0
        fix[b] = False
    # raw weights of point handles
    for k in range(n_pts):
        px = P[k, 0]
        py = P[k, 1]
        for b in range(nb):
            ex = px - vx[b]
            ey = py - vy[b]
            r2 = ex * ex + ey * ey
            minr2[b] = min(minr2[b], r2)
            U0[k, b] = _weight(r2, alpha)
    # segment integrals: U0[ka] = d00, U1[ka] = d01, U0[ka+1] = d11
    for j in range(nseg):
        ka = n_pts + 2 * j
        ax = P[ka, 0]
        ay = P[ka, 1]
        ex = P[ka + 1, 0] - ax
        ey = P[ka + 1, 1] - ay
        near2 = _FRAME_NEAR * _FRAME_NEAR * (ex * ex + ey * ey)
        for b in range(nb):
            d00, d01, d11, on, t = _segment_deltas(vx[b], vy[b], ax, ay, P[ka + 1, 0], P[ka + 1, 1])
            if on:
                fix[b] = True
            if _segment_dist2(vx[b], vy[b], ax, ay, ex, ey) < near2:
                fix[b] = True  # next to the segment: redone in its frame (_scalar_column)
            U0[ka, b] = d00
            U1[ka, b] = d01
            U0[ka + 1, b] = d11
    # centroid weights and p*
    for k in range(n_pts):
        px = P[k, 0]
        py = P[k, 1]
        for b in range(nb):
            w = U0[k, b]
            tot[b] += w
            sx[b] += w * px
            sy[b] += w * py
    for j in range(nseg):
        ka = n_pts + 2 * j
        ax = P[ka, 0]
        ay = P[ka, 1]
        bx = P[ka + 1, 0]
        by = P[ka + 1, 1]
        for b in range(nb):
            wa = U0[ka, b] + U1[ka, b]
            wb = U1[ka, b] + U0[ka + 1, b]
            tot[b] += wa + wb
            sx[b] += wa * ax + wb * bx
            sy[b] += wa * ay + wb * by
    # tot -> 1/tot, sx, sy -> p*, dd -> |d|; flag what needs the scalar path
    for b in range(nb):
        inv = 1.0 / tot[b]
        psx = sx[b] * inv
        psy = sy[b] * inv
        if _needs_limit(minr2[b], inv, psx, psy) or (n_pts > 0 and _point_dominates(minr2[b], alpha, tot[b])):
            fix[b] = True
        tot[b] = inv
        sx[b] = psx
        sy[b] = psy
        ex = vx[b] - psx
        ey = vy[b] - psy
        dd[b] = math.sqrt(ex * ex + ey * ey)
    # u_k, moments, normalised omega (kept in OM; for affine/similarity OM is scratch)
    for k in range(n_pts):
        px = P[k, 0]
        py = P[k, 1]
        for b in range(nb):
            w = U0[k, b]
            hx = px - sx[b]
            hy = py - sy[b]
            u0 = w * hx
            u1 = w * hy
            U0[k, b] = u0
            U1[k, b] = u1
            m00[b] += u0 * hx
            m01[b] += 0.5 * (u0 * hy + u1 * hx)
            m11[b] += u1 * hy
            OM[k, b] = w * tot[b]
    for j in range(nseg):
        ka = n_pts + 2 * j
        ax = P[ka, 0]
        ay = P[ka, 1]
        bx = P[ka + 1, 0]
        by = P[ka + 1, 1]
        for b in range(nb):
            d00 = U0[ka, b]
            d01 = U1[ka, b]
            d11 = U0[ka + 1, b]
            hax = ax - sx[b]
            hay = ay - sy[b]
            hbx = bx - sx[b]
            hby = by - sy[b]
            ua0 = d00 * hax + d01 * hbx
            ua1 = d00 * hay + d01 * hby
            ub0 = d01 * hax + d11 * hbx
            ub1 = d01 * hay + d11 * hby
            U0[ka, b] = ua0
            U1[ka, b] = ua1
            U0[ka + 1, b] = ub0
            U1[ka + 1, b] = ub1
            m00[b] += ua0 * hax + ub0 * hbx
            m01[b] += 0.5 * (ua0 * hay + ua1 * hax + ub0 * hby + ub1 * hbx)
            m11[b] += ua1 * hay + ub1 * hby
            OM[ka, b] = (d00 + d01) * tot[b]
            OM[ka + 1, b] = (d01 + d11) * tot[b]
    # sum_k u_k = 0 exactly, also in floating point (as in _node): the coefficients multiply q_k, not
    # q_k - q*, so their sum's rounding error would be amplified by |q|. Next to a handle
    # that error is large (its weight dwarfs the others and p_k - p* is rounding noise):
    # the control point of largest weight takes minus the sum of the others' u.
    top = R[10]
    kmax = R[11]
    su0 = R[12]
    su1 = R[13]
    for b in range(nb):
        top[b] = -1.0
        kmax[b] = 0.0
        su0[b] = 0.0
        su1[b] = 0.0
    for k in range(K):
        for b in range(nb):
            su0[b] += U0[k, b]
            su1[b] += U1[k, b]
            if OM[k, b] > top[b]:
                top[b] = OM[k, b]
                kmax[b] = k
    for b in range(nb):
        k = int(kmax[b])
        U0[k, b] -= su0[b]
        U1[k, b] -= su1[b]
    # per-point factors: affine (ex, ey) = d M^-1 in (m00, m01); similarity 1/mu in m00
    for b in range(nb):
        dx = vx[b] - sx[b]
        dy = vy[b] - sy[b]
        mu = m00[b] + m11[b]
        if method == 0:
            ok, ex, ey = _affine_factor(dx, dy, m00[b], m01[b], m11[b], False)
            if not ok:
                fix[b] = True
            m00[b] = ex
            m01[b] = ey
        elif method == 1:
            if not mu > 0.0:
                fix[b] = True
                mu = 1.0
            m00[b] = 1.0 / mu
        m11[b] = dx
        minr2[b] = dy
    if method == 0:
        for k in range(K):
            for b in range(nb):
                CR[k, b] = m00[b] * U0[k, b] + m01[b] * U1[k, b] + OM[k, b]
                CI[k, b] = 0.0
    elif method == 1:
        for k in range(K):
            for b in range(nb):
                dx = m11[b]
                dy = minr2[b]
                CR[k, b] = (U0[k, b] * dx + U1[k, b] * dy) * m00[b] + OM[k, b]
                CI[k, b] = (U0[k, b] * dy - U1[k, b] * dx) * m00[b]
    else:
        for k in range(K):
            for b in range(nb):
                dx = m11[b]
                dy = minr2[b]
                CR[k, b] = U0[k, b] * dx + U1[k, b] * dy
                CI[k, b] = U0[k, b] * dy - U1[k, b] * dx
    for b in range(nb):
        DN[b] = dd[b]
    fallback = 0
    for b in range(nb):
        if fix[b]:
            if _scalar_column(V[i0 + b, 0], V[i0 + b, 1], P, n_pts, alpha, method, omega, u, a, cc,
                              CR, CI, OM, DN, b):
                fallback += 1
    return fallback


@numba.njit(cache=True, error_model="numpy", inline="always")
def _rigid(fx, fy, nd, qx, qy):
    """Rigid's final step: ``|d| vec f / |vec f| + q*`` from ``vec f``, ``nd = |d|`` and q*;
    q* itself where vec f or d is 0 (the 0/0 limit) or |vec f| overflows."""
    nf = math.sqrt(fx * fx + fy * fy)
    if nf > 0.0 and nd > 0.0 and math.isfinite(nf):
        s = nd / nf
        return fx * s + qx, fy * s + qy
    return qx, qy


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def _weighted_sum(C, nb, Q, sx, sy):
    """s[b] += sum_k C[k, b] q_k for b < nb: real coefficients times the targets.

    The indices are unsigned (never negative here): with signed ones numba tests each for
    a negative wraparound, and these loops, like :func:`_block_apply`'s complex one, then ran
    1.4-1.8x slower (the precomputed forward map at step 5, 512²; same results)."""
    for k in range(C.shape[0]):
        qx = Q[k, 0]
        qy = Q[k, 1]
        for bs in range(nb):
            b = np.uintp(bs)
            w = C[np.uintp(k), b]
            sx[b] += w * qx
            sy[b] += w * qy


@numba.njit(cache=True, error_model="numpy", fastmath=_FAST)
def _block_apply(CR, CI, OM, DN, nb, Q, method, out, i0, fx, fy, gx, gy, real_only=False):
    """f at points i0..i0+nb from columns 0..nb-1 of the coefficients (K, B); fx.. are (B,) scratch.
    ``real_only``: the coefficients are real (affine without a similarity fallback), CI is not read."""
    K = CR.shape[0]
    for b in range(nb):
        fx[b] = 0.0
        fy[b] = 0.0
        gx[b] = 0.0
        gy[b] = 0.0
    # rigid's vec f is only a direction and its coefficients sum to 0: summed over q_k - q_0
    # it carries no rounding noise of size |q| (which, normalised to length |d|, sent every
    # point in a random direction when all targets coincide)
    rx = Q[0, 0] if method == 2 else 0.0
    ry = Q[0, 1] if method == 2 else 0.0
    if real_only:
        _weighted_sum(CR, nb, Q, fx, fy)
    else:
        for k in range(K):
            qx = Q[k, 0] - rx
            qy = Q[k, 1] - ry
            for bs in range(nb):
                b = np.uintp(bs)  # unsigned indices: see _weighted_sum
                cr = CR[np.uintp(k), b]
                ci = CI[np.uintp(k), b]
                fx[b] += qx * cr - qy * ci
                fy[b] += qx * ci + qy * cr
    if method == 2:
        _weighted_sum(OM, nb, Q, gx, gy)
        for b in range(nb):
            out[i0 + b, 0], out[i0 + b, 1] = _rigid(fx[b], fy[b], DN[b], gx[b], gy[b])
    else:
        for b in range(nb):
            out[i0 + b, 0] = fx[b]
            out[i0 + b, 1] = fy[b]


@numba.njit(cache=True, error_model="numpy")
def _scratch(K):
    """Per-chunk scratch of _block_coefficients: U0, U1, R, fix, then the scalar path's."""
    return (np.empty((K, _B)), np.empty((K, _B)), np.empty((14, _B)), np.empty(_B, np.bool_),
            np.empty(K), np.empty((K, 2)), np.empty(K), np.empty((K, 2)))


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _deform_kernel(V, P, Q, n_pts, method, alpha, nchunks, out):
    m = V.shape[0]
    K = P.shape[0]
    nblocks = (m + _B - 1) // _B
    fallback = 0
    for c in numba.prange(nchunks):
        CR = np.empty((K, _B))
        CI = np.empty((K, _B))
        OM = np.empty((K, _B))
        DN = np.empty(_B)
        U0, U1, R, fix, omega, u, a, cc = _scratch(K)
        for blk in range(c * nblocks // nchunks, (c + 1) * nblocks // nchunks):
            i0 = np.int64(blk) * _B
            nb = np.int64(min(_B, m - i0))
            fallback += _block_coefficients(V, i0, nb, P, n_pts, alpha, method, CR, CI, OM, DN, U0, U1, R, fix,
                                            omega, u, a, cc)
            _block_apply(CR, CI, OM, DN, nb, Q, method, out, i0, R[0], R[1], R[2], R[3])
    return fallback


@numba.njit(cache=True, error_model="numpy")
def _block_direct(V, i0, nb, P, Q, method, alpha, Wk, R, out, flag):
    """f at points V[i0:i0+nb] straight from the targets (point handles only): two passes
    over the handles, no per-handle coefficients. With
    ``S = sum_k w_k (q_k - q*) conj(p_k - p*)`` in complex numbers, similarity is
    ``S d / mu + q*`` and rigid ``|d| S d / |S d| + q*`` (the module docstring's sums,
    with the targets put in); affine uses the real 2x2 moments. Points that need a limit
    or the similarity fallback are flagged, for the coefficient path. Wk (K, B) and
    R (15, B) are scratch."""
    K = P.shape[0]
    vx = R[0]
    vy = R[1]
    tot = R[2]
    spx = R[3]
    spy = R[4]
    sqx = R[5]
    sqy = R[6]
    minr2 = R[7]
    s0 = R[8]   # similarity, rigid: S (real, imaginary); affine: sum w hx qx, sum w hx qy
    s1 = R[9]
    s2 = R[10]  # affine: sum w hy qx, sum w hy qy
    s3 = R[11]
    m00 = R[12]
    m01 = R[13]
    m11 = R[14]
    R[:, :nb] = 0.0  # every sum starts at 0
    for b in range(nb):
        vx[b] = V[i0 + b, 0]
        vy[b] = V[i0 + b, 1]
        minr2[b] = np.inf
    # targets relative to the first one: equal targets then give q_k - q* = 0 exactly (rigid's
    # 0/0 limit), not the rounding of q*, which rigid normalised into a direction
    q0x = Q[0, 0]
    q0y = Q[0, 1]
    for k in range(K):
        px = P[k, 0]
        py = P[k, 1]
        qx = Q[k, 0] - q0x
        qy = Q[k, 1] - q0y
        for b in range(nb):
            ex = px - vx[b]
            ey = py - vy[b]
            r2 = ex * ex + ey * ey
            minr2[b] = min(minr2[b], r2)
            w = _weight(r2, alpha)
            Wk[k, b] = w
            tot[b] += w
            spx[b] += w * px
            spy[b] += w * py
            sqx[b] += w * qx
            sqy[b] += w * qy
    for b in range(nb):
        inv = 1.0 / tot[b]
        spx[b] *= inv
        spy[b] *= inv
        sqx[b] *= inv
        sqy[b] *= inv
        flag[i0 + b] = _needs_limit(minr2[b], inv, spx[b], spy[b]) or _point_dominates(minr2[b], alpha, tot[b])
    for k in range(K):
        px = P[k, 0]
        py = P[k, 1]
        for b in range(nb):
            w = Wk[k, b]
            hx = w * (px - spx[b])
            hy = w * (py - spy[b])
            # centred targets: next to a handle its weight dwarfs the others and p_k - p* is
            # rounding noise, which times w_k q_k (not w_k (q_k - q*) ~ 0) would be amplified
            qx = (Q[k, 0] - q0x) - sqx[b]
            qy = (Q[k, 1] - q0y) - sqy[b]
            if method == 0:
                s0[b] += hx * qx
                s1[b] += hx * qy
                s2[b] += hy * qx
                s3[b] += hy * qy
            else:
                s0[b] += qx * hx + qy * hy
                s1[b] += qy * hx - qx * hy
            m00[b] += hx * (px - spx[b])
            m01[b] += hx * (py - spy[b])
            m11[b] += hy * (py - spy[b])
    for b in range(nb):
        sqx[b] += q0x
        sqy[b] += q0y
    for b in range(nb):
        dx = vx[b] - spx[b]
        dy = vy[b] - spy[b]
        mu = m00[b] + m11[b]
        if method == 0:
            ok, ex, ey = _affine_factor(dx, dy, m00[b], m01[b], m11[b], False)
            if not ok:
                flag[i0 + b] = True
            fx = ex * s0[b] + ey * s2[b] + sqx[b]
            fy = ex * s1[b] + ey * s3[b] + sqy[b]
        else:
            gx = s0[b] * dx - s1[b] * dy
            gy = s0[b] * dy + s1[b] * dx
            if method == 1:
                if not mu > 0.0:
                    flag[i0 + b] = True
                    mu = 1.0
                fx = gx / mu + sqx[b]
                fy = gy / mu + sqy[b]
            else:
                fx, fy = _rigid(gx, gy, math.sqrt(dx * dx + dy * dy), sqx[b], sqy[b])
        out[i0 + b, 0] = fx
        out[i0 + b, 1] = fy


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _direct_kernel(V, P, Q, method, alpha, nchunks, out, flag):
    m = V.shape[0]
    K = P.shape[0]
    nblocks = (m + _B - 1) // _B
    for c in numba.prange(nchunks):
        Wk = np.empty((K, _B))
        R = np.empty((15, _B))
        for blk in range(c * nblocks // nchunks, (c + 1) * nblocks // nchunks):
            i0 = np.int64(blk) * _B
            _block_direct(V, i0, np.int64(min(_B, m - i0)), P, Q, method, alpha, Wk, R, out, flag)


def _nchunks(m: int) -> int:
    """Work units of the parallel loops (each allocates its scratch once)."""
    return max(1, min((m + _B - 1) // _B, 8 * numba.get_num_threads()))


def control_points(points: FloatArray, segments: FloatArray | None) -> FloatArray:
    """Stack point handles (n, 2) and segment ends (k, 2, 2) into (n + 2k, 2) control points."""
    points = np.asarray(points, np.float64).reshape(-1, 2)
    if segments is None or len(segments) == 0:
        return np.ascontiguousarray(points)
    return np.ascontiguousarray(np.vstack([points, np.asarray(segments, np.float64).reshape(-1, 2)]))


def deform(v: FloatArray, p: FloatArray, q: FloatArray, *, method: str = "rigid", alpha: float = 1.0,
           p_segments: FloatArray | None = None, q_segments: FloatArray | None = None,
           return_fallback: bool = False) -> FloatArray | tuple[FloatArray, int]:
    """Evaluate the MLS map f at points, in one pass (no precomputation kept).

    Parameters
    ----------
    v : (m, 2) float64 ndarray
        Evaluation points.
    p, q : (n, 2) float64 ndarray
        Source and target point handles.
    method : {'affine', 'similarity', 'rigid'}
    alpha : float
        Weight exponent of the point handles, ``w = |p - v|^(-2 alpha)``.
    p_segments, q_segments : (k, 2, 2) float64 ndarray, optional
        Source and target line-segment handles ``[[ax, ay], [bx, by]]`` (weight exponent 2).
    return_fallback : bool, optional
        Also return the number of points where the affine moment matrix is singular and
        the similarity solution is used (always 0 for the other methods).

    Returns
    -------
    f : (m, 2) float64 ndarray
    n_fallback : int
        Only with ``return_fallback``.

    Notes
    -----
    No validation: :func:`mlspipe.warp.check_handles` is the public entry point's check.
    """
    P = control_points(p, p_segments)
    Q = control_points(q, q_segments)
    V = np.ascontiguousarray(v, np.float64)
    n_pts = np.asarray(p).reshape(-1, 2).shape[0]
    out = np.empty((V.shape[0], 2))
    fallback = 0
    if not V.shape[0]:
        pass
    elif n_pts < P.shape[0]:  # segments: through their coefficients
        fallback = _deform_kernel(V, P, Q, n_pts, _CODE[method], float(alpha), _nchunks(V.shape[0]), out)
    else:
        # point handles: straight from the targets (about twice as fast), then the points that
        # need a limit or a fallback again through the coefficients
        flag = np.empty(V.shape[0], np.bool_)
        _direct_kernel(V, P, Q, _CODE[method], float(alpha), _nchunks(V.shape[0]), out, flag)
        redo = np.flatnonzero(flag)
        if redo.size:
            sub = np.empty((redo.size, 2))
            fallback = _deform_kernel(V[redo], P, Q, n_pts, _CODE[method], float(alpha), _nchunks(redo.size), sub)
            out[redo] = sub
    return (out, int(fallback)) if return_fallback else out


# --- precomputation -------------------------------------------------------------------------


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _precompute_kernel(V, P, n_pts, method, alpha, nchunks, CR, CI, OM, DN):
    """Coefficients of the points V into the blocked arrays: block ``blk`` of B points is
    ``CR[blk]`` (K, B), ``DN[blk]`` (B,), written as columns 0.. of those views."""
    m = V.shape[0]
    K = P.shape[0]
    nblocks = (m + _B - 1) // _B
    fallback = 0
    for c in numba.prange(nchunks):
        OMs = np.empty((K, _B))
        U0, U1, R, fix, omega, u, a, cc = _scratch(K)
        for blk in range(c * nblocks // nchunks, (c + 1) * nblocks // nchunks):
            i0 = np.int64(blk) * _B
            nb = np.int64(min(_B, m - i0))
            OMb = OM[blk] if method == 2 else OMs
            fallback += _block_coefficients(V, i0, nb, P, n_pts, alpha, method, CR[blk], CI[blk], OMb, DN[blk],
                                            U0, U1, R, fix, omega, u, a, cc)
    return fallback


@numba.njit(parallel=True, cache=True, error_model="numpy", fastmath=_FAST)
def _apply_kernel(CR, CI, OM, DN, Q, method, real_only, nchunks, out):
    m = out.shape[0]
    nblocks = (m + _B - 1) // _B
    for c in numba.prange(nchunks):
        R = np.empty((4, _B))
        for blk in range(c * nblocks // nchunks, (c + 1) * nblocks // nchunks):
            i0 = np.int64(blk) * _B
            nb = np.int64(min(_B, m - i0))
            OMb = OM[blk] if method == 2 else OM[0]
            _block_apply(CR[blk], CI[blk], OMb, DN[blk], nb, Q, method, out, i0, R[0], R[1], R[2], R[3], real_only)


class MLSCoefficients:
    """Everything of the MLS map that does not depend on the targets, at fixed points.

    Built once from the source handles and the evaluation points (the paper's
    precomputation); :meth:`apply` then costs one weighted sum per point and handle.

    Parameters
    ----------
    v : (m, 2) float64 ndarray
        Evaluation points (pixels or grid nodes).
    p : (n, 2) float64 ndarray
        Source point handles.
    method : {'affine', 'similarity', 'rigid'}
    alpha : float
        Weight exponent of the point handles.
    p_segments : (k, 2, 2) float64 ndarray, optional
        Source segment handles.

    Attributes
    ----------
    real, imag : (nblocks, K, B) float64 ndarray
        Complex coefficient per control point (``K = n + 2k``: the point handles, then
        the ends of each segment) and evaluation point, in blocks of ``B`` points: point
        ``i`` is ``[i // B, :, i % B]`` (the last block is padded with zeros). ``f = sum_k
        coef_k q_k`` (complex product) for affine (real coefficients) and similarity,
        ``vec f`` for rigid. ``imag`` is None for affine when no point needed the
        similarity fallback (all coefficients real).
    omega : (nblocks, K, B) float64 ndarray or None
        Centroid weights (rigid only).
    dnorm : (nblocks, B) float64 ndarray
        ``|v - p*|``.
    n_fallback : int
        Affine only: points where the moment matrix is singular and similarity is used.
    m : int
        Number of evaluation points.

    Notes
    -----
    Blocks, not (K, m) rows: an update reads each block's coefficients as one contiguous
    run instead of K (rigid: 3K) strided streams. In a warp, where the raster and the remap
    have pushed the coefficients out of the caches, that made the step-5 forward map at
    512² take 0.17 ms instead of 0.25 on two threads and 0.32 instead of 0.51 on one
    (rigid, 16 handles; same results).
    """

    def __init__(self, v: FloatArray, p: FloatArray, *, method: str, alpha: float = 1.0,
                 p_segments: FloatArray | None = None):
        self.method = method
        self.n_points = np.asarray(p).reshape(-1, 2).shape[0]
        P = control_points(p, p_segments)
        V = np.ascontiguousarray(v, np.float64)
        m, K = V.shape[0], P.shape[0]
        code = _CODE[method]
        nblocks = -(-m // _B)
        self.m = m
        self.real = np.zeros((nblocks, K, _B))
        self.imag = np.zeros((nblocks, K, _B))
        self.omega = np.zeros((nblocks, K, _B)) if code == 2 else None
        self.dnorm = np.zeros((nblocks, _B))
        self.n_fallback = 0
        if m:
            self.n_fallback = int(_precompute_kernel(V, P, self.n_points, code, float(alpha), _nchunks(m),
                                                     self.real, self.imag,
                                                     self.omega if code == 2 else np.empty((1, K, 1)), self.dnorm))
        self._code = code
        if code == 0 and self.n_fallback == 0:
            # affine coefficients are real where the moment matrix is regular: not storing the
            # zero imaginary parts halves what each update reads
            self.imag = None

    @property
    def nbytes(self) -> int:
        """Memory held by the coefficients."""
        return self.real.nbytes + (0 if self.imag is None else self.imag.nbytes) \
            + (0 if self.omega is None else self.omega.nbytes) + self.dnorm.nbytes

    def apply(self, q: FloatArray, q_segments: FloatArray | None = None) -> FloatArray:
        """f at the points for target handles ``q`` (and ``q_segments``): (m, 2) float64."""
        Q = control_points(q, q_segments)
        m = self.m
        out = np.empty((m, 2))
        omega = self.omega if self.omega is not None else np.empty((1, Q.shape[0], 1))
        if m:
            real_only = self.imag is None
            imag = self.real if real_only else self.imag  # not read
            _apply_kernel(self.real, imag, omega, self.dnorm, Q, self._code, real_only, _nchunks(m), out)
        return out
