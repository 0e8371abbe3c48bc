"""The calibration result shared by both backends, and the numerics they share.

Coordinates: image points are (x, y) pixels, integer values at pixel centres
(OpenCV's convention); board points are (x, y, 0) in the board frame, in the
unit of the square size, in OpenCV's corner order (row-major, columns
fastest).  A pose ``(rvec, tvec)`` is ``rt_cam_board``: it maps board points
into the camera frame, ``p_cam = R(rvec) @ p_board + tvec``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CalibrationResult",
    "board_object_points",
    "pinhole_param_names",
    "UNCERTAINTY_POINTS",
]

UNCERTAINTY_POINTS = ("centre", "top-left", "top-right", "bottom-left", "bottom-right")
"""Where the projection uncertainty is reported (image centre and corners)."""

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


def board_object_points(pattern_size: tuple[int, int], square_size: float) -> NDArray[np.float64]:
    """Inner-corner positions of a flat board, in OpenCV's corner order.

    Parameters
    ----------
    pattern_size : (int, int)
        Inner corners per row (cols) and per column (rows).
    square_size : float
        Side of one square, in the caller's unit.

    Returns
    -------
    (cols * rows, 3) float64 ndarray
        ``(i * square_size, j * square_size, 0)`` for row j, column i.

    Examples
    --------
    >>> board_object_points((3, 2), 30.0)[[0, 1, 3]]
    array([[ 0.,  0.,  0.],
           [30.,  0.,  0.],
           [ 0., 30.,  0.]])
    """
    cols, rows = pattern_size
    j, i = np.mgrid[0:rows, 0:cols]
    return np.stack([i.ravel() * square_size, j.ravel() * square_size, np.zeros(cols * rows)], axis=1).astype(
        np.float64
    )


@dataclass
class CalibrationResult:
    """A solved camera, and how every view and corner fared.

    Attributes
    ----------
    backend : {"opencv", "mrcal"}
    model : str
        ``"pinhole"``, ``"fisheye"`` or an mrcal ``LENSMODEL_SPLINED_...`` name.
    lensmodel : str or None
        The mrcal lens model name (``LENSMODEL_OPENCVn`` for a pinhole model
        solved by mrcal), None for the OpenCV backend.
    image_size : (int, int)
        (width, height) in pixels.
    K : (3, 3) float64 ndarray or None
        Camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels;
        None for a splined model (see `intrinsics`).
    dist : (n,) float64 ndarray or None
        OpenCV distortion coefficients (4, 5, 8, 12 or 14; 4 for fisheye).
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
    iterations : int
        Solve-and-reject rounds run.
    board_warp : (2,) float64 ndarray or None
        mrcal's board flatness deviation (``calobject_warp``), in the unit.
    cameramodel : mrcal.cameramodel or None
        The mrcal model with its optimisation inputs (mrcal backend).
    """

    backend: str
    model: str
    lensmodel: str | None
    image_size: tuple[int, int]
    K: NDArray[np.float64] | None
    dist: NDArray[np.float64] | None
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
    iterations: int = 1
    board_warp: NDArray[np.float64] | None = None
    cameramodel: object = field(default=None, repr=False)

    @property
    def n_views_used(self) -> int:
        return int(np.count_nonzero(self.view_used))

    def std_of(self, name: str) -> float:
        """1-sigma of the named intrinsic parameter (``"fx"``, ``"k1"``, ...)."""
        return float(self.param_std[self.param_names.index(name)])

    def value_of(self, name: str) -> float:
        """Value of the named intrinsic parameter."""
        return float(self.intrinsics[self.param_names.index(name)])

    def project(self, p_cam: NDArray) -> NDArray[np.float64]:
        """Project camera-frame points to pixels with the solved model.

        Parameters
        ----------
        p_cam : (..., 3) array_like
            Points in the camera frame (z forward).

        Returns
        -------
        (..., 2) float64 ndarray
            (x, y) pixels.
        """
        p_cam = np.asarray(p_cam, dtype=np.float64)
        flat = p_cam.reshape(-1, 3)
        if self.model == "fisheye":
            q, _ = cv2.fisheye.projectPoints(flat.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.dist)
        elif self.model == "pinhole":
            q, _ = cv2.projectPoints(flat, np.zeros(3), np.zeros(3), self.K, self.dist)
        else:
            import mrcal

            q = mrcal.project(flat, *self.cameramodel.intrinsics())
        return np.asarray(q, dtype=np.float64).reshape(p_cam.shape[:-1] + (2,))

    def unproject(self, q: NDArray) -> NDArray[np.float64]:
        """Unproject pixels to camera-frame rays ``(x, y, 1)`` with the solved model.

        Parameters
        ----------
        q : (..., 2) array_like
            (x, y) pixels.

        Returns
        -------
        (..., 3) float64 ndarray
            Rays scaled to z = 1.
        """
        q = np.asarray(q, dtype=np.float64)
        flat = q.reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        if self.model == "fisheye":
            xy = cv2.fisheye.undistortPoints(flat, self.K, self.dist, criteria=crit).reshape(-1, 2)
        elif self.model == "pinhole":
            xy = cv2.undistortPoints(flat, self.K, self.dist, criteria=crit).reshape(-1, 2)
        else:
            import mrcal

            v = mrcal.unproject(q.reshape(-1, 2), *self.cameramodel.intrinsics())
            xy = v[:, :2] / v[:, 2:3]
        return np.concatenate([xy, np.ones((len(xy), 1))], axis=1).reshape(q.shape[:-1] + (3,))


def uncertainty_pixels(image_size: tuple[int, int]) -> NDArray[np.float64]:
    """The pixels of :data:`UNCERTAINTY_POINTS` for an image of (width, height)."""
    w, h = image_size
    return np.array([[(w - 1) / 2, (h - 1) / 2], [0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], dtype=np.float64)
