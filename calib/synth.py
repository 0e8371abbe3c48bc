"""Synthetic checkerboard images with exact ground truth.

The renderer simulates the image of a planar checkerboard seen through an
OpenCV camera (pinhole ``K`` and OpenCV distortion coefficients), with the
physical order of image formation::

    scene radiance -> optical Gaussian blur -> pixel area (box) integration
                   -> illumination gain -> additive Gaussian noise -> quantisation

and returns the exact inner-corner positions (``cv2.projectPoints`` of the
object points) with the image.  It is the reference that the tests, the
accuracy benchmark and the demo measure corner accuracy against, to about a
thousandth of a pixel, so the noise-free image is computed to about 1e-6 of
the contrast (see :func:`render_board`, Notes).

Conventions
-----------
- Pixel coordinates are (x, y), x to the right, y down; integer values are
  pixel *centres*, so pixel ``(0, 0)`` covers ``[-0.5, 0.5]^2`` (OpenCV).
- The board plane is z = 0 of the board frame; inner corner
  ``(i_col, i_row)`` is at ``(i_col * square_size, i_row * square_size, 0)``
  and object points are in OpenCV's row-major order,
  ``index = i_row * cols + i_col``.
- Poses are ``rt_cam_board`` in OpenCV's convention (``rvec``, ``tvec``):
  ``p_cam = R(rvec) @ p_board + tvec``.
- Grey levels are in 8-bit units; 16-bit images are the same levels times 257.

Pipeline position: this module is test and benchmark infrastructure, outside
the detect -> refine -> calibrate -> report pipeline; none of those import it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy import special

__all__ = [
    "Board",
    "Camera",
    "SCENARIO_NAMES",
    "SyntheticImage",
    "board_in_view",
    "board_object_points",
    "choose_supersample",
    "illumination_gain",
    "make_scenario",
    "match_to_truth",
    "pose_looking_at",
    "project_points",
    "render_board",
    "render_calibration_set",
    "reorder_to_truth",
    "unproject_to_board",
    "undistort_points_exact",
]

_N_DIST = 12  # k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4, OpenCV order
_NEWTON_TOL_PX = 1e-10  # |distort(x) - x_d| at convergence, in pixels
_NEWTON_MAX_ITER = 60
_TAU_REACH = 8.5  # a step pre-blurred by G_tau is 0 / 1 to < 1e-17 beyond 8.5 tau
_KERNEL_REACH = 7.5  # truncation of the blur kernel, in sigmas (tail mass < 1e-13)
_BLOCK = 4  # output pixels per side of a classification block
_TILE = 256  # output pixels per side of a render tile


# --------------------------------------------------------------------------------------------
# Camera and board
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Camera:
    """An OpenCV camera: pinhole intrinsics, distortion and image size.

    Parameters
    ----------
    K : (3, 3) array_like
        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, focal lengths and principal
        point in pixels (integer values are pixel centres).  No skew.
    dist : (n,) array_like
        OpenCV distortion coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6[,
        s1, s2, s3, s4]]])``, n in {0, 4, 5, 8, 12}; stored as float64.
    image_size : (int, int)
        ``(width, height)`` in pixels.

    Notes
    -----
    The distortion must be invertible over the image (the distorted radius
    increasing with the undistorted one); pixels where the exact inverse does
    not converge render as background.
    """

    K: NDArray[np.float64]
    dist: NDArray[np.float64] = field(default_factory=lambda: np.zeros(5))
    image_size: tuple[int, int] = (640, 480)

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must have shape (3, 3); got {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ValueError("K must be finite")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"K must have positive fx = K[0, 0] and fy = K[1, 1]; got {K[0, 0]} and {K[1, 1]}")
        if K[0, 1] != 0 or K[1, 0] != 0 or not np.array_equal(K[2], [0.0, 0.0, 1.0]):
            raise ValueError(f"K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew); got {K.tolist()}")
        dist = np.array(self.dist, dtype=np.float64).ravel()
        if dist.size not in (0, 4, 5, 8, 12):
            raise ValueError(f"dist must have 0, 4, 5, 8 or 12 OpenCV coefficients; got {dist.size}")
        if not np.all(np.isfinite(dist)):
            raise ValueError("dist must be finite")
        try:
            width, height = (int(v) for v in self.image_size)
        except (TypeError, ValueError):
            raise ValueError(f"image_size must be (width, height) in pixels; got {self.image_size!r}") from None
        if (width, height) != tuple(self.image_size) or width < 8 or height < 8:
            raise ValueError(f"image_size must be two integers >= 8 (width, height); got {self.image_size!r}")
        K.setflags(write=False)
        dist.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "image_size", (width, height))

    @classmethod
    def from_fov(
        cls,
        image_size: tuple[int, int],
        hfov_deg: float,
        *,
        dist: Sequence[float] = (),
        fx_over_fy: float = 1.0,
        principal_offset: tuple[float, float] = (0.0, 0.0),
    ) -> "Camera":
        """Camera from its horizontal field of view.

        Parameters
        ----------
        image_size : (int, int)
            ``(width, height)`` in pixels.
        hfov_deg : float
            Horizontal field of view of the pinhole part, in degrees:
            ``fx = (width / 2) / tan(hfov / 2)``.
        dist : sequence of float
            OpenCV distortion coefficients (see :class:`Camera`).
        fx_over_fy : float
            Pixel aspect ratio; ``fy = fx / fx_over_fy``.
        principal_offset : (float, float)
            Principal point offset from the image centre
            ``((width - 1) / 2, (height - 1) / 2)``, in pixels.

        Examples
        --------
        >>> cam = Camera.from_fov((640, 480), 60.0, fx_over_fy=1.01, principal_offset=(3.0, -2.0))
        >>> print(np.round(cam.K, 2))
        [[554.26   0.   322.5 ]
         [  0.   548.77 237.5 ]
         [  0.     0.     1.  ]]
        """
        if not 0.0 < hfov_deg < 180.0:
            raise ValueError(f"hfov_deg must be in (0, 180) degrees; got {hfov_deg}")
        if not fx_over_fy > 0:
            raise ValueError(f"fx_over_fy must be > 0; got {fx_over_fy}")
        width, height = image_size
        fx = 0.5 * width / math.tan(math.radians(hfov_deg) / 2.0)
        fy = fx / fx_over_fy
        cx = 0.5 * (width - 1) + principal_offset[0]
        cy = 0.5 * (height - 1) + principal_offset[1]
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(K=K, dist=np.asarray(dist, dtype=np.float64), image_size=image_size)

    @property
    def width(self) -> int:
        """Image width in pixels."""
        return self.image_size[0]

    @property
    def height(self) -> int:
        """Image height in pixels."""
        return self.image_size[1]

    @property
    def dist_cv(self) -> NDArray[np.float64]:
        """Distortion coefficients for OpenCV calls (5 zeros when empty)."""
        return self.dist if self.dist.size else np.zeros(5)

    def __repr__(self) -> str:
        k = self.K
        return (
            f"Camera(fx={k[0, 0]:.3f}, fy={k[1, 1]:.3f}, cx={k[0, 2]:.3f}, cy={k[1, 2]:.3f}, "
            f"dist={np.round(self.dist, 6).tolist()}, image_size={self.image_size})"
        )


@dataclass(frozen=True)
class Board:
    """A checkerboard target.

    Parameters
    ----------
    pattern_size : (int, int)
        ``(cols, rows)`` of *inner* corners, as OpenCV's ``patternSize``;
        the board has ``(cols + 1) x (rows + 1)`` squares.
    square_size : float
        Side of a square, in board units (e.g. mm); > 0.
    margin : float
        Width of the white border around the squares, in squares; >= 0.
        OpenCV's detector needs a white border of about one square.

    Notes
    -----
    Square ``(a, b)`` (column a in 0..cols, row b in 0..rows) covers
    ``u in [(a - 1) s, a s]``, ``v in [(b - 1) s, b s]`` in the board frame
    and is black when ``a + b`` is even: the top-left square is black, as on
    OpenCV's printed pattern.  The squares cover
    ``[-s, cols s] x [-s, rows s]``; the white margin extends ``margin * s``
    beyond; beyond that is the background.
    """

    pattern_size: tuple[int, int] = (9, 6)
    square_size: float = 1.0
    margin: float = 1.0

    def __post_init__(self) -> None:
        try:
            cols, rows = (int(v) for v in self.pattern_size)
        except (TypeError, ValueError):
            raise ValueError(f"pattern_size must be two integers (cols, rows); got {self.pattern_size!r}") from None
        if (cols, rows) != tuple(self.pattern_size) or cols < 2 or rows < 2:
            raise ValueError(f"pattern_size must be two integers >= 2 (cols, rows); got {self.pattern_size!r}")
        square = float(self.square_size)
        if not (math.isfinite(square) and square > 0):
            raise ValueError(f"square_size must be a finite number > 0; got {self.square_size!r}")
        margin = float(self.margin)
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0 (in squares); got {self.margin!r}")
        object.__setattr__(self, "pattern_size", (cols, rows))
        object.__setattr__(self, "square_size", square)
        object.__setattr__(self, "margin", margin)

    @property
    def n_corners(self) -> int:
        """Number of inner corners, ``cols * rows``."""
        return self.pattern_size[0] * self.pattern_size[1]

    @property
    def object_points(self) -> NDArray[np.float64]:
        """(N, 3) inner corners in the board frame, OpenCV order."""
        return board_object_points(self.pattern_size, self.square_size)

    @property
    def centre(self) -> NDArray[np.float64]:
        """(3,) centre of the inner-corner grid (= centre of the squares), board units."""
        cols, rows = self.pattern_size
        return np.array([0.5 * (cols - 1), 0.5 * (rows - 1), 0.0]) * self.square_size

    def outline(self, n_per_side: int = 64) -> NDArray[np.float64]:
        """(4 n, 3) points along the outer boundary of the white margin, board units."""
        cols, rows = self.pattern_size
        s = self.square_size
        lo_u, hi_u = -s * (1 + self.margin), s * (cols + self.margin)
        lo_v, hi_v = -s * (1 + self.margin), s * (rows + self.margin)
        t = np.linspace(0.0, 1.0, n_per_side, endpoint=False)
        u = np.concatenate([lo_u + t * (hi_u - lo_u), np.full_like(t, hi_u), hi_u - t * (hi_u - lo_u), np.full_like(t, lo_u)])
        v = np.concatenate([np.full_like(t, lo_v), lo_v + t * (hi_v - lo_v), np.full_like(t, hi_v), hi_v - t * (hi_v - lo_v)])
        return np.stack([u, v, np.zeros_like(u)], axis=1)


def board_object_points(pattern_size: tuple[int, int], square_size: float) -> NDArray[np.float64]:
    """Inner-corner positions in the board frame, in OpenCV order.

    Parameters
    ----------
    pattern_size : (int, int)
        ``(cols, rows)`` of inner corners.
    square_size : float
        Square side, board units.

    Returns
    -------
    (cols * rows, 3) float64 ndarray
        ``p_board[i_row * cols + i_col] = (i_col * s, i_row * s, 0)``.

    Examples
    --------
    >>> board_object_points((3, 2), 10.0)[[0, 1, 3]]
    array([[ 0.,  0.,  0.],
           [10.,  0.,  0.],
           [ 0., 10.,  0.]])
    """
    board = Board(pattern_size, square_size)
    cols, rows = board.pattern_size
    i_row, i_col = np.mgrid[0:rows, 0:cols]
    p = np.zeros((cols * rows, 3))
    p[:, 0] = i_col.ravel() * board.square_size
    p[:, 1] = i_row.ravel() * board.square_size
    return p


# --------------------------------------------------------------------------------------------
# Exact camera model: forward, Jacobians, inverse
# --------------------------------------------------------------------------------------------


def _dist12(camera: Camera) -> NDArray[np.float64]:
    d = np.zeros(_N_DIST)
    d[: camera.dist.size] = camera.dist
    return d


def _distort(x, y, d):
    """OpenCV distortion of normalised coordinates and its Jacobian.

    Returns ``xd, yd, (dxd/dx, dxd/dy, dyd/dx, dyd/dy)``; terms whose
    coefficients are all zero are skipped (same result, faster).
    """
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d
    r2 = x * x + y * y
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d num / d r2
    if k4 or k5 or k6:
        den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
        rad = num / den
        drad = (dnum * den - num * dden) / (den * den)  # d rad / d r2
    else:
        rad, drad = num, dnum
    xrad = x * rad
    yrad = y * rad
    two_drad = 2.0 * drad
    cross = two_drad * x * y
    j00 = rad + two_drad * x * x
    j11 = rad + two_drad * y * y
    if p1 or p2:
        xy = x * y
        xd = xrad + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
        yd = yrad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
        tang = 2.0 * p1 * x + 2.0 * p2 * y
        j00 = j00 + 2.0 * p1 * y + 6.0 * p2 * x
        j11 = j11 + 6.0 * p1 * y + 2.0 * p2 * x
        j01 = cross + tang
        j10 = j01
    else:
        xd, yd = xrad, yrad
        j01 = j10 = cross
    if s1 or s2 or s3 or s4:
        r4 = r2 * r2
        xd = xd + s1 * r2 + s2 * r4
        yd = yd + s3 * r2 + s4 * r4
        prism_x = 2.0 * s1 + 4.0 * s2 * r2
        prism_y = 2.0 * s3 + 4.0 * s4 * r2
        j00 = j00 + prism_x * x
        j01 = j01 + prism_x * y
        j10 = j10 + prism_y * x
        j11 = j11 + prism_y * y
    return xd, yd, (j00, j01, j10, j11)


def _undistort_normalized(xd, yd, d, fx, fy, x0=None, y0=None):
    """Exact inverse of :func:`_distort` by Newton's method.

    Iterates until ``|distort(x) - x_d|`` is below ``_NEWTON_TOL_PX`` pixels
    (residual scaled by fx, fy) for every point; returns ``x, y, converged``
    and the distortion Jacobian at the solution (None without distortion).
    """
    xd = np.asarray(xd, dtype=np.float64)
    yd = np.asarray(yd, dtype=np.float64)
    x = np.array(xd if x0 is None else x0, dtype=np.float64)
    y = np.array(yd if y0 is None else y0, dtype=np.float64)
    if not np.any(d):
        return xd.copy(), yd.copy(), np.ones(xd.shape, bool), None
    shape = xd.shape
    x, y, xd_f, yd_f = x.ravel(), y.ravel(), xd.ravel(), yd.ravel()
    converged = np.zeros(x.size, bool)
    jac = np.full((4, x.size), np.nan)
    active = np.arange(x.size)
    for _ in range(_NEWTON_MAX_ITER):
        xa, ya = x[active], y[active]
        fxa, fya, (j00, j01, j10, j11) = _distort(xa, ya, d)
        rx = fxa - xd_f[active]
        ry = fya - yd_f[active]
        done = (np.abs(rx) * fx < _NEWTON_TOL_PX) & (np.abs(ry) * fy < _NEWTON_TOL_PX)
        converged[active[done]] = True
        jac[:, active[done]] = np.stack([j00[done], j01[done], j10[done], j11[done]])
        keep = ~done & np.isfinite(rx) & np.isfinite(ry)
        active, xa, ya, rx, ry = active[keep], xa[keep], ya[keep], rx[keep], ry[keep]
        j00, j01, j10, j11 = j00[keep], j01[keep], j10[keep], j11[keep]
        if active.size == 0:
            break
        det = j00 * j11 - j01 * j10
        x[active] = xa - (j11 * rx - j01 * ry) / det
        y[active] = ya - (-j10 * rx + j00 * ry) / det
    return x.reshape(shape), y.reshape(shape), converged.reshape(shape), tuple(j.reshape(shape) for j in jac)


def undistort_points_exact(q: NDArray, camera: Camera) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Normalised undistorted coordinates of pixels, by the exact inverse model.

    Parameters
    ----------
    q : (..., 2) array_like
        Pixel coordinates (x, y); integer values are pixel centres.
    camera : Camera

    Returns
    -------
    xy : (..., 2) float64 ndarray
        ``(x, y)`` with ``(x, y, 1)`` the ray direction in the camera frame,
        such that OpenCV's distortion of ``(x, y)`` times ``K`` gives back
        ``q`` to better than 1e-10 pixels (Newton's method run to
        convergence, not ``cv2.undistortPoints``' five fixed-point steps).
    converged : (...) bool ndarray
        False where the inverse does not exist or did not converge (the
        distortion folds over); ``xy`` is then meaningless.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (2,):
        raise ValueError(f"q must have shape (..., 2); got {q.shape}")
    fx, fy, cx, cy = camera.K[0, 0], camera.K[1, 1], camera.K[0, 2], camera.K[1, 2]
    x, y, ok, _ = _undistort_normalized((q[..., 0] - cx) / fx, (q[..., 1] - cy) / fy, _dist12(camera), fx, fy)
    return np.stack([x, y], axis=-1), ok


class _View:
    """Camera + pose, with the exact maps pixel <-> board plane used by the renderer."""

    def __init__(self, camera: Camera, rvec, tvec):
        self.camera = camera
        self.rvec = _as_vec3(rvec, "rvec")
        self.tvec = _as_vec3(tvec, "tvec")
        self.R = cv2.Rodrigues(self.rvec)[0]
        self.d = _dist12(camera)
        self.fx, self.fy = camera.K[0, 0], camera.K[1, 1]
        self.cx, self.cy = camera.K[0, 2], camera.K[1, 2]
        self.normal = self.R[:, 2]
        self.plane_offset = float(self.normal @ self.tvec)

    def to_board(self, qx, qy, x0=None, y0=None):
        """Exact board-plane (u, v) of pixels; also the normalised ray, validity and distortion Jacobian."""
        xd = (qx - self.cx) / self.fx
        yd = (qy - self.cy) / self.fy
        xn, yn, ok, jac = _undistort_normalized(xd, yd, self.d, self.fx, self.fy, x0, y0)
        n = self.normal
        den = n[0] * xn + n[1] * yn + n[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = self.plane_offset / den
        ok = ok & np.isfinite(lam) & (lam > 0)
        lam = np.where(ok, lam, 0.0)
        px = lam * xn - self.tvec[0]
        py = lam * yn - self.tvec[1]
        pz = lam - self.tvec[2]
        R = self.R
        u = R[0, 0] * px + R[1, 0] * py + R[2, 0] * pz
        v = R[0, 1] * px + R[1, 1] * py + R[2, 1] * pz
        return u, v, xn, yn, ok, jac

    def grad_board(self, u, v, jac=None):
        """Gradients of u and v with respect to the pixel (x, y), from the forward model.

        Returns ``(du/dx, du/dy, dv/dx, dv/dy)`` (board units per pixel) and
        the Jacobian of the normalised undistorted coordinates with respect
        to the pixel, ``(dxn/dqx, dxn/dqy, dyn/dqx, dyn/dqy)``.  ``jac`` is the
        distortion Jacobian at the point when already known (from Newton).
        """
        R, t = self.R, self.tvec
        X = R[0, 0] * u + R[0, 1] * v + t[0]
        Y = R[1, 0] * u + R[1, 1] * v + t[1]
        Z = R[2, 0] * u + R[2, 1] * v + t[2]
        xn, yn = X / Z, Y / Z
        # d(xn, yn)/d(u, v)
        n00 = (R[0, 0] - xn * R[2, 0]) / Z
        n01 = (R[0, 1] - xn * R[2, 1]) / Z
        n10 = (R[1, 0] - yn * R[2, 0]) / Z
        n11 = (R[1, 1] - yn * R[2, 1]) / Z
        if jac is None:
            _, _, jac = _distort(xn, yn, self.d)
        d00, d01, d10, d11 = jac
        # dq/d(xn, yn) = diag(fx, fy) D ; its inverse gives d(xn, yn)/dq
        det_d = d00 * d11 - d01 * d10
        i00 = d11 / det_d / self.fx
        i01 = -d01 / det_d / self.fy
        i10 = -d10 / det_d / self.fx
        i11 = d00 / det_d / self.fy
        # d(u, v)/d(xn, yn) = inverse of N
        det_n = n00 * n11 - n01 * n10
        m00, m01, m10, m11 = n11 / det_n, -n01 / det_n, -n10 / det_n, n00 / det_n
        gu_x = m00 * i00 + m01 * i10
        gu_y = m00 * i01 + m01 * i11
        gv_x = m10 * i00 + m11 * i10
        gv_y = m10 * i01 + m11 * i11
        return (gu_x, gu_y, gv_x, gv_y), (i00, i01, i10, i11)


def _as_vec3(value, name: str) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size != 3 or arr.ndim > 2:
        raise ValueError(f"{name} must have 3 elements (shape (3,), (3, 1) or (1, 3)); got shape {arr.shape}")
    arr = arr.reshape(3)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {arr.tolist()}")
    return arr


def project_points(p_board: NDArray, camera: Camera, rvec, tvec) -> NDArray[np.float64]:
    """Pixel positions of board-frame points, by ``cv2.projectPoints``.

    Parameters
    ----------
    p_board : (N, 3) array_like
        Points in the board frame, board units.
    camera : Camera
    rvec, tvec : (3,) array_like
        ``rt_cam_board`` (OpenCV convention).

    Returns
    -------
    (N, 2) float64 ndarray
        (x, y) pixel coordinates; integer values are pixel centres.
    """
    p_board = np.asarray(p_board, dtype=np.float64)
    if p_board.ndim != 2 or p_board.shape[1] != 3:
        raise ValueError(f"p_board must have shape (N, 3); got {p_board.shape}")
    q, _ = cv2.projectPoints(
        p_board.reshape(-1, 1, 3), _as_vec3(rvec, "rvec"), _as_vec3(tvec, "tvec"), camera.K, camera.dist_cv
    )
    return q.reshape(-1, 2).astype(np.float64)


def unproject_to_board(q: NDArray, camera: Camera, rvec, tvec) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Board-plane points seen at given pixels: the renderer's exact inverse map.

    Parameters
    ----------
    q : (..., 2) array_like
        Pixel coordinates (x, y); integer values are pixel centres.
    camera : Camera
    rvec, tvec : (3,) array_like
        ``rt_cam_board``.

    Returns
    -------
    p_board : (..., 3) float64 ndarray
        ``(u, v, 0)`` in board units: the intersection of the pixel's ray
        with the board plane z = 0, so that ``project_points(p_board)``
        returns ``q`` (to ~1e-10 px).
    valid : (...) bool ndarray
        False where the ray misses the plane (parallel or behind the
        camera) or the distortion cannot be inverted.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (2,):
        raise ValueError(f"q must have shape (..., 2); got {q.shape}")
    view = _View(camera, rvec, tvec)
    u, v, _, _, ok, _ = view.to_board(q[..., 0], q[..., 1])
    return np.stack([u, v, np.zeros_like(u)], axis=-1), ok


# --------------------------------------------------------------------------------------------
# Poses
# --------------------------------------------------------------------------------------------


def _rotation_about(axis, angle_rad: float) -> NDArray[np.float64]:
    axis = np.asarray(axis, dtype=np.float64)
    return cv2.Rodrigues(axis / np.linalg.norm(axis) * angle_rad)[0]


def pose_looking_at(
    board: Board,
    camera: Camera,
    *,
    distance: float,
    tilt_deg: float = 0.0,
    tilt_axis_deg: float = 0.0,
    roll_deg: float = 0.0,
    shift_px: tuple[float, float] = (0.0, 0.0),
    face_camera: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pose that puts the board's centre on a chosen pixel's ray.

    Parameters
    ----------
    board : Board
    camera : Camera
    distance : float
        Distance from the camera centre to the board centre (the centre of
        the squares), board units; > 0.
    tilt_deg : float
        Angle between the board normal and the optical axis (or, with
        `face_camera`, the line of sight to the board centre), degrees: the
        board is rotated by this angle about an axis in its plane through
        its centre.
    tilt_axis_deg : float
        Direction of that axis in the board plane, degrees from the board's
        x axis (0: tilt about the board's x axis, top edge away from the
        camera for positive tilt; 90: about its y axis).
    roll_deg : float
        In-plane rotation of the board about the optical axis (or the line
        of sight), degrees, positive clockwise in the image (x right, y down).
    shift_px : (float, float)
        Pixel offset of the board centre's image from the principal point;
        the exact (distorted) ray through ``(cx, cy) + shift_px`` is used.
    face_camera : bool
        Tilt and roll relative to the line of sight instead of the optical
        axis, so an off-centre board is seen as obliquely as a centred one
        (an off-centre board with ``face_camera=False`` is seen at up to
        tilt + field angle).

    Returns
    -------
    rvec, tvec : (3,) float64 ndarray
        ``rt_cam_board``: ``p_cam = R(rvec) p_board + tvec``.  With all
        angles 0 the board's axes are the camera's (x right, y down, normal
        along the optical axis); with `face_camera` its normal is along the
        line of sight instead.

    Notes
    -----
    ``R = R_face @ R_roll @ R_tilt``: ``R_tilt`` rotates by ``-tilt`` about
    ``(cos a, sin a, 0)``, ``R_roll`` by ``roll`` about z, and ``R_face``
    is the identity, or with `face_camera` the smallest rotation taking the
    optical axis to the line of sight.

    Examples
    --------
    >>> cam = Camera.from_fov((640, 480), 60.0)
    >>> board = Board((9, 6), 25.0)
    >>> rvec, tvec = pose_looking_at(board, cam, distance=500.0)
    >>> q = project_points(board.centre[None], cam, rvec, tvec)
    >>> print(np.round(q - cam.K[:2, 2], 9) + 0.0)
    [[0. 0.]]
    """
    if not (math.isfinite(distance) and distance > 0):
        raise ValueError(f"distance must be a finite number > 0 (board units); got {distance!r}")
    a = math.radians(tilt_axis_deg)
    R_tilt = _rotation_about([math.cos(a), math.sin(a), 0.0], -math.radians(tilt_deg)) if tilt_deg else np.eye(3)
    R_roll = _rotation_about([0.0, 0.0, 1.0], math.radians(roll_deg)) if roll_deg else np.eye(3)
    q = np.array([camera.K[0, 2] + shift_px[0], camera.K[1, 2] + shift_px[1]])
    xy, ok = undistort_points_exact(q, camera)
    if not ok:
        raise ValueError(f"shift_px {tuple(shift_px)} points to a pixel where the distortion cannot be inverted")
    ray = np.array([xy[0], xy[1], 1.0]) / math.hypot(xy[0], xy[1], 1.0)
    axis = np.cross([0.0, 0.0, 1.0], ray)
    angle = math.atan2(float(np.linalg.norm(axis)), float(ray[2]))
    R_face = _rotation_about(axis, angle) if face_camera and angle > 0 else np.eye(3)
    R = R_face @ R_roll @ R_tilt
    p_centre = distance * ray
    tvec = p_centre - R @ board.centre
    rvec = np.asarray(cv2.Rodrigues(R)[0], dtype=np.float64).reshape(3)
    return rvec, tvec


