"""Stage 3 of the pipeline: solve the camera from located corners.

:func:`calibrate` runs one backend (OpenCV or mrcal) inside the shared
outlier-rejection loop (:mod:`calib.calibrate.outliers`) and returns a
:class:`CalibrationResult` in the same form for both, so the writers and the
report need not know which backend ran.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from calib.calibrate.outliers import reject_outliers, view_rms
from calib.calibrate.result import (
    UNCERTAINTY_POINTS,
    CalibrationResult,
    board_object_points,
    pinhole_param_names,
)
from calib.config import CalibrationConfig
from calib.errors import CalibrationError

__all__ = [
    "CalibrationResult",
    "UNCERTAINTY_POINTS",
    "board_object_points",
    "calibrate",
    "corner_weights",
]

MAX_WEIGHT_RATIO = 10.0
"""Corner weights are clipped to [1/10, 10] times the median, so no single
corner with an optimistic uncertainty dominates the solve."""


def corner_weights(sigma_px: NDArray | None, shape: tuple[int, int]) -> NDArray[np.float64]:
    """Relative corner weights from the refiner's 1-sigma uncertainties.

    Parameters
    ----------
    sigma_px : (V, N) array_like or None
        1-sigma position uncertainty of each corner, in pixels; NaN (or the
        whole array None) where unknown.
    shape : (int, int)
        (V, N), used when `sigma_px` is None.

    Returns
    -------
    (V, N) float64 ndarray
        ``median(sigma) / sigma``, clipped to [0.1, 10], and 1 where sigma is
        unknown.  This is mrcal's per-observation weight, which multiplies
        the residual; the least-squares weight is its square, i.e.
        ``1 / sigma^2`` normalised.

    Examples
    --------
    >>> corner_weights(np.array([[0.1, 0.2, np.nan]]), (1, 3))
    array([[1.5 , 0.75, 1.  ]])
    """
    if sigma_px is None:
        return np.ones(shape)
    sigma = np.asarray(sigma_px, dtype=np.float64)
    if sigma.shape != tuple(shape):
        raise ValueError(f"sigma_px must have shape {tuple(shape)}; got {sigma.shape}")
    good = np.isfinite(sigma) & (sigma > 0)
    if not good.any():
        return np.ones(shape)
    ref = float(np.median(sigma[good]))
    w = np.ones(shape)
    w[good] = np.clip(ref / sigma[good], 1.0 / MAX_WEIGHT_RATIO, MAX_WEIGHT_RATIO)
    return w


def _check_inputs(image_points, object_points, image_size):
    image_points = np.asarray(image_points, dtype=np.float64)
    object_points = np.asarray(object_points, dtype=np.float64)
    if image_points.ndim != 3 or image_points.shape[2] != 2:
        raise ValueError(f"image_points must have shape (V, N, 2); got {image_points.shape}")
    if object_points.shape != (image_points.shape[1], 3):
        raise ValueError(
            f"object_points must have shape ({image_points.shape[1]}, 3) to match image_points; "
            f"got {object_points.shape}"
        )
    try:
        w, h = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"image_size must be (width, height); got {image_size!r}") from None
    if w < 8 or h < 8:
        raise ValueError(f"image_size must be (width, height) of at least 8 pixels; got {image_size!r}")
    return image_points, object_points, (w, h)


def calibrate(
    image_points: NDArray,
    object_points: NDArray,
    image_size: tuple[int, int],
    *,
    config: CalibrationConfig | None = None,
    sigma_px: NDArray | None = None,
) -> CalibrationResult:
    """Calibrate one camera from board observations.

    Parameters
    ----------
    image_points : (V, N, 2) array_like
        (x, y) pixel coordinates of the N board corners in each of V views,
        in the order of `object_points`; NaN rows for corners not located.
        Integer values are pixel centres.
    object_points : (N, 3) array_like
        Board corners in the board frame (z = 0), in the square-size unit
        (see :func:`board_object_points`).
    image_size : (int, int)
        (width, height) in pixels.
    config : CalibrationConfig, optional
        Backend, model, fix list, outlier rejection; defaults to OpenCV's
        5-coefficient pinhole model.
    sigma_px : (V, N) array_like, optional
        Per-corner 1-sigma uncertainty in pixels (NaN where unknown), turned
        into weights by :func:`corner_weights`.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationError
        Too few usable views, or the solver failed.

    Examples
    --------
    >>> import cv2
    >>> K = np.array([[800.0, 0, 330], [0, 790, 245], [0, 0, 1]])
    >>> obj = board_object_points((9, 6), 30.0)
    >>> views = []
    >>> for i in range(6):
    ...     rvec = np.array([0.3 * np.sin(i), 0.3 * np.cos(i), 0.1 * i])
    ...     q, _ = cv2.projectPoints(obj, rvec, np.array([-120.0, -80, 600 + 40 * i]), K, None)
    ...     views.append(q.reshape(-1, 2))
    >>> res = calibrate(np.array(views), obj, (640, 480))
    >>> print(f"fx={res.value_of('fx'):.1f} cy={res.value_of('cy'):.1f} rms<0.01: {res.rms_px < 0.01}")
    fx=800.0 cy=245.0 rms<0.01: True
    """
    config = CalibrationConfig() if config is None else config
    image_points, object_points, image_size = _check_inputs(image_points, object_points, image_size)
    n_views, n_corners = image_points.shape[:2]
    valid = np.isfinite(image_points).all(axis=-1)
    weights = corner_weights(sigma_px, (n_views, n_corners))

    if config.backend == "opencv":
        from calib.calibrate.opencv_backend import finish_opencv, solve_opencv

        solve = functools.partial(solve_opencv, image_points, object_points, image_size, config=config)
        solution, view_used, reasons, outlier, iterations = reject_outliers(
            solve, valid, weights, config=config.outliers, min_views=config.min_views
        )
        fin = finish_opencv(solution, image_points, object_points, image_size, config=config)
        K, dist = fin["K"], fin["dist"]
        intrinsics = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], dist])
        names = pinhole_param_names(len(dist), config.model)
        extra = dict(lensmodel=None, flags=solution.state["flags"], board_warp=None, cameramodel=None)
    elif config.backend == "mrcal":
        from calib.calibrate.mrcal_backend import finish_mrcal, solve_mrcal

        solve = functools.partial(
            solve_mrcal, image_points, object_points, image_size, weights=weights, config=config
        )
        solution, view_used, reasons, outlier, iterations = reject_outliers(
            solve, valid, weights, config=config.outliers, min_views=config.min_views, reject_corners=False
        )
        fin = finish_mrcal(solution, image_points, object_points, image_size, config=config)
        K, dist, intrinsics, names = fin["K"], fin["dist"], fin["intrinsics"], fin["param_names"]
        extra = dict(lensmodel=config.lensmodel, flags=0, board_warp=fin["board_warp"],
                     cameramodel=fin["cameramodel"])
    else:
        raise ValueError(f"config.backend must be 'opencv' or 'mrcal'; got {config.backend!r}")
    # What both backends' finishing steps report, under the result's names.
    extra.update(param_std=fin["param_std"], rvecs=fin["rvecs"], tvecs=fin["tvecs"], pose_std=fin["pose_std"],
                 residuals=fin["residuals_px"], uncertainty=fin["projection_uncertainty"])

    inlier = valid & view_used[:, None] & ~outlier
    status = np.full((n_views, n_corners), "inlier", dtype=object)
    status[~valid] = "missing"
    status[valid & outlier] = "outlier"
    residuals = extra["residuals"]
    per_view = view_rms(residuals, inlier)
    # rejected views: RMS over all their located corners under the final model
    rejected_rms = view_rms(residuals, valid & ~view_used[:, None])
    per_view = np.where(view_used, per_view, rejected_rms)
    sq = np.sum(residuals**2, axis=-1)[inlier]
    if sq.size == 0:
        raise CalibrationError("no inlier corners remain after outlier rejection")
    rms = float(np.sqrt(np.mean(sq)))
    return CalibrationResult(
        backend=config.backend,
        model=config.model,
        lensmodel=extra["lensmodel"],
        image_size=image_size,
        K=K,
        dist=dist,
        intrinsics=np.asarray(intrinsics, dtype=np.float64),
        param_names=tuple(names),
        param_std=np.asarray(extra["param_std"], dtype=np.float64),
        flags=int(extra["flags"]),
        rms_px=rms,
        view_used=view_used,
        view_reasons=reasons,
        rvecs=extra["rvecs"],
        tvecs=extra["tvecs"],
        view_rms_px=per_view,
        pose_std=extra["pose_std"],
        residuals_px=residuals,
        corner_status=status,
        projection_uncertainty_px=dict(zip(UNCERTAINTY_POINTS, map(float, extra["uncertainty"]))),
        iterations=iterations,
        board_warp=extra["board_warp"],
        cameramodel=extra["cameramodel"],
    )
