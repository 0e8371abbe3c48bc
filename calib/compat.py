"""Drop-in replacements for ``cv2.findChessboardCorners``, ``cv2.cornerSubPix`` and ``cv2.aruco.CharucoDetector``.

These keep OpenCV's camelCase names, positional signatures, return types and
shapes, and raise the same ``cv2.error`` for bad arguments (OpenCV itself
checks them), so that existing calibration scripts switch to calib by
changing ``cv2.`` to ``calib.``.  The refined corners come from
:func:`calib.refine.refine_corners` (which re-locates corners that fail or
disagree with their grid neighbours).  Where it still cannot refine a
corner, ``findChessboardCorners`` tries a checked second route
(:mod:`calib.refine.fallback`) and, if that is not trustworthy either,
reports the board as not found rather than return an unrefined corner;
``cornerSubPix`` returns OpenCV's own result for that corner.  Bad images
raise :class:`calib._image.ImageValueError` / ``ImageTypeError`` (which are
also ``cv2.error``) with a message naming the problem.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from calib._image import ImageTypeError, ImageValueError, as_gray_uint8, check_image
from calib.detect import find_board
from calib.observations import Board
from calib.refine import CornerStatus, RefineMethod, RefineResult, infer_grid, refine_corners
from calib.refine.chunks import wake_helpers
from calib.refine.fallback import fallback_by_corner_subpix

__all__ = ["CharucoDetector", "findChessboardCorners", "cornerSubPix", "last_diagnostics"]

_OPENCV_MAJOR = int(cv2.__version__.split(".")[0])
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


def _merge_opencv(result: RefineResult, opencv: NDArray) -> NDArray[np.float64]:
    """Corners of `result`, with OpenCV's own ``cornerSubPix`` result where it has none."""
    corners = result.corners.copy()
    bad = ~np.isfinite(corners).all(axis=1)
    corners[bad] = opencv[bad]
    for i in np.flatnonzero(bad):
        before = f"{result.status[i]}: {result.reason[i]}" if result.reason[i] else str(result.status[i])
        result.status[i] = CornerStatus.OPENCV
        result.reason[i] = f"cv2.cornerSubPix for these arguments (unchecked), after {before}"
    return corners


def _check_subpix_image(image, win_size) -> NDArray:
    """The image of :func:`cornerSubPix`, validated before OpenCV sees it."""
    if not isinstance(image, np.ndarray):
        raise ImageTypeError(f"image must be a numpy array; got {type(image).__name__}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    if image.ndim != 2:
        raise ImageValueError(f"image must be single-channel (H, W) for cornerSubPix; got shape {image.shape}")
    check_image(image)
    try:
        wx, wy = (int(v) for v in win_size)
    except (TypeError, ValueError):
        return image  # OpenCV reports a bad winSize itself
    need_w, need_h = 2 * wx + 5, 2 * wy + 5
    if image.shape[1] < need_w or image.shape[0] < need_h:
        raise ImageValueError(f"image of {image.shape[1]}x{image.shape[0]} pixels is too small for winSize "
                              f"{tuple(win_size)}: cornerSubPix needs at least {need_w}x{need_h}")
    return image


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
        Whether the board was found and every corner refined.
    corners : float32 ndarray
        (N, 2) with OpenCV 5 ((N, 1, 2) with OpenCV 4), (x, y) pixels in
        OpenCV's corner order; on failure, what OpenCV's search returned.

    Raises
    ------
    calib._image.ImageValueError, calib._image.ImageTypeError
        For an empty, too small (< 8x8), NaN-holding or unsupported image
        (both are ``cv2.error`` too, and ValueError / TypeError).
    cv2.error
        For a bad `patternSize`, from OpenCV.

    Notes
    -----
    Every returned corner was refined: by calib's refiner (after
    re-location where the first fit failed or disagreed with the grid), or,
    where that fails, by ``cv2.cornerSubPix`` with a window of 0.4 square
    that passed its checks (stable, agreeing with the grid; the status in
    :func:`last_diagnostics` says ``fallback``, its reason the window).
    If some corner has no trustworthy refinement, the call returns
    ``(False, corners of OpenCV's search)``, as when no board is found, and
    :func:`last_diagnostics` marks that corner ``unrefined``, with the reason: a
    calibration loses one view rather than take a corner that may be pixels
    off.  Images larger than ``calib.detect.COARSE_MAX_SIDE`` are searched
    on a downscaled copy (:func:`calib.detect.find_board`), which bounds
    OpenCV's search time.

    Examples
    --------
    >>> import calib
    >>> found, corners = calib.findChessboardCorners(gray, (9, 6))  # doctest: +SKIP
    """
    gray8 = as_gray_uint8(image)  # the image itself when it is already 8-bit grey
    if coarse not in ("classic", "sb"):
        raise ValueError(f"coarse must be 'classic' or 'sb'; got {coarse!r}")
    wake_helpers()  # the refinement's helper thread wakes during the search
    found, coarse_corners = find_board(gray8, patternSize, coarse=coarse, flags=flags)
    if not found:
        _last["result"] = None
        return found, coarse_corners
    c0 = coarse_corners.reshape(-1, 2).astype(np.float64)
    cols, rows = patternSize
    result = refine_corners(image, c0, method=method, pattern_size=(int(cols), int(rows)))
    refined = result.corners
    _last["result"] = result
    if not np.isfinite(refined).all():
        fb = fallback_by_corner_subpix(gray8, c0, refined, result.status, result.reason, (int(cols), int(rows)))
        result.status, result.reason = fb.status, fb.reason
        if fb.unrefined.any():
            return False, coarse_corners
        refined = fb.corners
        result.corners = refined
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
    Points that calib cannot refine (not checkerboard X-junctions) keep
    OpenCV's result for the same arguments, and their status in
    :func:`last_diagnostics` says so: the call is never worse than the
    ``cv2.cornerSubPix`` call it replaces.

    Raises
    ------
    calib._image.ImageValueError, calib._image.ImageTypeError
        For an empty, NaN-holding, multi-channel or unsupported image, or one
        too small for `winSize` (both are ``cv2.error`` too).
    cv2.error
        For other bad arguments, from OpenCV.
    """
    image = _check_subpix_image(image, winSize)
    cv_image = image.astype(np.float32) if image.dtype in (np.uint16, np.float64) else image
    # OpenCV validates every argument and raises cv2.error exactly as it would.
    fallback = cv2.cornerSubPix(cv_image, corners.copy() if isinstance(corners, np.ndarray) else corners,
                                winSize, zeroZone, criteria)
    c0 = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    half = float(min(winSize))
    # Corners from findChessboardCorners are a whole board in grid order:
    # then the grid gives each corner's square size and lines' curvature.
    result = refine_corners(image, c0, method=method, half_window=half, pattern_size=infer_grid(c0))
    refined = _merge_opencv(result, fallback.reshape(-1, 2).astype(np.float64))
    _last["result"] = result
    out = refined.astype(np.float32).reshape(fallback.shape)
    if isinstance(corners, np.ndarray) and corners.dtype == np.float32 and corners.size == out.size:
        corners.reshape(out.shape)[...] = out
        return corners
    return out


def _board_of(cv_board) -> Board:
    """calib's :class:`Board` of an OpenCV ``cv2.aruco.CharucoBoard`` (its geometry; dictionary by name if predefined)."""
    from calib.config import ARUCO_DICTIONARIES

    cv_dict = cv_board.getDictionary()
    name = "custom"
    for candidate in ARUCO_DICTIONARIES:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, candidate))
        if d.markerSize == cv_dict.markerSize and d.bytesList.shape == cv_dict.bytesList.shape \
                and np.array_equal(d.bytesList, cv_dict.bytesList):
            name = candidate
            break
    ids = np.asarray(cv_board.getIds()).reshape(-1)
    return Board.charuco(cv_board.getChessboardSize(), cv_board.getSquareLength(), cv_board.getMarkerLength(), name,
                         legacy_pattern=cv_board.getLegacyPattern(), first_marker_id=int(ids.min()) if len(ids) else 0)


