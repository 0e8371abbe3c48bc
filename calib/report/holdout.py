"""Leave-one-view-out hold-out fits by Gauss-Newton from the full calibration (OpenCV backend).

The report's hold-out error of a view is its reprojection error under the
intrinsics fitted to the other views (:func:`calib.report.metrics.holdout_view`
re-solves with ``cv2.calibrateCamera`` once per view).  Here every such fit
starts from the full calibration instead, which is already the optimum of all
views: removing one view moves the solution by a small step, which
Gauss-Newton on the reduced (Schur-complement) normal equations finds in a few
iterations.  The full solution's per-view linearisation is shared by every
left-out view, so the first iteration of each fit costs one small solve; the
later ones re-linearise the other views at the moved solution.  The pose of each
other view is updated with the intrinsics; the left-out view's pose is then
fitted with the new intrinsics fixed, exactly as in the re-solve.

The result is the same optimum as the re-solve: the iterations stop when a
step moves the training corners' projections by less than `tol_px` RMS.  A fit
that does not get there, or whose normal equations are singular or
ill-conditioned (:data:`MAX_CONDITION`), is returned as None so that the caller
re-solves it the old way.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.calibrate.lens import Lens
from calib.calibrate.outliers import MIN_CORNERS_PER_VIEW
from calib.calibrate.opencv_backend import free_parameter_map, project_with_jacobian
from calib.calibrate.residuals import rms_px

__all__ = ["MAX_CONDITION", "MAX_ITERATIONS", "TOL_PX", "gauss_newton_holdouts"]

TOL_PX = 1e-7
"""Stop when a step moves the training corners' projections by less than this RMS, pixels."""

MAX_ITERATIONS = 30
"""Gauss-Newton iterations per left-out view before it is handed back (None) for a re-solve."""

MAX_CONDITION = 1e8
"""A fit whose reduced normal matrix, scaled to a unit diagonal, has a larger condition number is handed back.

Such a fit has a valley of nearly equal solutions (an 8-coefficient rational model on a few
views: 1e11 to 1e12, where the real sets' 5-coefficient fits give 1e2 to 2e3), in which
Gauss-Newton and OpenCV's Levenberg-Marquardt stop at different places."""


@dataclass
class _Linearised:
    """One view's share of the reduced normal equations at a solution.

    ``S = A - B C^-1 B^T`` and ``g = g_p - B C^-1 g_x`` with ``A = Jp^T Jp``,
    ``B = Jp^T Jx``, ``C = Jx^T Jx``, ``g_p = Jp^T r``, ``g_x = Jx^T r``
    (``Jp`` over the free intrinsics, ``Jx`` over the view's 6 pose
    parameters, ``r`` = observed - projected, pixels).
    """

    S: NDArray[np.float64]
    g: NDArray[np.float64]
    B: NDArray[np.float64]
    C_inv: NDArray[np.float64]
    g_x: NDArray[np.float64]


def _camera_matrix(p: NDArray) -> NDArray[np.float64]:
    """K from the intrinsics ``fx, fy, cx, cy, ...`` (OpenCV's order), pixels."""
    return np.array([[p[0], 0.0, p[2]], [0.0, p[1], p[3]], [0.0, 0.0, 1.0]])


def _linearise(model: str, obj: NDArray, q_obs: NDArray, rvec: NDArray, tvec: NDArray, p: NDArray,
               M: NDArray) -> _Linearised:
    q, j_int, j_pose = project_with_jacobian(model, obj, rvec, tvec, _camera_matrix(p), p[4:])
    r = (q_obs - q).ravel()
    jp = j_int @ M
    B = jp.T @ j_pose
    C_inv = np.linalg.inv(j_pose.T @ j_pose)
    g_x = j_pose.T @ r
    BC = B @ C_inv
    return _Linearised(jp.T @ jp - BC @ B.T, jp.T @ r - BC @ g_x, B, C_inv, g_x)


def _lens(model: str, image_size: tuple[int, int], p: NDArray) -> Lens:
    return Lens(model, (int(image_size[0]), int(image_size[1])), K=_camera_matrix(p), dist=p[4:].copy())


