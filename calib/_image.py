"""Image normalisation shared by the detector and the refiner."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["as_gray_float", "as_gray_uint8"]


def _check_image(image: NDArray) -> NDArray:
    image = np.asarray(image)
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
        raise ValueError(
            f"image must have shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4); got {image.shape}"
        )
    if image.dtype not in (np.uint8, np.uint16, np.float32, np.float64):
        raise TypeError(f"image must be uint8, uint16, float32 or float64; got {image.dtype}")
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise ValueError(f"image must be at least 8x8 pixels; got {image.shape[1]}x{image.shape[0]}")
    return image


def as_gray_float(image: NDArray) -> NDArray[np.float64]:
    """Return a single-channel float64 copy of `image`, in its own grey units.

    Colour images (OpenCV's BGR or BGRA order) are converted with the ITU-R
    BT.601 luma weights that ``cv2.cvtColor(..., COLOR_BGR2GRAY)`` uses, but
    without its rounding, so 16-bit and float images keep their precision.
    """
    image = _check_image(image)
    if image.ndim == 3:
        if image.shape[2] == 1:
            image = image[..., 0]
        else:
            b, g, r = (image[..., i].astype(np.float64) for i in range(3))
            return 0.114 * b + 0.587 * g + 0.299 * r
    return image.astype(np.float64)


def as_gray_uint8(image: NDArray) -> NDArray[np.uint8]:
    """Return an 8-bit single-channel view of `image` for OpenCV's detectors.

    uint8 images are converted to grey only; uint16 images are scaled by
    1/257 (full range to full range); float images are min-max stretched.
    """
    image = _check_image(image)
    if image.dtype == np.uint8:
        if image.ndim == 2:
            return image
        gray = as_gray_float(image)
        return np.clip(np.rint(gray), 0, 255).astype(np.uint8)
    gray = as_gray_float(image)
    if image.dtype == np.uint16:
        gray = gray / 257.0
    else:
        lo, hi = float(gray.min()), float(gray.max())
        gray = (gray - lo) * (255.0 / (hi - lo)) if hi > lo else np.zeros_like(gray)
    return np.clip(np.rint(gray), 0, 255).astype(np.uint8)
