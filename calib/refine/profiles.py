"""Step 3 of the paper: virtual pixels along the edge normal (eqs. 2-6).

Coordinates are (x, y) pixels with integer values at pixel centres, so the
grey value stored at ``image[j, i]`` is the value at (x, y) = (i, j).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["PROFILE_STEP", "bilinear_interpolate", "sample_normal_profiles"]

PROFILE_STEP = 1.0
"""Spacing of the virtual pixels along the edge normal, pixels (step 3, eq. 6)."""


def bilinear_interpolate(image: NDArray, x: NDArray, y: NDArray) -> NDArray[np.float64]:
    """Grey value at real-valued pixel positions by bilinear interpolation (eq. 6).

    Parameters
    ----------
    image : (H, W) ndarray
        Single-channel image.
    x, y : ndarray of float, same shape
        Positions in pixels (integer values are pixel centres).  Positions
        outside the image are clamped to its border.

    Returns
    -------
    values : ndarray of float64, shape of `x`

    Notes
    -----
    With ``I00, I10, I01, I11`` the values at the four surrounding pixel
    centres (first index along x) and ``(x, y)`` the fractional offsets from
    ``I00``, the paper's eq. (6) is::

        I = (I11 + I00 - I10 - I01) x y + (I10 - I00) x + (I01 - I00) y + I00

    Examples
    --------
    >>> img = np.array([[0.0, 10.0], [20.0, 30.0]])
    >>> float(bilinear_interpolate(img, np.array(0.25), np.array(0.5)))
    12.5
    """
    h, w = image.shape
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, w - 1.0)
    y = np.clip(np.asarray(y, dtype=np.float64), 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.intp), w - 2)
    y0 = np.minimum(np.floor(y).astype(np.intp), h - 2)
    fx = x - x0
    fy = y - y0
    i00 = image[y0, x0].astype(np.float64)
    i10 = image[y0, x0 + 1]
    i01 = image[y0 + 1, x0]
    i11 = image[y0 + 1, x0 + 1]
    return (i11 + i00 - i10 - i01) * fx * fy + (i10 - i00) * fx + (i01 - i00) * fy + i00


def sample_normal_profiles(
    image: NDArray,
    points: NDArray,
    normals: NDArray,
    *,
    n_samples: int = 5,
    step: float = PROFILE_STEP,
) -> NDArray[np.float64]:
    """Sample grey profiles through points along their normals (paper Fig. 3).

    Parameters
    ----------
    image : (H, W) ndarray
        Single-channel image.
    points : (M, 2) ndarray
        Profile centres (x, y) in pixels, normally integer edge pixels.
    normals : (M, 2) ndarray
        Unit normals (x, y); the profile runs in their direction.
    n_samples : int
        Odd number of virtual pixels; the paper uses 5.
    step : float
        Distance between virtual pixels, in pixels (the paper: 1).

    Returns
    -------
    profiles : (M, n_samples) float64 ndarray
        Sample k lies at ``points + (k - n_samples // 2) * step * normals``,
        i.e. at profile abscissa ``x = k + 1`` in the paper's 1-based
        numbering, with the centre pixel at ``x = (n_samples + 1) / 2``.
    """
    if n_samples < 3 or n_samples % 2 == 0:
        raise ValueError(f"n_samples must be an odd integer >= 3; got {n_samples}")
    t = (np.arange(n_samples) - n_samples // 2) * step
    xs = points[:, 0:1] + t * normals[:, 0:1]
    ys = points[:, 1:2] + t * normals[:, 1:2]
    return bilinear_interpolate(image, xs, ys)
