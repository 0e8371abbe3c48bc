"""A board's grid from its corners: its shape, and the neighbourhood each corner may use.

Coordinates are (x, y) pixels; integer values are pixel centres.  A whole
board is in OpenCV's order: row-major, columns fastest.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["check_corners", "infer_grid", "neighbour_distances", "vector_lengths", "window_radius"]


def vector_lengths(d: NDArray) -> NDArray:
    """Lengths of vectors along the last axis of length 2 (x, y): ``np.linalg.norm(d, axis=-1)``, to the bit.

    The same sums in the same order (``x * x + y * y``), in three numpy calls instead of norm's eight.
    """
    x, y = d[..., 0], d[..., 1]
    return np.sqrt(x * x + y * y)


def neighbour_distances(grid: NDArray) -> tuple[NDArray, NDArray]:
    """Distances between neighbours of a (rows, cols, 2) grid of corners, pixels.

    Returns the (rows, cols - 1) distances along the rows and the (rows - 1, cols) ones along the columns.
    """
    return vector_lengths(grid[:, 1:] - grid[:, :-1]), vector_lengths(grid[1:] - grid[:-1])


def check_corners(corners) -> NDArray[np.float64]:
    """`corners` as a finite (N, 2) float64 array, (x, y) pixels; ValueError otherwise."""
    arr = np.asarray(corners)
    if arr.ndim == 3 and arr.shape[1] == 1 and arr.shape[2] == 2:
        arr = arr.reshape(-1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"corners must have shape (N, 2) or (N, 1, 2); got {np.shape(corners)}")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        raise ValueError("corners must be finite")
    return arr


def infer_grid(corners: NDArray, *, max_bend: float = 0.35) -> tuple[int, int] | None:
    """The board's (cols, rows) if `corners` are a whole grid in OpenCV's order.

    Parameters
    ----------
    corners : (N, 2) ndarray
        (x, y) pixels.
    max_bend : float
        Largest second difference along a grid line, as a fraction of the
        median corner spacing: perspective and lens distortion bend and
        stretch a real grid line a little from one square to the next, but a
        wrong row length wraps to the next row, a jump of a whole row.

    Returns
    -------
    (cols, rows) or None
        The factorisation of N (both at least 3) under which every row and
        every column is a smooth line of evenly advancing corners; None if
        there is none or more than one.

    Examples
    --------
    >>> xs, ys = np.meshgrid(np.arange(9) * 30.0, np.arange(6) * 30.0)
    >>> infer_grid(np.stack([xs.ravel(), ys.ravel()], axis=1))
    (9, 6)
    """
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    n = len(corners)
    found = []
    for cols in range(3, n // 3 + 1):
        if n % cols:
            continue
        rows = n // cols
        if rows < 3:
            continue
        g = corners.reshape(rows, cols, 2)
        ok = True
        for axis in (1, 0):
            step = np.diff(g, axis=axis)
            spacing = np.median(np.linalg.norm(step, axis=2))
            bend = np.linalg.norm(np.diff(step, axis=axis), axis=2)
            if not (spacing > 0 and bend.max() <= max_bend * spacing):
                ok = False
                break
        if ok:
            found.append((cols, rows))
    return found[0] if len(found) == 1 else None


def window_radius(
    corners: NDArray,
    *,
    pattern_size: tuple[int, int] | None = None,
    half_window: float | NDArray | None = None,
    min_radius: float = 3.0,
) -> NDArray[np.float64]:
    """Radius of the neighbourhood used at each corner, pixels.

    Half the distance to the nearest grid neighbour (half the local square
    size), so that the window holds the two edges of this corner only; with
    no grid, half the distance to the nearest other corner.  `half_window`
    (OpenCV's winSize; a number, or one per corner) caps it.
    """
    n = len(corners)
    if pattern_size is not None and n == pattern_size[0] * pattern_size[1] and n > 1:
        cols, rows = pattern_size
        dc, dr = neighbour_distances(corners.reshape(rows, cols, 2))
        near = np.full((rows, cols), np.inf)
        if cols > 1:
            near[:, :-1] = dc
            np.minimum(near[:, 1:], dc, out=near[:, 1:])
        if rows > 1:
            np.minimum(near[:-1], dr, out=near[:-1])
            np.minimum(near[1:], dr, out=near[1:])
        radius = 0.5 * near.reshape(-1)
    elif n > 1:
        d2 = ((corners[:, None, :] - corners[None, :, :]) ** 2).sum(-1)
        np.fill_diagonal(d2, np.inf)
        radius = 0.5 * np.sqrt(d2.min(axis=1))
    else:
        radius = np.full(n, np.inf)
    if half_window is None:
        cap = None
    else:
        cap = np.asarray(half_window, dtype=np.float64)
        if cap.shape != (n,):
            cap = np.broadcast_to(cap, (n,))
        radius = np.minimum(radius, cap)
    finite = np.isfinite(radius)
    if not finite.all():
        radius = np.where(finite, radius, 5.0 if cap is None else cap)
    return np.maximum(radius, min_radius)
