"""Tests of calib.baselines.harris_refine."""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest
from scipy.special import erf

from calib.baselines import harris_refine, harris_response


def junction(shape, corner, theta1, theta2, *, blur=1.0, low=40.0, high=200.0):
    """Blurred X-junction (erf edges, pixel box as a Gaussian), float64."""
    y, x = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    s_e = np.sqrt(blur**2 + 1.0 / 12.0)
    s1 = -np.sin(theta1) * (x - corner[0]) + np.cos(theta1) * (y - corner[1])
    s2 = -np.sin(theta2) * (x - corner[0]) + np.cos(theta2) * (y - corner[1])
    e1, e2 = erf(s1 / (np.sqrt(2) * s_e)), erf(s2 / (np.sqrt(2) * s_e))
    return 0.5 * (low + high) + 0.5 * (high - low) * e1 * e2


def rendered_board(*, blur=1.0, noise=2.0, seed=0):
    """A tilted 7x5-corner board under a homography, area-integrated, blurred, noisy, uint8.

    Returns copies of the image and the exact inner corners, (x, y) with integer values at
    pixel centres.
    """
    image, corners = _rendered_board(blur, noise, seed)
    return image.copy(), corners.copy()


@functools.lru_cache(maxsize=None)
def _rendered_board(blur, noise, seed, supersample=6):
    rng = np.random.default_rng(seed)
    width, height, square = 400, 300, 1.0
    board = np.array([[0, 0], [8, 0], [8, 6], [0, 6]], np.float64) * square  # outer squares, board units
    image_quad = np.array([[52.3, 41.7], [351.8, 63.2], [330.4, 262.9], [70.6, 240.1]])
    h_img_board = cv2.getPerspectiveTransform(board.astype(np.float32), image_quad.astype(np.float32))
    # Render on a fine grid: sample (i, j) covers image x in [i/s - 0.5, (i+1)/s - 0.5).
    fine = np.mgrid[0 : height * supersample, 0 : width * supersample].astype(np.float64)
    q_fine = np.stack([fine[1], fine[0]], axis=-1).reshape(-1, 1, 2)
    q_fine = (q_fine + 0.5) / supersample - 0.5
    p = cv2.perspectiveTransform(q_fine, np.linalg.inv(h_img_board)).reshape(height * supersample, width * supersample, 2)
    inside = (p[..., 0] >= 0) & (p[..., 0] < 8) & (p[..., 1] >= 0) & (p[..., 1] < 6)
    parity = (np.floor(p[..., 0]).astype(int) + np.floor(p[..., 1]).astype(int)) % 2 == 0
    fine_img = np.where(inside & parity, 30.0, 210.0).astype(np.float32)
    fine_img = cv2.GaussianBlur(fine_img, (0, 0), blur * supersample)
    img = fine_img.reshape(height, supersample, width, supersample).mean(axis=(1, 3))
    img = np.clip(np.rint(img + rng.normal(0.0, noise, img.shape)), 0, 255).astype(np.uint8)
    gx, gy = np.meshgrid(np.arange(1, 8), np.arange(1, 6))
    p_corners = np.stack([gx.ravel(), gy.ravel()], axis=-1).astype(np.float64).reshape(-1, 1, 2)
    corners = cv2.perspectiveTransform(p_corners, h_img_board).reshape(-1, 2)
    return img, corners


def rms(e):
    return float(np.sqrt(np.mean(np.sum(np.square(e), axis=1))))


# --- accuracy --------------------------------------------------------------------------------


@pytest.mark.parametrize("theta", [0.0, np.pi / 4, 0.3])
def test_symmetric_junction_at_pixel_centre_is_exact(theta):
    # Point symmetry about the corner makes the response point-symmetric, so the 3x3
    # paraboloid's linear terms vanish: the answer is the pixel centre to rounding.
    image = junction((41, 41), (20.0, 20.0), theta, theta + np.pi / 2).astype(np.float32)
    refined = harris_refine(image, [[18.6, 21.3]])
    np.testing.assert_allclose(refined, [[20.0, 20.0]], atol=1e-4)


def test_off_grid_junction_is_within_a_few_hundredths():
    rng = np.random.default_rng(1)
    errors = []
    for _ in range(20):
        corner = 20.0 + rng.uniform(-0.5, 0.5, 2)
        theta = rng.uniform(0, np.pi / 2)
        image = junction((41, 41), corner, theta, theta + np.pi / 2, blur=0.8).astype(np.float32)
        coarse = np.rint(corner) + rng.integers(-2, 3, 2)
        errors.append(harris_refine(image, coarse[None])[0] - corner)
    assert rms(np.array(errors)) < 0.05  # px; the paraboloid's bias on a Gaussian-like peak


def test_rendered_board_error_well_below_half_pixel():
    image, truth = rendered_board(blur=1.0, noise=2.0)
    rng = np.random.default_rng(2)
    coarse = truth + rng.uniform(-1.5, 1.5, truth.shape)
    refined = harris_refine(image, coarse)
    errors = refined - truth
    assert rms(errors) < 0.15  # px
    assert np.abs(errors).max() < 0.4  # px


