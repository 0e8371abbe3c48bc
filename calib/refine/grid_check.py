"""Self-check of refined corners against their grid neighbours.

The board's rows and columns image as smooth curves under any lens, and the
corners advance smoothly along them.  Each corner is predicted from the
other corners of its row and of its column (a local polynomial in the grid
index, the corner itself left out); a corner far from both predictions was
refined onto the wrong spot (or its coarse corner was far off) and is
re-located (:mod:`calib.refine.relocate`).

Coordinates are (x, y) pixels; integer values are pixel centres.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["GRID_ALONG_TOL_SQUARE", "GRID_REJECT_SQUARE", "GRID_TOL_PX", "GRID_TOL_SQUARE", "grid_predictions", "grid_disagreement"]

_HALF_SPAN = 5
"""Neighbours used on each side of a corner along its line (grid steps)."""

_DEGREE = 4
"""Largest degree of the local polynomial in the grid index (a quartic over 5
steps each side leaves 1/4 of a quadratic's error over 3); with few
neighbours it is at most their number minus 2, so that one spare corner
keeps the prediction from amplifying the corners' noise (an exact quartic
through 5 corners extrapolates their noise 16x)."""

GRID_TOL_PX = 0.25
"""Floor of the disagreement tolerance, pixels."""

GRID_TOL_SQUARE = 0.05
"""Disagreement tolerance as a fraction of the local square size.  On exact
corners of 119 random wide-angle views (k1 = -0.40, 11x8 board filling
60-95% of a 1280x960 image, tilts to 50 degrees) the leave-one-out
polynomial's distance across a line reaches 3.6% of a square (99th
percentile 3.5%, largest at the ends of lines, where it extrapolates with
one degree less), so this keeps a margin of ~1.4x.  It catches gross errors
(a coarse corner pixels away, a fit on the wrong spot, a corner slipped to
its neighbour), not hundredths of a pixel."""


GRID_REJECT_SQUARE = 0.15
"""Tolerance across a line, as a fraction of the square size, beyond which a
corner is rejected rather than re-located.  Real boards are not the ideal
grid: on udacity calibration11.jpg (a tilted board with visibly uneven
printed squares, ~21 px) well-fitted corners sit up to 13% of a square off
the leave-one-out curve."""

GRID_ALONG_TOL_SQUARE = 0.2
"""Tolerance along a line, as a fraction of the local square size: the
spacing changes with perspective, so the along-line prediction is looser
(on the same exact wide-angle corners it reaches 3.8% of a square)."""


def _line_predictions_compiled(points: NDArray, valid: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_line_predictions` by the kernel :func:`calib.refine.grid_kernel.line_predictions`."""
    from calib.refine.grid_kernel import line_predictions

    prediction = np.empty(points.shape)
    tangent = np.empty(points.shape)
    line_predictions(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(valid, dtype=np.bool_),
                     _HALF_SPAN, _DEGREE, prediction, tangent)
    return prediction, tangent


