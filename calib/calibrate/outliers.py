"""Iterative rejection of outlier corners and views, shared by both backends.

Each round solves with the current inliers, then either rejects views (a
view whose RMS over its corners that pass the corner test is far above the
others', or that keeps too few of its corners) or, when no view fails,
rejects the corners whose residual is far out in the distribution of all
residuals (the worst first: those within a factor 2 of the largest).  Views go before corners because one bad view bends the whole
solution and makes good corners elsewhere look bad; views are judged
without their outlier corners so one gross corner does not condemn its view.  Rejections only accumulate; the loop stops when a round
rejects nothing (or after ``max_iterations`` solves), so the returned
solution always belongs to the returned inlier sets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from calib.calibrate.residuals import view_rms_px
from calib.config import OutlierConfig
from calib.errors import CalibrationError

__all__ = ["Solution", "RAYLEIGH_MEDIAN", "reject_outliers", "robust_sigma"]

RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))
"""Median of |e| / sigma for a 2-D isotropic Gaussian residual e (Rayleigh)."""

MIN_CORNERS_PER_VIEW = 6


@dataclass
class Solution:
    """What one backend solve returns to the rejection loop.

    Attributes
    ----------
    residuals_px : (V, N, 2) float64 ndarray
        ``q_obs - q_proj`` for the corners of the used views (NaN elsewhere).
    corner_ok : (V, N) bool ndarray
        Inlier corners after the solve (a backend with its own rejection,
        like mrcal, may have dropped some).
    state : object
        Backend-specific solved state.
    """

    residuals_px: NDArray[np.float64]
    corner_ok: NDArray[np.bool_]
    state: Any = field(default=None, repr=False)


def robust_sigma(norm_residuals: NDArray) -> float:
    """Per-coordinate standard deviation from residual norms, robustly.

    For a 2-D residual with independent N(0, sigma^2) coordinates, |e|
    follows a Rayleigh distribution whose median is ``sigma * sqrt(2 ln 2)``,
    so ``sigma = median(|e|) / 1.1774``.  Unlike the RMS this ignores up to
    half the data being outliers.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> e = rng.normal(0.0, 0.3, (20000, 2))
    >>> round(robust_sigma(np.linalg.norm(e, axis=1)), 2)
    0.3
    """
    norm_residuals = np.asarray(norm_residuals, dtype=np.float64)
    norm_residuals = norm_residuals[np.isfinite(norm_residuals)]
    if norm_residuals.size == 0:
        return float("nan")
    return float(np.median(norm_residuals) / RAYLEIGH_MEDIAN)


def reject_outliers(
    solve: Callable[[NDArray[np.bool_], NDArray[np.bool_]], Solution],
    valid: NDArray[np.bool_],
    weights: NDArray[np.float64],
    *,
    config: OutlierConfig,
    min_views: int,
    reject_corners: bool = True,
    partial_views: bool = False,
) -> tuple[Solution, NDArray[np.bool_], list[str], NDArray[np.bool_], int]:
    """Solve, reject, and solve again until nothing more is rejected.

    Parameters
    ----------
    solve : callable
        ``solve(view_used, corner_ok) -> Solution`` with (V,) and (V, N)
        boolean masks.
    valid : (V, N) bool ndarray
        Corners that were detected (finite coordinates).
    weights : (V, N) float64 ndarray
        Relative weight of each corner, 1/sigma normalised to a median of 1;
        residual norms are multiplied by it before thresholding, so a corner
        known to be less precise is allowed a larger residual.
    config : OutlierConfig
    min_views : int
        Fewest views to calibrate from; views are never rejected below it.
    reject_corners : bool
        Whether this loop rejects corners (False when the backend does).
    partial_views : bool
        Whether a view may hold any subset of the board's corners (a ChArUco
        board, whose every corner carries its id).  A view then needs only
        ``MIN_CORNERS_PER_VIEW`` located corners; otherwise (a chessboard,
        found whole or not at all) it needs ``config.min_corner_fraction`` of
        the board's, as a view with most of its corners lost is suspect.  In
        both cases a view is rejected once more than ``1 -
        min_corner_fraction`` of its *located* corners are outliers.

    Returns
    -------
    solution : Solution
        The last solve, which belongs to the returned masks.
    view_used : (V,) bool ndarray
    view_reasons : list of str
        Why each view was rejected ("" when used).
    corner_outlier : (V, N) bool ndarray
        Corners rejected as outliers (by this loop or by the backend).
    iterations : int
        Number of solves.

    Raises
    ------
    CalibrationError
        When fewer than `min_views` views have enough corners.
    """
    valid = np.asarray(valid, dtype=bool)
    n_views, n_corners = valid.shape
    reasons = [""] * n_views
    counts = valid.sum(axis=1)
    need = MIN_CORNERS_PER_VIEW
    if config.enabled and not partial_views:
        need = max(need, math.ceil(config.min_corner_fraction * n_corners))
    view_used = counts >= need
    for i in map(int, np.flatnonzero(~view_used)):
        reasons[i] = f"only {counts[i]} of {n_corners} corners were located (need {need})"
    if view_used.sum() < min_views:
        raise CalibrationError(
            f"too few usable views to calibrate: {int(view_used.sum())} found, {min_views} needed"
        )
    corner_ok = valid & view_used[:, None]
    corner_outlier = np.zeros_like(valid)

    iterations = 0
    max_iterations = config.max_iterations if config.enabled else 1
    while True:
        solution = solve(view_used.copy(), corner_ok.copy())
        iterations += 1
        dropped = corner_ok & ~solution.corner_ok
        corner_outlier |= dropped
        corner_ok &= solution.corner_ok
        if not config.enabled or iterations >= max_iterations:
            break

        residuals = solution.residuals_px
        weighted = np.linalg.norm(residuals, axis=-1) * weights
        if reject_corners:
            sigma = robust_sigma(weighted[corner_ok])
            tentative = corner_ok & (weighted > config.corner_threshold * sigma)
        else:
            tentative = np.zeros_like(corner_ok)
        # Views are judged on their corners that pass the corner test, so one
        # gross corner does not condemn its whole view.
        kept_ok = corner_ok & ~tentative
        rms = view_rms_px(residuals, kept_ok)
        kept = kept_ok.sum(axis=1)
        bad: dict[int, str] = {}
        for i in map(int, np.flatnonzero(view_used)):
            if kept[i] < max(MIN_CORNERS_PER_VIEW, config.min_corner_fraction * counts[i]):
                n_out = int(counts[i] - kept[i])
                bad[i] = (
                    f"{n_out} of {counts[i]} corners are outliers "
                    f"(more than {1 - config.min_corner_fraction:.0%})"
                )
        median_rms = float(np.median(rms[view_used]))
        for i in map(int, np.flatnonzero(view_used)):
            if i not in bad and rms[i] > config.view_threshold * median_rms:
                bad[i] = (
                    f"RMS {rms[i]:.3f} px is more than {config.view_threshold:g} x "
                    f"the median view RMS {median_rms:.3f} px"
                )
        if bad:
            spare = int(view_used.sum()) - min_views
            if spare > 0:
                worst_first = sorted(bad, key=lambda i: -rms[i] if np.isfinite(rms[i]) else -np.inf)
                for i in worst_first[:spare]:
                    view_used[i] = False
                    reasons[i] = bad[i]
                    corner_ok[i] = False
                continue

        if not tentative.any():
            break
        # Worst first: a gross corner drags its neighbours' residuals up in this
        # solve, so only those within a factor 2 of the worst go this round.
        worst = float(weighted[tentative].max())
        new = tentative & (weighted >= 0.5 * worst)
        corner_outlier |= new
        corner_ok &= ~new

    return solution, view_used, reasons, corner_outlier, iterations
