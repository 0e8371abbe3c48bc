"""The compiled grey conversion of 8-bit colour photos equals the float64 BT.601 formula, bit for bit."""

import numpy as np
import pytest

from calib._image import as_gray_float, as_gray_uint8


def _reference(image):
    return np.clip(np.rint(as_gray_float(image)), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("shape", [(48, 64, 3), (37, 53, 4), (17, 25, 3)])
def test_colour8_to_grey_is_the_float64_formula_rounded(shape):
    rng = np.random.default_rng(sum(shape))
    image = rng.integers(0, 256, shape, dtype=np.uint8)
    np.testing.assert_array_equal(as_gray_uint8(image), _reference(image))
    strided = image[::2, ::3]
    np.testing.assert_array_equal(as_gray_uint8(strided), _reference(strided))


def test_known_grey_levels():
    # B = G = 0, R = 5: 0.299 * 5 = 1.495 -> 1; grey 128 stays 128; white stays 255
    image = np.array([[[0, 0, 5], [128, 128, 128], [255, 255, 255]]], dtype=np.uint8).repeat(8, 0).repeat(3, 1)
    out = as_gray_uint8(image)
    assert out.dtype == np.uint8 and out.shape == (8, 9)
    np.testing.assert_array_equal(out[0, ::3], [1, 128, 255])
    np.testing.assert_array_equal(out, _reference(image))


def test_single_channel_is_a_view():
    image = np.zeros((10, 12, 1), dtype=np.uint8)
    assert np.shares_memory(as_gray_uint8(image), image)
