"""A checked second route for corners that calib's refiner could not place.

Where the junction fit fails even after re-location, the drop-ins need a
corner by another route: ``cv2.cornerSubPix`` with a window from the local
square size, started where the grid predicts the corner
(:func:`calib.refine.relocate.corner_subpix_by_square`).  Its result is only
used when it checks out: it is stable (a second run from it moves it by
less than `STABLE_PX`) and agrees with the refined grid neighbours
(:func:`calib.refine.grid_check.grid_disagreement` with the rejection
tolerance `GRID_REJECT_SQUARE`).  Otherwise the corner is
reported as unrefined and the caller decides (see
:func:`calib.compat.findChessboardCorners`).

Coordinates are (x, y) pixels; integer values are pixel centres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.refine.grid_check import GRID_REJECT_SQUARE, grid_disagreement
from calib.refine.relocate import corner_subpix_by_square, local_square_size

__all__ = ["STABLE_PX", "Fallback", "fallback_by_corner_subpix"]

STABLE_PX = 0.05
"""Largest move of a second ``cornerSubPix`` run from the fallback corner, pixels."""


@dataclass
class Fallback:
    """Corners of a board with the failed ones refined by the second route.

    Attributes
    ----------
    corners : (N, 2) float64 ndarray
        (x, y) pixels: the refiner's corners, the checked fallback where it
        had none, NaN where neither is trustworthy.
    status : (N,) object ndarray of str
        The refiner's status, prefixed ``"fallback to cv2.cornerSubPix
        (half-window H px): "`` where the fallback was used and
        ``"unrefined: "`` (with the failed check) where nothing is
        trustworthy.
    unrefined : (N,) bool ndarray
        Corners left NaN.
    """

    corners: NDArray[np.float64]
    status: NDArray
    unrefined: NDArray[np.bool_]


def fallback_by_corner_subpix(
    gray: NDArray, coarse: NDArray, refined: NDArray, status: NDArray, pattern_size: tuple[int, int]
) -> Fallback:
    """Refine the NaN corners of a board by ``cv2.cornerSubPix``, and check them.

    Parameters
    ----------
    gray : (H, W) uint8 or float32 ndarray
        Single-channel image.
    coarse : (N, 2) ndarray
        OpenCV's coarse corners (x, y), pixels, in grid order.
    refined : (N, 2) ndarray
        The refiner's corners, NaN where it failed.
    status : (N,) ndarray of str
        The refiner's status per corner.
    pattern_size : (cols, rows)

    Returns
    -------
    Fallback
    """
    coarse = np.asarray(coarse, dtype=np.float64).reshape(-1, 2)
    corners = np.asarray(refined, dtype=np.float64).copy()
    status = np.asarray(status, dtype=object).copy()
    failed = ~np.isfinite(corners).all(axis=1)
    if not failed.any():
        return Fallback(corners, status, failed)
    ok = ~failed
    positions = np.where(ok[:, None], corners, coarse)
    square = local_square_size(positions, pattern_size)
    _, predicted, _ = grid_disagreement(positions, pattern_size, ok, square)
    start = np.where(np.isfinite(predicted).all(axis=1)[:, None], predicted, coarse)
    first, half = corner_subpix_by_square(gray, start[failed], square[failed])
    again, _ = corner_subpix_by_square(gray, first, square[failed])
    stable = np.linalg.norm(again - first, axis=1) <= STABLE_PX
    trial = positions.copy()
    trial[failed] = first
    distance, _, disagrees = grid_disagreement(trial, pattern_size, ok, square, tol_square=GRID_REJECT_SQUARE)
    agrees = ~disagrees[failed] & np.isfinite(distance[failed])
    usable = stable & agrees
    idx = np.flatnonzero(failed)
    for k, i in enumerate(idx):
        if usable[k]:
            corners[i] = first[k]
            status[i] = f"fallback to cv2.cornerSubPix (half-window {int(half[k])} px): {status[i]}"
        else:
            why = "cv2.cornerSubPix not stable" if not stable[k] else "cv2.cornerSubPix disagrees with the grid"
            status[i] = f"unrefined: {why}; {status[i]}"
    unrefined = np.zeros(len(corners), dtype=bool)
    unrefined[idx[~usable]] = True
    return Fallback(corners, status, unrefined)
