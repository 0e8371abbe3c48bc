"""Calibration backends, outlier rejection and uncertainties, on projected corners with known truth.

Corners here are exact projections plus seeded Gaussian noise of known sigma,
so tolerances are stated in pixels or in reported standard deviations.
"""

import cv2
import numpy as np
import pytest

from calib.calibrate import calibrate, corner_weights
from calib.calibrate.outliers import robust_sigma
from calib.config import CalibrationConfig, OutlierConfig
from calib.errors import CalibrationError
from calib.observations import Board, Observations

SIZE = (640, 480)
K_TRUE = np.array([[800.0, 0.0, 330.5], [0.0, 790.0, 243.2], [0.0, 0.0, 1.0]])  # fx != fy, cx, cy off centre
DIST_TRUE = np.array([-0.25, 0.08, 4e-4, -3e-4, -0.01])
PATTERN = (9, 6)
SQUARE = 25.0
NOISE_PX = 0.1  # per-coordinate sigma of the corner noise
BOARD = Board.chessboard(PATTERN, SQUARE)
OBJ = BOARD.object_points
NO_OUTLIERS = OutlierConfig(enabled=False)


def solve(image_points, *, config=None, sigma_px=None, size=SIZE):
    """calibrate() on one camera's full-board views given as a (V, N, 2) array."""
    return calibrate(Observations.from_arrays(BOARD, image_points, sigma_px=sigma_px, image_size=size), config=config)


def _poses(n_views, seed=0):
    from calib.demo import demo_poses
    from calib.synth import Board as SynthBoard, Camera

    camera = Camera(K=K_TRUE, dist=DIST_TRUE, image_size=SIZE)
    return demo_poses(n_views, camera, SynthBoard(PATTERN, SQUARE, margin=1.0), seed, 0.5)


def project(poses, K=K_TRUE, dist=DIST_TRUE, model="pinhole"):
    out = []
    for rvec, tvec in poses:
        if model == "fisheye":
            q, _ = cv2.fisheye.projectPoints(OBJ.reshape(-1, 1, 3), rvec, tvec, K, dist)
        else:
            q, _ = cv2.projectPoints(OBJ, rvec, tvec, K, dist)
        out.append(q.reshape(-1, 2))
    return np.array(out)


@pytest.fixture(scope="session")
def poses():
    return _poses(14)


@pytest.fixture(scope="session")
def exact(poses):
    return project(poses)


@pytest.fixture(scope="session")
def noisy(exact):
    rng = np.random.default_rng(42)
    return exact + rng.normal(0.0, NOISE_PX, exact.shape)


def test_exact_corners_give_exact_intrinsics(exact):
    res = solve(exact, config=CalibrationConfig(outliers=NO_OUTLIERS))
    np.testing.assert_allclose(res.K, K_TRUE, atol=1e-6)
    np.testing.assert_allclose(res.dist, DIST_TRUE, atol=1e-8)
    assert res.rms_px < 1e-6
    assert res.param_names == ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
    assert res.view_used.all() and (res.corner_status == "inlier").all()


def test_errors_are_within_the_reported_uncertainty(noisy):
    res = solve(noisy, config=CalibrationConfig(outliers=NO_OUTLIERS))
    truth = dict(fx=800.0, fy=790.0, cx=330.5, cy=243.2)
    for name, value in truth.items():
        assert abs(res.value_of(name) - value) < 4.0 * res.std_of(name), name
    # the RMS of 2-D residuals with per-coordinate sigma s is about s * sqrt(2)
    assert res.rms_px == pytest.approx(NOISE_PX * np.sqrt(2), rel=0.1)


