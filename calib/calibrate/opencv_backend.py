"""Calibration with OpenCV: ``cv2.calibrateCamera`` or ``cv2.fisheye.calibrate``.

OpenCV's solvers take no per-corner weights, so every inlier corner counts
the same here; the weights still scale the residuals in outlier rejection.
The parameter covariance is computed from the full Jacobian of the
reprojection residuals (intrinsics and every view's pose),

    Cov = s^2 (J^T J)^-1,   s^2 = |r|^2 / (2 n_corners - n_parameters),

as ``calibrateCameraExtended`` does for its ``stdDeviationsIntrinsics``
(which it matches, see the tests); doing it here gives the full covariance
(for the projection uncertainty) and covers the fisheye model too, so the
solve itself is ``calibrateCamera``, which skips OpenCV's own (a third less
time per solve, the same solution).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.calibrate.outliers import Solution
from calib.calibrate.lens import Lens
from calib.calibrate.result import BackendFit, pinhole_param_names, uncertainty_grid_axes, uncertainty_pixels
from calib.config import CalibrationConfig
from calib.errors import CalibrationError

__all__ = [
    "finish_opencv",
    "free_parameter_map",
    "intrinsics_covariance",
    "opencv_flags",
    "project_with_jacobian",
    "projection_uncertainty",
    "solve_opencv",
]

_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)

_PINHOLE_FIX_FLAGS = {
    "principal_point": cv2.CALIB_FIX_PRINCIPAL_POINT,
    "aspect_ratio": cv2.CALIB_FIX_ASPECT_RATIO,
    "zero_tangent": cv2.CALIB_ZERO_TANGENT_DIST,
    "k1": cv2.CALIB_FIX_K1,
    "k2": cv2.CALIB_FIX_K2,
    "k3": cv2.CALIB_FIX_K3,
    "k4": cv2.CALIB_FIX_K4,
    "k5": cv2.CALIB_FIX_K5,
    "k6": cv2.CALIB_FIX_K6,
    "s1s2s3s4": cv2.CALIB_FIX_S1_S2_S3_S4,
    "tauxy": cv2.CALIB_FIX_TAUX_TAUY,
}
_FISHEYE_FIX_FLAGS = {
    "principal_point": cv2.fisheye.CALIB_FIX_PRINCIPAL_POINT,
    "k1": cv2.fisheye.CALIB_FIX_K1,
    "k2": cv2.fisheye.CALIB_FIX_K2,
    "k3": cv2.fisheye.CALIB_FIX_K3,
    "k4": cv2.fisheye.CALIB_FIX_K4,
}
_MODEL_FLAGS = {
    4: cv2.CALIB_FIX_K3,
    5: 0,
    8: cv2.CALIB_RATIONAL_MODEL,
    12: cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL,
    14: cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL | cv2.CALIB_TILTED_MODEL,
}


def opencv_flags(config: CalibrationConfig) -> int:
    """The ``cv2.CALIB_*`` (or ``cv2.fisheye.CALIB_*``) flags for a model and its fix list.

    Examples
    --------
    >>> from calib.config import CalibrationConfig
    >>> opencv_flags(CalibrationConfig(coefficients=8)) == cv2.CALIB_RATIONAL_MODEL
    True
    """
    if config.model == "fisheye":
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        for name in config.fix:
            flags |= _FISHEYE_FIX_FLAGS[name]
        return int(flags)
    flags = _MODEL_FLAGS[config.n_coefficients]
    for name in config.fix:
        flags |= _PINHOLE_FIX_FLAGS[name]
    return int(flags)


def free_parameter_map(config: CalibrationConfig, n_dist: int, K: NDArray) -> NDArray[np.float64]:
    """Matrix M with d(intrinsics) = M d(free parameters), intrinsics in OpenCV order.

    Fixed parameters get a zero row; with a fixed aspect ratio fx = a fy, so
    fx and fy share one free parameter.
    """
    n = 4 + n_dist
    fixed = set(config.fix)
    columns = []
    names: tuple[str, ...]
    if config.model == "fisheye":
        names = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")
    else:
        names = pinhole_param_names(n_dist)
        if config.coefficients == 4:
            fixed.add("k3")
        if "zero_tangent" in fixed:
            fixed.update({"p1", "p2"})
        if "s1s2s3s4" in fixed:
            fixed.update({"s1", "s2", "s3", "s4"})
        if "tauxy" in fixed:
            fixed.update({"taux", "tauy"})
    if "principal_point" in fixed:
        fixed.update({"cx", "cy"})
    start = 0
    if "aspect_ratio" in fixed:
        col = np.zeros(n)
        col[0] = K[0, 0] / K[1, 1]
        col[1] = 1.0
        columns.append(col)
        start = 2
    for i in range(start, n):
        if names[i] not in fixed:
            col = np.zeros(n)
            col[i] = 1.0
            columns.append(col)
    return np.stack(columns, axis=1)


def project_with_jacobian(model: str, obj: NDArray, rvec, tvec, K, dist) -> tuple[NDArray, NDArray, NDArray]:
    """Projected points (n, 2), d q / d intrinsics (2n, 4 + n_dist) and d q / d pose (2n, 6)."""
    if model == "fisheye":
        q, jac = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), rvec, tvec, K, dist)
        # columns: f(2), c(2), k(4), r(3), t(3), alpha(1)
        return q.reshape(-1, 2), jac[:, 0:8], jac[:, 8:14]
    q, jac = cv2.projectPoints(obj, rvec, tvec, K, dist)
    # columns: r(3), t(3), f(2), c(2), dist(n)
    return q.reshape(-1, 2), jac[:, 6:], jac[:, 0:6]


def least_squares_covariance(J: NDArray, r: NDArray, *, dof: int) -> tuple[NDArray[np.float64], float]:
    """Covariance of a least-squares solution: ``s^2 (J^T J)^-1`` with ``s^2 = |r|^2 / dof``.

    Returns the covariance and ``s^2`` (the residual variance per coordinate,
    pixels^2); a singular ``J^T J`` takes the pseudo-inverse.
    """
    s2 = float(r @ r) / max(int(dof), 1)
    JtJ = J.T @ J
    try:
        cov = s2 * np.linalg.inv(JtJ)
    except np.linalg.LinAlgError:
        cov = s2 * np.linalg.pinv(JtJ)
    return cov, s2


def intrinsics_covariance(
    config: CalibrationConfig,
    K: NDArray,
    dist: NDArray,
    rvecs: list[NDArray],
    tvecs: list[NDArray],
    object_points: list[NDArray],
    image_points: list[NDArray],
) -> dict:
    """Covariance of the intrinsics and of each pose from the reprojection Jacobian.

    Parameters
    ----------
    config : CalibrationConfig
        Model and fix list (which parameters are free).
    K : (3, 3) ndarray
    dist : (n_dist,) ndarray
        The solved parameters, as OpenCV returns them.
    rvecs, tvecs : list of (3,) ndarray
        Solved poses, one per used view.
    object_points, image_points : list of (n_i, 3) and (n_i, 2) ndarray
        The inlier corners each view was solved with.

    Returns
    -------
    dict
        ``cov_intrinsics`` (4 + n_dist, 4 + n_dist) in OpenCV's parameter
        order (fx, fy, cx, cy, dist...), zero for fixed parameters;
        ``pose_std`` (n_views, 6), 1-sigma of (rvec, tvec) per view;
        ``s``, the per-coordinate residual standard deviation in pixels;
        ``cov_full`` over (free intrinsics, pose 0, pose 1, ...) and ``M``,
        the map from free to all intrinsics.
    """
    n_dist = len(dist)
    M = free_parameter_map(config, n_dist, K)
    n_free = M.shape[1]
    n_views = len(rvecs)
    n_rows = 2 * sum(len(o) for o in object_points)
    n_cols = n_free + 6 * n_views
    J = np.zeros((n_rows, n_cols))
    r = np.zeros(n_rows)
    row = 0
    for v in range(n_views):
        q, j_int, j_pose = project_with_jacobian(config.model, object_points[v], rvecs[v], tvecs[v], K, dist)
        m = 2 * len(q)
        J[row : row + m, :n_free] = j_int @ M
        J[row : row + m, n_free + 6 * v : n_free + 6 * v + 6] = j_pose
        r[row : row + m] = (image_points[v] - q).ravel()
        row += m
    cov, s2 = least_squares_covariance(J, r, dof=max(n_rows - n_cols, 1))
    cov_intrinsics = M @ cov[:n_free, :n_free] @ M.T
    pose_std = np.sqrt(np.clip(np.diag(cov)[n_free:], 0, None)).reshape(n_views, 6)
    return dict(cov_intrinsics=cov_intrinsics, pose_std=pose_std, s=float(np.sqrt(s2)), cov_full=cov, M=M)


def projection_uncertainty(
    model: str,
    K: NDArray,
    dist: NDArray,
    rvecs: list[NDArray],
    covariance: dict,
    image_size: tuple[int, int],
    *,
    q: NDArray | None = None,
) -> NDArray[np.float64]:
    """Worst-direction 1-sigma of the projection of far-away points, in pixels.

    Follows mrcal's ``projection_uncertainty(..., atinfinity=True)`` with its
    ``mean-pcam`` method: the camera frame is only known through the boards
    it saw, so a perturbed solution moves the frame with them.  A ray ``v``
    (through the image centre or a corner under the solved model) is taken
    into each board's frame, ``p_i = R_i^T v``, and brought back through the
    perturbed poses and averaged, ``v' = mean_i R_i' p_i``; then
    ``q = project(v', intrinsics')``.  With ``J = dq / d(intrinsics, poses)``
    the covariance of ``q`` is ``J Cov J^T``, and the worst-direction sigma is
    the square root of its largest eigenvalue.  Like mrcal's, it is the
    sampling uncertainty of the calibration data, not the lens-model error.

    Parameters
    ----------
    q : (M, 2) float64 ndarray, optional
        The pixels to evaluate at, (x, y); default
        :data:`calib.calibrate.result.UNCERTAINTY_POINTS`.

    Returns
    -------
    (M,) ndarray
        Pixels; (5,) at :data:`calib.calibrate.result.UNCERTAINTY_POINTS` by default.
    """
    q = (uncertainty_pixels(image_size) if q is None else np.asarray(q, dtype=np.float64)).reshape(-1, 1, 2)
    if model == "fisheye":
        xy = cv2.fisheye.undistortPoints(q, K, dist, criteria=_CRITERIA).reshape(-1, 2)
    else:
        xy = cv2.undistortPoints(q, K, dist, criteria=_CRITERIA).reshape(-1, 2)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    n_rays = len(rays)
    # dq / d(intrinsics) and dq / dp_cam (= dq / dt at a zero pose)
    _, j_int, j_pose = project_with_jacobian(model, rays, np.zeros(3), np.zeros(3), K, dist)
    M, cov = covariance["M"], covariance["cov_full"]
    n_free = M.shape[1]
    n_views = len(rvecs)
    Jq = np.zeros((n_rays, 2, cov.shape[0]))
    Jq[:, :, :n_free] = j_int.reshape(n_rays, 2, -1) @ M
    dq_dp = j_pose.reshape(n_rays, 2, -1)[:, :, 3:6]
    for k, rvec in enumerate(rvecs):
        R, jac = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
        dR = jac.reshape(3, 3, 3)  # [k, a, b] = d R[a, b] / d r_k
        p_board = rays @ R  # row i = R^T v_i
        dp_dr = np.einsum("kab,nb->nak", dR, p_board) / n_views
        Jq[:, :, n_free + 6 * k : n_free + 6 * k + 3] = dq_dp @ dp_dr
    var = (Jq @ cov) @ Jq.transpose(0, 2, 1)
    return np.sqrt(np.clip(np.linalg.eigvalsh(var)[:, -1], 0.0, None))


def solve_opencv(
    image_points: NDArray,
    object_points: NDArray,
    image_size: tuple[int, int],
    view_used: NDArray,
    corner_ok: NDArray,
    *,
    config: CalibrationConfig,
    guess=None,
) -> Solution:
    """One OpenCV solve on the given inliers.

    Parameters
    ----------
    image_points : (V, N, 2) float64 ndarray
        Observed (x, y) pixels, NaN where missing.
    object_points : (N, 3) float64 ndarray
        Board points.
    image_size : (int, int)
        (width, height).
    view_used : (V,) bool ndarray
    corner_ok : (V, N) bool ndarray
    config : CalibrationConfig
    guess : Lens, optional
        A pinhole lens to start from (``CALIB_USE_INTRINSIC_GUESS``), such as
        the full calibration for a fit on all views but one: the solver then
        needs fewer iterations (about half the time of the report's hold-out
        fits, the same intrinsics to 1e-6 px).  Ignored for the fisheye model.

    Returns
    -------
    Solution
        ``state`` is a dict with K, dist, rvecs, tvecs (V, 3; NaN for unused
        views), flags, and the inputs per used view.
    """
    flags = opencv_flags(config)
    used = np.flatnonzero(view_used)
    obj = [object_points[corner_ok[i]].astype(np.float64) for i in used]
    img = [image_points[i][corner_ok[i]].astype(np.float64) for i in used]
    try:
        if config.model == "fisheye":
            K0 = np.eye(3)
            D0 = np.zeros((4, 1))
            _, K, dist, rvecs, tvecs = cv2.fisheye.calibrate(
                [o.reshape(1, -1, 3) for o in obj],
                [p.reshape(1, -1, 2) for p in img],
                image_size,
                K0,
                D0,
                flags=flags,
                criteria=_CRITERIA,
            )
        else:
            K_start = np.eye(3) if "aspect_ratio" in config.fix else None
            dist_start = None
            if guess is not None and guess.K is not None:
                K_start = np.array(guess.K, dtype=np.float64)
                dist_start = np.array(guess.dist, dtype=np.float64).ravel()
                flags |= cv2.CALIB_USE_INTRINSIC_GUESS
            _, K, dist, rvecs, tvecs = cv2.calibrateCamera(  # type: ignore[call-overload]
                obj,  # float64: float32 would round the corners to ~1e-4 px
                img,
                image_size,
                K_start,
                dist_start,
                flags=flags,
                criteria=_CRITERIA,
            )
    except cv2.error as exc:
        message = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
        raise CalibrationError(f"OpenCV calibration failed: {message}") from None
    dist = np.asarray(dist, dtype=np.float64).ravel()
    n_views, n_corners = corner_ok.shape
    rv = np.full((n_views, 3), np.nan)
    tv = np.full((n_views, 3), np.nan)
    residuals = np.full((n_views, n_corners, 2), np.nan)
    valid = np.isfinite(image_points).all(axis=-1)
    lens = Lens(config.model, (int(image_size[0]), int(image_size[1])), K=np.asarray(K, dtype=np.float64), dist=dist)
    for k, i in enumerate(used):
        rv[i] = np.asarray(rvecs[k]).ravel()
        tv[i] = np.asarray(tvecs[k]).ravel()
        q = lens.project_board(object_points, rv[i], tv[i])
        residuals[i] = np.where(valid[i][:, None], image_points[i] - q, np.nan)
    state = dict(K=K, dist=dist, rvecs=rv, tvecs=tv, flags=flags, obj=obj, img=img, used=used)
    return Solution(residuals_px=residuals, corner_ok=corner_ok.copy(), state=state)


def finish_opencv(solution: Solution, image_points: NDArray, object_points: NDArray, image_size, *,
                  config: CalibrationConfig, uncertainty: bool = True) -> BackendFit:
    """Covariance, poses of the rejected views and their residuals, for the final solve.

    With `uncertainty` False the covariance is not computed (the 1-sigmas and
    projection uncertainties are NaN): what a hold-out fit needs, at half the cost.

    Returns
    -------
    BackendFit
        The dist of its lens is trimmed to the model's coefficient count.
    """
    st = solution.state
    K, dist = st["K"], st["dist"]
    used = st["used"]
    rvecs_used = [st["rvecs"][i] for i in used]
    n_keep = 4 if config.model == "fisheye" else config.n_coefficients
    lens = Lens(config.model, tuple(image_size), K=K, dist=dist[:n_keep].copy())
    rvecs, tvecs = st["rvecs"].copy(), st["tvecs"].copy()
    residuals = solution.residuals_px.copy()
    valid = np.isfinite(image_points).all(axis=-1)
    for i in range(len(image_points)):
        if i in used or valid[i].sum() < 4:
            continue
        pose = lens.fit_pose(object_points, image_points[i])
        if pose is None:
            continue
        rvecs[i], tvecs[i] = pose
        q = lens.project_board(object_points, rvecs[i], tvecs[i])
        residuals[i] = np.where(valid[i][:, None], image_points[i] - q, np.nan)
    pose_std = np.full((len(image_points), 6), np.nan)
    grid_x, grid_y = uncertainty_grid_axes(image_size)
    q_points = uncertainty_pixels(image_size)
    n_points = len(q_points)
    if uncertainty:
        covariance = intrinsics_covariance(
            config, K, dist, rvecs_used, [st["tvecs"][i] for i in used], st["obj"], st["img"]
        )
        pose_std[used] = covariance["pose_std"]
        std = np.sqrt(np.clip(np.diag(covariance["cov_intrinsics"]), 0, None))[: 4 + n_keep]
        q_grid = np.stack(np.meshgrid(grid_x, grid_y), axis=-1).reshape(-1, 2)
        unc = projection_uncertainty(config.model, K, dist, rvecs_used, covariance, image_size,
                                     q=np.concatenate([q_points, q_grid]))
    else:
        std = np.full(4 + n_keep, np.nan)
        unc = np.full(n_points + len(grid_x) * len(grid_y), np.nan)
    return BackendFit(
        lens=lens,
        intrinsics=np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], lens.dist]),
        param_names=pinhole_param_names(n_keep, config.model),
        param_std=std,
        rvecs=rvecs,
        tvecs=tvecs,
        pose_std=pose_std,
        residuals_px=residuals,
        projection_uncertainty=unc[:n_points],
        projection_uncertainty_grid=unc[n_points:].reshape(len(grid_y), len(grid_x)),
        flags=int(st["flags"]),
    )
