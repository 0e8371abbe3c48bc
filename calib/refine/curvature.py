"""Curvature of the board's grid lines at each corner, from its grid neighbours.

Under lens distortion a straight board line images as a curve.  Fitting a
straight line to a curved edge moves the corner towards the concave side by
about ``kappa * R^2 / 3`` (R: window radius), which for strong distortion
is a tenth of a pixel.  The junction model therefore carries a curvature per
edge; rather than fitting it (which would cost precision: a curvature and an
offset are strongly correlated over one window), it is measured from the
corners along the same grid line, where it is well determined.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["grid_line_curvature", "curvature_per_edge"]


def _line_degrees(valid: NDArray, per_line: bool) -> NDArray[np.int64]:
    """The polynomial degree of each line of :func:`_line_curvature` (see its `per_line`)."""
    m = valid.shape[1]
    n_valid = valid.sum(axis=1)
    if per_line:
        return np.clip(n_valid - 1, 2, min(4, m - 1)).astype(np.int64)
    degrees = np.empty(len(n_valid), dtype=np.int64)
    degrees.fill(min(4, m - 1, max(int(n_valid.min()) - 1, 2)))
    return degrees


def _line_curvature_compiled(points: NDArray, valid: NDArray, per_line: bool = False) -> tuple[NDArray, NDArray]:
    """:func:`_line_curvature` by the kernel :func:`calib.refine.grid_kernel.line_curvature`.

    Lines with no more valid corners than their degree (the minimum-norm
    fit) go to the numpy reference, each line being independent of the
    others once its degree is set.
    """
    from calib.refine.grid_kernel import line_curvature

    degrees = _line_degrees(valid, per_line)
    n_lines, m = valid.shape
    kappa = np.empty((n_lines, m))
    normal = np.empty((n_lines, m, 2))
    short = np.empty(n_lines, dtype=np.bool_)
    line_curvature(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(valid, dtype=np.bool_),
                   degrees, kappa, normal, short)
    if short.any():
        kappa[short], normal[short] = _line_curvature(points[short], valid[short], degrees=degrees[short])
    return kappa, normal


def _line_curvature(points: NDArray, valid: NDArray, per_line: bool = False,
                    degrees: NDArray | None = None) -> tuple[NDArray, NDArray]:
    """Local curvature along polylines of grid corners, by polynomial fits (the numpy reference).

    Parameters
    ----------
    points : (L, M, 2) ndarray
        L grid lines of M >= 3 corners each (x, y), pixels.
    valid : (L, M) bool ndarray
        Corners to fit; the others (whose positions need only be roughly
        right) get the fitted curve's curvature at their place.  Lines with
        fewer than 3 valid corners get zero curvature.
    per_line : bool
        Each line's polynomial takes the degree its own valid corners allow
        (a board cut off by the image border).  Otherwise every line takes
        the degree the line of fewest valid corners allows (at least 2).
    degrees : (L,) int ndarray, optional
        Each line's degree, given (instead of from `per_line`).

    Returns
    -------
    kappa : (L, M) ndarray
        Parabola coefficient of the line at each corner in its local
        tangent frame (half the geometric curvature), 1/pixels.
    normal : (L, M, 2) ndarray
        The local unit normal the deviation ``kappa t^2`` points along.

    Notes
    -----
    In the frame of the chord (first to last corner), the line is
    ``h(t)``, fitted by a polynomial of degree ``min(4, n - 1)``, with n the
    line's own valid corners (`per_line`) or the fewest of any line of the
    view (exact through 3 to 5 corners, least squares beyond).  One degree
    for the view is the smoother choice where corners only failed here and
    there: on random scenes 13 and 15 of ``benchmarks/random_scenes.py``,
    whose lines of 5 corners have 4 or 5 valid ones, per-line degrees (an
    interpolating quartic through 5 noisy corners) made the corner RMS 4.5 %
    and 1.5 % worse.  On a board cut off by the border, one line of 3 corners
    would bring every line down to a parabola, hence `per_line` there.  At each corner the
    tangent angle is ``atan h'`` and the curve deviates from its tangent by
    ``kappa t^2`` with ``kappa = h'' / (2 (1 + h'^2)^(3/2))``.  The local
    second derivative, rather than the secant parabola through the two
    neighbours, keeps the fourth-order part of a strongly distorted line
    from biasing the corner (by 5x less, for the window of half a square).
    """
    # Chord between the first and last valid corners of each line.
    i_first = np.argmax(valid, axis=1)
    i_last = points.shape[1] - 1 - np.argmax(valid[:, ::-1], axis=1)
    first = np.take_along_axis(points, i_first[:, None, None], axis=1)
    last = np.take_along_axis(points, i_last[:, None, None], axis=1)
    chord = last - first
    u = chord / np.maximum(np.linalg.norm(chord, axis=-1, keepdims=True), 1e-12)
    v = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    d = points - first
    scale = np.maximum(np.linalg.norm(chord, axis=-1), 1e-12)  # (L, 1)
    t = (d * u).sum(-1) / scale
    h = (d * v).sum(-1) / scale
    wv = valid.astype(np.float64)
    n_valid = valid.sum(axis=1)
    # Each line's own degree: a line of a board cut off by the image border
    # with 3 corners found must not bring every other line down to a parabola.
    if degrees is None:
        degrees = _line_degrees(valid, per_line)
    d1 = np.zeros(t.shape)
    d2 = np.zeros(t.shape)
    for degree in np.unique(degrees).tolist():
        k = np.arange(degree + 1)
        group = degrees == degree
        solvable = group & (n_valid > degree)
        if solvable.any():  # a unique least-squares solution: the normal equations,
            # in c = 2 t - 1 (within about [-1, 1], well conditioned); dh/dt = 2 dh/dc, d2h/dt2 = 4 d2h/dc2
            tc = 2.0 * t[solvable] - 1.0
            weighted = tc[..., None] ** k * wv[solvable][..., None]  # (l, M, degree+1)
            wt = weighted.swapaxes(-1, -2)
            coef = np.linalg.solve(wt @ weighted, wt @ (h[solvable] * wv[solvable])[..., None])[..., 0]
            d1_c, d2_c = _polynomial_derivatives(coef, tc)
            d1[solvable], d2[solvable] = 2.0 * d1_c, 4.0 * d2_c
        short = group & ~solvable
        if short.any():  # too few corners (kappa 0 below): pinv's minimum-norm fit gives the normal
            tl = t[short]
            weighted = tl[..., None] ** k * wv[short][..., None]
            coef = np.matmul(np.linalg.pinv(weighted), (h[short] * wv[short])[..., None])[..., 0]
            d1[short], d2[short] = _polynomial_derivatives(coef, tl)
    slope = 1.0 + d1 * d1
    kappa = d2 / (2.0 * slope**1.5) / scale  # back to 1/pixels
    kappa = np.where((n_valid >= 3)[:, None], kappa, 0.0)
    cos_phi = 1.0 / np.sqrt(slope)
    sin_phi = d1 * cos_phi
    normal = cos_phi[..., None] * v - sin_phi[..., None] * u
    return kappa, normal


def _polynomial_derivatives(coef: NDArray, t: NDArray) -> tuple[NDArray, NDArray]:
    """First and second derivatives at `t` (L, M) of the polynomials ``sum_k coef[:, k] t^k`` (L, degree+1)."""
    k = np.arange(coef.shape[1])
    d1 = (coef[:, None, 1:] * k[1:] * t[..., None] ** (k[1:] - 1)).sum(-1)
    d2 = (coef[:, None, 2:] * (k[2:] * (k[2:] - 1)) * t[..., None] ** (k[2:] - 2)).sum(-1)
    return d1, d2


def grid_line_curvature(
    corners: NDArray, pattern_size: tuple[int, int], valid: NDArray | None = None, *, partial_board: bool = False,
    backend: Literal["numba", "numpy"] | None = None,
) -> tuple[NDArray, NDArray]:
    """Curvature of the grid row and column through every corner.

    Parameters
    ----------
    corners : (N, 2) ndarray
        (x, y) pixels in OpenCV's grid order (row-major, `pattern_size[0]`
        corners per row).
    pattern_size : (cols, rows)
    valid : (N,) bool ndarray, optional
        Corners to trust; the others (e.g. failed refinements, given at
        their coarse positions) are left out of the line fits.  Default: the
        finite ones.
    partial_board : bool
        The board is partly out of view (ChArUco): each line's polynomial
        takes its own degree, and the valid corners of lines of fewer than 3
        take the curvature of a nearby line.  Default: one degree for the
        view, and such lines get zero curvature (a whole chessboard whose
        refinement failed at a few corners).
    backend : {"numba", "numpy"}, optional
        The compiled fits (:mod:`calib.refine.grid_kernel`) or the numpy
        reference; the same values to rounding.  Default
        :data:`calib.refine.junction.BACKEND`.

    Returns
    -------
    kappa : (N, 2) float64 ndarray
        Curvature coefficient (1/pixels) of the row line [:, 0] and the
        column line [:, 1]: near the corner the line deviates from its
        tangent by ``kappa * t^2`` towards `normal`.
    normal : (N, 2, 2) float64 ndarray
        The unit normal (x, y) each curvature refers to.

    Notes
    -----
    See :func:`_line_curvature`.  With `partial_board`, the valid corners of a
    line of fewer than 3 valid corners take the curvature of the nearest line
    of 3 or more, at most :data:`BORROW_LINES` lines away
    (:func:`_borrow_short_lines`), or zero.
    """
    cols, rows = pattern_size
    grid = np.asarray(corners, dtype=np.float64).reshape(rows, cols, 2)
    finite = np.isfinite(grid).all(axis=2)
    ok = finite if valid is None else finite & np.asarray(valid, dtype=bool).reshape(rows, cols)
    if not finite.all():
        grid = np.where(finite[..., None], grid, 0.0)
    if backend is None:
        from calib.refine.junction import BACKEND as backend
    fit = _line_curvature_compiled if backend == "numba" else _line_curvature
    kappa = np.zeros((rows, cols, 2))
    normal = np.full((rows, cols, 2, 2), np.nan)
    if cols >= 3:
        kappa[..., 0], normal[..., 0, :] = _lines(fit, grid, ok, partial_board)
    if rows >= 3:
        k, v = _lines(fit, grid.transpose(1, 0, 2), ok.T, partial_board)
        kappa[..., 1], normal[..., 1, :] = k.T, v.transpose(1, 0, 2)
    return kappa.reshape(-1, 2), normal.reshape(-1, 2, 2)


def _lines(fit, points: NDArray, valid: NDArray, partial_board: bool) -> tuple[NDArray, NDArray]:
    """`fit` (:func:`_line_curvature` or its twin) of parallel lines, short lines filled in on a partial board."""
    kappa, normal = fit(points, valid, per_line=partial_board)
    return _borrow_short_lines(kappa, normal, valid) if partial_board else (kappa, normal)


BORROW_LINES = 2
"""How many grid lines away a line of fewer than 3 valid corners takes its curvature from."""


def _borrow_short_lines(kappa: NDArray, normal: NDArray, valid: NDArray) -> tuple[NDArray, NDArray]:
    """Curvature for the valid corners of lines too short to measure, from the nearest parallel line.

    A line with fewer than 3 valid corners has no curvature of its own (a
    board cut off by the image border, where the lines bend most).  Each of
    its valid corners takes the curvature and normal of the nearest line, at
    most :data:`BORROW_LINES` lines away, that has at least 3 valid corners
    including the one at the same place along it: a line's curvature changes
    little from one line to the next.

    Parameters
    ----------
    kappa, normal : (L, M) and (L, M, 2) ndarrays
        From :func:`_line_curvature`, L parallel lines in order.
    valid : (L, M) bool ndarray

    Returns
    -------
    kappa, normal : copies, with the short lines' valid corners filled where a measured line is near.
    """
    measured = valid.sum(axis=1) >= 3
    donor_ok = measured[:, None] & valid
    kappa, normal = kappa.copy(), normal.copy()
    for line in np.flatnonzero(~measured).tolist():
        todo = valid[line].copy()
        for step in range(1, BORROW_LINES + 1):
            for donor in (line - step, line + step):
                if 0 <= donor < len(measured):
                    take = todo & donor_ok[donor]
                    kappa[line, take] = kappa[donor, take]
                    normal[line, take] = normal[donor, take]
                    todo &= ~take
    return kappa, normal


def curvature_per_edge(
    kappa_grid: NDArray, normal_grid: NDArray, theta: NDArray, *, backend: Literal["numba", "numpy"] | None = None,
) -> NDArray[np.float64]:
    """Assign grid-line curvatures to a corner's two fitted edges.

    Parameters
    ----------
    kappa_grid, normal_grid : from :func:`grid_line_curvature`.
    theta : (N, 2) ndarray
        Tangent angles of the two edges, radians.
    backend : {"numba", "numpy"}, optional
        The compiled loop (:func:`calib.refine.grid_kernel.edge_curvature`)
        or this numpy reference.  Default :data:`calib.refine.junction.BACKEND`.

    Returns
    -------
    kappa : (N, 2) float64 ndarray
        Curvature of each edge in the junction model's sign convention
        (``s = n . d - kappa (t . d)^2`` with ``n = (-sin theta, cos theta)``).
    """
    if backend is None:
        from calib.refine.junction import BACKEND as backend
    if backend == "numba":
        from calib.refine.grid_kernel import edge_curvature

        out = np.empty(np.shape(theta))
        edge_curvature(np.ascontiguousarray(kappa_grid, dtype=np.float64),
                       np.ascontiguousarray(normal_grid, dtype=np.float64),
                       np.ascontiguousarray(theta, dtype=np.float64), out)
        return out
    n_edge = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)  # (N, 2, 2)
    # |n_edge . normal_grid[line]|: which grid line each edge follows.
    align = np.abs(np.einsum("nei,nli->nel", n_edge, np.nan_to_num(normal_grid)))
    line = np.argmax(align, axis=2)  # (N, 2)
    k = np.take_along_axis(kappa_grid, line, axis=1)
    v = np.take_along_axis(np.nan_to_num(normal_grid), line[..., None], axis=1)
    sign = np.sign(np.einsum("nei,nei->ne", n_edge, v))
    # The grid line deviates by +k t^2 along v, i.e. n.d = sign * k t^2 on it.
    return sign * k
