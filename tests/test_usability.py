"""The verdict on a calibration: constructed cases for every rule, and the numbers behind it."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from calib.calibrate.valid_region import VALID_REGION_LEVEL_PX, region_fraction, valid_region
from calib.report.significance import paired_sign_test
from calib.report.usability import (
    MIN_VIEWS,
    STRUCTURE_RATIO,
    TILT_DEG,
    assess,
    coverage_advice,
    residual_structure,
    view_tilts_deg,
)

W, H = 640, 480


def _grid(fn, shape=(17, 13)):
    xs, ys = np.linspace(0, W - 1, shape[0]), np.linspace(0, H - 1, shape[1])
    gx, gy = np.meshgrid(xs, ys)
    return {"x_px": xs, "y_px": ys, "sigma_px": fn(gx, gy)}


def _radial(scale_px):
    """sigma = 0.1 px at the centre, growing as r^2 to `scale_px` at r = 400 px."""
    return lambda x, y: 0.1 + scale_px * ((x - (W - 1) / 2) ** 2 + (y - (H - 1) / 2) ** 2) / 400.0**2


def _noise(seed=1, n=5000, sigma=0.2):
    rng = np.random.default_rng(seed)
    return rng.uniform([0, 0], [W, H], (n, 2)), rng.normal(0, sigma, (n, 2))


# ----------------------------------------------------------------------------- residual structure


def test_residual_structure_noise_only_is_near_one():
    ratios = [residual_structure(*_noise(seed), (W, H))["ratio"] for seed in range(5)]
    assert 0.7 < np.mean(ratios) < 1.3
    assert max(ratios) < STRUCTURE_RATIO


def test_residual_structure_measures_a_field():
    q, r = _noise(2)
    field = np.stack([np.full(len(q), 0.3), np.zeros(len(q))], axis=1)  # a constant 0.3 px shift
    s = residual_structure(q, r + field, (W, H))
    assert s["ratio"] > 10 * STRUCTURE_RATIO
    assert s["systematic_px"] == pytest.approx(0.3, abs=0.02)
    assert s["noise_px"] == pytest.approx(math.sqrt(0.2**2 + 0.3**2 / 2), rel=0.05)


def test_residual_structure_guards_and_few_corners():
    with pytest.raises(ValueError, match=r"same shape \(K, 2\)"):
        residual_structure(np.zeros((5, 2)), np.zeros((4, 2)), (W, H))
    assert math.isnan(residual_structure(np.zeros((3, 2)), np.zeros((3, 2)), (W, H))["ratio"])


# ----------------------------------------------------------------------------- the verdict


def test_whole_image():
    u = assess(n_views_used=20, grid=_grid(_radial(0.5)), level_px=1.0, region_fraction=1.0)
    assert u.level == "whole image"
    assert "at most 0.598 px everywhere (centre 0.100 px;" in u.text and "threshold 1 px" in u.text
    assert all(c["passed"] for c in u.checks)


def test_central_region_names_the_worst_corner():
    g = _grid(_radial(5.0))
    g["sigma_px"][-1, 0] = 9.5  # bottom-left
    frac = region_fraction(g["x_px"], g["y_px"], g["sigma_px"], level_px=1.0)
    u = assess(n_views_used=20, grid=g, level_px=1.0, region_fraction=frac)
    assert u.level == "central region"
    assert "reaches 9.50 px towards the bottom-left corner (at x = 0, y = 479 px;" in u.text
    assert f"({100 * frac:.0f}% of the image)" in u.text


def test_central_region_names_the_worst_place_even_off_the_corners():
    g = _grid(lambda x, y: 0.1 + 0 * x)
    g["sigma_px"][6, -1] = 3.0  # the middle of the right edge; the corners stay at 0.1 px
    u = assess(n_views_used=20, grid=g, level_px=1.0, region_fraction=0.97)
    assert u.level == "central region" and "reaches 3.00 px towards the right edge (at x = 639, y = 240 px;" in u.text


def test_not_usable_at_the_centre():
    u = assess(n_views_used=20, grid=_grid(lambda x, y: 1.5 + 0 * x), level_px=1.0)
    assert u.level == "not usable" and "1.50 px even at the image centre" in u.text


def test_not_usable_with_too_few_views():
    u = assess(n_views_used=MIN_VIEWS - 1, grid=_grid(_radial(0.1)), level_px=1.0)
    assert u.level == "not usable" and f"{MIN_VIEWS - 1} used, {MIN_VIEWS} needed" in u.text
    assert assess(n_views_used=MIN_VIEWS, grid=_grid(_radial(0.1)), level_px=1.0).level == "whole image"


def test_structure_larger_than_the_level_is_not_usable_smaller_is_a_caution():
    q, r = _noise(3)
    big = residual_structure(q, r + [1.5, 0.0], (W, H))
    small = residual_structure(q, r + [0.3, 0.0], (W, H))
    u_big = assess(n_views_used=20, grid=_grid(_radial(0.1)), level_px=1.0, structure=big)
    u_small = assess(n_views_used=20, grid=_grid(_radial(0.1)), level_px=1.0, structure=small)
    assert u_big.level == "not usable" and "lens model is too simple" in u_big.text
    assert u_small.level == "whole image" and any("structure" in c for c in u_small.cautions)
    noise = assess(n_views_used=20, grid=_grid(_radial(0.1)), level_px=1.0, structure=residual_structure(q, r, (W, H)))
    assert noise.cautions == []


def test_no_grid_is_unknown():
    g = _grid(lambda x, y: np.full_like(x, np.nan))
    assert assess(n_views_used=20, grid=g, level_px=1.0).level == "unknown"
    assert assess(n_views_used=20, grid=None, level_px=1.0).level == "unknown"


# ----------------------------------------------------------------------------- the valid region


def test_valid_region_is_the_circle_at_the_level():
    g = _grid(lambda x, y: np.hypot(x - (W - 1) / 2, y - (H - 1) / 2) / 150.0)  # 1 px at r = 150 px
    poly = valid_region(g["x_px"], g["y_px"], g["sigma_px"], level_px=1.0)
    assert np.allclose(poly[0], poly[-1])
    r = np.hypot(poly[:, 0] - (W - 1) / 2, poly[:, 1] - (H - 1) / 2)
    step = (W - 1) / 16 / 8  # the fine grid's spacing
    assert np.all(np.abs(r - 150.0) < 1.5 * step + 150 * 0.02)
    frac = region_fraction(g["x_px"], g["y_px"], g["sigma_px"], level_px=1.0)
    assert frac == pytest.approx(math.pi * 150.0**2 / ((W - 1) * (H - 1)), rel=0.03)


def test_valid_region_whole_and_none():
    g = _grid(lambda x, y: 0.2 + 0 * x)
    poly = valid_region(g["x_px"], g["y_px"], g["sigma_px"])
    assert poly[:, 0].min() == 0 and poly[:, 0].max() == W - 1 and poly[:, 1].max() == H - 1
    assert region_fraction(g["x_px"], g["y_px"], g["sigma_px"]) == 1.0
    assert valid_region(g["x_px"], g["y_px"], g["sigma_px"] + 5) is None
    assert VALID_REGION_LEVEL_PX == 1.0


def test_valid_region_guards():
    with pytest.raises(ValueError, match=r"sigma_px must have shape \(len\(ys\), len\(xs\)\) = \(3, 4\)"):
        valid_region(np.arange(4.0), np.arange(3.0), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="level_px must be > 0; got 0"):
        valid_region(np.arange(4.0), np.arange(3.0), np.zeros((3, 4)), level_px=0)


# ----------------------------------------------------------------------------- coverage and tilt


def test_view_tilts():
    rv = np.array([[0.0, np.radians(30.0), 0.0], [np.radians(-25.0), 0.0, 0.0], [np.pi, 0, 0], [np.nan] * 3])
    t = view_tilts_deg(rv)
    assert t[0] == pytest.approx([30.0, 0.0], abs=1e-9)
    assert abs(t[1, 1]) == pytest.approx(25.0, abs=1e-9) and t[1, 0] == pytest.approx(0.0, abs=1e-9)
    assert t[2] == pytest.approx([0.0, 0.0], abs=1e-9)  # a board seen from behind is frontal too
    assert np.isnan(t[3]).all()


def test_coverage_advice_names_the_empty_zones_and_the_missing_tilt():
    # every view in the left two thirds of the image, frontal
    q = np.array([[x, y] for x in np.linspace(20, 400, 8) for y in np.linspace(20, 460, 6)])
    a = coverage_advice([q] * 12, np.zeros((12, 2)), (W, H))
    assert set(a["zones_needing_views"]) == {"top-right", "right", "bottom-right"}
    assert "top-right (0 of 12 views)" in a["advice"][0]
    assert a["n_tilted_vertical_axis"] == 0 and "30-45 degrees" in a["advice"][1]
    tilts = np.array([[TILT_DEG + 5, 0], [-TILT_DEG - 5, 0], [TILT_DEG, 0], [0, 30], [0, -30], [0, 25]])
    b = coverage_advice([q] * 6, tilts, (W, H))
    assert b["n_tilted_vertical_axis"] == 3 and b["n_tilted_horizontal_axis"] == 3
    assert b["advice"][1].startswith("Tilt is varied")


def test_coverage_advice_adds_zones_above_the_uncertainty_level():
    q = np.array([[x, y] for x in np.linspace(5, W - 5, 10) for y in np.linspace(5, H - 5, 8)])
    g = _grid(_radial(0.2))
    g["sigma_px"][0, -1] = 4.0  # top-right corner
    a = coverage_advice([q] * 10, np.zeros((10, 2)), (W, H), grid=g, level_px=1.0)
    assert a["zones_needing_views"] == ["top-right"]
    assert "uncertainty up to 4 px" in a["advice"][0]


# ----------------------------------------------------------------------------- the sign test


def test_sign_test_exact_p():
    r = paired_sign_test([1] * 9 + [2], [2] * 9 + [1])
    assert r["p"] == pytest.approx(2 * (1 + 10) / 2**10, abs=1e-12) and r["significant"]
    r = paired_sign_test([1, 1, 1, 1, 1, 2, np.nan, 3], [2, 2, 2, 2, 2, 1, 1, 3])
    assert (r["n"], r["a_lower"], r["b_lower"], r["ties"]) == (6, 5, 1, 1)
    assert r["p"] == pytest.approx(2 * 7 / 64) and not r["significant"]
    assert paired_sign_test([], [])["p"] == 1.0
    with pytest.raises(ValueError, match="same length; got 2 and 3"):
        paired_sign_test([1, 2], [1, 2, 3])


# ----------------------------------------------------------------------------- at calibration time


@pytest.fixture(scope="module")
def small_calibration():
    from calib.calibrate import calibrate
    from calib.observations import Board, Observations

    K = np.array([[800.0, 0, 330], [0, 790, 245], [0, 0, 1]])
    dist = np.array([-0.2, 0.05, 0.001, -0.001, 0.0])
    board = Board.chessboard((9, 6), 30.0)
    rng = np.random.default_rng(4)
    views = []
    for i in range(12):
        rvec = np.array([0.4 * np.sin(i), 0.4 * np.cos(i), 0.1 * i])
        q, _ = cv2.projectPoints(board.object_points, rvec, np.array([-120.0, -80, 600 + 30 * i]), K, dist)
        views.append(q.reshape(-1, 2) + rng.normal(0, 0.1, (54, 2)))
    return calibrate(Observations.from_arrays(board, np.array(views), image_size=(W, H)))


def test_grid_agrees_with_the_five_points(small_calibration):
    c = small_calibration
    g = c.projection_uncertainty_grid
    assert g["sigma_px"].shape == (13, 17)
    assert g["x_px"][0] == 0 and g["x_px"][-1] == W - 1 and g["y_px"][-1] == H - 1
    u = c.projection_uncertainty_px
    for key, (iy, ix) in {"top-left": (0, 0), "top-right": (0, -1), "bottom-left": (-1, 0),
                          "bottom-right": (-1, -1)}.items():
        assert g["sigma_px"][iy, ix] == pytest.approx(u[key], rel=1e-9)
    # the centre of the grid is the image centre ((W-1)/2, (H-1)/2)
    assert g["sigma_px"][6, 8] == pytest.approx(u["centre"], rel=1e-9)
    assert u["centre"] < min(u[k] for k in u if k != "centre")


def test_cameramodel_carries_the_valid_region(small_calibration, tmp_path):
    from calib.io.cameramodel import read_cameramodel, result_valid_region, write_cameramodel
    from calib.io.run_json import calibration_record

    path = write_cameramodel(tmp_path / "camera.cameramodel", small_calibration)
    region = read_cameramodel(path).valid_intrinsics_region()
    expected = result_valid_region(small_calibration)
    assert region is not None and len(region) >= 4
    assert np.allclose(region, expected, atol=1e-6)
    record = calibration_record(small_calibration)["valid_region"]
    assert record["level_px"] == 1.0 and 0 < record["fraction"] <= 1
    assert np.allclose(record["polygon_px"], expected)
