"""The report's Gauss-Newton hold-out fits against the re-solve with cv2.calibrateCamera."""

import dataclasses

import cv2
import numpy as np
import pytest

from calib.calibrate import calibrate
from calib.config import CalibrationConfig, OutlierConfig
from calib.observations import Board, Observations
from calib.report.holdout import gauss_newton_holdouts
from calib.report.metrics import holdout_view

SIZE = (752, 480)
BOARD = Board.chessboard((9, 6), 30.0)


def _views(dist, n=9, noise=0.05, seed=3):
    """Noisy corners of `n` board poses through K, dist; (n, 54, 2) pixels."""
    rng = np.random.default_rng(seed)
    K = np.array([[440.0, 0, 370.0], [0, 441.0, 245.0], [0, 0, 1]])
    obj = BOARD.object_points
    views = []
    for i in range(n):
        rvec = np.array([0.5 * np.sin(1.3 * i), 0.45 * np.cos(0.9 * i), 0.2 * np.sin(i)])
        tvec = np.array([-120.0 + 25 * np.cos(i), -75.0 + 20 * np.sin(2 * i), 420.0 + 35 * i])
        q, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
        views.append(q.reshape(-1, 2) + rng.normal(0, noise, (len(obj), 2)))
    return np.array(views)


CASES = {
    "5 coefficients": (CalibrationConfig(), np.array([-0.28, 0.09, 1e-3, -5e-4, -0.01])),
    "aspect ratio and tangent fixed": (CalibrationConfig(fix=("aspect_ratio", "zero_tangent")),
                                       np.array([-0.25, 0.07, 0.0, 0.0, 0.0])),
    "4 coefficients, principal point fixed": (CalibrationConfig(coefficients=4, fix=("principal_point",)),
                                              np.array([-0.2, 0.05, 2e-4, 1e-4])),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_gauss_newton_holdouts_match_the_re_solve(case):
    config, dist = CASES[case]
    corners = _views(dist)
    corners[2, :5] = np.nan  # a view with missing corners
    obs = Observations.from_arrays(BOARD, corners, image_size=SIZE)
    full = calibrate(obs, config=config)
    train = (full.corner_status == "inlier") & full.view_used[:, None]
    hold = dataclasses.replace(config, outliers=OutlierConfig(enabled=False))
    fast = gauss_newton_holdouts(corners, BOARD.object_points, SIZE, full.lens, full.rvecs, full.tvecs, train, hold)
    for i, got in enumerate(fast):
        want = holdout_view(corners, BOARD, SIZE, i, config=hold, train_mask=train, guess=full.lens)
        assert got is not None, i
        rms, residuals = got
        assert want.rms_px > 0.05  # the hold-out error is no smaller than the noise
        assert abs(rms - want.rms_px) < 2e-6, (i, rms, want.rms_px)
        np.testing.assert_allclose(residuals, want.residuals_px, atol=1e-5)
        assert np.isnan(residuals[:5]).all() == (i == 2)


def test_a_view_left_without_enough_others_is_handed_back():
    config, dist = CASES["5 coefficients"]
    corners = _views(dist, n=3)
    full = calibrate(Observations.from_arrays(BOARD, corners, image_size=SIZE), config=config)
    train = np.ones(corners.shape[:2], dtype=bool)
    fast = gauss_newton_holdouts(corners, BOARD.object_points, SIZE, full.lens, full.rvecs, full.tvecs, train,
                                 config)
    assert fast == [None, None, None]  # 2 views remain of the 3 needed: the re-solve gives the reason
    want = holdout_view(corners, BOARD, SIZE, 0, config=config, train_mask=train, guess=full.lens)
    assert np.isnan(want.rms_px) and "too few usable views" in want.reason


def test_a_fit_that_does_not_converge_is_handed_back():
    config, dist = CASES["5 coefficients"]
    corners = _views(dist)
    full = calibrate(Observations.from_arrays(BOARD, corners, image_size=SIZE), config=config)
    train = (full.corner_status == "inlier") & full.view_used[:, None]
    fast = gauss_newton_holdouts(corners, BOARD.object_points, SIZE, full.lens, full.rvecs, full.tvecs, train,
                                 config, tol_px=0.0, max_iterations=2)
    assert fast == [None] * len(corners)


def test_an_ill_conditioned_fit_is_handed_back():
    # an 8-coefficient rational model on 9 views: a valley of nearly equal solutions (condition number 1e11),
    # where Gauss-Newton and calibrateCamera stop 0.004 px apart in hold-out RMS
    config = CalibrationConfig(coefficients=8)
    corners = _views(np.array([-0.28, 0.09, 1e-3, -5e-4, -0.01, 0.01, 0.0, 0.0]))
    full = calibrate(Observations.from_arrays(BOARD, corners, image_size=SIZE), config=config)
    train = (full.corner_status == "inlier") & full.view_used[:, None]
    fast = gauss_newton_holdouts(corners, BOARD.object_points, SIZE, full.lens, full.rvecs, full.tvecs, train,
                                 config)
    assert fast == [None] * len(corners)
