"""benchmarks/charuco_real.py: skips without photos, the residual-structure split, the lens models it compares."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib.config import CalibrationConfig
from calib.observations import Board

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
import charuco_real  # noqa: E402

BOARD = Board.charuco((8, 8), 25.4, 19.05, "DICT_4X4_1000")
SIZE = (1280, 720)


def test_skips_cleanly_without_photos(tmp_path, capsys):
    assert charuco_real.main(["--images", str(tmp_path / "none"), "--config", str(tmp_path / "board.yaml")]) == 0
    assert capsys.readouterr().out.startswith("skipped: no ChArUco photos at ")


def views(n_views=12, seed=0):
    """(V, N, 2) corners of the board under random homographies near a frontal view, pixels."""
    rng = np.random.default_rng(seed)
    obj = BOARD.object_points[:, :2]
    out = []
    for _ in range(n_views):
        scale = rng.uniform(2.0, 2.6)
        angle = rng.uniform(-0.4, 0.4)
        c, s = np.cos(angle), np.sin(angle)
        H = np.array([[scale * c, -scale * s, rng.uniform(350, 650)], [scale * s, scale * c, rng.uniform(150, 250)],
                      [rng.uniform(-3e-4, 3e-4), rng.uniform(-3e-4, 3e-4), 1.0]])
        out.append(cv2.perspectiveTransform(obj.reshape(-1, 1, 2), H).reshape(-1, 2))
    return np.array(out)


def test_residual_structure_separates_board_view_and_noise():
    pts = views()
    n_views, n = pts.shape[:2]
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 0.02, pts.shape)
    only = charuco_real.residual_structure(pts, noise, BOARD, SIZE)
    # no structure: removing the board-fixed part costs 1/(V-1) of the variance, the per-view fit its chance share
    assert only["rms"] == pytest.approx(0.02 * np.sqrt(2), rel=0.06)
    assert only["board"] == pytest.approx(only["rms"] * np.sqrt(1 + 1 / (n_views - 1)), rel=0.02)
    assert only["field"] == pytest.approx(only["field_chance"], rel=0.1)

    # a board off its geometry by the same mm in every view: 0.1 mm of board through each view's Jacobian
    jac = charuco_real._board_jacobians(pts, BOARD)
    offset_mm = rng.normal(0.0, 0.1, (n, 2))
    board_part = np.einsum("vnij,nj->vni", jac, offset_mm)
    s = charuco_real.residual_structure(pts, noise + board_part, BOARD, SIZE)
    assert s["rms"] > 3 * only["rms"]
    assert s["board"] == pytest.approx(only["board"], rel=0.05)  # the board-fixed part is all taken out

    # a smooth field that differs from view to view: the board term leaves it, the per-view quadratic takes it
    q = (pts - np.array([639.5, 359.5])) / 734.0
    coef = rng.normal(0.0, 0.3, (n_views, 2, 3))
    field = np.stack([coef[:, k, 0, None] * q[..., 0] ** 2 + coef[:, k, 1, None] * q[..., 0] * q[..., 1]
                      + coef[:, k, 2, None] * q[..., 1] for k in range(2)], axis=-1)
    f = charuco_real.residual_structure(pts, noise + field, BOARD, SIZE)
    assert f["board"] > 2 * only["board"]
    assert f["field"] == pytest.approx(only["field"], rel=0.02)


def test_lens_models_cover_opencv_mrcal_warp_and_spline():
    models = charuco_real.lens_models(CalibrationConfig(coefficients=5), SIZE, 1128.0)
    assert [m.lensmodel for m in models.values()] == [
        "LENSMODEL_OPENCV4", "LENSMODEL_OPENCV5", "LENSMODEL_OPENCV8", "LENSMODEL_OPENCV12", "LENSMODEL_OPENCV14",
        "LENSMODEL_OPENCV5", "LENSMODEL_OPENCV8", "LENSMODEL_OPENCV12", "LENSMODEL_OPENCV8",
        # 1.1 x the 59.2 deg horizontal field of view of fx = 1128 px on 1280 px, rounded up
        "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=8_Ny=5_fov_x_deg=66",
        "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=12_Ny=7_fov_x_deg=66",
    ]
    assert [m.backend for m in models.values()] == ["opencv"] * 5 + ["mrcal"] * 6
    assert [name for name, m in models.items() if m.backend == "mrcal" and m.board_warp] == [
        "mrcal OPENCV8 + board warp"]


def test_own_errors_are_what_the_board_and_the_view_fields_leave():
    pts = views()
    rng = np.random.default_rng(2)
    noise = rng.normal(0.0, 0.02, pts.shape)
    jac = charuco_real._board_jacobians(pts, BOARD)
    board_part = np.einsum("vnij,nj->vni", jac, rng.normal(0.0, 0.1, (pts.shape[1], 2)))
    q = (pts - np.array([639.5, 359.5])) / 734.0
    field = 0.3 * q**2 + rng.normal(0.0, 0.2, (len(pts), 1, 2)) * q[..., ::-1]
    res = noise + board_part + field
    res[3, 5] = np.nan  # a corner not placed
    e = charuco_real.own_errors(pts, res, BOARD, SIZE)
    assert np.isnan(e[3, 5]).all() and np.isfinite(np.delete(e.reshape(-1, 2), 3 * 49 + 5, axis=0)).all()
    s = charuco_real.residual_structure(pts, res, BOARD, SIZE)
    assert np.sqrt(np.nanmean(np.sum(e**2, -1))) == pytest.approx(s["field"], rel=1e-12)
    # the structure is gone: what is left is what the same removals leave of the noise alone
    alone = charuco_real.own_errors(pts, noise, BOARD, SIZE)
    assert s["field"] == pytest.approx(np.sqrt(np.mean(np.sum(alone**2, -1))), rel=0.05)
    assert s["field"] < 0.2 * s["rms"]


def test_shared_own_error_splits_a_common_error_from_each_sets_own():
    rng = np.random.default_rng(3)
    shape = (200, 49, 2)
    common = rng.normal(0.0, 0.04, shape)
    sets = {"a": common + rng.normal(0.0, 0.02, shape), "b": common + rng.normal(0.0, 0.03, shape),
            "c": 1.1 * common + rng.normal(0.0, 0.1, shape)}
    sets["a"][0, 0] = np.nan  # missing in one set: left out of all
    s = charuco_real.shared_own_error(sets)
    assert s["names"] == ["a", "b", "c"] and s["n"] == 200 * 49 - 1
    assert s["cov"][0, 1] == pytest.approx(0.04**2, rel=0.03)
    assert s["cov"][0, 2] == pytest.approx(1.1 * 0.04**2, rel=0.05)
    assert s["cov"][0, 0] == pytest.approx(0.04**2 + 0.02**2, rel=0.03)
    # a: var - cov with c (the largest) = 0.02^2 - 0.1 * 0.04^2 = 0.00024; b: 0.03^2 - 0.00016; c: 0.1^2 + ...
    assert s["alone"][0] == pytest.approx(np.sqrt(0.02**2 - 0.1 * 0.04**2), rel=0.1)
    assert s["alone"][1] == pytest.approx(np.sqrt(0.03**2 - 0.1 * 0.04**2), rel=0.1)
    assert s["alone"][2] == pytest.approx(np.sqrt(0.1**2 + 1.21 * 0.04**2 - 1.1 * 0.04**2), rel=0.05)


def test_row_column_share_takes_out_a_screens_pixel_rounding():
    cols, rows = BOARD.pattern
    x_of_column = np.array([0.0, 0.01, -0.05, 0.04, 0.0, 0.03, -0.02])
    y_of_row = np.array([-0.01, 0.035, -0.055, 0.03, -0.025, 0.047, -0.025])
    offsets = np.stack(np.broadcast_arrays(x_of_column[None, :], y_of_row[:, None]), axis=-1).reshape(-1, 2)
    total, left = charuco_real.row_column_share(offsets, BOARD.pattern)
    assert total == pytest.approx(np.sqrt(np.mean(x_of_column**2) + np.mean(y_of_row**2)), rel=1e-12)
    assert left == pytest.approx(0.0, abs=1e-15)
    noise = np.random.default_rng(4).normal(0.0, 0.01, offsets.shape)
    # each mean takes one of 7 points' worth of the noise
    assert charuco_real.row_column_share(offsets + noise, BOARD.pattern)[1] == pytest.approx(
        0.01 * np.sqrt(2 * (1 - 1 / 7)), rel=0.15)


def test_board_offsets_recover_a_board_off_its_geometry():
    pts = views(n_views=16)
    rng = np.random.default_rng(5)
    offset_mm = rng.normal(0.0, 0.05, (BOARD.n_points, 2))
    jac = charuco_real._board_jacobians(pts, BOARD)
    res = np.einsum("vnij,nj->vni", jac, offset_mm) + rng.normal(0.0, 0.005, pts.shape)
    got = charuco_real.board_offsets(pts, res, BOARD, SIZE)
    # each view's quadratic field takes the part of the offsets that is smooth over the board
    q = BOARD.object_points[:, :2] / 152.4
    design = np.c_[np.ones(len(q)), q, q**2, q[:, :1] * q[:, 1:]]
    smooth_free = offset_mm - design @ np.linalg.lstsq(design, offset_mm, rcond=None)[0]
    assert np.sqrt(np.mean((got - smooth_free) ** 2)) < 0.15 * np.sqrt(np.mean(smooth_free**2))


def test_holdout_row_column_board_fits_a_screens_columns_and_rows():
    rng = np.random.default_rng(6)
    cols, rows = BOARD.pattern
    x_of_column = np.array([0.0, 0.1, -0.5, 0.4, 0.0, 0.3, -0.2]) * 0.25  # mm: a fraction of a 0.25 mm screen pixel
    y_of_row = np.array([-0.1, 0.35, -0.55, 0.3, -0.25, 0.47, -0.25]) * 0.25
    true = BOARD.object_points.astype(np.float64).copy()
    true[:, 0] += np.tile(x_of_column, rows)
    true[:, 1] += np.repeat(y_of_row, cols)
    K = np.array([[1100.0, 0.0, 640.0], [0.0, 1100.0, 360.0], [0.0, 0.0, 1.0]])
    dist = np.array([0.1, -0.2, 0.0, 0.0, 0.0])
    pts, flat = [], []  # the board drawn off its grid, and a board on its grid seen the same way
    for _ in range(12):
        rvec = rng.normal(0.0, 0.3, 3)
        tvec = np.array([-76.2, -76.2, rng.uniform(450.0, 600.0)]) + rng.normal(0.0, 20.0, 3)
        noise = rng.normal(0.0, 0.02, (BOARD.n_points, 2))
        pts.append(cv2.projectPoints(true, rvec, tvec, K, dist)[0].reshape(-1, 2) + noise)
        flat.append(cv2.projectPoints(BOARD.object_points.astype(np.float64), rvec, tvec, K, dist)[0].reshape(-1, 2)
                    + noise)
    pts, flat = np.array(pts), np.array(flat)
    config = CalibrationConfig(coefficients=5)
    nominal = charuco_real.holdout_row_column_board(pts, BOARD, SIZE, config, rounds=0)[0]
    fitted, offsets = charuco_real.holdout_row_column_board(pts, BOARD, SIZE, config, rounds=4, per_view_field=False)
    on_grid = charuco_real.holdout_row_column_board(flat, BOARD, SIZE, config, rounds=0)[0]
    assert np.isfinite(fitted).all()
    assert np.mean(nominal) > 4 * np.mean(fitted)
    # what is left is what the same noise leaves with a board on its grid (12 board numbers more to fit)
    assert np.mean(fitted) == pytest.approx(np.mean(on_grid), rel=0.02)
    expect = np.stack([np.tile(x_of_column - x_of_column.mean(), rows),
                       np.repeat(y_of_row - y_of_row.mean(), cols)], axis=-1)
    # every fold finds the columns and rows (to a board scale in x and y that trades with the camera: 1e-4 here)
    assert np.sqrt(np.mean((offsets - expect) ** 2)) < 0.08 * np.sqrt(np.mean(expect**2))
    # with each view's quadratic field taken out first (the default, for real photos), the field takes the
    # part of the columns and rows that is smooth over the image: most of the error is still taken out
    with_field = charuco_real.holdout_row_column_board(pts, BOARD, SIZE, config)[0]
    assert np.mean(on_grid) < np.mean(with_field) < 1.3 * np.mean(on_grid)
