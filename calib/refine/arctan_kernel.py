"""Compiled (numba) Levenberg-Marquardt fit of eq. (7) to many profiles.

The same iteration as :func:`calib.refine.arctan.fit_arctan_profiles`'s
numpy reference (start values, damping schedule, stopping rule), one profile
per loop iteration, serial and free of the GIL (the caller splits the profiles
over threads: :mod:`calib.refine.chunks`); the 4x4 systems are solved by
elimination with partial pivoting.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from calib.refine.junction_kernel import _solve  # also sets the threading layer

__all__ = ["arctan_lm", "blur_start", "initial_guess", "usable"]


@njit(cache=True, fastmath=False, nogil=True)
def _cost_grad(a1, a2, a3, a4, x, y, row, h, g):
    """Cost of eq. (7) at ``a1..a4`` for profile ``y[row]``; fills h = J^T J (4, 4) and g = J^T r (4,).

    The parameters come as numbers and the profile as its row index, not as
    array views: each view or array argument costs an atomic reference
    count in and out, which was a sixth of the fit's time.
    """
    for a in range(4):
        g[a] = 0.0
        for b in range(4):
            h[a, b] = 0.0
    cost = 0.0
    for k in range(x.shape[0]):
        u = a2 * x[k] + a3
        at = math.atan(u)
        du = a1 / (1.0 + u * u)
        r = a1 * at + a4 - y[row, k]
        cost += r * r
        j0 = at
        j1 = du * x[k]
        j2 = du
        j3 = 1.0
        g[0] += j0 * r
        g[1] += j1 * r
        g[2] += j2 * r
        g[3] += j3 * r
        h[0, 0] += j0 * j0
        h[0, 1] += j0 * j1
        h[0, 2] += j0 * j2
        h[0, 3] += j0 * j3
        h[1, 1] += j1 * j1
        h[1, 2] += j1 * j2
        h[1, 3] += j1 * j3
        h[2, 2] += j2 * j2
        h[2, 3] += j2 * j3
        h[3, 3] += j3 * j3
    # the lower triangle: the same products summed in the same order (a * b == b * a)
    for a in range(1, 4):
        for b in range(a):
            h[a, b] = h[b, a]
    return cost


@njit(cache=True, fastmath=False, nogil=True)
def initial_guess(x, y):
    """The paper's start values of every profile (see ``arctan._initial_guess``; the same arithmetic).

    Parameters
    ----------
    x : (N,) float64 ndarray
        Abscissae.
    y : (M, N) float64 ndarray
        Profiles.

    Returns
    -------
    (M, 4) float64 ndarray
        ``a1, a2, a3, a4``: half the range over pi, 2, the edge at the middle
        of the steepest step, the mid level.
    """
    m, n = y.shape
    out = np.empty((m, 4))
    for i in range(m):
        y_lo = (y[i, 0] + y[i, 1]) / 2.0
        y_hi = (y[i, n - 2] + y[i, n - 1]) / 2.0
        k = 0
        best = abs(y[i, 1] - y[i, 0])
        if not math.isnan(best):  # numpy's argmax: the first maximum, or the first NaN
            for j in range(1, n - 1):
                d = abs(y[i, j + 1] - y[i, j])
                if math.isnan(d) or d > best:
                    k = j
                    best = d
                    if math.isnan(d):
                        break
        out[i, 0] = (y_hi - y_lo) / math.pi
        out[i, 1] = 2.0
        out[i, 2] = -2.0 * (0.5 * (x[k] + x[k + 1]))
        out[i, 3] = 0.5 * (y_lo + y_hi)
    return out


@njit(cache=True, fastmath=False, nogil=True)
def blur_start(x, y, blur):
    """Start values from a known blur (see ``arctan.blur_start``; the same arithmetic, sums in sample order).

    Parameters
    ----------
    x : (N,) float64 ndarray
        Abscissae, pixels.
    y : (M, N) float64 ndarray
        Profiles.
    blur : (M,) float64 ndarray
        Gaussian blur sigma of each profile's edge, pixels.

    Returns
    -------
    (M, 4) float64 ndarray
        ``a1, a2, a3, a4``: half the range over pi, ``sqrt(pi / 2) / blur``,
        the edge at the centroid of the absolute steps, the mid level.
    """
    m, n = y.shape
    out = np.empty((m, 4))
    slope = math.sqrt(math.pi / 2.0)
    for i in range(m):
        y_lo = (y[i, 0] + y[i, 1]) / 2.0
        y_hi = (y[i, n - 2] + y[i, n - 1]) / 2.0
        total = 0.0
        moment = 0.0
        for j in range(n - 1):
            step = abs(y[i, j + 1] - y[i, j])
            total += step
            moment += step * (0.5 * (x[j] + x[j + 1]))
        edge = moment / total if total > 0.0 else 0.5 * (x[0] + x[n - 1])
        a2 = slope / blur[i]
        out[i, 0] = (y_hi - y_lo) / math.pi
        out[i, 1] = a2
        out[i, 2] = -a2 * edge
        out[i, 3] = 0.5 * (y_lo + y_hi)
    return out


@njit(cache=True, fastmath=False, nogil=True)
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
    chunk = 64  # profiles per task: the work arrays are allocated once per chunk
    for i_chunk in range((m + chunk - 1) // chunk):
        h = np.empty((4, 4))
        g = np.empty(4)
        ht = np.empty((4, 4))
        gt = np.empty(4)
        damped = np.empty((4, 4))
        rhs = np.empty(4)
        step = np.empty(4)
        trial = np.empty(4)
        for i in range(i_chunk * chunk, min(m, (i_chunk + 1) * chunk)):
            # Levenberg-Marquardt of profile i in place on params[i] (the loop here, not in a
            # function of a dozen array arguments: their reference counts cost more than its solves)
            c = _cost_grad(params[i, 0], params[i, 1], params[i, 2], params[i, 3], x, y, i, h, g)
            lam = 1e-3
            for _ in range(max_iter):
                for a in range(4):
                    for b in range(4):
                        damped[a, b] = h[a, b]
                    damped[a, a] += lam * h[a, a] + 1e-9
                    rhs[a] = -g[a]
                _solve(damped, rhs, step)
                for a in range(4):
                    trial[a] = params[i, a] + step[a]
                ct = _cost_grad(trial[0], trial[1], trial[2], trial[3], x, y, i, ht, gt)
                better = ct <= c
                moved = abs(trial[2] / trial[1] - params[i, 2] / params[i, 1])
                if better:
                    for a in range(4):
                        params[i, a] = trial[a]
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


@njit(cache=True, fastmath=False, nogil=True)
def usable(params, converged):
    """``converged & np.isfinite(params).all(axis=1) & (params[:, 1] != 0)``: the fits to use (one pass)."""
    m = params.shape[0]
    ok = np.empty(m, dtype=np.bool_)
    for i in range(m):
        good = converged[i] and params[i, 1] != 0
        for a in range(4):
            good = good and math.isfinite(params[i, a])
        ok[i] = good
    return ok
