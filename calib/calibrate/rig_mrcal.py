"""The mrcal rig solve: every camera and every frame in one optimisation.

After each camera's own mrcal calibration (:func:`calib.calibrate.calibrate`,
which rejects its bad views), the rig is solved jointly, staged as
``mrcal-calibrate-cameras`` stages a solve:

1. seed: each camera's intrinsics from its own solve; ``rt_cam_ref`` (to
   camera i from camera 0) as the median over the frames both saw of
   ``rt_cam_i_board o inv(rt_cam_0_board)``; each frame's ``rt_ref_frame``
   from camera 0's pose of it, or, for a frame camera 0 did not see, from the
   first camera that did, through that camera's seed;
2. geometry alone (extrinsics and frames, intrinsics fixed);
3. everything, with mrcal's outlier rejection and regularisation, the board
   warp seeded from camera 0's (for a splined model the core stays locked,
   as in the single-camera solve).

A frame seen by only some cameras still counts: it constrains those cameras'
intrinsics and, through the frame's pose, the extrinsics.  Observations are
(x, y, weight) with ``weight = median(sigma) / sigma`` (mrcal multiplies the
residual by it), -1 for missing and single-camera outlier corners.

The 1-sigma of ``rt_cam_ref`` comes from mrcal's Jacobian, as the
single-camera uncertainty does: ``Var = s^2 A Jb^T Jb A`` with
``A = (J^T J)^-1`` (J with the regularisation rows, Jb the board rows) and s^2
the mean square weighted residual over the degrees of freedom.  It includes
the intrinsics' uncertainty, since they are solved together.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.calibrate.lens import Lens
from calib.calibrate.residuals import rms_px, view_rms_px
from calib.calibrate.result import CalibrationResult
from calib.calibrate.rig import MIN_SHARED_FRAMES, PairFit, RigResult, calibrate_each_camera
from calib.config import CalibrationConfig
from calib.errors import CalibrationError
from calib.observations import Observations

__all__ = ["calibrate_rig_mrcal"]


def _median_rt(rts: list[NDArray]) -> NDArray[np.float64]:
    return np.median(np.array(rts), axis=0)


def _covariance(oi: dict) -> NDArray[np.float64]:
    """Covariance of the unpacked state (see the module docstring)."""
    import mrcal

    _, x, J, _ = mrcal.optimizer_callback(**oi, no_factorization=True)
    n_board = mrcal.num_measurements_boards(**oi)
    Jb = J[:n_board]
    JtJ = (J.T @ J).toarray()
    try:
        A = np.linalg.inv(JtJ)
    except np.linalg.LinAlgError:
        A = np.linalg.pinv(JtJ)
    n_inlier = 2 * int(np.count_nonzero(oi["observations_board"][..., 2] > 0))
    s2 = float(np.sum(x[:n_board] ** 2)) / max(n_inlier - J.shape[1], 1)
    cov = s2 * A @ (Jb.T @ Jb).toarray() @ A
    scale = np.ones(J.shape[1])
    mrcal.unpack_state(scale, **oi)
    return scale[:, None] * cov * scale[None, :]


def calibrate_rig_mrcal(observations: Observations, *, config: CalibrationConfig,
                        mono: dict[str, CalibrationResult] | None = None, unit: str = "mm") -> RigResult:
    """Joint mrcal calibration of every camera (see the module docstring); arguments as :func:`calibrate_rig`."""
    import mrcal

    from calib.calibrate import corner_weights
    from calib.calibrate.mrcal_backend import quiet_stderr

    cameras = observations.cameras
    if mono is None:
        mono = calibrate_each_camera(observations, config=config)
    board = observations.board
    cols, rows, spacing = board.grid
    n = board.n_points
    ref = cameras[0]

    # every (frame, camera) view its camera's solve used, frames in order of first appearance
    frame_order: list[str] = []
    views = []  # (frame, icam, view index in the camera)
    for icam, cam in enumerate(cameras):
        for k, (f, used) in enumerate(zip(observations.frames(cam), mono[cam].view_used)):
            if used:
                views.append((f, icam, k))
                if f not in frame_order:
                    frame_order.append(f)
    for cam in cameras[1:]:
        shared = {f for f, i, _ in views if i == 0} & {f for f, i, _ in views if cameras[i] == cam}
        if len(shared) < MIN_SHARED_FRAMES:
            raise CalibrationError(
                f"cameras {ref!r} and {cam!r} share only {len(shared)} frames with the board found in both; "
                f"at least {MIN_SHARED_FRAMES} are needed"
            )
    iframe = {f: i for i, f in enumerate(frame_order)}
    views.sort(key=lambda v: (iframe[v[0]], v[1]))

    dense = {cam: observations.dense(cam) for cam in cameras}
    obs = np.zeros((len(views), rows, cols, 3))
    indices = np.zeros((len(views), 3), dtype=np.int32)
    for j, (f, icam, k) in enumerate(views):
        cam = cameras[icam]
        q, sigma = dense[cam]
        w = corner_weights(sigma, sigma.shape)[k]
        ok = mono[cam].corner_status[k] == "inlier"
        obs[j, ..., :2] = np.nan_to_num(q[k], nan=0.0).reshape(rows, cols, 2)
        obs[j, ..., 2] = np.where(ok, w, -1.0).reshape(rows, cols)
        indices[j] = (iframe[f], icam, icam - 1)

    # seed from the single-camera solves (their rt_cam_board poses)
    def pose(cam: str, k: int) -> NDArray[np.float64]:
        return np.concatenate([mono[cam].rvecs[k], mono[cam].tvecs[k]])

    by_frame: dict[str, dict[int, NDArray]] = {}
    for f, icam, k in views:
        by_frame.setdefault(f, {})[icam] = pose(cameras[icam], k)
    rt_cam_ref = np.zeros((len(cameras) - 1, 6))
    for icam in range(1, len(cameras)):
        rts = [mrcal.compose_rt(p[icam], mrcal.invert_rt(p[0])) for p in by_frame.values() if 0 in p and icam in p]
        rt_cam_ref[icam - 1] = _median_rt(rts)
    rt_ref_frame = np.zeros((len(frame_order), 6))
    for f, p in by_frame.items():
        icam = min(p)
        rt = p[icam] if icam == 0 else mrcal.compose_rt(mrcal.invert_rt(rt_cam_ref[icam - 1]), p[icam])
        rt_ref_frame[iframe[f]] = rt

    lensmodel = mono[ref].lensmodel or config.lensmodel
    intrinsics = np.array([mono[cam].lens.intrinsics for cam in cameras], dtype=np.float64)
    sizes = np.array([mono[cam].image_size for cam in cameras], dtype=np.int32)
    warp0 = mono[ref].board_warp
    oi: dict[str, Any] = dict(
        intrinsics=intrinsics, rt_cam_ref=rt_cam_ref, rt_ref_frame=rt_ref_frame, points=None,
        observations_board=obs, indices_frame_camintrinsics_camextrinsics=indices,
        observations_point=None, indices_point_camintrinsics_camextrinsics=None,
        lensmodel=lensmodel, imagersizes=sizes,
        calobject_warp=None if warp0 is None else np.asarray(warp0, dtype=np.float64).copy(),
        do_optimize_intrinsics_core=False, do_optimize_intrinsics_distortions=False,
        do_optimize_extrinsics=True, do_optimize_frames=True, do_optimize_calobject_warp=False,
        calibration_object_spacing=spacing, do_apply_outlier_rejection=False,
        do_apply_regularization=False, verbose=False,
    )
    with quiet_stderr():
        try:
            mrcal.optimize(**oi)  # geometry alone
            oi["do_optimize_intrinsics_core"] = not config.is_splined
            oi["do_optimize_intrinsics_distortions"] = True
            oi["do_optimize_calobject_warp"] = warp0 is not None
            oi["do_apply_outlier_rejection"] = config.outliers.enabled
            oi["do_apply_regularization"] = config.regularization
            mrcal.optimize(**oi)
        except Exception as exc:  # mrcal raises plain Exceptions
            raise CalibrationError(f"mrcal rig calibration failed: {exc}") from None

    cov = _covariance(oi)
    rt_all = np.zeros((len(cameras), 6))
    rt_all[1:] = oi["rt_cam_ref"]
    std = np.zeros((len(cameras), 6))
    covs = {}
    for icam in range(1, len(cameras)):
        e0 = mrcal.state_index_extrinsics(icam - 1, **oi)
        c = cov[e0:e0 + 6, e0:e0 + 6]
        covs[cameras[icam]] = c
        std[icam] = np.sqrt(np.clip(np.diag(c), 0, None))

    # each camera's result with the joint intrinsics, poses and residuals
    p_board = mrcal.ref_calibration_object(cols, rows, spacing, calobject_warp=oi["calobject_warp"]).reshape(-1, 3)
    new_mono: dict[str, CalibrationResult] = {}
    sq_by_frame: dict[str, dict[int, NDArray]] = {}
    for icam, cam in enumerate(cameras):
        res = mono[cam]
        intr = np.asarray(oi["intrinsics"][icam], dtype=np.float64).copy()
        q, _ = dense[cam]
        n_views = len(q)
        residuals = np.full((n_views, n, 2), np.nan)
        rvecs, tvecs = res.rvecs.copy(), res.tvecs.copy()
        status = res.corner_status.copy()
        rt_cam = np.zeros(6) if icam == 0 else oi["rt_cam_ref"][icam - 1]
        for j, (f, ic, k) in enumerate(views):
            if ic != icam:
                continue
            rt = mrcal.compose_rt(rt_cam, oi["rt_ref_frame"][iframe[f]])
            qp = mrcal.project(mrcal.transform_point_rt(rt, p_board), lensmodel, intr)
            residuals[k] = q[k] - qp
            rvecs[k], tvecs[k] = rt[:3], rt[3:]
            dropped = (obs[j, ..., 2].ravel() <= 0) & (status[k] == "inlier")
            status[k][dropped] = "outlier"
            good = status[k] == "inlier"
            sq_by_frame.setdefault(f, {})[icam] = np.sum(residuals[k][good] ** 2, axis=1)
        inlier = status == "inlier"
        splined = config.is_splined
        K = None if splined else np.array([[intr[0], 0, intr[2]], [0, intr[1], intr[3]], [0, 0, 1.0]])
        lens = Lens(res.lens.model, res.image_size, K=K, dist=None if splined else intr[4:].copy(),
                    lensmodel=lensmodel, intrinsics=intr)
        i0 = mrcal.state_index_intrinsics(icam, **oi)
        n_int = mrcal.num_states_intrinsics(**oi) // len(cameras)
        std_int = np.zeros(len(intr))
        diag = np.sqrt(np.clip(np.diag(cov)[i0:i0 + n_int], 0, None))
        std_int[len(intr) - n_int:] = diag
        model = mrcal.cameramodel(optimization_inputs=oi, icam_intrinsics=icam)
        new_mono[cam] = dataclasses.replace(
            res, lens=lens, intrinsics=intr, param_std=std_int, residuals_px=residuals, rvecs=rvecs, tvecs=tvecs,
            corner_status=status, rms_px=rms_px(residuals, inlier & res.view_used[:, None]),
            view_rms_px=np.where(res.view_used, view_rms_px(residuals, inlier), res.view_rms_px),
            cameramodel=model,
            board_warp=None if oi["calobject_warp"] is None else np.asarray(oi["calobject_warp"]).copy(),
        )

    pairs = {}
    for icam in range(1, len(cameras)):
        cam = cameras[icam]
        frames = [f for f in frame_order if 0 in sq_by_frame.get(f, {}) and icam in sq_by_frame.get(f, {})]
        sq = np.concatenate([np.concatenate([sq_by_frame[f][0], sq_by_frame[f][icam]]) for f in frames])
        frame_rms = {f: (float(np.sqrt(np.mean(sq_by_frame[f][0]))), float(np.sqrt(np.mean(sq_by_frame[f][icam]))))
                     for f in frames}
        pairs[cam] = PairFit(frames=frames, rejected={}, rms_px=float(math.sqrt(np.mean(sq))),
                             frame_rms_px=frame_rms)
    rig = RigResult("mrcal", list(cameras), new_mono, rt_all, std, pairs, unit=unit, cov_rt=covs)
    rig.extra["optimization_inputs"] = oi
    rig.extra["frames_one_camera"] = [f for f in frame_order if len(by_frame[f]) == 1]
    return rig
