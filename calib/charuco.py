"""ChArUco boards: OpenCV's coarse detection, then calib's refiner on every corner found.

OpenCV's ``cv2.aruco.CharucoDetector`` finds the markers and, from them, the
ids and coarse positions of the chessboard corners it can see: any subset of
the board.  Each corner is then refined by :func:`calib.refine.refine_corners`
in a disc that holds only the two edges of the corner: in a ChArUco board
every white square holds a marker whose black border starts
``margin = (square_size - marker_size) / 2`` from the square's sides, so the
nearest marker pixel is ``sqrt(2) * margin`` from the corner.  The disc radius
of each corner is that distance, in pixels from the local homography of the
board, less a pixel for the blur (:func:`marker_free_radius`).  The junction
fit's covariance is computed from the pixels it had, so a smaller disc gives a
larger 1-sigma.

Coordinates are (x, y) pixels, integer values at pixel centres; board
coordinates are in the board's unit (:class:`calib.observations.Board`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from calib._image import as_gray_uint8, check_image
from calib.observations import Board
from calib.refine import RefineResult

__all__ = [
    "CharucoDetection",
    "MIN_CORNERS",
    "charuco_board",
    "detect_charuco",
    "fit_support",
    "illumination_field",
    "marker_free_radius",
    "board_marker_quads",
    "marker_clearance",
    "marker_mask",
    "marker_quads",
    "markers_in_image",
    "refine_charuco",
    "square_radius",
    "suggest_charuco",
]

MIN_CORNERS = 6
"""Fewest chessboard corners a ChArUco view needs to count (a pose and more)."""

_BLUR_MARGIN_PX = 1.0
"""Pixels kept clear of the marker border for the blur of the image."""


def charuco_board(board: Board) -> cv2.aruco.CharucoBoard:
    """OpenCV's ``cv2.aruco.CharucoBoard`` of a ChArUco :class:`Board`.

    Examples
    --------
    >>> b = charuco_board(Board.charuco((5, 4), 30.0, 22.0, "DICT_4X4_50"))
    >>> b.getChessboardSize(), len(b.getChessboardCorners())
    ((5, 4), 12)
    """
    if board.kind != "charuco":
        raise ValueError(f"not a ChArUco board: {board.kind!r}")
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, str(board.dictionary)))
    ids = np.arange(board.first_marker_id, board.first_marker_id + board.n_markers, dtype=np.int32)
    cv = cv2.aruco.CharucoBoard(board.squares, float(board.square_size), float(board.marker_size or 0.0),
                                dictionary, ids)
    cv.setLegacyPattern(bool(board.legacy_pattern))
    return cv


@dataclass
class CharucoDetection:
    """The ChArUco corners of one image.

    Attributes
    ----------
    found : bool
        At least :data:`MIN_CORNERS` corners, not all on one line.
    ids : (M,) intp ndarray
        Chessboard-corner ids found (OpenCV's ``charucoIds``), increasing.
    corners : (M, 2) float64 ndarray
        Their refined (x, y) pixels; NaN rows where the refiner could not place one.
    coarse : (M, 2) float64 ndarray
        OpenCV's corners (``detectBoard``'s, cornerSubPix-refined from the markers).
    sigma_px : (M,) float64 ndarray
        1-sigma of each corner, pixels (NaN where none).
    status, corner_reason : (M,) object ndarrays of str
        Per corner status code (:class:`calib.refine.CornerStatus`) and why.
    radius_px : (M,) float64 ndarray
        The disc radius each corner was refined in (:func:`marker_free_radius`).
    marker_ids : (K,) int ndarray
        Marker ids found.
    marker_corners : tuple of (1, 4, 2) float32 ndarrays
        Their corners, as OpenCV returns them.
    method : str
    reason : str
        Why not found ("" when found).
    details : object
        The refiner's :class:`calib.refine.RefineResult` (None for ``method="opencv"``).
    """

    found: bool
    ids: NDArray[np.intp]
    corners: NDArray[np.float64]
    coarse: NDArray[np.float64]
    sigma_px: NDArray[np.float64]
    status: NDArray
    corner_reason: NDArray
    radius_px: NDArray[np.float64]
    marker_ids: NDArray
    marker_corners: tuple = ()
    method: str = "subpixel-edge"
    reason: str = ""
    details: object = field(default=None, repr=False)


def marker_free_radius(board: Board, ids: NDArray, corners: NDArray, *,
                       blur_margin_px: float = _BLUR_MARGIN_PX) -> NDArray[np.float64]:
    """Radius around each corner that holds no marker pixel, pixels.

    From the homography of the board plane fitted to the corners found: at a
    corner, a board-frame disc of radius ``sqrt(2) * margin`` holds no marker
    (``margin = (square_size - marker_size) / 2``), and its smallest image
    radius is that times the smallest singular value of the homography's
    Jacobian.  Less `blur_margin_px` (default :data:`_BLUR_MARGIN_PX`), at least 3 px.

    Parameters
    ----------
    board : Board
        A ChArUco board.
    ids : (M,) int array_like
        Corner ids.
    corners : (M, 2) array_like
        Their (x, y) pixels (coarse is enough).

    Returns
    -------
    (M,) float64 ndarray
    """
    ids = np.asarray(ids, dtype=np.intp).reshape(-1)
    q = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    margin = 0.5 * (board.square_size - float(board.marker_size or 0.0))
    p = board.object_points[ids, :2]
    if len(ids) < 4:
        return np.full(len(ids), 3.0)
    H, _ = cv2.findHomography(p, q, 0)
    if H is None:
        return np.full(len(ids), 3.0)
    w = H[2, 0] * p[:, 0] + H[2, 1] * p[:, 1] + H[2, 2]
    u = (H[0, 0] * p[:, 0] + H[0, 1] * p[:, 1] + H[0, 2]) / w
    v = (H[1, 0] * p[:, 0] + H[1, 1] * p[:, 1] + H[1, 2]) / w
    J = np.empty((len(ids), 2, 2))
    J[:, 0, 0] = (H[0, 0] - u * H[2, 0]) / w
    J[:, 0, 1] = (H[0, 1] - u * H[2, 1]) / w
    J[:, 1, 0] = (H[1, 0] - v * H[2, 0]) / w
    J[:, 1, 1] = (H[1, 1] - v * H[2, 1]) / w
    s_min = np.linalg.svd(J, compute_uv=False)[:, -1]
    return np.maximum(np.sqrt(2.0) * margin * s_min - blur_margin_px, 3.0)


def _collinear(board: Board, ids: NDArray) -> bool:
    """Whether all corners lie on one board row, column or diagonal line."""
    p = board.object_points[ids, :2]
    if len(p) < 3:
        return True
    d = p - p.mean(axis=0)
    s = np.linalg.svd(d, compute_uv=False)
    return bool(s[-1] <= 1e-9 * max(s[0], 1e-300))


def detect_charuco(
    image: NDArray,
    board: Board,
    *,
    method: str = "subpixel-edge",
    half_window: float | None = None,
    min_corners: int = MIN_CORNERS,
    support: str = "mask",
) -> CharucoDetection:
    """Find a ChArUco board's corners in one image and refine them.

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray, uint8, uint16 or float
        The photo (BGR order for colour).
    board : Board
        The ChArUco board (``Board.charuco``).
    method : {"subpixel-edge", "paper", "opencv"}
        calib's refiner (default), the paper's method, or OpenCV's corners
        as ``detectBoard`` returns them.
    half_window : float, optional
        Caps the refinement radius, pixels (on top of the marker-free radius).
    min_corners : int
        Fewest corners for the view to count.
    support : {"mask", "disc"}
        The refiner's support (:func:`refine_charuco`).

    Returns
    -------
    CharucoDetection
        ``found`` False with a reason for no markers, too few or collinear corners.
    """
    check_image(image)
    gray8 = as_gray_uint8(image)
    detector = cv2.aruco.CharucoDetector(charuco_board(board))
    ch_corners, ch_ids, m_corners, m_ids = detector.detectBoard(gray8)
    marker_ids = np.zeros(0, np.int32) if m_ids is None else np.asarray(m_ids).reshape(-1)
    markers = tuple(m_corners) if m_corners is not None else ()
    if ch_ids is None or len(ch_ids) == 0:
        ids = np.zeros(0, np.intp)
        coarse = np.zeros((0, 2))
    else:
        ids = np.asarray(ch_ids, dtype=np.intp).reshape(-1)
        coarse = np.asarray(ch_corners, dtype=np.float64).reshape(-1, 2)
        order = np.argsort(ids, kind="stable")
        ids, coarse = ids[order], coarse[order]
    n = len(ids)
    empty = CharucoDetection(False, ids, coarse.copy(), coarse, np.full(n, np.nan), np.full(n, "ok", dtype=object),
                             np.full(n, "", dtype=object), np.full(n, np.nan), marker_ids, markers, method)
    if len(marker_ids) == 0:
        empty.reason = f"no marker of {board.dictionary} found"
        return empty
    n_twice = len(marker_ids) - len(np.unique(marker_ids))
    if n_twice:
        empty.reason = f"{n_twice} marker ids found twice (two boards of the same markers in view?)"
        return empty
    if len(np.unique(ids)) != n:
        empty.reason = "duplicated corner ids (two boards of the same markers in view?)"
        return empty
    if n < min_corners:
        empty.reason = f"{len(marker_ids)} markers found but only {n} chessboard corners (at least {min_corners} needed)"
        return empty
    if _collinear(board, ids):
        empty.reason = f"the {n} chessboard corners found lie on one line"
        return empty
    if method == "opencv":
        return CharucoDetection(True, ids, coarse.copy(), coarse, np.full(n, np.nan),
                                np.full(n, "ok", dtype=object), np.full(n, "", dtype=object),
                                marker_free_radius(board, ids, coarse), marker_ids, markers, method)
    result = refine_charuco(image, board, ids, coarse, method=method, half_window=half_window,
                            marker_corners=markers, marker_ids=marker_ids, support=support)
    return CharucoDetection(True, ids, result.corners, coarse, result.sigma_px, result.status.copy(),
                            result.reason.copy(), result.radius, marker_ids, markers, method, details=result)


def board_marker_quads(board: Board) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Every marker of a ChArUco board: its id and its four corners in calib's board frame.

    Returns
    -------
    ids : (K,) intp ndarray
    quads : (K, 4, 2) float64 ndarray
        (u, v) in the board's unit, corner id 0 of the chessboard at the
        origin (:class:`calib.observations.Board`), in OpenCV's corner order.
    """
    cv = charuco_board(board)
    offset = board.object_points[0, :2] - np.asarray(cv.getChessboardCorners(), np.float64)[0, :2]
    quads = np.asarray(cv.getObjPoints(), np.float64)[:, :, :2] + offset
    return np.asarray(cv.getIds(), dtype=np.intp).reshape(-1), quads


