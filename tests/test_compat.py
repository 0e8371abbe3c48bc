"""Contract tests of the OpenCV drop-ins: types, shapes, order, in-place updates, errors."""

import cv2
import numpy as np
import pytest

import calib

PATTERN = (9, 6)
CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
OPENCV_SHAPE = (54, 2) if int(cv2.__version__.split(".")[0]) >= 5 else (54, 1, 2)


@pytest.fixture(scope="module")
def frontal(scenario):
    return scenario("frontal")


def test_find_returns_opencv_types_shape_and_order(frontal):
    found, corners = calib.findChessboardCorners(frontal.image, PATTERN)
    ok_cv, cv_corners = cv2.findChessboardCorners(frontal.image, PATTERN)
    assert found is True and ok_cv
    assert isinstance(corners, np.ndarray)
    assert corners.dtype == np.float32
    assert corners.shape == cv_corners.shape == OPENCV_SHAPE
    # Same order: every corner within a pixel of OpenCV's corner of the same index.
    assert np.abs(corners.reshape(-1, 2) - cv_corners.reshape(-1, 2)).max() < 1.0
    diag = calib.last_diagnostics()
    assert list(diag.status) == ["ok"] * 54
    assert np.all(diag.sigma_px > 0) and np.all(diag.sigma_px < 0.05)
    assert set(diag.form) <= {1, 2, 3}


def test_find_failure_returns_what_opencv_returns():
    blank = np.full((240, 320), 128, np.uint8)
    expected = cv2.findChessboardCorners(blank, PATTERN)
    got = calib.findChessboardCorners(blank, PATTERN)
    assert got[0] is False and expected[0] is False
    assert type(got[1]) is type(expected[1])
    if expected[1] is not None:
        assert got[1].shape == expected[1].shape and got[1].dtype == expected[1].dtype


def test_find_bad_pattern_raises_like_opencv(frontal):
    with pytest.raises(cv2.error):
        cv2.findChessboardCorners(frontal.image, (1, 6))
    with pytest.raises(cv2.error):
        calib.findChessboardCorners(frontal.image, (1, 6))


@pytest.mark.parametrize("convert", ["uint16", "bgr", "bgr16"])
def test_find_accepts_16bit_and_colour(frontal, convert):
    img = frontal.image
    if convert == "uint16":
        img = img.astype(np.uint16) * 257
    elif convert == "bgr":
        img = np.dstack([img] * 3)
    else:
        img = np.dstack([img.astype(np.uint16) * 257] * 3)
    found, corners = calib.findChessboardCorners(img, PATTERN)
    _, ref = calib.findChessboardCorners(frontal.image, PATTERN)
    assert found and corners.dtype == np.float32 and corners.shape == OPENCV_SHAPE
    # Same grey data up to a scale: the same corners to numerical precision.
    assert np.abs(corners - ref).max() < 1e-3


def test_find_with_sb_coarse_stage(frontal):
    found, corners = calib.findChessboardCorners(frontal.image, PATTERN, coarse="sb")
    ok, sb = cv2.findChessboardCornersSB(frontal.image, PATTERN)
    assert found and ok
    assert np.abs(corners.reshape(-1, 2) - sb.reshape(-1, 2)).max() < 1.0  # SB's own order


