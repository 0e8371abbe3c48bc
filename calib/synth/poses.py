"""Board poses: aiming the board at a pixel, and checking that it is in view.

:func:`pose_looking_at` builds the pose that puts the board's centre on a
chosen pixel's (exact, distorted) ray at a given distance, tilt and roll;
:func:`board_in_view` checks that the whole board and its white margin are
inside the image, on the invertible branch of the distortion;
``_squares_regular`` is the grid-step check of calibration-set poses.

Conventions
-----------
- Poses are ``rt_cam_board`` in OpenCV's convention (``rvec``, ``tvec``):
  ``p_cam = R(rvec) @ p_board + tvec``, ``tvec`` in board units.
- Pixel coordinates are (x, y), x to the right, y down; integer values are
  pixel centres; ``shift_px`` is relative to the principal point.
- Angles are in degrees.

Layering: above :mod:`calib.synth.camera` and :mod:`calib.synth.board`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.synth.board import Board
from calib.synth.camera import Camera, _as_vec3, project_points, undistort_points_exact, unproject_to_board

__all__ = [
    "board_in_view",
    "pose_looking_at",
]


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


def _squares_regular(board: Board, camera: Camera, rvec, tvec, *, min_px: float = 10.0) -> bool:
    """Whether every projected grid step is >= min_px and >= 0.4 of the median step."""
    cols, rows = board.pattern_size
    q = project_points(board.object_points, camera, rvec, tvec).reshape(rows, cols, 2)
    steps = np.concatenate([
        np.linalg.norm(np.diff(q, axis=0), axis=-1).ravel(),
        np.linalg.norm(np.diff(q, axis=1), axis=-1).ravel(),
    ])
    return bool(steps.min() >= max(min_px, 0.4 * np.median(steps)))
