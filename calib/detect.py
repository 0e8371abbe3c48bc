"""Coarse checkerboard detection and grid order, from OpenCV.

This is stage 1 of the pipeline (detect -> refine -> calibrate -> report):
OpenCV finds the board and orders its inner corners; every later stage keeps
that order.  :func:`detect_corners` then runs the chosen refiner, so the rest
of calib switches detector methods in one place.

Coordinates are (x, y) pixels; integer values are pixel centres (OpenCV's
convention, see ``docs/conventions.md``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from calib._image import as_gray_uint8, check_image
from calib.methods import CB_FLAGS, DETECTOR_METHODS

__all__ = [
    "DETECTOR_METHODS",
    "Detection",
    "cb_flags",
    "check_pattern_size",
    "detect_corners",
    "find_board",
    "find_coarse_corners",
    "refine_coarse_corners",
]

CoarseName = Literal["classic", "sb"]

_CLASSIC_DEFAULT_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
_OPENCV_SUBPIX_WINDOW = (11, 11)
_OPENCV_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)


def cb_flags(names: Sequence[str] | None) -> int | None:
    """The ``cv2.CALIB_CB_*`` flags named in the config's ``detector.flags``.

    Parameters
    ----------
    names : sequence of str or None
        Flag names from :data:`calib.methods.CB_FLAGS`, e.g.
        ``("adaptive_thresh", "fast_check")``; None for OpenCV's defaults.

    Returns
    -------
    int or None
        The flags OR-ed together (0 for an empty list), or None when `names` is None.

    Raises
    ------
    ValueError
        For a name that is not a board-finder flag.

    Examples
    --------
    >>> cb_flags(["adaptive_thresh", "fast_check"]) == cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_FAST_CHECK
    True
    >>> cb_flags(None) is None
    True
    """
    if names is None:
        return None
    if isinstance(names, str):
        raise ValueError(f"flags must be a list of board-finder flag names; got {names!r}")
    flags = 0
    for name in names:
        if name not in CB_FLAGS:
            raise ValueError(f"unknown board-finder flag {name!r}; expected some of {', '.join(CB_FLAGS)}")
        flags |= CB_FLAGS[name]
    return flags


def check_pattern_size(pattern_size) -> tuple[int, int]:
    """Validate an OpenCV ``patternSize`` (inner corners per row, per column).

    Raises
    ------
    ValueError
        If it is not two integers, each at least 2 (OpenCV needs > 2 for the
        classic detector, which then raises its own error).
    """
    try:
        cols, rows = (int(v) for v in pattern_size)
    except (TypeError, ValueError):
        raise ValueError(
            f"pattern_size must be two integers (inner corners per row, per column); got {pattern_size!r}"
        ) from None
    if (cols, rows) != tuple(pattern_size) or cols < 2 or rows < 2:
        raise ValueError(
            f"pattern_size must be two integers >= 2 (inner corners per row, per column); got {pattern_size!r}"
        )
    return cols, rows


COARSE_MAX_SIDE = 1600
"""Longest image side, pixels, on which OpenCV's board search runs directly.

A larger image is searched on a copy downscaled by the smallest integer
factor that brings it within this size, with ``CALIB_CB_FAST_CHECK`` added,
and the corners found there are brought back to full resolution by
``cv2.cornerSubPix`` before the fine refinement (half-window 0.4 square, at
most `COARSE_SUBPIX_HALF_PER_FACTOR` pixels per downscale step).  This
bounds the time OpenCV's classic search takes on large images whatever
their content (opencv#23558: more than 120 s on a 24-MP noise image; see
``benchmarks/dropin.py``).  A board too small to be found at the reduced
size is not found."""


COARSE_SUBPIX_HALF_PER_FACTOR = 6
"""Half-window of the full-resolution ``cv2.cornerSubPix`` after a downscaled
search, pixels per downscale step (12 px at 1/2, 18 px at 1/3).  A corner
found on the copy is within about one of its pixels, ``factor`` full-size
pixels, of the true corner (0.2-0.3 px measured on the 5 and 13 MP images of
``benchmarks/speed.py``); this window reaches 6 times that.  The 0.4-square
window of a re-location (40 px there) cost 4 ms per image and gave seeds
within 0.05 px of these."""


FAST_SEARCH_SIDE = 800
"""Longest side, pixels, of the copy a large image's board search tries first.

