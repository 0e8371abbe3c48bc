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
corners agree to 1e-9 px.  fastmath is off (it would reorder sums and change
results by more than that).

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


@njit(cache=True, fastmath=False, nogil=True)
def _pass(p, kap0, kap1, x, y, v, w, ux, uy, npix, h, g, jac_row):
    """Sum of squared band residuals; fills ``h = J^T J`` (full) and ``g = J^T r``.

    ``p`` (11,) parameters; band pixels ``0..npix-1`` with weight ``w``.
    """
    cx, cy, th1, th2 = p[0], p[1], p[2], p[3]
    sig = math.exp(p[4])
    a, bx, by, c, ex, ey = p[5], p[6], p[7], p[8], p[9], p[10]
    inv = 1.0 / (_SQRT2 * sig)
    c1, s1 = math.cos(th1), math.sin(th1)
    c2, s2 = math.cos(th2), math.sin(th2)
    scale0 = _SQRT_2_OVER_PI / sig
    for i in range(_NP):
        g[i] = 0.0
        for j in range(_NP):
            h[i, j] = 0.0
    cost = 0.0
    for k in range(npix):
        wk = w[k]
        if wk == 0.0:
            continue
        dx = x[k] - cx
        dy = y[k] - cy
        al1 = c1 * dx + s1 * dy
        ac1 = -s1 * dx + c1 * dy
        sk1 = ac1 - kap0 * al1 * al1
        z1 = sk1 * inv
        e1 = math.erf(z1)
        al2 = c2 * dx + s2 * dy
        ac2 = -s2 * dx + c2 * dy
        sk2 = ac2 - kap1 * al2 * al2
        z2 = sk2 * inv
        e2 = math.erf(z2)
        prod = e1 * e2
        uxk, uyk = ux[k], uy[k]
        gain = c + ex * uxk + ey * uyk
        model = a + bx * uxk + by * uyk + gain * prod
        r = (model - v[k]) * wk
        cost += r * r
        scale = gain * scale0 * wk
        d1 = scale * e2 * math.exp(-z1 * z1)
        d2 = scale * e1 * math.exp(-z2 * z2)
        k1 = 2.0 * kap0 * al1
        k2 = 2.0 * kap1 * al2
        jac_row[0] = d1 * (s1 + k1 * c1) + d2 * (s2 + k2 * c2)
        jac_row[1] = d1 * (k1 * s1 - c1) + d2 * (k2 * s2 - c2)
        jac_row[2] = -d1 * (al1 + k1 * ac1)
        jac_row[3] = -d2 * (al2 + k2 * ac2)
        jac_row[4] = -(d1 * sk1 + d2 * sk2)
        jac_row[5] = wk
        jac_row[6] = uxk * wk
        jac_row[7] = uyk * wk
        pw = prod * wk
        jac_row[8] = pw
        jac_row[9] = uxk * pw
        jac_row[10] = uyk * pw
        for i in range(_NP):
            ji = jac_row[i]
            g[i] += ji * r
            for j in range(i, _NP):
                h[i, j] += ji * jac_row[j]
    for i in range(_NP):
        for j in range(i):
            h[i, j] = h[j, i]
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
             linear_start, max_iter, step_tol, ls_lo, ls_hi, h_out):
    """Linear start (optional) and Levenberg-Marquardt of one corner, in place on ``p``.

    Returns (data cost, converged); ``h_out`` receives the final normal matrix
    (data and prior), as the reference's.
    """
    h = np.empty((_NP, _NP))
    g = np.empty(_NP)
    jr = np.empty(_NP)
    grad_p = np.empty(6)
    if linear_start:
        # Basis (1, ux, uy, prod, ux prod, uy prod): the Jacobian rows 5..10.
        _pass(p, kap0, kap1, x, y, v, w, ux, uy, npix, h, g, jr)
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
    data_cost = _pass(p, kap0, kap1, x, y, v, w, ux, uy, npix, h, g, jr) + _plateau(p, hp, bp, vvp, grad_p)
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
        c_trial = (_pass(trial, kap0, kap1, x, y, v, w, ux, uy, npix, h_t, g_t, jr)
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
           linear_start, max_iter, step_tol, ls_lo, ls_hi):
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
                         ls_lo, ls_hi, h[i])
        cost[i] = c
        conv[i] = ok
    return out, cost, h, conv