@pytest.mark.parametrize("coefficients", [4, 5])
def test_std_matches_opencv_calibrate_camera_extended(noisy, coefficients):
    from calib.calibrate.opencv_backend import opencv_flags

    config = CalibrationConfig(coefficients=coefficients, outliers=NO_OUTLIERS)
    res = solve(noisy, config=config)
    out = cv2.calibrateCameraExtended([OBJ.astype(np.float32)] * len(noisy), [v.astype(np.float32) for v in noisy],
                                      SIZE, None, None, flags=opencv_flags(config),
                                      criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
    std_cv = out[5].ravel()[: 4 + coefficients]
    free = std_cv > 0
    np.testing.assert_allclose(res.param_std[free], std_cv[free], rtol=2e-3)
    assert res.rms_px == pytest.approx(out[0], rel=1e-5)


@pytest.mark.parametrize("coefficients", [4, 5, 8, 12, 14])
def test_coefficient_counts(exact, coefficients):
    res = solve(exact, config=CalibrationConfig(coefficients=coefficients, outliers=NO_OUTLIERS))
    assert res.dist.shape == (coefficients,)
    assert len(res.param_std) == 4 + coefficients
    assert res.rms_px < 0.01


def test_fix_flags(noisy):
    res = solve(noisy, config=CalibrationConfig(fix=("principal_point", "zero_tangent"),
                                                               outliers=NO_OUTLIERS))
    assert res.std_of("cx") == 0.0 and res.std_of("p1") == 0.0
    assert res.value_of("cx") == pytest.approx((SIZE[0] - 1) / 2, abs=0.6)
    assert res.value_of("p1") == 0.0 and res.value_of("p2") == 0.0
    res = solve(noisy, config=CalibrationConfig(fix=("aspect_ratio",), outliers=NO_OUTLIERS))
    assert res.value_of("fx") == pytest.approx(res.value_of("fy"), rel=1e-12)
    assert res.std_of("fx") == pytest.approx(res.std_of("fy"), rel=1e-6)
    res = solve(noisy, config=CalibrationConfig(fix=("k3",), outliers=NO_OUTLIERS))
    assert res.value_of("k3") == 0.0 and res.std_of("k3") == 0.0


def test_fisheye_recovers_a_fisheye_camera(poses):
    K = np.array([[420.0, 0, 322.0], [0, 415.0, 236.0], [0, 0, 1]])
    D = np.array([0.05, -0.02, 0.004, -0.001])
    q = project(poses, K, D, model="fisheye")
    res = solve(q, config=CalibrationConfig(model="fisheye", coefficients=4, outliers=NO_OUTLIERS))
    np.testing.assert_allclose(res.K, K, atol=1e-3)
    np.testing.assert_allclose(res.dist, D, atol=1e-5)
    assert res.param_names[-4:] == ("k1", "k2", "k3", "k4")
    assert np.all(np.isfinite(res.param_std)) and np.all(res.param_std > 0)


def test_gross_corner_outlier_is_rejected(noisy):
    q = noisy.copy()
    q[3, 17] += (4.0, -3.0)  # 5 px off
    res = solve(q)
    assert res.corner_status[3, 17] == "outlier"
    assert np.count_nonzero(res.corner_status == "outlier") <= 3  # 4-sigma rule: few false rejections
    clean = solve(noisy, config=CalibrationConfig(outliers=NO_OUTLIERS))
    assert abs(res.value_of("fx") - clean.value_of("fx")) < 0.5 * clean.std_of("fx")


def test_bad_view_is_rejected_with_its_reason(noisy):
    q = noisy.copy()
    q[5] += np.random.default_rng(1).normal(0, 2.0, q[5].shape)  # one view 20x noisier
    res = solve(q)
    assert not res.view_used[5]
    assert res.view_used.sum() == len(q) - 1
    assert res.view_reasons[5].startswith(("51 of 54 corners are outliers", "52 of 54", "53 of 54", "54 of 54"))
    assert res.view_reasons[0] == ""
    assert np.isfinite(res.view_rms_px[5]) and res.view_rms_px[5] > 1.0  # pose refitted under the final model


def test_view_rms_rule(noisy):
    q = noisy.copy()
    q[5] += np.random.default_rng(1).normal(0, 0.6, q[5].shape)  # RMS about 6 x the others'
    config = CalibrationConfig(outliers=OutlierConfig(corner_threshold=1e6))  # corners never fail
    res = solve(q, config=config)
    assert res.view_used.sum() == len(q) - 1 and not res.view_used[5]
    assert "more than 3 x the median view RMS" in res.view_reasons[5]


def test_view_with_too_few_corners_is_rejected(noisy):
    q = noisy.copy()
    q[2, 10:] = np.nan
    res = solve(q)
    assert not res.view_used[2]
    assert res.view_reasons[2] == "only 10 of 54 corners were located (need 27)"
    assert (res.corner_status[2, 10:] == "missing").all()


def test_missing_corners_are_tolerated(noisy):
    q = noisy.copy()
    q[0, :5] = np.nan
    res = solve(q)
    assert res.view_used[0] and (res.corner_status[0, :5] == "missing").all()
    assert np.isnan(res.residuals_px[0, :5]).all()


def test_outlier_rejection_can_be_disabled(noisy):
    q = noisy.copy()
    q[3, 17] += (4.0, -3.0)
    res = solve(q, config=CalibrationConfig(outliers=NO_OUTLIERS))
    assert not (res.corner_status == "outlier").any() and res.iterations == 1


def test_too_few_views(noisy):
    with pytest.raises(CalibrationError, match=r"too few usable views to calibrate: 2 found, 3 needed"):
        solve(noisy[:2])
    with pytest.raises(CalibrationError, match=r"4 found, 5 needed"):
        solve(noisy[:4], config=CalibrationConfig(min_views=5))


@pytest.mark.parametrize(
    "points, size, match",
    [
        (np.zeros((3, 54)), SIZE, r"image_points must have shape \(V, 54, 2\) for this board; got \(3, 54\)"),
        (np.zeros((3, 50, 2)), SIZE, r"image_points must have shape \(V, 54, 2\)"),
        (np.zeros((3, 54, 2)), None, r"carry no image size"),
        (np.zeros((3, 54, 2)), (4, 4), r"at least 8 pixels"),
    ],
)
def test_input_guards(points, size, match):
    with pytest.raises(ValueError, match=match):
        solve(points, size=size)


def test_camera_guards(exact):
    obs = Observations.from_arrays(BOARD, exact, image_size=SIZE, camera="left")
    with pytest.raises(ValueError, match="camera must name one of left; got 'right'"):
        calibrate(obs, camera="right")
    both = Observations(BOARD, obs.views + Observations.from_arrays(BOARD, exact, image_size=SIZE,
                                                                      camera="right").views)
    with pytest.raises(ValueError, match="camera must name one of left, right"):
        calibrate(both)
    assert calibrate(both, camera="right", config=CalibrationConfig(outliers=NO_OUTLIERS)).rms_px < 1e-6


def test_unknown_backend(exact):
    with pytest.raises(ValueError, match="config.backend must be"):
        solve(exact, config=CalibrationConfig(backend="ceres"))


def test_corner_weights():
    w = corner_weights(np.array([[0.1, 0.2, np.nan, 0.05, 100.0, 0.1]]), (1, 6))
    np.testing.assert_allclose(w, [[1.0, 0.5, 1.0, 2.0, 0.1, 1.0]])  # median 0.1; 1/1000 clipped to 0.1
    np.testing.assert_array_equal(corner_weights(None, (2, 3)), np.ones((2, 3)))
    with pytest.raises(ValueError, match=r"sigma_px must have shape \(2, 3\); got \(3,\)"):
        corner_weights(np.ones(3), (2, 3))


def test_robust_sigma_ignores_outliers():
    rng = np.random.default_rng(3)
    e = rng.normal(0.0, 0.2, (5000, 2))
    e[:500] *= 50  # 10 % gross outliers
    assert robust_sigma(np.linalg.norm(e, axis=1)) == pytest.approx(0.2, rel=0.1)


def test_project_and_unproject_are_inverse(noisy):
    res = solve(noisy)
    q = np.array([[10.0, 20.0], [320.0, 240.0], [630.0, 470.0]])
    np.testing.assert_allclose(res.project(res.unproject(q)), q, atol=1e-6)


# --------------------------------------------------------------------------- mrcal


@pytest.fixture(scope="session")
def mrcal_opencv5(noisy):
    config = CalibrationConfig(backend="mrcal", coefficients=5)
    return solve(noisy, config=config)


@pytest.fixture(scope="session")
def opencv5(noisy):
    return solve(noisy, config=CalibrationConfig(coefficients=5))


def test_backends_agree_within_their_uncertainties(mrcal_opencv5, opencv5):
    m, o = mrcal_opencv5, opencv5
    assert m.lensmodel == "LENSMODEL_OPENCV5" and m.backend == "mrcal"
    for name in ("fx", "fy", "cx", "cy"):
        sigma = min(m.std_of(name), o.std_of(name))
        assert abs(m.value_of(name) - o.value_of(name)) < sigma, name
        assert m.std_of(name) == pytest.approx(o.std_of(name), rel=0.25), name


def test_mrcal_rms_uses_opencvs_per_point_definition(mrcal_opencv5, opencv5):
    # mrcal's own figure would be smaller by sqrt(2); calib's is per point, like OpenCV's
    assert mrcal_opencv5.rms_px == pytest.approx(opencv5.rms_px, rel=0.03)
    assert mrcal_opencv5.rms_px == pytest.approx(NOISE_PX * np.sqrt(2), rel=0.1)


def test_mrcal_result_has_model_and_uncertainty(mrcal_opencv5):
    m = mrcal_opencv5
    assert m.cameramodel.optimization_inputs() is not None
    lensmodel, intrinsics = m.cameramodel.intrinsics()
    assert lensmodel == "LENSMODEL_OPENCV5"
    np.testing.assert_allclose(intrinsics[:4], [m.K[0, 0], m.K[1, 1], m.K[0, 2], m.K[1, 2]])
    np.testing.assert_allclose(intrinsics[4:], m.dist)
    u = m.projection_uncertainty_px
    assert set(u) == {"centre", "top-left", "top-right", "bottom-left", "bottom-right"}
    assert 0.0 < u["centre"] < u["top-left"]
    assert m.board_warp.shape == (2,)


def test_projection_uncertainty_matches_mrcals_method(noisy):
    """The OpenCV backend's uncertainty follows mrcal's at-infinity mean-pcam method."""
    o = solve(noisy, config=CalibrationConfig(outliers=NO_OUTLIERS))
    m = solve(noisy, config=CalibrationConfig(backend="mrcal", coefficients=5, board_warp=False,
                                                             regularization=False, outliers=NO_OUTLIERS))
    for key, value in m.projection_uncertainty_px.items():
        assert o.projection_uncertainty_px[key] == pytest.approx(value, rel=0.15), key


def test_mrcal_uses_the_weights(exact):
    """Views known to be noisy (large sigma) are down-weighted: a much tighter, still consistent fx."""
    rng = np.random.default_rng(7)
    sigma = np.full(exact.shape[:2], 0.05)
    sigma[:4] = 1.0  # four views 20x noisier, and the sigmas say so
    q = exact + rng.normal(0.0, 1.0, exact.shape) * sigma[..., None]
    config = CalibrationConfig(backend="mrcal", coefficients=5, outliers=NO_OUTLIERS)
    weighted = solve(q, config=config, sigma_px=sigma)
    unweighted = solve(q, config=config)
    assert weighted.std_of("fx") < unweighted.std_of("fx") / 3
    for name, value in dict(fx=800.0, fy=790.0, cx=330.5, cy=243.2).items():
        assert abs(weighted.value_of(name) - value) < 4.0 * weighted.std_of(name), name


def test_mrcal_splined_model(noisy):
    model = "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=8_Ny=6_fov_x_deg=70"
    res = solve(noisy, config=CalibrationConfig(backend="mrcal", model=model, coefficients=0))
    assert res.K is None and res.dist is None and res.lensmodel == model
    assert res.cameramodel.intrinsics()[0] == model
    assert res.rms_px == pytest.approx(NOISE_PX * np.sqrt(2), rel=0.15)
    assert res.std_of("fx") == 0.0  # the core is locked in the splined solve
    # it projects like the true camera near the centre, up to the small camera-frame
    # rotation a splined model absorbs, which mrcal's projection_diff fits out
    import mrcal

    truth = mrcal.cameramodel(intrinsics=("LENSMODEL_OPENCV5", np.r_[800.0, 790.0, 330.5, 243.2, DIST_TRUE]),
                              imagersize=SIZE)
    difflen, *_ = mrcal.projection_diff((truth, res.cameramodel), gridn_width=16, use_uncertainties=False,
                                        focus_radius=150)
    centre = difflen[difflen.shape[0] // 2 - 2 : difflen.shape[0] // 2 + 2, 6:10]
    assert np.max(centre) < 5 * NOISE_PX


def test_mrcal_rejects_a_gross_corner(noisy):
    q = noisy.copy()
    q[3, 17] += (4.0, -3.0)
    res = solve(q, config=CalibrationConfig(backend="mrcal", coefficients=5))
    assert res.corner_status[3, 17] == "outlier"


def test_flat_api_calibrate_is_callable_whatever_was_imported_first(exact):
    """``calib.calibrate(...)`` solves even when ``calib.calibrate`` is the package (a submodule was imported)."""
    import subprocess
    import sys

    code = ("import calib.calibrate.lens, calib, numpy as np\n"
            "from calib.observations import Board, Observations\n"
            "q = np.load(__import__('sys').argv[1])\n"
            "res = calib.calibrate(Observations.from_arrays(Board.chessboard((9, 6), 25.0), q, image_size=(640, 480)))\n"
            "print(f'{res.value_of(\"fx\"):.3f}')\n")
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        path = f"{tmp}/q.npy"
        np.save(path, exact)
        out = subprocess.run([sys.executable, "-c", code, path], capture_output=True, text=True, check=True)
    assert float(out.stdout) == pytest.approx(K_TRUE[0, 0], abs=1e-3)
