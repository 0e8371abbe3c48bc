"""Compiled (numba) steps 5 and 6 of the edge stage: edge points, lines and the Fig. 4 corner.

One kernel call for what ``calib.refine.edge_method._steps_5_and_6`` (the
numpy reference) does in some forty small numpy calls on all corners:

- the sub-pixel edge point of every fitted profile, eq. (10), and its arm
  (the side of the corner it lies on along its edge), the points too far
  off their pixel, too near the corner or not finite left out;
- the fit-quality weight of each point;
- the robust total-least-squares lines of every arm and of every edge
  (:func:`calib.refine.lines_kernel.tls_lines`, the same kernel the
  reference calls) with :func:`calib.refine.lines.fit_lines_tls`'s counts and
  validity;
- the Fig. 4 form decision (:func:`calib.refine.intersect.arms_collinear`)
  and the corner (:func:`calib.refine.intersect.corner_from_arm_lines`);
- the residual RMS about the edge lines, the point counts and the contrast.

The arithmetic is the reference's, operation by operation, and its sums run
in the same order (points in input order per group, the four intersections
in order), so the results are the same to the last bit
(``tests/test_edge_corner_kernel.py``).  The trigonometric functions of the
reference (``np.cos``/``np.sin`` of the edge angles, ``np.arctan2`` of the
final normals) stay in numpy, in the caller: numpy's vectorised versions may
round differently from ``math``'s.  Coordinates are (x, y) pixels, integer
values pixel centres; lines are ``normal . q = rho``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from calib.refine.lines_kernel import tls_lines

__all__ = ["edge_corners"]

_DBL_MAX = np.finfo(np.float64).max


@njit(cache=True, fastmath=False, nogil=True)
def _maximum(a, b):
    """``np.maximum(a, b)`` of two floats: NaN if either is NaN."""
    if math.isnan(a) or math.isnan(b):
        return math.nan
    return a if a >= b else b


@njit(cache=True, fastmath=False, nogil=True)
def _nan_to_num(v):
    """``np.nan_to_num(v)`` of a float: NaN to 0, infinities to the largest finite floats."""
    if math.isnan(v):
        return 0.0
    if math.isinf(v):
        return _DBL_MAX if v > 0 else -_DBL_MAX
    return v


@njit(cache=True, fastmath=False, nogil=True)
def _count_and_invalidate(group, weight, n_groups, rho):
    """Points of non-zero weight per group; rho set NaN where fewer than 2 (``lines._line_fits``)."""
    count = np.zeros(n_groups, dtype=np.int64)
    for k in range(group.shape[0]):
        if weight[k] > 0:
            count[group[k]] += 1
    for j in range(n_groups):
        if count[j] < 2:
            rho[j] = math.nan
    return count


@njit(cache=True, fastmath=False, nogil=True)
def _intersect(n1x, n1y, r1, n2x, n2y, r2):
    """``intersect.intersect_lines`` of one pair of lines: (x, y), NaN for parallel lines."""
    det = n1x * n2y - n1y * n2x
    if abs(det) < 1e-9:
        det = math.nan
    return (r1 * n2y - r2 * n1y) / det, (n1x * r2 - n2x * r1) / det


@njit(cache=True, fastmath=False, nogil=True)
def edge_corners(params, fit_rms, good, xy, normals, corner, edge, centres, cos_t, sin_t, min_distance,
                 use_min_distance, weight_by_fit, n_samples, n_iter, tukey_c, min_scale, cos_angle_tol, offset_tol):
    """Steps 5 and 6 for all corners; see ``edge_method._steps_5_and_6`` (the same results).

    Parameters
    ----------
    params : (M, 4) float64 ndarray
        Fitted eq. (7) parameters ``a1..a4`` of each profile.
    fit_rms : (M,) float64 ndarray
        RMS residual of each profile fit, grey levels.
    good : (M,) bool ndarray
        Profile fits that converged.
    xy, normals : (M, 2) float64 ndarrays
        Each profile's edge pixel centre (x, y) and unit normal.
    corner, edge : (M,) int64 ndarrays
        Corner (ascending) and edge (0, 1) of each profile.
    centres : (N, 2) float64 ndarray
        Coarse corners (x, y), pixels.
    cos_t, sin_t : (N, 2) float64 ndarrays
        Cosine and sine of the edges' histogram angles.
    min_distance : (N,) float64 ndarray
        Least distance of an edge point from its corner along its edge, pixels.
    use_min_distance, weight_by_fit : bool
        Leave out the points nearer than `min_distance`; weight the points by
        their profile fit's inverse variance.
    n_samples : int
        Samples per profile (the profile's centre is sample ``(n + 1) / 2``).
    n_iter : int
        Tukey re-weighting passes of the line fits (0: plain TLS).
    tukey_c, min_scale : float
        Tukey's constant and the robust scale's floor, pixels.
    cos_angle_tol, offset_tol : float
        Cosine of the arms' collinearity angle tolerance; their offset tolerance, pixels.

    Returns
    -------
    refined : (N, 2), form : (N,) int64, edge_normal : (N, 2, 2), edge_rho : (N, 2), arm_normal : (N, 2, 2, 2), arm_rho : (N, 2, 2),
    line_rms : (N,), n_points : (N,) int64, contrast : (N,),
    points : (K, 2), point_corner, point_edge : (K,) int64, point_weight : (K,)
    """
    m = params.shape[0]
    n = centres.shape[0]
    # Step 5's points: eq. (10) from the centre pixel, their arm and weight.
    centre_sample = (n_samples + 1) / 2.0
    keep = np.empty(m, dtype=np.int64)
    pts_all = np.empty((m, 2))
    arm = np.empty(m, dtype=np.int64)
    amp = np.empty(m)
    n_keep = 0
    for k in range(m):
        offset = -params[k, 2] / params[k, 1] - centre_sample
        px = xy[k, 0] + offset * normals[k, 0]
        py = xy[k, 1] + offset * normals[k, 1]
        pts_all[k, 0] = px
        pts_all[k, 1] = py
        amp[k] = math.pi * abs(params[k, 0])
        i, e = corner[k], edge[k]
        along = (px - centres[i, 0]) * cos_t[i, e] + (py - centres[i, 1]) * sin_t[i, e]
        arm[k] = 1 if along > 0 else 0
        ok = good[k] and abs(offset) <= 1.0
        if use_min_distance:
            ok = ok and abs(along) >= min_distance[i]
        ok = ok and math.isfinite(px) and math.isfinite(py)
        if ok:
            keep[n_keep] = k
            n_keep += 1
    pts = np.empty((n_keep, 2))
    pc = np.empty(n_keep, dtype=np.int64)
    pe = np.empty(n_keep, dtype=np.int64)
    pw = np.empty(n_keep)
    p_amp = np.empty(n_keep)
    arm_group = np.empty(n_keep, dtype=np.int64)
    edge_group = np.empty(n_keep, dtype=np.int64)
    for j in range(n_keep):
        k = keep[j]
        pts[j, 0] = pts_all[k, 0]
        pts[j, 1] = pts_all[k, 1]
        pc[j] = corner[k]
        pe[j] = edge[k]
        p_amp[j] = amp[k]
        if weight_by_fit:
            floor = 1e-3 * _maximum(amp[k], 1.0)
            pw[j] = 1.0 / _maximum(fit_rms[k], floor) ** 2
        else:
            pw[j] = 1.0
        edge_group[j] = pc[j] * 2 + pe[j]
        arm_group[j] = edge_group[j] * 2 + arm[k]

    # Step 5's lines: each arm, each edge (both arms).
    arm_n, arm_r, arm_w = tls_lines(pts, arm_group, 4 * n, pw, n_iter, tukey_c, min_scale)
    edge_n, edge_r, edge_w = tls_lines(pts, edge_group, 2 * n, pw, n_iter, tukey_c, min_scale)
    arm_count = _count_and_invalidate(arm_group, arm_w, 4 * n, arm_r)
    edge_count = _count_and_invalidate(edge_group, edge_w, 2 * n, edge_r)

    edge_normal = edge_n.reshape((n, 2, 2))
    edge_rho = edge_r.reshape((n, 2))
    edge_valid = np.empty(2, dtype=np.bool_)
    arm_normal = np.empty((n, 2, 2, 2))
    arm_rho = np.empty((n, 2, 2))
    refined = np.empty((n, 2))
    form = np.empty(n, dtype=np.int64)
    lx = np.empty((2, 2))  # the two candidate lines of each edge
    ly = np.empty((2, 2))
    lr = np.empty((2, 2))
    for i in range(n):
        # Orient the arm normals like their edge's, so their offsets compare.
        for e in range(2):
            ge = 2 * i + e
            edge_valid[e] = edge_count[ge] >= 2 and math.isfinite(edge_r[ge])
            for a in range(2):
                ga = 2 * ge + a
                nx, ny, r = arm_n[ga, 0], arm_n[ga, 1], arm_r[ga]
                if nx * edge_n[ge, 0] + ny * edge_n[ge, 1] < 0:
                    nx, ny, r = -nx, -ny, -r
                arm_normal[i, e, a, 0] = nx
                arm_normal[i, e, a, 1] = ny
                arm_rho[i, e, a] = r
        # Step 6, Fig. 4: which edges are straight (arms collinear at the edges' intersection).
        cx, cy = _intersect(edge_n[2 * i, 0], edge_n[2 * i, 1], edge_r[2 * i],
                            edge_n[2 * i + 1, 0], edge_n[2 * i + 1, 1], edge_r[2 * i + 1])
        n_straight = 0
        for e in range(2):
            ga = 4 * i + 2 * e
            arm_ok = arm_count[ga] >= 2 and math.isfinite(arm_r[ga]) and arm_count[ga + 1] >= 2 and math.isfinite(
                arm_r[ga + 1])
            ax, ay, ar = arm_normal[i, e, 0, 0], arm_normal[i, e, 0, 1], arm_rho[i, e, 0]
            bx, by, br = arm_normal[i, e, 1, 0], arm_normal[i, e, 1, 1], arm_rho[i, e, 1]
            dot = ax * bx + ay * by
            sign = math.nan if math.isnan(dot) else (1.0 if dot > 0 else (-1.0 if dot < 0 else 0.0))
            off_a = ax * cx + ay * cy - ar
            off_b = sign * (bx * cx + by * cy - br)
            collinear = abs(dot) >= cos_angle_tol and abs(off_a - off_b) <= offset_tol
            straight = not arm_ok or collinear
            n_straight += 1 if straight else 0
            for a in range(2):
                if straight:
                    lx[e, a] = edge_n[2 * i + e, 0]
                    ly[e, a] = edge_n[2 * i + e, 1]
                    lr[e, a] = edge_r[2 * i + e]
                else:
                    lx[e, a] = arm_normal[i, e, a, 0]
                    ly[e, a] = arm_normal[i, e, a, 1]
                    lr[e, a] = arm_rho[i, e, a]
        # The centroid of the four intersections (1 or 2 distinct points, each equally often).
        count = 0
        tx = 0.0
        ty = 0.0
        first = True
        for a in range(2):
            for b in range(2):
                qx, qy = _intersect(lx[0, a], ly[0, a], lr[0, a], lx[1, b], ly[1, b], lr[1, b])
                fin = math.isfinite(qx) and math.isfinite(qy)
                if fin:
                    count += 1
                vx = qx if fin else 0.0
                vy = qy if fin else 0.0
                if first:
                    tx, ty, first = vx, vy, False
                else:
                    tx += vx
                    ty += vy
        if count > 0:
            rx, ry = tx / count, ty / count
        else:
            rx, ry = math.nan, math.nan
        placed = edge_valid[0] and edge_valid[1] and math.isfinite(rx) and math.isfinite(ry)
        refined[i, 0] = rx if placed else math.nan
        refined[i, 1] = ry if placed else math.nan
        f = 1 if n_straight == 2 else (2 if n_straight == 1 else 3)
        form[i] = f if placed else 0

    # Residual RMS about the edge lines, points used, contrast.
    line_ss = np.zeros(n)
    wsum = np.zeros(n)
    n_used = np.zeros(n)
    amp_sum = np.zeros(n)
    n_pts = np.zeros(n, dtype=np.int64)
    for j in range(n_keep):
        g, i = edge_group[j], pc[j]
        resid = _nan_to_num(pts[j, 0] * edge_n[g, 0] + pts[j, 1] * edge_n[g, 1] - edge_r[g])
        line_ss[i] += edge_w[j] * (resid * resid)
        wsum[i] += edge_w[j]
        n_used[i] += 1.0 if edge_w[j] > 0 else 0.0
        amp_sum[i] += p_amp[j]
        n_pts[i] += 1
    line_rms = np.empty(n)
    n_points = np.empty(n, dtype=np.int64)
    contrast = np.empty(n)
    for i in range(n):
        line_rms[i] = math.sqrt(line_ss[i] / (wsum[i] if wsum[i] > 0 else math.nan))
        n_points[i] = int(n_used[i])
        contrast[i] = amp_sum[i] / max(n_pts[i], 1)
    return (refined, form, edge_normal, edge_rho, arm_normal, arm_rho, line_rms, n_points, contrast, pts,
            pc, pe, edge_w)
