"""Tests of the synthetic renderer: exactness against closed forms, ground truth, guards."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy import optimize, special

from calib.synth import (
    SCENARIO_NAMES,
    Board,
    Camera,
    board_in_view,
    board_object_points,
    illumination_gain,
    make_scenario,
    match_to_truth,
    pose_looking_at,
    project_points,
    render_board,
    render_calibration_set,
    reorder_to_truth,
    undistort_points_exact,
    unproject_to_board,
)
from calib.synth.camera import _View
from calib.synth.renderer import _Renderer, _Scene
from calib.synth.scenarios import _SCENARIOS

# Asymmetric intrinsics everywhere (fx != fy, cx, cy off centre) so a swapped x / y shows.
K_SMALL = np.array([[410.0, 0.0, 163.7], [0.0, 404.0, 117.2], [0.0, 0.0, 1.0]])
STRONG_DIST = {
    5: (-0.35, 0.12, 4e-4, -3e-4, -0.015),
    8: (0.1, -0.2, 1e-3, 2e-3, 0.05, 0.02, -0.03, 0.01),
    12: (0.1, -0.2, 1e-3, 2e-3, 0.05, 0.02, -0.03, 0.01, 1e-3, -2e-3, 3e-3, -1e-3),
}
CV_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE


def _g1(x, sigma):
    """Antiderivative of Phi(x / sigma)."""
    return x * special.ndtr(x / sigma) + sigma * np.exp(-0.5 * (x / sigma) ** 2) / math.sqrt(2 * math.pi)


def _g2(x, sigma):
    """Second antiderivative of Phi(x / sigma)."""
    pdf = np.exp(-0.5 * (x / sigma) ** 2) / math.sqrt(2 * math.pi)
    return 0.5 * (x * x + sigma * sigma) * special.ndtr(x / sigma) + 0.5 * x * sigma * pdf


def _pixel_steps(p, edges, levels, sigma):
    """1-D piecewise-constant profile (levels[i] left of edges[i]) through unit box * Gaussian, at pixels p."""
    out = np.full(p.shape, float(levels[0]))
    for i, e in enumerate(edges):
        d = p - e
        out += (levels[i + 1] - levels[i]) * (_g1(d + 0.5, sigma) - _g1(d - 0.5, sigma))
    return out


def _analytic_fronto_parallel(camera, tvec, board, black, white, background, sigma):
    """Closed-form image of an axis-aligned, fronto-parallel board without distortion.

    With M the margin's indicator, Q the squares' and S = (-1)^column (resp. row), the radiance is
    bg + (w - bg) Mx My + (b - w) / 2 (Qx Qy + (Qx Sx)(Qy Sy)): a sum of separable products, each of
    which blurs and box-integrates axis by axis.
    """
    w_px, h_px = camera.image_size
    fx, fy, cx, cy = camera.K[0, 0], camera.K[1, 1], camera.K[0, 2], camera.K[1, 2]
    s, (cols, rows), m = board.square_size, board.pattern_size, board.margin * board.square_size

    def x_of(u):
        return cx + fx * (u + tvec[0]) / tvec[2]

    def y_of(v):
        return cy + fy * (v + tvec[1]) / tvec[2]

    px, py = np.arange(w_px, dtype=float), np.arange(h_px, dtype=float)
    mx = _pixel_steps(px, [x_of(-s - m), x_of(cols * s + m)], [0, 1, 0], sigma)
    my = _pixel_steps(py, [y_of(-s - m), y_of(rows * s + m)], [0, 1, 0], sigma)
    qx = _pixel_steps(px, [x_of(-s), x_of(cols * s)], [0, 1, 0], sigma)
    qy = _pixel_steps(py, [y_of(-s), y_of(rows * s)], [0, 1, 0], sigma)
    sx = _pixel_steps(px, [x_of(i * s) for i in range(-1, cols + 1)], [0] + [(-1) ** a for a in range(cols + 1)] + [0],
                      sigma)
    sy = _pixel_steps(py, [y_of(j * s) for j in range(-1, rows + 1)], [0] + [(-1) ** b for b in range(rows + 1)] + [0],
                      sigma)
    return background + (white - background) * np.outer(my, mx) + 0.5 * (black - white) * (
        np.outer(qy, qx) + np.outer(sy, sx)
    )


# --- exactness against closed forms ----------------------------------------------------------


@pytest.mark.parametrize(
    "blur_sigma, tvec",
    [
        (1.0, (-63.17, -41.33, 400.0)),  # corners off the pixel grid
        (0.6, (-63.17, -41.33, 400.0)),  # k = 5
        (2.0, ((60.0 - 163.7) * 400 / 410, (40.0 - 117.2) * 400 / 404, 400.0)),  # corner (0, 0) on pixel (60, 40)
    ],
)
def test_matches_closed_form_for_fronto_parallel_board(blur_sigma, tvec):
    camera = Camera(K_SMALL, np.zeros(5), (320, 240))
    board = Board((6, 4), 20.0, margin=1.0)
    shot = render_board(camera, np.zeros(3), tvec, board, blur_sigma=blur_sigma, noise_sigma=0.0)
    expected = _analytic_fronto_parallel(camera, np.asarray(tvec), board, 30.0, 220.0, 0.35 * 220.0, blur_sigma)
    # whole image: board interior, margin and background; 1e-3 grey levels ~ 5e-6 px of edge position
    np.testing.assert_allclose(shot.image_float, expected, rtol=0, atol=1e-3)
    assert shot.image_float.min() < 40.0 and shot.image_float.max() > 210.0  # both levels present


def _edge_response(d, a, b, sigma):
    """Pixel value fraction of a straight edge at signed distance d: CDF of a U + b U' + sigma Z (U uniform)."""
    return (_g2(d + a / 2 + b / 2, sigma) - _g2(d - a / 2 + b / 2, sigma) - _g2(d + a / 2 - b / 2, sigma)
            + _g2(d - a / 2 - b / 2, sigma)) / (a * b)