def test_rendered_board_with_opencv_coarse_corners():
    image, truth = rendered_board(blur=0.8, noise=1.0, seed=4)
    found, coarse = cv2.findChessboardCorners(image, (7, 5))
    assert found
    coarse = coarse.reshape(-1, 2).astype(np.float64)
    # OpenCV may return the grid reversed; match each detection to its nearest true corner.
    nearest = np.argmin(np.linalg.norm(coarse[:, None] - truth[None], axis=-1), axis=1)
    refined = harris_refine(image, coarse)
    assert rms(refined - truth[nearest]) < 0.15  # px


# --- shapes, dtypes, colour ------------------------------------------------------------------


@pytest.mark.parametrize("dtype, scale", [(np.uint8, 1.0), (np.uint16, 257.0), (np.float32, 1.0), (np.float64, 1.0)])
def test_dtypes_give_same_corners(dtype, scale):
    image, truth = rendered_board(blur=1.0, noise=2.0)
    reference = harris_refine(image, truth + 0.7)
    converted = (image.astype(np.float64) * scale).astype(dtype)
    refined = harris_refine(converted, truth + 0.7)
    assert refined.dtype == np.float64 and refined.shape == truth.shape
    np.testing.assert_allclose(refined, reference, atol=1e-3)  # px


def test_colour_image_and_n_1_2_corners():
    image, truth = rendered_board()
    bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    refined = harris_refine(bgr, truth.astype(np.float32).reshape(-1, 1, 2))
    assert refined.shape == (len(truth), 2) and refined.dtype == np.float64
    np.testing.assert_allclose(refined, harris_refine(image, truth), atol=1e-6)


def test_corners_outside_image_or_nan_become_nan_without_raising():
    image, truth = rendered_board()
    coarse = np.vstack([truth[:2], [[np.nan, 10.0], [-5.0, 10.0], [10.0, 400.0]]])
    refined = harris_refine(image, coarse)
    assert np.all(np.isfinite(refined[:2]))
    assert np.all(np.isnan(refined[2:]))


def test_empty_corners():
    image, _ = rendered_board()
    refined = harris_refine(image, np.zeros((0, 2)))
    assert refined.shape == (0, 2) and refined.dtype == np.float64


def test_box_window_is_opencv_corner_harris():
    image, truth = rendered_board()
    gray = image.astype(np.float32)
    np.testing.assert_array_equal(harris_response(gray, window="box", block_size=3), cv2.cornerHarris(gray, 3, 3, 0.04))
    refined = harris_refine(image, truth, window="box")
    assert refined.shape == truth.shape and np.all(np.isfinite(refined))
    # Stays within the search window plus the 1 px paraboloid step.
    assert np.all(np.abs(refined - np.rint(truth)) <= 5 + 1)


def test_result_stays_near_search_window():
    image, truth = rendered_board()
    refined = harris_refine(image, truth + 9.0, half_window=2)  # the true corner is out of reach
    assert np.all(np.abs(refined - np.rint(truth + 9.0)) <= 2 + 1)


# --- guards ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "corners, kwargs, match",
    [
        (np.zeros((4, 3)), {}, r"corners must have shape \(N, 2\) or \(N, 1, 2\); got \(4, 3\)"),
        (np.zeros(2), {}, r"corners must have shape \(N, 2\) or \(N, 1, 2\); got \(2,\)"),
        (np.zeros((4, 2)), dict(half_window=0), "half_window must be an integer >= 1; got 0"),
        (np.zeros((4, 2)), dict(half_window=2.5), "half_window must be an integer >= 1; got 2.5"),
        (np.zeros((4, 2)), dict(window="disc"), "window must be 'gaussian' or 'box'; got 'disc'"),
        (np.zeros((4, 2)), dict(ksize=4), "ksize must be 1, 3, 5 or 7; got 4"),
        (np.zeros((4, 2)), dict(k=0.3), r"k must be in \(0, 0.25\); got 0.3"),
        (np.zeros((4, 2)), dict(integration_sigma=0.0), "integration_sigma must be > 0 pixels; got 0.0"),
        (np.zeros((4, 2)), dict(window="box", block_size=1), "block_size must be an integer >= 2; got 1"),
    ],
)
def test_guards(corners, kwargs, match):
    image = np.zeros((32, 32), np.uint8)
    with pytest.raises(ValueError, match=match):
        harris_refine(image, corners, **kwargs)


def test_bad_images_raise():
    with pytest.raises(ValueError, match="image must have shape"):
        harris_refine(np.zeros((32, 32, 2), np.uint8), np.zeros((1, 2)))
    with pytest.raises(TypeError, match="image must be uint8, uint16, float32 or float64; got int32"):
        harris_refine(np.zeros((32, 32), np.int32), np.zeros((1, 2)))
    with pytest.raises(TypeError, match="corners must be a numeric array"):
        harris_refine(np.zeros((32, 32), np.uint8), np.array([["a", "b"]]))


def test_synth_scenario_error_well_below_half_pixel():
    synth = pytest.importorskip("calib.synth")
    shot = synth.make_scenario("small", seed=0)  # 12 px squares, blur 1 px, noise 2 levels
    found, coarse = cv2.findChessboardCorners(shot.image, shot.pattern_size)
    assert found
    refined = harris_refine(shot.image, coarse)
    errors = synth.match_to_truth(refined, shot.corners, shot.pattern_size)
    assert rms(errors) < 0.2  # px (measured 0.10)
