"""Accuracy regression on seeded synthetic scenes with exact ground truth.

Tolerances are in pixels and derived from the Cramér-Rao bound of each scene
(calib.crlb): calib's default must stay within 1.35x the bound (measured:
1.0-1.15x), and at most half the error of OpenCV's cornerSubPix.
"""

import cv2
import numpy as np
import pytest

import calib
from calib.crlb import crlb_for_synthetic
from calib.synth import match_to_truth

CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
SCENES = ["frontal", "tilted", "barrel", "small", "lowcontrast"]


def _rms(errors):
    return float(np.sqrt(np.mean(np.sum(errors**2, axis=1))))


@pytest.fixture(scope="module", params=SCENES)
def scene(request, scenario):
    return scenario(request.param)


def _coarse(scene):
    ok, corners = cv2.findChessboardCorners(scene.image, scene.pattern_size)
    assert ok
    return corners.reshape(-1, 2)


def test_subpixel_edge_is_within_bound_and_beats_opencv(scene):
    coarse = _coarse(scene)
    result = calib.refine_corners(scene.image, coarse, pattern_size=scene.pattern_size)
    assert (result.status == "ok").all()
    rms = _rms(match_to_truth(result.corners, scene.corners, scene.pattern_size))
    bound = float(np.sqrt(np.mean(crlb_for_synthetic(scene) ** 2)))
    opencv = cv2.cornerSubPix(scene.image, coarse.astype(np.float32).copy(), (11, 11), (-1, -1), CRITERIA)
    opencv5 = cv2.cornerSubPix(scene.image, coarse.astype(np.float32).copy(), (5, 5), (-1, -1), CRITERIA)
    best_opencv = min(_rms(match_to_truth(c, scene.corners, scene.pattern_size)) for c in (opencv, opencv5))
    assert rms <= 1.35 * bound, f"{scene.name}: {rms:.4f} px vs CRLB {bound:.4f} px"
    assert rms <= 0.5 * best_opencv, f"{scene.name}: {rms:.4f} px vs OpenCV {best_opencv:.4f} px"


def test_uncertainty_estimate_matches_actual_error(scene):
    """sigma_px predicts the actual per-axis RMS error within 35 %."""
    result = calib.refine_corners(scene.image, _coarse(scene), pattern_size=scene.pattern_size)
    errors = match_to_truth(result.corners, scene.corners, scene.pattern_size)
    actual = np.sqrt(np.mean(errors**2))  # per axis
    predicted = np.sqrt(np.mean(result.sigma_px**2))
    assert 0.65 <= actual / predicted <= 1.35, f"{scene.name}: actual {actual:.4f}, predicted {predicted:.4f}"


def test_paper_method_is_recognisable_and_sub_pixel(scene):
    """The paper's method as published: clearly sub-pixel, but limited by its
    edge points near the corner (0.04-0.2 px here), hence the improvements."""
    result = calib.refine_corners(scene.image, _coarse(scene), method="paper", pattern_size=scene.pattern_size)
    rms = _rms(match_to_truth(result.corners, scene.corners, scene.pattern_size))
    assert 0.01 < rms < 0.25, f"{scene.name}: {rms:.4f} px"
    assert set(np.unique(result.form)) <= {1, 2, 3}


def test_16bit_refines_at_full_depth(scenario):
    """A 16-bit render of the same scene refines at least as well as 8-bit."""
    from calib.synth import render_board

    base = scenario("frontal")
    img16 = render_board(base.camera, base.rvec, base.tvec, base.board, blur_sigma=base.blur_sigma,
                         noise_sigma=base.noise_sigma, bit_depth=16, rng=1).image
    assert img16.dtype == np.uint16
    found, corners = calib.findChessboardCorners(img16, base.pattern_size)
    assert found and corners.dtype == np.float32
    rms = _rms(match_to_truth(corners.reshape(-1, 2), base.corners, base.pattern_size))
    assert rms <= 1.35 * float(np.sqrt(np.mean(crlb_for_synthetic(base) ** 2)))


def test_strongly_distorted_border_corners():
    """A tilted board in the corner of a k1 = -0.3 frame (the demo's view 9):
    the grid lines bend most at the board's last column, where one corner
    fails its first fit.  Leaving it out of the curvature fits and repeating
    the curvature pass keep the worst corner within 4x the bound (0.16 px
    with neither, 0.045 px with the first only)."""
    from calib.synth import Board, Camera, render_board

    camera = Camera(
        np.array([[762.7223, 0.0, 643.2], [0.0, 755.1706, 476.9], [0.0, 0.0, 1.0]]),
        np.array([-0.3, 0.09, 0.0003, -0.0002, -0.01]),
        (1280, 960),
    )
    board = Board((9, 6), 25.0, 1.0)
    rvec = np.array([-0.69856, -0.23674, 0.22741])
    tvec = np.array([72.633, -195.773, 356.424])
    shot = render_board(camera, rvec, tvec, board, blur_sigma=1.0, noise_sigma=2.0, rng=np.random.default_rng([0, 9]))
    ok, coarse = cv2.findChessboardCorners(shot.image, (9, 6))
    assert ok
    result = calib.refine_corners(shot.image, coarse, pattern_size=(9, 6))
    errors = match_to_truth(result.corners, shot.corners, (9, 6))
    worst = float(np.nanmax(np.linalg.norm(errors, axis=1)))
    rms = _rms(errors)
    bound = float(np.sqrt(np.mean(crlb_for_synthetic(shot) ** 2)))
    assert (result.status == "ok").sum() >= 53
    assert rms <= 1.5 * bound, f"{rms:.4f} px vs CRLB {bound:.4f} px"
    assert worst < 4 * bound, f"worst corner {worst:.3f} px"
