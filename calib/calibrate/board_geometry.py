"""The board's columns and rows fitted with the camera (``calibration.board_geometry: columns_rows``).

A board shown on a screen at a scale that is not a whole number of screen
pixels a square has squares of alternating whole-pixel widths, and a printed
board has the printer's steps: every column of points is off its nominal x
and every row off its nominal y, the same in every view.  This module gives
the Gauss-Newton step of those column x and row y offsets from a solve's
residuals with the camera and the poses held, which the caller alternates
with the backend's solve (:func:`calib.calibrate.calibrate`).

Gauge: the columns' x keep their nominal mean and least-squares slope over
the nominal x, and the rows' y theirs over the nominal y (4 constraints,
``cols + rows - 4`` free numbers).  A shift of the board is a shift of every
pose, and a board scaled in x and y alike is the same images from poses
scaled in distance: both are exact null directions.  A board scaled in x
alone trades with fx/fy on views with little roll, so the board's spacing
stays its nominal one on each axis (the user's square size) and only the
departures from an even grid are fitted.

Coordinates: board points in the board's unit, (x, y, 0), OpenCV's corner
order (row-major: point ``j * cols + i`` is column i of row j).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.calibrate.lens import Lens

__all__ = ["MAX_ROUNDS", "STEP_TOL", "column_row_points", "column_row_step", "gauge_basis"]

MAX_ROUNDS = 30
"""Most solve-and-update rounds of the alternation on one inlier set (on the LifeCam photos each round
takes the step down ~2.3x, on rendered views ~10x)."""

STEP_TOL = 1e-6
"""The alternation stops when no column or row moves by more than this many squares in a round."""

_DIFF_STEP = 1e-3
"""Central-difference step of the projection's board Jacobian, in squares."""


def column_row_points(nominal: NDArray, pattern: tuple[int, int], columns_x: NDArray, rows_y: NDArray
                      ) -> NDArray[np.float64]:
    """(N, 3) board points with each column's x moved by `columns_x` and each row's y by `rows_y`.

    Parameters
    ----------
    nominal : (N, 3) array_like
        The board's nominal points, OpenCV's order, in the board's unit.
    pattern : (int, int)
        (cols, rows) of points.
    columns_x : (cols,) array_like
        Offset of each column's x, board unit.
    rows_y : (rows,) array_like
        Offset of each row's y, board unit.

    Examples
    --------
    >>> from calib.observations import board_object_points
    >>> column_row_points(board_object_points((3, 2), 10.0), (3, 2), [0.0, 0.5, 0.0], [0.0, -1.0])[[1, 4]]
    array([[10.5,  0. ,  0. ],
           [10.5,  9. ,  0. ]])
    """
    cols, rows = pattern
    out = np.array(nominal, dtype=np.float64, copy=True)
    out[:, 0] += np.tile(np.asarray(columns_x, dtype=np.float64), rows)
    out[:, 1] += np.repeat(np.asarray(rows_y, dtype=np.float64), cols)
    return out


def gauge_basis(pattern: tuple[int, int]) -> NDArray[np.float64]:
    """(cols + rows, k) orthonormal basis of the column x / row y offsets the gauge allows.

    Offsets ``u = (columns_x, rows_y)`` with zero mean and zero slope over
    the column (row) index on each axis: ``k = cols + rows - 4`` (fewer for a
    board of 2 columns or rows, whose x or y then stay nominal).

    Examples
    --------
    >>> z = gauge_basis((7, 7))
    >>> z.shape, bool(np.allclose(z[:7].sum(axis=0), 0)), bool(np.allclose(np.arange(7) @ z[:7], 0))
    ((14, 10), True, True)
    """
    cols, rows = pattern
    c = np.zeros((4, cols + rows))
    c[0, :cols] = 1.0
    c[1, cols:] = 1.0
    c[2, :cols] = np.arange(cols) - (cols - 1) / 2
    c[3, cols:] = np.arange(rows) - (rows - 1) / 2
    _, s, vt = np.linalg.svd(c)
    rank = int(np.sum(s > 1e-9 * s[0]))
    return np.ascontiguousarray(vt[rank:].T)


def column_row_step(lens: Lens, object_points: NDArray, image_points: NDArray, rvecs: NDArray, tvecs: NDArray,
                    mask: NDArray, pattern: tuple[int, int], square_size: float
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gauss-Newton step of the column x and row y offsets, the camera and the poses held.

    Parameters
    ----------
    lens : Lens
        The solved camera.
    object_points : (N, 3) array_like
        The board points the solve used, board unit.
    image_points : (V, N, 2) array_like
        Observed (x, y) pixels, NaN where missing.
    rvecs, tvecs : (V, 3) array_like
        ``rt_cam_board`` of each view (NaN for views without a pose).
    mask : (V, N) bool array_like
        The corners that count (the solve's inliers of its used views).
    pattern : (int, int)
        (cols, rows) of points.
    square_size : float
        The board's square, board unit (sets the difference step).

    Returns
    -------
    columns_x : (cols,) float64 ndarray
    rows_y : (rows,) float64 ndarray
        The change of each column's x and each row's y, board unit, in the
        gauge of :func:`gauge_basis`, that least-squares fits the residuals
        ``image - projection`` through the projection's board Jacobian
        (central differences of :meth:`Lens.project_board`); zeros when no
        corner counts.
    """
    cols, rows = pattern
    obj = np.asarray(object_points, dtype=np.float64)
    q = np.asarray(image_points, dtype=np.float64)
    rv, tv = np.asarray(rvecs, dtype=np.float64), np.asarray(tvecs, dtype=np.float64)
    m = np.asarray(mask, dtype=bool) & np.isfinite(q).all(-1) & np.isfinite(rv).all(-1)[:, None] \
        & np.isfinite(tv).all(-1)[:, None]
    n = obj.shape[0]
    col_of, row_of = np.tile(np.arange(cols), rows), np.repeat(np.arange(rows), cols)
    h = _DIFF_STEP * float(square_size)
    blocks, rhs = [], []
    for v in np.flatnonzero(m.any(axis=1)):
        k = m[v]
        # (n, 2, 2): d(pixel)/d(board x, y) of every point of the view
        jac = np.empty((n, 2, 2))
        for axis in (0, 1):
            e = np.zeros(3)
            e[axis] = h
            jac[:, :, axis] = (lens.project_board(obj + e, rv[v], tv[v]) - lens.project_board(obj - e, rv[v], tv[v])) / (2 * h)
        a = np.zeros((int(k.sum()), 2, cols + rows))
        idx = np.arange(a.shape[0])
        a[idx, :, col_of[k]] = jac[k, :, 0]
        a[idx, :, cols + row_of[k]] = jac[k, :, 1]
        blocks.append(a.reshape(-1, cols + rows))
        rhs.append((q[v][k] - lens.project_board(obj[k], rv[v], tv[v])).ravel())
    z = gauge_basis(pattern)
    if not blocks or z.shape[1] == 0:
        return np.zeros(cols), np.zeros(rows)
    a_all = np.concatenate(blocks) @ z
    step, *_ = np.linalg.lstsq(a_all, np.concatenate(rhs), rcond=None)
    u = z @ step
    return u[:cols], u[cols:]
