"""Calibration with mrcal: the sequence of ``mrcal-calibrate-cameras``.

1. ``mrcal.seed_stereographic`` from the observations and a focal estimate;
2. pre-solves of the geometry alone, then of the ``LENSMODEL_STEREOGRAPHIC``
   core with the geometry;
3. the full solve in the requested model (distortion seeded near zero) with
   mrcal's outlier rejection and regularisation; for a splined model the core
   stays locked, as mrcal's tool does, since it is largely redundant with the
   spline;
4. the final solve adding the board warp (``calobject_warp``).

The observations are ``(n_views, rows, cols, 3)``: (x, y, weight) with the
refiner's 1-sigma turned into ``weight = median(sigma) / sigma``
(mrcal multiplies the residual by the weight, so its least-squares weight is
``1 / sigma^2`` normalised); missing and rejected corners have weight -1.

mrcal's reported RMS is per coordinate; calib reports OpenCV's per-point
RMS of the unweighted pixel residuals, computed here from the solved model,
so the two backends' figures compare.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.calibrate.lens import Lens
from calib.calibrate.outliers import Solution
from calib.calibrate.result import BackendFit, pinhole_param_names, uncertainty_grid_axes, uncertainty_pixels
from calib.config import CalibrationConfig
from calib.errors import CalibrationError
from calib.observations import Board

__all__ = ["solve_mrcal", "finish_mrcal", "quiet_stderr"]


def _focal_estimate(image_points, object_points, image_size, used, corner_ok) -> float:
    obj = [object_points[corner_ok[i]].astype(np.float32) for i in used]
    img = [image_points[i][corner_ok[i]].astype(np.float32) for i in used]
    try:
        K = cv2.initCameraMatrix2D(obj, img, image_size)
        f = float(np.mean([K[0, 0], K[1, 1]]))
    except cv2.error:
        f = float("nan")
    if not np.isfinite(f) or f <= 0:
        f = float(max(image_size))
    return f


@contextlib.contextmanager
def quiet_stderr():
    """Silence mrcal's C-level progress lines ("Threw out some outliers ...") on fd 2."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        yield
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _base_inputs(intrinsics, rt_ref_frame, observations, lensmodel, image_size, spacing):
    n_views = len(observations)
    indices = np.zeros((n_views, 3), dtype=np.int32)
    indices[:, 0] = np.arange(n_views)
    indices[:, 2] = -1
    return dict(
        intrinsics=intrinsics,
        rt_cam_ref=np.zeros((0, 6)),
        rt_ref_frame=rt_ref_frame,
        points=None,
        observations_board=observations,
        indices_frame_camintrinsics_camextrinsics=indices,
        observations_point=None,
        indices_point_camintrinsics_camextrinsics=None,
        lensmodel=lensmodel,
        imagersizes=np.array([image_size], dtype=np.int32),
        calobject_warp=None,
        do_optimize_intrinsics_core=False,
        do_optimize_intrinsics_distortions=False,
        do_optimize_extrinsics=False,
        do_optimize_frames=True,
        do_optimize_calobject_warp=False,
        calibration_object_spacing=spacing,
        do_apply_outlier_rejection=False,
        do_apply_regularization=False,
        verbose=False,
    )


def _expand_intrinsics(lensmodel: str, core: NDArray) -> NDArray:
    import mrcal

    n_new = mrcal.lensmodel_num_params(lensmodel) - core.shape[-1]
    rng = np.random.default_rng(0)
    new = (rng.random((1, n_new)) - 0.5) * 2e-6
    m = re.search("OPENCV([0-9]+)", lensmodel)
    if m and int(m.group(1)) >= 8:
        new[..., 5:8] *= 1e-3  # keep the rational denominator near 1, as mrcal's tool does
    return np.concatenate([core, new], axis=-1)


def _board_points(cols, rows, spacing, warp):
    import mrcal

    return mrcal.ref_calibration_object(cols, rows, spacing, calobject_warp=warp)


