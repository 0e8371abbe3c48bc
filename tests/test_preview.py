"""The report's undistorted preview: the remap through the fitted lens makes the board's lines straight."""

from __future__ import annotations

import cv2
import numpy as np

from calib.calibrate.lens import Lens
from calib.report.preview import choose_views, pinhole_for, preview_jpeg, undistort_thumbnail


def _bow_px(corners: np.ndarray, pattern=(9, 6)) -> float:
    """Largest distance of a corner from the straight line through its row's first and last corner, px."""
    cols, rows = pattern
    grid = corners.reshape(rows, cols, 2)
    worst = 0.0
    for line in list(grid) + list(grid.transpose(1, 0, 2)):
        a, b = line[0], line[-1]
        d = (b - a) / np.linalg.norm(b - a)
        off = np.abs((line - a) @ np.array([-d[1], d[0]]))
        worst = max(worst, float(off.max()))
    return worst


def _corners(image):
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    ok, c = cv2.findChessboardCorners(gray, (9, 6))
    assert ok
    c = cv2.cornerSubPix(gray, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3))
    return c.reshape(-1, 2).astype(np.float64)


def test_undistorted_board_lines_are_straight():
    from calib.synth import Board, Camera, render_board

    K = np.array([[520.0, 0.0, 322.0], [0.0, 518.0, 238.0], [0.0, 0.0, 1.0]])
    dist = np.array([-0.32, 0.12, 0.0, 0.0, 0.0])
    camera = Camera(K=K, dist=dist, image_size=(640, 480))
    board = Board((9, 6), 40.0, margin=1.0)
    view = render_board(camera, np.array([0.15, -0.2, 0.05]), np.array([-170.0, -110.0, 420.0]), board,
                        blur_sigma=0.6, noise_sigma=0.0, rng=np.random.default_rng(0))
    lens = Lens("pinhole", (640, 480), K=K, dist=dist)
    before, after, s = undistort_thumbnail(view.image, lens, pinhole_for(lens), width=640)
    assert s == 1.0 and after.shape == (480, 640, 3)
    bow_before, bow_after = _bow_px(_corners(before)), _bow_px(_corners(after))
    assert bow_before > 3.0            # the lens bends the board's lines by several pixels
    assert bow_after < 0.25            # and undistorted they are straight to the corner finder's precision


def test_preview_jpeg_and_view_choice():
    lens = Lens("pinhole", (640, 480), K=np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]),
                dist=np.array([-0.2, 0.05, 0, 0, 0]))
    grid = np.stack(np.meshgrid(np.arange(9) * 20.0, np.arange(6) * 20.0), axis=-1).reshape(-1, 2)
    corners = np.stack([grid + [250, 190], grid + [10, 10], grid + [450, 330], grid + [0, 0]])
    used = np.array([True, True, True, False])
    # farthest from the centre first among the used ones, returned in the run's order; the unused view never
    assert choose_views(corners, used, (640, 480), n=2) == [1, 2]
    image = np.full((480, 640), 128, np.uint8)
    data = preview_jpeg([("a.png", image, corners[1]), ("b.png", image, corners[2])], lens, (9, 6))
    sheet = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert data[:3] == b"\xff\xd8\xff" and sheet.shape == (2 * 240 + 6, 2 * 320 + 6, 3)