@pytest.mark.parametrize("shape", [(54, 2), (54, 1, 2)])
def test_corner_subpix_updates_in_place_like_opencv(frontal, shape):
    _, coarse = cv2.findChessboardCorners(frontal.image, PATTERN)
    corners = coarse.reshape(shape).copy()
    before = corners.copy()
    out = calib.cornerSubPix(frontal.image, corners, (11, 11), (-1, -1), CRITERIA)
    assert out is corners
    assert out.dtype == np.float32 and out.shape == shape
    assert not np.array_equal(before, corners)
    err = np.linalg.norm(out.reshape(-1, 2) - frontal.corners, axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.012  # px; OpenCV's own gives about 0.02 here


def test_corner_subpix_window_bounds_the_neighbourhood(frontal):
    _, coarse = cv2.findChessboardCorners(frontal.image, PATTERN)
    calib.cornerSubPix(frontal.image, coarse.copy(), (4, 4), (-1, -1), CRITERIA)
    assert calib.last_diagnostics().radius.max() <= 4.0


def test_corner_subpix_bad_arguments_raise_like_opencv(frontal):
    _, coarse = cv2.findChessboardCorners(frontal.image, PATTERN)
    colour = np.dstack([frontal.image] * 3)
    for args in [
        (colour, coarse.copy(), (5, 5), (-1, -1), CRITERIA),
        (frontal.image, coarse.astype(np.float64), (5, 5), (-1, -1), CRITERIA),
        (frontal.image, coarse.copy(), (400, 400), (-1, -1), CRITERIA),
    ]:
        with pytest.raises(cv2.error):
            cv2.cornerSubPix(*args)
        with pytest.raises(cv2.error):
            calib.cornerSubPix(*args)


def test_corner_subpix_falls_back_for_non_junctions(frontal):
    _, coarse = cv2.findChessboardCorners(frontal.image, PATTERN)
    # A point on a flat white area and a point in the middle of a straight edge.
    c = coarse.reshape(-1, 2)
    flat = c[0] - 1.5 * (c[1] - c[0]) - 1.5 * (c[9] - c[0])  # outside the grid, in the margin
    mid_edge = 0.5 * (c[10] + c[11]) + 0.3
    pts = np.array([c[10], flat, mid_edge], np.float32)
    ref = cv2.cornerSubPix(frontal.image, pts.copy(), (5, 5), (-1, -1), CRITERIA)
    out = calib.cornerSubPix(frontal.image, pts.copy(), (5, 5), (-1, -1), CRITERIA)
    status, reason = calib.last_diagnostics().status, calib.last_diagnostics().reason
    assert status[0] == "ok"
    for i in (1, 2):
        assert status[i] == calib.CornerStatus.OPENCV, status[i]
        assert reason[i].startswith("cv2.cornerSubPix for these arguments (unchecked), after not-junction: ")
        np.testing.assert_array_equal(out[i], ref[i])


def test_real_photos_found_with_opencv_order(data_dir):
    """Every board OpenCV finds in the shared photo sets, calib finds, in the same order.

    Except a board with a corner that no refinement places trustworthily:
    calib then reports it as not found (udacity calibration2.jpg, whose
    bottom corners' cornerSubPix results lie 3-10 px off the grid).
    """
    sets = {"opencv-bouguet-stereo-640x480": (9, 6), "udacity-carnd-camera_cal-1280x720": (9, 6),
            "southeastleo-stereo-752x480": (11, 8)}
    n_checked = n_rejected = 0
    for name, pattern in sets.items():
        for path in sorted((data_dir / name).rglob("*.jpg")):
            gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            ok_cv, ref = cv2.findChessboardCorners(gray, pattern)
            found, corners = calib.findChessboardCorners(gray, pattern)
            diag = calib.last_diagnostics()
            if ok_cv and not found:
                assert any(s == calib.CornerStatus.UNREFINED for s in diag.status), path.name
                n_rejected += 1
                continue
            assert found == ok_cv, path.name
            if ok_cv:
                n_checked += 1
                # Same order: each corner within a third of a square of OpenCV's
                # coarse corner of that index; another order moves corners by
                # at least a whole square.  Re-located corners are exempt: a
                # coarse corner can be far off (calibration15.jpg: 19 px, where
                # calib and the eye agree and cornerSubPix stays put).
                square = 2.0 * np.median(diag.radius)
                kept = ~diag.relocated
                assert np.abs(corners - ref)[kept].max() < square / 3, path.name
                assert list(diag.status).count("ok") >= len(ref) - 3, path.name
    assert n_checked >= 80 and n_rejected <= 1


def test_diagnostics_expose_edge_points_and_lines(frontal):
    """Each corner's edge points lie on its fitted edge lines (sub-pixel)."""
    _, coarse = cv2.findChessboardCorners(frontal.image, PATTERN)
    result = calib.refine_corners(frontal.image, coarse, pattern_size=PATTERN)
    points, edge = result.edge_points(20)
    normal, rho = result.edge_lines(20)
    assert len(points) >= 20 and set(edge) == {0, 1}
    dist = np.abs(np.einsum("mi,mi->m", points, normal[edge]) - rho[edge])
    assert np.median(dist) < 0.05  # px
    assert result.residual_rms[20] == pytest.approx(frontal.noise_sigma, rel=0.25)  # grey levels


def test_flat_public_api_resolves_every_name():
    for name in calib.__all__:
        assert getattr(calib, name) is not None, name
    with pytest.raises(AttributeError, match="no attribute 'not_a_function'"):
        calib.not_a_function  # noqa: B018


def test_corner_subpix_uses_the_grid_of_a_whole_board(scenario):
    """On a strongly distorted board, cornerSubPix after findChessboardCorners
    corrects for the grid lines' curvature (the grid is found from the
    corners' order): 0.006 px, against 0.012 px without the grid."""
    from calib.synth import match_to_truth

    shot = scenario("barrel")
    _, coarse = cv2.findChessboardCorners(shot.image, PATTERN)
    out = calib.cornerSubPix(shot.image, coarse.copy(), (11, 11), (-1, -1), CRITERIA)
    rms = float(np.sqrt(np.mean(np.sum(match_to_truth(out, shot.corners, PATTERN) ** 2, axis=1))))
    assert rms < 0.008, rms
