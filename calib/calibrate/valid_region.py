"""Where in the image a calibration is good enough: mrcal's valid-intrinsics region.

A calibration projects well only where its data constrain it.  mrcal draws
that as the contour of the projection uncertainty at a threshold, the
``valid_intrinsics_region`` of a ``.cameramodel``; :func:`valid_region` does
the same from the coarse grid a calibration stores
(:attr:`calib.calibrate.CalibrationResult.projection_uncertainty_grid`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["VALID_REGION_LEVEL_PX", "region_fraction", "valid_region"]

VALID_REGION_LEVEL_PX = 1.0
"""The uncertainty level of the valid region, in pixels: the worst-direction
1-sigma projection uncertainty of a far-away point.  It is mrcal's default
(``mrcal-calibrate-cameras --valid-intrinsics-region-parameters``, first value)."""

_UPSAMPLE = 8


def _fine(xs: NDArray, ys: NDArray, sigma: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Bilinear upsampling of the grid, so the contour is smoother than the grid."""
    gy, gx = sigma.shape
    size = ((gx - 1) * _UPSAMPLE + 1, (gy - 1) * _UPSAMPLE + 1)
    # NaN does not interpolate; a large finite stand-in does, and stays above any level
    big = np.where(np.isfinite(sigma), sigma, 1e9).astype(np.float64)
    fx = np.linspace(0, gx - 1, size[0])
    fy = np.linspace(0, gy - 1, size[1])
    x0 = np.clip(np.floor(fx).astype(int), 0, gx - 2)
    y0 = np.clip(np.floor(fy).astype(int), 0, gy - 2)
    tx = (fx - x0)[None, :]
    ty = (fy - y0)[:, None]
    a = big[np.ix_(y0, x0)]
    b = big[np.ix_(y0, x0 + 1)]
    c = big[np.ix_(y0 + 1, x0)]
    d = big[np.ix_(y0 + 1, x0 + 1)]
    fine = (1 - ty) * ((1 - tx) * a + tx * b) + ty * ((1 - tx) * c + tx * d)
    return np.interp(fx, np.arange(gx), xs), np.interp(fy, np.arange(gy), ys), fine


def valid_region(xs: NDArray, ys: NDArray, sigma_px: NDArray, *, level_px: float = VALID_REGION_LEVEL_PX
                 ) -> NDArray[np.float64] | None:
    """The contour around the image centre inside which the uncertainty is at most `level_px`.

    Parameters
    ----------
    xs : (gx,) float ndarray
        x pixel coordinates of the grid columns, increasing.
    ys : (gy,) float ndarray
        y pixel coordinates of the grid rows, increasing.
    sigma_px : (gy, gx) float ndarray
        Worst-direction 1-sigma projection uncertainty at each grid pixel, in
        pixels; NaN counts as above any level.
    level_px : float
        The threshold, pixels.

    Returns
    -------
    (M, 2) float64 ndarray or None
        A closed polygon of (x, y) pixels (the last point repeats the first),
        in mrcal's ``valid_intrinsics_region`` form: the outline of the
        connected region below the level that holds the grid point nearest
        the image centre (or, if that point is above the level, the largest
        such region).  None when no grid point is below the level.

    Examples
    --------
    >>> xs, ys = np.linspace(0, 639, 9), np.linspace(0, 479, 7)
    >>> r = np.hypot(*np.meshgrid(xs - 319.5, ys - 239.5)) / 100.0   # 1 px at 100 px from the centre
    >>> poly = valid_region(xs, ys, r, level_px=1.0)
    >>> bool(np.allclose(poly[0], poly[-1])), round(float(np.ptp(poly[:, 0])))   # closed, ~200 px across
    (True, 200)
    """
    import cv2

    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    sigma = np.asarray(sigma_px, dtype=np.float64)
    if sigma.shape != (len(ys), len(xs)) or len(xs) < 2 or len(ys) < 2:
        raise ValueError(f"sigma_px must have shape (len(ys), len(xs)) = ({len(ys)}, {len(xs)}) with both >= 2; "
                         f"got {sigma.shape}")
    if not (level_px > 0):
        raise ValueError(f"level_px must be > 0; got {level_px!r}")
    fx, fy, fine = _fine(xs, ys, sigma)
    mask = (fine <= level_px).astype(np.uint8)
    if not mask.any():
        return None
    n_labels, labels = cv2.connectedComponents(mask, connectivity=4)
    cy, cx = (len(fy) - 1) // 2, (len(fx) - 1) // 2
    label = labels[cy, cx]
    if label == 0:
        counts = np.bincount(labels.ravel().astype(np.int64), minlength=n_labels)
        counts[0] = 0
        label = int(np.argmax(counts))
    region = (labels == label).astype(np.uint8)
    # pad so that a region touching the border still gives a closed outline along the border
    contours, _ = cv2.findContours(np.pad(region, 1), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    contour = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64) - 1.0
    contour[:, 0] = np.clip(contour[:, 0], 0, len(fx) - 1)
    contour[:, 1] = np.clip(contour[:, 1], 0, len(fy) - 1)
    poly = np.stack([np.interp(contour[:, 0], np.arange(len(fx)), fx),
                     np.interp(contour[:, 1], np.arange(len(fy)), fy)], axis=1)
    return np.concatenate([poly, poly[:1]])


def region_fraction(xs: NDArray, ys: NDArray, sigma_px: NDArray, *, level_px: float = VALID_REGION_LEVEL_PX
                    ) -> float:
    """Share of the image area (0..1) where the interpolated uncertainty is at most `level_px`.

    Examples
    --------
    >>> xs, ys = np.array([0.0, 100.0]), np.array([0.0, 100.0])
    >>> region_fraction(xs, ys, np.array([[0.0, 2.0], [0.0, 2.0]]), level_px=1.0)   # left half
    0.5
    """
    fx, fy, fine = _fine(np.asarray(xs, float), np.asarray(ys, float), np.asarray(sigma_px, float))
    # each fine cell counts by its area, at the bilinear value of its centre (the mean of its four corners)
    centre = (fine[:-1, :-1] + fine[:-1, 1:] + fine[1:, :-1] + fine[1:, 1:]) / 4.0
    area = np.diff(fy)[:, None] * np.diff(fx)[None, :]
    return round(float(np.sum(area * (centre <= level_px)) / np.sum(area)), 6)
