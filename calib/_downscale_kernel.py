"""Compiled integer-factor area downscaling of 8-bit grey images for the board search.

:func:`calib.detect.find_board` searches large images on a copy downscaled
by an integer factor with ``cv2.resize(..., INTER_AREA)``.  For factors of 3
and more OpenCV's integer-area path sums each block in ``int`` and rounds
``sum * (1.f / factor^2)`` in float32 to the nearest even integer; this does
the same arithmetic in one pass, so the copy is bit-identical
(``tests/test_downscale.py`` compares it with ``cv2.resize``).  On the 13-MP
image of ``benchmarks/speed.py`` (factor 3) it takes 3.0 ms CPU against
5.2 ms for OpenCV's generic loop on one thread.  Factor 2 keeps
OpenCV's own vectorised path, which rounds halves up (``(sum + 2) >> 2``).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["area_downscale"]


@njit(cache=True, nogil=True)
def _block_means(image, factor, scale, out):  # pragma: no cover - compiled
    rows, cols = out.shape
    width = cols * factor
    column_sums = np.empty(width, dtype=np.uint16)  # the block rows summed down each column: a vectorised pass
    for r in range(rows):
        line = image[r * factor]
        for x in range(width):
            column_sums[x] = np.uint16(line[x])
        for dr in range(1, factor):
            line = image[r * factor + dr]
            for x in range(width):
                column_sums[x] += np.uint16(line[x])
        for c in range(cols):
            s = np.int32(0)
            for dc in range(factor):
                s += np.int32(column_sums[c * factor + dc])
            out[r, c] = np.uint8(min(max(np.rint(np.float32(s) * scale), np.float32(0.0)), np.float32(255.0)))


def area_downscale(gray8: NDArray[np.uint8], factor: int) -> NDArray[np.uint8]:
    """``cv2.resize(gray8, (W // factor, H // factor), interpolation=cv2.INTER_AREA)`` for a factor of 3 or more.

    Parameters
    ----------
    gray8 : (H, W) uint8 ndarray
        H and W multiples of `factor` (crop first); any strides.
    factor : int
        Downscale step, 3 to 256 (the column sums are 16-bit).

    Returns
    -------
    (H // factor, W // factor) uint8 ndarray
        Each pixel the mean of its factor x factor block, rounded as OpenCV
        rounds it: ``rint(float32(sum) * float32(1 / factor^2))``.
    """
    if not 3 <= factor <= 256:
        raise ValueError(f"factor must be 3 to 256 (OpenCV rounds factor 2 otherwise); got {factor}")
    h, w = gray8.shape
    if h % factor or w % factor:
        raise ValueError(f"image of {w}x{h} pixels is not whole blocks of {factor}x{factor}")
    out = np.empty((h // factor, w // factor), dtype=np.uint8)
    _block_means(gray8, factor, np.float32(1.0 / (factor * factor)), out)
    return out
