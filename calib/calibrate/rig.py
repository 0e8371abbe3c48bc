"""Calibration of a rig of several cameras that saw the same board at the same instants.

A rig is the same :class:`calib.observations.Observations` with more than one
camera: an observation's ``frame`` is the instant (shared across cameras), its
``camera`` the camera.  :func:`calibrate_rig` solves every camera alone first
(:func:`calib.calibrate.calibrate`, with its outlier rejection), then the
cameras' poses relative to the first one:

* ``backend: opencv`` -- ``cv2.stereoCalibrate`` of each camera against the
  first, on the frames both saw, seeded by the single-camera results and with
  their intrinsics held fixed (``CALIB_FIX_INTRINSIC``), inside a per-pair
  rejection of frames (:func:`_solve_pair`).
* ``backend: mrcal`` -- one joint solve of all cameras and frames
  (:mod:`calib.calibrate.rig_mrcal`), which also uses frames only some
  cameras saw.

Conventions (stated once here, used throughout): ``rt_cam_ref[i]`` maps points
of the reference frame, which is camera 0's frame, into camera i's frame,
``p_cam_i = R(r) @ p_cam_0 + t``: mrcal's ``rt_cam_ref`` and, for i = 1,
OpenCV's ``stereoCalibrate`` (R, T) with ``x_cam1 = R x_cam0 + T``.  The
translation is in the board's unit (that of its square size).  Pixels are
(x, y), integer values at pixel centres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.calibrate.lens import Lens
from calib.calibrate.result import CalibrationResult
from calib.config import CalibrationConfig
from calib.errors import CalibrationError
from calib.observations import Observations

__all__ = [
    "MIN_SHARED_FRAMES",
    "PairFit",
    "RigResult",
    "calibrate_rig",
    "epipolar_errors_px",
    "leave_one_frame_out",
    "pair_covariance",
    "stereo_rectify",
]

MIN_SHARED_FRAMES = 3
"""Fewest frames two cameras must both have seen the board in to be solved as a pair."""

_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
ARCSEC_PER_RAD = 180.0 / math.pi * 3600.0


@dataclass
class PairFit:
    """How one camera was solved against the reference camera.

    Attributes
    ----------
    frames : list of str
        The frames both cameras saw that the pair solve used.
    rejected : dict of str to str
        Frames both saw that the pair solve left out, with the reason.
    rms_px : float
        RMS reprojection error of the pair solve over both cameras' corners,
        pixels (OpenCV's per-point definition).
    frame_rms_px : dict of str to (float, float)
        Per used frame, the RMS of the reference camera and of this camera.
    """

    frames: list[str]
    rejected: dict[str, str]
    rms_px: float
    frame_rms_px: dict[str, tuple[float, float]] = field(default_factory=dict)


@dataclass
class RigResult:
    """A solved rig.

    Attributes
    ----------
    backend : {"opencv", "mrcal"}
    cameras : list of str
        Camera names; the first is the reference.
    mono : dict of str to CalibrationResult
        Each camera's own result (for the mrcal backend, with the intrinsics
        of the joint solve).
    rt_cam_ref : (C, 6) float64 ndarray
        To camera i from camera 0 (rvec, tvec), tvec in the board's unit;
        row 0 is zero.
    rt_std : (C, 6) float64 ndarray
        1-sigma of each row of `rt_cam_ref` (rad and board units), from the
        solve's covariance with the intrinsics held at their values (it does
        not include the intrinsics' own uncertainty); row 0 is zero.
    pairs : dict of str to PairFit
        For every camera but the first, how it was solved against it.
    unit : str
        Unit of the translations.
    cov_rt : dict of str to (6, 6) ndarray
        Covariance of each camera's ``rt_cam_ref`` row.
    extra : dict
        Backend details: ``joint_intrinsics`` (OpenCV: whether the pair solve
        refined the intrinsics), ``optimization_inputs`` and
        ``frames_one_camera`` (mrcal: the frames only one camera saw, which
        the joint solve used).
    """

    backend: str
    cameras: list[str]
    mono: dict[str, CalibrationResult]
    rt_cam_ref: NDArray[np.float64]
    rt_std: NDArray[np.float64]
    pairs: dict[str, PairFit]
    unit: str = "mm"
    cov_rt: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict, repr=False)

    def index(self, camera: str) -> int:
        """Position of `camera` in :attr:`cameras`."""
        if camera not in self.cameras:
            raise ValueError(f"camera must be one of {', '.join(self.cameras)}; got {camera!r}")
        return self.cameras.index(camera)

    def R(self, camera: str) -> NDArray[np.float64]:  # noqa: N802 - OpenCV's name
        """(3, 3) rotation to `camera` from camera 0 (OpenCV's stereo R)."""
        R, _ = cv2.Rodrigues(self.rt_cam_ref[self.index(camera), :3].reshape(3, 1))
        return np.asarray(R, dtype=np.float64)

    def T(self, camera: str) -> NDArray[np.float64]:  # noqa: N802 - OpenCV's name
        """(3,) translation to `camera` from camera 0, board units (OpenCV's stereo T)."""
        return self.rt_cam_ref[self.index(camera), 3:].copy()

    def lens(self, camera: str) -> Lens:
        return self.mono[camera].lens

    def baseline(self, camera: str) -> tuple[float, float]:
        """(|T|, its 1-sigma), board units: the distance between the two optical centres."""
        i = self.index(camera)
        t = self.rt_cam_ref[i, 3:]
        b = float(np.linalg.norm(t))
        cov = self.cov_rt.get(camera)
        if cov is None or b == 0:
            return b, float("nan")
        g = t / b
        return b, math.sqrt(max(float(g @ cov[3:, 3:] @ g), 0.0))

    def rotation_deg(self, camera: str) -> tuple[float, float]:
        """(rotation angle to `camera` from camera 0, its 1-sigma), degrees."""
        i = self.index(camera)
        r = self.rt_cam_ref[i, :3]
        a = float(np.linalg.norm(r))
        cov = self.cov_rt.get(camera)
        if cov is None or a == 0:
            return math.degrees(a), float("nan")
        g = r / a
        return math.degrees(a), math.degrees(math.sqrt(max(float(g @ cov[:3, :3] @ g), 0.0)))

    def to_dict(self) -> dict[str, Any]:
        """Plain data: cameras, rt_cam_ref, rt_std, baseline, pairs (rig.json's ``rig`` block)."""
        out: dict[str, Any] = {"backend": self.backend, "unit": self.unit, "reference": self.cameras[0],
                               "cameras": {}}
        for i, name in enumerate(self.cameras):
            d: dict[str, Any] = {"lens": self.mono[name].lens.to_dict(),
                                 "rt_cam_ref": self.rt_cam_ref[i].tolist(), "rt_std": self.rt_std[i].tolist()}
            if i:
                b, sb = self.baseline(name)
                a, sa = self.rotation_deg(name)
                p = self.pairs[name]
                d.update(baseline=b, baseline_std=sb, rotation_deg=a, rotation_std_deg=sa,
                         pair_rms_px=p.rms_px, frames=p.frames, rejected_frames=p.rejected)
            out["cameras"][name] = d
        return out


# --------------------------------------------------------------------------- helpers



def calibrate_each_camera(observations: Observations, *, config: CalibrationConfig) -> dict[str, CalibrationResult]:
    """Each camera of `observations` calibrated alone (:func:`calib.calibrate.calibrate`), by name.

    Raises
    ------
    CalibrationError
        Naming the camera that could not be calibrated.
    """
    from calib.calibrate import calibrate

    mono = {}
    for cam in observations.cameras:
        try:
            mono[cam] = calibrate(observations, camera=cam, config=config)
        except CalibrationError as exc:
            raise CalibrationError(f"camera {cam!r}: {exc}") from None
    return mono


def _kd(lens: Lens) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(K, dist) of a pinhole lens, for OpenCV's functions."""
    if lens.K is None:
        raise CalibrationError(f"the {lens.model} lens has no OpenCV camera matrix; the rig needs pinhole lenses")
    return lens.K, (np.zeros(0) if lens.dist is None else lens.dist)


def _shared_frames(observations: Observations, mono: dict[str, CalibrationResult], a: str, b: str) -> list[str]:
    """Frames in which both cameras' views were used by their single-camera solves, in `a`'s order."""
    used = {}
    for cam in (a, b):
        frames = observations.frames(cam)
        used[cam] = {f for f, u in zip(frames, mono[cam].view_used) if u}
    return [f for f in observations.frames(a) if f in used[b]]


def _inlier_points(observations: Observations, mono: dict[str, CalibrationResult], cam: str, frame: str
                   ) -> NDArray[np.float64]:
    """(N, 2) points of `frame` in `cam` by id, NaN where missing or a single-camera outlier."""
    frames = observations.frames(cam)
    i = frames.index(frame)
    image_points, _ = observations.dense(cam)
    q = image_points[i].copy()
    q[mono[cam].corner_status[i] != "inlier"] = np.nan
    return q


def pair_covariance(lens0: Lens, lens1: Lens, rt_10: NDArray, views: list[tuple[int, NDArray, NDArray, int]],
                    poses: list[NDArray], free0: NDArray, free1: NDArray
                    ) -> tuple[NDArray[np.float64], float, NDArray[np.float64], NDArray[np.float64]]:
    """Covariance of ``rt_cam1_cam0`` from the Jacobian of the two cameras' joint problem.

    Parameters
    ----------
    lens0, lens1 : Lens
        Pinhole lenses of camera 0 and camera 1.
    rt_10 : (6,) array_like
        To camera 1 from camera 0.
    views : list of (camera, object_points, q, i_pose)
        Every inlier view of either camera: 0 or 1, the (n, 3) board points,
        their (n, 2) pixels, and the index of its board pose in `poses`.  A
        camera-1 view whose pose is camera 0's of the same frame (a frame the
        pair solve used) has ``camera = 2``: its pose is ``rt_10 o poses[i]``.
    poses : list of (6,) array_like
        Board poses, ``rt_cam_board`` of the camera that owns them.
    free0, free1 : (4 + n_dist,) bool ndarray
        Which intrinsics (fx, fy, cx, cy, dist...) of each camera were solved.

    Returns
    -------
    cov : (6, 6) float64 ndarray
        ``s^2 [(J^T J)^-1]`` restricted to rt_10, with ``s^2`` the residual
        variance per coordinate over the degrees of freedom.
    s : float
        Per-coordinate residual standard deviation, pixels.
    std0, std1 : (4 + n_dist,) float64 ndarray
        1-sigma of each camera's intrinsics (0 where fixed).

    Notes
    -----
    The parameters are rt_10, both cameras' free intrinsics and every board
    pose; camera 1's pose of a shared frame is ``rt_1b = rt_10 o rt_0b``
    (``cv2.composeRT`` gives its derivatives).  This is the covariance of the
    joint problem (mrcal's formulation): it includes the intrinsics'
    uncertainty.  It describes the joint solve (two cameras:
    ``stereoCalibrate`` refining both cameras' intrinsics with R and T); a
    solve with the intrinsics held at their single-camera values (three or
    more cameras) scatters more than this (the tests measure it).
    """
    n0, n1 = int(np.count_nonzero(free0)), int(np.count_nonzero(free1))
    o_int0, o_int1, o_rt, o_pose = 0, n0, n0 + n1, n0 + n1 + 6
    n_rows = 2 * sum(len(v[1]) for v in views)
    J = np.zeros((n_rows, o_pose + 6 * len(poses)))
    r = np.zeros(n_rows)
    row = 0
    r10, t10 = np.asarray(rt_10[:3], float).reshape(3, 1), np.asarray(rt_10[3:], float).reshape(3, 1)
    for cam, obj, q, k in views:
        obj = np.asarray(obj, dtype=np.float64)
        m = 2 * len(obj)
        rv, tv = np.asarray(poses[k][:3], float).reshape(3, 1), np.asarray(poses[k][3:], float).reshape(3, 1)
        lens, free, o_int = (lens0, free0, o_int0) if cam == 0 else (lens1, free1, o_int1)
        if cam == 2:
            (rv1, tv1, dr1dr0, dr1dt0, dr1dr10, dr1dt10,
             dt1dr0, dt1dt0, dt1dr10, dt1dt10) = cv2.composeRT(rv, tv, r10, t10)
            qp, jac = cv2.projectPoints(obj, rv1, tv1, *_kd(lens))
            d_r, d_t = jac[:, :3], jac[:, 3:6]
            J[row:row + m, o_rt:o_rt + 3] = d_r @ dr1dr10 + d_t @ dt1dr10
            J[row:row + m, o_rt + 3:o_rt + 6] = d_r @ dr1dt10 + d_t @ dt1dt10
            J[row:row + m, o_pose + 6 * k:o_pose + 6 * k + 3] = d_r @ dr1dr0 + d_t @ dt1dr0
            J[row:row + m, o_pose + 6 * k + 3:o_pose + 6 * k + 6] = d_r @ dr1dt0 + d_t @ dt1dt0
        else:
            qp, jac = cv2.projectPoints(obj, rv, tv, *_kd(lens))
            J[row:row + m, o_pose + 6 * k:o_pose + 6 * k + 6] = jac[:, :6]
        n_int = len(free)
        J[row:row + m, o_int:o_int + int(np.count_nonzero(free))] = jac[:, 6:6 + n_int][:, free]
        r[row:row + m] = (np.asarray(q, dtype=np.float64) - qp.reshape(-1, 2)).ravel()
        row += m
    from calib.calibrate.opencv_backend import least_squares_covariance

    cov, s2 = least_squares_covariance(J, r, dof=max(row - J.shape[1], 1))
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    std0, std1 = np.zeros(len(free0)), np.zeros(len(free1))
    std0[free0], std1[free1] = std[o_int0:o_int1], std[o_int1:o_rt]
    return cov[o_rt:o_rt + 6, o_rt:o_rt + 6], math.sqrt(s2), std0, std1


def _joint_views(observations: Observations, mono: dict[str, CalibrationResult], ref: str, cam: str,
                 pair_frames: list[str], rt_0b: dict[str, NDArray], *, only_pair: bool = False):
    """The inputs of :func:`pair_covariance`: the inlier views of both cameras and their poses.

    Every view the single-camera solves used, or with `only_pair` only those
    of `pair_frames` (the data a joint ``stereoCalibrate`` solved with).
    """
    object_points = observations.board.object_points
    views: list[tuple[int, NDArray, NDArray, int]] = []
    poses: list[NDArray] = []
    index0: dict[str, int] = {}
    for c_i, c in enumerate((ref, cam)):
        res = mono[c]
        for k, f in enumerate(observations.frames(c)):
            if not res.view_used[k] or (only_pair and f not in pair_frames):
                continue
            q = _inlier_points(observations, mono, c, f)
            ok = np.isfinite(q).all(axis=1)
            if c_i == 0:
                index0[f] = len(poses)
                poses.append(rt_0b.get(f, np.concatenate([res.rvecs[k], res.tvecs[k]])))
                views.append((0, object_points[ok], q[ok], index0[f]))
            elif f in pair_frames and f in index0:
                views.append((2, object_points[ok], q[ok], index0[f]))
            else:
                poses.append(np.concatenate([res.rvecs[k], res.tvecs[k]]))
                views.append((1, object_points[ok], q[ok], len(poses) - 1))
    free = [np.asarray(mono[c].param_std[:4 + len(_kd(mono[c].lens)[1])]) > 0 for c in (ref, cam)]
    return views, poses, free[0], free[1]


def _compose(rt_0b: NDArray, rt_10: NDArray) -> NDArray[np.float64]:
    """``rt_1b = rt_10 o rt_0b``: camera 1's pose of the board from camera 0's."""
    r, t = cv2.composeRT(rt_0b[:3].reshape(3, 1), rt_0b[3:].reshape(3, 1), rt_10[:3].reshape(3, 1),
                         rt_10[3:].reshape(3, 1))[:2]
    return np.concatenate([np.asarray(r).ravel(), np.asarray(t).ravel()])


def _refit(observations: Observations, cam: str, res: CalibrationResult, lens: Lens, std: NDArray,
           poses: dict[str, NDArray]) -> CalibrationResult:
    """A camera's result with the pair solve's lens: its poses (given for the pair's frames, fitted for
    the others), residuals, RMS and intrinsics 1-sigma."""
    import dataclasses

    from calib.calibrate.residuals import rms_px, view_rms_px

    object_points = observations.board.object_points
    image_points, _ = observations.dense(cam)
    frames = observations.frames(cam)
    rvecs, tvecs = res.rvecs.copy(), res.tvecs.copy()
    residuals = np.full_like(res.residuals_px, np.nan)
    valid = np.isfinite(image_points).all(axis=-1)
    for k, f in enumerate(frames):
        pose = (poses[f][:3], poses[f][3:]) if f in poses else lens.fit_pose(object_points, image_points[k])
        if pose is None:
            continue
        rvecs[k], tvecs[k] = pose
        q = lens.project_board(object_points, rvecs[k], tvecs[k])
        residuals[k] = np.where(valid[k][:, None], image_points[k] - q, np.nan)
    inlier = (res.corner_status == "inlier") & res.view_used[:, None]
    K, dist = _kd(lens)
    intrinsics = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], dist])
    per_view = np.where(res.view_used, view_rms_px(residuals, inlier),
                        view_rms_px(residuals, valid & ~res.view_used[:, None]))
    return dataclasses.replace(res, lens=lens, intrinsics=intrinsics, param_std=np.asarray(std, dtype=np.float64),
                               rvecs=rvecs, tvecs=tvecs, residuals_px=residuals, rms_px=rms_px(residuals, inlier),
                               view_rms_px=per_view)


