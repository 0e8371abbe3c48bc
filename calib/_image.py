"""Image normalisation shared by the detector and the refiner.

Bad images raise :class:`ImageValueError` or :class:`ImageTypeError`, which
name the argument, what came in and what is expected.  They are also
``cv2.error``, so that code written for OpenCV's drop-ins, which catches
``cv2.error``, still catches them.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["ImageTypeError", "ImageValueError", "as_gray_float", "as_gray_uint8", "check_image", "fill_gray_float", "gray_in_place"]


class ImageValueError(ValueError, cv2.error):
    """An image of the wrong shape or with unusable values (empty, NaN, too small)."""


class ImageTypeError(TypeError, cv2.error):
    """An image that is not an array of a supported pixel type."""


def check_image(image: NDArray, *, name: str = "image") -> NDArray:
    """Validate a photo and return it as an ndarray.

    Raises
    ------
    ImageTypeError
        Not an array, or a pixel type other than uint8, uint16, float32,
        float64.
    ImageValueError
        Empty, not (H, W) / (H, W, 1|3|4), smaller than 8x8, or a float
        image with NaN or infinite values.
    """
    if image is None or not hasattr(image, "__array__") and not isinstance(image, (list, tuple)):
        raise ImageTypeError(f"{name} must be a numpy array (H, W) or (H, W, C); got {type(image).__name__}")
    image = np.asarray(image)
    if image.size == 0:
        raise ImageValueError(f"{name} is empty (shape {image.shape}); expected an (H, W) or (H, W, C) photo")
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
        raise ImageValueError(
            f"{name} must have shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4); got {image.shape}"
        )
    if image.dtype not in (np.uint8, np.uint16, np.float32, np.float64):
        raise ImageTypeError(f"{name} must be uint8, uint16, float32 or float64; got {image.dtype}")
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise ImageValueError(f"{name} must be at least 8x8 pixels; got {image.shape[1]}x{image.shape[0]}")
    if image.dtype.kind == "f":
        bad = ~np.isfinite(image)
        if bad.any():
            raise ImageValueError(f"{name} has {int(bad.sum())} NaN or infinite values of {image.size}; "
                                  "expected finite grey levels")
    return image



def as_gray_float(image: NDArray) -> NDArray[np.float64]:
    """Return a single-channel float64 copy of `image`, in its own grey units.

    Colour images (OpenCV's BGR or BGRA order) are converted with the ITU-R
    BT.601 luma weights that ``cv2.cvtColor(..., COLOR_BGR2GRAY)`` uses, but
    without its rounding, so 16-bit and float images keep their precision.
    """
    image = check_image(image)
    gray = np.empty(image.shape[:2])
    _write_gray(gray, image)
    return gray


def _write_gray(out: NDArray[np.float64], image: NDArray) -> None:
    """`out[...]` = the grey values of `image` (same (H, W)), as :func:`as_gray_float` defines them."""
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    if image.ndim == 2:
        out[...] = image
        return
    f64 = np.float64  # each channel in float64 before its weight, as BT.601 luma of B, G, R in this order
    np.multiply(image[..., 0], 0.114, out=out, dtype=f64)
    out += np.multiply(image[..., 1], 0.587, dtype=f64)
    out += np.multiply(image[..., 2], 0.299, dtype=f64)


def fill_gray_float(gray: NDArray[np.float64], image: NDArray, points: NDArray, margin: float) -> None:
    """Write :func:`as_gray_float`'s values of `image` into `gray` near `points` only.

    Parameters
    ----------
    gray : (H, W) float64 ndarray
        The image's size; written in place.
    image : (H, W) or (H, W, C) ndarray
        A photo that passed :func:`check_image`.
    points : (N, 2) ndarray
        (x, y) pixels; integer values are pixel centres.  Non-finite rows are
        ignored; nothing is written when none is left.
    margin : float
        Pixels around the points' bounding box that get the grey values (the
        box is clipped to the image).

    Notes
    -----
    Start from ``gray = np.zeros(image.shape[:2])``: the operating system
    maps a large zeroed array's pages on first write only, so the pixels
    never written cost neither time nor memory.  On the 13-MP image of
    ``benchmarks/speed.py`` the board's box takes 7 ms CPU against 26 ms for
    :func:`as_gray_float`.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        return
    h, w = gray.shape
    lo = np.floor(pts.min(axis=0) - margin).astype(np.int64)
    hi = np.ceil(pts.max(axis=0) + margin).astype(np.int64) + 1
    x0, y0 = (max(0, int(v)) for v in lo)
    x1, y1 = min(w, int(hi[0])), min(h, int(hi[1]))
    if x1 <= x0 or y1 <= y0:
        return
    _write_gray(gray[y0:y1, x0:x1], np.asarray(image)[y0:y1, x0:x1])


def gray_in_place(image: NDArray) -> NDArray | None:
    """`image` itself as one channel if it is 8- or 16-bit grey, else None.

    A single-channel uint8 or uint16 image (``(H, W)`` or ``(H, W, 1)``) is
    returned as it is, a view and not a copy (the caller must not write to
    it): code that reads a few pixels around each corner reads it in its own
    grey units without converting the whole image (70 ms for 13 MP).  Any
    other image (colour, float) gives None: convert what is needed of it,
    e.g. with :func:`fill_gray_float`.
    """
    image = check_image(image)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    if image.ndim == 2 and image.dtype in (np.uint8, np.uint16):
        return image
    return None


def as_gray_uint8(image: NDArray) -> NDArray[np.uint8]:
    """Return an 8-bit single-channel view of `image` for OpenCV's detectors.

    uint8 images are converted to grey only; uint16 images are scaled by
    1/257 (full range to full range); float images are min-max stretched.
    """
    image = check_image(image)
    if image.dtype == np.uint8:
        if image.ndim == 2:
            return image
        if image.shape[2] == 1:
            return image[..., 0]
        from calib._gray_kernel import gray8_from_colour8

        return gray8_from_colour8(image)
    gray = as_gray_float(image)
    if image.dtype == np.uint16:
        gray = gray / 257.0
    else:
        lo, hi = float(gray.min()), float(gray.max())
        gray = (gray - lo) * (255.0 / (hi - lo)) if hi > lo else np.zeros_like(gray)
    return np.clip(np.rint(gray), 0, 255).astype(np.uint8)