def marker_quads(board: Board, ids: NDArray, corners: NDArray, marker_corners: tuple = (),
                 marker_ids: NDArray | None = None) -> tuple[list[NDArray], list[NDArray]]:
    """Image quadrilaterals of a ChArUco board's markers: detected, and predicted.

    The detected markers at their detected corners; the others at their
    board corners mapped by the homography fitted to the chessboard corners
    found (less exact under lens distortion).

    Parameters
    ----------
    board : Board
    ids : (M,) int array_like
        Chessboard-corner ids found.
    corners : (M, 2) array_like
        Their (x, y) pixels (coarse is enough).
    marker_corners : tuple of (1, 4, 2) arrays
        Detected markers' corners, as ``detectBoard`` returns them.
    marker_ids : (K,) int array_like, optional
        Their ids.

    Returns
    -------
    detected, predicted : lists of (4, 2) float64 ndarrays, (x, y) pixels
    """
    board_ids, quads = board_marker_quads(board)
    found = dict(zip(np.asarray(marker_ids if marker_ids is not None else [], dtype=int).reshape(-1).tolist(),
                     [np.asarray(c, np.float64).reshape(4, 2) for c in marker_corners]))
    ids = np.asarray(ids, dtype=np.intp).reshape(-1)
    q = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    H = cv2.findHomography(board.object_points[ids, :2], q, 0)[0] if len(ids) >= 4 else None
    detected = [found[m] for m in board_ids.tolist() if m in found]
    missing = quads[[m not in found for m in board_ids.tolist()]]
    predicted = list(cv2.perspectiveTransform(missing.reshape(1, -1, 2), H)[0].reshape(-1, 4, 2)) \
        if H is not None and len(missing) else []
    return detected, predicted