def board_in_view(board: Board, camera: Camera, rvec, tvec, *, clearance_px: float = 0.0) -> bool:
    """Whether the whole board, white margin included, is inside the image.

    Parameters
    ----------
    board : Board
    camera : Camera
    rvec, tvec : (3,) array_like
        ``rt_cam_board``.
    clearance_px : float
        Minimum distance from the margin's outer boundary to the image
        border ``[-0.5, width - 0.5] x [-0.5, height - 0.5]``, in pixels.

    Returns
    -------
    bool
        True when every point of the margin's outer boundary (sampled
        densely, so curved images under distortion count) is in front of
        the camera and at least ``clearance_px`` inside the image, and the
        distortion is invertible there.
    """
    p = board.outline(128)
    R = cv2.Rodrigues(_as_vec3(rvec, "rvec"))[0]
    z = p @ R[2] + _as_vec3(tvec, "tvec")[2]
    if np.any(z <= 0):
        return False
    q = project_points(p, camera, rvec, tvec)
    w, h = camera.image_size
    inside = (
        (q[:, 0] >= -0.5 + clearance_px)
        & (q[:, 0] <= w - 0.5 - clearance_px)
        & (q[:, 1] >= -0.5 + clearance_px)
        & (q[:, 1] <= h - 0.5 - clearance_px)
    )
    if not np.all(inside):
        return False
    # The projection must be the invertible branch of the distortion.
    p_back, ok = unproject_to_board(q, camera, rvec, tvec)
    return bool(np.all(ok) and np.allclose(p_back[:, :2], p[:, :2], atol=1e-6 * board.square_size))