def _stereo_once(lens0: Lens, lens1: Lens, obj: list, q0: list, q1: list, flags: int):
    K0, d0 = _kd(lens0)
    K1, d1 = _kd(lens1)
    try:
        rms, K0, d0, K1, d1, R, T, _E, _F, rvecs, tvecs, per_view = cv2.stereoCalibrateExtended(  # type: ignore[call-overload]
            obj, q0, q1, K0.copy(), d0.copy(), K1.copy(), d1.copy(), lens0.image_size, None, None,
            flags=flags, criteria=_CRITERIA)
    except cv2.error as exc:
        message = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
        raise CalibrationError(f"OpenCV stereo calibration failed: {message}") from None
    rvec, _ = cv2.Rodrigues(R)
    rt = np.concatenate([rvec.ravel(), np.asarray(T, dtype=np.float64).ravel()])
    rt_0b = [np.concatenate([np.asarray(a).ravel(), np.asarray(b).ravel()]) for a, b in zip(rvecs, tvecs)]
    lenses = tuple(Lens(lens.model, lens.image_size, K=np.asarray(K, dtype=np.float64),
                        dist=np.asarray(d, dtype=np.float64).ravel()[:len(_kd(lens)[1])])
                   for lens, K, d in ((lens0, K0, d0), (lens1, K1, d1)))
    return float(rms), rt, rt_0b, np.asarray(per_view, dtype=np.float64).reshape(-1, 2), lenses


