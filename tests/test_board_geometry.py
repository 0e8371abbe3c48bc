"""calibration.board_geometry: columns_rows -- each board column's x and each row's y fitted with the camera."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import calib.calibrate.board_geometry as board_geometry
from calib.calibrate import calibrate
from calib.calibrate.board_geometry import column_row_points, gauge_basis
from calib.config import CalibrationConfig, parse_config
from calib.errors import ConfigError
from calib.io.run_json import calibration_record
from calib.observations import Board, Observations
from calib.report.metrics import holdout_view

SIZE = (1280, 720)
K = np.array([[900.0, 0, 641.3], [0, 903.0, 358.7], [0, 0, 1]])
DIST = np.array([-0.12, 0.06, 0.0007, -0.0004, -0.01])
NOISE_PX = 0.05
CHARUCO = Board.charuco((8, 8), 25.4, 19.05, "DICT_4X4_1000")
CHESS = Board.chessboard((9, 6), 30.0)


def _in_gauge(values):
    """`values` less their mean and their least-squares slope over the index: what the gauge lets the fit see."""
    v = np.asarray(values, dtype=np.float64)
    i = np.arange(len(v)) - (len(v) - 1) / 2
    v = v - v.mean()
    return v - i * (v @ i) / (i @ i)


def _views(board, object_points, n_views=15, seed=0, drop=False):
    """(V, N, 2) pixels of `object_points` seen from `n_views` poses, plus N(0, NOISE_PX) noise per coordinate."""
    rng = np.random.default_rng(seed)
    cols, rows = board.pattern
    centre = np.array([(cols - 1) / 2, (rows - 1) / 2, 0.0]) * board.square_size
    views = []
    for v in range(n_views):
        rvec = np.array([0.45 * np.sin(1.3 * v), 0.45 * np.cos(1.1 * v), 0.25 * v])
        R, _ = cv2.Rodrigues(rvec)
        tvec = -R @ centre + np.array([60 * np.sin(v), 40 * np.cos(2 * v), 420.0 + 25 * v])
        q, _ = cv2.projectPoints(np.asarray(object_points, dtype=np.float64), rvec, tvec, K, DIST)
        q = q.reshape(-1, 2) + rng.normal(0.0, NOISE_PX, (board.n_points, 2))
        if drop and v % 4 == 1:  # a ChArUco view with part of the board cut off
            q[: 2 * cols] = np.nan
        views.append(q)
    return np.array(views)


@pytest.fixture(scope="module")
def screen_board():
    """A ChArUco board whose columns and rows are off their grid (a screen's whole-pixel squares), its views."""
    cols, rows = CHARUCO.pattern
    x_of_column = _in_gauge([0.0, 0.12, -0.09, 0.11, -0.12, 0.08, 0.0])  # mm: ~ half a 0.25 mm screen pixel
    y_of_row = _in_gauge([0.1, -0.11, 0.07, -0.1, 0.12, -0.06, -0.02])
    true = column_row_points(CHARUCO.object_points, CHARUCO.pattern, x_of_column, y_of_row)
    return x_of_column, y_of_row, _views(CHARUCO, true, drop=True), _views(CHARUCO, CHARUCO.object_points, drop=True)


def _calibrate(board, points, geometry):
    return calibrate(Observations.from_arrays(board, points, image_size=SIZE),
                     config=CalibrationConfig(board_geometry=geometry))


def test_gauge_basis_keeps_mean_and_slope():
    z = gauge_basis((7, 5))
    assert z.shape == (12, 8)
    np.testing.assert_allclose(z.T @ z, np.eye(8), atol=1e-12)
    for part, n in ((z[:7], 7), (z[7:], 5)):
        np.testing.assert_allclose(part.sum(axis=0), 0.0, atol=1e-12)
        np.testing.assert_allclose((np.arange(n) - (n - 1) / 2) @ part, 0.0, atol=1e-12)


def test_columns_rows_recovers_the_offsets(screen_board):
    x_of_column, y_of_row, pts, _ = screen_board
    res = _calibrate(CHARUCO, pts, "columns_rows")
    off = res.board_offsets
    # 0.05 px noise, ~1.6 px per mm: the offsets of 14 numbers from 15 views of 49 corners to ~0.005 mm
    np.testing.assert_allclose(off["columns_x"], x_of_column, atol=0.006)
    np.testing.assert_allclose(off["rows_y"], y_of_row, atol=0.006)
    assert off["rounds"] < board_geometry.MAX_ROUNDS
    np.testing.assert_allclose(res.board_points,
                               column_row_points(CHARUCO.object_points, CHARUCO.pattern, off["columns_x"], off["rows_y"]))
    # the residuals of the run are those of the fitted board: the noise alone
    assert res.rms_px == pytest.approx(NOISE_PX * np.sqrt(2), rel=0.06)
    nominal = _calibrate(CHARUCO, pts, "nominal")
    assert nominal.rms_px > 2.5 * res.rms_px
    assert nominal.board_points is None and nominal.board_offsets is None


def test_columns_rows_does_not_drift(screen_board, monkeypatch):
    _, _, pts, _ = screen_board
    converged = _calibrate(CHARUCO, pts, "columns_rows")
    monkeypatch.setattr(board_geometry, "STEP_TOL", 0.0)  # every round of MAX_ROUNDS runs
    longer = _calibrate(CHARUCO, pts, "columns_rows")
    assert longer.board_offsets["rounds"] == board_geometry.MAX_ROUNDS
    # each round takes ~10x off the step: the stop is within 1e-5 mm and 0.003 sigma of where more rounds go
    np.testing.assert_allclose(longer.board_offsets["columns_x"], converged.board_offsets["columns_x"], atol=1e-5)
    np.testing.assert_allclose(longer.board_offsets["rows_y"], converged.board_offsets["rows_y"], atol=1e-5)
    assert np.abs((longer.intrinsics - converged.intrinsics) / converged.param_std).max() < 0.003


def test_holdout_with_fitted_board_drops_to_that_of_an_on_grid_board(screen_board):
    _, _, pts, flat = screen_board
    config = CalibrationConfig(board_geometry="columns_rows")
    views = range(0, len(pts), 3)
    fitted = np.array([holdout_view(pts, CHARUCO, SIZE, i, config=config).rms_px for i in views])
    nominal = np.array([holdout_view(pts, CHARUCO, SIZE, i).rms_px for i in views])
    on_grid = np.array([holdout_view(flat, CHARUCO, SIZE, i).rms_px for i in views])
    assert np.isfinite(fitted).all()
    assert nominal.mean() > 2.5 * fitted.mean()
    # 10 board numbers more, fitted on the other 14 views: what is left is the noise's
    assert fitted.mean() == pytest.approx(on_grid.mean(), rel=0.05)


def test_holdout_board_comes_from_the_training_views_only(screen_board, monkeypatch):
    _, _, pts, _ = screen_board
    config = CalibrationConfig(board_geometry="columns_rows")
    seen = []
    import calib.calibrate as calibrate_module

    real = calibrate_module.calibrate

    def spy(observations, **kw):
        seen.append(observations.dense(observations.cameras[0])[0])
        return real(observations, **kw)

    monkeypatch.setattr(calibrate_module, "calibrate", spy)
    h = holdout_view(pts, CHARUCO, SIZE, 4, config=config)
    assert np.isfinite(h.rms_px)
    (train,) = seen
    assert len(train) == len(pts) - 1
    assert not any(np.array_equal(t, pts[4], equal_nan=True) for t in train)


def test_on_grid_chessboard_moves_the_intrinsics_by_less_than_one_sigma():
    pts = _views(CHESS, CHESS.object_points, n_views=12, seed=3)
    nominal = _calibrate(CHESS, pts, "nominal")
    fitted = _calibrate(CHESS, pts, "columns_rows")
    change = np.abs(fitted.intrinsics - nominal.intrinsics) / nominal.param_std
    assert change.max() < 1.0, dict(zip(nominal.param_names, change.round(2)))
    assert np.abs(fitted.board_offsets["columns_x"]).max() < 0.01  # mm, of 30 mm squares
    assert np.abs(fitted.board_offsets["rows_y"]).max() < 0.01


def test_run_json_records_the_offsets_only_with_a_fitted_board(screen_board):
    _, _, pts, _ = screen_board
    fitted = calibration_record(_calibrate(CHARUCO, pts, "columns_rows"))
    assert sorted(fitted["board_offsets"]) == ["columns_x", "last_step", "rounds", "rows_y"]
    assert len(fitted["board_offsets"]["columns_x"]) == 7
    assert "board_offsets" not in calibration_record(_calibrate(CHARUCO, pts, "nominal"))


@pytest.mark.parametrize("calibration, match", [
    ({"board_geometry": "grid"}, r"^calibration\.board_geometry: expected one of nominal, columns_rows; got 'grid'$"),
    ({"board_geometry": True}, r"^calibration\.board_geometry: expected one of nominal, columns_rows; got True$"),
    ({"backend": "mrcal", "board_geometry": "columns_rows"},
     r"^calibration\.board_geometry: columns_rows works with the opencv backend only"),
])
def test_bad_board_geometry_is_a_one_line_error(calibration, match):
    with pytest.raises(ConfigError, match=match) as info:
        parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"}, "calibration": calibration})
    assert "\n" not in str(info.value)


def test_config_default_is_nominal():
    c = parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"}})
    assert c.calibration.board_geometry == "nominal"
    with pytest.raises(ValueError, match="opencv backend only"):
        CalibrationConfig(backend="mrcal", board_geometry="columns_rows")


def test_a_rig_says_columns_rows_is_for_one_camera():
    from calib.calibrate.rig import calibrate_rig
    from calib.errors import CalibrationError

    pts = _views(CHESS, CHESS.object_points, n_views=4)
    obs = [Observations.from_arrays(CHESS, pts, image_size=SIZE, camera=c) for c in ("left", "right")]
    with pytest.raises(CalibrationError, match=r"^calibration\.board_geometry: columns_rows is for one camera"):
        calibrate_rig(Observations(CHESS, obs[0].views + obs[1].views),
                      config=CalibrationConfig(board_geometry="columns_rows"))
