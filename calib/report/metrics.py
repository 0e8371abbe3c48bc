"""The report's numbers: pure functions on corner arrays.

Everything here takes numpy arrays and returns numbers; nothing reads or
writes files.  The quantities, and their units:

- **RMS reprojection error** (OpenCV's definition), per view and overall:
  ``sqrt(sum |q_obs - q_proj|^2 / n_corners)``, in pixels
  (:func:`rms_px`, :func:`view_rms_px`).
- **Hold-out (leave-one-out) error** of a view: the intrinsics are solved
  from the *other* views, the held-out view's pose is then fitted to its own
  corners with those intrinsics fixed, and its RMS reprojection error is
  taken, in pixels (:func:`holdout_view`).  Unlike the calibration RMS it
  does not shrink when the model over-fits the detector's errors.
- **Corner-distance variance**, eq. (11) of the paper,
  ``sigma = sum_i (L_i - L')^2 / N`` over the N pairs of adjacent corners,
  ``L'`` their mean distance (:func:`corner_distance_variance`).  In the image
  (the paper's form) its unit is px^2 -- the paper writes "pixel" -- and it
  is only meaningful on near-frontal, undistorted views, where all the
  distances are equal; in the board plane (:func:`corners_to_board`) its
  unit is the board's unit squared (e.g. mm^2), and it holds for any view.

Coordinates are (x, y) pixels, integer values pixel centres (OpenCV's
convention, see ``docs/conventions.md``); board points are in the unit of the
square size; poses are ``rt_cam_board`` (``p_cam = R @ p_board + t``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.calibrate.residuals import rms_px, view_rms_px
from calib.observations import Board, Observations

__all__ = [
    "DistanceVariance",
    "adjacent_distances",
    "adjacent_pairs",
    "corner_distance_variance",
    "corners_to_board",
    "corners_to_board_homography",
    "holdout_view",
    "pooled_distance_variance",
    "rms_px",
    "view_rms_px",
    "view_tilt_deg",
]


def _check_points(points, name: str = "corners") -> NDArray[np.float64]:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim == 3 and points.shape[1] == 1:
        points = points.reshape(-1, points.shape[2])
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2) or (N, 1, 2); got {np.shape(points)}")
    return points


def _check_pattern(pattern_size, n: int) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in pattern_size)
    except (TypeError, ValueError):
        raise ValueError(f"pattern_size must be two integers (cols, rows); got {pattern_size!r}") from None
    if cols < 1 or rows < 1 or cols * rows < 2:
        raise ValueError(f"pattern_size must be two positive integers with at least 2 corners; got {pattern_size!r}")
    if cols * rows != n:
        raise ValueError(f"pattern_size {cols}x{rows} needs {cols * rows} corners; got {n}")
    return cols, rows


def adjacent_pairs(pattern_size: tuple[int, int]) -> NDArray[np.intp]:
    """Index pairs of adjacent corners along the rows and the columns of the grid.

    Parameters
    ----------
    pattern_size : (int, int)
        Inner corners per row (cols) and per column (rows); corners are in
        OpenCV's row-major order.

    Returns
    -------
    (P, 2) intp ndarray
        First the ``rows * (cols - 1)`` pairs along rows, then the
        ``cols * (rows - 1)`` pairs along columns.

    Examples
    --------
    >>> adjacent_pairs((3, 2)).tolist()
    [[0, 1], [1, 2], [3, 4], [4, 5], [0, 3], [1, 4], [2, 5]]
    """
    cols, rows = (int(v) for v in pattern_size)
    index = np.arange(cols * rows).reshape(rows, cols)
    along_rows = np.stack([index[:, :-1].ravel(), index[:, 1:].ravel()], axis=1)
    along_cols = np.stack([index[:-1, :].ravel(), index[1:, :].ravel()], axis=1)
    return np.concatenate([along_rows, along_cols]).astype(np.intp)


def adjacent_distances(points: NDArray, pattern_size: tuple[int, int]) -> NDArray[np.float64]:
    """Distances between adjacent corners (the paper's ``L_i``), NaN where a corner is missing.

    Parameters
    ----------
    points : (N, 2) array_like
        Corners in OpenCV's grid order: (x, y) pixels, or board-plane
        coordinates in the board's unit; NaN rows for missing corners.
    pattern_size : (int, int)
        (cols, rows), ``cols * rows == N``.

    Returns
    -------
    (P,) float64 ndarray
        In the unit of `points`, in the order of :func:`adjacent_pairs`.
    """
    points = _check_points(points)
    pairs = adjacent_pairs(_check_pattern(pattern_size, len(points)))
    return np.linalg.norm(points[pairs[:, 1]] - points[pairs[:, 0]], axis=1)


@dataclass(frozen=True)
class DistanceVariance:
    """Eq. (11) of one view.

    Attributes
    ----------
    variance : float
        ``sum (L_i - L')^2 / N``, in the unit of the points squared (px^2 in
        the image, e.g. mm^2 in the board plane); NaN with fewer than 2 pairs.
    mean : float
        ``L'``, the mean adjacent-corner distance, in the unit of the points.
    n_pairs : int
        N, the pairs with both corners located.
    sum_sq : float
        ``sum (L_i - L')^2``, for pooling views (:func:`pooled_distance_variance`).
    """

    variance: float
    mean: float
    n_pairs: int
    sum_sq: float


def corner_distance_variance(points: NDArray, pattern_size: tuple[int, int]) -> DistanceVariance:
    """Corner-distance variance of one view, eq. (11) of the paper.

    Parameters
    ----------
    points : (N, 2) array_like
        Corners in OpenCV's grid order (NaN rows for missing ones): (x, y)
        pixels for the paper's form, or board-plane coordinates
        (:func:`corners_to_board`) for the form that holds for any view.
    pattern_size : (int, int)
        (cols, rows).

    Returns
    -------
    DistanceVariance

    Notes
    -----
    Eq. (11): ``sigma = sum_{i=1}^{N} (L_i - L')^2 / N``, where ``L_i`` is the
    distance of the i-th pair of adjacent corners, ``L'`` the mean of the
    ``L_i`` and N the number of pairs.  The paper takes 10 pairs of one
    fronto-parallel photo and calls the unit "pixel"; it is pixels squared
    (a variance).  calib takes every pair of horizontally or vertically
    adjacent inner corners (:func:`adjacent_pairs`), so a 9x6 board gives 93
    pairs.  The paper's premise is that the printed board is exact, so every
    ``L_i`` would be equal without detection error; in the image this holds
    only for a fronto-parallel view without lens distortion -- perspective
    and distortion add their own spread, the same for every detector on the
    same image.  Mapped to the board plane the premise holds for any view,
    and the spread left is the detection error (plus any lens-model error).
    For independent corner errors of per-axis sigma s, each ``L_i`` has a
    variance of about ``2 s^2`` (in the unit of the points).

    Examples
    --------
    A 3x2 grid of unit squares with the middle-top corner moved 0.1 to the
    right: the row distances are 1.1, 0.9, 1, 1 and the column ones 1,
    sqrt(1.01), 1; their mean is 1.00071 and eq. (11) gives 0.002860.

    >>> q = np.array([[0, 0], [1.1, 0], [2, 0], [0, 1], [1, 1], [2, 1]])
    >>> r = corner_distance_variance(q, (3, 2))
    >>> print(f"{r.variance:.6f} {r.mean:.5f} {r.n_pairs}")
    0.002860 1.00071 7
    """
    lengths = adjacent_distances(points, pattern_size)
    lengths = lengths[np.isfinite(lengths)]
    n = int(lengths.size)
    if n < 2:
        return DistanceVariance(float("nan"), float(lengths.mean()) if n else float("nan"), n, float("nan"))
    mean = float(lengths.mean())
    sum_sq = float(np.sum((lengths - mean) ** 2))
    return DistanceVariance(sum_sq / n, mean, n, sum_sq)


def pooled_distance_variance(per_view: list[DistanceVariance]) -> float:
    """Eq. (11) pooled over views, each about its own mean distance.

    Parameters
    ----------
    per_view : list of DistanceVariance
        From :func:`corner_distance_variance`; views with fewer than 2
        pairs are skipped.

    Returns
    -------
    float
        ``sum_views sum_i (L_i - L'_view)^2 / sum_views N_view``, in the unit
        of the points squared; NaN if no view counts.  Each view keeps its
        own mean because the image distances differ from view to view
        (distance to the board), so a single mean would measure the poses,
        not the corners.

    Examples
    --------
    >>> a = DistanceVariance(0.01, 30.0, 10, 0.1)
    >>> b = DistanceVariance(0.04, 20.0, 30, 1.2)
    >>> print(round(pooled_distance_variance([a, b]), 6))
    0.0325
    """
    good = [v for v in per_view if v.n_pairs >= 2 and np.isfinite(v.sum_sq)]
    n = sum(v.n_pairs for v in good)
    if n == 0:
        return float("nan")
    return float(sum(v.sum_sq for v in good) / n)


def corners_to_board(rays: NDArray, rvec: NDArray, tvec: NDArray) -> NDArray[np.float64]:
    """Intersect camera rays with the board plane of a view.

    Parameters
    ----------
    rays : (N, 3) array_like
        Camera-frame directions of the corners, e.g. the undistorted
        corners ``(x, y, 1)`` (:meth:`calib.calibrate.CalibrationResult.unproject`).
    rvec, tvec : (3,) array_like
        ``rt_cam_board`` of the view, tvec in the board's unit.

    Returns
    -------
    (N, 2) float64 ndarray
        (x, y) in the board frame, in the board's unit; NaN for rays that are
        NaN or do not meet the plane in front of the camera.

    Notes
    -----
    The plane is ``n . p_cam = n . t`` with ``n = R[:, 2]`` (the board's z
    axis in the camera frame); the ray ``s v`` meets it at
    ``s = (n . t) / (n . v)``, and ``p_board = R^T (s v - t)``.

    Examples
    --------
    A board 1000 units in front of the camera, facing it: the ray through
    (0.1, -0.05, 1) meets it at (100, -50).

    >>> corners_to_board([[0.1, -0.05, 1.0]], [0, 0, 0], [0, 0, 1000.0]).round(6).tolist()
    [[100.0, -50.0]]
    """
    v = np.asarray(rays, dtype=np.float64).reshape(-1, 3)
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    t = np.asarray(tvec, dtype=np.float64).reshape(3)
    n = R[:, 2]
    denom = v @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.asarray(float(n @ t) / denom, dtype=np.float64)
    s = np.where(np.isfinite(scale) & (scale > 0), scale, np.nan)
    p_board = (s[:, None] * v - t) @ R
    return p_board[:, :2]


def corners_to_board_homography(xy_normalized: NDArray, object_points: NDArray) -> NDArray[np.float64]:
    """Map undistorted corners to the board plane with a fitted homography.

    The alternative to :func:`corners_to_board` when a view has no pose: the
    least-squares homography from the view's undistorted (normalised) corners
    to the board points, applied to those corners.

    Parameters
    ----------
    xy_normalized : (N, 2) array_like
        Undistorted corners, normalised image coordinates (ray x/z, y/z);
        NaN rows for missing corners.
    object_points : (N, 2) or (N, 3) array_like
        The board points (z = 0 is dropped), in the board's unit.

    Returns
    -------
    (N, 2) float64 ndarray
        Board-plane points, NaN for missing corners (all NaN with fewer than
        4 corners).

    Notes
    -----
    A homography has 8 degrees of freedom against a pose's 6, so it absorbs
    a little more of the corner error; the variance it gives is slightly
    smaller than the pose mapping's.
    """
    xy = _check_points(xy_normalized, "xy_normalized")
    obj = np.asarray(object_points, dtype=np.float64)[:, :2]
    ok = np.isfinite(xy).all(axis=1)
    out = np.full_like(xy, np.nan)
    if ok.sum() < 4:
        return out
    H, _ = cv2.findHomography(xy[ok], obj[ok], 0)
    if H is None:
        return out
    out[ok] = cv2.perspectiveTransform(xy[ok].reshape(-1, 1, 2), H).reshape(-1, 2)
    return out


def view_tilt_deg(rvec: NDArray) -> float:
    """Angle between the board's normal and the camera's optical axis, in degrees.

    0 for a fronto-parallel board (where the image form of eq. (11) is
    meaningful, apart from lens distortion).

    Examples
    --------
    >>> print(round(view_tilt_deg([0.0, np.radians(30.0), 0.0]), 6))
    30.0
    """
    rvec = np.asarray(rvec, dtype=np.float64).reshape(3)
    if not np.isfinite(rvec).all():
        return float("nan")
    R, _ = cv2.Rodrigues(rvec.reshape(3, 1))
    return float(np.degrees(np.arccos(np.clip(abs(R[2, 2]), 0.0, 1.0))))


@dataclass(frozen=True)
class Holdout:
    """The hold-out error of one view.

    Attributes
    ----------
    rms_px : float
        RMS reprojection error of the held-out view's located corners, in
        pixels; NaN if the others could not be calibrated or the pose failed.
    residuals_px : (N, 2) float64 ndarray
        ``q_obs - q_proj`` per corner under the held-out fit, NaN where
        missing.
    reason : str
        Why `rms_px` is NaN ("" otherwise).
    """

    rms_px: float
    residuals_px: NDArray[np.float64]
    reason: str = ""


def holdout_view(
    image_points: NDArray,
    board: Board,
    image_size: tuple[int, int],
    i_view: int,
    *,
    config=None,
    sigma_px: NDArray | None = None,
    train_mask: NDArray | None = None,
    guess=None,
) -> Holdout:
    """Leave-one-out hold-out reprojection error of one view.

    Parameters
    ----------
    image_points : (V, N, 2) array_like
        Every view's corners, (x, y) pixels, NaN rows for missing ones.
    board : Board
        The board the views saw (its points in the board's unit).
    image_size : (int, int)
        (width, height), pixels.
    i_view : int
        The view held out.
    config : CalibrationConfig, optional
        How to calibrate -- the run's own settings, so that every method is
        calibrated the same way (outlier rejection included).
    sigma_px : (V, N) array_like, optional
        Per-corner uncertainties passed on to :func:`calib.calibrate.calibrate`.
    train_mask : (V, N) bool array_like, optional
        The corners the other views may train with (others count as
        missing; a view left with none is dropped) -- e.g. the inliers of the
        used views of the full calibration.  Default: every located corner.
    guess : Lens, optional
        The full calibration, to start the solver from
        (:func:`calib.calibrate.calibrate`'s `guess`): the same intrinsics in
        about half the time.

    Returns
    -------
    Holdout

    Notes
    -----
    The intrinsics come from :func:`calib.calibrate.calibrate` on the other
    views (those of `train_mask`); the held-out view's pose is then fitted to its own corners
    with those intrinsics fixed (:meth:`calib.calibrate.Lens.fit_pose`), and the RMS of its
    reprojection residuals over all its located corners is the hold-out
    error.  No corner of the held-out view is rejected: a detector's outlier
    counts against it.  With ``board_geometry: columns_rows`` the pose is
    fitted to the board fitted on the training views: nothing of the
    held-out view enters the board.
    """
    from calib.calibrate import calibrate
    from calib.errors import CalibrationError

    image_points = np.asarray(image_points, dtype=np.float64)
    n_views, n_corners = image_points.shape[:2]
    nan = np.full((n_corners, 2), np.nan)
    train = image_points.copy()
    if train_mask is not None:
        train[~np.asarray(train_mask, dtype=bool)] = np.nan
    keep = np.isfinite(train).all(axis=-1).any(axis=-1)
    keep[i_view] = False
    train = train[keep]
    sigma = None if sigma_px is None else np.asarray(sigma_px, dtype=np.float64)[keep]
    object_points = board.object_points
    try:
        observations = Observations.from_arrays(board, train, sigma_px=sigma, image_size=image_size)
        fit = calibrate(observations, config=config, uncertainty=False, guess=guess)
        lens = fit.lens
        object_points = fit.object_points(object_points)  # a fitted board: the training views' (board_geometry)
    except (CalibrationError, cv2.error, np.linalg.LinAlgError, ValueError, ArithmeticError, RuntimeError) as exc:
        # one view's hold-out must not stop the others: it becomes NaN with the reason
        return Holdout(float("nan"), nan, f"calibration without this view failed: {type(exc).__name__}: {exc}")
    q = image_points[i_view]
    try:
        pose = lens.fit_pose(object_points, q)
    except (cv2.error, np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
        return Holdout(float("nan"), nan, f"pose fit failed: {type(exc).__name__}: {exc}")
    if pose is None:
        return Holdout(float("nan"), nan, "pose fit failed")
    residuals = q - lens.project_board(object_points, *pose)
    return Holdout(rms_px(residuals), residuals)