# --------------------------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------------------------


class _Scene:
    """The board's piecewise-constant radiance in the board frame.

    The radiance is constant on the cells of the rectangular grid of lines
    ``u = U[a]`` and ``v = V[b]`` (square edges and the margin's outer
    edge), so near any junction ``(U[a], V[b])`` it is exactly

        c00 + (c10 - c00) H(u - U) + (c01 - c00) H(v - V) + d11 H(u - U) H(v - V)

    with ``cij`` the levels of the four cells around the junction and
    ``d11 = c11 - c10 - c01 + c00``.  ``table[a, b]`` holds
    ``(c00, c10, c01, c11)``.
    """

    def __init__(self, board: Board, black: float, white: float, background: float):
        cols, rows = board.pattern_size
        s = board.square_size
        m = board.margin * s
        self.s, self.cols, self.rows = s, cols, rows
        self.black, self.white, self.background = black, white, background
        self.u_lo, self.u_hi = -s - m, cols * s + m
        self.v_lo, self.v_hi = -s - m, rows * s + m
        self.U = np.unique(np.concatenate([[-s - m, cols * s + m], s * np.arange(-1, cols + 1)]))
        self.V = np.unique(np.concatenate([[-s - m, rows * s + m], s * np.arange(-1, rows + 1)]))
        spacing = min(np.diff(self.U).min(), np.diff(self.V).min())
        eps = 1e-6 * spacing
        Ug, Vg = np.meshgrid(self.U, self.V, indexing="ij")
        self.table = np.stack(
            [
                self.level(Ug - eps, Vg - eps),
                self.level(Ug + eps, Vg - eps),
                self.level(Ug - eps, Vg + eps),
                self.level(Ug + eps, Vg + eps),
            ],
            axis=-1,
        )

    def level(self, u, v):
        """Radiance (8-bit grey level) at board points (u, v)."""
        s = self.s
        in_margin = (u >= self.u_lo) & (u <= self.u_hi) & (v >= self.v_lo) & (v <= self.v_hi)
        in_squares = (u >= -s) & (u <= self.cols * s) & (v >= -s) & (v <= self.rows * s)
        with np.errstate(invalid="ignore"):
            a = np.floor(u / s)
            b = np.floor(v / s)
            black = np.mod(a + b, 2.0) == 0.0  # square (a + 1, b + 1): black when a + b is even
        out = np.where(in_margin, self.white, self.background)
        return np.where(in_squares & black, self.black, out)

    @staticmethod
    def nearest(lines, x):
        """Index of the line value nearest to each x (lines sorted)."""
        i = np.clip(np.searchsorted(lines, x), 1, len(lines) - 1)
        lo, hi = i - 1, i
        with np.errstate(invalid="ignore"):
            take_hi = np.abs(lines[hi] - x) < np.abs(x - lines[lo])
        near = np.where(take_hi, hi, lo)
        return near


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


