"""Views with a subset of the board's corners: a ChArUco view counts, a chessboard view with most lost does not.

The corners are exact projections plus seeded Gaussian noise, as in
``tests/test_calibrate.py``; four of the 14 views keep only the 10 corners of
one board corner (fewer than ``min_corner_fraction`` of the board's 54).
"""

import cv2
import numpy as np
import pytest

from calib.calibrate import calibrate
from calib.config import CalibrationConfig
from calib.observations import Board, Observations

SIZE = (640, 480)
K_TRUE = np.array([[800.0, 0.0, 330.5], [0.0, 790.0, 243.2], [0.0, 0.0, 1.0]])
DIST_TRUE = np.array([-0.25, 0.08, 4e-4, -3e-4, -0.01])
CHESS = Board.chessboard((9, 6), 25.0)
CHARUCO = Board.charuco((10, 7), 25.0, 18.75, "DICT_5X5_100")
PARTIAL = (1, 4, 8, 11)
KEPT = np.array([0, 1, 2, 9, 10, 11, 18, 19, 27, 28])  # ids near the board's first corner


@pytest.fixture(scope="module")
def points():
    from calib.demo import demo_poses
    from calib.synth import Board as SynthBoard, Camera

    camera = Camera(K=K_TRUE, dist=DIST_TRUE, image_size=SIZE)
    poses = demo_poses(14, camera, SynthBoard((9, 6), 25.0, margin=1.0), 0, 0.5)
    q = np.array([cv2.projectPoints(CHESS.object_points, r, t, K_TRUE, DIST_TRUE)[0].reshape(-1, 2) for r, t in poses])
    q = q + np.random.default_rng(7).normal(0.0, 0.05, q.shape)
    dropped = np.ones(q.shape[1], bool)
    dropped[KEPT] = False
    q[np.ix_(PARTIAL, np.flatnonzero(dropped))] = np.nan
    return q


def test_charuco_and_chessboard_share_the_object_points():
    np.testing.assert_array_equal(CHARUCO.object_points, CHESS.object_points)


@pytest.mark.parametrize("backend", ["opencv", "mrcal"])
def test_partial_charuco_views_are_used(points, backend):
    if backend == "mrcal":
        pytest.importorskip("mrcal")
    res = calibrate(Observations.from_arrays(CHARUCO, points, image_size=SIZE),
                    config=CalibrationConfig(backend=backend, coefficients=5))
    assert res.view_used.all(), res.view_reasons
    assert res.view_reasons == [""] * len(points)
    for v in PARTIAL:
        assert (res.corner_status[v, KEPT] == "inlier").sum() >= len(KEPT) - 1
    for name, true in (("fx", K_TRUE[0, 0]), ("cx", K_TRUE[0, 2]), ("cy", K_TRUE[1, 2])):
        assert abs(res.value_of(name) - true) < 4.0 * res.std_of(name)


def test_partial_chessboard_views_are_rejected_with_their_reason(points):
    res = calibrate(Observations.from_arrays(CHESS, points, image_size=SIZE), config=CalibrationConfig())
    assert np.flatnonzero(~res.view_used).tolist() == list(PARTIAL)
    assert all(res.view_reasons[v] == "only 10 of 54 corners were located (need 27)" for v in PARTIAL)