def fit_support(shape: tuple[int, int], board: Board, ids: NDArray, coarse: NDArray, marker_corners: tuple,
                marker_ids: NDArray | None, blur_sigma: float) -> NDArray[np.bool_]:
    """The pixels the second fit of :func:`refine_charuco` may use: its marker mask.

    The detected markers and those the board places (:func:`marker_quads`),
    kept clear by :func:`marker_clearance` of `blur_sigma` (the first fit's
    median blur, pixels), each corner's marker-free disc kept
    (:func:`marker_mask`).

    Returns
    -------
    (H, W) bool ndarray
        True where the two-edge model holds.
    """
    detected, predicted = marker_quads(board, ids, coarse, marker_corners, marker_ids)
    clearance = marker_clearance(blur_sigma)
    return marker_mask(shape, detected, predicted=predicted, clearance_px=clearance,
                       discs=(coarse, marker_free_radius(board, ids, coarse, blur_margin_px=clearance)))


def marker_mask(shape: tuple[int, int], quads, *, clearance_px: float = 3.0, predicted=(),
                predicted_extra_px: float = 2.0, discs: tuple[NDArray, NDArray] | None = None) -> NDArray[np.bool_]:
    """Pixels of a ChArUco image that no marker reaches: True where the two-edge model holds.

    A pixel is kept when its centre is more than `clearance_px` from every
    pixel of a marker quadrilateral, filled with its boundary rounded to the
    nearest pixel (the blur of a marker's
    border reaches about 3 sigma + 1/2 px), and `predicted_extra_px` more
    from the `predicted` ones (:func:`marker_quads`).  Pixels in `discs`
    are kept in any case: the marker-free disc of each corner
    (:func:`marker_free_radius` less the clearance, at least 3 px), so that a
    corner whose markers come closer than the clearance keeps a few pixels.

    Parameters
    ----------
    shape : (H, W)
        Image size, pixels.
    quads : sequence of (4, 2) array_like
        Marker corners, (x, y) pixels, integer values at pixel centres.
    clearance_px, predicted_extra_px : float
        Pixels.
    predicted : sequence of (4, 2) array_like
        Markers placed less exactly.
    discs : ((M, 2), (M,)) array_likes, optional
        Centres (x, y) and radii of discs always kept, pixels.

    Returns
    -------
    (H, W) bool ndarray
    """
    h, w = shape
    keep = np.ones((h, w), dtype=bool)
    for group, extra in ((quads, 0.0), (predicted, predicted_extra_px)):
        layer = np.zeros((h, w), np.uint8)
        for quad in group:
            quad = np.asarray(quad, np.float64).reshape(4, 2)
            if np.isfinite(quad).all() and np.abs(quad).max() < 4 * (h + w):
                cv2.fillConvexPoly(layer, np.rint(quad * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
        if layer.any():
            dist = cv2.distanceTransform(1 - layer, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            keep &= dist > clearance_px + extra
    if discs is not None:
        centres = np.asarray(discs[0], np.float64).reshape(-1, 2)
        radii = np.broadcast_to(np.asarray(discs[1], np.float64), (len(centres),))
        layer = np.zeros((h, w), np.uint8)
        for (x, y), r in zip(centres, radii):
            if np.isfinite([x, y, r]).all() and abs(x) < 4 * (h + w) and abs(y) < 4 * (h + w):
                cv2.circle(layer, (int(round(x * 16)), int(round(y * 16))), int(r * 16), 1, -1, cv2.LINE_8, 4)
        keep |= layer.astype(bool)
    return keep


def square_radius(board: Board, ids: NDArray, corners: NDArray) -> NDArray[np.float64]:
    """Half the square size at each corner, pixels (the chessboard window, markers masked).

    As :func:`marker_free_radius`, for a board-frame disc of half a square,
    at least 3 px.
    """
    free = np.sqrt(2.0) * 0.5 * (board.square_size - float(board.marker_size or 0.0))
    scale = (marker_free_radius(board, ids, corners, blur_margin_px=0.0) / free if free > 0
             else np.full(len(np.atleast_1d(ids)), np.nan))
    return np.maximum(0.5 * board.square_size * scale, 3.0)


_CLEARANCE_SIGMAS = 3.0
"""Marker clearance in blur sigmas (plus half a pixel for the pixel area and
one for the pixel-centre rounding of the marker's fill)."""


_MAX_RESIDUAL_GROWTH = 1.5
"""Largest ratio of the second fit's residual RMS to the first's that
:func:`refine_charuco` takes: on the 749 corners of the real ChArUco photos
the ratio is at most 1.22 (99 % below 1.08); an occluder 18 px from a corner,
inside its half-square window, makes it 2.8-3.8."""


def marker_clearance(blur_sigma: float) -> float:
    """Pixels kept clear of the markers for a Gaussian blur of `blur_sigma` pixels: 1.5 + 3 sigma."""
    return 1.5 + _CLEARANCE_SIGMAS * float(blur_sigma)


def _edge_curvature(board: Board, ids: NDArray, first: RefineResult, ok: NDArray) -> tuple[NDArray, NDArray]:
    """Curvature of each corner's two edges from the board's grid lines, and the larger of the two, 1/pixels.

    The grid rows and columns through the corners placed by `first` (``ok``),
    the board's other corners at their places under the homography of those
    (left out of the fits), as :func:`calib.refine.curvature.grid_line_curvature`.
    """
    from calib.refine.curvature import curvature_per_edge, grid_line_curvature

    n = len(ids)
    if ok.sum() < 4 or first.junction is None:
        return np.zeros((n, 2)), np.zeros(n)
    H = cv2.findHomography(board.object_points[ids[ok], :2], first.corners[ok], 0)[0]
    if H is None:
        return np.zeros((n, 2)), np.zeros(n)
    full = cv2.perspectiveTransform(board.object_points[None, :, :2].astype(np.float64), H)[0]
    full[ids[ok]] = first.corners[ok]
    valid = np.zeros(board.n_points, dtype=bool)
    valid[ids[ok]] = True
    kg, ng = grid_line_curvature(full, board.pattern, valid, partial_board=True)
    kappa = curvature_per_edge(kg[ids], ng[ids], first.junction.theta)
    kappa = np.where(ok[:, None] & np.isfinite(kappa), kappa, 0.0)
    return kappa, np.abs(kappa).max(axis=1)


CHARUCO_GRADIENT_PRIOR = 0.1
"""Prior standard deviation of each corner's illumination gradients about the
board's plane of gradients (:func:`illumination_field`) in the last ChArUco
fit, in units of :data:`calib.refine.junction.ILLUMINATION_SLOPE`: 1e-4 of
the grey level per pixel, 0.2 % over half a square of 22 px.

Why: light fall-off, vignetting (a quadratic gain, whose gradient is a
plane) and a screen's or print's unevenness vary over the board, not over a
square, so a corner's gradients differ from the plane fitted through all the
corners' by little; a corner's own fit cannot pin them where the markers
mask the white squares' plateau, and there a free gradient trades against the
corner position (``charuco-frontal``: 0.0070 px with the default prior about
0, 0.0062 px here, 3 seeds).  Measured: the plateau-pinned gradients of real
chessboard photos scatter about their view's plane by 0.05-0.07 %/px, fit
noise and model error included (``notes/s3/s11c-notes.md``); a rendered gain
of 0.6-1.23 over the board moves the noise-free corner error by at most
+0.00006 px from the second fit alone's (0.0019 px), and 0.3 instead of 0.1
changes the real photos' hold-out ratio by 0.002."""

FIELD_MIN_CORNERS = 12
"""Fewest corners of the second fit for :func:`illumination_field`."""


def illumination_field(params: NDArray, radius: NDArray, good: NDArray) -> NDArray | None:
    """The board's illumination gradients at every corner, from all corners' fits.

    Each fit's relative gradients (``Bx / A``, ``By / A`` of the level,
    ``Dx / C``, ``Dy / C`` of the contrast, per pixel: divided by the window
    radius) are noisy where the markers leave little plateau, but the
    illumination is smooth over the board: a plane in the image position
    (the gradient of a quadratic gain: a linear light fall-off plus
    vignetting), fitted by least squares to the `good` corners, gives each
    corner's gradients from all of them.  (A quadratic field of the gradients
    fitted to one view's 35 corners is noisier: 0.00636 against 0.00622 px on
    ``charuco-frontal``, 3 seeds.)

    Parameters
    ----------
    params : (N, 11) ndarray
        The corners' junction parameters
        (:class:`calib.refine.junction.JunctionFit` ``params``; the corner
        (x, y) in pixels first).
    radius : (N,) ndarray
        Their window radii, pixels.
    good : (N,) bool ndarray
        The fits to use (the others get the plane at their position).

    Returns
    -------
    (N, 4) ndarray or None
        ``Bx, By, Dx, Dy`` at every corner, grey levels over its radius
        (:data:`calib.refine.junction.P_GRADIENTS`); None below
        :data:`FIELD_MIN_CORNERS` good fits.
    """
    if np.count_nonzero(good) < FIELD_MIN_CORNERS:
        return None
    p = np.asarray(params, dtype=np.float64)
    level = np.stack([p[:, 5], p[:, 5], p[:, 8], p[:, 8]], axis=1)
    rel = p[:, [6, 7, 9, 10]] / (level * radius[:, None])
    xy = p[:, 0:2]
    lo, span = xy[good].min(axis=0), np.maximum(np.ptp(xy[good], axis=0), 1.0)
    x, y = ((xy - lo) / span).T
    basis = np.stack([np.ones_like(x), x, y], axis=1)
    coef = np.linalg.lstsq(basis[good], rel[good], rcond=None)[0]
    return (basis @ coef) * level * radius[:, None]


def refine_charuco(image: NDArray, board: Board, ids: NDArray, coarse: NDArray, *, method: str = "subpixel-edge",
                   half_window: float | None = None, marker_corners: tuple = (),
                   marker_ids: NDArray | None = None, support: str = "mask") -> RefineResult:
    """Refine ChArUco corners in the support the markers leave.

    First every corner is refined in its marker-free disc
    (:func:`marker_free_radius`).  With ``support="mask"`` (the default, for
    ``method="subpixel-edge"``) the junction model is then fitted again from
    there in a window of half a square (:func:`square_radius`, the window of
    a chessboard corner) with the marker pixels masked out
    and the edges' curvature from the board's grid lines (the window shrinks
    where they bend, as for a chessboard), with the marker pixels masked out
    (:func:`marker_mask`, clearance 1.5 px + 3 sigma of the first fit's
    blur, :func:`marker_clearance`; a disc of at least 3 px is kept): the
    edges' whole length up to half a square and the squares' marker-free
    margins.  A corner whose second fit fails its checks, moves more than
    half the first radius, or leaves a residual RMS more than
    :data:`_MAX_RESIDUAL_GROWTH` times the first's (something the model does
    not hold in the larger window, e.g. an occluder) keeps the first.  When
    at least :data:`FIELD_MIN_CORNERS` second fits pass, the illumination
    gradients of all of them give a plane over the image
    (:func:`illumination_field`), and every corner is fitted once more (one
    pass, from its second fit) with its gradients held near that plane
    (:data:`CHARUCO_GRADIENT_PRIOR`); the same checks then choose between
    that fit and the first.

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray
    board : Board
        A ChArUco board (only its geometry is used).
    ids : (M,) int array_like
        The corners' ids.
    coarse : (M, 2) array_like
        Their coarse (x, y) pixels.
    method : {"subpixel-edge", "paper"}
    half_window : float, optional
        Caps the window radius, pixels.
    marker_corners, marker_ids
        The detected markers (``detectBoard``'s), for the mask.
    support : {"mask", "disc"}
        The marker mask and half-square window, or the marker-free disc alone.

    Returns
    -------
    RefineResult
        In the order of `ids`; NaN rows with a status for corners not refined.
    """
    from calib._image import as_gray_float
    from calib.refine import refine_corners
    from calib.refine.corners import _FIT_SAGITTA, _MAX_SAGITTA, _junction_checks
    from calib.refine.junction import P_GRADIENTS, fit_junctions

    if support not in ("mask", "disc"):
        raise ValueError(f"support must be 'mask' or 'disc'; got {support!r}")
    coarse = np.asarray(coarse, dtype=np.float64).reshape(-1, 2)
    radius = marker_free_radius(board, ids, coarse)
    if half_window is not None:
        radius = np.minimum(radius, float(half_window))
    first = refine_corners(image, coarse, method=method, half_window=radius)  # type: ignore[arg-type]
    if support == "disc" or method != "subpixel-edge" or first.junction is None or len(ids) == 0:
        return first
    ok = first.status == "ok"
    if not ok.any():
        return first
    sel = np.flatnonzero(ok)
    kappa, bend = _edge_curvature(board, np.asarray(ids, dtype=np.intp).reshape(-1), first, ok)
    big = square_radius(board, ids, coarse)
    if half_window is not None:
        big = np.minimum(big, float(half_window))
    # as for a chessboard: the window shrinks where the grid lines bend more than the model's parabola is trusted
    big = np.maximum(np.minimum(big, np.sqrt(_FIT_SAGITTA / np.maximum(bend, 1e-12))), first.radius)
    limit = _MAX_SAGITTA / big[:, None] ** 2
    kappa = np.clip(kappa, -limit, limit)
    gray = as_gray_float(image).astype(np.float64, copy=True)
    blur = float(np.median(first.junction.sigma_blur[ok]))
    gray[~fit_support(gray.shape, board, ids, coarse, marker_corners, marker_ids, blur)] = np.nan
    start = first.junction.params[sel].copy()
    start[:, P_GRADIENTS] *= (big[sel] / first.radius[sel])[:, None]  # gradients are per window radius
    fit = fit_junctions(gray, start[:, 0:2], start[:, 2:4], first.junction.sigma_blur[sel], big[sel], n_passes=2,
                        kappa=kappa[sel], start=start, noise=first.junction.residual_rms[sel])

    def checks(fit):
        good, _ = _junction_checks(fit, coarse[sel], big[sel])
        good &= np.linalg.norm(fit.corners - first.corners[sel], axis=1) <= 0.5 * first.radius[sel]
        # something the two-edge model does not hold (an occluder, a marker placed wrong) in the larger window
        return good & (fit.residual_rms <= _MAX_RESIDUAL_GROWTH * first.residual_rms[sel])

    good = checks(fit)
    again = np.where(good[:, None], fit.params, start)  # the failed second fits from the first again
    mean = illumination_field(again, big[sel], good)
    if mean is not None:
        # once more, the gradients held near the board's plane of gradients
        fit = fit_junctions(gray, again[:, 0:2], again[:, 2:4], np.exp(again[:, 4]), big[sel], n_passes=1,
                            kappa=kappa[sel], start=again, noise=np.where(good, fit.residual_rms,
                                                                          first.junction.residual_rms[sel]),
                            gradient_prior_scale=np.full(len(sel), CHARUCO_GRADIENT_PRIOR), gradient_prior_mean=mean)
        good = checks(fit)
    take = sel[good]
    result = first
    result.corners[take] = fit.corners[good]
    result.covariance[take] = fit.covariance[good]
    result.sigma_px[take] = np.sqrt(0.5 * (fit.covariance[good, 0, 0] + fit.covariance[good, 1, 1]))
    result.residual_rms[take] = fit.residual_rms[good]
    result.radius[take] = big[sel][good]
    return result


_PROBE_DICTIONARIES = ("DICT_4X4_1000", "DICT_5X5_1000", "DICT_6X6_1000", "DICT_7X7_1000", "DICT_ARUCO_ORIGINAL",
                       "DICT_APRILTAG_36h11")
"""The dictionaries :func:`markers_in_image` looks for: each ``_1000`` one holds
the markers of its smaller namesakes (``DICT_4X4_50`` are the first 50 of
``DICT_4X4_1000``)."""


def markers_in_image(gray: NDArray, *, min_markers: int = 4) -> tuple[str, int] | None:
    """Which ArUco dictionary's markers an image shows, if any: is this a marker board?

    Parameters
    ----------
    gray : (H, W) uint8 ndarray
        The image (downscaled is enough: markers of 20 px or more are found).
    min_markers : int
        Fewest markers of one dictionary that count.

    Returns
    -------
    (dictionary, count) or None
        The first of :data:`_PROBE_DICTIONARIES` with at least `min_markers`
        markers found, and how many; None when none has.
    """
    for name in _PROBE_DICTIONARIES:
        detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)))
        _, ids, _ = detector.detectMarkers(gray)
        if ids is not None and len(ids) >= min_markers:
            return name, len(ids)
    return None


