"""A checked second route for corners that calib's refiner could not place.

Where the junction fit fails even after re-location, the drop-ins need a
corner by another route: ``cv2.cornerSubPix`` with a window from the local
square size, started where the grid predicts the corner
(:func:`calib.refine.relocate.corner_subpix_by_square`).  Its result is only
used when it checks out: its window holds a corner (`MIN_STRUCTURE`), it is
stable (a second run from it moves it by less than `STABLE_PX`) and agrees with the refined grid neighbours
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
from calib.refine.status import CornerStatus

__all__ = ["MIN_STRUCTURE", "STABLE_PX", "Fallback", "fallback_by_corner_subpix"]

STABLE_PX = 0.05
"""Largest move of a second ``cornerSubPix`` run from the fallback corner, pixels."""

MIN_STRUCTURE = 0.1
"""Smallest corner strength of a fallback corner's window (smaller eigenvalue of
the gradient structure tensor) as a fraction of the median over the board's
refined corners: ``cornerSubPix`` leaves a point on a flat or occluded patch
where it started, which is no refinement."""


def _corner_strength(gray: NDArray, points: NDArray, half: NDArray) -> NDArray[np.float64]:
    """Smaller eigenvalue of the mean gradient structure tensor in each window."""
    g = np.asarray(gray, dtype=np.float64)
    gy, gx = np.gradient(g)
    h, w = g.shape
    out = np.zeros(len(points))
    for k, ((x, y), r) in enumerate(zip(np.rint(points).astype(int), np.asarray(half, dtype=int))):
        ys, xs = slice(max(y - r, 0), min(y + r + 1, h)), slice(max(x - r, 0), min(x + r + 1, w))
        a, b, c = (gx[ys, xs] ** 2).mean(), (gx[ys, xs] * gy[ys, xs]).mean(), (gy[ys, xs] ** 2).mean()
        out[k] = 0.5 * (a + c) - np.sqrt(0.25 * (a - c) ** 2 + b * b) if np.isfinite(a) else 0.0
    return out


@dataclass
class Fallback:
    """Corners of a board with the failed ones refined by the second route.

    Attributes
    ----------
    corners : (N, 2) float64 ndarray
        (x, y) pixels: the refiner's corners, the checked fallback where it
        had none, NaN where neither is trustworthy.
    status : (N,) object ndarray of CornerStatus
        The refiner's status; ``fallback`` where the fallback was used and
        ``unrefined`` where nothing is trustworthy.
    reason : (N,) object ndarray of str
        The refiner's reason, after the route taken (``"cv2.cornerSubPix,
        half-window H px, after: ..."``) or the failed check.
    unrefined : (N,) bool ndarray
        Corners left NaN.
    """

    corners: NDArray[np.float64]
    status: NDArray
    reason: NDArray
    unrefined: NDArray[np.bool_]


def fallback_by_corner_subpix(
    gray: NDArray, coarse: NDArray, refined: NDArray, status: NDArray, reason: NDArray, pattern_size: tuple[int, int]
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
    status, reason : (N,) ndarrays
        The refiner's status code and reason per corner.
    pattern_size : (cols, rows)

    Returns
    -------
    Fallback
    """
    coarse = np.asarray(coarse, dtype=np.float64).reshape(-1, 2)
    corners = np.asarray(refined, dtype=np.float64).copy()
    status = np.asarray(status, dtype=object).copy()
    reason = np.asarray(reason, dtype=object).copy()
    failed = ~np.isfinite(corners).all(axis=1)
    if not failed.any():
        return Fallback(corners, status, reason, failed)
    ok = ~failed
    positions = np.where(ok[:, None], corners, coarse)
    square = local_square_size(positions, pattern_size)
    _, predicted, _ = grid_disagreement(positions, pattern_size, ok, square)
    start = np.where(np.isfinite(predicted).all(axis=1)[:, None], predicted, coarse)
    first, half = corner_subpix_by_square(gray, start[failed], square[failed])
    again, _ = corner_subpix_by_square(gray, first, square[failed])
    stable = np.linalg.norm(again - first, axis=1) <= STABLE_PX
    strength = _corner_strength(gray, np.vstack([first, positions[ok]]),
                                np.concatenate([half, np.full(int(ok.sum()), int(np.median(half)))]))
    reference = np.median(strength[len(first):]) if ok.any() else 0.0
    structured = strength[: len(first)] >= MIN_STRUCTURE * reference
    trial = positions.copy()
    trial[failed] = first
    distance, _, disagrees = grid_disagreement(trial, pattern_size, ok, square, tol_square=GRID_REJECT_SQUARE)
    agrees = ~disagrees[failed] & np.isfinite(distance[failed])
    usable = stable & agrees & structured
    idx = np.flatnonzero(failed)
    for k, i in enumerate(idx):
        before = f"{status[i]}: {reason[i]}" if reason[i] else str(status[i])
        if usable[k]:
            corners[i] = first[k]
            status[i] = CornerStatus.FALLBACK
            reason[i] = f"cv2.cornerSubPix, half-window {int(half[k])} px, after {before}"
        else:
            why = ("no corner structure in the window" if not structured[k] else
                   "cv2.cornerSubPix not stable" if not stable[k] else "cv2.cornerSubPix disagrees with the grid")
            status[i] = CornerStatus.UNREFINED
            reason[i] = f"{why}; {before}"
    unrefined = np.zeros(len(corners), dtype=bool)
    unrefined[idx[~usable]] = True
    return Fallback(corners, status, reason, unrefined)
