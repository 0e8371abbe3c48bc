"""Step 5 of the paper: straight lines through the sub-pixel edge points.

Lines are kept in Hessian normal form ``n . q = rho`` with unit normal
``n = (-sin theta, cos theta)`` for a line of tangent angle ``theta``, q the
(x, y) pixel position.  Each group of points (one edge arm of one corner) is
fitted by total least squares, i.e. orthogonal regression, made robust by
iteratively re-weighting with Tukey's biweight.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["LineFits", "fit_lines_tls", "MIN_SCALE", "N_ITER", "TUKEY_C"]

N_ITER = 4
"""Tukey re-weighting passes of a robust fit."""

TUKEY_C = 4.685
"""Tukey's constant, in units of the robust scale (95 % efficiency at Gaussian residuals)."""

MIN_SCALE = 0.02
"""Floor of the robust scale, pixels."""


@dataclass(frozen=True)
class LineFits:
    """Total-least-squares lines, one per group.

    Attributes
    ----------
    normal : (G, 2) float64 ndarray
        Unit normals (x, y).
    rho : (G,) float64 ndarray
        Signed offsets: points q on the line satisfy normal . q = rho (px).
    count : (G,) int ndarray
        Number of points with non-zero weight.
    rms : (G,) float64 ndarray
        Weighted RMS orthogonal residual, in pixels (NaN if count < 2).
    weight : (M,) float64 ndarray
        Final robust weight of each input point, 0 for rejected points.
    """

    normal: NDArray[np.float64]
    rho: NDArray[np.float64]
    count: NDArray[np.intp]
    rms: NDArray[np.float64]
    weight: NDArray[np.float64]

    @property
    def valid(self) -> NDArray[np.bool_]:
        """Groups with at least two points and a finite line."""
        return (self.count >= 2) & np.isfinite(self.rho)


def _weighted_tls(points, group, weight, n_groups):
    s = lambda v: np.bincount(group, weights=v, minlength=n_groups)  # noqa: E731
    w = s(weight)
    safe = np.where(w > 0, w, 1.0)
    mx = s(weight * points[:, 0]) / safe
    my = s(weight * points[:, 1]) / safe
    ex = points[:, 0] - mx[group]
    ey = points[:, 1] - my[group]
    sxx = s(weight * ex * ex) / safe
    syy = s(weight * ey * ey) / safe
    sxy = s(weight * ex * ey) / safe
    # Tangent angle of the principal axis of the 2x2 scatter matrix.
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    normal = np.stack([-np.sin(theta), np.cos(theta)], axis=1)
    rho = normal[:, 0] * mx + normal[:, 1] * my
    return normal, rho, w


def fit_lines_tls(
    points: NDArray,
    group: NDArray,
    n_groups: int,
    *,
    weights: NDArray | None = None,
    robust: bool = True,
    n_iter: int = N_ITER,
    tukey_c: float = TUKEY_C,
    min_scale: float = MIN_SCALE,
    backend: str | None = None,
) -> LineFits:
    """Fit one straight line to each group of points.

    Parameters
    ----------
    points : (M, 2) ndarray
        Sub-pixel edge points (x, y), pixels.
    group : (M,) int ndarray
        Group index of each point, in ``[0, n_groups)``.
    n_groups : int
        Number of groups (lines).
    weights : (M,) ndarray, optional
        Prior weights (e.g. from the profile fit quality); default 1.
    robust : bool
        Re-weight with Tukey's biweight on the orthogonal residuals, with
        the scale from the median absolute residual of each group.
    n_iter : int
        Number of re-weighting passes.
    tukey_c : float
        Tukey's constant, in units of the robust scale.
    min_scale : float
        Floor of the robust scale, pixels, so that exact data keep weight.
    backend : {"numba", "numpy"}, optional
        The compiled iteration (:mod:`calib.refine.lines_kernel`) or this
        numpy reference (the same iteration); default
        :data:`calib.refine.junction.BACKEND`.

    Returns
    -------
    LineFits
    """
    points = np.asarray(points, dtype=np.float64)
    group = np.asarray(group, dtype=np.intp)
    prior = np.ones(len(points)) if weights is None else np.asarray(weights, dtype=np.float64)
    if backend is None:
        from calib.refine.junction import BACKEND as backend
    if backend == "numba" and len(points):
        from calib.refine.lines_kernel import tls_lines  # here: numba loads on the first fit only

        fit: Any = tls_lines  # a numba dispatcher
        normal, rho, weight = fit(np.ascontiguousarray(points), group.astype(np.int64), int(n_groups),
                                  np.ascontiguousarray(prior), int(n_iter if robust else 0), float(tukey_c),
                                  float(min_scale))
        return _line_fits(points, group, n_groups, normal, rho, weight)
    weight = prior.copy()
    normal, rho, _ = _weighted_tls(points, group, weight, n_groups)
    for _ in range(n_iter if robust else 0):
        resid = np.einsum("mi,mi->m", points, normal[group]) - rho[group]
        abs_r = np.abs(resid)
        # Median absolute residual per group: sort by (group, |r|).
        order = np.lexsort((abs_r, group))
        counts = np.bincount(group, minlength=n_groups)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        mid = starts + np.maximum(counts - 1, 0) // 2
        med = np.zeros(n_groups)
        has = counts > 0
        med[has] = abs_r[order][mid[has]]
        scale = np.maximum(1.4826 * med, min_scale)
        u = resid / (tukey_c * scale[group])
        weight = prior * np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
        normal, rho, _ = _weighted_tls(points, group, weight, n_groups)
    return _line_fits(points, group, n_groups, normal, rho, weight)


def _line_fits(points, group, n_groups, normal, rho, weight) -> LineFits:
    """Counts, RMS residuals and validity of the final lines."""
    resid = np.einsum("mi,mi->m", points, normal[group]) - rho[group]
    count = np.bincount(group, weights=(weight > 0).astype(np.float64), minlength=n_groups).astype(np.intp)
    wsum = np.bincount(group, weights=weight, minlength=n_groups)
    ss = np.bincount(group, weights=weight * resid * resid, minlength=n_groups)
    rms = np.where(count >= 2, np.sqrt(ss / np.where(wsum > 0, wsum, 1.0)), np.nan)
    bad = count < 2
    rho = np.where(bad, np.nan, rho)
    return LineFits(normal, rho, count, rms, weight)
