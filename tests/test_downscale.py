"""The compiled area downscaling of the board search (calib._downscale_kernel) against cv2.resize."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib._downscale_kernel import area_downscale
from calib.detect import COARSE_MAX_SIDE, find_board


@pytest.mark.parametrize("factor", [3, 4, 5, 7])
def test_area_downscale_is_opencvs_inter_area_bit_for_bit(factor):
    rng = np.random.default_rng(factor)
    h, w = 41 * factor, 67 * factor
    # random levels, and flat blocks whose means fall on halves and thirds (the rounding cases)
    image = rng.integers(0, 256, (h + 2, w + 1), dtype=np.uint8)
    image[:factor, : 20 * factor] = np.repeat(np.arange(20, dtype=np.uint8) * 13, factor)[None]
    crop = image[:h, :w]  # a view with the parent's strides, as find_board passes it
    want = cv2.resize(crop, (w // factor, h // factor), interpolation=cv2.INTER_AREA)
    got = area_downscale(crop, factor)
    assert got.shape == want.shape
    assert np.array_equal(got, want)
    assert np.array_equal(area_downscale(np.ascontiguousarray(crop), factor), want)


def test_area_downscale_rejects_factor_two_and_partial_blocks():
    image = np.zeros((12, 12), dtype=np.uint8)
    with pytest.raises(ValueError, match="factor must be 3 to 256"):
        area_downscale(image, 2)
    with pytest.raises(ValueError, match="not whole blocks"):
        area_downscale(image[:11], 3)


def test_find_board_at_one_third_same_as_with_opencvs_resize(monkeypatch):
    """A board image searched at 1/3: the same corners whichever computes the copy."""
    from calib.synth import make_scenario

    scene = make_scenario("frontal", seed=0)
    image = cv2.resize(scene.image, None, fx=6.0, fy=6.0, interpolation=cv2.INTER_CUBIC)
    assert -(-max(image.shape) // COARSE_MAX_SIDE) == 3
    found, corners = find_board(image, scene.pattern_size)
    assert found

    import calib._downscale_kernel as kernel

    def opencv(crop, factor):
        return cv2.resize(crop, (crop.shape[1] // factor, crop.shape[0] // factor), interpolation=cv2.INTER_AREA)

    monkeypatch.setattr(kernel, "area_downscale", opencv)
    found_cv, corners_cv = find_board(image, scene.pattern_size)
    assert found_cv
    assert np.array_equal(corners, corners_cv)