def _solve_pair(observations: Observations, mono: dict[str, CalibrationResult], ref: str, cam: str, *,
                config: CalibrationConfig, joint: bool):
    """``cv2.stereoCalibrate`` of `cam` against `ref` with frame rejection.

    With `joint`, both cameras' intrinsics are refined with R and T
    (``CALIB_USE_INTRINSIC_GUESS`` and the model's flags), otherwise held at
    their single-camera values (``CALIB_FIX_INTRINSIC``).

    Returns
    -------
    rt, cov, PairFit, (lens0, lens1), (std0, std1), rt_0b
        rt_0b maps each used frame to camera 0's pose of the board.
    """
    from calib.calibrate.opencv_backend import opencv_flags

    flags = (opencv_flags(config) | cv2.CALIB_USE_INTRINSIC_GUESS) if joint else cv2.CALIB_FIX_INTRINSIC
    frames = _shared_frames(observations, mono, ref, cam)
    if len(frames) < MIN_SHARED_FRAMES:
        raise CalibrationError(
            f"cameras {ref!r} and {cam!r} share only {len(frames)} frames with the board found in both "
            f"({', '.join(frames) or 'none'}); at least {MIN_SHARED_FRAMES} are needed"
        )
    lens0, lens1 = mono[ref].lens, mono[cam].lens
    if lens0.K is None or lens1.K is None or lens0.model != "pinhole" or lens1.model != "pinhole":
        raise CalibrationError("the OpenCV rig solve needs pinhole models; use the mrcal backend for others")
    object_points = observations.board.object_points
    data = {}
    for f in frames:
        q0 = _inlier_points(observations, mono, ref, f)
        q1 = _inlier_points(observations, mono, cam, f)
        ok = np.isfinite(q0).all(axis=1) & np.isfinite(q1).all(axis=1)
        data[f] = (object_points[ok], q0[ok], q1[ok])
    rejected: dict[str, str] = {f: f"only {len(d[0])} corners located in both cameras"
                                for f, d in data.items() if len(d[0]) < 6}
    outl = config.outliers
    for _ in range(outl.max_iterations if outl.enabled else 1):
        use = [f for f in frames if f not in rejected]
        if len(use) < MIN_SHARED_FRAMES:
            raise CalibrationError(f"cameras {ref!r} and {cam!r}: only {len(use)} usable shared frames remain "
                                   f"after rejection; at least {MIN_SHARED_FRAMES} are needed")
        obj = [data[f][0] for f in use]
        q0s = [data[f][1] for f in use]
        q1s = [data[f][2] for f in use]
        rms, rt, rt_0b, per_view, lenses = _stereo_once(lens0, lens1, obj, q0s, q1s, flags)
        if not outl.enabled:
            break
        worst = per_view.max(axis=1)
        median = float(np.median(worst))
        bad = [(w, f) for w, f in zip(worst, use) if w > outl.view_threshold * median]
        spare = len(use) - MIN_SHARED_FRAMES
        if not bad or spare <= 0:
            break
        w, f = max(bad)
        rejected[f] = f"pair RMS {w:.3f} px is more than {outl.view_threshold:g} x the median {median:.3f} px"
    poses_0b = dict(zip(use, rt_0b))
    views, poses, free0, free1 = _joint_views(observations, mono, ref, cam, use, poses_0b, only_pair=joint)
    cov, _, std0, std1 = pair_covariance(lenses[0], lenses[1], rt, views, poses, free0, free1)
    fit = PairFit(frames=use, rejected=rejected, rms_px=rms,
                  frame_rms_px={f: (float(a), float(b)) for f, (a, b) in zip(use, per_view)})
    return rt, cov, fit, lenses, (std0, std1), poses_0b


