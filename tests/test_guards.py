"""Every argument guard of the detector and refiner fires, with a message naming the argument."""

import numpy as np
import pytest

import calib
from calib._image import as_gray_float, as_gray_uint8
from calib.detect import check_pattern_size, find_coarse_corners

IMG = np.full((40, 50), 100, np.uint8)


@pytest.mark.parametrize(
    "corners, match",
    [
        (np.zeros((5, 3)), r"corners must have shape \(N, 2\) or \(N, 1, 2\); got \(5, 3\)"),
        (np.zeros((5, 2, 1)), r"corners must have shape"),
        (np.array([[1.0, np.nan]]), "corners must be finite"),
    ],
)
def test_refine_rejects_bad_corners(corners, match):
    with pytest.raises(ValueError, match=match):
        calib.refine_corners(IMG, corners)


def test_refine_rejects_unknown_method():
    with pytest.raises(ValueError, match="method must be one of subpixel-edge, paper; got 'edges'"):
        calib.refine_corners(IMG, np.zeros((1, 2)), method="edges")


def test_refine_handles_empty_and_outside_corners_without_raising():
    empty = calib.refine_corners(IMG, np.zeros((0, 2)))
    assert empty.corners.shape == (0, 2) and empty.sigma_px.shape == (0,)
    out = calib.refine_corners(IMG, np.array([[-5.0, 10.0], [25.0, 20.0]]))
    assert out.status[0] == calib.CornerStatus.OUTSIDE and out.reason[0] == "the coarse corner lies outside the image"
    assert np.isnan(out.corners[0]).all()
    assert out.status[1] == calib.CornerStatus.NOT_JUNCTION and out.reason[1]  # a flat image has no junction


@pytest.mark.parametrize(
    "image, error, match",
    [
        (np.zeros((40, 50, 2), np.uint8), ValueError, r"image must have shape \(H, W\), \(H, W, 1\), \(H, W, 3\)"),
        (np.zeros((40, 50), np.int32), TypeError, "image must be uint8, uint16, float32 or float64; got int32"),
        (np.zeros((4, 50), np.uint8), ValueError, "image must be at least 8x8 pixels; got 50x4"),
    ],
)
def test_image_guards(image, error, match):
    with pytest.raises(error, match=match):
        as_gray_float(image)
    with pytest.raises(error, match=match):
        calib.refine_corners(image, np.zeros((1, 2)))


def test_grey_conversions_keep_depth_and_scale():
    bgr16 = np.zeros((10, 10, 3), np.uint16)
    bgr16[..., 2] = 65535  # pure red in BGR
    np.testing.assert_allclose(as_gray_float(bgr16), 0.299 * 65535)
    assert as_gray_uint8(bgr16).dtype == np.uint8
    assert int(as_gray_uint8(bgr16)[0, 0]) == round(0.299 * 255)
    flat = np.full((10, 10), 3.5)
    assert (as_gray_uint8(flat) == 0).all()  # a constant float image has no range to stretch


@pytest.mark.parametrize("pattern", [(9,), (9, 1), (9.5, 6), "9x6", None])
def test_pattern_size_guard(pattern):
    with pytest.raises(ValueError, match="pattern_size must be two integers"):
        check_pattern_size(pattern)


def test_detector_guards():
    with pytest.raises(ValueError, match="method must be one of subpixel-edge, paper, opencv, sb, harris; got 'x'"):
        calib.detect_corners(IMG, (9, 6), method="x")
    with pytest.raises(ValueError, match="coarse must be 'classic' or 'sb'; got 'fast'"):
        find_coarse_corners(IMG, (9, 6), coarse="fast")
    with pytest.raises(ValueError, match="coarse must be 'classic' or 'sb'; got 'fast'"):
        calib.findChessboardCorners(IMG, (9, 6), coarse="fast")


def test_detect_reports_missing_board_without_raising():
    for method in calib.DETECTOR_METHODS:
        d = calib.detect_corners(IMG, (9, 6), method=method)
        assert not d.found and d.corners is None
        assert d.reason.startswith("board not found"), d.reason
