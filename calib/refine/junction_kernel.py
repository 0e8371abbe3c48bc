"""Compiled (numba) Levenberg-Marquardt of the blurred X-junction model.

The same estimator as the numpy reference in :mod:`calib.refine.junction`
(``_linear_start`` followed by ``_levenberg_marquardt``), written per
corner.  One evaluation of the model at a point is two stages of loops
over the corner's band pixels, with no (N, 11, P) array ever formed:

1. `_model_rows`: the edge profiles (`_profiles`, the only loops with
   ``erf`` and ``exp``, both from one polynomial per interval of
   :func:`calib.refine.junction.erf_table`, held as the constant
   `_ERF_ROWS`; in chunks of pixels, an edge whose table values are its
   constant over a whole chunk is not looked up there), then the residuals
   and the weighted Jacobian rows, one (11, P) array per corner, in loops
   of few arrays each: all of them vectorise;
2. `_normal_sums`: ``H = J^T J`` and ``g = J r`` in four passes over the
   pixels, each taking the sums of a block of rows at once (15-20 sums in
   registers; 63 separate dot products load two rows per multiply-add and
   took 2.6x as long); the six sums of the level basis alone are taken
   once per corner and three duplicate sums are copied.

Every evaluation fills the normal equations at once, so an accepted step
needs no second pass; the linear start reuses the start point's profiles
(the geometry does not change there).  The plateau enters through its sums
``hp, bp, vvp`` exactly as in the reference.  Each call is serial and
free of the GIL (the caller splits the corners over threads:
:mod:`calib.refine.chunks`); each corner stops as soon as it has
converged.  The 11x11 (and 6x6) systems are solved by Gaussian elimination with partial pivoting.

The arithmetic is the reference's, term by term, up to summation order;
``tests/test_junction_kernel.py`` checks the corners agree to 1e-9 px.
fastmath is off except for FMA contraction and the reassociation of the
pixel sums (`_dot`, the normal sums and the sums of squares; relative
changes of about 1e-15); the other fastmath flags (no NaN/inf,
approximate functions) are not used.

numba is imported here only: :mod:`calib.refine.junction` imports this
module on the first fit, so ``import calib`` and ``calib --help`` do not pay
for it.  The compiled code is cached on disk (``cache=True``, in
``__pycache__`` next to this file, or under ``NUMBA_CACHE_DIR``), so a
machine compiles it once; later processes load it in a fraction of a second.

Parameters are ``(cx, cy, th1, th2, log_sigma, A, Bx, By, C, Dx, Dy)``;
coordinates are (x, y) pixels, integer values pixel centres.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import config, njit

from calib.refine.junction import ERF_STEP, erf_table

__all__ = ["corner_covariance", "lm_fit"]

if "NUMBA_THREADING_LAYER" not in os.environ:
    # OpenMP's spinning workers collapse on a loaded machine (4x slower than
    # one thread on 2 busy cores); the work queue degrades gracefully.
    setattr(config, "THREADING_LAYER", "workqueue")

_SQRT2 = math.sqrt(2.0)
_SQRT_2_OVER_PI = math.sqrt(2.0 / math.pi)
_INV_SQRT_PI = 1.0 / math.sqrt(math.pi)
_FAR = 6.0
"""Beyond |z| = 6 (6 sqrt 2 sigma from the edge) erf is +-1 to the last bit and
exp(-z^2) < 3e-16: the edge term is a constant and its derivatives are
zero (as in the reference, :data:`calib.refine.junction.ERF_FAR`), from the
last row of `_ERF_ROWS` rather than a branch."""
_NP = 11
_ERF_STEP = ERF_STEP  # the erf table's intervals (a compile-time constant of the kernels)
_ERF_LAST = erf_table().shape[0]  # the last row of _ERF_ROWS: the constant 1, for |z| >= 6
_ERF_INV_STEP = 1.0 / _ERF_STEP
_HALF_SQRT_PI = 0.5 * math.sqrt(math.pi)
if erf_table().shape[1] != 7:  # the polynomial of `_erf_gauss`, unrolled for degree 6
    raise ValueError(f"junction kernel: erf table of degree 6 (7 coefficients) expected, got {erf_table().shape}")
_ERF_ROWS = np.ascontiguousarray(np.vstack([erf_table(), np.eye(1, 7)]))
""":func:`calib.refine.junction.erf_table` (384 intervals of degree 6) and a
last row, the polynomial 1, for ``|z| >= 6``: it gives erf = +-1 and
exp(-z^2) = 0 there exactly, without a branch, so that the loop over pixels
vectorises (gathers from the rows).  A global array is a constant of the
compiled code (and of numba's disk cache): :func:`calib.refine.warm.kernel_cache_marker`
digests it, so that a changed table recompiles the kernels."""


@njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def _solve(a, b, out):
    """Solve ``a x = b`` in place (a, b are destroyed) by elimination with partial pivoting.

    A zero pivot (a singular ``a``) gives inf / NaN in ``out``, numpy's way,
    not an exception.
    """
    n = b.shape[0]
    for col in range(n):
        piv = col
        best = abs(a[col, col])
        for r in range(col + 1, n):
            if abs(a[r, col]) > best:
                best = abs(a[r, col])
                piv = r
        if piv != col:
            for c in range(n):
                t = a[col, c]
                a[col, c] = a[piv, c]
                a[piv, c] = t
            t = b[col]
            b[col] = b[piv]
            b[piv] = t
        d = a[col, col]
        for r in range(col + 1, n):
            f = a[r, col] / d
            if f != 0.0:
                for c in range(col, n):
                    a[r, c] -= f * a[col, c]
                b[r] -= f * b[col]
    for r in range(n - 1, -1, -1):
        acc = b[r]
        for c in range(r + 1, n):
            acc -= a[r, c] * out[c]
        out[r] = acc / a[r, r]


@njit(cache=True, fastmath={"contract"}, nogil=True, inline="always")
def _erf_gauss(z):
    """``erf(z)`` and ``exp(-z^2)``: :func:`calib.refine.junction.erf_and_gauss`, term by term.

    From the rows of `_ERF_ROWS` (the last one for ``|z| >= 6``); Horner's
    scheme for the polynomial and its derivative, unrolled (a loop over the
    degree takes 1.7x as long), with no branch.
    """
    az = abs(z)
    i = min(int(az * _ERF_INV_STEP), _ERF_LAST)
    u = az - (i + 0.5) * _ERF_STEP
    p = _ERF_ROWS[i, 6]
    d = p
    p = p * u + _ERF_ROWS[i, 5]
    d = d * u + p
    p = p * u + _ERF_ROWS[i, 4]
    d = d * u + p
    p = p * u + _ERF_ROWS[i, 3]
    d = d * u + p
    p = p * u + _ERF_ROWS[i, 2]
    d = d * u + p
    p = p * u + _ERF_ROWS[i, 1]
    d = d * u + p
    p = p * u + _ERF_ROWS[i, 0]
    return (p if z >= 0 else -p), _HALF_SQRT_PI * d


@njit(cache=True, fastmath={"contract"}, nogil=True, inline="always")
def _point_erf(sk, inv, scale0):
    """Point-sampled edge: E = erf(s / (sqrt 2 sigma)), dE/ds, dE/dlog(sigma)."""
    z = sk * inv
    e, x = _erf_gauss(z)
    d = scale0 * x
    return e, d, -sk * d


@njit(cache=True, fastmath={"contract"}, nogil=True, inline="always")
def _box_erf(sk, inv, sig):
    """Pixel-area edge (unit box along the normal): E, dE/ds, dE/dlog(sigma); eqs. (B1)-(B3).

    E is +-1 exactly where the whole box is beyond ``|z| = 6`` (the formula
    would round there); a select, not a branch.
    """
    za = (sk + 0.5) * inv
    zb = (sk - 0.5) * inv
    ea, xa = _erf_gauss(za)
    eb, xb = _erf_gauss(zb)
    e = (_SQRT2 * sig) * (za * ea - zb * eb + (xa - xb) * _INV_SQRT_PI)
    e = 1.0 if zb > _FAR else (-1.0 if za < -_FAR else e)
    return e, ea - eb, (_SQRT_2_OVER_PI * sig) * (xa - xb)


@njit(cache=True, fastmath={"contract"}, nogil=True, inline="always")
def _curved_distances(xk, yk, cx, cy, c1, s1, c2, s2, kap0, kap1):
    """Signed distances (pixels) of the pixel (xk, yk) to the two curved edges: ``s = a_c - kappa a_l^2``."""
    dx = xk - cx
    dy = yk - cy
    al1 = c1 * dx + s1 * dy
    al2 = c2 * dx + s2 * dy
    return -s1 * dx + c1 * dy - kap0 * al1 * al1, -s2 * dx + c2 * dy - kap1 * al2 * al2


@njit(cache=True, fastmath={"contract"}, nogil=True, inline="always")
def _store_profiles(prof, k, first, second):
    """Column k of `prof` (6, P): the (E, dE/ds, dE/dlog sigma) of the first edge, then of the second."""
    prof[0, k], prof[1, k], prof[2, k] = first
    prof[3, k], prof[4, k], prof[5, k] = second


@njit(cache=True, fastmath={"contract"}, nogil=True)
def _profiles_both(x, y, k0, k1, cx, cy, c1, s1, c2, s2, kap0, kap1, inv, sig, scale0, area, prof):
    """The two edge profiles at the band pixels ``k0..k1-1``: rows 0..2 and 3..5 of `prof` (6, P).

    E, dE/ds, dE/dlog(sigma) of each edge; ``s = a_c - kappa a_l^2`` is the
    pixel's signed distance to the curved edge (`_curved_distances`), as in
    `_model_rows`.  One loop per pixel model, without branches, so that each
    vectorises; the pixel index is unsigned (no wraparound test, which
    would keep LLVM from bounding the accesses).
    """
    if area:
        for k in range(np.uint64(k0), np.uint64(k1)):
            sk1, sk2 = _curved_distances(x[k], y[k], cx, cy, c1, s1, c2, s2, kap0, kap1)
            _store_profiles(prof, k, _box_erf(sk1, inv, sig), _box_erf(sk2, inv, sig))
    else:
        for k in range(np.uint64(k0), np.uint64(k1)):
            sk1, sk2 = _curved_distances(x[k], y[k], cx, cy, c1, s1, c2, s2, kap0, kap1)
            _store_profiles(prof, k, _point_erf(sk1, inv, scale0), _point_erf(sk2, inv, scale0))


@njit(cache=True, fastmath={"contract"}, nogil=True, inline="always")
def _far_box(sk, inv):
    """Whether the pixel box lies wholly beyond ``|z| = 6`` of an edge (1 or 0), and its E there (+-1).

    Exactly where `_box_erf` takes E = +-1 by its select; its derivatives
    are then 0 to the bit (both ends on the table's constant last row).
    """
    za = (sk + 0.5) * inv
    zb = (sk - 0.5) * inv
    return (1 if zb > _FAR else (1 if za < -_FAR else 0)), (1.0 if zb > _FAR else -1.0)


@njit(cache=True, fastmath={"contract"}, nogil=True)
def _count_far(x, y, k0, k1, cx, cy, c1, s1, c2, s2, kap0, kap1, inv):
    """How many of the band pixels ``k0..k1-1`` lie beyond ``|z| = 6`` of the first edge, and of the second (box profile)."""
    n1 = 0
    n2 = 0
    for k in range(np.uint64(k0), np.uint64(k1)):
        sk1, sk2 = _curved_distances(x[k], y[k], cx, cy, c1, s1, c2, s2, kap0, kap1)
        n1 += _far_box(sk1, inv)[0]
        n2 += _far_box(sk2, inv)[0]
    return n1, n2


@njit(cache=True, fastmath={"contract"}, nogil=True)
def _profiles_far2(x, y, k0, k1, cx, cy, c1, s1, c2, s2, kap0, kap1, inv, sig, prof):
    """`_profiles_both` (box profile) where every pixel is beyond ``|z| = 6`` of the second edge.

    Rows 3..5 get that edge's constant profile (E = +-1, derivatives 0, the
    values of `_box_erf` there), without the table.  Returns whether every
    pixel is indeed that far (the loop's count of them also makes LLVM
    interleave it by two, which hides the latency of the table's gathers:
    3-5 % of the fit without it).
    """
    n_far = 0
    for k in range(np.uint64(k0), np.uint64(k1)):
        sk1, sk2 = _curved_distances(x[k], y[k], cx, cy, c1, s1, c2, s2, kap0, kap1)
        prof[0, k], prof[1, k], prof[2, k] = _box_erf(sk1, inv, sig)
        far, prof[3, k] = _far_box(sk2, inv)
        n_far += far
        prof[4, k] = 0.0
        prof[5, k] = 0.0
    return n_far == k1 - k0


@njit(cache=True, fastmath={"contract"}, nogil=True)
def _profiles_far1(x, y, k0, k1, cx, cy, c1, s1, c2, s2, kap0, kap1, inv, sig, prof):
    """`_profiles_far2` with the edges' roles swapped (rows 0..2 constant)."""
    n_far = 0
    for k in range(np.uint64(k0), np.uint64(k1)):
        sk1, sk2 = _curved_distances(x[k], y[k], cx, cy, c1, s1, c2, s2, kap0, kap1)
        far, prof[0, k] = _far_box(sk1, inv)
        n_far += far
        prof[1, k] = 0.0
        prof[2, k] = 0.0
        prof[3, k], prof[4, k], prof[5, k] = _box_erf(sk2, inv, sig)
    return n_far == k1 - k0


_CHUNK = 32
"""Band pixels per test of the far edges in `_profiles` (16: 1-2 µs/corner
more at 5 and 13 MP, the tests' overhead; 64: fewer chunks wholly far)."""


@njit(cache=True, fastmath={"contract"}, nogil=True)
def _profiles(x, y, npix, cx, cy, c1, s1, c2, s2, kap0, kap1, inv, sig, scale0, area, prof):
    """The two edge profiles E, dE/ds, dE/dlog(sigma) at every band pixel, rows 0..2 and 3..5 of `prof` (6, P).

    The box profile goes by chunks of `_CHUNK` pixels (in the caller's
    order, rows of the window): where every pixel of a chunk lies beyond
    ``|z| = 6`` of one edge (most of the band away from the corner: 35-90 %
    of the pixels on the speed images), that edge's profile is its constant,
    the same bits as from the table, and only the other edge is taken from
    the table, whose gathers are most of the loop's time.  The point-sampled
    profile takes both edges everywhere.
    """
    if not area:
        _profiles_both(x, y, 0, npix, cx, cy, c1, s1, c2, s2, kap0, kap1, inv, sig, scale0, area, prof)
        return
    for k0 in range(0, npix, _CHUNK):
        k1 = min(k0 + _CHUNK, npix)
        n1, n2 = _count_far(x, y, k0, k1, cx, cy, c1, s1, c2, s2, kap0, kap1, inv)
        if n2 == k1 - k0 and _profiles_far2(x, y, k0, k1, cx, cy, c1, s1, c2, s2, kap0, kap1, inv, sig, prof):
            continue
        if n1 == k1 - k0 and _profiles_far1(x, y, k0, k1, cx, cy, c1, s1, c2, s2, kap0, kap1, inv, sig, prof):
            continue
        _profiles_both(x, y, k0, k1, cx, cy, c1, s1, c2, s2, kap0, kap1, inv, sig, scale0, area, prof)


@njit(cache=True, fastmath={"contract", "reassoc"}, nogil=True)
def _dot(a, b, n):
    """``sum(a[:n] * b[:n])`` (reassociated: vectorised)."""
    acc = 0.0
    for k in range(n):
        acc += a[k] * b[k]
    return acc


@njit(cache=True, fastmath={"contract"}, nogil=True)
def _model_rows(p, kap0, kap1, x, y, v, w, ux, uy, npix, area, prof, jac, r):
    """The model at ``p``: residuals ``r`` and the weighted Jacobian rows 0..4 and 8..10 of `jac` (11, P).

    Rows 5..7 (``w, ux w, uy w``) do not depend on ``p`` and are set once
    per corner (`_constant_rows`).  Returns the sum of squared residuals.
    `prof` (6, P) is work space for the edge profiles (`_profiles`).  The
    rows are filled in three loops of few arrays each, which LLVM
    vectorises (one loop of all of them needs more run-time alias checks
    than it allows); the sum of squares is reassociated (`_dot`: vectorised;
    in pixel order it was a chain of dependent adds, 1.5 ns per pixel).
    """
    cx, cy, th1, th2 = p[0], p[1], p[2], p[3]
    sig = math.exp(p[4])
    a, bx, by, c, ex, ey = p[5], p[6], p[7], p[8], p[9], p[10]
    inv = 1.0 / (_SQRT2 * sig)
    c1, s1 = math.cos(th1), math.sin(th1)
    c2, s2 = math.cos(th2), math.sin(th2)
    scale0 = _SQRT_2_OVER_PI / sig
    _profiles(x, y, npix, cx, cy, c1, s1, c2, s2, kap0, kap1, inv, sig, scale0, area, prof)
    for k in range(npix):
        e1, e2 = prof[0, k], prof[3, k]
        prod = e1 * e2
        uxk, uyk = ux[k], uy[k]
        wk = w[k]
        gain = c + ex * uxk + ey * uyk
        r[k] = (a + bx * uxk + by * uyk + gain * prod - v[k]) * wk
        pw = prod * wk
        jac[8, k] = pw
        jac[9, k] = uxk * pw
        jac[10, k] = uyk * pw
    for k in range(npix):
        dx = x[k] - cx
        dy = y[k] - cy
        al1 = c1 * dx + s1 * dy
        ac1 = -s1 * dx + c1 * dy
        al2 = c2 * dx + s2 * dy
        ac2 = -s2 * dx + c2 * dy
        e1, q1 = prof[0, k], prof[1, k]
        e2, q2 = prof[3, k], prof[4, k]
        scale = (c + ex * ux[k] + ey * uy[k]) * w[k]
        d1 = scale * e2 * q1
        d2 = scale * e1 * q2
        k1 = 2.0 * kap0 * al1
        k2 = 2.0 * kap1 * al2
        jac[0, k] = d1 * (s1 + k1 * c1) + d2 * (s2 + k2 * c2)
        jac[1, k] = d1 * (k1 * s1 - c1) + d2 * (k2 * s2 - c2)
        jac[2, k] = -d1 * (al1 + k1 * ac1)
        jac[3, k] = -d2 * (al2 + k2 * ac2)
    for k in range(npix):
        jac[4, k] = (c + ex * ux[k] + ey * uy[k]) * w[k] * (prof[3, k] * prof[2, k] + prof[0, k] * prof[5, k])
    return _dot(r, r, npix)


@njit(cache=True, fastmath={"contract"}, nogil=True)
def _regain(p, ux, uy, v, w, npix, jac, r):
    """Rows 0..4 of `jac`, computed at unit gain (``C = 1``, ``A = B = D = 0``), and ``r`` for the grey levels of ``p``.

    The geometric rows are ``gain * (their value at unit gain)``; the
    residual is ``(A + B . u - v) w + gain * (row 8)``.  Returns the sum of
    squared residuals.
    """
    a, bx, by, c, ex, ey = p[5], p[6], p[7], p[8], p[9], p[10]
    for k in range(npix):
        uxk, uyk = ux[k], uy[k]
        gain = c + ex * uxk + ey * uyk
        r[k] = (a + bx * uxk + by * uyk - v[k]) * w[k] + gain * jac[8, k]
        for i in range(5):
            jac[i, k] *= gain
    return _dot(r, r, npix)


@njit(cache=True, fastmath={"contract", "reassoc"}, nogil=True)
def _constant_rows(ux, uy, w, npix, jac, h_const):
    """Jacobian rows 5..7 (the level's basis ``w, ux w, uy w``) and their 3x3 block of ``J J^T`` (one pass)."""
    s55 = s56 = s57 = s66 = s67 = s77 = 0.0
    for k in range(npix):
        j5 = w[k]
        j6 = ux[k] * w[k]
        j7 = uy[k] * w[k]
        jac[5, k] = j5
        jac[6, k] = j6
        jac[7, k] = j7
        s55 += j5 * j5
        s56 += j5 * j6
        s57 += j5 * j7
        s66 += j6 * j6
        s67 += j6 * j7
        s77 += j7 * j7
    h_const[0, 0], h_const[0, 1], h_const[0, 2] = s55, s56, s57
    h_const[1, 1], h_const[1, 2], h_const[2, 2] = s66, s67, s77


@njit(cache=True, fastmath={"contract", "reassoc"}, nogil=True)
def _sums_geometry(jac, r, npix, h, g):
    """``h[i, j]`` for the geometric rows ``0 <= i <= j <= 4``: 15 sums in one pass over the pixels."""
    s00 = s01 = s02 = s03 = s04 = s11 = s12 = s13 = s14 = s22 = 0.0
    s23 = s24 = s33 = s34 = s44 = 0.0
    for k in range(npix):
        j0 = jac[0, k]
        j1 = jac[1, k]
        j2 = jac[2, k]
        j3 = jac[3, k]
        j4 = jac[4, k]
        s00 += j0 * j0
        s01 += j0 * j1
        s02 += j0 * j2
        s03 += j0 * j3
        s04 += j0 * j4
        s11 += j1 * j1
        s12 += j1 * j2
        s13 += j1 * j3
        s14 += j1 * j4
        s22 += j2 * j2
        s23 += j2 * j3
        s24 += j2 * j4
        s33 += j3 * j3
        s34 += j3 * j4
        s44 += j4 * j4
    h[0, 0] = s00
    h[0, 1] = s01
    h[0, 2] = s02
    h[0, 3] = s03
    h[0, 4] = s04
    h[1, 1] = s11
    h[1, 2] = s12
    h[1, 3] = s13
    h[1, 4] = s14
    h[2, 2] = s22
    h[2, 3] = s23
    h[2, 4] = s24
    h[3, 3] = s33
    h[3, 4] = s34
    h[4, 4] = s44


@njit(cache=True, fastmath={"contract", "reassoc"}, nogil=True)
def _sums_geometry_levels(jac, r, npix, h, g):
    """``h[i, j]`` for the geometric rows ``i <= 4`` and ``j = 5..8``: 20 sums in one pass."""
    s05 = s06 = s07 = s08 = s15 = s16 = s17 = s18 = s25 = s26 = 0.0
    s27 = s28 = s35 = s36 = s37 = s38 = s45 = s46 = s47 = s48 = 0.0
    for k in range(npix):
        j0 = jac[0, k]
        j1 = jac[1, k]
        j2 = jac[2, k]
        j3 = jac[3, k]
        j4 = jac[4, k]
        j5 = jac[5, k]
        j6 = jac[6, k]
        j7 = jac[7, k]
        j8 = jac[8, k]
        s05 += j0 * j5
        s06 += j0 * j6
        s07 += j0 * j7
        s08 += j0 * j8
        s15 += j1 * j5
        s16 += j1 * j6
        s17 += j1 * j7
        s18 += j1 * j8
        s25 += j2 * j5
        s26 += j2 * j6
        s27 += j2 * j7
        s28 += j2 * j8
        s35 += j3 * j5
        s36 += j3 * j6
        s37 += j3 * j7
        s38 += j3 * j8
        s45 += j4 * j5
        s46 += j4 * j6
        s47 += j4 * j7
        s48 += j4 * j8
    h[0, 5] = s05
    h[0, 6] = s06
    h[0, 7] = s07
    h[0, 8] = s08
    h[1, 5] = s15
    h[1, 6] = s16
    h[1, 7] = s17
    h[1, 8] = s18
    h[2, 5] = s25
    h[2, 6] = s26
    h[2, 7] = s27
    h[2, 8] = s28
    h[3, 5] = s35
    h[3, 6] = s36
    h[3, 7] = s37
    h[3, 8] = s38
    h[4, 5] = s45
    h[4, 6] = s46
    h[4, 7] = s47
    h[4, 8] = s48


@njit(cache=True, fastmath={"contract", "reassoc"}, nogil=True)
def _sums_geometry_contrast(jac, r, npix, h, g):
    """``h[i, 9]``, ``h[i, 10]`` and ``g[i]`` for the geometric rows ``i <= 4``: 15 sums in one pass."""
    s09 = s0a = s0r = s19 = s1a = s1r = s29 = s2a = s2r = s39 = 0.0
    s3a = s3r = s49 = s4a = s4r = 0.0
    for k in range(npix):
        j0 = jac[0, k]
        j1 = jac[1, k]
        j2 = jac[2, k]
        j3 = jac[3, k]
        j4 = jac[4, k]
        j9 = jac[9, k]
        ja = jac[10, k]
        jr = r[k]
        s09 += j0 * j9
        s0a += j0 * ja
        s0r += j0 * jr
        s19 += j1 * j9
        s1a += j1 * ja
        s1r += j1 * jr
        s29 += j2 * j9
        s2a += j2 * ja
        s2r += j2 * jr
        s39 += j3 * j9
        s3a += j3 * ja
        s3r += j3 * jr
        s49 += j4 * j9
        s4a += j4 * ja
        s4r += j4 * jr
    h[0, 9] = s09
    h[0, 10] = s0a
    g[0] = s0r
    h[1, 9] = s19
    h[1, 10] = s1a
    g[1] = s1r
    h[2, 9] = s29
    h[2, 10] = s2a
    g[2] = s2r
    h[3, 9] = s39
    h[3, 10] = s3a
    g[3] = s3r
    h[4, 9] = s49
    h[4, 10] = s4a
    g[4] = s4r


@njit(cache=True, fastmath={"contract", "reassoc"}, nogil=True)
def _sums_levels(jac, r, npix, h, g):
    """The grey-level rows 5..10: ``h`` but the constant block 5..7 and its three duplicates, and ``g[5:11]``: 18 sums in one pass."""
    s58 = s68 = s78 = s69 = s79 = s7a = s88 = s89 = s8a = s99 = 0.0
    s9a = saa = s5r = s6r = s7r = s8r = s9r = sar = 0.0
    for k in range(npix):
        j5 = jac[5, k]
        j6 = jac[6, k]
        j7 = jac[7, k]
        j8 = jac[8, k]
        j9 = jac[9, k]
        ja = jac[10, k]
        jr = r[k]
        s58 += j5 * j8
        s68 += j6 * j8
        s78 += j7 * j8
        s69 += j6 * j9
        s79 += j7 * j9
        s7a += j7 * ja
        s88 += j8 * j8
        s89 += j8 * j9
        s8a += j8 * ja
        s99 += j9 * j9
        s9a += j9 * ja
        saa += ja * ja
        s5r += j5 * jr
        s6r += j6 * jr
        s7r += j7 * jr
        s8r += j8 * jr
        s9r += j9 * jr
        sar += ja * jr
    h[5, 8] = s58
    h[6, 8] = s68
    h[7, 8] = s78
    h[6, 9] = s69
    h[7, 9] = s79
    h[7, 10] = s7a
    h[8, 8] = s88
    h[8, 9] = s89
    h[8, 10] = s8a
    h[9, 9] = s99
    h[9, 10] = s9a
    h[10, 10] = saa
    g[5] = s5r
    g[6] = s6r
    g[7] = s7r
    g[8] = s8r
    g[9] = s9r
    g[10] = sar


@njit(cache=True, fastmath=False, nogil=True)
def _normal_sums(jac, r, npix, h_const, h, g, lo):
    """``h = J J^T`` (full) and ``g = J r`` from rows ``lo..10`` of `jac` (``lo`` 0 or 5; ``h``, ``g`` from ``lo`` on).

    Four passes over the pixels, each a block of sums held in registers
    (`_sums_geometry`, ...: about 0.5 loads per multiply-add, against 2 for
    separate dot products).  The 3x3 block of rows 5..7 is `h_const`; three
    sums of the level basis times the contrast basis are duplicates
    (``w . ux P w = ux w . P w``, ...).
    """
    if lo == 0:
        _sums_geometry(jac, r, npix, h, g)
        _sums_geometry_levels(jac, r, npix, h, g)
        _sums_geometry_contrast(jac, r, npix, h, g)
    _sums_levels(jac, r, npix, h, g)
    h[5, 9], h[5, 10], h[6, 10] = h[6, 8], h[7, 8], h[7, 9]
    for i in range(5, 8):
        for j in range(i, 8):
            h[i, j] = h_const[i - 5, j - 5]
    for i in range(lo, _NP):
        for j in range(i + 1, _NP):
            h[j, i] = h[i, j]


@njit(cache=True, fastmath=False, nogil=True)
def _evaluate(p, kap0, kap1, x, y, v, w, ux, uy, npix, area, prof, jac, r, h_const, h, g):
    """Sum of squared band residuals at ``p``; fills ``h = J^T J`` (full) and ``g = J^T r``."""
    cost = _model_rows(p, kap0, kap1, x, y, v, w, ux, uy, npix, area, prof, jac, r)
    _normal_sums(jac, r, npix, h_const, h, g, 0)
    return cost


@njit(cache=True, fastmath=False, nogil=True)
def _plateau(p, hp, bp, vvp, grad):
    """Plateau cost (clipped at 0) and gradient ``hp lin - bp`` of the linear parameters."""
    cost = vvp
    for i in range(6):
        hl = 0.0
        for j in range(6):
            hl += hp[i, j] * p[5 + j]
        grad[i] = hl - bp[i]
        cost += p[5 + i] * hl - 2.0 * p[5 + i] * bp[i]
    return max(cost, 0.0)


_SMALL_WORK = 4 * _NP * _NP + 36 + 9 + 7 * _NP + 4 * 6
"""Length of `_fit_one`'s work space of small arrays."""


@njit(cache=True, fastmath=False, nogil=True, inline="always")
def _take(buf, start, rows, cols):
    """``buf[start:start + rows * cols]`` as a (rows, cols) array, and the offset after it."""
    end = start + rows * cols
    return buf[start:end].reshape((rows, cols)), end


@njit(cache=True, fastmath=False, nogil=True)
def _fit_one(p, kap0, kap1, x, y, v, w, ux, uy, npix, hp, bp, vvp, n_plateau, radius, prior_scale, pm,
             linear_start, max_iter, step_tol, ls_lo, ls_hi, h_out, area, fast_tol, work, small):
    """Linear start (optional) and Levenberg-Marquardt of one corner, in place on ``p``.

    Returns (data cost, converged); ``h_out`` receives the final normal matrix
    (data and prior), as the reference's.  `work` (at least 18 * npix) and
    `small` (`_SMALL_WORK`) are work space, allocated once per call of `lm_fit`.
    """
    # Per-pixel work arrays (shared by every evaluation), and the normal
    # equations of the accepted point (h, g) and of the trial (swapped on acceptance).
    jac, o = _take(work, 0, _NP, npix)
    prof, o = _take(work, o, 6, npix)
    r, o = _take(work, o, 1, npix)
    r = r[0]
    h, o = _take(small, 0, _NP, _NP)
    h_t, o = _take(small, o, _NP, _NP)
    damped, o = _take(small, o, _NP, _NP)
    full, o = _take(small, o, _NP, _NP)
    a6, o = _take(small, o, 6, 6)
    h_const, o = _take(small, o, 3, 3)
    vec, o = _take(small, o, 7, _NP)
    g, g_t, prior, rhs, step, trial, grad_full = vec[0], vec[1], vec[2], vec[3], vec[4], vec[5], vec[6]
    vec6, o = _take(small, o, 4, 6)
    grad_p, grad_t, b6, lin = vec6[0], vec6[1], vec6[2], vec6[3]
    _constant_rows(ux, uy, w, npix, jac, h_const)
    if linear_start:
        # The grey-level parameters for the start geometry: least squares on
        # the basis (1, ux, uy, prod, ux prod, uy prod) = the Jacobian rows
        # 5..10, band and plateau.  The geometry stays, so the profiles,
        # taken at unit gain, only need the new gain after the solve.
        for i in range(5, _NP):
            p[i] = 0.0
        p[8] = 1.0
        _model_rows(p, kap0, kap1, x, y, v, w, ux, uy, npix, area, prof, jac, r)
        for k in range(npix):
            r[k] = v[k] * w[k]
        _normal_sums(jac, r, npix, h_const, h, g, 5)  # rows 5..10 only: the basis' sums, and g its sums with v w
        for i in range(6):
            for j in range(6):
                a6[i, j] = h[5 + i, 5 + j] + hp[i, j] + (1e-9 if i == j else 0.0)
            b6[i] = g[5 + i] + bp[i]
        _solve(a6, b6, lin)
        for i in range(6):
            p[5 + i] = lin[i]
    npix_used = 0.0
    for k in range(npix):
        npix_used += w[k]
    n_data = npix_used + n_plateau
    if linear_start:
        data_cost = _regain(p, ux, uy, v, w, npix, jac, r)
    else:
        data_cost = _model_rows(p, kap0, kap1, x, y, v, w, ux, uy, npix, area, prof, jac, r)
    _normal_sums(jac, r, npix, h_const, h, g, 0)
    data_cost += _plateau(p, hp, bp, vvp, grad_p)
    noise_var = data_cost / max(n_data - _NP, 1.0)
    prior[:] = 0.0
    level = abs(p[5]) + abs(p[8])
    sd_level = max(1e-3 * radius * level * prior_scale, 1e-3)
    sd_contrast = max(1e-3 * radius * abs(p[8]) * prior_scale, 1e-3)
    prior[6] = prior[7] = noise_var / sd_level**2
    prior[9] = prior[10] = noise_var / sd_contrast**2
    cost = data_cost
    for i in range(_NP):
        cost += prior[i] * (p[i] - pm[i]) * (p[i] - pm[i])
    lam = 1e-3
    last_move = np.inf
    converged = False
    for _ in range(max_iter):
        # Normal equations at the accepted point: band (h, g) + plateau + prior.
        for i in range(_NP):
            for j in range(_NP):
                full[i, j] = h[i, j]
            rhs[i] = g[i] + prior[i] * (p[i] - pm[i])
        for i in range(6):
            rhs[5 + i] += grad_p[i]
            for j in range(6):
                full[5 + i, 5 + j] += hp[i, j]
        for i in range(_NP):
            full[i, i] += prior[i]
        for i in range(_NP):
            grad_full[i] = rhs[i]
            for j in range(_NP):
                damped[i, j] = full[i, j]
            damped[i, i] += lam * full[i, i] + 1e-12
            rhs[i] = -rhs[i]
        _solve(damped, rhs, step)
        move = math.hypot(step[0], step[1])
        rot = max(abs(step[2]), abs(step[3]))
        # Trust region: at most 1 px of corner motion, 0.1 rad of rotation.
        shrink = min(1.0, min(1.0 / max(move, 1e-12), 0.1 / max(rot, 1e-12)))
        for i in range(_NP):
            step[i] *= shrink
            trial[i] = p[i] + step[i]
        trial[4] = min(max(trial[4], ls_lo), ls_hi)
        move = math.hypot(step[0], step[1])
        if move < fast_tol:
            # The last Gauss-Newton step, taken without evaluating the model
            # there: the corner is where the confirmed step would put it, the
            # cost is the quadratic model's prediction, h stays that of the
            # previous point (see the reference).
            pred = 0.0
            for i in range(_NP):
                hs = 0.0
                for j in range(_NP):
                    hs += full[i, j] * step[j]
                pred += step[i] * (grad_full[i] + 0.5 * hs)
            cost += min(pred, 0.0)
            for i in range(_NP):
                p[i] = trial[i]
            last_move = move
            converged = True
            break
        c_trial = (_evaluate(trial, kap0, kap1, x, y, v, w, ux, uy, npix, area, prof, jac, r,
                             h_const, h_t, g_t)
                   + _plateau(trial, hp, bp, vvp, grad_t))
        for i in range(_NP):
            c_trial += prior[i] * (trial[i] - pm[i]) * (trial[i] - pm[i])
        better = c_trial <= cost
        tiny_gain = better and (cost - c_trial <= 1e-9 * cost)
        move = math.hypot(step[0], step[1])
        if better:
            for i in range(_NP):
                p[i] = trial[i]
            h, h_t = h_t, h
            g, g_t = g_t, g
            for i in range(6):
                grad_p[i] = grad_t[i]
            cost = c_trial
            last_move = move
            lam = max(lam * 0.2, 1e-7)
        else:
            lam = lam * 10.0
        if (better and move < step_tol) or tiny_gain or lam > 1e5:
            converged = True
            break
    if last_move < 10 * step_tol:
        converged = True
    # Final normal matrix: band at the accepted point + plateau + prior.
    for i in range(_NP):
        for j in range(_NP):
            h_out[i, j] = h[i, j]
        h_out[i, i] += prior[i]
    for i in range(6):
        for j in range(6):
            h_out[5 + i, 5 + j] += hp[i, j]
    for i in range(_NP):
        cost -= prior[i] * (p[i] - pm[i]) * (p[i] - pm[i])
    return cost, converged


@njit(cache=True, fastmath=False, nogil=True)
def lm_fit(params, kappa, x, y, v, w, ux, uy, npix, hp, bp, vvp, n_plateau, radius, prior_scale, prior_mean,
           linear_start, max_iter, step_tol, ls_lo, ls_hi, area, fast_tol):
    """Fit every corner (serially, without the GIL); see :func:`calib.refine.junction._levenberg_marquardt`.

    Parameters
    ----------
    params : (N, 11) float64 ndarray
        Start parameters; not modified.
    kappa : (N, 2) float64 ndarray
        Fixed edge curvatures, 1/pixels.
    x, y, v, w, ux, uy : (N, P) float64 ndarrays
        Band pixels (see ``junction._Samples``); ``npix`` (N,) int64 the
        number of leading slots in use per corner.
    hp, bp, vvp, n_plateau : (N, 6, 6), (N, 6), (N,), (N,) float64 ndarrays
        Plateau sums.
    radius : (N,) float64 ndarray
        Window radius, pixels (for the gradient prior).
    prior_scale : (N,) float64 ndarray
        Prior standard deviation of the gradients in units of
        ``junction.ILLUMINATION_SLOPE`` (1: the default prior).
    prior_mean : (N, 11) float64 ndarray
        Prior mean of every parameter (only the gradients' have a prior; 0: the default).
    linear_start : bool
        Solve the six grey-level parameters for the start geometry first.
    max_iter : int
    step_tol : float
        Pixels.
    ls_lo, ls_hi : float
        Bounds of log sigma.
    area : bool
        Pixel-area edge profile (else the point-sampled erf).
    fast_tol : float
        Pixels: a corner step below it is the last, taken without evaluating
        the model there (0: every step is evaluated).

    Returns
    -------
    params : (N, 11) ndarray
    cost : (N,) ndarray
        Data cost (band and plateau sum of squares), grey levels^2.
    h : (N, 11, 11) ndarray
        Final normal matrix (data and prior).
    converged : (N,) bool ndarray
    """
    n = params.shape[0]
    out = params.copy()
    cost = np.zeros(n)
    h = np.zeros((n, _NP, _NP))
    conv = np.zeros(n, dtype=np.bool_)
    work = np.empty((_NP + 7) * x.shape[1])  # per-pixel work space of every corner's fit (jac, prof, r)
    small = np.empty(_SMALL_WORK)
    for i in range(n):
        c, ok = _fit_one(out[i], kappa[i, 0], kappa[i, 1], x[i], y[i], v[i], w[i], ux[i], uy[i], npix[i],
                         hp[i], bp[i], vvp[i], n_plateau[i], radius[i], prior_scale[i], prior_mean[i], linear_start, max_iter, step_tol,
                         ls_lo, ls_hi, h[i], area, fast_tol, work, small)
        cost[i] = c
        conv[i] = ok
    return out, cost, h, conv


@njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def corner_covariance(h):
    """The corner block of the inverse of every normal matrix.

    Parameters
    ----------
    h : (N, 11, 11) float64 ndarray
        Normal matrices (``lm_fit``'s `h`).

    Returns
    -------
    (N, 2, 2) float64 ndarray
        ``inv(h[i])[0:2, 0:2]``, from two solves by elimination with partial
        pivoting (:func:`_solve`); not finite where ``h[i]`` is singular (a
        zero pivot divides by zero numpy's way, without an exception).
    """
    n = h.shape[0]
    out = np.empty((n, 2, 2))
    a = np.empty((_NP, _NP))
    b = np.empty(_NP)
    x = np.empty(_NP)
    for i in range(n):
        for k in range(2):
            for r in range(_NP):
                for c in range(_NP):
                    a[r, c] = h[i, r, c]
                b[r] = 1.0 if r == k else 0.0
            _solve(a, b, x)
            out[i, 0, k] = x[0]
            out[i, 1, k] = x[1]
    return out