def suggest_charuco(images: list[NDArray], board: Board) -> list[str]:
    """What to try when a ChArUco board's markers are not found: other layouts and dictionaries.

    Tries the other ``legacy_pattern`` on each image, then every OpenCV
    dictionary of the board's marker count.

    Returns
    -------
    list of str
        Suggestions in the ``board.yaml`` form, e.g. ``"legacy_pattern: true"``
        or ``"dictionary: DICT_5X5_100"``; empty when nothing helps.
    """
    import dataclasses

    from calib.config import ARUCO_DICTIONARIES

    hints: list[str] = []
    other = dataclasses.replace(board, legacy_pattern=not board.legacy_pattern)
    best = max((len(detect_charuco(im, board, method="opencv").ids) for im in images), default=0)
    if max((len(detect_charuco(im, other, method="opencv").ids) for im in images), default=0) > best:
        hints.append(f"legacy_pattern: {'true' if other.legacy_pattern else 'false'}")
    for name, size in ARUCO_DICTIONARIES.items():
        if name == board.dictionary or size < board.first_marker_id + board.n_markers:
            continue
        cand = dataclasses.replace(board, dictionary=name)
        if any(len(detect_charuco(im, cand, method="opencv").marker_ids) >= 4 for im in images):
            hints.append(f"dictionary: {name}")
    return hints
