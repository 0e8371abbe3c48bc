"""Matching detected corners to the ground truth: grid order and per-corner errors.

A detector may start the corner grid at any of its corners (and, for square
patterns, transpose it); :func:`reorder_to_truth` picks the grid symmetry
closest to the truth and :func:`match_to_truth` returns the errors.

Conventions
-----------
- Corners are (N, 2) arrays of (x, y) pixels; integer values are pixel
  centres.
- The truth is in OpenCV's object-point order, ``index = i_row * cols +
  i_col`` (``SyntheticImage.corners``).

Layering: above :mod:`calib.synth.board` only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.synth.board import Board

__all__ = [
    "match_to_truth",
    "reorder_to_truth",
]


# --------------------------------------------------------------------------------------------
# Matching detections to the ground truth
# --------------------------------------------------------------------------------------------


def _grid_orderings(pattern_size: tuple[int, int]) -> list[NDArray[np.intp]]:
    """Index permutations of the corner grid that map it onto itself."""
    cols, rows = pattern_size
    idx = np.arange(cols * rows).reshape(rows, cols)
    grids = [idx, idx[::-1, :], idx[:, ::-1], idx[::-1, ::-1]]
    if cols == rows:
        grids += [g.T for g in grids]
    return [g.ravel() for g in grids]


def reorder_to_truth(detected: NDArray, truth: NDArray, pattern_size: tuple[int, int]) -> NDArray[np.float64]:
    """Reorder detected corners to the ground truth's grid order.

    Parameters
    ----------
    detected : (N, 2) or (N, 1, 2) array_like
        Corners in a detector's order (OpenCV may start the grid at any of
        its corners), (x, y) pixels.
    truth : (N, 2) array_like
        Ground truth in OpenCV object-point order (``SyntheticImage.corners``).
    pattern_size : (int, int)
        ``(cols, rows)`` of inner corners, N = cols * rows.

    Returns
    -------
    (N, 2) float64 ndarray
        ``detected`` permuted by the grid symmetry (identity, row reversal,
        column reversal, both; for square patterns also the transposes) with
        the smallest RMS distance to ``truth`` over the corners that are
        finite (NaN rows, corners a detector could not place, stay NaN).
    """
    board = Board(pattern_size, 1.0)
    n = board.n_corners
    q = np.asarray(detected, dtype=np.float64)
    if q.shape not in ((n, 2), (n, 1, 2)):
        raise ValueError(f"detected must have shape ({n}, 2) or ({n}, 1, 2) for pattern_size {pattern_size}; got {q.shape}")
    q = q.reshape(n, 2)
    t = np.asarray(truth, dtype=np.float64)
    if t.shape != (n, 2):
        raise ValueError(f"truth must have shape ({n}, 2) for pattern_size {pattern_size}; got {t.shape}")
    best, best_rms = q, np.inf
    for perm in _grid_orderings(board.pattern_size):
        # detected[perm] puts the detected corner that sits at grid index perm[i] into slot i
        cand = q[perm]
        d2 = np.sum((cand - t) ** 2, axis=1)
        rms = float(np.sqrt(np.mean(d2[np.isfinite(d2)]))) if np.isfinite(d2).any() else np.inf
        if rms < best_rms:
            best, best_rms = cand, rms
    return best


def match_to_truth(detected: NDArray, truth: NDArray, pattern_size: tuple[int, int]) -> NDArray[np.float64]:
    """Per-corner errors of detected corners against the ground truth.

    Parameters
    ----------
    detected : (N, 2) or (N, 1, 2) array_like
        Detected corners in any grid order, (x, y) pixels.
    truth : (N, 2) array_like
        Ground truth (``SyntheticImage.corners``).
    pattern_size : (int, int)
        ``(cols, rows)`` of inner corners.

    Returns
    -------
    (N, 2) float64 ndarray
        ``reorder_to_truth(detected, truth, pattern_size) - truth``, in
        pixels, in the ground truth's order.

    Examples
    --------
    >>> truth = np.array([[0., 0.], [1., 0.], [0., 1.], [1., 1.]])
    >>> detected = truth[::-1] + 0.01
    >>> print(match_to_truth(detected, truth, (2, 2)))
    [[0.01 0.01]
     [0.01 0.01]
     [0.01 0.01]
     [0.01 0.01]]
    """
    return reorder_to_truth(detected, truth, pattern_size) - np.asarray(truth, dtype=np.float64)
