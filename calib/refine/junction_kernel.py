"""Compiled (numba) Levenberg-Marquardt of the blurred X-junction model.

The same estimator as the numpy reference in :mod:`calib.refine.junction`
(``_linear_start`` followed by ``_levenberg_marquardt``), written as one
loop per corner: a single pass over the corner's band pixels evaluates the
model, its 11 Jacobian entries and accumulates the normal equations
``H = J^T J`` (upper triangle, 66 sums) and ``g = J^T r`` together, so that
no (N, 11, P) array is ever formed; the plateau enters through its sums
``hp, bp, vvp`` exactly as in the reference.  Corners run in parallel
(``numba.prange``) and each stops as soon as it has converged.  The 11x11
(and 6x6) systems are solved by Gaussian elimination with partial pivoting.

The arithmetic is the reference's, term by term, up to summation order and
the last bit of ``erf``/``exp``; ``tests/test_junction_kernel.py`` checks the
corners agree to 1e-9 px (measured: 6e-14 px).  fastmath is off except for
FMA contraction and reassociation of the pixel sums in ``_pass`` (relative
changes of about 1e-15; 86 -> 55 ns per pixel); the other fastmath flags
(no NaN/inf, approximate functions) are not used.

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
from numba import config, njit, prange

__all__ = ["lm_fit"]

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
dropped (a change of 1e-16 relative, against the reference's full sums), which
skips the transcendental functions for most band pixels of the other edge."""
_NP = 11


@njit(cache=True, fastmath=False, nogil=True)
def _solve(a, b, out):
    """Solve ``a x = b`` in place (a, b are destroyed) by elimination with partial pivoting."""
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


@njit(cache=True, fastmath=False, nogil=True, inline="always")
def _point_erf(sk, inv, scale0):
    """Point-sampled edge: E = erf(s / (sqrt 2 sigma)), dE/ds, dE/dlog(sigma)."""
    z = sk * inv
    if abs(z) > _FAR:
        return (1.0 if z > 0 else -1.0), 0.0, 0.0
    d = scale0 * math.exp(-z * z)
    return math.erf(z), d, -sk * d


@njit(cache=True, fastmath=False, nogil=True, inline="always")
def _box_erf(sk, inv, sig):
    """Pixel-area edge (unit box along the normal): E, dE/ds, dE/dlog(sigma); eqs. (B1)-(B3)."""
    za = (sk + 0.5) * inv
    zb = (sk - 0.5) * inv
    if zb > _FAR:
        return 1.0, 0.0, 0.0
    if za < -_FAR:
        return -1.0, 0.0, 0.0
    ea = math.erf(za)
    eb = math.erf(zb)
    xa = math.exp(-za * za)
    xb = math.exp(-zb * zb)
    e = (_SQRT2 * sig) * (za * ea - zb * eb + (xa - xb) * _INV_SQRT_PI)
    return e, ea - eb, (_SQRT_2_OVER_PI * sig) * (xa - xb)


