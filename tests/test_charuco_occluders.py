"""Occluders in the ChArUco renderer, and calib's corners behind them (benchmarks/accuracy_charuco.py's scenario)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.charuco import detect_charuco
from calib.synth.charuco import (CHARUCO_OCCLUDERS, Occluder, make_charuco_scenario, occluded_corners,
                                 occluder_distance, render_charuco)


@pytest.fixture(scope="module")
def scenes():
    """The frontal scenario, and the same view behind the occluders of ``charuco-occluded``."""
    return make_charuco_scenario("charuco-frontal"), make_charuco_scenario("charuco-occluded")


def test_occluder_changes_the_image_only_where_it_reaches_and_is_its_grey_inside(scenes):
    (clear, _, _), (hidden, _, _) = scenes
    occluders = CHARUCO_OCCLUDERS["charuco-occluded"]
    assert np.array_equal(hidden.corners, clear.corners)
    far = occluder_distance(clear.image_float.shape, occluders) > 3.0 * clear.blur_sigma + 1.0
    assert 0.5 < far.mean() < 0.99
    assert np.abs(hidden.image_float - clear.image_float)[far].max() < 0.05  # grey levels, contrast 190: 0.036
    for occ in occluders:
        inside = occluder_distance(clear.image_float.shape, (occ,)) == 0
        depth = cv2.distanceTransform(inside.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        deep = hidden.image_float[depth > 4.0]
        assert deep.size > 200 and np.abs(deep - occ.grey).max() < 0.35  # the board's edges under it: 0.31 max


def test_occluder_area_is_its_polygons_to_a_tenth_of_a_percent():
    from calib.observations import Board
    from calib.synth import Camera

    board = Board.charuco((4, 3), 25.0, 18.75, "DICT_4X4_50")
    camera = Camera.from_fov((160, 120), 60.0)
    square = Occluder(((40.3, 30.6), (100.3, 30.6), (100.3, 80.6), (40.3, 80.6)), 255.0)
    # the board far behind the camera's view: the scene is the white paper (220) everywhere
    rvec, tvec = np.zeros(3), np.array([1e4, 0.0, 100.0])
    paper, _ = render_charuco(camera, rvec, tvec, board, blur_sigma=1.0, noise_sigma=0.0)
    card, _ = render_charuco(camera, rvec, tvec, board, blur_sigma=1.0, noise_sigma=0.0, occluders=(square,))
    assert np.allclose(paper.image_float, 220.0)
    area = float(np.sum(card.image_float - paper.image_float)) / (255.0 - 220.0)
    assert abs(area - 60.0 * 50.0) < 3.0, area  # pixels; blur and box integration keep the area
    # two overlapping cards: the later one is in front
    front = Occluder(((70.0, 50.0), (130.0, 50.0), (130.0, 100.0), (70.0, 100.0)), 100.0)
    both, _ = render_charuco(camera, rvec, tvec, board, blur_sigma=1.0, noise_sigma=0.0, occluders=(square, front))
    assert abs(both.image_float[70, 85] - 100.0) < 1e-6 and abs(both.image_float[40, 50] - 255.0) < 1e-6
    assert abs(both.image_float[40, 85] - 255.0) < 1e-6 and abs(both.image_float[90, 120] - 100.0) < 1e-6


def test_occluded_corners_are_those_within_three_sigma_and_a_pixel():
    occ = Occluder(((10.0, 10.0), (30.0, 10.0), (30.0, 30.0), (10.0, 30.0)))
    corners = [(20.0, 20.0), (33.9, 20.0), (34.1, 20.0), (20.0, 6.2), (5.0, 5.0)]
    assert occluded_corners(corners, (occ,), 1.0).tolist() == [True, True, False, True, False]
    assert occluded_corners(corners, (occ,), 0.5).tolist() == [True, False, False, False, False]
    assert not occluded_corners(corners, (), 1.0).any()
    with pytest.raises(ValueError, match="polygon must be"):
        Occluder(((0.0, 0.0), (1.0, 1.0)))
    with pytest.raises(ValueError, match="grey must be"):
        Occluder(((0.0, 0.0), (1.0, 1.0), (0.0, 1.0)), 300.0)


def test_calib_returns_no_occluded_corner_and_every_clear_one_opencv_finds(scenes):
    _, (synthetic, inside, board) = scenes
    occluded = occluded_corners(synthetic.corners, CHARUCO_OCCLUDERS["charuco-occluded"], synthetic.blur_sigma)
    assert np.flatnonzero(occluded & inside).tolist() == [9, 10, 16, 17, 26, 27]
    ours = detect_charuco(synthetic.image, board)
    cv = detect_charuco(synthetic.image, board, method="opencv")
    placed = ours.ids[np.isfinite(ours.corners).all(1)]
    assert not occluded[placed].any()
    assert set(cv.ids[~occluded[cv.ids]]) <= set(placed)
    err = np.linalg.norm(ours.corners - synthetic.corners[ours.ids], axis=1)
    # ids 3 and 24 have the grey card 18-19 px away, inside their half-square window: their second fit's
    # residual grows 2.8-3.8x, so they keep the first fit (0.055 and 0.065 px off with the second)
    near = np.isin(ours.ids, [3, 24])
    assert near.sum() == 2 and err[near].max() < 0.02 and np.all(ours.radius_px[near] < 8.0)
    assert np.sqrt(np.mean(err[np.isfinite(err)] ** 2)) < 0.012
