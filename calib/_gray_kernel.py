"""Compiled BT.601 grey conversion of 8-bit colour photos for the board search.

One pass over the pixels, with the same float64 arithmetic, order and
rounding as :func:`calib._image.as_gray_uint8`'s numpy path (``0.114 B``, then
``+ 0.587 G``, then ``+ 0.299 R``, rounded half to even), so the grey image is
bit-identical; numpy's version makes four float64 temporaries of the image
(38 ms for a 1280x720 photo here, against about 2 ms).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["gray8_from_colour8"]


@njit(cache=True, fastmath=False, nogil=True)
def _gray8(image, out):  # pragma: no cover - compiled
    h, w = out.shape
    for r in range(h):
        for c in range(w):
            v = np.float64(image[r, c, 0]) * 0.114
            v = v + np.float64(image[r, c, 1]) * 0.587
            v = v + np.float64(image[r, c, 2]) * 0.299
            v = np.rint(v)
            out[r, c] = np.uint8(min(max(v, 0.0), 255.0))


def gray8_from_colour8(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Grey levels of an 8-bit BGR or BGRA photo, as :func:`calib._image.as_gray_uint8`.

    Parameters
    ----------
    image : (H, W, 3) or (H, W, 4) uint8 ndarray
        OpenCV's channel order (blue first); alpha is ignored.

    Returns
    -------
    (H, W) uint8 ndarray
        ``rint(0.114 B + 0.587 G + 0.299 R)`` in float64.
    """
    out = np.empty(image.shape[:2], dtype=np.uint8)
    _gray8(image, out)
    return out