def _bvn_cdf(h, k, rho):
    """Standard bivariate normal CDF P(X < h, Y < k), corr(X, Y) = rho, via Owen's T."""
    h = np.where(h == 0.0, 1e-15, h)
    k = np.where(k == 0.0, 1e-15, k)
    rho = np.clip(rho, -1.0 + 1e-12, 1.0 - 1e-12)  # parallel edges only in degenerate views
    s = np.sqrt(1.0 - rho * rho)
    a_h = (k - rho * h) / (h * s)
    a_k = (h - rho * k) / (k * s)
    out = 0.5 * (special.ndtr(h) + special.ndtr(k)) - special.owens_t(h, a_h) - special.owens_t(k, a_k)
    return out - np.where(h * k < 0.0, 0.5, 0.0)


def choose_supersample(blur_sigma: float) -> int:
    """Default sub-samples per pixel side for a blur, ``max(4, ceil(3 / blur_sigma))``.

    Parameters
    ----------
    blur_sigma : float
        Optical blur, pixels; > 0.

    Returns
    -------
    int
        k such that the sample spacing ``1 / k`` is at most a third of the
        blur (``blur_sigma * k >= 3``) and at least 4 samples per side; with
        the renderer's pre-filter (see :func:`render_board`, Notes) the
        discretisation error is then below ~1e-7 of the contrast.

    Examples
    --------
    >>> choose_supersample(1.0), choose_supersample(0.5), choose_supersample(2.0)
    (4, 6, 4)
    """
    if not (math.isfinite(blur_sigma) and blur_sigma > 0):
        raise ValueError(f"blur_sigma must be > 0 pixels to choose a supersampling; got {blur_sigma!r}")
    return max(4, math.ceil(3.0 / blur_sigma - 1e-9))