# --------------------------------------------------------------------------- public


def calibrate_rig(
    observations: Observations,
    *,
    config: CalibrationConfig | None = None,
    mono: dict[str, CalibrationResult] | None = None,
    unit: str = "mm",
) -> RigResult:
    """Calibrate every camera of a rig and their poses relative to the first.

    Parameters
    ----------
    observations : Observations
        Two or more cameras; frames with the same key are the same instant.
        Image points are (x, y) pixels; their sigma_px become weights (mrcal).
    config : CalibrationConfig, optional
        Backend, model and outlier rejection, the same for every camera.
    mono : dict of str to CalibrationResult, optional
        Single-camera results already solved (by :func:`calib.calibrate.calibrate`
        on these observations), so the pipeline does not solve them twice.
    unit : str
        The board's unit, for the record.

    Returns
    -------
    RigResult

    Raises
    ------
    ValueError
        Fewer than two cameras.
    CalibrationError
        A camera cannot be calibrated, or two cameras share fewer than
        :data:`MIN_SHARED_FRAMES` frames.

    Examples
    --------
    >>> from calib.observations import Board
    >>> board = Board.chessboard((9, 6), 30.0)
    >>> K = np.array([[800.0, 0, 330], [0, 790, 245], [0, 0, 1]])
    >>> r10, t10 = np.array([0.0, 0.05, 0.01]), np.array([-100.0, 2.0, 1.0])
    >>> views = {"left": [], "right": []}
    >>> for i in range(6):
    ...     r0, t0 = np.array([0.3 * np.sin(i), 0.3 * np.cos(i), 0.1 * i]), np.array([-70.0, -80, 700 + 40 * i])
    ...     r1, t1 = cv2.composeRT(r0, t0, r10, t10)[:2]
    ...     views["left"].append(cv2.projectPoints(board.object_points, r0, t0, K, None)[0].reshape(-1, 2))
    ...     views["right"].append(cv2.projectPoints(board.object_points, r1, t1, K, None)[0].reshape(-1, 2))
    >>> obs = [Observations.from_arrays(board, np.array(v), image_size=(640, 480), camera=c)
    ...        for c, v in views.items()]
    >>> rig = calibrate_rig(Observations(board, obs[0].views + obs[1].views))
    >>> print(np.round(rig.T("right"), 3), round(rig.baseline("right")[0], 3))
    [-100.    2.    1.] 100.025
    """
    config = CalibrationConfig() if config is None else config
    cameras = observations.cameras
    if len(cameras) < 2:
        raise ValueError(f"a rig needs at least two cameras; got {len(cameras)} ({', '.join(cameras)})")
    if config.backend == "mrcal":
        from calib.calibrate.rig_mrcal import calibrate_rig_mrcal

        return calibrate_rig_mrcal(observations, config=config, mono=mono, unit=unit)
    if config.backend != "opencv":
        raise ValueError(f"config.backend must be 'opencv' or 'mrcal'; got {config.backend!r}")
    if config.board_geometry != "nominal":
        # the stereo solve (cv2.stereoCalibrate) and the rig's poses take the nominal board
        raise CalibrationError(f"calibration.board_geometry: {config.board_geometry} is for one camera; "
                               "a rig is solved on the nominal board")
    if mono is None:
        mono = calibrate_each_camera(observations, config=config)
    ref = cameras[0]
    rt = np.zeros((len(cameras), 6))
    std = np.zeros((len(cameras), 6))
    pairs, covs = {}, {}
    joint = len(cameras) == 2  # with more, camera 0 would get other intrinsics from every pair
    solved = dict(mono)
    for i, cam in enumerate(cameras[1:], start=1):
        rt[i], cov, pairs[cam], lenses, stds, poses_0b = _solve_pair(observations, mono, ref, cam, config=config,
                                                                     joint=joint)
        covs[cam] = cov
        std[i] = np.sqrt(np.clip(np.diag(cov), 0, None))
        if joint:
            poses_1b = {f: _compose(p, rt[i]) for f, p in poses_0b.items()}
            solved[ref] = _refit(observations, ref, mono[ref], lenses[0], stds[0], poses_0b)
            solved[cam] = _refit(observations, cam, mono[cam], lenses[1], stds[1], poses_1b)
    return RigResult("opencv", list(cameras), solved, rt, std, pairs, unit=unit, cov_rt=covs,
                     extra={"joint_intrinsics": joint})