def solve_mrcal(
    image_points: NDArray,
    board: Board,
    image_size: tuple[int, int],
    view_used: NDArray,
    corner_ok: NDArray,
    *,
    weights: NDArray,
    config: CalibrationConfig,
) -> Solution:
    """One mrcal calibration on the given inliers (see the module docstring).

    Parameters
    ----------
    image_points : (V, N, 2) float64 ndarray
        Observed (x, y) pixels, NaN where missing.
    board : Board
        The board; mrcal takes its regular grid (cols, rows, spacing).
    image_size : (int, int)
        (width, height).
    view_used : (V,) bool ndarray
    corner_ok : (V, N) bool ndarray
    weights : (V, N) float64 ndarray
        Relative weights (1/sigma, median 1).
    config : CalibrationConfig

    Returns
    -------
    Solution
        ``corner_ok`` has mrcal's new outliers removed; ``state`` holds the
        optimisation inputs.
    """
    import mrcal

    cols, rows, spacing = board.grid
    object_points = board.object_points
    used = np.flatnonzero(view_used)
    n_used = len(used)
    obs = np.zeros((n_used, rows, cols, 3), dtype=np.float64)
    pts = np.nan_to_num(image_points[used], nan=0.0)
    obs[..., :2] = pts.reshape(n_used, rows, cols, 2)
    obs[..., 2] = np.where(corner_ok[used], weights[used], -1.0).reshape(n_used, rows, cols)
    ifc = np.zeros((n_used, 2), dtype=np.int32)
    ifc[:, 0] = np.arange(n_used)

    focal = config.focal_estimate or _focal_estimate(image_points, object_points, image_size, used, corner_ok)
    lensmodel = config.lensmodel
    splined = config.is_splined
    with quiet_stderr():
        try:
            core, _rt_cam_ref, rt_ref_frame = mrcal.seed_stereographic(
                imagersizes=np.array([image_size], dtype=np.int32),
                focal_estimate=focal,
                indices_frame_camera=ifc,
                observations=obs,
                object_spacing=spacing,
            )
            oi = _base_inputs(core, rt_ref_frame, obs, "LENSMODEL_STEREOGRAPHIC", image_size, spacing)
            mrcal.optimize(**oi)  # geometry only
            oi["do_optimize_intrinsics_core"] = True
            mrcal.optimize(**oi)  # geometry and the stereographic core

            oi["intrinsics"] = _expand_intrinsics(lensmodel, oi["intrinsics"])
            oi["lensmodel"] = lensmodel
            oi["do_optimize_intrinsics_core"] = not splined
            oi["do_optimize_intrinsics_distortions"] = True
            oi["do_apply_outlier_rejection"] = config.outliers.enabled
            oi["do_apply_regularization"] = True
            mrcal.optimize(**oi)

            if config.board_warp:
                oi["calobject_warp"] = np.zeros(2)
                oi["do_optimize_calobject_warp"] = True
            if config.board_warp or not config.regularization:
                mrcal.optimize(**oi)
            if not config.regularization:
                oi["do_apply_regularization"] = False
                mrcal.optimize(**oi)
        except Exception as exc:  # mrcal raises plain Exceptions
            raise CalibrationError(f"mrcal calibration failed: {exc}") from None

    n_views, n_corners = corner_ok.shape
    new_ok = corner_ok.copy()
    new_ok[used] &= (obs[..., 2] > 0).reshape(n_used, n_corners)
    residuals = np.full((n_views, n_corners, 2), np.nan)
    p_board = _board_points(cols, rows, spacing, oi["calobject_warp"]).reshape(-1, 3)
    valid = np.isfinite(image_points).all(axis=-1)
    rvecs = np.full((n_views, 3), np.nan)
    tvecs = np.full((n_views, 3), np.nan)
    for k, i in enumerate(used):
        rt = oi["rt_ref_frame"][k]
        q = mrcal.project(mrcal.transform_point_rt(rt, p_board), lensmodel, oi["intrinsics"][0])
        residuals[i] = np.where(valid[i][:, None], image_points[i] - q, np.nan)
        rvecs[i], tvecs[i] = rt[:3], rt[3:]
    state = dict(oi=oi, used=used, grid=(cols, rows, spacing), rvecs=rvecs, tvecs=tvecs, focal_seed=focal)
    return Solution(residuals_px=residuals, corner_ok=new_ok, state=state)


