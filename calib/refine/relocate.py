"""Coarse-to-fine re-location of corners that the fine fit cannot trust.

OpenCV's coarse corner can be several pixels from the true corner (on a
wide-angle lens, at the border of the image), more than the junction fit's
basin.  A corner whose fit failed, or which disagrees with its grid
neighbours (:mod:`calib.refine.grid_check`), is re-located before it is fitted
again: it starts from where its row and column predict it (or its coarse
position), and ``cv2.cornerSubPix`` with a window of a good part of the local
square size (which converges from far away, but only to a few hundredths of
a pixel) brings it near the true corner for the fine fit.

Coordinates are (x, y) pixels; integer values are pixel centres.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.refine.grid import neighbour_distances

__all__ = ["SEARCH_FRACTION", "local_square_size", "search_half_window", "corner_subpix_by_square"]

SEARCH_FRACTION = 0.4
"""Half side of the re-location window, as a fraction of the local square
size: the window reaches well beyond any coarse error of a few pixels but
holds no other corner (the nearest is one square away)."""

_MIN_HALF = 2
_MAX_HALF = 40
"""Bounds of the re-location half-window, pixels (the upper one bounds the cost
on very large squares)."""

_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 60, 0.001)


def local_square_size(corners: NDArray, pattern_size: tuple[int, int]) -> NDArray[np.float64]:
    """Median distance from each corner to its grid neighbours, pixels.

    Parameters
    ----------
    corners : (N, 2) ndarray
        (x, y) pixels in OpenCV's grid order; a few pixels of error change
        the result by as much, which is all the search window needs.
    pattern_size : (cols, rows)

    Returns
    -------
    (N,) float64 ndarray
        NaN where no neighbour distance is finite.

    Notes
    -----
    Computed by :func:`calib.refine.grid_kernel.square_sizes` (the same
    values as :func:`_local_square_size_numpy`, the reference, to the bit:
    ``tests/test_grid_kernel.py``).  The numpy version's dozen small calls
    took 25 us a board hot and about 60 us inside ``refine_corners``.
    """
    from calib.refine.grid_kernel import square_sizes  # here: numba loads on the first fit only

    cols, rows = pattern_size
    out = np.empty(cols * rows)
    square_sizes(np.ascontiguousarray(corners, dtype=np.float64).reshape(rows, cols, 2), out)
    return out


def _local_square_size_numpy(corners: NDArray, pattern_size: tuple[int, int]) -> NDArray[np.float64]:
    """:func:`local_square_size` by numpy (the reference)."""
    cols, rows = pattern_size
    dc, dr = neighbour_distances(np.asarray(corners, dtype=np.float64).reshape(rows, cols, 2))
    steps = np.full((rows, cols, 4), np.nan)
    if cols > 1:
        steps[:, 1:, 0], steps[:, :-1, 1] = dc, dc
    if rows > 1:
        steps[1:, :, 2], steps[:-1, :, 3] = dr, dr
    # the median of the finite steps (np.nanmedian's value; it takes 1 ms through masked arrays): NaN sorts last
    steps = np.sort(steps.reshape(-1, 4), axis=1)
    k = np.isfinite(steps).sum(axis=1)
    rows_ = np.arange(len(steps))
    lo = steps[rows_, np.maximum(k - 1, 0) // 2]
    hi = steps[rows_, k // 2 - (k == 0)]  # k = 0: any column, NaN
    return np.where(k > 0, (lo + hi) / 2, np.nan)


def search_half_window(square_px: NDArray) -> NDArray[np.intp]:
    """Half-window of the re-location search for each corner, whole pixels."""
    half = np.floor(SEARCH_FRACTION * np.nan_to_num(np.asarray(square_px, dtype=np.float64), nan=0.0))
    return np.clip(half, _MIN_HALF, _MAX_HALF).astype(np.intp)


def corner_subpix_by_square(
    gray8: NDArray[np.uint8], start: NDArray, square_px: NDArray, *, max_half: int | None = None
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """``cv2.cornerSubPix`` from `start` with a window from each square size.

    Parameters
    ----------
    gray8 : (H, W) ndarray
        uint8 or float32 (OpenCV's types), or another real type, which is
        converted to float32 in a box around the points only.
    start : (N, 2) ndarray
        Starting points (x, y), pixels.
    square_px : (N,) ndarray
        Local square size at each point, pixels.
    max_half : int, optional
        Upper bound of the half-window, pixels, for starting points known to
        be close (the window need only reach a few times their error).

    Returns
    -------
    corners : (N, 2) float64 ndarray
        (x, y) pixels.
    half_window : (N,) int ndarray
        The half-window used at each point (OpenCV's winSize), pixels.

    Notes
    -----
    OpenCV takes one window for all points of a call, so the points are
    grouped by half-window (a handful of distinct sizes per board).
    """
    start = np.asarray(start, dtype=np.float64).reshape(-1, 2)
    half = search_half_window(square_px)
    if max_half is not None:
        half = np.minimum(half, max(int(max_half), _MIN_HALF))
    out = start.copy()
    image, offset = gray8, np.zeros(2)
    if gray8.dtype not in (np.uint8, np.float32) and len(start):
        # OpenCV's cornerSubPix takes 8-bit or float32: convert a box around the points, not the whole image
        # (2 windows beyond the points: the iterations move a point by a few pixels)
        reach = 2 * int(half.max()) + 8
        size = np.array([gray8.shape[1], gray8.shape[0]])
        x0, y0 = np.clip(np.floor(start.min(axis=0)).astype(np.int64) - reach, 0, size - 1)
        x1, y1 = np.clip(np.ceil(start.max(axis=0)).astype(np.int64) + reach + 1, 1, size)
        x0, y0 = min(x0, x1 - 1), min(y0, y1 - 1)
        image = gray8[y0:y1, x0:x1].astype(np.float32)
        offset = np.array([x0, y0], dtype=np.float64)
    for h in np.unique(half):
        sel = half == h
        pts = (start[sel] - offset).astype(np.float32).reshape(-1, 1, 2)
        out[sel] = cv2.cornerSubPix(image, pts, (int(h), int(h)), (-1, -1), _CRITERIA).reshape(-1, 2) + offset
    return out, half
