"""Compiled polynomial fits along the board's grid lines (curvature and grid checks), and the local square size.

Kernels, each one loop over the lines or corners of a board, the small
normal-equation systems solved in place (by :func:`calib.refine.junction_kernel._solve`,
the LM's elimination with partial pivoting):

- :func:`line_curvature`: the polynomial ``h(t)`` of each grid line in the
  frame of its chord, and its curvature and normal at every corner
  (:func:`calib.refine.curvature._line_curvature` is the numpy reference);
- :func:`line_predictions`: the leave-one-out polynomial in the grid index
  through each corner's neighbours on its line, its value and unit tangent
  (:func:`calib.refine.grid_check._line_predictions` is the numpy reference);
- :func:`disagreement` and :func:`edge_curvature`: the arithmetic of
  :func:`calib.refine.grid_check.grid_disagreement` and of
  :func:`calib.refine.curvature.curvature_per_edge`;
- :func:`square_sizes`: the median distance from each corner to its grid
  neighbours (:func:`calib.refine.relocate._local_square_size_numpy` is the
  numpy reference, the same values to the bit).

The numpy versions of the fits build (L, M, M, 5) arrays and call batched LAPACK
solves: 28 us per corner of a 9x6 board on this machine for a refinement's
two curvature passes and two grid checks, most of it numpy's per-call cost
on arrays of a few hundred numbers.  The fitting kernels give the same values to
rounding (the sums are taken in another order and the systems solved by
Gaussian elimination with partial pivoting instead of LAPACK's ``dgesv``):
``tests/test_grid_kernel.py`` compares them with the references.

Coordinates are (x, y) pixels.  Serial and ``nogil``, cached on disk like
the other kernels (:mod:`calib.refine.warm`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from calib.refine.junction_kernel import _solve  # elimination with partial pivoting, as the LM's

__all__ = ["disagreement", "edge_curvature", "line_curvature", "line_predictions", "square_sizes"]

_MAX_TERMS = 5
"""Most polynomial coefficients of either fit (degree 4)."""


@njit(cache=True, nogil=True)
def line_curvature(points, valid, degrees, kappa, normal, short):  # pragma: no cover - compiled
    """Curvature coefficient and normal of L grid lines at each of their M corners.

    Parameters
    ----------
    points : (L, M, 2) float64 ndarray
        Corners (x, y), pixels, finite everywhere (the invalid ones anything).
    valid : (L, M) bool ndarray
        Corners to fit.
    degrees : (L,) int64 ndarray
        Each line's polynomial degree (2 to 4).
    kappa : (L, M) float64 ndarray
        Out: the parabola coefficient at each corner in its tangent frame,
        1/pixels; 0 on lines of fewer than 3 valid corners.
    normal : (L, M, 2) float64 ndarray
        Out: the unit normal that `kappa` refers to.
    short : (L,) bool ndarray
        Out: the lines with no more valid corners than their degree, which
        need the minimum-norm fit (their `kappa` and `normal` are not
        written here).

    Notes
    -----
    As :func:`calib.refine.curvature._line_curvature`: in the frame of the
    chord from the first to the last valid corner, ``h(t)`` is fitted in
    ``c = 2 t - 1`` by the normal equations; ``kappa = h'' / (2 (1 +
    h'^2)^(3/2))`` over the chord length.
    """
    n_lines, m = valid.shape
    a = np.empty((_MAX_TERMS, _MAX_TERMS))
    b = np.empty(_MAX_TERMS)
    coef = np.empty(_MAX_TERMS)
    pw = np.empty(2 * _MAX_TERMS - 1)
    t = np.empty(m)
    h = np.empty(m)
    for line in range(n_lines):
        first = 0
        while first < m and not valid[line, first]:
            first += 1
        last = m - 1
        while last >= 0 and not valid[line, last]:
            last -= 1
        if first == m:  # no valid corner: numpy's argmax gives index 0 for both
            first, last = 0, 0
        n_valid = 0
        for j in range(m):
            if valid[line, j]:
                n_valid += 1
        degree = degrees[line]
        if n_valid <= degree:
            short[line] = True
            continue
        short[line] = False
        x0, y0 = points[line, first, 0], points[line, first, 1]
        cx, cy = points[line, last, 0] - x0, points[line, last, 1] - y0
        length = np.sqrt(cx * cx + cy * cy)
        ux, uy = cx / max(length, 1e-12), cy / max(length, 1e-12)
        vx, vy = -uy, ux
        scale = max(length, 1e-12)
        for j in range(m):
            dx, dy = points[line, j, 0] - x0, points[line, j, 1] - y0
            t[j] = (dx * ux + dy * uy) / scale
            h[j] = (dx * vx + dy * vy) / scale
        terms = degree + 1
        for p in range(2 * terms - 1):
            pw[p] = 0.0
        for r in range(terms):
            b[r] = 0.0
        # sums of c^p over the valid corners: the normal matrix is Hankel, a[r, s] = sum c^(r + s)
        for j in range(m):
            if valid[line, j]:
                c = 2.0 * t[j] - 1.0
                power = 1.0
                for p in range(2 * terms - 1):
                    pw[p] += power
                    if p < terms:
                        b[p] += power * h[j]
                    power *= c
        for r in range(terms):
            for s in range(terms):
                a[r, s] = pw[r + s]
        _solve(a[:terms, :terms], b[:terms], coef[:terms])
        for j in range(m):
            c = 2.0 * t[j] - 1.0
            d1 = 0.0
            d2 = 0.0
            power = 1.0  # c^(k - 1)
            for k in range(1, terms):
                d1 += coef[k] * k * power
                power *= c
            power = 1.0  # c^(k - 2)
            for k in range(2, terms):
                d2 += coef[k] * (k * (k - 1)) * power
                power *= c
            d1 *= 2.0
            d2 *= 4.0
            slope = 1.0 + d1 * d1
            kappa[line, j] = d2 / (2.0 * slope**1.5) / scale if n_valid >= 3 else 0.0
            cos_phi = 1.0 / np.sqrt(slope)
            sin_phi = d1 * cos_phi
            normal[line, j, 0] = cos_phi * vx - sin_phi * ux
            normal[line, j, 1] = cos_phi * vy - sin_phi * uy


@njit(cache=True, nogil=True)
def line_predictions(points, valid, half_span, max_degree, prediction, tangent):  # pragma: no cover - compiled
    """Leave-one-out prediction of every corner of L grid lines of M corners.

    Parameters
    ----------
    points : (L, M, 2) float64 ndarray
        Corners (x, y), pixels; the invalid ones may hold anything finite.
    valid : (L, M) bool ndarray
        Corners to predict from.
    half_span : int
        Neighbours on each side of a corner that its polynomial uses.
    max_degree : int
        Largest degree of the polynomial (at most 4); with n neighbours it
        is ``clip(n - 2, 1, max_degree)``.
    prediction, tangent : (L, M, 2) float64 ndarrays
        Out: the polynomial's value and unit tangent at each corner; NaN
        where fewer than 3 neighbours are valid.

    Notes
    -----
    As :func:`calib.refine.grid_check._line_predictions`: the polynomial is
    in the index offset over `half_span`, by least squares over the valid
    neighbours within `half_span` steps, the corner itself left out.
    """
    n_lines, m = valid.shape
    a = np.empty((_MAX_TERMS, _MAX_TERMS))
    b = np.empty((_MAX_TERMS, 2))
    work = np.empty((_MAX_TERMS, _MAX_TERMS))
    rhs = np.empty(_MAX_TERMS)
    coef = np.empty((2, _MAX_TERMS))
    pw = np.empty(2 * _MAX_TERMS - 1)
    for line in range(n_lines):
        for j in range(m):
            lo, hi = max(0, j - half_span), min(m, j + half_span + 1)
            count = 0
            for i in range(lo, hi):
                if i != j and valid[line, i]:
                    count += 1
            if count < 3:
                for c in range(2):
                    prediction[line, j, c] = np.nan
                    tangent[line, j, c] = np.nan
                continue
            terms = min(max(count - 2, 1), max_degree) + 1
            for p in range(2 * terms - 1):
                pw[p] = 0.0
            for r in range(terms):
                b[r, 0] = 0.0
                b[r, 1] = 0.0
            for i in range(lo, hi):
                if i != j and valid[line, i]:
                    s = (i - j) / half_span
                    power = 1.0
                    for p in range(2 * terms - 1):
                        pw[p] += power
                        if p < terms:
                            b[p, 0] += power * points[line, i, 0]
                            b[p, 1] += power * points[line, i, 1]
                        power *= s
            for r in range(terms):
                for s2 in range(terms):
                    a[r, s2] = pw[r + s2]
            for xy in range(2):  # x and y: one system each (the solve destroys its matrix)
                work[:terms, :terms] = a[:terms, :terms]
                rhs[:terms] = b[:terms, xy]
                _solve(work[:terms, :terms], rhs[:terms], coef[xy, :terms])
            prediction[line, j, 0] = coef[0, 0]
            prediction[line, j, 1] = coef[1, 0]
            norm = max(np.sqrt(coef[0, 1] * coef[0, 1] + coef[1, 1] * coef[1, 1]), 1e-12)
            tangent[line, j, 0] = coef[0, 1] / norm
            tangent[line, j, 1] = coef[1, 1] / norm


@njit(cache=True, nogil=True)
def disagreement(corners, prediction, tangent, square, tol_px, tol_square, along_square,
                 distance, predicted, disagrees):  # pragma: no cover - compiled
    """How far each corner is off its row and column predictions (the arithmetic of grid_disagreement).

    Parameters
    ----------
    corners : (N, 2) float64 ndarray
        (x, y) pixels.
    prediction, tangent : (N, 2 lines, 2) float64 ndarrays
        From :func:`line_predictions` for the row [:, 0] and the column
        [:, 1]; NaN where a line has no prediction.
    square : (N,) float64 ndarray
        Local square size, pixels.
    tol_px, tol_square, along_square : float
        Tolerance across a line, ``max(tol_px, tol_square * square)``, and
        along it, ``along_square * square``.
    distance : (N,) float64 ndarray
        Out: the larger distance across the two curves; NaN without either.
    predicted : (N, 2) float64 ndarray
        Out: the crossing of the two tangent lines, or the mean of the
        predictions where they are near parallel or one is missing.
    disagrees : (N,) bool ndarray
        Out: beyond the tolerance across a line or along one.

    Notes
    -----
    :func:`calib.refine.grid_check.grid_disagreement` documents the rules;
    this is its per-corner arithmetic in one loop, in the same order.
    """
    for i in range(len(corners)):
        dist = -np.inf
        have_any = False
        slipped = False
        rhs = np.empty(2)
        nrm = np.empty((2, 2))
        n_pred = 0
        sx = 0.0
        sy = 0.0
        for line in range(2):
            tx, ty = tangent[i, line, 0], tangent[i, line, 1]
            nx, ny = -ty, tx
            nrm[line, 0], nrm[line, 1] = nx, ny
            px, py = prediction[i, line, 0], prediction[i, line, 1]
            ox, oy = corners[i, 0] - px, corners[i, 1] - py
            across = abs(ox * nx + oy * ny)
            along = abs(ox * tx + oy * ty)
            if np.isfinite(across):
                have_any = True
                dist = max(dist, across)
                if along > along_square * square[i]:
                    slipped = True
            rhs[line] = nx * px + ny * py
            if np.isfinite(px) and np.isfinite(py):
                n_pred += 1
            if np.isfinite(px):
                sx += px
            if np.isfinite(py):
                sy += py
        distance[i] = dist if have_any else np.nan
        det = nrm[0, 0] * nrm[1, 1] - nrm[0, 1] * nrm[1, 0]
        if np.isfinite(det) and abs(det) > 0.2 and np.isfinite(rhs[0]) and np.isfinite(rhs[1]):
            predicted[i, 0] = (nrm[1, 1] * rhs[0] - nrm[0, 1] * rhs[1]) / det
            predicted[i, 1] = (nrm[0, 0] * rhs[1] - nrm[1, 0] * rhs[0]) / det
        elif n_pred > 0:
            predicted[i, 0] = sx / n_pred
            predicted[i, 1] = sy / n_pred
        else:
            predicted[i, 0] = np.nan
            predicted[i, 1] = np.nan
        tol = tol_square * square[i]
        if not (tol > tol_px or np.isnan(tol)):  # np.maximum's NaN: no square size, no disagreement across
            tol = tol_px
        disagrees[i] = (have_any and dist > tol) or slipped


@njit(cache=True, nogil=True)
def edge_curvature(kappa_grid, normal_grid, theta, out):  # pragma: no cover - compiled
    """Each fitted edge's curvature, from the grid line it follows (the arithmetic of curvature_per_edge).

    Parameters
    ----------
    kappa_grid : (N, 2 lines) float64 ndarray
    normal_grid : (N, 2 lines, 2) float64 ndarray
        From :func:`calib.refine.curvature.grid_line_curvature`; NaN
        normals count as zero.
    theta : (N, 2 edges) float64 ndarray
        Tangent angles of the edges, radians.
    out : (N, 2 edges) float64 ndarray
        Out: the curvature of the line whose normal is most nearly the
        edge's normal ``(-sin theta, cos theta)`` (the first line on a tie,
        and where that alignment is NaN), signed by the two normals' dot
        product (``np.sign``: 0 for perpendicular, NaN for a NaN angle).
    """
    for i in range(len(theta)):
        for e in range(2):
            nx, ny = -np.sin(theta[i, e]), np.cos(theta[i, e])
            align = np.empty(2)
            for line in range(2):
                vx, vy = normal_grid[i, line, 0], normal_grid[i, line, 1]
                vx = 0.0 if np.isnan(vx) else vx
                vy = 0.0 if np.isnan(vy) else vy
                align[line] = abs(nx * vx + ny * vy)
            best = 1 if (not np.isnan(align[0]) and (np.isnan(align[1]) or align[1] > align[0])) else 0
            vx, vy = normal_grid[i, best, 0], normal_grid[i, best, 1]
            vx = 0.0 if np.isnan(vx) else vx
            vy = 0.0 if np.isnan(vy) else vy
            dot = nx * vx + ny * vy
            sign = np.nan if np.isnan(dot) else (1.0 if dot > 0.0 else (-1.0 if dot < 0.0 else 0.0))
            out[i, e] = sign * kappa_grid[i, best]


@njit(cache=True, nogil=True)
def square_sizes(grid, out):  # pragma: no cover - compiled
    """Median distance from each corner to its grid neighbours (the arithmetic of ``relocate.local_square_size``).

    Parameters
    ----------
    grid : (rows, cols, 2) float64 ndarray
        Corners (x, y), pixels, in OpenCV's grid order.
    out : (rows * cols,) float64 ndarray
        Out: the median of the finite distances (left, right, up, down
        neighbour; each ``sqrt(dx * dx + dy * dy)`` with the difference taken
        from the later corner of the pair, as ``grid.neighbour_distances``),
        NaN where none is finite.
    """
    rows, cols = grid.shape[0], grid.shape[1]
    steps = np.empty(4)
    for r in range(rows):
        for c in range(cols):
            k = 0
            for dr, dc in ((0, -1), (0, 1), (-1, 0), (1, 0)):
                r2, c2 = r + dr, c + dc
                if 0 <= r2 < rows and 0 <= c2 < cols:
                    r0, c0, r1, c1 = (r2, c2, r, c) if dr + dc < 0 else (r, c, r2, c2)
                    dx = grid[r1, c1, 0] - grid[r0, c0, 0]
                    dy = grid[r1, c1, 1] - grid[r0, c0, 1]
                    d = np.sqrt(dx * dx + dy * dy)
                    if np.isfinite(d):
                        # insertion into the sorted finite steps (np.sort's order; ties keep either)
                        j = k
                        while j > 0 and steps[j - 1] > d:
                            steps[j] = steps[j - 1]
                            j -= 1
                        steps[j] = d
                        k += 1
            out[r * cols + c] = (steps[(k - 1) // 2] + steps[k // 2]) / 2 if k > 0 else np.nan