def _line_predictions(points: NDArray, valid: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Leave-one-out prediction of every corner of L lines of M corners (the numpy reference).

    Parameters
    ----------
    points : (L, M, 2) ndarray
        (x, y) pixels; rows that are not `valid` may hold anything finite.
    valid : (L, M) bool ndarray

    Returns
    -------
    prediction : (L, M, 2) float64 ndarray
        The local polynomial (in the index) through the valid corners within
        `_HALF_SPAN` steps, the corner itself excluded, evaluated at the
        corner; NaN where fewer than 3 such corners exist.
    tangent : (L, M, 2) float64 ndarray
        Unit tangent of that polynomial at the corner.
    """
    m = points.shape[1]
    idx = np.arange(m, dtype=np.float64)
    offset = idx[None, :] - idx[:, None]  # (M target, M source)
    near = (np.abs(offset) <= _HALF_SPAN) & (offset != 0)
    weight = near[None] & valid[:, None, :]  # (L, M, M)
    count = weight.sum(axis=2)
    enough = count >= 3
    degree = np.clip(count - 2, 1, _DEGREE)  # (L, M): one spare corner at least, against noise
    powers = np.arange(_DEGREE + 1)
    # the index offset over _HALF_SPAN (within [-1, 1]) keeps the normal equations well conditioned; the
    # value (coefficient 0) is the same and the slope (coefficient 1) only scales, which the tangent's
    # normalisation removes
    vander = (offset / _HALF_SPAN)[..., None] ** powers  # (M, M, D+1)
    used = (powers[None, None, :] <= degree[..., None]) & enough[..., None]  # (L, M, D+1)
    a = vander[None] * weight[..., None]  # (L, M, M, D+1)
    at = a.swapaxes(-1, -2)
    outer = used[..., :, None] & used[..., None, :]
    # least squares over the used powers: the normal equations, the unused powers' rows set to identity
    gram = np.where(outer, at @ a, 0.0) + (~used)[..., None] * np.eye(_DEGREE + 1)
    rhs = np.where(used[..., None], at @ np.where(weight[..., None], points[:, None, :, :], 0.0), 0.0)
    coef = np.linalg.solve(gram, rhs)  # (L, M, D+1, 2); row 0 is the value at offset 0
    pred = np.where(enough[..., None], coef[:, :, 0, :], np.nan)
    tangent = coef[:, :, 1, :]
    tangent = tangent / np.maximum(np.linalg.norm(tangent, axis=-1, keepdims=True), 1e-12)
    return pred, np.where(enough[..., None], tangent, np.nan)


def grid_predictions(
    corners: NDArray, pattern_size: tuple[int, int], valid: NDArray, *,
    backend: Literal["numba", "numpy"] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each corner predicted from its row and from its column.

    Parameters
    ----------
    corners : (N, 2) ndarray
        (x, y) pixels in OpenCV's grid order (row-major, ``pattern_size[0]``
        corners per row).
    pattern_size : (cols, rows)
    valid : (N,) bool ndarray
        Corners to predict from.
    backend : {"numba", "numpy"}, optional
        The compiled fits (:mod:`calib.refine.grid_kernel`) or the numpy
        reference; the same values to rounding.  Default
        :data:`calib.refine.junction.BACKEND`.

    Returns
    -------
    prediction : (N, 2 lines, 2) float64 ndarray
        (x, y) pixels from the row [:, 0] and from the column [:, 1]; NaN
        where the line has too few valid neighbours.
    tangent : (N, 2 lines, 2) float64 ndarray
        Unit tangent of the row and of the column curve at the corner.
    """
    cols, rows = pattern_size
    grid = np.asarray(corners, dtype=np.float64).reshape(rows, cols, 2)
    ok = np.asarray(valid, dtype=bool).reshape(rows, cols) & np.isfinite(grid).all(axis=2)
    grid = np.where(ok[..., None], grid, 0.0)
    if backend is None:
        from calib.refine.junction import BACKEND as backend
    fit = _line_predictions_compiled if backend == "numba" else _line_predictions
    prediction = np.empty((rows, cols, 2, 2))  # [:, :, 0]: from the row, [:, :, 1]: from the column
    tangent = np.empty((rows, cols, 2, 2))
    prediction[:, :, 0], tangent[:, :, 0] = fit(grid, ok)
    col_p, col_t = fit(grid.transpose(1, 0, 2), ok.T)
    prediction[:, :, 1], tangent[:, :, 1] = col_p.transpose(1, 0, 2), col_t.transpose(1, 0, 2)
    return prediction.reshape(-1, 2, 2), tangent.reshape(-1, 2, 2)


def grid_disagreement(
    corners: NDArray, pattern_size: tuple[int, int], valid: NDArray, square_px: NDArray,
    *, tol_square: float = GRID_TOL_SQUARE, backend: Literal["numba", "numpy"] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """How far each corner is off its grid row and column.

    Parameters
    ----------
    corners : (N, 2) ndarray
        (x, y) pixels in OpenCV's grid order.
    pattern_size : (cols, rows)
    valid : (N,) bool ndarray
        Corners trusted as neighbours (e.g. the fits that passed their checks).
    square_px : (N,) ndarray
        Local square size, pixels (sets the tolerance).
    tol_square : float, keyword-only
        Tolerance across a line as a fraction of the square size:
        `GRID_TOL_SQUARE` (default) to decide what to re-locate,
        `GRID_REJECT_SQUARE` to decide what to reject.
    backend : {"numba", "numpy"}, optional
        As :func:`grid_predictions`.

    Returns
    -------
    distance : (N,) float64 ndarray
        Larger of the distances across the row curve and across the column
        curve through the neighbours (the along-line position is left out:
        perspective changes the spacing far more than the lines' shape),
        pixels; NaN where neither curve exists.
    predicted : (N, 2) float64 ndarray
        Where the two curves cross (the mean of the two predictions where
        only one exists or they are near parallel), (x, y) pixels: where
        the corner should be.
    disagrees : (N,) bool ndarray
        ``distance`` above ``max(GRID_TOL_PX, tol_square * square_px)``,
        or the corner more than ``GRID_ALONG_TOL_SQUARE * square_px`` along
        a line from its prediction (a corner that slipped towards a
        neighbour); False where there is no prediction.
    """
    corners = np.asarray(corners, dtype=np.float64)
    if backend is None:
        from calib.refine.junction import BACKEND as backend
    prediction, tangent = grid_predictions(corners, pattern_size, valid, backend=backend)
    square_px = np.asarray(square_px, dtype=np.float64)
    if backend == "numba":
        from calib.refine.grid_kernel import disagreement

        n = len(corners)
        distance, predicted, disagrees = np.empty(n), np.empty((n, 2)), np.empty(n, dtype=np.bool_)
        if square_px.shape == (n,):  # a read-only view, as np.broadcast_to gives (the kernel's compiled type)
            square = square_px.view()
            square.flags.writeable = False
        else:
            square = np.broadcast_to(square_px, (n,))
        disagreement(np.ascontiguousarray(corners), prediction, tangent,
                     np.ascontiguousarray(square), GRID_TOL_PX, float(tol_square),
                     GRID_ALONG_TOL_SQUARE, distance, predicted, disagrees)
        return distance, predicted, disagrees
    normal = np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)  # (N, 2, 2)
    off = corners[:, None, :] - prediction
    across = np.abs(np.einsum("nli,nli->nl", off, normal))
    along = np.abs(np.einsum("nli,nli->nl", off, tangent))
    have = np.isfinite(across)
    distance = np.where(have.any(axis=1), np.max(np.where(have, across, -np.inf), axis=1), np.nan)
    # Crossing of the row's and the column's tangent lines: normal_l . q = normal_l . prediction_l
    rhs = np.einsum("nli,nli->nl", normal, prediction)
    det = normal[:, 0, 0] * normal[:, 1, 1] - normal[:, 0, 1] * normal[:, 1, 0]
    good = np.isfinite(det) & (np.abs(det) > 0.2) & np.isfinite(rhs).all(axis=1)
    safe = np.where(good, det, 1.0)
    rhs = np.nan_to_num(rhs)
    cross = np.stack([(normal[:, 1, 1] * rhs[:, 0] - normal[:, 0, 1] * rhs[:, 1]) / safe,
                      (normal[:, 0, 0] * rhs[:, 1] - normal[:, 1, 0] * rhs[:, 0]) / safe], axis=1)
    n_pred = np.isfinite(prediction).all(axis=2).sum(axis=1)
    mean = np.nansum(prediction, axis=1) / np.maximum(n_pred, 1)[:, None]
    predicted = np.where(good[:, None], cross, np.where((n_pred > 0)[:, None], mean, np.nan))
    tol = np.maximum(GRID_TOL_PX, tol_square * square_px)
    slipped = (np.where(have, along, 0.0) > GRID_ALONG_TOL_SQUARE * square_px[:, None]).any(axis=1)
    disagrees = (np.isfinite(distance) & (distance > tol)) | slipped
    return distance, predicted, disagrees
