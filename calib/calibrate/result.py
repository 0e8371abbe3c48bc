"""The calibration result shared by both backends, and the numerics they share.

Coordinates: image points are (x, y) pixels, integer values at pixel centres
(OpenCV's convention); board points are (x, y, 0) in the board frame, in the
unit of the square size, in OpenCV's corner order (row-major, columns
fastest).  A pose ``(rvec, tvec)`` is ``rt_cam_board``: it maps board points
into the camera frame, ``p_cam = R(rvec) @ p_board + tvec``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from calib.calibrate.lens import Lens

__all__ = [
    "BackendFit",
    "CalibrationResult",
    "pinhole_param_names",
    "uncertainty_grid_axes",
    "UNCERTAINTY_GRID",
    "UNCERTAINTY_POINTS",
]

UNCERTAINTY_POINTS = ("centre", "top-left", "top-right", "bottom-left", "bottom-right")
"""Where the projection uncertainty is reported (image centre and corners)."""

UNCERTAINTY_GRID = (17, 13)
"""(columns, rows) of the coarse grid of pixels, corners included, where the
projection uncertainty is evaluated for the report's map and the valid region."""

_PINHOLE_DIST_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "taux", "tauy")


def pinhole_param_names(n_coefficients: int, model: str = "pinhole") -> tuple[str, ...]:
    """Names of the intrinsic parameters, in OpenCV's order.

    Examples
    --------
    >>> pinhole_param_names(5)
    ('fx', 'fy', 'cx', 'cy', 'k1', 'k2', 'p1', 'p2', 'k3')
    >>> pinhole_param_names(4, "fisheye")
    ('fx', 'fy', 'cx', 'cy', 'k1', 'k2', 'k3', 'k4')
    """
    if model == "fisheye":
        return ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")
    return ("fx", "fy", "cx", "cy") + _PINHOLE_DIST_NAMES[:n_coefficients]


