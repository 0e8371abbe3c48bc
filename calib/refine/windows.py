"""Square windows of an image around many corners, gathered at once.

All refinement stages work on a stack of windows, one per corner, so that
numpy operates on every pixel of every corner in one call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Windows", "gather_windows"]


@dataclass(frozen=True)
class Windows:
    """Stack of square image windows centred on integer pixels.

    Attributes
    ----------
    values : (N, W, W) float64 ndarray
        Grey values; W = 2 * half + 1.  Pixels outside the image repeat the
        nearest border pixel and are flagged in `inside`.
    inside : (N, W, W) bool ndarray
        Whether each window pixel lies in the image.
    origin : (N, 2) int ndarray
        (x, y) image coordinates of each window's centre pixel.
    half : int
        Half side in pixels.
    dx, dy : (W,) float64 ndarray
        Window offsets along x (columns) and y (rows), -half..half.
    """

    values: NDArray[np.float64]
    inside: NDArray[np.bool_]
    origin: NDArray[np.intp]
    half: int
    dx: NDArray[np.float64]
    dy: NDArray[np.float64]

    def gradients(self) -> tuple[NDArray, NDArray]:
        """Central-difference gradients (d/dx, d/dy) in grey levels per pixel."""
        v = self.values
        gx = np.zeros_like(v)
        gy = np.zeros_like(v)
        gx[:, :, 1:-1] = 0.5 * (v[:, :, 2:] - v[:, :, :-2])
        gy[:, 1:-1, :] = 0.5 * (v[:, 2:, :] - v[:, :-2, :])
        return gx, gy


def gather_windows(image: NDArray, centres: NDArray, half: int) -> Windows:
    """Gather (2*half+1)^2 windows around the pixels nearest to `centres`.

    Parameters
    ----------
    image : (H, W) ndarray
        Single-channel image.
    centres : (N, 2) ndarray
        (x, y) pixel coordinates (integer values are pixel centres).
    half : int
        Half side of the windows, in pixels.
    """
    h, w = image.shape
    origin = np.rint(centres).astype(np.intp)
    offsets = np.arange(-half, half + 1)
    xs = origin[:, 0:1] + offsets
    ys = origin[:, 1:2] + offsets
    inside = ((xs >= 0) & (xs < w))[:, None, :] & ((ys >= 0) & (ys < h))[:, :, None]
    xs = np.clip(xs, 0, w - 1)
    ys = np.clip(ys, 0, h - 1)
    values = image[ys[:, :, None], xs[:, None, :]].astype(np.float64)
    d = offsets.astype(np.float64)
    return Windows(values, inside, origin, half, d, d)
