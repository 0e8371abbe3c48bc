"""Tests of calib.crlb: closed forms, scaling laws, symmetry, guards."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.special import erf

from calib.crlb import corner_crlb, crlb_for_synthetic, fisher_information, junction_fisher

# A typical corner: 8-bit levels, moderate blur and noise, half a 40 px square.
BASE = dict(low=40.0, high=200.0, blur_sigma=1.0, noise_sigma=2.0, radius=20.0)


def sigma_e(blur):
    return math.sqrt(blur**2 + 1.0 / 12.0)


def junction_closed_form(*, low, high, blur_sigma, noise_sigma, radius, quantization_step=1.0):
    """Bound of a perpendicular junction from the integrals in corner_crlb's Notes."""
    s_e = sigma_e(blur_sigma)
    noise_var = noise_sigma**2 + quantization_step**2 / 12.0
    var_x = 2.0 * math.sqrt(math.pi) * s_e * noise_var / ((high - low) ** 2 * (2 * radius - 4 * s_e / math.sqrt(math.pi)))
    return math.sqrt(2.0 * var_x)


# --- (a) closed form of a single straight erf edge -------------------------------------------


@pytest.mark.parametrize("blur", [1.0, 1.5, 2.5])
def test_single_edge_offset_matches_closed_form(blur):
    # Vertical edge x = d over a window of n_cols x n_rows pixel centres:
    #   I = m + a/2 erf((x - d) / (sqrt(2) s)),  dI/dd = -a phi(x - d),
    # phi the normal density of std s.  Per row, sum phi^2 ~ int phi^2 = 1/(2 sqrt(pi) s)
    # (the pixel sum equals the integral up to exp(-pi^2 s^2) for unit spacing), so with d
    # the only unknown  Var(d) = 2 sqrt(pi) s sigma_n^2 / (n_rows a^2).
    # With m and a unknown too: F_da = F_ma = 0 (odd integrands), F_dm = -a n_rows int phi
    # = -a n_rows, F_mm = n_rows n_cols, so Var(d) = sigma_n^2 / (n_rows a^2 (1/(2 sqrt(pi) s)
    # - 1/n_cols)).
    s = sigma_e(blur)
    n_cols, n_rows, a, m, d, noise_var = 41, 25, 150.0, 120.0, 0.3, 2.5**2
    x = np.tile(np.arange(n_cols) - 20.0, n_rows)[None]  # (1, M)

    def edge(p):  # p = (d, m, a) per problem
        return p[:, 1, None] + 0.5 * p[:, 2, None] * erf((x - p[:, 0, None]) / (math.sqrt(2) * s))

    info = fisher_information(
        edge, [[d, m, a]], [1e-3, 1e-3, 1e-3], weights=np.ones_like(x), noise_variance=noise_var
    )[0]
    var_known = 1.0 / info[0, 0]
    var_unknown = np.linalg.inv(info)[0, 0]
    assert var_known == pytest.approx(2 * math.sqrt(math.pi) * s * noise_var / (n_rows * a**2), rel=1e-4)
    expected = noise_var / (n_rows * a**2 * (1 / (2 * math.sqrt(math.pi) * s) - 1 / n_cols))
    assert var_unknown == pytest.approx(expected, rel=1e-4)
    assert info[0, 2] == pytest.approx(0.0, abs=1e-6 * info[0, 0])


@pytest.mark.parametrize("blur", [1.0, 2.0])
@pytest.mark.parametrize("radius", [15.0, 40.0])
def test_perpendicular_junction_matches_closed_form(blur, radius):
    # Corner at pixel-centre phase (0.5, 0.5): every chord through the disc then holds 2 r
    # pixel centres, the length in the closed form.
    params = dict(BASE, blur_sigma=blur, radius=radius)
    bound = corner_crlb([100.5, 60.5], np.pi / 2, 0.0, **params)
    assert bound == pytest.approx(junction_closed_form(**params), rel=5e-3)


# --- (b) scaling laws ------------------------------------------------------------------------


def test_bound_is_proportional_to_noise():
    corner, t1, t2 = [50.2, 40.7], 0.3, 0.3 + 1.4
    params = dict(BASE, quantization_step=0.0)
    b1 = corner_crlb(corner, t1, t2, **dict(params, noise_sigma=1.0))
    b3 = corner_crlb(corner, t1, t2, **dict(params, noise_sigma=3.0))
    assert b3 / b1 == pytest.approx(3.0, rel=1e-9)
    # quantisation adds step^2 / 12 to the noise variance
    bq = corner_crlb(corner, t1, t2, **dict(BASE, noise_sigma=1.0))
    assert bq / b1 == pytest.approx(math.sqrt(1.0 + 1.0 / 12.0), rel=1e-9)


