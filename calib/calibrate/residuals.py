"""Reprojection residual summaries: the one definition of RMS used everywhere.

OpenCV's definition, per point: ``rms = sqrt(sum |q_obs - q_proj|^2 / n_points)``
in pixels (mrcal's own figure is per coordinate, smaller by sqrt 2).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["rms_px", "view_rms_px"]


def rms_px(residuals_px: NDArray, mask: NDArray | None = None) -> float:
    """RMS reprojection error, OpenCV's definition: ``sqrt(sum |r|^2 / n)``, in pixels.

    Parameters
    ----------
    residuals_px : (..., 2) array_like
        ``q_obs - q_proj`` per point, pixels; NaN rows are skipped.
    mask : (...) bool array_like, optional
        Points to count (e.g. the inliers).

    Returns
    -------
    float
        NaN when no point counts.

    Examples
    --------
    >>> print(rms_px([[3.0, 4.0], [0.0, 0.0], [np.nan, np.nan]]))
    3.5355339059327378
    """
    r = np.asarray(residuals_px, dtype=np.float64)
    sq = np.sum(r**2, axis=-1)
    ok = np.isfinite(sq)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    if not ok.any():
        return float("nan")
    return float(np.sqrt(np.mean(sq[ok])))


def view_rms_px(residuals_px: NDArray, mask: NDArray | None = None) -> NDArray[np.float64]:
    """Per-view RMS reprojection error, in pixels.

    Parameters
    ----------
    residuals_px : (V, N, 2) array_like
    mask : (V, N) bool array_like, optional
        Points to count; NaN residuals never count.

    Returns
    -------
    (V,) float64 ndarray
        NaN for a view with no counted point.

    Examples
    --------
    >>> view_rms_px(np.array([[[3.0, 4.0], [0.0, 0.0]], [[np.nan, np.nan], [1.0, 0.0]]]))
    array([3.53553391, 1.        ])
    """
    r = np.asarray(residuals_px, dtype=np.float64)
    if r.ndim != 3 or r.shape[2] != 2:
        raise ValueError(f"residuals_px must have shape (V, N, 2); got {r.shape}")
    m = np.ones(r.shape[:2], dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    return np.array([rms_px(r[i], m[i]) for i in range(len(r))])