def gauss_newton_holdouts(
    corners: NDArray,
    object_points: NDArray,
    image_size: tuple[int, int],
    lens: Lens,
    rvecs: NDArray,
    tvecs: NDArray,
    train_mask: NDArray,
    config,
    *,
    tol_px: float = TOL_PX,
    max_iterations: int = MAX_ITERATIONS,
) -> list[tuple[float, NDArray[np.float64]] | None]:
    """Hold-out RMS and residuals of every view, from the full OpenCV calibration.

    Parameters
    ----------
    corners : (V, N, 2) array_like
        Every view's corners, (x, y) pixels (integer values at pixel
        centres), NaN rows where not located.
    object_points : (N, 3) array_like
        The board's points, in its unit.
    image_size : (int, int)
        (width, height), pixels.
    lens : Lens
        The full calibration (an OpenCV pinhole lens), the optimum
        of the views' `train_mask` corners.
    rvecs, tvecs : (V, 3) array_like
        Each view's pose under `lens` (``rt_cam_board``, Rodrigues vector and
        board units); only the training views' are read.
    train_mask : (V, N) bool array_like
        The corners the full calibration was solved on (the inliers of its
        used views).
    config : CalibrationConfig
        The model and fix list the full calibration was solved with.
    tol_px : float
        Convergence: a step that moves the training corners' projections by
        less than this RMS (pixels) is the last.
    max_iterations : int
        Iterations per left-out view before giving up on it.

    Returns
    -------
    list
        Per view, ``(rms_px, residuals_px)`` with residuals (N, 2) = observed
        minus projected over the view's located corners (NaN elsewhere), the
        pose fitted with the hold-out intrinsics; or None where the fit did not
        converge, its normal equations were singular or worse conditioned than
        :data:`MAX_CONDITION`, or the pose fit failed (the caller re-solves those);
        all None for a config whose ``board_geometry`` is not ``nominal``
        (the board is re-fitted with each hold-out's camera).

    Notes
    -----
    Parameters are the free intrinsics of the fix list
    (:func:`calib.calibrate.opencv_backend.free_parameter_map`) and 6 pose
    parameters per view, as ``cv2.calibrateCamera`` has them (the Rodrigues
    vector updated additively).  With ``H = J^T J`` eliminated over each view's
    pose, the step of the intrinsics without view i solves
    ``(sum_{k != i} S_k) dp = sum_{k != i} g_k``, and each other view's pose
    moves by ``C_k^-1 (g_x,k - B_k^T dp)``.  A view outside the training set
    (a rejected view) has the full calibration as its hold-out fit.
    """
    corners = np.asarray(corners, dtype=np.float64)
    if getattr(config, "board_geometry", "nominal") != "nominal":
        # the board is fitted with the camera: each hold-out re-fits it without the view (calibrate)
        return [None] * len(corners)
    obj = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
    train = np.asarray(train_mask, dtype=bool)
    model = lens.model
    K = np.asarray(lens.K, dtype=np.float64)
    dist = np.asarray(lens.dist, dtype=np.float64).ravel()
    p_full = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], dist])
    M = free_parameter_map(config, len(dist), K)
    # the views the re-solve would use: those with enough training corners (outlier rounds off)
    views = [k for k in range(len(corners)) if train[k].sum() >= MIN_CORNERS_PER_VIEW]
    n_obs = {k: 2 * int(train[k].sum()) for k in views}

    def linearise(k: int, p: NDArray, rvec: NDArray, tvec: NDArray) -> _Linearised:
        return _linearise(model, obj[train[k]], corners[k][train[k]], rvec, tvec, p, M)

    try:
        at_full = {k: linearise(k, p_full, np.asarray(rvecs[k], float), np.asarray(tvecs[k], float)) for k in views}
    except np.linalg.LinAlgError:
        return [None] * len(corners)
    S_full = sum((lin.S for lin in at_full.values()), np.zeros((M.shape[1], M.shape[1])))
    g_full = sum((lin.g for lin in at_full.values()), np.zeros(M.shape[1]))
    out: list[tuple[float, NDArray[np.float64]] | None] = []
    for i in range(len(corners)):
        others = [k for k in views if k != i]
        if len(others) < getattr(config, "min_views", 3):  # the re-solve says why it cannot calibrate
            out.append(None)
            continue
        p = _fit_without(i, others, at_full, S_full, g_full, p_full, M, rvecs, tvecs, linearise,
                         sum(n_obs[k] for k in others), tol_px, max_iterations)
        out.append(None if p is None else _held_out_error(_lens(model, image_size, p), obj, corners[i]))
    return out


def _fit_without(i, others, at_full, S_full, g_full, p_full, M, rvecs, tvecs, linearise, n_obs, tol_px,
                 max_iterations) -> NDArray[np.float64] | None:
    """The intrinsics fitted without view i (all intrinsics, OpenCV order), or None."""
    if i in at_full:
        S, g = S_full - at_full[i].S, g_full - at_full[i].g
    else:
        S, g = S_full, g_full
    scale = np.sqrt(np.abs(np.diag(S)))
    if not (scale > 0).all() or np.linalg.cond(S / np.outer(scale, scale)) > MAX_CONDITION:
        return None
    lins = {k: at_full[k] for k in others}
    p = p_full.copy()
    rv = {k: np.asarray(rvecs[k], dtype=np.float64).copy() for k in others}
    tv = {k: np.asarray(tvecs[k], dtype=np.float64).copy() for k in others}
    for _ in range(max_iterations):
        try:
            dp = np.linalg.solve(S, g)
        except np.linalg.LinAlgError:
            return None
        if not np.isfinite(dp).all():
            return None
        for k in others:
            lin = lins[k]
            dx = lin.C_inv @ (lin.g_x - lin.B.T @ dp)
            rv[k] = rv[k] + dx[:3]
            tv[k] = tv[k] + dx[3:]
        p = p + M @ dp
        # dp^T S dp: the squared length of the step's change to the training projections, poses refitted
        if float(dp @ S @ dp) <= tol_px**2 * max(n_obs, 1):
            return p
        try:
            lins = {k: linearise(k, p, rv[k], tv[k]) for k in others}
        except np.linalg.LinAlgError:
            return None
        S = sum((lin.S for lin in lins.values()), np.zeros_like(S))
        g = sum((lin.g for lin in lins.values()), np.zeros_like(g))
    return None


def _held_out_error(lens: Lens, obj: NDArray, q: NDArray) -> tuple[float, NDArray[np.float64]] | None:
    try:
        pose = lens.fit_pose(obj, q)
    except (cv2.error, np.linalg.LinAlgError, ValueError, ArithmeticError):
        return None
    if pose is None:
        return None
    residuals = q - lens.project_board(obj, *pose)
    return rms_px(residuals), residuals