def test_bound_is_inversely_proportional_to_contrast():
    corner, t1, t2 = [50.2, 40.7], 0.3, 0.3 + 1.4
    b_full = corner_crlb(corner, t1, t2, **dict(BASE, low=40.0, high=200.0))
    b_half = corner_crlb(corner, t1, t2, **dict(BASE, low=80.0, high=160.0))
    b_inverted = corner_crlb(corner, t1, t2, **dict(BASE, low=200.0, high=40.0))
    assert b_half / b_full == pytest.approx(2.0, rel=1e-6)
    assert b_inverted == pytest.approx(b_full, rel=1e-6)


def test_bound_falls_about_as_one_over_sqrt_radius():
    corner, t1, t2 = [50.5, 40.5], 0.2, 0.2 + np.pi / 2
    b10 = corner_crlb(corner, t1, t2, **dict(BASE, radius=10.0))
    b40 = corner_crlb(corner, t1, t2, **dict(BASE, radius=40.0))
    # 1/sqrt(r) gives 0.5; the central loss 4 s_e / sqrt(pi) of each chord makes it a bit less.
    assert b40 / b10 == pytest.approx(0.5, rel=0.1)
    assert b40 / b10 < 0.5


def test_bound_grows_as_one_over_sin_of_crossing_angle():
    # Position information ~ n1 n1^T + n2 n2^T, trace of its inverse = 2 / sin^2(alpha).
    corner = [50.5, 40.5]
    b90 = corner_crlb(corner, 0.1, 0.1 + np.pi / 2, **dict(BASE, radius=40.0))
    b60 = corner_crlb(corner, 0.1, 0.1 + np.pi / 3, **dict(BASE, radius=40.0))
    assert b60 / b90 == pytest.approx(1.0 / math.sin(np.pi / 3), rel=0.03)


# --- (c) symmetry ----------------------------------------------------------------------------


def test_perpendicular_axis_aligned_junction_has_equal_uncorrelated_variances():
    _, cov = corner_crlb([30.5, 30.5], 0.0, np.pi / 2, **BASE, return_covariance=True)
    var_x, var_y, cov_xy = cov[0, 0, 0], cov[0, 1, 1], cov[0, 0, 1]
    assert var_x == pytest.approx(var_y, rel=1e-9)
    assert abs(cov_xy) < 1e-9 * var_x


def test_rotated_perpendicular_junction_is_isotropic():
    _, cov = corner_crlb([30.3, 30.8], 0.5, 0.5 + np.pi / 2, **dict(BASE, radius=30.0), return_covariance=True)
    eigenvalues = np.linalg.eigvalsh(cov[0])
    assert eigenvalues[1] / eigenvalues[0] == pytest.approx(1.0, abs=0.02)


def test_information_is_block_diagonal_for_perpendicular_junction():
    # Position is decoupled from angles and grey levels by the symmetry c -> -c.
    info = junction_fisher([30.5, 30.5], 0.0, np.pi / 2, **BASE)[0]
    scale = np.sqrt(np.outer(np.diag(info), np.diag(info)))
    assert np.all(np.abs(info[:2, 2:] / scale[:2, 2:]) < 1e-6)


# --- pixel model, vectorisation --------------------------------------------------------------


@pytest.mark.parametrize("blur", [1.0, 2.0])
def test_area_integration_agrees_with_gaussian_pixel_for_moderate_blur(blur):
    args = ([40.3, 30.6], 0.2, 1.9)
    b_gauss = corner_crlb(*args, **dict(BASE, blur_sigma=blur))
    b_area = corner_crlb(*args, **dict(BASE, blur_sigma=blur), pixel_model="area", subsamples=4)
    assert b_area == pytest.approx(b_gauss, rel=0.01)


def test_vectorised_equals_one_by_one():
    rng = np.random.default_rng(3)
    corners = rng.uniform(20, 80, (5, 2))
    t1 = rng.uniform(0, np.pi, 5)
    t2 = t1 + rng.uniform(0.8, 2.3, 5)
    radius = rng.uniform(5, 25, 5)
    blur = np.array([1.0, 1.0, 2.0, 1.5, 2.0])
    together = corner_crlb(corners, t1, t2, low=30, high=220, blur_sigma=blur, noise_sigma=1.5, radius=radius)
    assert together.shape == (5,) and together.dtype == np.float64
    for i in range(5):
        alone = corner_crlb(corners[i], t1[i], t2[i], low=30, high=220, blur_sigma=blur[i], noise_sigma=1.5,
                            radius=radius[i])
        assert isinstance(alone, float)
        assert alone == pytest.approx(together[i], rel=1e-9)


# --- crlb_for_synthetic ----------------------------------------------------------------------


