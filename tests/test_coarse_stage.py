"""The coarse stage on large images and the grid helpers it shares with the re-location."""

from __future__ import annotations

import cv2
import numpy as np

from calib.detect import COARSE_SUBPIX_HALF_PER_FACTOR, find_board
from calib.refine.relocate import corner_subpix_by_square, local_square_size
from calib.synth import make_scenario


def _nanmedian_steps(corners: np.ndarray, pattern_size) -> np.ndarray:
    """Reference: np.nanmedian of each corner's distances to its row and column neighbours."""
    cols, rows = pattern_size
    g = corners.reshape(rows, cols, 2)
    out = np.full(rows * cols, np.nan)
    for r in range(rows):
        for c in range(cols):
            steps = [np.linalg.norm(g[r, c] - g[r + dr, c + dc])
                     for dr, dc in ((0, -1), (0, 1), (-1, 0), (1, 0))
                     if 0 <= r + dr < rows and 0 <= c + dc < cols]
            steps = [s for s in steps if np.isfinite(s)]
            if steps:
                out[r * cols + c] = np.median(steps)
    return out


def test_local_square_size_is_the_median_of_the_finite_neighbour_steps():
    rng = np.random.default_rng(0)
    for cols, rows in ((9, 6), (2, 5), (1, 4), (7, 1)):
        corners = rng.normal(0.0, 40.0, (cols * rows, 2))
        corners[rng.random(len(corners)) < 0.3] = np.nan  # some corners unknown, some with no finite step
        # the same NaNs; the values to rounding (the reference takes each norm on its own)
        np.testing.assert_allclose(local_square_size(corners, (cols, rows)), _nanmedian_steps(corners, (cols, rows)),
                                   rtol=1e-14, atol=0)


def test_corner_subpix_half_window_is_bounded_by_max_half():
    s = make_scenario("frontal", seed=0)
    gray = s.image if s.image.ndim == 2 else cv2.cvtColor(s.image, cv2.COLOR_BGR2GRAY)
    square = local_square_size(s.corners, s.pattern_size)
    start = s.corners + 0.7
    _, half = corner_subpix_by_square(gray, start, square)
    assert half.max() > 6  # 0.4 square: the bound below is what limits it
    refined, half6 = corner_subpix_by_square(gray, start, square, max_half=6)
    np.testing.assert_array_equal(half6, np.minimum(half, 6))
    assert np.linalg.norm(refined - s.corners, axis=1).max() < 0.2


def test_large_image_search_brings_corners_to_full_resolution(monkeypatch):
    # 2592x1944 searched on the second copy alone (1/2), then cornerSubPix at full size with half-window 2 * 6 px
    import calib.detect as detect

    monkeypatch.setattr(detect, "FAST_SEARCH_SIDE", detect.COARSE_MAX_SIDE)
    sizes = _record_search_sizes(monkeypatch)
    s = make_scenario("5mp", seed=0)
    assert COARSE_SUBPIX_HALF_PER_FACTOR * 2 < 0.4 * np.median(local_square_size(s.corners, s.pattern_size))
    found, corners = find_board(s.image, tuple(s.pattern_size))
    assert found
    err = np.linalg.norm(corners.reshape(-1, 2) - s.corners, axis=1)
    assert err.max() < 0.1  # measured 0.053 px (0.037 px with the 0.4-square window)
    assert sizes == [(972, 1296)]


def test_grid_predictions_are_exact_on_polynomial_lines():
    # rows and columns along cubics in the grid index: the leave-one-out polynomial (degree up to 4, at least
    # one spare neighbour) reproduces every corner that has 5 or more valid neighbours, and its tangent
    from calib.refine.grid_check import grid_predictions

    cols, rows = 11, 8
    i, j = np.meshgrid(np.arange(cols, dtype=float), np.arange(rows, dtype=float))
    x = 100.0 + 40.0 * i + 0.3 * j**2 + 0.02 * i**3
    y = 80.0 + 35.0 * j + 0.5 * i**2 - 0.01 * j**3
    corners = np.stack([x, y], axis=-1).reshape(-1, 2)
    valid = np.ones(len(corners), bool)
    valid[[5, 27, 40]] = False
    prediction, tangent = grid_predictions(corners, (cols, rows), valid)
    row_slope = np.stack([40.0 + 0.06 * i**2, i], axis=-1).reshape(-1, 2)  # d(x, y)/di along a row
    row_slope /= np.linalg.norm(row_slope, axis=1, keepdims=True)
    g = valid.reshape(rows, cols)
    # valid neighbours within 5 steps along the row, the corner itself left out
    n_row = np.array([[sum(g[r, k] for k in range(max(0, c - 5), min(cols, c + 6)) if k != c)
                       for c in range(cols)] for r in range(rows)]).reshape(-1)
    enough = n_row >= 5
    assert enough.sum() > 60
    np.testing.assert_allclose(prediction[enough, 0], corners[enough], atol=1e-8)
    np.testing.assert_allclose(tangent[enough, 0], row_slope[enough], atol=1e-10)


def _record_search_sizes(monkeypatch):
    import calib.detect as detect

    sizes = []
    search = detect._search

    def recording(gray8, *args, **kwargs):
        sizes.append(gray8.shape)
        return search(gray8, *args, **kwargs)

    monkeypatch.setattr(detect, "_search", recording)
    return sizes


def test_a_large_image_is_searched_first_on_its_smallest_copy(monkeypatch):
    from calib.detect import FAST_SEARCH_SIDE, FAST_SEARCH_SUBPIX_HALF

    s = make_scenario("5mp", seed=0)  # 2592x1944, squares of ~160 px
    sizes = _record_search_sizes(monkeypatch)
    found, corners = find_board(s.image, tuple(s.pattern_size))
    assert found
    assert sizes == [(486, 648)]  # 1/4: at most FAST_SEARCH_SIDE px, and nothing else searched
    assert max(sizes[0]) <= FAST_SEARCH_SIDE
    assert FAST_SEARCH_SUBPIX_HALF < 0.4 * np.median(local_square_size(s.corners, s.pattern_size))
    err = np.linalg.norm(corners.reshape(-1, 2) - s.corners, axis=1)
    assert err.max() < 0.1


def test_a_board_too_small_for_the_first_copy_is_found_on_the_second(monkeypatch):
    from calib.synth import Board, Camera, match_to_truth, pose_looking_at, render_board

    camera = Camera.from_fov((2592, 1944), 60.0)
    board = Board((9, 6), 25.0, margin=1.0)
    rvec, tvec = pose_looking_at(board, camera, distance=camera.K[0, 0] * 25.0 / 32.0, tilt_deg=15.0)
    shot = render_board(camera, rvec, tvec, board, blur_sigma=1.0, noise_sigma=2.0, rng=0)  # squares of ~32 px
    sizes = _record_search_sizes(monkeypatch)
    found, corners = find_board(shot.image, board.pattern_size)
    assert sizes == [(486, 648), (972, 1296)]  # not found at 1/4 (8-px squares), then found at 1/2
    assert found
    err = np.linalg.norm(match_to_truth(corners.reshape(-1, 2), shot.corners, board.pattern_size), axis=1)
    assert err.max() < 0.1
