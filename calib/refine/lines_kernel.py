"""Compiled (numba) robust total-least-squares lines (step 5 of the paper).

The same iteration as :func:`calib.refine.lines.fit_lines_tls`'s numpy
reference: weighted centroid and 2x2 scatter per group, the principal axis
by ``atan2``, then Tukey re-weighting with the scale from each group's lower
median absolute residual.  Group sums run over the points in input order, as
the reference's ``bincount``; one pass over the points per sum, and the
medians by quickselect in place, so the cost is linear in the number of
points (the reference sorts them on every re-weighting pass).  Lines are ``normal . q = rho``, q = (x, y) pixels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from calib.refine.quickselect import kth_smallest

__all__ = ["tls_lines"]


@njit(cache=True, fastmath=False, nogil=True)
def _weighted_tls(points, group, weight, n_groups, normal, rho):
    """One weighted TLS line per group into normal (G, 2) and rho (G,)."""
    m = points.shape[0]
    w = np.zeros(n_groups)
    sx = np.zeros(n_groups)
    sy = np.zeros(n_groups)
    for k in range(m):
        gk = group[k]
        w[gk] += weight[k]
        sx[gk] += weight[k] * points[k, 0]
        sy[gk] += weight[k] * points[k, 1]
    mx = np.empty(n_groups)
    my = np.empty(n_groups)
    for j in range(n_groups):
        safe = w[j] if w[j] > 0 else 1.0
        mx[j] = sx[j] / safe
        my[j] = sy[j] / safe
    sxx = np.zeros(n_groups)
    syy = np.zeros(n_groups)
    sxy = np.zeros(n_groups)
    for k in range(m):
        gk = group[k]
        ex = points[k, 0] - mx[gk]
        ey = points[k, 1] - my[gk]
        sxx[gk] += weight[k] * ex * ex
        syy[gk] += weight[k] * ey * ey
        sxy[gk] += weight[k] * ex * ey
    for j in range(n_groups):
        safe = w[j] if w[j] > 0 else 1.0
        theta = 0.5 * math.atan2(2.0 * (sxy[j] / safe), sxx[j] / safe - syy[j] / safe)
        normal[j, 0] = -math.sin(theta)
        normal[j, 1] = math.cos(theta)
        rho[j] = normal[j, 0] * mx[j] + normal[j, 1] * my[j]


@njit(cache=True, fastmath=False, nogil=True)
def tls_lines(points, group, n_groups, prior, n_iter, tukey_c, min_scale):
    """Robust TLS lines; see :func:`calib.refine.lines.fit_lines_tls` (``robust`` is ``n_iter > 0``).

    Parameters
    ----------
    points : (M, 2) float64 ndarray
        (x, y) pixels.
    group : (M,) int64 ndarray
        Group of each point, in [0, n_groups).
    n_groups : int
    prior : (M,) float64 ndarray
        Prior weights.
    n_iter : int
        Re-weighting passes (0: plain weighted TLS).
    tukey_c, min_scale : float
        Tukey's constant (units of the robust scale) and the scale's floor, pixels.

    Returns
    -------
    normal : (G, 2), rho : (G,), weight : (M,) float64 ndarrays
    """
    m = points.shape[0]
    normal = np.empty((n_groups, 2))
    rho = np.empty(n_groups)
    weight = prior.copy()
    _weighted_tls(points, group, weight, n_groups, normal, rho)
    counts = np.zeros(n_groups, dtype=np.int64)
    for k in range(m):
        counts[group[k]] += 1
    starts = np.zeros(n_groups + 1, dtype=np.int64)
    for j in range(n_groups):
        starts[j + 1] = starts[j] + counts[j]
    resid = np.empty(m)
    by_group = np.empty(m)
    fill = np.empty(n_groups, dtype=np.int64)
    scale = np.empty(n_groups)
    for _ in range(n_iter):
        for j in range(n_groups):
            fill[j] = starts[j]
        for k in range(m):
            gk = group[k]
            resid[k] = points[k, 0] * normal[gk, 0] + points[k, 1] * normal[gk, 1] - rho[gk]
            by_group[fill[gk]] = abs(resid[k])
            fill[gk] += 1
        for j in range(n_groups):
            med = 0.0
            if counts[j] > 0:
                med = kth_smallest(by_group[starts[j]:starts[j + 1]], counts[j], (counts[j] - 1) // 2)
            scale[j] = max(1.4826 * med, min_scale)
        for k in range(m):
            u = resid[k] / (tukey_c * scale[group[k]])
            t = 1.0 - u * u
            weight[k] = prior[k] * (t * t if abs(u) < 1.0 else 0.0)
        _weighted_tls(points, group, weight, n_groups, normal, rho)
    return normal, rho, weight