@njit(cache=True, fastmath={"contract", "reassoc"}, nogil=True)
def _pass(p, kap0, kap1, x, y, v, w, ux, uy, npix, h, g, area):
    """Sum of squared band residuals; fills ``h = J^T J`` (full) and ``g = J^T r``.

    ``p`` (11,) parameters; band pixels ``0..npix-1`` with weight ``w``;
    `area`: the pixel-area edge profile (else the point-sampled erf, see
    :mod:`calib.refine.junction`).  The 66 sums of ``h`` and 11 of ``g`` are scalar accumulators (written
    out below, generated), which keeps them in registers: a loop over a
    (11, 11) array costs three times the model itself.
    """
    cx, cy, th1, th2 = p[0], p[1], p[2], p[3]
    sig = math.exp(p[4])
    a, bx, by, c, ex, ey = p[5], p[6], p[7], p[8], p[9], p[10]
    inv = 1.0 / (_SQRT2 * sig)
    c1, s1 = math.cos(th1), math.sin(th1)
    c2, s2 = math.cos(th2), math.sin(th2)
    scale0 = _SQRT_2_OVER_PI / sig
    cost = 0.0
    h0_0 = h0_1 = h0_2 = h0_3 = h0_4 = h0_5 = h0_6 = h0_7 = 0.0
    h0_8 = h0_9 = h0_10 = h1_1 = h1_2 = h1_3 = h1_4 = h1_5 = 0.0
    h1_6 = h1_7 = h1_8 = h1_9 = h1_10 = h2_2 = h2_3 = h2_4 = 0.0
    h2_5 = h2_6 = h2_7 = h2_8 = h2_9 = h2_10 = h3_3 = h3_4 = 0.0
    h3_5 = h3_6 = h3_7 = h3_8 = h3_9 = h3_10 = h4_4 = h4_5 = 0.0
    h4_6 = h4_7 = h4_8 = h4_9 = h4_10 = h5_5 = h5_6 = h5_7 = 0.0
    h5_8 = h5_9 = h5_10 = h6_6 = h6_7 = h6_8 = h6_9 = h6_10 = 0.0
    h7_7 = h7_8 = h7_9 = h7_10 = h8_8 = h8_9 = h8_10 = h9_9 = 0.0
    h9_10 = h10_10 = g0 = g1 = g2 = g3 = g4 = g5 = 0.0
    g6 = g7 = g8 = g9 = g10 = 0.0
    for k in range(npix):
        wk = w[k]
        if wk == 0.0:
            continue
        dx = x[k] - cx
        dy = y[k] - cy
        al1 = c1 * dx + s1 * dy
        ac1 = -s1 * dx + c1 * dy
        sk1 = ac1 - kap0 * al1 * al1
        al2 = c2 * dx + s2 * dy
        ac2 = -s2 * dx + c2 * dy
        sk2 = ac2 - kap1 * al2 * al2
        if area:
            e1, q1, l1 = _box_erf(sk1, inv, sig)
            e2, q2, l2 = _box_erf(sk2, inv, sig)
        else:
            e1, q1, l1 = _point_erf(sk1, inv, scale0)
            e2, q2, l2 = _point_erf(sk2, inv, scale0)
        prod = e1 * e2
        uxk, uyk = ux[k], uy[k]
        gain = c + ex * uxk + ey * uyk
        model = a + bx * uxk + by * uyk + gain * prod
        r = (model - v[k]) * wk
        cost += r * r
        scale = gain * wk
        d1 = scale * e2 * q1
        d2 = scale * e1 * q2
        k1 = 2.0 * kap0 * al1
        k2 = 2.0 * kap1 * al2
        j0 = d1 * (s1 + k1 * c1) + d2 * (s2 + k2 * c2)
        j1 = d1 * (k1 * s1 - c1) + d2 * (k2 * s2 - c2)
        j2 = -d1 * (al1 + k1 * ac1)
        j3 = -d2 * (al2 + k2 * ac2)
        j4 = scale * (e2 * l1 + e1 * l2)
        j5 = wk
        j6 = uxk * wk
        j7 = uyk * wk
        pw = prod * wk
        j8 = pw
        j9 = uxk * pw
        j10 = uyk * pw
        g0 += j0 * r
        g1 += j1 * r
        g2 += j2 * r
        g3 += j3 * r
        g4 += j4 * r
        g5 += j5 * r
        g6 += j6 * r
        g7 += j7 * r
        g8 += j8 * r
        g9 += j9 * r
        g10 += j10 * r
        h0_0 += j0 * j0
        h0_1 += j0 * j1
        h0_2 += j0 * j2
        h0_3 += j0 * j3
        h0_4 += j0 * j4
        h0_5 += j0 * j5
        h0_6 += j0 * j6
        h0_7 += j0 * j7
        h0_8 += j0 * j8
        h0_9 += j0 * j9
        h0_10 += j0 * j10
        h1_1 += j1 * j1
        h1_2 += j1 * j2
        h1_3 += j1 * j3
        h1_4 += j1 * j4
        h1_5 += j1 * j5
        h1_6 += j1 * j6
        h1_7 += j1 * j7
        h1_8 += j1 * j8
        h1_9 += j1 * j9
        h1_10 += j1 * j10
        h2_2 += j2 * j2
        h2_3 += j2 * j3
        h2_4 += j2 * j4
        h2_5 += j2 * j5
        h2_6 += j2 * j6
        h2_7 += j2 * j7
        h2_8 += j2 * j8
        h2_9 += j2 * j9
        h2_10 += j2 * j10
        h3_3 += j3 * j3
        h3_4 += j3 * j4
        h3_5 += j3 * j5
        h3_6 += j3 * j6
        h3_7 += j3 * j7
        h3_8 += j3 * j8
        h3_9 += j3 * j9
        h3_10 += j3 * j10
        h4_4 += j4 * j4
        h4_5 += j4 * j5
        h4_6 += j4 * j6
        h4_7 += j4 * j7
        h4_8 += j4 * j8
        h4_9 += j4 * j9
        h4_10 += j4 * j10
        h5_5 += j5 * j5
        h5_6 += j5 * j6
        h5_7 += j5 * j7
        h5_8 += j5 * j8
        h5_9 += j5 * j9
        h5_10 += j5 * j10
        h6_6 += j6 * j6
        h6_7 += j6 * j7
        h6_8 += j6 * j8
        h6_9 += j6 * j9
        h6_10 += j6 * j10
        h7_7 += j7 * j7
        h7_8 += j7 * j8
        h7_9 += j7 * j9
        h7_10 += j7 * j10
        h8_8 += j8 * j8
        h8_9 += j8 * j9
        h8_10 += j8 * j10
        h9_9 += j9 * j9
        h9_10 += j9 * j10
        h10_10 += j10 * j10
    g[0] = g0
    g[1] = g1
    g[2] = g2
    g[3] = g3
    g[4] = g4
    g[5] = g5
    g[6] = g6
    g[7] = g7
    g[8] = g8
    g[9] = g9
    g[10] = g10
    h[0, 0] = h0_0
    h[0, 1] = h[1, 0] = h0_1
    h[0, 2] = h[2, 0] = h0_2
    h[0, 3] = h[3, 0] = h0_3
    h[0, 4] = h[4, 0] = h0_4
    h[0, 5] = h[5, 0] = h0_5
    h[0, 6] = h[6, 0] = h0_6
    h[0, 7] = h[7, 0] = h0_7
    h[0, 8] = h[8, 0] = h0_8
    h[0, 9] = h[9, 0] = h0_9
    h[0, 10] = h[10, 0] = h0_10
    h[1, 1] = h1_1
    h[1, 2] = h[2, 1] = h1_2
    h[1, 3] = h[3, 1] = h1_3
    h[1, 4] = h[4, 1] = h1_4
    h[1, 5] = h[5, 1] = h1_5
    h[1, 6] = h[6, 1] = h1_6
    h[1, 7] = h[7, 1] = h1_7
    h[1, 8] = h[8, 1] = h1_8
    h[1, 9] = h[9, 1] = h1_9
    h[1, 10] = h[10, 1] = h1_10
    h[2, 2] = h2_2
    h[2, 3] = h[3, 2] = h2_3
    h[2, 4] = h[4, 2] = h2_4
    h[2, 5] = h[5, 2] = h2_5
    h[2, 6] = h[6, 2] = h2_6
    h[2, 7] = h[7, 2] = h2_7
    h[2, 8] = h[8, 2] = h2_8
    h[2, 9] = h[9, 2] = h2_9
    h[2, 10] = h[10, 2] = h2_10
    h[3, 3] = h3_3
    h[3, 4] = h[4, 3] = h3_4
    h[3, 5] = h[5, 3] = h3_5
    h[3, 6] = h[6, 3] = h3_6
    h[3, 7] = h[7, 3] = h3_7
    h[3, 8] = h[8, 3] = h3_8
    h[3, 9] = h[9, 3] = h3_9
    h[3, 10] = h[10, 3] = h3_10
    h[4, 4] = h4_4
    h[4, 5] = h[5, 4] = h4_5
    h[4, 6] = h[6, 4] = h4_6
    h[4, 7] = h[7, 4] = h4_7
    h[4, 8] = h[8, 4] = h4_8
    h[4, 9] = h[9, 4] = h4_9
    h[4, 10] = h[10, 4] = h4_10
    h[5, 5] = h5_5
    h[5, 6] = h[6, 5] = h5_6
    h[5, 7] = h[7, 5] = h5_7
    h[5, 8] = h[8, 5] = h5_8
    h[5, 9] = h[9, 5] = h5_9
    h[5, 10] = h[10, 5] = h5_10
    h[6, 6] = h6_6
    h[6, 7] = h[7, 6] = h6_7
    h[6, 8] = h[8, 6] = h6_8
    h[6, 9] = h[9, 6] = h6_9
    h[6, 10] = h[10, 6] = h6_10
    h[7, 7] = h7_7
    h[7, 8] = h[8, 7] = h7_8
    h[7, 9] = h[9, 7] = h7_9
    h[7, 10] = h[10, 7] = h7_10
    h[8, 8] = h8_8
    h[8, 9] = h[9, 8] = h8_9
    h[8, 10] = h[10, 8] = h8_10
    h[9, 9] = h9_9
    h[9, 10] = h[10, 9] = h9_10
    h[10, 10] = h10_10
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


