"""The junction fit's passes in :func:`calib.refine.refine_corners`: their seeds and windows."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import calib.refine.corners as corners_module
from calib.refine import refine_corners
from calib.refine.edge_method import IMPROVED, refine_by_edges
from calib.refine.grid import window_radius
from calib.refine.junction import P_GRADIENTS, fit_junctions
from calib.synth import Board, Camera, match_to_truth, pose_looking_at, render_board


def _large_squares(blur, seed):
    """A (5, 4) board of 170-px squares, low contrast (27 / 85), noise 5 levels: the 10-px edge stage can fail."""
    camera = Camera.from_fov((1280, 960), 60.0)
    board = Board((5, 4), 25.0, 1.0)
    rvec, tvec = pose_looking_at(board, camera, distance=camera.K[0, 0] * 25.0 / 170, tilt_deg=20,
                                 tilt_axis_deg=40, roll_deg=5)
    shot = render_board(camera, rvec, tvec, board, rng=seed, blur_sigma=blur, noise_sigma=5.0, black=27, white=85)
    found, coarse = cv2.findChessboardCorners(shot.image, board.pattern_size)
    assert found
    return shot, coarse.reshape(-1, 2).astype(np.float64), board.pattern_size


@pytest.mark.parametrize("blur, seed", [(2.0, 2), (2.5, 2), (2.5, 3)])
def test_an_edge_stage_corner_beyond_its_own_radius_does_not_seed_the_fit(blur, seed):
    shot, coarse, pattern = _large_squares(blur, seed)
    radius = window_radius(coarse, pattern_size=pattern)
    edges = refine_by_edges(shot.image, coarse, np.minimum(radius, 10.0), IMPROVED)
    moved = np.linalg.norm(edges.corners - coarse, axis=1)
    assert np.nanmax(moved) > 10.0  # the scene does make the 10-px edge stage fail somewhere
    result = refine_corners(shot.image, coarse, pattern_size=pattern)
    # seeded from its coarse corner instead, every corner converges in the first round: none re-located
    assert not result.relocated.any()
    err = np.linalg.norm(match_to_truth(result.corners, shot.corners, pattern), axis=1)
    assert np.isfinite(err).all()
    assert np.sqrt(np.mean(err**2)) < 0.05 and err.max() < 0.11


def test_the_first_pass_uses_a_window_of_at_most_pass1_radius(monkeypatch):
    shot, coarse, pattern = _large_squares(1.5, 1)
    radii, step_tols = [], []

    def recording(gray, seed, theta, sigma, radius, **kwargs):
        radii.append(np.array(radius))
        step_tols.append(kwargs.get("step_tol"))
        return fit_junctions(gray, seed, theta, sigma, radius, **kwargs)

    monkeypatch.setattr(corners_module, "fit_junctions", recording)
    result = refine_corners(shot.image, coarse, pattern_size=pattern)
    full = window_radius(coarse, pattern_size=pattern)
    assert full.min() > 2 * corners_module.PASS1_RADIUS  # the scene's windows are larger than the cap
    np.testing.assert_array_equal(radii[0], corners_module.PASS1_RADIUS)
    assert all(np.all(r > 2 * corners_module.PASS1_RADIUS) for r in radii[1:]) and len(radii) >= 2
    # the first pass stops at its own tolerance, the later ones (started close) at the looser one
    assert step_tols == [corners_module.PASS1_STEP_TOL] + [corners_module.REFIT_STEP_TOL] * (len(radii) - 1)
    # the same accuracy as a first pass on the whole window
    monkeypatch.setattr(corners_module, "fit_junctions", fit_junctions)
    monkeypatch.setattr(corners_module, "PASS1_RADIUS", np.inf)
    whole = refine_corners(shot.image, coarse, pattern_size=pattern)
    rms = [np.sqrt(np.mean(np.sum(match_to_truth(r.corners, shot.corners, pattern) ** 2, axis=1)))
           for r in (result, whole)]
    assert rms[0] == pytest.approx(rms[1], rel=0.01)


def test_the_start_of_a_larger_window_scales_the_illumination_gradients():
    params = np.arange(22.0).reshape(2, 11)
    start = corners_module._start_for_radius(params, np.array([32.0, 20.0]), np.array([64.0, 10.0]))
    expected = params.copy()
    expected[0, P_GRADIENTS] *= 2.0
    expected[1, P_GRADIENTS] *= 0.5
    np.testing.assert_array_equal(start, expected)


def test_edge_corners_that_seed_the_fit_need_two_edges_an_x_apart():
    shot, coarse, pattern = _large_squares(1.5, 1)
    edge_radius = np.minimum(window_radius(coarse, pattern_size=pattern), 10.0)
    edges = refine_by_edges(shot.image, coarse, edge_radius, IMPROVED)
    before = corners_module._edge_corner_ok(edges, coarse, edge_radius, seed=True)
    i = np.flatnonzero(before)[:5]
    assert len(i) == 5
    edges.theta[i[0]] = [0.30, 0.30 + np.deg2rad(14.0)]  # one edge's two lines, not an X
    edges.theta[i[1]] = [0.30, 0.30 + np.pi - np.deg2rad(14.0)]  # the same, the other way round
    edges.theta[i[2]] = [0.30, 0.30 + np.deg2rad(16.0)]
    edges.corners[i[3]] = coarse[i[3]] + [0.0, 10.5]  # beyond the stage's 10 px
    edges.corners[i[4]] = coarse[i[4]] + [0.0, 9.5]
    seed_ok = corners_module._edge_corner_ok(edges, coarse, edge_radius, seed=True)
    np.testing.assert_array_equal(np.flatnonzero(before & ~seed_ok), i[[0, 1, 3]])
    # the paper method's own result is judged by its position only
    paper_ok = corners_module._edge_corner_ok(edges, coarse, edge_radius, seed=False)
    assert not paper_ok[i[3]] and paper_ok[i[[0, 1, 2, 4]]].all()


def test_a_pass_in_chunks_is_the_pass_in_one(monkeypatch):
    """Each pass selects and fits a chunk of corners in one thread (``junction._pass_compiled``): four chunks
    (two threads) give one chunk's fit to the bit, with and without a previous fit's grey levels."""
    from calib.refine import chunks
    from calib.synth import make_scenario

    scene = make_scenario("barrel")
    pattern = tuple(scene.pattern_size)
    found, coarse = cv2.findChessboardCorners(scene.image, pattern)
    assert found
    coarse = coarse.reshape(-1, 2).astype(np.float64)
    radius = window_radius(coarse, pattern_size=pattern)
    edges = refine_by_edges(scene.image, coarse, np.minimum(radius, 10.0), IMPROVED)
    fits = {}
    for threads in (1, 2):
        monkeypatch.setattr(chunks, "thread_count", lambda t=threads: t)
        first = fit_junctions(scene.image, edges.corners, edges.theta, edges.blur, radius, n_passes=1)
        again = fit_junctions(scene.image, first.corners, first.theta, first.sigma_blur, radius, n_passes=1,
                              start=first.params, noise=first.residual_rms)
        fits[threads] = (first, again)
    assert np.isfinite(fits[1][1].corners).all()  # not vacuous
    assert np.abs(fits[1][1].corners - fits[1][0].corners).max() > 0  # the second pass fitted something
    for one, four in zip(fits[1], fits[2]):
        for field in ("corners", "theta", "sigma_blur", "covariance", "residual_rms", "n_pixels", "converged", "params"):
            np.testing.assert_array_equal(getattr(four, field), getattr(one, field), err_msg=field)
