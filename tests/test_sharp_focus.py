"""Sharp focus with edges along the pixel grid: the pixel-area edge profile of the junction model.

At an optical blur of 0.5-0.8 px the pixel box shapes the edge as much as the
optics; a Gaussian profile with the box folded into sigma then leaves a
systematic corner error that depends on the sub-pixel phase.  The scenes are
``make_scenario("sharp")`` (blur 0.8 px) and ``"sharp05"`` (0.55 px), and
noise-free axis-aligned renders where the model error is seen alone.
"""

import cv2
import numpy as np
import pytest

import calib
from calib.crlb import crlb_for_synthetic
from calib.refine import junction
from calib.synth import Board, match_to_truth, pose_looking_at, render_board
from calib.synth.scenarios import _distance_for_square, _scenario_camera


def _coarse(scene):
    ok, corners = cv2.findChessboardCorners(scene.image, scene.pattern_size)
    assert ok
    return corners.reshape(-1, 2)


@pytest.mark.parametrize("name", ["sharp", "sharp05"])
def test_sharp_scenes_within_bound_and_sigma_predicts_error(name, scenario):
    scene = scenario(name)
    result = calib.refine_corners(scene.image, _coarse(scene), pattern_size=scene.pattern_size)
    assert (result.status == "ok").all()
    errors = match_to_truth(result.corners, scene.corners, scene.pattern_size)
    rms = float(np.sqrt(np.mean(np.sum(errors**2, axis=1))))
    bound = float(np.sqrt(np.mean(crlb_for_synthetic(scene, pixel_model="area") ** 2)))
    assert rms <= 1.2 * bound, f"{name}: {rms:.4f} px vs CRLB {bound:.4f} px"
    actual = np.sqrt(np.mean(errors**2))  # per axis
    predicted = np.sqrt(np.mean(result.sigma_px**2))
    assert 0.65 <= actual / predicted <= 1.35, f"{name}: actual {actual:.4f}, predicted {predicted:.4f}"


@pytest.fixture(scope="module")
def noise_free_axis_aligned():
    """Edges exactly along the rows and columns, blur 0.5 px, no noise, float pixels."""
    camera = _scenario_camera((640, 480), 60.0, ())
    board = Board((9, 6), 25.0, margin=1.0)
    rvec, tvec = pose_looking_at(board, camera, distance=_distance_for_square(camera, board, 43.37), tilt_deg=0.0,
                                 tilt_axis_deg=0.0, roll_deg=0.0, shift_px=(0.3, 0.7))
    return render_board(camera, rvec, tvec, board, blur_sigma=0.5, noise_sigma=0.0, rng=0)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_area_model_has_no_phase_bias_at_sharp_focus(noise_free_axis_aligned, backend, monkeypatch):
    scene = noise_free_axis_aligned
    monkeypatch.setattr(junction, "BACKEND", backend)
    phase = scene.corners - np.rint(scene.corners)
    assert len(np.unique(np.round(phase, 3), axis=0)) >= 20  # many sub-pixel phases (9 in x, 6 in y)
    worst = {}
    for model in ("gaussian", "area"):
        monkeypatch.setattr(junction, "PIXEL_MODEL", model)
        result = calib.refine_corners(scene.image_float, _coarse(scene), pattern_size=scene.pattern_size)
        errors = match_to_truth(result.corners, scene.corners, scene.pattern_size)
        worst[model] = float(np.abs(errors).max())
        if model == "area":  # the fitted blur is the optical blur
            np.testing.assert_allclose(result.junction.sigma_blur, 0.5, atol=0.005)
    # measured: gaussian 1.4e-3 px (half the noise bound at 1.5 grey levels), area 2e-6 px
    assert worst["gaussian"] > 1e-3
    assert worst["area"] < 5e-5


@pytest.mark.parametrize("model", ["area", "gaussian"])
def test_model_jacobian_matches_finite_differences(model):
    rng = np.random.default_rng(1)
    n, p = 3, 200
    x = rng.uniform(-8, 8, (n, p))
    y = rng.uniform(-8, 8, (n, p))
    w = np.ones((n, p))
    samples = junction._Samples(x, y, np.zeros((n, p)), w, x / 8, y / 8, np.zeros((n, 6, 6)), np.zeros((n, 6)),
                                np.zeros(n), np.zeros(n))
    params = np.array([[0.3, -0.2, 0.1, 1.7, np.log(0.6), 100.0, 3.0, -2.0, 80.0, 4.0, 1.0]] * n)
    params[:, 0] += rng.uniform(-0.3, 0.3, n)
    kappa = rng.uniform(-0.01, 0.01, (n, 2))
    _, jac = junction._model(params, kappa, samples, True, model)
    for k in range(11):
        step = 1e-6
        up, down = params.copy(), params.copy()
        up[:, k] += step
        down[:, k] -= step
        numeric = (junction._model(up, kappa, samples, False, model)[0]
                   - junction._model(down, kappa, samples, False, model)[0]) / (2 * step)
        np.testing.assert_allclose(jac[:, k], numeric, rtol=0, atol=2e-5 * max(1.0, np.abs(numeric).max()))