def stereo_rectify(rig: RigResult, camera: str, *, alpha: float = 0.0) -> dict[str, NDArray[np.float64]]:
    """``cv2.stereoRectify`` of camera 0 and `camera`: R1 R2 P1 P2 Q, and the rig's R T E F.

    Parameters
    ----------
    rig : RigResult
        Pinhole lenses.
    camera : str
        The second camera (not the reference).
    alpha : float
        OpenCV's free scaling: 0 keeps only valid pixels, 1 keeps every pixel.

    Returns
    -------
    dict
        ``R``, ``T`` (to `camera` from camera 0), ``E = [T]x R``, ``F =
        K1^-T E K0^-1``, ``R1``, ``R2`` (rectifying rotations of camera 0 and
        `camera`), ``P1``, ``P2`` (3x4 projections of the rectified images;
        ``P2[0, 3] = fx' * Tx``), ``Q`` (4x4 disparity-to-depth), and
        ``image_size``.  The rectified images have camera 0's image size.
    """
    lens0, lens1 = rig.lens(rig.cameras[0]), rig.lens(camera)
    K0, d0 = _kd(lens0)
    K1, d1 = _kd(lens1)
    R, T = rig.R(camera), rig.T(camera)
    size = lens0.image_size
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K0, d0, K1, d1, size, R, T.reshape(3, 1), alpha=alpha,
                                                flags=cv2.CALIB_ZERO_DISPARITY)
    tx = np.array([[0, -T[2], T[1]], [T[2], 0, -T[0]], [-T[1], T[0], 0]])
    E = tx @ R
    F = np.linalg.inv(K1).T @ E @ np.linalg.inv(K0)
    F = F / F[2, 2] if abs(F[2, 2]) > 1e-300 else F
    out = dict(R1=R1, R2=R2, P1=P1, P2=P2, Q=Q)
    return {"R": R, "T": T, "E": E, "F": F, **{k: np.asarray(v, dtype=np.float64) for k, v in out.items()},
            "image_size": np.array(size)}