An image larger than `COARSE_MAX_SIDE` is first searched on a copy
downscaled to at most this size (1/4 at 5 MP, 1/6 at 13 MP); only when no
board is found there is it searched on the `COARSE_MAX_SIDE` copy, so a
board too small for the first copy is still found.  OpenCV's search time
grows with the pixels it scans: on the 5- and 13-MP images of
``benchmarks/speed.py`` the first copy's search, downscale and
full-resolution ``cv2.cornerSubPix`` take about half the time of the search
at 1/2 and 1/3."""

FAST_SEARCH_SUBPIX_HALF = 12
"""Half-window, pixels, of the full-resolution ``cv2.cornerSubPix`` after a
search on the first copy.  Its corners are within 0.4 / 0.7 full-size pixels
of the refined ones at 1/4 (5 MP) and 1/6 (13 MP); a 12-px window takes them
to 0.05 px, and the refined corners end within 4e-4 px of those refined from
OpenCV's full-resolution corners (larger windows, up to 36 px, gave the
same, for up to 7x the time)."""


def _search(gray8: NDArray, pattern_size, coarse: str, flags: int | None, *, fast: bool):
    """One OpenCV board search on an 8-bit grey image; (found, corners as OpenCV returns them)."""
    if coarse == "classic":
        f = _CLASSIC_DEFAULT_FLAGS if flags is None else flags
        return cv2.findChessboardCorners(gray8, pattern_size, None, f | (cv2.CALIB_CB_FAST_CHECK if fast else 0))
    if coarse == "sb":
        return cv2.findChessboardCornersSB(gray8, pattern_size, None, 0 if flags is None else flags)
    raise ValueError(f"coarse must be 'classic' or 'sb'; got {coarse!r}")


def find_board(gray8: NDArray[np.uint8], pattern_size, *, coarse: str = "classic", flags: int | None = None):
    """OpenCV's board search, on a downscaled copy when the image is large.

    Parameters
    ----------
    gray8 : (H, W) uint8 ndarray
    pattern_size : (cols, rows)
        Passed to OpenCV as given (OpenCV raises ``cv2.error`` for a bad one).
    coarse : {"classic", "sb"}
        ``cv2.findChessboardCorners`` or ``cv2.findChessboardCornersSB``.
    flags : int, optional
        OpenCV's ``CALIB_CB_*`` flags; OpenCV's defaults if None.

    Returns
    -------
    found : bool
    corners : float32 ndarray or None
        What OpenCV returns, (x, y) pixels of the full image.

    Notes
    -----
    Images of at most `COARSE_MAX_SIDE` pixels on the longer side are
    searched exactly as OpenCV does; larger ones first on a copy of at most
    `FAST_SEARCH_SIDE` pixels, then, if no board is found there, on one of
    at most `COARSE_MAX_SIDE` (see both).
    """
    h, w = gray8.shape[:2]
    factor = -(-max(h, w) // COARSE_MAX_SIDE)
    if factor <= 1:
        return _search(gray8, pattern_size, coarse, flags, fast=False)
    first = -(-max(h, w) // FAST_SEARCH_SIDE)
    if first > factor:
        found, corners = _search_downscaled(gray8, pattern_size, coarse, flags, first, FAST_SEARCH_SUBPIX_HALF)
        if found and corners is not None:
            return found, corners
    return _search_downscaled(gray8, pattern_size, coarse, flags, factor, COARSE_SUBPIX_HALF_PER_FACTOR * factor)


def _search_downscaled(gray8: NDArray[np.uint8], pattern_size, coarse: str, flags: int | None, factor: int,
                       subpix_half: int):
    """OpenCV's board search on a copy downscaled by `factor` (>= 2), its corners brought back to full size.

    The corners found on the copy are mapped to full-size pixel centres and
    refined there by ``cv2.cornerSubPix`` (half-window 0.4 square, at most
    `subpix_half` pixels).  Returns (found, corners) as :func:`find_board`.
    """
    h, w = gray8.shape[:2]
    # cropped to whole blocks of factor x factor pixels: OpenCV's area resize then takes its integer-scale
    # path (13 MP to 1/3: 17 -> 6 ms CPU), and pixel centres map exactly as below.  From 1/3 on, the same
    # block means come from a compiled pass, bit for bit (5.2 -> 3.0 ms CPU at 13 MP)
    crop = gray8[: h // factor * factor, : w // factor * factor]
    small: NDArray
    if factor >= 3:
        from calib._downscale_kernel import area_downscale

        small = area_downscale(crop, factor)
    else:
        small = cv2.resize(crop, (w // factor, h // factor), interpolation=cv2.INTER_AREA)
    found, corners = _search(small, pattern_size, coarse, flags, fast=True)
    if not found or corners is None:
        return found, corners
    from calib.refine.relocate import corner_subpix_by_square, local_square_size

    shape = corners.shape
    full = factor * (corners.reshape(-1, 2).astype(np.float64) + 0.5) - 0.5  # pixel centres map to centres
    cols, rows = (int(v) for v in pattern_size)
    full, _ = corner_subpix_by_square(gray8, full, local_square_size(full, (cols, rows)), max_half=subpix_half)
    return True, full.astype(np.float32).reshape(shape)


def find_coarse_corners(
    image: NDArray,
    pattern_size: tuple[int, int],
    *,
    coarse: CoarseName = "classic",
    flags: int | None = None,
    time_limit: float | None = None,
) -> NDArray[np.float64] | None:
    """Find the board with OpenCV and return its inner corners in grid order.

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray, uint8, uint16 or float
        The photo; converted to 8-bit grey for OpenCV.
    pattern_size : (int, int)
        Inner corners per row and per column, as OpenCV's ``patternSize``.
    coarse : {"classic", "sb"}
        ``cv2.findChessboardCorners`` or ``cv2.findChessboardCornersSB``.
    flags : int, optional
        ``cv2.CALIB_CB_*`` flags passed through; OpenCV's defaults if None.
    time_limit : float, optional
        Wall-clock limit of OpenCV's board search, seconds; it then runs in
        a forked child process (:func:`calib.timelimit.call_with_time_limit`)
        and raises :class:`calib.timelimit.TimeLimitExceeded` when it passes.

    Returns
    -------
    corners : (N, 2) float64 ndarray or None
        (x, y) pixel coordinates in OpenCV's corner order, N = cols * rows;
        None when the board is not found.

    Notes
    -----
    Large images are searched on a downscaled copy (:func:`find_board`).
    """
    pattern_size = check_pattern_size(pattern_size)
    gray = as_gray_uint8(image)
    if time_limit is None:
        found, corners = find_board(gray, pattern_size, coarse=coarse, flags=flags)
    else:
        from calib.timelimit import call_with_time_limit

        found, corners = call_with_time_limit(find_board, gray, pattern_size, seconds=time_limit, coarse=coarse,
                                              flags=flags)
    if not found or corners is None:
        return None
    return corners.reshape(-1, 2).astype(np.float64)


@dataclass
class Detection:
    """Corners of one image found by one detector method.

    Attributes
    ----------
    found : bool
        Whether the board was found.
    corners : (N, 2) float64 ndarray or None
        Refined (x, y) pixel coordinates in OpenCV's grid order; rows of NaN
        for corners the refiner could not place.
    sigma_px : (N,) float64 ndarray or None
        Estimated 1-sigma position uncertainty of each corner, in pixels
        (isotropic); NaN where the method gives none.
    status : (N,) object ndarray or None
        Per-corner status code (:class:`calib.refine.CornerStatus`: ``ok``,
        or why the corner is NaN or was placed by another route).
    method : str
        The detector method (one of :data:`DETECTOR_METHODS`).
    reason : str
        Why the board was not found ("" when found).
    details : object
        The refiner's full diagnostics (:class:`calib.refine.RefineResult`)
        when the method has them, else None.
    corner_reason : (N,) object ndarray of str or None
        Why each corner has its status, in words ("" for ``ok``); None when
        the method gives no reasons.
    coarse : (N, 2) float64 ndarray or None
        The coarse corners the refiner started from (OpenCV's board finder,
        grid order, pixels); None for ``"sb"`` and when no board was found.
        Another refiner can start from them without searching the board
        again (:func:`refine_coarse_corners`).
    """

    found: bool
    corners: NDArray[np.float64] | None
    sigma_px: NDArray[np.float64] | None
    status: NDArray | None
    method: str
    reason: str = ""
    details: object = field(default=None, repr=False)
    corner_reason: NDArray | None = None
    coarse: NDArray[np.float64] | None = field(default=None, repr=False)


def detect_corners(
    image: NDArray,
    pattern_size: tuple[int, int],
    *,
    method: str = "subpixel-edge",
    coarse: CoarseName = "classic",
    flags: int | None = None,
    half_window: int | None = None,
    time_limit: float | None = None,
) -> Detection:
    """Detect the board and refine its corners with one of calib's methods.

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray, uint8, uint16 or float
        The photo (BGR order for colour, as OpenCV reads it).
    pattern_size : (int, int)
        Inner corners per row and per column, as OpenCV's ``patternSize``.
    method : str
        ``"subpixel-edge"`` (calib's refiner, default), ``"paper"`` (the
        paper's method as published), ``"opencv"`` (``cornerSubPix`` with an
        11x11 window), ``"sb"`` (``findChessboardCornersSB`` with
        ``CALIB_CB_ACCURACY``; `coarse` is then ignored) or ``"harris"``
        (the Harris baseline of the paper's comparison).
    coarse : {"classic", "sb"}
        OpenCV function that finds the board and its grid order.
    flags : int, optional
        ``cv2.CALIB_CB_*`` flags for the coarse stage.
    half_window : int, optional
        Half side of the refinement window in pixels; by default chosen per
        corner from the grid spacing.
    time_limit : float, optional
        Wall-clock limit of OpenCV's board search (see
        :func:`find_coarse_corners`), seconds; the refinement's own time is
        bounded by the number of corners.

    Returns
    -------
    Detection
        Never raises for an image without a board: ``found`` is False and
        ``reason`` says why.

    Raises
    ------
    calib.timelimit.TimeLimitExceeded
        When `time_limit` is set and the board search takes longer.
    """
    if method not in DETECTOR_METHODS:
        raise ValueError(f"method must be one of {', '.join(DETECTOR_METHODS)}; got {method!r}")
    pattern_size = check_pattern_size(pattern_size)
    n = pattern_size[0] * pattern_size[1]

    if method == "sb":
        gray = as_gray_uint8(image)
        ok, sb = cv2.findChessboardCornersSB(
            gray, pattern_size, flags=cv2.CALIB_CB_ACCURACY if flags is None else flags
        )
        if not ok:
            return Detection(False, None, None, None, method, reason="board not found (findChessboardCornersSB)")
        corners = sb.reshape(-1, 2).astype(np.float64)
        return Detection(True, corners, np.full(n, np.nan), np.full(n, "ok", dtype=object), method)

    if method in ("subpixel-edge", "paper"):
        from calib.refine.chunks import wake_helpers

        wake_helpers()  # the refinement's helper thread wakes during the board search
    coarse_corners = find_coarse_corners(image, pattern_size, coarse=coarse, flags=flags, time_limit=time_limit)
    if coarse_corners is None:
        name = "findChessboardCorners" if coarse == "classic" else "findChessboardCornersSB"
        return Detection(False, None, None, None, method, reason=f"board not found ({name})")

    return refine_coarse_corners(image, coarse_corners, pattern_size, method=method, half_window=half_window)


def refine_coarse_corners(
    image: NDArray,
    coarse_corners: NDArray,
    pattern_size: tuple[int, int],
    *,
    method: str = "subpixel-edge",
    half_window: int | None = None,
) -> Detection:
    """Refine coarse corners already found by OpenCV's board finder (stage 2 of :func:`detect_corners`).

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray, uint8, uint16 or float
        The photo (BGR order for colour).
    coarse_corners : (N, 2) array_like
        (x, y) pixels in OpenCV's grid order, integer values at pixel centres
        (:attr:`Detection.coarse` of an earlier detection).
    pattern_size : (int, int)
        Inner corners per row and per column.
    method : str
        Any of :data:`DETECTOR_METHODS` but ``"sb"``, which finds its own corners.
    half_window : int, optional
        As for :func:`detect_corners`.

    Returns
    -------
    Detection
        Found, with `coarse` set.
    """
    if method not in DETECTOR_METHODS or method == "sb":
        raise ValueError(f"method must be one of {', '.join(m for m in DETECTOR_METHODS if m != 'sb')}; "
                         f"got {method!r}")
    pattern_size = check_pattern_size(pattern_size)
    n = pattern_size[0] * pattern_size[1]
    coarse_corners = np.asarray(coarse_corners, dtype=np.float64).reshape(-1, 2)
    if len(coarse_corners) != n:
        raise ValueError(f"coarse_corners must hold {n} corners for a {pattern_size} pattern; "
                         f"got {len(coarse_corners)}")
    if method == "opencv":
        gray = as_gray_uint8(image)
        win = _OPENCV_SUBPIX_WINDOW if half_window is None else (half_window, half_window)
        refined = cv2.cornerSubPix(
            gray, coarse_corners.astype(np.float32).reshape(-1, 1, 2), win, (-1, -1), _OPENCV_SUBPIX_CRITERIA
        )
        corners = refined.reshape(-1, 2).astype(np.float64)
        return Detection(True, corners, np.full(n, np.nan), np.full(n, "ok", dtype=object), method,
                         coarse=coarse_corners)

    if method == "harris":
        from calib.baselines import harris_refine

        corners = harris_refine(image, coarse_corners, half_window=half_window or 5)
        return Detection(True, corners, np.full(n, np.nan), np.full(n, "ok", dtype=object), method,
                         coarse=coarse_corners)

    from calib.refine import RefineMethod, refine_corners

    result = refine_corners(
        image, coarse_corners, method=cast(RefineMethod, method), half_window=half_window, pattern_size=pattern_size
    )
    return Detection(True, result.corners, result.sigma_px, result.status, method, details=result,
                     corner_reason=result.reason, coarse=coarse_corners)