def _fit_edge_offset(shot, i_col, i_row, along_u):
    """Fit the straight-edge model to the pixels at the middle of a board edge.

    Returns the fitted offset of the edge from its true projection (pixels, along the normal) and the
    offset predicted by the edge's curvature: blur shifts a curved edge's mid-level contour by
    kappa (sigma^2 + 1/12) / 2 towards its centre of curvature (1/12: the pixel box's tangential variance).
    """
    sq = shot.board.square_size
    t = np.linspace(-0.3, 0.3, 3001) * sq
    if along_u:
        p_board = np.stack([(i_col + 0.5) * sq + t, np.full_like(t, i_row * sq), 0 * t], axis=1)
    else:
        p_board = np.stack([np.full_like(t, i_col * sq), (i_row + 0.5) * sq + t, 0 * t], axis=1)
    poly = project_points(p_board, shot.camera, shot.rvec, shot.tvec)  # the true edge, 0.01 px steps
    m = len(t) // 2
    tangent = (poly[m + 1] - poly[m - 1]) / np.linalg.norm(poly[m + 1] - poly[m - 1])
    normal = np.array([-tangent[1], tangent[0]])
    w, h = shot.camera.image_size
    q = np.stack(np.meshgrid(np.arange(w), np.arange(h)), axis=-1).reshape(-1, 2).astype(float)
    rel = q - poly[m]
    q = q[(np.abs(rel @ tangent) <= 3.0) & (np.abs(rel @ normal) <= 4.0)]
    # signed distance of each pixel centre to the polyline (exact point-to-segment)
    seg0, seg1 = poly[:-1], poly[1:]
    i_near = np.argmin(np.linalg.norm(q[:, None, :] - poly[None, ::10, :], axis=-1), axis=1) * 10
    dist, sign = np.full(len(q), np.inf), np.zeros(len(q))
    for off in range(-15, 15):
        j = np.clip(i_near + off, 0, len(seg0) - 1)
        a0, dv = seg0[j], seg1[j] - seg0[j]
        foot = a0 + np.clip(np.sum((q - a0) * dv, 1) / np.sum(dv * dv, 1), 0, 1)[:, None] * dv
        dj = np.linalg.norm(q - foot, axis=1)
        better = dj < dist
        dist[better] = dj[better]
        sign[better] = np.sign(dv[better, 0] * (q - a0)[better, 1] - dv[better, 1] * (q - a0)[better, 0])
    d = dist * sign
    values = shot.image_float[q[:, 1].astype(int), q[:, 0].astype(int)]
    a, b, sigma = abs(tangent[1]), abs(tangent[0]), shot.blur_sigma

    def residual(p):
        return p[0] + p[1] * _edge_response(d - p[2], a, b, sigma) - values

    fits = [optimize.least_squares(residual, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
            for x0 in ([values.min(), np.ptp(values), 0.0], [values.max(), -np.ptp(values), 0.0])]
    fit = min(fits, key=lambda r: r.cost)
    r1, r2 = (poly[m + 50] - poly[m - 50]) / 2, poly[m + 50] - 2 * poly[m] + poly[m - 50]
    kappa = (r1[0] * r2[1] - r1[1] * r2[0]) / np.linalg.norm(r1) ** 3
    return fit.x[2], 0.5 * (sigma**2 + 1.0 / 12.0) * kappa, float(np.sqrt(np.mean(fit.fun**2)))


def test_edges_sit_on_the_projected_truth_under_perspective_and_distortion():
    camera = Camera.from_fov((640, 480), 70.0, dist=(-0.25, 0.08, 2e-4, -1e-4), fx_over_fy=1.01,
                             principal_offset=(3.7, -2.6))
    board = Board((9, 6), 25.0)
    rvec, tvec = pose_looking_at(board, camera, distance=camera.K[0, 0] * 25 / 45, tilt_deg=30.0,
                                 tilt_axis_deg=35.0, roll_deg=20.0)
    shot = render_board(camera, rvec, tvec, board, blur_sigma=1.5, noise_sigma=0.0)
    curvature_shifts = []
    for i_col, i_row, along_u in [(0, 0, True), (7, 5, True), (4, 2, True), (0, 0, False), (8, 4, False)]:
        offset, curvature_shift, rms = _fit_edge_offset(shot, i_col, i_row, along_u)
        assert rms < 0.01  # grey levels: the straight-edge model fits the render
        assert abs(offset) <= 0.003  # px, the brief's bound on the raw model fit
        assert abs(offset - curvature_shift) <= 1e-4  # px, once the physical curvature shift is included
        curvature_shifts.append(abs(curvature_shift))
    assert max(curvature_shifts) > 2e-4  # the edges do curve: the last check is not vacuous


# --- ground truth and camera model -----------------------------------------------------------


def test_corners_are_opencv_projections_in_row_major_order():
    camera = Camera.from_fov((320, 240), 60.0, dist=STRONG_DIST[5], fx_over_fy=1.01, principal_offset=(2.5, -1.5))
    board = Board((5, 4), 10.0)
    rvec, tvec = pose_looking_at(board, camera, distance=150.0, tilt_deg=25.0, tilt_axis_deg=60.0, roll_deg=10.0)
    shot = render_board(camera, rvec, tvec, board, noise_sigma=0.0)
    expected, _ = cv2.projectPoints(board_object_points((5, 4), 10.0), rvec, tvec, camera.K, camera.dist)
    np.testing.assert_array_equal(shot.corners, expected.reshape(-1, 2))
    np.testing.assert_array_equal(shot.object_points[[0, 1, 5]], [[0, 0, 0], [10, 0, 0], [0, 10, 0]])
    assert shot.corners.shape == (20, 2) and shot.corners.dtype == np.float64
    # corner (i_col, i_row) = (1, 0) is to the right of (0, 0) in the image (no x / y swap)
    assert shot.corners[1, 0] - shot.corners[0, 0] > 5.0


@pytest.mark.parametrize("n_coeffs", sorted(STRONG_DIST))
def test_inverse_map_round_trips_under_strong_distortion(n_coeffs):
    camera = Camera(np.array([[500.0, 0, 322.4], [0, 495.0, 236.1], [0, 0, 1]]), STRONG_DIST[n_coeffs], (640, 480))
    board = Board((9, 6), 25.0)
    rvec, tvec = pose_looking_at(board, camera, distance=350.0, tilt_deg=35.0, tilt_axis_deg=30.0, roll_deg=10.0)
    q = np.random.default_rng(1).uniform([-0.5, -0.5], [639.5, 479.5], (20000, 2))
    p_board, valid = unproject_to_board(q, camera, rvec, tvec)
    assert valid.mean() > 0.9  # the rest is beyond the board plane's horizon
    assert np.all(p_board[:, 2] == 0.0)
    q_back = project_points(p_board[valid], camera, rvec, tvec)
    assert np.abs(q_back - q[valid]).max() < 1e-6  # px
    xy, ok = undistort_points_exact(q, camera)
    assert ok.all()
    q_ray, _ = cv2.projectPoints(np.concatenate([xy, np.ones((len(q), 1))], axis=1), np.zeros(3), np.zeros(3),
                                 camera.K, camera.dist)
    assert np.abs(q_ray.reshape(-1, 2) - q).max() < 1e-6  # px


@pytest.mark.parametrize("face_camera", [False, True])
def test_pose_looking_at_places_and_tilts_the_board(face_camera):
    camera = Camera.from_fov((640, 480), 60.0, dist=(-0.2, 0.05, 0, 0), fx_over_fy=1.01, principal_offset=(3, -2))
    board = Board((9, 6), 25.0)
    rvec, tvec = pose_looking_at(board, camera, distance=600.0, tilt_deg=40.0, tilt_axis_deg=90.0,
                                 shift_px=(150.0, -90.0), face_camera=face_camera)
    centre = project_points(board.centre[None], camera, rvec, tvec)[0]
    np.testing.assert_allclose(centre, camera.K[:2, 2] + [150.0, -90.0], atol=1e-9)
    R = cv2.Rodrigues(rvec)[0]
    p_centre = R @ board.centre + tvec
    assert np.linalg.norm(p_centre) == pytest.approx(600.0, rel=1e-12)
    reference = p_centre / np.linalg.norm(p_centre) if face_camera else np.array([0.0, 0.0, 1.0])
    assert math.degrees(math.acos(abs(R[:, 2] @ reference))) == pytest.approx(40.0, abs=1e-9)
    assert R[0, 0] > 0.7 and R[1, 1] > 0.7  # board x still to the right, y down: no swap, no flip


# --- discretisation ----------------------------------------------------------------------------


def _distorted_view():
    camera = Camera.from_fov((320, 240), 90.0, dist=STRONG_DIST[5], fx_over_fy=1.01, principal_offset=(2.2, -1.4))
    board = Board((7, 5), 25.0)
    rvec, tvec = pose_looking_at(board, camera, distance=220.0, tilt_deg=35.0, tilt_axis_deg=30.0, roll_deg=10.0)
    return camera, board, rvec, tvec


def test_supersampling_converges():
    camera, board, rvec, tvec = _distorted_view()
    coarse, fine = (render_board(camera, rvec, tvec, board, noise_sigma=0.0, supersample=k).image_float
                    for k in (4, 8))
    assert 0.0 < np.abs(coarse - fine).max() < 0.005  # grey levels, contrast 190 (~1e-5 px of edge position)


def test_skipping_constant_blocks_and_samples_is_exact():
    camera, board, rvec, tvec = _distorted_view()
    view, scene = _View(camera, rvec, tvec), _Scene(board, 30.0, 220.0, 77.0)
    default = _Renderer(view, scene, 1.0, 4).render()
    everything = _Renderer(view, scene, 1.0, 4, block_slack_px=8.0, sample_slack_px=8.0).render()
    np.testing.assert_allclose(default, everything, rtol=0, atol=1e-9)


def test_unblurred_render_needs_an_explicit_large_supersample():
    camera = Camera.from_fov((160, 120), 60.0, fx_over_fy=1.01, principal_offset=(1.5, -1.0))
    board = Board((4, 3), 10.0)
    rvec, tvec = pose_looking_at(board, camera, distance=150.0, tilt_deg=20.0, roll_deg=15.0)
    sharp = render_board(camera, rvec, tvec, board, blur_sigma=0.0, noise_sigma=0.0, supersample=16)
    blurred = render_board(camera, rvec, tvec, board, blur_sigma=1.0, noise_sigma=0.0)
    assert sharp.supersample == 16
    # sharper edges: larger mean gradient magnitude
    assert np.abs(np.diff(sharp.image_float, axis=1)).max() > 1.5 * np.abs(np.diff(blurred.image_float, axis=1)).max()


# --- levels, noise, bit depth ------------------------------------------------------------------


def _small_view():
    camera = Camera(K_SMALL, (-0.1, 0.02, 0.0, 0.0), (320, 240))
    board = Board((6, 4), 20.0)
    rvec, tvec = pose_looking_at(board, camera, distance=300.0, tilt_deg=20.0, tilt_axis_deg=20.0, roll_deg=5.0)
    return camera, board, rvec, tvec


@pytest.mark.parametrize("bit_depth, dtype, scale", [(8, np.uint8, 1.0), (16, np.uint16, 257.0)])
def test_bit_depth_sets_dtype_and_scale(bit_depth, dtype, scale):
    camera, board, rvec, tvec = _small_view()
    ref = render_board(camera, rvec, tvec, board, noise_sigma=0.0)
    shot = render_board(camera, rvec, tvec, board, noise_sigma=0.0, bit_depth=bit_depth)
    assert shot.image.dtype == dtype and shot.image.shape == (240, 320) and shot.bit_depth == bit_depth
    np.testing.assert_allclose(shot.image_float, scale * ref.image_float, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(shot.image, np.rint(shot.image_float).astype(dtype))
    np.testing.assert_array_equal(shot.corners, ref.corners)


@pytest.mark.parametrize("bit_depth", [8, 16])
def test_noise_statistics_match_noise_sigma(bit_depth):
    camera, board, rvec, tvec = _small_view()
    noise_sigma = 3.0
    shot = render_board(camera, rvec, tvec, board, noise_sigma=noise_sigma, bit_depth=bit_depth, rng=7)
    scale = 257.0 if bit_depth == 16 else 1.0
    residual = (shot.image.astype(float) - shot.image_float) / scale  # noise + rounding, grey levels
    expected = math.sqrt(noise_sigma**2 + 1.0 / (12.0 * scale**2))
    assert residual.std() == pytest.approx(expected, rel=0.02)
    assert abs(residual.mean()) < 0.03
    again = render_board(camera, rvec, tvec, board, noise_sigma=noise_sigma, bit_depth=bit_depth,
                         rng=np.random.default_rng(7))
    np.testing.assert_array_equal(again.image, shot.image)  # a seed and its Generator give the same noise


def test_levels_clip_and_background_default():
    camera, board, rvec, tvec = _small_view()
    shot = render_board(camera, rvec, tvec, board, noise_sigma=8.0, black=2.0, white=252.0)
    assert shot.background == pytest.approx(0.35 * 252.0)
    assert shot.image.min() == 0 and shot.image.max() == 255  # clipped, not wrapped
    assert shot.image_float[0, 0] == pytest.approx(0.35 * 252.0, abs=1e-9)  # image corner: background


def test_illumination_is_the_documented_gain_field():
    camera, board, rvec, tvec = _small_view()
    plain = render_board(camera, rvec, tvec, board, noise_sigma=0.0)
    lit = render_board(camera, rvec, tvec, board, noise_sigma=0.0, illumination=(0.3, -0.2, -0.1))
    yy, xx = np.mgrid[0:240, 0:320]
    X, Y = (xx - 159.5) / 160.0, (yy - 119.5) / 120.0
    gain = 1.0 + 0.3 * X - 0.2 * Y - 0.05 * (X**2 + Y**2)
    np.testing.assert_allclose(lit.image_float, plain.image_float * gain, rtol=1e-12)
    np.testing.assert_allclose(lit.illumination_gain,
                               illumination_gain(lit.corners[:, 0], lit.corners[:, 1], (320, 240), (0.3, -0.2, -0.1)))
    np.testing.assert_allclose(illumination_gain([-0.5, 319.5], 119.5, (320, 240), (0.3, 0, 0)), [0.7, 1.3])


def test_top_left_square_is_black_and_margin_white():
    camera = Camera(K_SMALL, np.zeros(5), (320, 240))
    board = Board((6, 4), 20.0, margin=1.0)
    tvec = np.array([-60.0, -40.0, 400.0])
    shot = render_board(camera, np.zeros(3), tvec, board, noise_sigma=0.0)

    def at(u, v):
        q = project_points(np.array([[u, v, 0.0]]), camera, np.zeros(3), tvec)[0]
        return shot.image_float[int(round(q[1])), int(round(q[0]))]

    # 7 x 5 squares: black top-left square, so all four corner squares are black (OpenCV's print)
    for u, v in [(-10.0, -10.0), (110.0, -10.0), (-10.0, 70.0), (110.0, 70.0)]:
        assert at(u, v) == pytest.approx(30.0, abs=1e-6)
    assert at(10.0, -10.0) == pytest.approx(220.0, abs=1e-6)
    assert at(-10.0, 10.0) == pytest.approx(220.0, abs=1e-6)
    assert at(-30.0, 30.0) == pytest.approx(220.0, abs=1e-6)  # margin
    assert at(-50.0, 30.0) == pytest.approx(77.0, abs=1e-6)  # background


# --- scenarios and calibration sets ------------------------------------------------------------


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_scenario_is_found_by_opencv(name, scenario):
    shot = scenario(name)
    assert shot.name == name and shot.image.dtype == np.uint8
    assert shot.camera.K[0, 0] != shot.camera.K[1, 1]
    assert board_in_view(shot.board, shot.camera, shot.rvec, shot.tvec, clearance_px=3.0)
    found, corners = cv2.findChessboardCorners(shot.image, shot.pattern_size, flags=CV_FLAGS)
    assert found
    errors = match_to_truth(corners, shot.corners, shot.pattern_size)
    assert np.abs(errors).max() < 1.5  # px: OpenCV's coarse corners are within a pixel or so


def test_scenario_parameters():
    assert set(SCENARIO_NAMES) >= {"frontal", "tilted", "blur2", "noisy", "barrel", "lowcontrast", "small", "5mp"}
    shot = make_scenario("small", seed=3)
    steps = np.linalg.norm(np.diff(shot.corners.reshape(6, 9, 2), axis=1), axis=-1)
    assert 10.0 < np.median(steps) < 14.0  # squares about 12 px
    assert shot.camera.image_size == (640, 480)
    assert _SCENARIOS["5mp"]["size"] == (2592, 1944)
    assert _SCENARIOS["blur2"]["render"]["blur_sigma"] == 2.0
    assert _SCENARIOS["noisy"]["render"]["noise_sigma"] == 7.0
    assert _SCENARIOS["barrel"]["dist"][0] <= -0.3


def test_calibration_set_spreads_poses_and_recovers_the_camera():
    camera = Camera.from_fov((480, 360), 80.0, dist=(-0.3, 0.09, 3e-4, -2e-4, -0.01), fx_over_fy=1.01,
                             principal_offset=(3.7, -2.6))
    board = Board((7, 5), 20.0)
    views = render_calibration_set(8, camera=camera, board=board, seed=2, noise_sigma=0.0)
    assert [v.name for v in views] == [f"view{i:02d}" for i in range(8)]
    centres = np.array([v.corners.mean(axis=0) for v in views])
    assert np.ptp(centres[:, 0]) > 0.3 * 480 and np.ptp(centres[:, 1]) > 0.3 * 360  # spread over the frame
    tilts = [math.degrees(math.acos(abs(cv2.Rodrigues(v.rvec)[0][2, 2]))) for v in views]
    assert max(tilts) > 25.0
    for v in views:
        assert board_in_view(board, camera, v.rvec, v.tvec, clearance_px=4.0)
    # calibrating on the exact corners gives the camera back: the poses and the truth are consistent
    obj = [v.object_points.astype(np.float32) for v in views]
    img = [v.corners.astype(np.float32) for v in views]
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, camera.image_size, None, None)
    assert rms < 1e-3
    np.testing.assert_allclose(K, camera.K, atol=0.05)


@pytest.mark.parametrize("pattern_size", [(4, 3), (3, 3)])
def test_match_to_truth_undoes_grid_symmetries(pattern_size):
    cols, rows = pattern_size
    truth = board_object_points(pattern_size, 10.0)[:, :2] * [1.0, 1.1] + [3.0, 4.0]
    grid = np.arange(cols * rows).reshape(rows, cols)
    perms = [grid[::-1, ::-1], grid[:, ::-1], grid[::-1, :]] + ([grid.T, grid.T[::-1]] if cols == rows else [])
    shift = np.array([0.01, -0.02])
    for perm in perms:
        detected = (truth + shift)[perm.ravel()].reshape(-1, 1, 2)
        np.testing.assert_allclose(match_to_truth(detected, truth, pattern_size), np.tile(shift, (cols * rows, 1)),
                                   atol=1e-12)
        np.testing.assert_allclose(reorder_to_truth(detected, truth, pattern_size), truth + shift, atol=1e-12)


# --- guards --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(blur_sigma=-1.0), r"blur_sigma must be a finite number >= 0"),
        (dict(noise_sigma=-0.5), r"noise_sigma must be a finite number >= 0"),
        (dict(bit_depth=12), r"bit_depth must be 8 or 16; got 12"),
        (dict(supersample=0), r"supersample must be an integer >= 1; got 0"),
        (dict(blur_sigma=0.0), r"supersample must be given \(>= 16\) when blur_sigma is 0"),
        (dict(blur_sigma=0.0, supersample=8), r"supersample must be >= 16 when blur_sigma is 0; got 8"),
        (dict(black=300.0), r"black must be a grey level in \[0, 255\]"),
        (dict(white=-1.0), r"white must be a grey level in \[0, 255\]"),
        (dict(background=256.0), r"background must be a grey level in \[0, 255\]"),
        (dict(illumination=(0.1, 0.2)), r"illumination must be three finite numbers"),
        (dict(rvec=np.zeros(4)), r"rvec must have 3 elements"),
        (dict(tvec=[0.0, 0.0, np.nan]), r"tvec must be finite"),
    ],
)
def test_render_board_guards(kwargs, match):
    camera, board, rvec, tvec = _small_view()
    args = dict(rvec=rvec, tvec=tvec)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        render_board(camera, args.pop("rvec"), args.pop("tvec"), board, **args)


