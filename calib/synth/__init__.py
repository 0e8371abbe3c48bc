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

Modules
-------
- :mod:`calib.synth.camera` -- :class:`Camera`, the exact distortion inverse,
  :func:`project_points`, :func:`unproject_to_board`;
- :mod:`calib.synth.board` -- :class:`Board`, :func:`board_object_points`;
- :mod:`calib.synth.poses` -- :func:`pose_looking_at`, :func:`board_in_view`;
- :mod:`calib.synth.renderer` -- :func:`render_board`,
  :class:`SyntheticImage`, :func:`illumination_gain`,
  :func:`choose_supersample`;
- :mod:`calib.synth.scenarios` -- :func:`make_scenario`,
  :data:`SCENARIO_NAMES`, :func:`render_calibration_set`;
- :mod:`calib.synth.matching` -- :func:`reorder_to_truth`,
  :func:`match_to_truth`.

Imports point one way: camera and board at the bottom, then poses, the
renderer, and the scenarios on top; matching needs only the board.  This
package re-exports the public names only; private helpers are imported from
their module.

Pipeline position: this package is test and benchmark infrastructure, outside
the detect -> refine -> calibrate -> report pipeline; none of those import it.
"""

from calib.synth.board import Board, board_object_points
from calib.synth.camera import Camera, project_points, undistort_points_exact, unproject_to_board
from calib.synth.matching import match_to_truth, reorder_to_truth
from calib.synth.poses import board_in_view, pose_looking_at
from calib.synth.renderer import SyntheticImage, choose_supersample, illumination_gain, render_board
from calib.synth.scenarios import SCENARIO_NAMES, WIDE_ANGLE_DIST, make_scenario, render_calibration_set

__all__ = [
    "Board",
    "Camera",
    "SCENARIO_NAMES",
    "WIDE_ANGLE_DIST",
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