@dataclass
class CalibrationResult:
    """A solved camera, and how every view and corner fared.

    Attributes
    ----------
    backend : {"opencv", "mrcal"}
    lens : Lens
        The solved lens model (``model``, ``image_size``, ``K``, ``dist`` and
        ``lensmodel`` are its attributes, also readable here).
    intrinsics : (n,) float64 ndarray
        All intrinsic parameters, named by `param_names`.
    param_names : tuple of str
    param_std : (n,) float64 ndarray
        1-sigma of each intrinsic parameter, from the solve's covariance
        scaled by the residual variance; 0 for a fixed parameter, NaN where
        the backend gives none.  It is the sampling uncertainty under the
        model: it does not include lens-model error.
    flags : int
        The OpenCV ``CALIB_*`` flags used (0 for mrcal).
    rms_px : float
        RMS reprojection error over the inlier corners of the used views,
        OpenCV's definition: ``sqrt(sum |q_obs - q_proj|^2 / n_corners)``,
        in pixels (mrcal's own figure is per coordinate, smaller by sqrt 2).
    view_used : (V,) bool ndarray
    view_reasons : list of str
        Why each rejected view was rejected ("" for used views).
    rvecs, tvecs : (V, 3) float64 ndarray
        ``rt_cam_board`` of each view (tvec in the square-size unit); for
        rejected views the pose fitted to the final intrinsics (NaN if none).
    pose_std : (V, 6) float64 ndarray
        1-sigma of (rvec, tvec) per view (NaN for rejected views).
    view_rms_px : (V,) float64 ndarray
        Per-view RMS reprojection error (inlier corners), in pixels.
    residuals_px : (V, N, 2) float64 ndarray
        ``q_obs - q_proj`` per corner, NaN where the corner is missing.
    corner_status : (V, N) object ndarray
        "inlier", "missing" or "outlier".
    projection_uncertainty_px : dict
        Worst-direction 1-sigma of the projection of a fixed camera-frame
        ray, at the image centre and corners (keys :data:`UNCERTAINTY_POINTS`),
        in pixels.
    projection_uncertainty_grid : dict or None
        The same quantity over the image: ``x_px`` (gx,) and ``y_px`` (gy,)
        pixel coordinates of a :data:`UNCERTAINTY_GRID` grid spanning the
        image from pixel 0 to the last one, and ``sigma_px`` (gy, gx), pixels
        (NaN where the backend gives none).
    iterations : int
        Solve-and-reject rounds run.
    board_warp : (2,) float64 ndarray or None
        mrcal's board flatness deviation (``calobject_warp``), in the unit.
    cameramodel : mrcal.cameramodel or None
        The mrcal model with its optimisation inputs (mrcal backend).
    board_points : (N, 3) float64 ndarray or None
        The board points the solve fitted (``calibration.board_geometry:
        columns_rows``), board unit; None for the nominal board.  Whatever
        projects the board with this result uses :attr:`object_points`.
    board_offsets : dict or None
        With `board_points`: ``columns_x`` (cols,) and ``rows_y`` (rows,),
        each column's x and each row's y less the nominal, board unit;
        ``rounds`` and ``last_step`` (board unit) of the alternation.
    """

    backend: str
    lens: Lens
    intrinsics: NDArray[np.float64]
    param_names: tuple[str, ...]
    param_std: NDArray[np.float64]
    flags: int
    rms_px: float
    view_used: NDArray[np.bool_]
    view_reasons: list[str]
    rvecs: NDArray[np.float64]
    tvecs: NDArray[np.float64]
    view_rms_px: NDArray[np.float64]
    pose_std: NDArray[np.float64]
    residuals_px: NDArray[np.float64]
    corner_status: NDArray
    projection_uncertainty_px: dict[str, float] = field(default_factory=dict)
    projection_uncertainty_grid: dict[str, NDArray[np.float64]] | None = None
    iterations: int = 1
    board_warp: NDArray[np.float64] | None = None
    cameramodel: object = field(default=None, repr=False)
    board_points: NDArray[np.float64] | None = None
    board_offsets: dict | None = None

    def object_points(self, nominal: NDArray) -> NDArray[np.float64]:
        """(N, 3) board points to project with this result: the fitted ones, else `nominal`."""
        return np.asarray(nominal if self.board_points is None else self.board_points, dtype=np.float64)

    @property
    def n_views_used(self) -> int:
        return int(np.count_nonzero(self.view_used))

    def std_of(self, name: str) -> float:
        """1-sigma of the named intrinsic parameter (``"fx"``, ``"k1"``, ...)."""
        return float(self.param_std[self.param_names.index(name)])

    def value_of(self, name: str) -> float:
        """Value of the named intrinsic parameter."""
        return float(self.intrinsics[self.param_names.index(name)])

    @property
    def model(self) -> str:
        """``"pinhole"``, ``"fisheye"`` or an mrcal ``LENSMODEL_SPLINED_...`` name."""
        return self.lens.model

    @property
    def lensmodel(self) -> str | None:
        """mrcal's lens model name (None for the OpenCV backend)."""
        return self.lens.lensmodel

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height), pixels."""
        return self.lens.image_size

    @property
    def K(self) -> NDArray[np.float64] | None:  # noqa: N802 - OpenCV's name
        """Camera matrix, pixels; None for a splined model."""
        return self.lens.K

    @property
    def dist(self) -> NDArray[np.float64] | None:
        """OpenCV distortion coefficients; None for a splined model."""
        return self.lens.dist

    def project(self, p_cam: NDArray) -> NDArray[np.float64]:
        """:meth:`Lens.project` of the solved lens."""
        return self.lens.project(p_cam)

    def unproject(self, q: NDArray) -> NDArray[np.float64]:
        """:meth:`Lens.unproject` of the solved lens."""
        return self.lens.unproject(q)


@dataclass
class BackendFit:
    """What a backend's final solve gives, in the same form for both backends.

    Attributes
    ----------
    lens : Lens
    intrinsics : (n,) float64 ndarray
        All intrinsic parameters, named by `param_names`.
    param_names : tuple of str
    param_std : (n,) float64 ndarray
        1-sigma of each intrinsic parameter (0 for fixed ones).
    rvecs, tvecs : (V, 3) float64 ndarray
        ``rt_cam_board`` of every view (NaN if none).
    pose_std : (V, 6) float64 ndarray
    residuals_px : (V, N, 2) float64 ndarray
        ``q_obs - q_proj``, NaN where a point is missing.
    projection_uncertainty : (5,) float64 ndarray
        At :data:`UNCERTAINTY_POINTS`, pixels.
    projection_uncertainty_grid : (gy, gx) float64 ndarray or None
        At the pixels of :func:`uncertainty_grid_axes`, pixels.
    flags : int
        OpenCV's ``CALIB_*`` flags (0 for mrcal).
    board_warp : (2,) float64 ndarray or None
    cameramodel : mrcal.cameramodel or None
    """

    lens: Lens
    intrinsics: NDArray[np.float64]
    param_names: tuple[str, ...]
    param_std: NDArray[np.float64]
    rvecs: NDArray[np.float64]
    tvecs: NDArray[np.float64]
    pose_std: NDArray[np.float64]
    residuals_px: NDArray[np.float64]
    projection_uncertainty: NDArray[np.float64]
    projection_uncertainty_grid: NDArray[np.float64] | None = None
    flags: int = 0
    board_warp: NDArray[np.float64] | None = None
    cameramodel: object = field(default=None, repr=False)


def uncertainty_pixels(image_size: tuple[int, int]) -> NDArray[np.float64]:
    """The pixels of :data:`UNCERTAINTY_POINTS` for an image of (width, height)."""
    w, h = image_size
    return np.array([[(w - 1) / 2, (h - 1) / 2], [0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], dtype=np.float64)


def uncertainty_grid_axes(image_size: tuple[int, int], shape: tuple[int, int] = UNCERTAINTY_GRID
                          ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """x and y pixel coordinates of the uncertainty grid, from pixel 0 to the last pixel.

    Examples
    --------
    >>> xs, ys = uncertainty_grid_axes((641, 481), (5, 3))
    >>> xs.tolist(), ys.tolist()
    ([0.0, 160.0, 320.0, 480.0, 640.0], [0.0, 240.0, 480.0])
    """
    w, h = image_size
    return np.linspace(0.0, w - 1.0, shape[0]), np.linspace(0.0, h - 1.0, shape[1])