class _Renderer:
    """Noise-free rendering of one view (see render_board, Notes).

    Work is organised in blocks of ``_BLOCK x _BLOCK`` output pixels: the
    exact map and local model are evaluated at every block centre; a block
    whose centre is farther than ``B / sqrt(2) + reach + block_slack_px``
    from every line that changes the level is constant.  In the other
    ("band") blocks each sample's distances to the lines are predicted by a
    second-order expansion about the block centre; samples predicted
    farther than ``reach + sample_slack_px`` from every line take the level
    there, the others are evaluated exactly.
    """

    def __init__(self, view: _View, scene: _Scene, blur_sigma: float, k: int, *,
                 block_slack_px: float = 1.0, sample_slack_px: float = 0.3):
        self.view, self.scene, self.k = view, scene, k
        self.h = 1.0 / k  # sample spacing, output pixels
        if blur_sigma > 0:
            self.tau = min(self.h, blur_sigma / 2.0)  # analytic pre-blur of the samples
            self.sigma_rest = math.sqrt(blur_sigma**2 - self.tau**2)
        else:
            self.tau = 0.5 * self.h
            self.sigma_rest = 0.0
        self.reach = _TAU_REACH * self.tau  # samples farther than this from a line are exact constants
        self.halo = math.ceil(_KERNEL_REACH * self.sigma_rest + 1.0)  # kernel half-width, output pixels
        self.pad = _BLOCK * math.ceil(self.halo / _BLOCK)
        self.block_slack_px = block_slack_px
        self.sample_slack_px = sample_slack_px
        self._kernels: NDArray[np.float64] | None = None

    # --- exact map and local junction model ---

    def _local(self, qx, qy, x0=None, y0=None, *, far_squares: float = 1.0):
        """Exact board map and the junction model at pixels (any array shape).

        Points more than ``far_squares`` squares outside the outermost lines
        count as far from every line: there the first-order distance
        ``(u - U) / |grad u|`` is not a distance (near the plane's horizon
        both terms diverge and their ratio does not).
        """
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # invalid points are masked by ok
            return self._local_unchecked(qx, qy, x0, y0, far_squares)

    def _local_unchecked(self, qx, qy, x0, y0, far_squares):
        view, scene = self.view, self.scene
        u, v, xn, yn, ok, jac = view.to_board(qx, qy, x0, y0)
        if jac is not None:  # identity where the inverse failed (those points are masked anyway)
            jac = tuple(np.where(ok, j, float(i in (0, 3))) for i, j in enumerate(jac))
        (gux, guy, gvx, gvy), jinv = view.grad_board(np.where(ok, u, 0.0), np.where(ok, v, 0.0), jac)
        norm_u = np.hypot(gux, guy)
        norm_v = np.hypot(gvx, gvy)
        a = scene.nearest(scene.U, u)
        b = scene.nearest(scene.V, v)
        far = far_squares * scene.s
        with np.errstate(invalid="ignore"):
            d_u = (u - scene.U[a]) / norm_u  # signed distance to the nearest u-line, pixels
            d_v = (v - scene.V[b]) / norm_v
            d_u = np.where((u < scene.U[0] - far) | (u > scene.U[-1] + far), np.copysign(np.inf, d_u), d_u)
            d_v = np.where((v < scene.V[0] - far) | (v > scene.V[-1] + far), np.copysign(np.inf, d_v), d_v)
        colours = scene.table[a, b]  # (..., 4): c00 c10 c01 c11
        colours = np.where(ok[..., None], colours, scene.background)
        rho = (gux * gvx + guy * gvy) / (norm_u * norm_v)
        return dict(u=u, v=v, xn=xn, yn=yn, ok=ok, a=a, b=b, d_u=np.where(ok, d_u, np.inf),
                    d_v=np.where(ok, d_v, np.inf), norm_u=norm_u, norm_v=norm_v, colours=colours, rho=rho,
                    jinv=jinv, grad=(gux, guy, gvx, gvy))

    @staticmethod
    def _hessians(grad, ok, spacing: float):
        """Hessians of u and v by central differences of their exact gradients on a 2-D grid.

        Returns ``((uxx, uxy, uyy), (vxx, vxy, vyy))``, zero where a grid
        neighbour is invalid (only beyond the board plane's horizon).
        """
        bad = ~ok
        for axis in (0, 1):
            bad = bad | np.roll(~ok, 1, axis) | np.roll(~ok, -1, axis)
        out = []
        for gx, gy in (grad[:2], grad[2:]):
            gx = np.where(ok, gx, 0.0)
            gy = np.where(ok, gy, 0.0)
            hxx = np.gradient(gx, spacing, axis=1)
            hxy = 0.5 * (np.gradient(gx, spacing, axis=0) + np.gradient(gy, spacing, axis=1))
            hyy = np.gradient(gy, spacing, axis=0)
            out.append(tuple(np.where(bad | ~np.isfinite(hh), 0.0, hh) for hh in (hxx, hxy, hyy)))
        return tuple(out)

    def _curved_distance(self, d, gx, gy, norm, hess):
        """Second-order effective distance of a sample to a curved edge, pixels.

        For ``w = u - U`` with gradient ``g`` and Hessian ``H`` (image
        coordinates), ``P(w(q + tau Z) > 0)``, Z standard normal in 2-D, is
        to second order in tau ``Phi(d_eff / tau)`` with

            d_eff = d + (H_nn d^2 + H_tt tau^2) / (2 |g|),   d = w / |g|,

        ``n = g / |g|`` the unit normal and ``t`` the tangent: the ``H_nn``
        term turns the first-order distance into the true one, the ``H_tt``
        term is the edge's curvature seen through the pre-blur.
        """
        hxx, hxy, hyy = hess
        nx, ny = gx / norm, gy / norm
        h_nn = nx * nx * hxx + 2.0 * nx * ny * hxy + ny * ny * hyy
        h_tt = ny * ny * hxx - 2.0 * nx * ny * hxy + nx * nx * hyy
        with np.errstate(invalid="ignore", over="ignore"):
            corr = (h_nn * d * d + h_tt * self.tau**2) / (2.0 * norm)
        active = (np.abs(d) < self.reach + 1.0) & np.isfinite(corr)
        out = np.array(d, dtype=np.float64)
        out[active] += corr[active]
        return out

    def _values(self, loc, hess_u, hess_v):
        """Scene pre-blurred by the isotropic Gaussian G_tau, from the local model."""
        c00, c10, c01, c11 = np.moveaxis(loc["colours"], -1, 0)
        gux, guy, gvx, gvy = loc["grad"]
        tau = self.tau
        hu = self._curved_distance(loc["d_u"], gux, guy, loc["norm_u"], hess_u) / tau
        hv = self._curved_distance(loc["d_v"], gvx, gvy, loc["norm_v"], hess_v) / tau
        phi_u = special.ndtr(hu)
        phi_v = special.ndtr(hv)
        d11 = c11 - c10 - c01 + c00
        both = phi_u * phi_v
        corner = (d11 != 0.0) & (np.abs(hu) < _TAU_REACH) & (np.abs(hv) < _TAU_REACH)
        if np.any(corner):
            both[corner] = _bvn_cdf(hu[corner], hv[corner], loc["rho"][corner])
        self._check_isolated(loc)
        return c00 + (c10 - c00) * phi_u + (c01 - c00) * phi_v + d11 * both

    def _check_isolated(self, loc):
        """Raise when a second line that changes the level is within reach (local model invalid)."""
        scene = self.scene
        eps = 1e-6 * scene.s
        loc = {key: np.ravel(loc[key]) for key in ("u", "v", "d_u", "d_v", "a", "b", "norm_u", "norm_v")}
        for name, lines, d, idx, norm in (
            ("u", scene.U, loc["d_u"], loc["a"], loc["norm_u"]),
            ("v", scene.V, loc["d_v"], loc["b"], loc["norm_v"]),
        ):
            near = np.nonzero(np.abs(d) < self.reach)[0]
            if near.size == 0:
                continue
            # the neighbouring line on the far side of the point from its nearest line
            nb = idx[near] + np.where(d[near] > 0, 1, -1)
            exists = (nb >= 0) & (nb < len(lines))
            near, nb = near[exists], nb[exists]
            gap_px = np.abs(lines[nb] - lines[idx[near]]) / norm[near]
            close = gap_px - np.abs(d[near]) < self.reach
            if not np.any(close):
                continue
            near, nb, gap_px = near[close], nb[close], gap_px[close]
            other = loc["v"][near] if name == "u" else loc["u"][near]
            if name == "u":
                changes = scene.level(lines[nb] - eps, other) != scene.level(lines[nb] + eps, other)
            else:
                changes = scene.level(other, lines[nb] - eps) != scene.level(other, lines[nb] + eps)
            if np.any(changes):
                raise ValueError(
                    f"board edges are only {float(gap_px[changes].min()):.2f} px apart in the image "
                    f"(lines of constant {name}); the renderer needs >= {2 * self.reach:.2f} px: use bigger "
                    "squares in the image, a wider margin, or a larger supersample"
                )

    # --- classification blocks ---

    def classify_blocks(self, x_first: int, y_first: int, nbx: int, nby: int):
        """Local model at the centres of blocks of _BLOCK x _BLOCK output pixels.

        Block (iy, ix) covers pixels x in [x_first + ix B, x_first + (ix + 1) B).
        Returns the ``_local`` dict on the (nby, nbx) grid, with ``level``
        (the level at the centre), ``band`` (True: needs samples) and the
        Hessians ``hess_u``, ``hess_v``.
        """
        B = _BLOCK
        cx = x_first + B * np.arange(nbx) + 0.5 * (B - 1)
        cy = y_first + B * np.arange(nby) + 0.5 * (B - 1)
        qx, qy = np.meshgrid(cx, cy)
        loc = self._local(qx, qy, far_squares=2.0)
        scene = self.scene
        c00, c10, c01, c11 = np.moveaxis(loc["colours"], -1, 0)
        thr = B / math.sqrt(2.0) + self.reach + self.block_slack_px
        near_u = np.abs(loc["d_u"]) < thr
        near_v = np.abs(loc["d_v"]) < thr
        pos_u = loc["d_u"] > 0
        pos_v = loc["d_v"] > 0
        # a line matters if the level changes across it on a side of the other line the block touches
        change_u_lo, change_u_hi = c10 != c00, c11 != c01
        change_v_lo, change_v_hi = c01 != c00, c11 != c10
        rel_u = np.where(near_v, change_u_lo | change_u_hi, np.where(pos_v, change_u_hi, change_u_lo))
        rel_v = np.where(near_u, change_v_lo | change_v_hi, np.where(pos_u, change_v_hi, change_v_lo))
        loc["band"] = (near_u & rel_u) | (near_v & rel_v)
        loc["level"] = np.where(loc["ok"], scene.level(loc["u"], loc["v"]), scene.background)
        loc["hess_u"], loc["hess_v"] = self._hessians(loc["grad"], loc["ok"], float(B))
        return loc

    def band_samples(self, blk, gy, gx, x_first: int, y_first: int):
        """Sample values (n, Bk, Bk) of band blocks (gy, gx) of the block grid ``blk``."""
        B, k = _BLOCK, self.k
        Bk = B * k
        scene = self.scene
        n = gy.size
        off = (np.arange(Bk) + 0.5) / k - 0.5 - 0.5 * (B - 1)  # sample offsets from the block centre
        dx = np.broadcast_to(off[None, None, :], (n, Bk, Bk))
        dy = np.broadcast_to(off[None, :, None], (n, Bk, Bk))

        def at(key):
            return blk[key][gy, gx][:, None, None]

        # second-order prediction of u, v at the samples
        preds = []
        for (gxk, gyk), hess in ((("gux", "guy"), blk["hess_u"]), (("gvx", "gvy"), blk["hess_v"])):
            hxx, hxy, hyy = (hh[gy, gx][:, None, None] for hh in hess)
            preds.append(at(gxk) * dx + at(gyk) * dy + 0.5 * (hxx * dx * dx + 2.0 * hxy * dx * dy + hyy * dy * dy))
        u_pred = at("u") + preds[0]
        v_pred = at("v") + preds[1]
        limit = self.reach + self.sample_slack_px
        near = np.zeros((n, Bk, Bk), bool)
        for lines, idx_key, pred, norm_key in ((scene.U, "a", u_pred, "norm_u"), (scene.V, "b", v_pred, "norm_v")):
            idx = blk[idx_key][gy, gx]
            norm = at(norm_key)
            for step in (-1, 0, 1):
                line = lines[np.clip(idx + step, 0, len(lines) - 1)][:, None, None]
                near |= np.abs(pred - line) < limit * norm
        vals = scene.level(u_pred, v_pred)
        iy_s = np.nonzero(near)
        if iy_s[0].size:
            i_blk = iy_s[0]
            qx = x_first + gx[i_blk] * B + 0.5 * (B - 1) + dx[iy_s]
            qy = y_first + gy[i_blk] * B + 0.5 * (B - 1) + dy[iy_s]
            j00, j01, j10, j11 = (j[gy, gx][i_blk] for j in blk["jinv"])
            x0 = blk["xn"][gy, gx][i_blk] + j00 * dx[iy_s] + j01 * dy[iy_s]
            y0 = blk["yn"][gy, gx][i_blk] + j10 * dx[iy_s] + j11 * dy[iy_s]
            loc = self._local(qx, qy, x0, y0)
            hess_u = tuple(hh[gy, gx][i_blk] for hh in blk["hess_u"])
            hess_v = tuple(hh[gy, gx][i_blk] for hh in blk["hess_v"])
            vals[iy_s] = self._values(loc, hess_u, hess_v)
        return vals

    # --- separable blur + box kernel ---

    def phase_kernels(self) -> NDArray[np.float64]:
        """(k, 2 T + 1) blur+box kernel per sample phase, summing to 1 over all phases.

        Sample phase j of pixel ``p + t`` sits at ``p + t + c_j``,
        ``c_j = (j + 0.5) / k - 0.5``; its weight in output pixel p is
        ``K(t + c_j)``, ``K(x) = Phi((x + 1/2) / sigma') - Phi((x - 1/2) / sigma')``
        (the Gaussian convolved with the unit box), entry ``t + T``.
        """
        if self._kernels is None:
            k, T = self.k, self.halo
            c = (np.arange(k) + 0.5) / k - 0.5
            x = np.arange(-T, T + 1)[None, :] + c[:, None]
            if self.sigma_rest > 0:
                s = self.sigma_rest
                w = special.ndtr((x + 0.5) / s) - special.ndtr((x - 0.5) / s)
                w[np.abs(x) > 0.5 + _KERNEL_REACH * s] = 0.0
            else:
                w = (np.abs(x) < 0.5).astype(np.float64)
            self._kernels = w / w.sum()
        return self._kernels

    def _blur_box(self, a: NDArray[np.float64], th: int, tw: int) -> NDArray[np.float64]:
        """Output pixels (th, tw) from samples ``a`` of the tile plus its pad, separably.

        Each axis is a sum over the k sample phases of a (2 T + 1)-tap
        correlation at output resolution (a decimating convolution).
        """
        k, pad, T = self.k, self.pad, self.halo
        kern = self.phase_kernels()
        n_rows = (th + 2 * pad) * k
        n_cols = tw + 2 * pad
        a = a[:n_rows, : n_cols * k]
        rows = np.zeros((n_rows, n_cols))
        for j in range(k):
            rows += cv2.filter2D(np.ascontiguousarray(a[:, j::k]), -1, kern[j][None, :], anchor=(T, 0),
                                 borderType=cv2.BORDER_REFLECT)
        rows = np.ascontiguousarray(rows[:, pad : pad + tw])
        out = np.zeros((th + 2 * pad, tw))
        for j in range(k):
            out += cv2.filter2D(np.ascontiguousarray(rows[j::k]), -1, kern[j][:, None], anchor=(0, T),
                                borderType=cv2.BORDER_REFLECT)
        return out[pad : pad + th]

    def render(self) -> NDArray[np.float64]:
        """Noise-free, gain-free image (H, W) float64, 8-bit grey levels."""
        width, height = self.view.camera.image_size
        B, k, pad = _BLOCK, self.k, self.pad
        Bk = B * k
        nbx_all = math.ceil(width / B) + 2 * pad // B
        nby_all = math.ceil(height / B) + 2 * pad // B  # global block (iy, ix) starts at pixel (iy B - pad, ix B - pad)
        out = np.empty((height, width))
        for ty0 in range(0, height, _TILE):
            th = min(_TILE, height - ty0)
            by0 = ty0 // B
            by1 = (ty0 + th + 2 * pad + B - 1) // B
            # the strip of blocks under this row of tiles, one more block row each side so that the
            # Hessians' central differences are those of the whole grid
            s0, s1 = max(by0 - 1, 0), min(by1 + 1, nby_all)
            y_first = s0 * B - pad
            blk = self.classify_blocks(-pad, y_first, nbx_all, s1 - s0)
            blk["gux"], blk["guy"], blk["gvx"], blk["gvy"] = blk["grad"]
            r0 = by0 - s0
            level = blk["level"][r0 : r0 + by1 - by0]
            band = blk["band"][r0 : r0 + by1 - by0]
            for tx0 in range(0, width, _TILE):
                tw = min(_TILE, width - tx0)
                bx0 = tx0 // B
                bx1 = (tx0 + tw + 2 * pad + B - 1) // B
                lv = level[:, bx0:bx1]
                bd = band[:, bx0:bx1]
                if not bd.any() and np.all(lv == lv.flat[0]):
                    out[ty0 : ty0 + th, tx0 : tx0 + tw] = lv.flat[0]
                    continue
                nby, nbx = lv.shape
                a4 = np.empty((nby, Bk, nbx, Bk))
                a4[...] = lv[:, None, :, None]
                iy, ix = np.nonzero(bd)
                if iy.size:
                    a4[iy, :, ix, :] = self.band_samples(blk, iy + r0, ix + bx0, -pad, y_first)
                out[ty0 : ty0 + th, tx0 : tx0 + tw] = self._blur_box(a4.reshape(nby * Bk, nbx * Bk), th, tw)
        return out


