"""Drop-in replacements for ``cv2.findChessboardCorners`` and ``cv2.cornerSubPix``.

These keep OpenCV's camelCase names, positional signatures, return types and
shapes, and raise the same ``cv2.error`` for bad arguments (OpenCV itself
checks them), so that existing calibration scripts switch to calib by
changing ``cv2.`` to ``calib.``.  The refined corners come from
:func:`calib.refine.refine_corners`; any corner that is not a clean
checkerboard X-junction keeps OpenCV's own ``cornerSubPix`` result.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from calib._image import as_gray_uint8
from calib.detect import _CLASSIC_DEFAULT_FLAGS
from calib.refine import RefineMethod, RefineResult, infer_grid, refine_corners

__all__ = ["findChessboardCorners", "cornerSubPix", "last_diagnostics"]

_OPENCV_MAJOR = int(cv2.__version__.split(".")[0])
_FALLBACK_WINDOW = (5, 5)
_FALLBACK_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)

_last: dict[str, RefineResult | None] = {"result": None}


def last_diagnostics() -> RefineResult | None:
    """Diagnostics of the most recent drop-in call in this process.

    The drop-ins must return exactly what OpenCV returns, so their
    per-corner diagnostics (status, uncertainty, edge points, fitted lines)
    are kept here instead; use :func:`calib.refine_corners` or
    :func:`calib.detect_corners` to get them directly.
    """
    return _last["result"]


def _opencv_shape(n: int) -> tuple[int, ...]:
    """Shape OpenCV gives N corners: (N, 2) from OpenCV 5, (N, 1, 2) before."""
    return (n, 2) if _OPENCV_MAJOR >= 5 else (n, 1, 2)


def _merge_fallback(result: RefineResult, fallback: NDArray) -> NDArray[np.float64]:
    """Corners of `result`, with OpenCV's refinement where it has none."""
    corners = result.corners.copy()
    bad = ~np.isfinite(corners).all(axis=1)
    corners[bad] = fallback[bad]
    for i in np.flatnonzero(bad):
        result.status[i] = f"fallback to cv2.cornerSubPix: {result.status[i]}"
    return corners


def findChessboardCorners(  # noqa: N802 - OpenCV's name is the contract
    image: NDArray,
    patternSize: tuple[int, int],  # noqa: N803
    corners: NDArray | None = None,
    flags: int | None = None,
    *,
    method: RefineMethod = "subpixel-edge",
    coarse: str = "classic",
):
    """Find the chessboard's inner corners and refine them to sub-pixel accuracy.

    Same arguments and return value as ``cv2.findChessboardCorners``; the
    corners are refined with calib's sub-pixel-edge method.

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray, uint8 or uint16
        The photo (BGR for colour).  16-bit images are scaled to 8 bits for
        OpenCV's board search and refined at full depth.
    patternSize : (cols, rows)
        Inner corners per row and per column.
    corners : ndarray, optional
        Ignored, as by OpenCV's Python binding (output argument).
    flags : int, optional
        ``cv2.CALIB_CB_*`` flags of the board search; OpenCV's default
        ``CALIB_CB_ADAPTIVE_THRESH | CALIB_CB_NORMALIZE_IMAGE`` if None.
    method : {"subpixel-edge", "paper"}, keyword-only
        Refinement method (see :func:`calib.refine_corners`).
    coarse : {"classic", "sb"}, keyword-only
        Board search by ``cv2.findChessboardCorners`` (default) or
        ``cv2.findChessboardCornersSB`` (then `flags` are SB's flags).

    Returns
    -------
    retval : bool
        Whether the board was found.
    corners : float32 ndarray
        (N, 2) with OpenCV 5 ((N, 1, 2) with OpenCV 4), (x, y) pixels in
        OpenCV's corner order; on failure, what OpenCV returns.

    Examples
    --------
    >>> import calib
    >>> found, corners = calib.findChessboardCorners(gray, (9, 6))  # doctest: +SKIP
    """
    gray8 = as_gray_uint8(image)  # the image itself when it is already 8-bit grey
    if coarse == "classic":
        found, coarse_corners = cv2.findChessboardCorners(
            gray8, patternSize, None, _CLASSIC_DEFAULT_FLAGS if flags is None else flags
        )
    elif coarse == "sb":
        found, coarse_corners = cv2.findChessboardCornersSB(gray8, patternSize, None, 0 if flags is None else flags)
    else:
        raise ValueError(f"coarse must be 'classic' or 'sb'; got {coarse!r}")
    if not found:
        _last["result"] = None
        return found, coarse_corners
    c0 = coarse_corners.reshape(-1, 2).astype(np.float64)
    cols, rows = patternSize
    result = refine_corners(image, c0, method=method, pattern_size=(int(cols), int(rows)))
    if not np.isfinite(result.corners).all():
        fallback = cv2.cornerSubPix(
            gray8, coarse_corners.reshape(-1, 1, 2).copy(), _FALLBACK_WINDOW, (-1, -1), _FALLBACK_CRITERIA
        ).reshape(-1, 2)
        refined = _merge_fallback(result, fallback)
    else:
        refined = result.corners
    _last["result"] = result
    return True, refined.astype(np.float32).reshape(_opencv_shape(len(refined)))