def epipolar_errors_px(rig: RigResult, observations: Observations, camera: str,
                       frames: list[str] | None = None) -> dict[str, float]:
    """Per frame, the RMS vertical disparity of the corners after rectification, pixels.

    Both cameras' corners of a frame are undistorted and rectified
    (``cv2.undistortPoints`` with R1/P1 and R2/P2 of :func:`stereo_rectify`);
    in rectified images every epipolar line is a row, so the distance of a
    corner in `camera` to the epipolar line of its match in camera 0 is the
    difference of their rows, ``y2' - y1'``.  The RMS over the frame's
    corners seen by both cameras is the frame's epipolar error, in rectified
    pixels (about the original pixels for ``alpha = 0`` and similar focal
    lengths).

    Parameters
    ----------
    rig : RigResult
    observations : Observations
        Any observations of the two cameras (not only those solved).
    camera : str
        The second camera.
    frames : list of str, optional
        Which frames; default every frame both cameras saw.

    Returns
    -------
    dict of str to float
    """
    ref = rig.cameras[0]
    rect = stereo_rectify(rig, camera)
    lens0, lens1 = rig.lens(ref), rig.lens(camera)
    n = observations.board.n_points
    both = [f for f in observations.frames(ref) if observations.get(camera, f) is not None]
    out = {}
    for f in both if frames is None else frames:
        o0, o1 = observations.get(ref, f), observations.get(camera, f)
        if o0 is None or o1 is None:
            continue
        q0, q1 = o0.dense_points(n), o1.dense_points(n)
        ok = np.isfinite(q0).all(axis=1) & np.isfinite(q1).all(axis=1)
        if not ok.any():
            continue
        y0 = cv2.undistortPoints(q0[ok].reshape(-1, 1, 2), *_kd(lens0), R=rect["R1"], P=rect["P1"],
                                 criteria=_CRITERIA).reshape(-1, 2)[:, 1]
        y1 = cv2.undistortPoints(q1[ok].reshape(-1, 1, 2), *_kd(lens1), R=rect["R2"], P=rect["P2"],
                                 criteria=_CRITERIA).reshape(-1, 2)[:, 1]
        out[f] = float(np.sqrt(np.mean((y1 - y0) ** 2)))
    return out


