"""Stage 3 of the pipeline: solve the camera from its observations of the board.

:func:`calibrate` takes an :class:`calib.observations.Observations` (one
camera's views of one board), runs one backend (OpenCV or mrcal) inside the
shared outlier-rejection loop (:mod:`calib.calibrate.outliers`) and returns
a :class:`CalibrationResult` in the same form for both, with the solved
:class:`Lens`, so the writers and the report need not know which backend ran.
"""

from __future__ import annotations

import functools
import sys
import types

import numpy as np
from numpy.typing import NDArray

from calib.calibrate.lens import Lens
from calib.calibrate.outliers import reject_outliers
from calib.calibrate.residuals import rms_px, view_rms_px
from calib.calibrate.result import UNCERTAINTY_POINTS, BackendFit, CalibrationResult, uncertainty_grid_axes
from calib.config import CalibrationConfig
from calib.errors import CalibrationError
from calib.observations import Observations

__all__ = [
    "BackendFit",
    "CalibrationResult",
    "Lens",
    "UNCERTAINTY_POINTS",
    "calibrate",
    "corner_weights",
    "rms_px",
    "view_rms_px",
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


def calibrate(
    observations: Observations,
    *,
    camera: str | None = None,
    config: CalibrationConfig | None = None,
    uncertainty: bool = True,
    guess: Lens | None = None,
) -> CalibrationResult:
    """Calibrate one camera from its observations of the board.

    Parameters
    ----------
    observations : Observations
        Views of one board; each view's image points are (x, y) pixels,
        integer values at pixel centres, and its sigma_px (NaN where unknown)
        become weights by :func:`corner_weights`.  The camera's image size
        comes from the observations.
    camera : str, optional
        Which camera to solve; default the only one.
    config : CalibrationConfig, optional
        Backend, model, fix list, outlier rejection; defaults to OpenCV's
        5-coefficient pinhole model.
    uncertainty : bool
        Compute the parameters' 1-sigma and the projection uncertainty
        (False leaves them NaN, for fits whose intrinsics alone matter, such
        as the report's hold-out fits).
    guess : Lens, optional
        A calibration of similar views to start the OpenCV solver from (the
        full calibration, for the report's hold-out fits); the solution is
        the same, in fewer iterations.  The mrcal backend ignores it.

    Returns
    -------
    CalibrationResult
        Per-view arrays are in the order of ``observations.of_camera(camera)``.

    Raises
    ------
    CalibrationError
        Too few usable views, or the solver failed.
    ValueError
        No such camera, several cameras and none named, or no image size.

    Examples
    --------
    >>> import cv2
    >>> from calib.observations import Board, Observations
    >>> K = np.array([[800.0, 0, 330], [0, 790, 245], [0, 0, 1]])
    >>> board = Board.chessboard((9, 6), 30.0)
    >>> views = []
    >>> for i in range(6):
    ...     rvec = np.array([0.3 * np.sin(i), 0.3 * np.cos(i), 0.1 * i])
    ...     q, _ = cv2.projectPoints(board.object_points, rvec, np.array([-120.0, -80, 600 + 40 * i]), K, None)
    ...     views.append(q.reshape(-1, 2))
    >>> res = calibrate(Observations.from_arrays(board, np.array(views), image_size=(640, 480)))
    >>> print(f"fx={res.value_of('fx'):.1f} cy={res.value_of('cy'):.1f} rms<0.01: {res.rms_px < 0.01}")
    fx=800.0 cy=245.0 rms<0.01: True
    """
    config = CalibrationConfig() if config is None else config
    cameras = observations.cameras
    if camera is None:
        if len(cameras) > 1:
            raise ValueError(f"camera must name one of {', '.join(cameras)}")
        camera = cameras[0] if cameras else "camera"
    elif camera not in cameras:
        raise ValueError(f"camera must name one of {', '.join(cameras) or '(none)'}; got {camera!r}")
    image_size = observations.image_size(camera)
    if image_size is None:
        raise ValueError(f"the observations of camera {camera!r} carry no image size")
    w, h = image_size
    if w < 8 or h < 8:
        raise ValueError(f"image_size must be (width, height) of at least 8 pixels; got {image_size!r}")
    board = observations.board
    image_points, sigma_px = observations.dense(camera)
    object_points = board.object_points
    n_views, n_corners = image_points.shape[:2]
    valid = np.isfinite(image_points).all(axis=-1)
    weights = corner_weights(sigma_px, (n_views, n_corners))
    # A ChArUco view counts with any subset of its ids (the board cut off by the image border)
    partial_views = board.kind == "charuco"

    fit: BackendFit
    board_offsets = None
    if config.backend == "opencv":
        from calib.calibrate.opencv_backend import finish_opencv, solve_opencv

        def reject(obj):
            solve = functools.partial(solve_opencv, image_points, obj, image_size, config=config, guess=guess)
            return reject_outliers(solve, valid, weights, config=config.outliers, min_views=config.min_views,
                                   partial_views=partial_views)

        def solve_fixed(obj, view_used, corner_ok):
            st = solve_opencv(image_points, obj, image_size, view_used, corner_ok, config=config, guess=guess).state
            lens = Lens(config.model, (int(w), int(h)), K=np.asarray(st["K"], dtype=np.float64), dist=st["dist"])
            return lens, st["rvecs"], st["tvecs"]

        if config.board_geometry == "columns_rows":
            object_points, board_offsets = _fit_columns_rows(reject, solve_fixed, image_points, board)
        solution, view_used, reasons, outlier, iterations = reject(object_points)
        fit = finish_opencv(solution, image_points, object_points, image_size, config=config,
                            uncertainty=uncertainty)
    elif config.backend == "mrcal":
        from calib.calibrate.mrcal_backend import finish_mrcal, solve_mrcal

        solve = functools.partial(solve_mrcal, image_points, board, image_size, weights=weights, config=config)
        solution, view_used, reasons, outlier, iterations = reject_outliers(
            solve, valid, weights, config=config.outliers, min_views=config.min_views, reject_corners=False,
            partial_views=partial_views,
        )
        fit = finish_mrcal(solution, image_points, board, image_size, config=config, uncertainty=uncertainty)
    else:
        raise ValueError(f"config.backend must be 'opencv' or 'mrcal'; got {config.backend!r}")

    inlier = valid & view_used[:, None] & ~outlier
    status = np.full((n_views, n_corners), "inlier", dtype=object)
    status[~valid] = "missing"
    status[valid & outlier] = "outlier"
    residuals = fit.residuals_px
    per_view = view_rms_px(residuals, inlier)
    # rejected views: RMS over all their located corners under the final model
    rejected_rms = view_rms_px(residuals, valid & ~view_used[:, None])
    per_view = np.where(view_used, per_view, rejected_rms)
    if not inlier.any():
        raise CalibrationError("no inlier corners remain after outlier rejection")
    return CalibrationResult(
        backend=config.backend,
        lens=fit.lens,
        intrinsics=np.asarray(fit.intrinsics, dtype=np.float64),
        param_names=tuple(fit.param_names),
        param_std=np.asarray(fit.param_std, dtype=np.float64),
        flags=int(fit.flags),
        rms_px=rms_px(residuals, inlier),
        view_used=view_used,
        view_reasons=reasons,
        rvecs=fit.rvecs,
        tvecs=fit.tvecs,
        view_rms_px=per_view,
        pose_std=fit.pose_std,
        residuals_px=residuals,
        corner_status=status,
        projection_uncertainty_px=dict(zip(UNCERTAINTY_POINTS, map(float, fit.projection_uncertainty))),
        projection_uncertainty_grid=_grid_record(image_size, fit.projection_uncertainty_grid),
        iterations=iterations,
        board_warp=fit.board_warp,
        cameramodel=fit.cameramodel,
        board_points=None if board_offsets is None else object_points,
        board_offsets=board_offsets,
    )


def _fit_columns_rows(reject, solve_fixed, image_points: NDArray, board) -> tuple[NDArray[np.float64], dict]:
    """The board's column x and row y offsets fitted with the camera (:mod:`calib.calibrate.board_geometry`).

    The outlier rejection on the nominal board (`reject`) fixes the inlier
    corners; on them the camera is solved (`solve_fixed`) and the columns and
    rows moved by their Gauss-Newton step from its residuals, in turn, until
    no column or row moves by more than
    :data:`~calib.calibrate.board_geometry.STEP_TOL` squares (at most
    :data:`~calib.calibrate.board_geometry.MAX_ROUNDS` solves).  The caller's
    final solve then rejects outliers again, on the fitted board.  The
    inliers stay fixed during the alternation because with the rejection
    inside it a corner near the threshold that comes and goes keeps the
    board moving (on the LifeCam photos: steps of ~1e-3 mm for 10 rounds,
    where a fixed set converges by ~2.3x a round), and rejecting again on
    each fitted board keeps taking corners out (742, 701, 698, 692 inliers
    of 749) as the board's residuals shrink.

    Returns
    -------
    object_points : (N, 3) float64 ndarray
        The fitted board, board unit.
    offsets : dict
        ``columns_x`` (cols,) and ``rows_y`` (rows,) offsets from the nominal
        board, board unit; ``rounds``, the solves of the alternation;
        ``last_step``, the largest move of its last round, board unit.
    """
    from calib.calibrate.board_geometry import MAX_ROUNDS, STEP_TOL, column_row_points, column_row_step

    cols, rows = board.pattern
    nominal = board.object_points
    dx, dy = np.zeros(cols), np.zeros(rows)
    obj = nominal
    last = float("nan")
    rounds = 0
    solution, view_used, _, _, _ = reject(nominal)
    inliers = solution.corner_ok & view_used[:, None]
    for rounds in range(1, MAX_ROUNDS + 1):
        lens, rvecs, tvecs = solve_fixed(obj, view_used, solution.corner_ok)
        sx, sy = column_row_step(lens, obj, image_points, rvecs, tvecs, inliers, board.pattern, board.square_size)
        dx, dy = dx + sx, dy + sy
        obj = column_row_points(nominal, board.pattern, dx, dy)
        last = float(max(np.abs(sx).max(), np.abs(sy).max()))
        if last <= STEP_TOL * board.square_size:
            break
    return obj, {"columns_x": dx, "rows_y": dy, "rounds": rounds, "last_step": last}


def _grid_record(image_size: tuple[int, int], sigma: NDArray | None) -> dict[str, NDArray[np.float64]] | None:
    if sigma is None or not np.isfinite(sigma).any():
        return None
    xs, ys = uncertainty_grid_axes(image_size, (sigma.shape[1], sigma.shape[0]))
    return {"x_px": xs, "y_px": ys, "sigma_px": np.asarray(sigma, dtype=np.float64)}


class _CallableModule(types.ModuleType):
    """This package, callable as :func:`calibrate`.

    ``calib.calibrate`` is both the flat API's function and, once any of its
    submodules is imported, this package (Python sets the attribute of the
    parent package on import); calling either solves the camera.
    """

    def __call__(self, *args, **kwargs) -> CalibrationResult:
        return calibrate(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
