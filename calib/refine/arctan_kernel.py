"""Compiled (numba) Levenberg-Marquardt fit of eq. (7) to many profiles.

The same iteration as :func:`calib.refine.arctan.fit_arctan_profiles`'s
numpy reference (start values, damping schedule, stopping rule), one profile
per loop iteration, profiles in parallel; the 4x4 systems are solved by
elimination with partial pivoting.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from calib.refine.junction_kernel import _solve  # also sets the threading layer

__all__ = ["arctan_lm"]


@njit(cache=True, fastmath=False, nogil=True)
def _cost_grad(p, x, y, h, g):
    """Cost of eq. (7) at p; fills h = J^T J (4, 4) and g = J^T r (4,)."""
    a1, a2, a3, a4 = p[0], p[1], p[2], p[3]
    for i in range(4):
        g[i] = 0.0
        for j in range(4):
            h[i, j] = 0.0
    cost = 0.0
    jr = np.empty(4)
    for k in range(x.shape[0]):
        u = a2 * x[k] + a3
        at = math.atan(u)
        du = a1 / (1.0 + u * u)
        r = a1 * at + a4 - y[k]
        cost += r * r
        jr[0] = at
        jr[1] = du * x[k]
        jr[2] = du
        jr[3] = 1.0
        for i in range(4):
            g[i] += jr[i] * r
            for j in range(4):
                h[i, j] += jr[i] * jr[j]
    return cost


@njit(cache=True, fastmath=False, parallel=True)
def arctan_lm(start, x, y, max_iter, edge_tol):
    """Fit every profile from its start values.

    Parameters
    ----------
    start : (M, 4) float64 ndarray
        ``a1, a2, a3, a4`` start values.
    x : (N,) float64 ndarray
        Abscissae.
    y : (M, N) float64 ndarray
        Profiles.
    max_iter : int
    edge_tol : float
        Convergence when an accepted step moves ``-a3/a2`` less than this.

    Returns
    -------
    params : (M, 4), cost : (M,), converged : (M,) bool
    """
    m = y.shape[0]
    params = start.copy()
    cost = np.zeros(m)
    conv = np.zeros(m, dtype=np.bool_)
    for i in prange(m):
        p = params[i]
        h = np.empty((4, 4))
        g = np.empty(4)
        ht = np.empty((4, 4))
        gt = np.empty(4)
        damped = np.empty((4, 4))
        rhs = np.empty(4)
        step = np.empty(4)
        trial = np.empty(4)
        c = _cost_grad(p, x, y[i], h, g)
        lam = 1e-3
        for _ in range(max_iter):
            for a in range(4):
                for b in range(4):
                    damped[a, b] = h[a, b]
                damped[a, a] += lam * h[a, a] + 1e-9
                rhs[a] = -g[a]
            _solve(damped, rhs, step)
            for a in range(4):
                trial[a] = p[a] + step[a]
            ct = _cost_grad(trial, x, y[i], ht, gt)
            better = ct <= c
            moved = abs(trial[2] / trial[1] - p[2] / p[1])
            if better:
                for a in range(4):
                    p[a] = trial[a]
                    g[a] = gt[a]
                    for b in range(4):
                        h[a, b] = ht[a, b]
                c = ct
                lam = max(lam / 3.0, 1e-12)
            else:
                lam = lam * 4.0
            if (better and moved < edge_tol) or lam > 1e8:
                conv[i] = True
                break
        cost[i] = c
    return params, cost, conv