@njit(cache=True, fastmath=False, nogil=True)
def _fit_one(p, kap0, kap1, x, y, v, w, ux, uy, npix, hp, bp, vvp, n_plateau, radius,
             linear_start, max_iter, step_tol, ls_lo, ls_hi, h_out, area, fast_stop):
    """Linear start (optional) and Levenberg-Marquardt of one corner, in place on ``p``.

    Returns (data cost, converged); ``h_out`` receives the final normal matrix
    (data and prior), as the reference's.
    """
    h = np.empty((_NP, _NP))
    g = np.empty(_NP)
    grad_p = np.empty(6)
    if linear_start:
        # Basis (1, ux, uy, prod, ux prod, uy prod): the Jacobian rows 5..10.
        _pass(p, kap0, kap1, x, y, v, w, ux, uy, npix, h, g, area)
        # g holds J^T r = J^T (model - v); we need B^T v = B^T model - g, and
        # B^T model = (B^T B) lin for the model's own linear part.
        a6 = np.empty((6, 6))
        b6 = np.empty(6)
        for i in range(6):
            acc = 0.0
            for j in range(6):
                a6[i, j] = h[5 + i, 5 + j] + hp[i, j] + (1e-9 if i == j else 0.0)
                acc += h[5 + i, 5 + j] * p[5 + j]
            b6[i] = acc - g[5 + i] + bp[i]
        lin = np.empty(6)
        _solve(a6, b6, lin)
        for i in range(6):
            p[5 + i] = lin[i]
    npix_used = 0.0
    for k in range(npix):
        npix_used += w[k]
    n_data = npix_used + n_plateau
    data_cost = _pass(p, kap0, kap1, x, y, v, w, ux, uy, npix, h, g, area) + _plateau(p, hp, bp, vvp, grad_p)
    noise_var = data_cost / max(n_data - _NP, 1.0)
    prior = np.zeros(_NP)
    level = abs(p[5]) + abs(p[8])
    sd_level = max(1e-3 * radius * level, 1e-3)
    sd_contrast = max(1e-3 * radius * abs(p[8]), 1e-3)
    prior[6] = prior[7] = noise_var / sd_level**2
    prior[9] = prior[10] = noise_var / sd_contrast**2
    cost = data_cost
    for i in range(_NP):
        cost += prior[i] * p[i] * p[i]
    lam = 1e-3
    last_move = np.inf
    converged = False
    damped = np.empty((_NP, _NP))
    rhs = np.empty(_NP)
    step = np.empty(_NP)
    trial = np.empty(_NP)
    h_t = np.empty((_NP, _NP))
    g_t = np.empty(_NP)
    grad_t = np.empty(6)
    full = np.empty((_NP, _NP))
    grad_full = np.empty(_NP)
    for _ in range(max_iter):
        # Normal equations at the accepted point: band (h, g) + plateau + prior.
        for i in range(_NP):
            for j in range(_NP):
                full[i, j] = h[i, j]
            rhs[i] = g[i] + prior[i] * p[i]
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
        if fast_stop and move < step_tol:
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
        c_trial = (_pass(trial, kap0, kap1, x, y, v, w, ux, uy, npix, h_t, g_t, area)
                   + _plateau(trial, hp, bp, vvp, grad_t))
        for i in range(_NP):
            c_trial += prior[i] * trial[i] * trial[i]
        better = c_trial <= cost
        tiny_gain = better and (cost - c_trial <= 1e-9 * cost)
        move = math.hypot(step[0], step[1])
        if better:
            for i in range(_NP):
                p[i] = trial[i]
                g[i] = g_t[i]
                for j in range(_NP):
                    h[i, j] = h_t[i, j]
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
        cost -= prior[i] * p[i] * p[i]
    return cost, converged


@njit(cache=True, fastmath=False, parallel=True)
def lm_fit(params, kappa, x, y, v, w, ux, uy, npix, hp, bp, vvp, n_plateau, radius,
           linear_start, max_iter, step_tol, ls_lo, ls_hi, area, fast_stop):
    """Fit every corner (in parallel); see :func:`calib.refine.junction._levenberg_marquardt`.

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
    linear_start : bool
        Solve the six grey-level parameters for the start geometry first.
    max_iter : int
    step_tol : float
        Pixels.
    ls_lo, ls_hi : float
        Bounds of log sigma.
    area : bool
        Pixel-area edge profile (else the point-sampled erf).
    fast_stop : bool
        Take a step below `step_tol` without evaluating the model there.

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
    for i in prange(n):
        c, ok = _fit_one(out[i], kappa[i, 0], kappa[i, 1], x[i], y[i], v[i], w[i], ux[i], uy[i], npix[i],
                         hp[i], bp[i], vvp[i], n_plateau[i], radius[i], linear_start, max_iter, step_tol,
                         ls_lo, ls_hi, h[i], area, fast_stop)
        cost[i] = c
        conv[i] = ok
    return out, cost, h, conv