def _state_covariance(oi: dict) -> tuple[NDArray, NDArray, bool]:
    """Covariance of the intrinsics and of the frame poses, unpacked, and whether the core was optimised.

    ``Var(b) = s^2 inv(J^T J) J_obs^T J_obs inv(J^T J)`` with J including the
    regularisation rows and J_obs the board rows (mrcal's formulation), and
    ``s^2`` the mean square weighted board residual over the inlier degrees
    of freedom.
    """
    import mrcal

    _, x, J, _ = mrcal.optimizer_callback(**oi, no_factorization=True)
    n_board = mrcal.num_measurements_boards(**oi)
    Jb = J[:n_board]
    JtJ = (J.T @ J).toarray()
    JbtJb = (Jb.T @ Jb).toarray()
    try:
        A = np.linalg.inv(JtJ)
    except np.linalg.LinAlgError:
        A = np.linalg.pinv(JtJ)
    n_inlier = 2 * int(np.count_nonzero(oi["observations_board"][..., 2] > 0))
    dof = max(n_inlier - J.shape[1], 1)
    s2 = float(np.sum(x[:n_board] ** 2)) / dof
    cov = s2 * A @ JbtJb @ A
    scale = np.ones(J.shape[1])
    mrcal.unpack_state(scale, **oi)
    cov = scale[:, None] * cov * scale[None, :]
    i0 = mrcal.state_index_intrinsics(0, **oi)
    n = mrcal.num_states_intrinsics(**oi)
    f0 = mrcal.state_index_frames(0, **oi)
    nf = mrcal.num_states_frames(**oi)
    pose_std = np.sqrt(np.clip(np.diag(cov)[f0 : f0 + nf], 0, None)).reshape(-1, 6)
    return cov[i0 : i0 + n, i0 : i0 + n], pose_std, bool(oi["do_optimize_intrinsics_core"])


def finish_mrcal(solution: Solution, image_points: NDArray, board: Board, image_size, *,
                 config: CalibrationConfig, uncertainty: bool = True) -> BackendFit:
    """Model, uncertainties and rejected-view poses for the final mrcal solve.

    With `uncertainty` False the projection uncertainties are NaN (not computed).
    """
    import mrcal

    st = solution.state
    oi = st["oi"]
    intrinsics = np.asarray(oi["intrinsics"][0], dtype=np.float64).copy()
    splined = config.is_splined
    n = len(intrinsics)
    if splined:
        names = ("fx", "fy", "cx", "cy") + tuple(f"spline{i}" for i in range(n - 4))
        K = dist = None
    else:
        names = pinhole_param_names(n - 4)
        K = np.array([[intrinsics[0], 0, intrinsics[2]], [0, intrinsics[1], intrinsics[3]], [0, 0, 1.0]])
        dist = intrinsics[4:].copy()

    cov, pose_std_used, core_free = _state_covariance(oi)
    pose_std = np.full((len(image_points), 6), np.nan)
    pose_std[st["used"]] = pose_std_used
    std = np.zeros(n)
    diag = np.sqrt(np.clip(np.diag(cov), 0, None))
    if core_free:
        std[:] = diag
    else:
        std[4:] = diag

    model = mrcal.cameramodel(optimization_inputs=oi, icam_intrinsics=0)
    q_points = uncertainty_pixels(image_size)
    grid_x, grid_y = uncertainty_grid_axes(image_size)
    q = np.concatenate([q_points, np.stack(np.meshgrid(grid_x, grid_y), axis=-1).reshape(-1, 2)])
    try:
        if not uncertainty:
            raise RuntimeError("not asked for")
        v = mrcal.unproject(q, *model.intrinsics(), normalize=True)
        unc = mrcal.projection_uncertainty(v, model=model, atinfinity=True, what="worstdirection-stdev")
        unc = np.asarray(unc, dtype=np.float64)
    except Exception:  # uncertainty is diagnostic; never fail the run for it
        unc = np.full(len(q), np.nan)
    unc_grid = unc[len(q_points):].reshape(len(grid_y), len(grid_x))
    unc = unc[: len(q_points)]

    lens = Lens("pinhole" if not splined else config.model, tuple(image_size), K=K, dist=dist,
                lensmodel=config.lensmodel, intrinsics=intrinsics.copy())
    rvecs, tvecs = st["rvecs"].copy(), st["tvecs"].copy()
    residuals = solution.residuals_px.copy()
    valid = np.isfinite(image_points).all(axis=-1)
    object_points = board.object_points
    if not splined:
        for i in range(len(image_points)):
            if i in st["used"] or valid[i].sum() < 4:
                continue
            pose = lens.fit_pose(object_points, image_points[i])
            if pose is None:
                continue
            rvecs[i], tvecs[i] = pose
            qp = lens.project_board(object_points, rvecs[i], tvecs[i])
            residuals[i] = np.where(valid[i][:, None], image_points[i] - qp, np.nan)
    warp = None if oi["calobject_warp"] is None else np.asarray(oi["calobject_warp"], dtype=np.float64).copy()
    return BackendFit(
        lens=lens,
        intrinsics=intrinsics,
        param_names=names,
        param_std=std,
        rvecs=rvecs,
        tvecs=tvecs,
        pose_std=pose_std,
        residuals_px=residuals,
        projection_uncertainty=unc,
        projection_uncertainty_grid=unc_grid,
        board_warp=warp,
        cameramodel=model,
    )
