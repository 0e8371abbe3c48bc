"""Issue 8: the drop-in is never worse than OpenCV.

Far-off coarse corners are re-located, a failed fit never comes back as an
unrefined corner with success, OpenCV's board search is bounded in time,
and bad images raise clear errors.
"""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

import calib
import calib.compat
from calib.crlb import crlb_for_synthetic
from calib.detect import detect_corners
from calib.refine import refine_corners
from calib.refine.grid_check import grid_disagreement
from calib.refine.relocate import local_square_size
from calib.synth import make_scenario
from calib.timelimit import TimeLimitExceeded, call_with_time_limit

CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)

# |e| / b for a corner at its bound b (RMS radial error) exceeds k with
# probability exp(-k^2): 3.5 gives 5e-6 per corner, so a failure is a bias.
BOUND_FACTOR = 3.5


def _shifted(truth: np.ndarray, pattern_size, *, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Coarse corners at the truth, the last column and 6 random corners 3-8 px off."""
    cols, _ = pattern_size
    rng = np.random.default_rng(seed)
    pick = np.zeros(len(truth), bool)
    pick[cols - 1::cols] = True
    pick[rng.choice(len(truth), 6, replace=False)] = True
    angle = rng.uniform(0.0, 2.0 * np.pi, len(truth))
    size = rng.uniform(3.0, 8.0, len(truth))
    shift = np.stack([np.cos(angle), np.sin(angle)], axis=1) * size[:, None]
    return truth + pick[:, None] * shift, pick


@pytest.mark.parametrize("name", ["frontal", "tilted", "barrel"])
def test_far_off_coarse_corners_are_recovered(name):
    s = make_scenario(name, seed=0)
    coarse, shifted = _shifted(s.corners, s.pattern_size, seed=1)
    result = refine_corners(s.image, coarse, pattern_size=s.pattern_size)
    bound = crlb_for_synthetic(s)
    err = np.linalg.norm(result.corners - s.corners, axis=1)
    assert (result.status == "ok").all(), set(result.status)
    assert result.relocated[shifted].any()
    assert np.max(err[shifted] / bound[shifted]) < BOUND_FACTOR


def test_drop_in_recovers_far_off_coarse_corners(monkeypatch):
    s = make_scenario("barrel", seed=0)
    coarse, shifted = _shifted(s.corners, s.pattern_size, seed=2)
    monkeypatch.setattr(calib.compat, "find_board",
                        lambda *a, **k: (True, coarse.astype(np.float32).reshape(-1, 1, 2)))
    found, corners = calib.findChessboardCorners(s.image, s.pattern_size)
    assert found
    err = np.linalg.norm(corners.reshape(-1, 2) - s.corners, axis=1)
    assert np.max(err / crlb_for_synthetic(s)) < BOUND_FACTOR
    # OpenCV from the same coarse corners: the shifted ones stay pixels off with a small window
    cv = cv2.cornerSubPix(s.image, coarse.astype(np.float32).reshape(-1, 1, 2), (5, 5), (-1, -1), CRITERIA)
    assert np.linalg.norm(cv.reshape(-1, 2) - s.corners, axis=1)[shifted].max() > 1.0


def _occluded(name="frontal", index=20):
    """A scene with one corner painted over in flat grey out to most of a square (nothing can place it)."""
    s = make_scenario(name, seed=0)
    image = s.image.copy()
    x, y = np.rint(s.corners[index]).astype(int)
    r = 20
    image[y - r:y + r + 1, x - r:x + r + 1] = 128
    return s, image, index


def test_failed_fit_is_not_returned_as_refined(monkeypatch):
    s, image, index = _occluded()
    coarse = s.corners + 0.3
    result = refine_corners(image, coarse, pattern_size=s.pattern_size)
    assert result.status[index] != "ok" and np.isnan(result.corners[index]).all()
    monkeypatch.setattr(calib.compat, "find_board",
                        lambda *a, **k: (True, coarse.astype(np.float32).reshape(-1, 1, 2)))
    found, corners = calib.findChessboardCorners(image, s.pattern_size)
    diag = calib.last_diagnostics()
    assert found is False  # documented: a board with an unrefinable corner is not found
    assert diag.status[index] == calib.CornerStatus.UNREFINED
    assert diag.reason[index].startswith("no corner structure in the window; not-junction: ")
    np.testing.assert_array_equal(corners.reshape(-1, 2), coarse.astype(np.float32))


def test_no_returned_corner_is_an_untouched_coarse_corner():
    """Wherever calib says found, every corner moved off OpenCV's coarse corner or is ok/fallback."""
    s = make_scenario("wide", seed=0)
    found, coarse = cv2.findChessboardCorners(s.image, s.pattern_size)
    ok, corners = calib.findChessboardCorners(s.image, s.pattern_size)
    assert found and ok
    status = calib.last_diagnostics().status
    reason = calib.last_diagnostics().reason
    assert all(st == "ok" or (st == "fallback" and r.startswith("cv2.cornerSubPix, half-window"))
               for st, r in zip(status, reason))
    assert not np.any(np.all(corners.reshape(-1, 2) == coarse.reshape(-1, 2), axis=1))


def test_grid_check_flags_a_corner_off_its_lines():
    s = make_scenario("barrel", seed=0)
    corners = s.corners.copy()
    corners[22] += (0.0, 6.0)  # squares ~85 px: the tolerance is 5% of a square, 4.3 px
    square = local_square_size(corners, s.pattern_size)
    distance, predicted, disagrees = grid_disagreement(corners, s.pattern_size, np.ones(len(corners), bool), square)
    # the corner, and perhaps its 4 grid neighbours (their predictions lean on it)
    assert disagrees[22] and disagrees.sum() <= 5
    assert np.linalg.norm(predicted[22] - s.corners[22]) < 0.5
    clean = grid_disagreement(s.corners, s.pattern_size, np.ones(len(corners), bool), square)[2]
    assert not clean.any()


def test_board_search_is_bounded_on_a_24_megapixel_noise_image():
    noise = np.random.default_rng(0).integers(0, 256, (4000, 6000), dtype=np.uint8)
    t0 = time.perf_counter()
    found, _ = calib.findChessboardCorners(noise, (9, 6))
    assert not found
    assert time.perf_counter() - t0 < 60.0  # generous; the benchmark records the real time


def test_time_limit_stops_a_long_call():
    t0 = time.perf_counter()
    with pytest.raises(TimeLimitExceeded, match="longer than 0.5 s"):
        call_with_time_limit(time.sleep, 30.0, seconds=0.5)
    assert time.perf_counter() - t0 < 10.0
    assert call_with_time_limit(max, 2, 3, seconds=30.0) == 3
    with pytest.raises(ZeroDivisionError):
        call_with_time_limit(divmod, 1, 0, seconds=30.0)


BAD_IMAGES = {
    "1x1": (np.zeros((1, 1), np.uint8), ValueError, "at least 8x8 pixels; got 1x1"),
    "empty": (np.zeros((0, 0), np.uint8), ValueError, r"image is empty \(shape \(0, 0\)\)"),
    "nan": (np.full((64, 64), np.nan, np.float32), ValueError, "4096 NaN or infinite values of 4096"),
    "int32": (np.zeros((64, 64), np.int32), TypeError, "uint8, uint16, float32 or float64; got int32"),
    "none": (None, TypeError, "image must be a numpy array.*got NoneType"),
}


@pytest.mark.parametrize("case", sorted(BAD_IMAGES))
def test_find_chessboard_corners_rejects_bad_images(case):
    image, error, message = BAD_IMAGES[case]
    with pytest.raises(error, match=message):
        calib.findChessboardCorners(image, (9, 6))
    with pytest.raises(cv2.error):  # still what OpenCV users catch
        calib.findChessboardCorners(image, (9, 6))


@pytest.mark.parametrize("case", sorted(BAD_IMAGES))
def test_detect_corners_rejects_bad_images(case):
    image, error, message = BAD_IMAGES[case]
    with pytest.raises(error, match=message):
        detect_corners(image, (9, 6))


@pytest.mark.parametrize("case", ["1x1", "empty", "nan", "none"])
def test_corner_subpix_rejects_bad_images(case):
    image, error, _ = BAD_IMAGES[case]
    pts = np.array([[[20.0, 20.0]]], np.float32)
    match = {"1x1": "at least 8x8 pixels; got 1x1", "empty": "too small for winSize|empty",
             "nan": "NaN or infinite", "none": "numpy array"}[case]
    with pytest.raises(error, match=match):
        calib.cornerSubPix(image, pts, (5, 5), (-1, -1), CRITERIA)


def test_corner_subpix_accepts_float64_images():
    s = make_scenario("frontal", seed=0)
    _, coarse = cv2.findChessboardCorners(s.image, s.pattern_size)
    out = calib.cornerSubPix(s.image.astype(np.float64), coarse.copy(), (11, 11), (-1, -1), CRITERIA)
    ref = calib.cornerSubPix(s.image, coarse.copy(), (11, 11), (-1, -1), CRITERIA)
    assert np.abs(out - ref).max() < 1e-3


def test_float_image_of_the_board_is_found():
    s = make_scenario("frontal", seed=0)
    found, corners = calib.findChessboardCorners(s.image.astype(np.float32) / 255.0, s.pattern_size)
    assert found
    assert np.abs(corners.reshape(-1, 2) - s.corners).max() < 0.05


def test_pipeline_stops_a_board_search_at_its_time_limit(tmp_path, monkeypatch):
    import calib.pipeline
    from calib.config import DetectorConfig

    path = tmp_path / "noise.png"
    cv2.imwrite(str(path), np.random.default_rng(0).integers(0, 256, (1000, 1500), dtype=np.uint8))
    monkeypatch.setattr(calib.pipeline, "IMAGE_TIME_LIMIT_S", 0.5)
    t0 = time.perf_counter()
    record = calib.pipeline.detect_image(path, (9, 6), DetectorConfig())
    assert record.status == calib.pipeline.STATUS_ERROR
    assert "time limit" in record.reason
    assert time.perf_counter() - t0 < 15.0  # OpenCV alone takes ~20 s on this image


def test_corner_subpix_names_a_window_too_large_for_the_image():
    with pytest.raises(ValueError, match=r"image of 10x10 pixels is too small for winSize \(5, 5\).*15x15"):
        calib.cornerSubPix(np.zeros((10, 10), np.uint8), np.array([[[5.0, 5.0]]], np.float32), (5, 5), (-1, -1),
                           CRITERIA)