def test_render_board_rejects_edges_closer_than_its_local_model():
    camera = Camera(K_SMALL, np.zeros(5), (320, 240))
    board = Board((6, 4), 20.0, margin=0.05)  # a margin of 1 px in the image
    with pytest.raises(ValueError, match=r"board edges are only \d+\.\d+ px apart in the image"):
        render_board(camera, np.zeros(3), [-60.0, -40.0, 400.0], board)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Camera(np.eye(2), np.zeros(5), (640, 480)), r"K must have shape \(3, 3\); got \(2, 2\)"),
        (lambda: Camera([[500, 1, 320], [0, 500, 240], [0, 0, 1]], (), (640, 480)), r"K must be .* \(no skew\)"),
        (lambda: Camera([[-5, 0, 320], [0, 500, 240], [0, 0, 1]], (), (640, 480)), r"K must have positive fx"),
        (lambda: Camera(K_SMALL, np.zeros(6), (640, 480)), r"dist must have 0, 4, 5, 8 or 12 .*; got 6"),
        (lambda: Camera(K_SMALL, (), (640.5, 480)), r"image_size must be two integers >= 8"),
        (lambda: Camera.from_fov((640, 480), 190.0), r"hfov_deg must be in \(0, 180\)"),
        (lambda: Board((1, 5), 10.0), r"pattern_size must be two integers >= 2"),
        (lambda: Board((9, 6), 0.0), r"square_size must be a finite number > 0"),
        (lambda: Board((9, 6), 10.0, margin=-1.0), r"margin must be a finite number >= 0"),
        (lambda: make_scenario("fisheye"), r"name must be one of frontal, .*; got 'fisheye'"),
        (lambda: render_calibration_set(0), r"n_views must be an integer >= 1; got 0"),
        (lambda: pose_looking_at(Board(), Camera(K_SMALL, (), (320, 240)), distance=0.0), r"distance must be"),
        (lambda: match_to_truth(np.zeros((53, 2)), np.zeros((54, 2)), (9, 6)),
         r"detected must have shape \(54, 2\) or \(54, 1, 2\) for pattern_size \(9, 6\); got \(53, 2\)"),
        (lambda: match_to_truth(np.zeros((54, 2)), np.zeros((54, 3)), (9, 6)), r"truth must have shape \(54, 2\)"),
        (lambda: unproject_to_board(np.zeros((4, 3)), Camera(K_SMALL, (), (320, 240)), np.zeros(3), [0, 0, 1]),
         r"q must have shape \(\.\.\., 2\); got \(4, 3\)"),
    ],
)
def test_guards(make, match):
    with pytest.raises(ValueError, match=match):
        make()