def fronto_parallel_scene(*, square=0.03, distance=0.8, pattern=(5, 4)):
    cols, rows = pattern
    fx, fy, cx, cy = 900.0, 880.0, 330.0, 250.0  # fx != fy so a swapped axis shows
    k_mat = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    j, i = np.mgrid[0:rows, 0:cols]
    p_board = np.stack([i.ravel() * square, j.ravel() * square, np.zeros(i.size)], axis=1)
    tvec = np.array([-0.0513, -0.0417, distance])  # corners off the half-pixel grid
    q = p_board[:, :2] + tvec[:2]
    corners = np.stack([fx * q[:, 0] / distance + cx, fy * q[:, 1] / distance + cy], axis=1)
    return SimpleNamespace(
        image=np.zeros((480, 640), np.uint8),
        corners=corners,
        object_points=p_board,
        camera=SimpleNamespace(K=k_mat, dist=np.zeros(5), image_size=(640, 480)),
        rvec=np.zeros(3),
        tvec=tvec,
        blur_sigma=1.2,
        noise_sigma=2.0,
        black=30.0,
        white=210.0,
    ), (fx * square / distance, fy * square / distance)


def test_crlb_for_synthetic_uses_projected_geometry():
    synthetic, (step_x, step_y) = fronto_parallel_scene()
    bounds = crlb_for_synthetic(synthetic)
    assert bounds.shape == (len(synthetic.corners),) and bounds.dtype == np.float64
    # Fronto-parallel: lines along x and y, radius half the smaller grid step.
    expected = corner_crlb(synthetic.corners, 0.0, np.pi / 2, low=30.0, high=210.0, blur_sigma=1.2,
                           noise_sigma=2.0, radius=0.5 * min(step_x, step_y))
    np.testing.assert_allclose(bounds, expected, rtol=1e-6)


def test_crlb_for_synthetic_applies_illumination_gain_and_16_bit_quantisation():
    synthetic, _ = fronto_parallel_scene()
    base = crlb_for_synthetic(synthetic)
    synthetic.illumination_gain = np.full(len(synthetic.corners), 0.5)
    synthetic.noise_sigma = 0.0
    synthetic.image = np.zeros((480, 640), np.uint16)
    dimmed = crlb_for_synthetic(synthetic)
    # noise variance 1/(12 * 257^2) instead of 4 + 1/12, contrast halved
    ratio = 2.0 * math.sqrt((1.0 / (12 * 257**2)) / (4.0 + 1.0 / 12.0))
    np.testing.assert_allclose(dimmed / base, ratio, rtol=1e-6)


# --- guards ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(corner=[[1.0, 2.0, 3.0]]), r"corner must have shape \(2,\) or \(N, 2\); got \(1, 3\)"),
        (dict(corner=[np.nan, 2.0]), "corner must be finite"),
        (dict(theta2=0.1 + np.pi), "theta1 and theta2 must differ modulo pi"),
        (dict(high=40.0), "high must differ from low"),
        (dict(blur_sigma=-1.0), "blur_sigma must be >= 0"),
        (dict(noise_sigma=-1.0), "noise_sigma and quantization_step must be >= 0"),
        (dict(noise_sigma=0.0, quantization_step=0.0), "both 0"),
        (dict(radius=0.5), "radius must be >= 1 pixel"),
        (dict(radius=[5.0, 6.0, 7.0]), r"radius must be a scalar or have shape \(1,\); got \(3,\)"),
        (dict(theta1=np.inf), "theta1 must be finite"),
        (dict(pixel_model="box"), "pixel_model must be 'gaussian' or 'area'"),
        (dict(pixel_model="area", subsamples=0), "subsamples must be an integer >= 1"),
        (dict(pixel_model="area", blur_sigma=0.0), "blur_sigma must be > 0 pixels for pixel_model='area'"),
    ],
)
def test_guards(kwargs, match):
    args = dict(BASE, corner=[10.0, 10.0], theta1=0.1, theta2=1.6)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        corner_crlb(args.pop("corner"), args.pop("theta1"), args.pop("theta2"), **args)


def test_crlb_for_synthetic_rejects_mismatched_object_points():
    synthetic, _ = fronto_parallel_scene()
    synthetic.object_points = synthetic.object_points[:-1]
    with pytest.raises(ValueError, match="synthetic.object_points must have one point per corner"):
        crlb_for_synthetic(synthetic)


def test_crlb_for_synthetic_scenario_matches_closed_form_scale():
    synth = pytest.importorskip("calib.synth")
    shot = synth.make_scenario("frontal", seed=0)  # near-perpendicular lines, levels 30/220
    bounds = crlb_for_synthetic(shot)
    assert bounds.shape == (len(shot.corners),) and np.all(np.isfinite(bounds)) and np.all(bounds > 0)
    # squares ~44 px: radius ~22 px; tilt 8 deg keeps the crossing angle near 90 deg
    guess = junction_closed_form(low=30.0, high=220.0, blur_sigma=shot.blur_sigma, noise_sigma=shot.noise_sigma,
                                 radius=22.0)
    assert np.sqrt(np.mean(bounds**2)) == pytest.approx(guess, rel=0.1)