def cornerSubPix(  # noqa: N802 - OpenCV's name is the contract
    image: NDArray,
    corners: NDArray,
    winSize: tuple[int, int],  # noqa: N803
    zeroZone: tuple[int, int],  # noqa: N803
    criteria: tuple[int, int, float],
    *,
    method: RefineMethod = "subpixel-edge",
) -> NDArray[np.float32]:
    """Refine corner locations, with OpenCV's signature and semantics.

    Parameters
    ----------
    image : (H, W) ndarray, uint8 or float32 (OpenCV's types), or uint16
        Single-channel image.
    corners : float32 ndarray, (N, 2) or (N, 1, 2)
        Initial corners (x, y), pixels; integer values are pixel centres.
        Updated in place, as by OpenCV.
    winSize : (int, int)
        Half side of the search window, pixels, as OpenCV's winSize (the
        window is ``2*winSize + 1`` wide).  Bounds the neighbourhood radius.
    zeroZone : (int, int)
        Accepted for compatibility and passed to OpenCV's refinement of the
        fallback points; the junction model represents the corner's centre,
        so calib's own refinement needs no dead zone.
    criteria : (type, max_iter, epsilon)
        Termination criteria of OpenCV's refinement for fallback points.
    method : {"subpixel-edge", "paper"}, keyword-only

    Returns
    -------
    corners : float32 ndarray
        The refined corners, in the input's shape (the same array object
        when OpenCV would update it in place).

    Notes
    -----
    When the corners are a whole board in OpenCV's grid order (as
    ``findChessboardCorners`` returns them; see
    :func:`calib.refine.infer_grid`), the neighbourhood radius is half the
    local square size and the junction fit corrects for the grid lines'
    curvature, as in :func:`findChessboardCorners`; otherwise the radius is
    half the distance to the nearest other corner, with no curvature.
    `winSize` caps the radius either way.
    Points that are not checkerboard X-junctions keep OpenCV's result and
    their status in :func:`last_diagnostics` says so.
    """
    cv_image = image.astype(np.float32) if isinstance(image, np.ndarray) and image.dtype == np.uint16 else image
    # OpenCV validates every argument and raises cv2.error exactly as it would.
    fallback = cv2.cornerSubPix(cv_image, corners.copy() if isinstance(corners, np.ndarray) else corners,
                                winSize, zeroZone, criteria)
    c0 = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    half = float(min(winSize))
    # Corners from findChessboardCorners are a whole board in grid order:
    # then the grid gives each corner's square size and lines' curvature.
    result = refine_corners(image, c0, method=method, half_window=half, pattern_size=infer_grid(c0))
    refined = _merge_fallback(result, fallback.reshape(-1, 2).astype(np.float64))
    _last["result"] = result
    out = refined.astype(np.float32).reshape(fallback.shape)
    if isinstance(corners, np.ndarray) and corners.dtype == np.float32 and corners.size == out.size:
        corners.reshape(out.shape)[...] = out
        return corners
    return out
