"""Camera model: OpenCV pinhole intrinsics and distortion, its exact inverse, projection.

:class:`Camera` holds the pinhole matrix ``K``, the OpenCV distortion
coefficients and the image size.  :func:`project_points` is
``cv2.projectPoints``; :func:`undistort_points_exact` inverts the distortion
by Newton's method to 1e-10 px (not ``cv2.undistortPoints``' five fixed-point
steps) and :func:`unproject_to_board` intersects the pixels' rays with the
board plane.  ``_View`` (a camera and a pose) holds the exact maps
pixel <-> board plane and their Jacobians, which the renderer evaluates at
every sample.

Conventions
-----------
- Pixel coordinates are (x, y), x to the right, y down; integer values are
  pixel *centres*, so pixel ``(0, 0)`` covers ``[-0.5, 0.5]^2`` (OpenCV).
- Normalised (undistorted) coordinates ``(x, y)`` are the ray direction
  ``(x, y, 1)`` in the camera frame; distortion coefficients are in OpenCV's
  order ``k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4``.
- Poses are ``rt_cam_board`` in OpenCV's convention (``rvec``, ``tvec``):
  ``p_cam = R(rvec) @ p_board + tvec``, with ``tvec`` and board points in
  board units (those of the square size, e.g. mm); the board plane is
  z = 0 of the board frame.

Layering: the bottom of :mod:`calib.synth`, with :mod:`calib.synth.board`;
it imports nothing from the package.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Camera",
    "project_points",
    "undistort_points_exact",
    "unproject_to_board",
]

_N_DIST = 12  # k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4, OpenCV order
_NEWTON_TOL_PX = 1e-10  # |distort(x) - x_d| at convergence, in pixels
_NEWTON_MAX_ITER = 60


# --------------------------------------------------------------------------------------------
# Camera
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