class CharucoDetector:
    """Drop-in for ``cv2.aruco.CharucoDetector``: the same arguments and results, the corners refined.

    ``detectBoard(image)`` returns what OpenCV's does -- ``(charucoCorners,
    charucoIds, markerCorners, markerIds)``, with OpenCV's shapes and dtypes
    (on OpenCV 5: (M, 2) float32, (M,) int32, a tuple of (1, 4, 2) float32,
    (K,) int32; ``(None, None, (), empty)`` without a board) -- and the same
    ids in the same order, each corner refined by calib in its marker-free
    disc (:func:`calib.charuco.refine_charuco`).  A corner calib cannot
    refine keeps OpenCV's position; :func:`last_diagnostics` says which.

    Parameters
    ----------
    board : cv2.aruco.CharucoBoard
    charucoParams, detectorParams, refineParams : optional
        As OpenCV's constructor (``cv2.aruco.CharucoParameters``,
        ``DetectorParameters``, ``RefineParameters``).
    """

    def __init__(self, board, charucoParams=None, detectorParams=None, refineParams=None):  # noqa: N803
        args = [a for a in (charucoParams, detectorParams, refineParams)]
        while args and args[-1] is None:
            args.pop()
        if any(a is None for a in args):
            defaults = (cv2.aruco.CharucoParameters(), cv2.aruco.DetectorParameters(), cv2.aruco.RefineParameters())
            args = [d if a is None else a for a, d in zip(args, defaults)]
        self._cv = cv2.aruco.CharucoDetector(board, *args)
        self._board = _board_of(board)

    def __getattr__(self, name):
        # getBoard, setBoard, getCharucoParameters, ... and detectDiamonds are OpenCV's
        return getattr(self._cv, name)

    def setBoard(self, board) -> None:  # noqa: N802 - OpenCV's name
        self._cv.setBoard(board)
        self._board = _board_of(board)

    def detectBoard(self, image, charucoCorners=None, charucoIds=None, markerCorners=None,  # noqa: N802, N803
                    markerIds=None):
        """OpenCV's ``detectBoard`` with every corner refined by calib (see the class)."""
        from calib.charuco import refine_charuco

        kwargs = {k: v for k, v in (("markerCorners", markerCorners), ("markerIds", markerIds)) if v is not None}
        corners, ids, m_corners, m_ids = self._cv.detectBoard(image, **kwargs)
        if corners is None or ids is None or len(ids) == 0:
            _last["result"] = None
            return corners, ids, m_corners, m_ids
        check_image(image)
        coarse = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
        result = refine_charuco(image, self._board, np.asarray(ids).reshape(-1), coarse)
        refined = _merge_opencv(result, coarse)
        _last["result"] = result
        out = refined.astype(corners.dtype).reshape(corners.shape)
        return out, ids, m_corners, m_ids
