"""Grey values converted near the corners only (issue 9): the same refinement as over the whole image."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import calib
import calib.refine.corners as corners_module
from calib._image import as_gray_float, fill_gray_float
from calib.demo import demo_camera, demo_poses
from calib.refine import refine_corners
from calib.refine.relocate import corner_subpix_by_square
from calib.synth import Board, render_board

RNG = np.random.default_rng(3)
IMAGES = {
    "uint8 BGR": RNG.integers(0, 256, (40, 50, 3), dtype=np.uint8),
    "uint16 grey": RNG.integers(0, 65536, (40, 50), dtype=np.uint16),
    "float32 BGRA": RNG.random((40, 50, 4)).astype(np.float32),
    "uint8 (H, W, 1)": RNG.integers(0, 256, (40, 50, 1), dtype=np.uint8),
}


@pytest.mark.parametrize("name", IMAGES)
def test_fill_gray_float_is_as_gray_float_inside_its_box_and_zero_outside(name):
    image = IMAGES[name]
    gray = np.zeros(image.shape[:2])
    fill_gray_float(gray, image, np.array([[10.0, 12.0], [30.0, 20.0], [np.nan, 0.0]]), 4.5)
    box = (slice(7, 26), slice(5, 36))  # floor(12 - 4.5) .. ceil(20 + 4.5), floor(10 - 4.5) .. ceil(30 + 4.5)
    np.testing.assert_array_equal(gray[box], as_gray_float(image)[box])
    outside = np.ones(gray.shape, dtype=bool)
    outside[box] = False
    assert not gray[outside].any()


def test_fill_gray_float_clips_its_box_to_the_image():
    image = IMAGES["uint8 BGR"]
    gray = np.zeros(image.shape[:2])
    fill_gray_float(gray, image, np.array([[1.0, 38.0]]), 6.0)
    np.testing.assert_array_equal(gray[32:, :8], as_gray_float(image)[32:, :8])  # rows 32..39, columns 0..7
    assert not gray[:32].any() and not gray[:, 8:].any()
    fill_gray_float(gray, image, np.array([[-100.0, -100.0]]), 6.0)  # entirely outside: nothing written
    fill_gray_float(gray, image, np.zeros((0, 2)), 6.0)
    assert not gray[:32].any()


@pytest.fixture(scope="module")
def relocating_view():
    """A demo view (1280x960, barrel distortion) on which some corners need re-location."""
    camera = demo_camera()
    board = Board((9, 6), 25.0, margin=1.0)
    rvec, tvec = demo_poses(20, camera, board, seed=0, blur_sigma=1.0)[9]
    view = render_board(camera, rvec, tvec, board, blur_sigma=1.0, noise_sigma=2.0, rng=np.random.default_rng([0, 9]))
    coarse = calib.find_coarse_corners(view.image, (9, 6))
    assert coarse is not None
    # as a colour photo: an 8-bit grey image is read in place, a colour one is converted near the corners only
    return cv2.cvtColor(view.image, cv2.COLOR_GRAY2BGR), coarse


def test_refine_corners_near_the_corners_equals_the_whole_image(monkeypatch, relocating_view):
    image, coarse = relocating_view
    near = refine_corners(image, coarse, pattern_size=(9, 6))
    assert near.relocated.sum() >= 1  # the re-location's own fills are exercised too

    def whole_image(gray, image, points, margin):
        gray[...] = as_gray_float(image)

    monkeypatch.setattr(corners_module, "fill_gray_float", whole_image)
    whole = refine_corners(image, coarse, pattern_size=(9, 6))
    np.testing.assert_array_equal(near.corners, whole.corners)
    np.testing.assert_array_equal(near.sigma_px, whole.sigma_px)
    assert list(near.status) == list(whole.status)
    grey = refine_corners(image[..., 0].copy(), coarse, pattern_size=(9, 6))  # uint8, read in place
    np.testing.assert_allclose(grey.corners, near.corners, atol=1e-9, rtol=0)  # cornerSubPix on uint8 vs a float32 box


def test_corner_subpix_by_square_on_float64_converts_a_box_only(relocating_view):
    image, coarse = relocating_view
    start = coarse[::7] + np.array([1.5, -1.0])
    square = np.full(len(start), 40.0)
    gray = as_gray_float(image)
    boxed, half = corner_subpix_by_square(gray, start, square)
    whole, _ = corner_subpix_by_square(gray.astype(np.float32), start, square)
    assert (half == 16).all()
    # the same iteration; only the float32 rounding of the coordinates differs (box-relative vs absolute)
    np.testing.assert_allclose(boxed, whole, atol=2e-4, rtol=0)