def leave_one_frame_out(observations: Observations, camera: str, *, config: CalibrationConfig | None = None,
                        frames: list[str] | None = None) -> dict[str, float]:
    """Epipolar error of each frame under a rig solved without it, pixels.

    For each frame both camera 0 and `camera` saw, every camera is
    calibrated again and the rig solved on the other frames
    (:func:`calibrate_rig`), and the frame's corners are measured against
    that rig (:func:`epipolar_errors_px`).  Unlike the in-sample epipolar
    error, this one does not shrink by fitting the frame's own noise: it is
    the error a new frame can expect.

    Parameters
    ----------
    observations : Observations
        The rig's observations (frames keyed across cameras).
    camera : str
        The second camera (camera 0 is the reference).
    config : CalibrationConfig, optional
    frames : list of str, optional
        Frames to hold out; default every frame both cameras saw.

    Returns
    -------
    dict of str to float
        Frame -> held-out RMS epipolar error, px; a frame whose solve failed
        (too few frames left) is left out.
    """
    ref = observations.cameras[0]
    both = [f for f in observations.frames(ref) if observations.get(camera, f) is not None]
    out = {}
    for f in both if frames is None else frames:
        rest = Observations(observations.board, [v for v in observations.views if v.frame != f])
        try:
            rig = calibrate_rig(rest, config=config)
        except CalibrationError:
            continue
        out.update(epipolar_errors_px(rig, observations, camera, frames=[f]))
    return out