# --------------------------------------------------------------------------------------------
# Public rendering API
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SyntheticImage:
    """A rendered board with its exact ground truth and rendering parameters.

    Attributes
    ----------
    image : (H, W) uint8 or uint16 ndarray
        The simulated photo (16-bit: grey levels times 257).
    image_float : (H, W) float64 ndarray
        The noise-free image before noise and quantisation (illumination
        gain applied), in the units of ``image`` (8-bit levels, or times 257
        for 16-bit).
    corners : (N, 2) float64 ndarray
        Ground-truth inner corners, (x, y) pixels, integer values pixel
        centres: ``cv2.projectPoints(object_points, rvec, tvec, K, dist)``,
        in OpenCV's row-major object-point order.
    object_points : (N, 3) float64 ndarray
        Inner corners in the board frame, board units.
    camera : Camera
    board : Board
    rvec, tvec : (3,) float64 ndarray
        ``rt_cam_board`` (OpenCV convention), tvec in board units.
    blur_sigma : float
        Optical Gaussian blur, output pixels.
    noise_sigma : float
        Additive Gaussian noise, 8-bit grey levels.
    black, white, background : float
        Radiance levels of the black squares, the white squares and margin,
        and the scene beyond the margin, 8-bit grey levels, before the gain.
    illumination : (float, float, float)
        ``(gx, gy, vignetting)`` of :func:`illumination_gain`.
    illumination_gain : (N,) float64 ndarray
        The gain at each ground-truth corner (the local black and white
        levels there are ``black * gain`` and ``white * gain``).
    bit_depth : int
        8 or 16.
    supersample : int
        Samples per pixel side used by the renderer.
    name : str
        Scenario name, or "" for a direct render.
    """

    image: NDArray
    image_float: NDArray[np.float64]
    corners: NDArray[np.float64]
    object_points: NDArray[np.float64]
    camera: Camera
    board: Board
    rvec: NDArray[np.float64]
    tvec: NDArray[np.float64]
    blur_sigma: float
    noise_sigma: float
    black: float
    white: float
    background: float
    illumination: tuple[float, float, float]
    illumination_gain: NDArray[np.float64]
    bit_depth: int
    supersample: int
    name: str = ""

    @property
    def pattern_size(self) -> tuple[int, int]:
        """``(cols, rows)`` of inner corners."""
        return self.board.pattern_size


def illumination_gain(x, y, image_size: tuple[int, int], illumination=(0.0, 0.0, 0.0)) -> NDArray[np.float64]:
    """Multiplicative gain field of the renderer.

    Parameters
    ----------
    x, y : array_like
        Pixel coordinates (broadcast together).
    image_size : (int, int)
        ``(width, height)`` in pixels.
    illumination : (float, float, float)
        ``(gx, gy, vignetting)``.

    Returns
    -------
    float64 ndarray
        ``1 + gx X + gy Y + vignetting (X^2 + Y^2) / 2`` with
        ``X = (x - (W - 1) / 2) / (W / 2)`` and
        ``Y = (y - (H - 1) / 2) / (H / 2)``, the position relative to the
        image centre in half-widths and half-heights.  So ``gx = 0.3`` is a
        gain rising linearly from 0.7 at the left border to 1.3 at the right
        one (+-30%), and ``vignetting = -0.2`` darkens the image corners by
        20% (the mid-sides by 10%).

    Examples
    --------
    >>> print(illumination_gain([-0.5, 319.5, 639.5], 239.5, (640, 480), (0.3, 0.0, 0.0)))
    [0.7 1.  1.3]
    """
    gx, gy, gv = _check_illumination(illumination)
    w, h = image_size
    X = (np.asarray(x, dtype=np.float64) - 0.5 * (w - 1)) / (0.5 * w)
    Y = (np.asarray(y, dtype=np.float64) - 0.5 * (h - 1)) / (0.5 * h)
    return 1.0 + gx * X + gy * Y + 0.5 * gv * (X * X + Y * Y)


def _check_illumination(illumination) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in illumination)
    except (TypeError, ValueError):
        raise ValueError(f"illumination must be three numbers (gx, gy, vignetting); got {illumination!r}") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"illumination must be three finite numbers (gx, gy, vignetting); got {illumination!r}")
    return vals


def _check_level(value, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a grey level in [0, 255] (8-bit units); got {value!r}") from None
    if not (0.0 <= out <= 255.0):
        raise ValueError(f"{name} must be a grey level in [0, 255] (8-bit units); got {value!r}")
    return out


def render_board(
    camera: Camera,
    rvec,
    tvec,
    board: Board,
    *,
    blur_sigma: float = 1.0,
    noise_sigma: float = 2.0,
    black: float = 30.0,
    white: float = 220.0,
    background: float | None = None,
    illumination: tuple[float, float, float] = (0.0, 0.0, 0.0),
    bit_depth: int = 8,
    supersample: int | None = None,
    rng: int | np.random.Generator | None = None,
    name: str = "",
) -> SyntheticImage:
    """Render a checkerboard photo with exact ground truth.

    Parameters
    ----------
    camera : Camera
        Intrinsics, distortion and image size.
    rvec, tvec : (3,) array_like
        ``rt_cam_board``: ``p_cam = R(rvec) p_board + tvec`` (tvec in board
        units), as ``cv2.solvePnP`` returns.
    board : Board
        Pattern, square size and white margin.
    blur_sigma : float
        Standard deviation of the isotropic Gaussian optical blur, in output
        pixels; >= 0 (0 needs an explicit ``supersample >= 16``).
    noise_sigma : float
        Standard deviation of the additive Gaussian noise, in 8-bit grey
        levels (times 257 for 16-bit output); >= 0.
    black, white : float
        Radiance of the black squares and of the white squares and margin,
        8-bit grey levels in [0, 255].
    background : float, optional
        Radiance beyond the margin, 8-bit grey levels; default
        ``0.35 * white``.
    illumination : (float, float, float)
        ``(gx, gy, vignetting)`` of the multiplicative gain field
        :func:`illumination_gain`, applied after blur and pixel integration.
        ``(0.3, 0, 0)`` is a +-30% left-to-right gradient.
    bit_depth : {8, 16}
        Output ``uint8``, or ``uint16`` with every level times 257.
    supersample : int, optional
        Samples per output-pixel side, k; default
        :func:`choose_supersample` ``(blur_sigma)`` (4 for blur >= 0.75 px).
    rng : int or numpy.random.Generator, optional
        Noise source: a Generator, or a seed for ``np.random.default_rng``;
        None means seed 0, so renders are reproducible by default.
    name : str
        Label stored in the result.

    Returns
    -------
    SyntheticImage
        The image, its noise-free float version, the ground-truth corners
        (``cv2.projectPoints`` of the object points) and all parameters.

    Raises
    ------
    TypeError
        If `camera` or `board` is not a :class:`Camera` / :class:`Board`.
    ValueError
        On an invalid argument (the message names it), or when two board
        edges come closer than ``17 tau`` pixels in the image (4.25 px for
        k = 4; squares or margin too small for the local model).

    Notes
    -----
    The image is

    .. math:: I(p) = g(p) \\int L(y)\\, (G_\\sigma * \\Pi)(p - y)\\, dy + n

    with ``L`` the radiance seen along each ray (checker, margin,
    background), ``G_sigma`` the optical blur, ``Pi`` the unit pixel box,
    ``g`` the gain field and ``n`` the noise, then rounded and clipped.

    Point-sampling the binary scene and blurring it, the textbook approach,
    snaps every edge to the sample grid (an error of up to ``1 / (2k)``
    pixels on axis-aligned edges).  Instead the blur is split as
    ``G_sigma = G_tau * G_sigma'`` with ``tau = min(1 / k, sigma / 2)`` and
    ``sigma'^2 = sigma^2 - tau^2``:

    1. At ``k x k`` sample points per pixel, at offsets
       ``(j + 0.5) / k - 0.5``, the scene pre-blurred by ``G_tau`` is
       evaluated *analytically*.  Each sample is mapped to the board plane by
       the exact inverse camera model (Newton's method on the OpenCV
       distortion to 1e-10 px, then the ray-plane intersection); near an
       edge the pre-blurred step is ``Phi(d / tau)``, with ``d`` the signed
       distance in pixels to the nearest square edge, from the exact board
       coordinates, the Jacobian of the forward model and a second-order
       term for the edge's curvature and the perspective's non-uniform scale
       (``d + (H_nn d^2 + H_tt tau^2) / (2 |grad u|)``, H the Hessian of the
       board coordinate); near a corner it is the bivariate normal CDF
       ``Phi2(d_u / tau, d_v / tau; rho)`` of the two edges (``rho`` the
       cosine of the angle between their normals, so perspective-skewed
       corners are exact), via Owen's T.
    2. The samples are weighted by the sampled kernel ``(G_sigma' * Pi)``
       (separable: differences of normal CDFs) and summed per output pixel,
       as k phase-wise correlations per axis.

    Both factors of step 2 are smooth, so its Riemann sum is accurate to
    ``exp(-2 pi^2 tau^2 sigma'^2 / ((tau^2 + sigma'^2) h^2))`` of the
    contrast (h = 1/k; ~3e-9 with ``tau = h``).  What remains is the local
    model of step 1 over a few ``tau``, exact to third order in ``tau / R``
    (R the radius of curvature of the edges, or the perspective's scale
    length, in pixels).  Measured: against the closed form of a
    fronto-parallel board the error is < 1e-7 grey levels; on a strongly
    distorted, tilted board k = 4 and k = 8 differ by ~1e-3 grey levels
    (1e-5 px of edge position); a straight-edge fit on such a render puts
    the edge within 1e-6 px of the projected truth once the physical shift
    of a blurred curved edge, ``kappa (sigma^2 + 1/12) / 2`` towards its
    centre of curvature, is allowed for.  That shift is physics and *is*
    reproduced; ``corners`` (``cv2.projectPoints``) are the intersections of
    the edge curves, which is what a perfect detector should return.

    Work is done in tiles of 256 x 256 output pixels plus a halo of
    ``7.5 sigma' + 1`` pixels, on blocks of 4 x 4 pixels: a block whose
    centre is farther than ``8.5 tau`` plus its half-diagonal plus 1 px from
    every edge takes the constant level exactly (no samples), and within the
    other blocks only samples predicted within ``8.5 tau + 0.3`` px of an edge
    are mapped exactly.  Memory stays bounded (~30 MB) for any image size;
    a 5-megapixel board renders in a few seconds.

    With ``blur_sigma = 0`` the result is the pixel-box integral of the
    scene pre-blurred by ``G_tau``, ``tau = 1 / (2k)``: an approximation
    whose edges are smoothed over ``~1 / k`` pixels.

    Examples
    --------
    >>> cam = Camera.from_fov((160, 120), 60.0)
    >>> board = Board((4, 3), 10.0, margin=1.0)
    >>> rvec, tvec = pose_looking_at(board, cam, distance=150.0, tilt_deg=20.0)
    >>> shot = render_board(cam, rvec, tvec, board, noise_sigma=0.0, rng=1)
    >>> shot.image.shape, shot.image.dtype, shot.corners.shape
    ((120, 160), dtype('uint8'), (12, 2))
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a calib.synth.Camera; got {type(camera).__name__}")
    if not isinstance(board, Board):
        raise TypeError(f"board must be a calib.synth.Board; got {type(board).__name__}")
    view = _View(camera, rvec, tvec)
    blur_sigma = float(blur_sigma)
    if not (math.isfinite(blur_sigma) and blur_sigma >= 0):
        raise ValueError(f"blur_sigma must be a finite number >= 0 (pixels); got {blur_sigma!r}")
    noise_sigma = float(noise_sigma)
    if not (math.isfinite(noise_sigma) and noise_sigma >= 0):
        raise ValueError(f"noise_sigma must be a finite number >= 0 (grey levels); got {noise_sigma!r}")
    black = _check_level(black, "black")
    white = _check_level(white, "white")
    background = 0.35 * white if background is None else _check_level(background, "background")
    illumination = _check_illumination(illumination)
    if bit_depth not in (8, 16) or isinstance(bit_depth, bool):
        raise ValueError(f"bit_depth must be 8 or 16; got {bit_depth!r}")
    if supersample is None:
        if blur_sigma == 0:
            raise ValueError("supersample must be given (>= 16) when blur_sigma is 0")
        k = choose_supersample(blur_sigma)
    else:
        if isinstance(supersample, bool) or int(supersample) != supersample or supersample < 1:
            raise ValueError(f"supersample must be an integer >= 1; got {supersample!r}")
        k = int(supersample)
        if blur_sigma == 0 and k < 16:
            raise ValueError(f"supersample must be >= 16 when blur_sigma is 0; got {k}")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(0 if rng is None else rng)

    scene = _Scene(board, black, white, background)
    clean = _Renderer(view, scene, blur_sigma, k).render()
    w, h = camera.image_size
    scale = 257.0 if bit_depth == 16 else 1.0
    image_float = clean
    if any(illumination):
        image_float *= illumination_gain(np.arange(w)[None, :], np.arange(h)[:, None], camera.image_size,
                                         illumination)
    if scale != 1.0:
        image_float *= scale
    if noise_sigma > 0:
        noisy = rng.normal(0.0, noise_sigma * scale, image_float.shape)
        noisy += image_float
    else:
        noisy = image_float.copy()
    top = 65535.0 if bit_depth == 16 else 255.0
    np.rint(noisy, out=noisy)
    np.clip(noisy, 0.0, top, out=noisy)
    image = noisy.astype(np.uint16 if bit_depth == 16 else np.uint8)
    del noisy

    p_board = board.object_points
    corners = project_points(p_board, camera, view.rvec, view.tvec)
    gain_c = illumination_gain(corners[:, 0], corners[:, 1], camera.image_size, illumination)
    return SyntheticImage(
        image=image,
        image_float=image_float,
        corners=corners,
        object_points=p_board,
        camera=camera,
        board=board,
        rvec=view.rvec.copy(),
        tvec=view.tvec.copy(),
        blur_sigma=blur_sigma,
        noise_sigma=noise_sigma,
        black=black,
        white=white,
        background=background,
        illumination=illumination,
        illumination_gain=gain_c,
        bit_depth=bit_depth,
        supersample=k,
        name=name,
    )


# --------------------------------------------------------------------------------------------
# Scenarios
# --------------------------------------------------------------------------------------------

SCENARIO_NAMES: tuple[str, ...] = (
    "frontal",
    "tilted",
    "blur2",
    "noisy",
    "barrel",
    "lowcontrast",
    "small",
    "5mp",
    "sharp",
    "sharp05",
)
"""Names accepted by :func:`make_scenario`."""

_SQUARE_MM = 25.0


def _scenario_camera(image_size, hfov_deg, dist=(), offset=(3.7, -2.6)) -> Camera:
    # fx != fy and an off-centre principal point, so that a swapped x/y shows
    return Camera.from_fov(image_size, hfov_deg, dist=dist, fx_over_fy=1.01, principal_offset=offset)


def _distance_for_square(camera: Camera, board: Board, square_px: float) -> float:
    return float(camera.K[0, 0] * board.square_size / square_px)


# name -> (image size, hfov, dist, square px, tilt, tilt axis, roll, shift, render kwargs)
_SCENARIOS: dict[str, dict] = {
    "frontal": dict(size=(640, 480), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=44.0,
                    tilt=8.0, axis=30.0, roll=3.0, shift=(4.0, 6.0), render={}),
    "tilted": dict(size=(1280, 960), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=60.0,
                   tilt=62.0, axis=80.0, roll=4.0, shift=(0.0, 0.0), render={}),
    "blur2": dict(size=(640, 480), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=44.0,
                  tilt=12.0, axis=120.0, roll=-5.0, shift=(-3.0, 2.0), render=dict(blur_sigma=2.0)),
    "noisy": dict(size=(640, 480), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=44.0,
                  tilt=10.0, axis=60.0, roll=6.0, shift=(2.0, -4.0), render=dict(noise_sigma=7.0)),
    "barrel": dict(size=(1280, 960), hfov=90.0, dist=(-0.35, 0.12, 4e-4, -3e-4, -0.015), square_px=None,
                   fill=0.80, tilt=15.0, axis=45.0, roll=2.0, shift=(0.0, 0.0), render={}),
    "lowcontrast": dict(size=(640, 480), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=44.0,
                        tilt=15.0, axis=-30.0, roll=-3.0, shift=(0.0, 0.0),
                        render=dict(black=90.0, white=140.0, illumination=(0.3, -0.15, 0.0))),
    "small": dict(size=(640, 480), hfov=60.0, dist=(-0.05, 0.01, 0.0, 0.0), square_px=12.0,
                  tilt=20.0, axis=10.0, roll=7.0, shift=(-60.0, 40.0), render={}),
    "5mp": dict(size=(2592, 1944), hfov=60.0, dist=(-0.12, 0.05, 2e-4, -1e-4), square_px=160.0,
                tilt=25.0, axis=135.0, roll=-4.0, shift=(30.0, -20.0), render={}),
    # Sharp focus, edges within a degree of the pixel rows and columns: where
    # the pixel area (not a Gaussian) shapes the edge profile.  The
    # non-integer square size puts the corners at many sub-pixel phases.
    "sharp": dict(size=(640, 480), hfov=60.0, dist=(-0.01, 0.0, 0.0, 0.0), square_px=43.37,
                  tilt=1.0, axis=30.0, roll=0.4, shift=(0.3, 0.7), render=dict(blur_sigma=0.8, noise_sigma=1.5)),
    "sharp05": dict(size=(640, 480), hfov=60.0, dist=(-0.01, 0.0, 0.0, 0.0), square_px=41.71,
                    tilt=0.5, axis=-60.0, roll=-0.3, shift=(-0.4, 0.2), render=dict(blur_sigma=0.55, noise_sigma=1.5)),
}


def make_scenario(name: str, *, seed: int = 0) -> SyntheticImage:
    """Render one of the named benchmark scenarios.

    Parameters
    ----------
    name : str
        One of :data:`SCENARIO_NAMES`:

        ``"frontal"``
            640x480, hfov 60 deg, mild barrel (k1 = -0.05), squares ~44 px,
            tilt 8 deg; blur 1 px, noise 2 levels, levels 30 / 220.
        ``"tilted"``
            1280x960, tilted 62 deg about an axis 80 deg from the board's x
            axis: squares ~60 px along it, ~28 px across.
        ``"blur2"``
            as frontal with blur sigma 2 px.
        ``"noisy"``
            as frontal with noise sigma 7 grey levels.
        ``"barrel"``
            1280x960, hfov 90 deg, k1 = -0.35, k2 = 0.12, k3 = -0.015 and
            small tangential terms; the board spans ~80% of the width so
            its lines visibly curve.
        ``"lowcontrast"``
            levels 90 / 140 with a +-30% horizontal and +-15% vertical
            illumination gradient.
        ``"small"``
            squares ~12 px, off-centre.
        ``"5mp"``
            2592x1944, squares ~160 px, tilt 25 deg, k1 = -0.12, k2 = 0.05.
        ``"sharp"``
            sharp focus: 640x480, blur 0.8 px, noise 1.5 levels, edges within
            a degree of the pixel rows and columns (tilt 1 deg, roll 0.4 deg,
            k1 = -0.01), squares 43.37 px so that the corners fall at many
            sub-pixel phases.
        ``"sharp05"``
            as sharp with blur 0.55 px, squares 41.71 px, tilt 0.5 deg.

        All use a (9, 6) board of 25 mm squares with a one-square margin,
        ``fx / fy = 1.01`` and a principal point (+3.7, -2.6) px from the
        image centre; the whole board and margin are in the image and
        ``cv2.findChessboardCorners`` finds every one of them.
    seed : int
        Noise seed.

    Returns
    -------
    SyntheticImage
        With ``name`` set.
    """
    if name not in _SCENARIOS:
        raise ValueError(f"name must be one of {', '.join(SCENARIO_NAMES)}; got {name!r}")
    spec = _SCENARIOS[name]
    camera = _scenario_camera(spec["size"], spec["hfov"], spec["dist"])
    board = Board((9, 6), _SQUARE_MM, margin=1.0)
    if spec["square_px"] is not None:
        distance = _distance_for_square(camera, board, spec["square_px"])
    else:  # board (squares + margin) spanning a fraction of the image width, pinhole estimate
        cols = board.pattern_size[0]
        width_board = board.square_size * (cols + 1 + 2 * board.margin)
        distance = camera.K[0, 0] * width_board / (spec["fill"] * camera.width)
    rvec, tvec = pose_looking_at(board, camera, distance=distance, tilt_deg=spec["tilt"],
                                 tilt_axis_deg=spec["axis"], roll_deg=spec["roll"], shift_px=spec["shift"])
    return render_board(camera, rvec, tvec, board, rng=seed, name=name, **spec["render"])


_MAX_ATTEMPTS = 400


def _squares_regular(board: Board, camera: Camera, rvec, tvec, *, min_px: float = 10.0) -> bool:
    """Whether every projected grid step is >= min_px and >= 0.4 of the median step."""
    cols, rows = board.pattern_size
    q = project_points(board.object_points, camera, rvec, tvec).reshape(rows, cols, 2)
    steps = np.concatenate([
        np.linalg.norm(np.diff(q, axis=0), axis=-1).ravel(),
        np.linalg.norm(np.diff(q, axis=1), axis=-1).ravel(),
    ])
    return bool(steps.min() >= max(min_px, 0.4 * np.median(steps)))


def render_calibration_set(
    n_views: int,
    *,
    camera: Camera | None = None,
    board: Board | None = None,
    seed: int = 0,
    blur_sigma: float = 1.0,
    noise_sigma: float = 2.0,
    max_tilt_deg: float = 50.0,
    **render_kwargs,
) -> list[SyntheticImage]:
    """Render views of a board with a realistic spread of poses, for calibration.

    Parameters
    ----------
    n_views : int
        Number of views, >= 1.
    camera : Camera, optional
        Default: 1280x960, hfov 80 deg, ``fx / fy = 1.01``, principal point
        (+3.7, -2.6) px off centre, barrel distortion
        ``(-0.30, 0.09, 3e-4, -2e-4, -0.01)``.
    board : Board, optional
        Default: (9, 6) inner corners, 25 mm squares, one-square margin.
    seed : int
        Seed of the poses and of the noise (view i uses ``seed`` and ``i``).
    blur_sigma, noise_sigma : float
        As :func:`render_board`.
    max_tilt_deg : float
        Largest tilt; tilts are drawn uniformly in ``[0, max_tilt_deg]``.
    **render_kwargs
        Passed on to :func:`render_board` (``black``, ``white``,
        ``illumination``, ``bit_depth``, ...).

    Returns
    -------
    list of SyntheticImage
        ``n_views`` views, named ``"view00"``, ``"view01"``, ...

    Notes
    -----
    View i aims the board centre at one of nine anchors (centre, the four
    corners, the four mid-sides of the image, in a shuffled cycle), at a
    distance where the board spans 35-65% of the image width, with a random
    tilt axis and roll (+-20 deg); tilts are relative to the line of sight
    (see :func:`pose_looking_at`).  A pose is accepted when the whole board
    and margin are inside the image with a clearance of ``4 blur + 3``
    pixels and no grid step is below 10 px or 0.4 of the median step;
    otherwise it is redrawn, the anchor drifting towards the centre.
    """
    if isinstance(n_views, bool) or int(n_views) != n_views or n_views < 1:
        raise ValueError(f"n_views must be an integer >= 1; got {n_views!r}")
    if not (0.0 <= max_tilt_deg < 85.0):
        raise ValueError(f"max_tilt_deg must be in [0, 85) degrees; got {max_tilt_deg!r}")
    if camera is None:
        camera = _scenario_camera((1280, 960), 80.0, (-0.30, 0.09, 3e-4, -2e-4, -0.01))
    if board is None:
        board = Board((9, 6), _SQUARE_MM, margin=1.0)
    rng = np.random.default_rng(seed)
    w, h = camera.image_size
    cols, rows = board.pattern_size
    width_board = board.square_size * (cols + 1 + 2 * board.margin)
    anchors = np.array([[0, 0], [-1, -1], [1, -1], [-1, 1], [1, 1], [0, -1], [0, 1], [-1, 0], [1, 0]], float)
    order = np.concatenate([rng.permutation(len(anchors)) for _ in range(n_views // len(anchors) + 1)])
    clearance = 4.0 * blur_sigma + 3.0
    views = []
    for i_view in range(int(n_views)):
        anchor = anchors[order[i_view]]
        for attempt in range(_MAX_ATTEMPTS):
            fill = rng.uniform(0.35, 0.65)
            distance = camera.K[0, 0] * width_board / (fill * w)
            tilt = rng.uniform(0.0, max_tilt_deg)
            axis = rng.uniform(0.0, 180.0)
            roll = rng.uniform(-20.0, 20.0)
            reach = (1.0 - fill) * (1.0 - attempt / _MAX_ATTEMPTS)  # drift towards the centre on retries
            shift = anchor * np.array([0.5 * w, 0.5 * h]) * reach + rng.normal(0.0, 0.02, 2) * [w, h]
            rvec, tvec = pose_looking_at(board, camera, distance=distance, tilt_deg=tilt, tilt_axis_deg=axis,
                                         roll_deg=roll, shift_px=tuple(shift), face_camera=True)
            if board_in_view(board, camera, rvec, tvec, clearance_px=clearance) and _squares_regular(
                board, camera, rvec, tvec
            ):
                break
        else:  # pragma: no cover - the last attempts are centred, moderately sized boards
            raise RuntimeError("could not place the board in the image")
        views.append(render_board(camera, rvec, tvec, board, blur_sigma=blur_sigma, noise_sigma=noise_sigma,
                                  rng=np.random.default_rng([seed, i_view]), name=f"view{i_view:02d}",
                                  **render_kwargs))
    return views


# --------------------------------------------------------------------------------------------
# Matching detections to the ground truth
# --------------------------------------------------------------------------------------------


def _grid_orderings(pattern_size: tuple[int, int]) -> list[NDArray[np.intp]]:
    """Index permutations of the corner grid that map it onto itself."""
    cols, rows = pattern_size
    idx = np.arange(cols * rows).reshape(rows, cols)
    grids = [idx, idx[::-1, :], idx[:, ::-1], idx[::-1, ::-1]]
    if cols == rows:
        grids += [g.T for g in grids]
    return [g.ravel() for g in grids]


def reorder_to_truth(detected: NDArray, truth: NDArray, pattern_size: tuple[int, int]) -> NDArray[np.float64]:
    """Reorder detected corners to the ground truth's grid order.

    Parameters
    ----------
    detected : (N, 2) or (N, 1, 2) array_like
        Corners in a detector's order (OpenCV may start the grid at any of
        its corners), (x, y) pixels.
    truth : (N, 2) array_like
        Ground truth in OpenCV object-point order (``SyntheticImage.corners``).
    pattern_size : (int, int)
        ``(cols, rows)`` of inner corners, N = cols * rows.

    Returns
    -------
    (N, 2) float64 ndarray
        ``detected`` permuted by the grid symmetry (identity, row reversal,
        column reversal, both; for square patterns also the transposes) with
        the smallest RMS distance to ``truth`` over the corners that are
        finite (NaN rows, corners a detector could not place, stay NaN).
    """
    board = Board(pattern_size, 1.0)
    n = board.n_corners
    q = np.asarray(detected, dtype=np.float64)
    if q.shape not in ((n, 2), (n, 1, 2)):
        raise ValueError(f"detected must have shape ({n}, 2) or ({n}, 1, 2) for pattern_size {pattern_size}; got {q.shape}")
    q = q.reshape(n, 2)
    t = np.asarray(truth, dtype=np.float64)
    if t.shape != (n, 2):
        raise ValueError(f"truth must have shape ({n}, 2) for pattern_size {pattern_size}; got {t.shape}")
    best, best_rms = q, np.inf
    for perm in _grid_orderings(board.pattern_size):
        # detected[perm] puts the detected corner that sits at grid index perm[i] into slot i
        cand = q[perm]
        d2 = np.sum((cand - t) ** 2, axis=1)
        rms = float(np.sqrt(np.mean(d2[np.isfinite(d2)]))) if np.isfinite(d2).any() else np.inf
        if rms < best_rms:
            best, best_rms = cand, rms
    return best


def match_to_truth(detected: NDArray, truth: NDArray, pattern_size: tuple[int, int]) -> NDArray[np.float64]:
    """Per-corner errors of detected corners against the ground truth.

    Parameters
    ----------
    detected : (N, 2) or (N, 1, 2) array_like
        Detected corners in any grid order, (x, y) pixels.
    truth : (N, 2) array_like
        Ground truth (``SyntheticImage.corners``).
    pattern_size : (int, int)
        ``(cols, rows)`` of inner corners.

    Returns
    -------
    (N, 2) float64 ndarray
        ``reorder_to_truth(detected, truth, pattern_size) - truth``, in
        pixels, in the ground truth's order.

    Examples
    --------
    >>> truth = np.array([[0., 0.], [1., 0.], [0., 1.], [1., 1.]])
    >>> detected = truth[::-1] + 0.01
    >>> print(match_to_truth(detected, truth, (2, 2)))
    [[0.01 0.01]
     [0.01 0.01]
     [0.01 0.01]
     [0.01 0.01]]
    """
    return reorder_to_truth(detected, truth, pattern_size) - np.asarray(truth, dtype=np.float64)
