"""The compiled junction kernel against the numpy reference (same estimator, 1e-9 px)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import calib
import calib.refine.corners as corners_module
from calib.refine import junction
from calib.synth import make_scenario


@pytest.fixture(scope="module")
def scenes():
    out = {}
    for name in ("frontal", "barrel", "small", "lowcontrast", "sharp05"):
        scene = make_scenario(name)
        found, coarse = cv2.findChessboardCorners(scene.image, (9, 6))
        assert found
        out[name] = (scene, coarse.reshape(-1, 2).astype(np.float64))
    return out


@pytest.mark.parametrize("name", ["frontal", "barrel", "small", "lowcontrast", "sharp05"])
def test_refine_corners_same_with_both_backends(scenes, name, monkeypatch):
    scene, coarse = scenes[name]
    results = {}
    for backend in ("numpy", "numba"):
        monkeypatch.setattr(junction, "BACKEND", backend)
        results[backend] = calib.refine_corners(scene.image, coarse, pattern_size=(9, 6))
    ref, fast = results["numpy"], results["numba"]
    assert list(ref.status) == list(fast.status)
    ok = ref.status == "ok"
    assert ok.sum() == 54
    np.testing.assert_allclose(fast.corners[ok], ref.corners[ok], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.sigma_px[ok], ref.sigma_px[ok], rtol=1e-6)
    np.testing.assert_allclose(fast.junction.params, ref.junction.params, rtol=0, atol=1e-7)
    np.testing.assert_allclose(fast.junction.residual_rms, ref.junction.residual_rms, rtol=1e-9)
    assert (fast.junction.converged == ref.junction.converged).all()


def _offset_seeds(scene_and_coarse):
    """The barrel scene's grey image, seeds 0.4 px off the true corners, and calib's refinement (its angles, radii)."""
    scene, coarse = scene_and_coarse
    rng = np.random.default_rng(3)
    seed = scene.corners + rng.uniform(-0.4, 0.4, scene.corners.shape)
    ref = calib.refine_corners(scene.image, coarse, pattern_size=(9, 6))
    return rng, scene.image.astype(np.float64), seed, ref


def test_fit_junctions_backends_agree_from_offset_seeds(scenes):
    """A start 0.4 px off, with curvature: several iterations, both backends land on the same corner."""
    rng, gray, seed, ref = _offset_seeds(scenes["barrel"])
    kappa = rng.uniform(-2e-4, 2e-4, (54, 2))
    fits = [junction.fit_junctions(gray, seed, ref.junction.theta + 0.02, np.full(54, 1.2), ref.radius,
                                   kappa=kappa, backend=b) for b in ("numpy", "numba")]
    assert fits[0].converged.all()
    np.testing.assert_allclose(fits[1].corners, fits[0].corners, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fits[1].covariance, fits[0].covariance, rtol=1e-6)
    # several iterations were needed: the corners moved by up to ~0.4 px from the seeds
    assert np.abs(fits[1].corners - seed).max() > 0.2


def test_fit_junctions_backends_agree_with_a_gradient_prior(scenes):
    """Per-corner prior scale and mean of the gradients: both backends to 1e-9 px, and the prior acts."""
    scene, coarse = scenes["barrel"]
    ref = calib.refine_corners(scene.image, coarse, pattern_size=(9, 6))
    gray = scene.image.astype(np.float64)
    rng = np.random.default_rng(5)
    scale = rng.uniform(0.002, 1.0, 54)
    mean = ref.junction.params[:, junction.P_GRADIENTS] + rng.normal(0.0, 2.0, (54, 4))
    fits = [junction.fit_junctions(gray, ref.corners, ref.junction.theta, ref.junction.sigma_blur, ref.radius,
                                   start=ref.junction.params, gradient_prior_scale=scale,
                                   gradient_prior_mean=mean, backend=b) for b in ("numpy", "numba")]
    np.testing.assert_allclose(fits[1].corners, fits[0].corners, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fits[1].params, fits[0].params, rtol=0, atol=1e-7)
    np.testing.assert_allclose(fits[1].covariance, fits[0].covariance, rtol=1e-6)
    # the tightest priors hold the gradients at their means, the loosest leave them near the data's
    grad = fits[1].params[:, junction.P_GRADIENTS]
    pull = np.abs(grad - mean).max(axis=1) / np.abs(ref.junction.params[:, junction.P_GRADIENTS] - mean).max(axis=1)
    assert pull[scale < 0.01].max() < 0.2
    assert np.median(pull[scale > 0.5]) > 0.9


def test_gradient_prior_arguments_are_checked():
    args = (np.zeros((10, 10)), np.zeros((2, 2)), np.zeros((2, 2)), np.ones(2), np.full(2, 3.0))
    with pytest.raises(ValueError, match="gradient_prior_scale"):
        junction.fit_junctions(*args, gradient_prior_scale=np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match="gradient_prior_mean"):
        junction.fit_junctions(*args, gradient_prior_mean=np.zeros((2, 3)))


def test_backend_is_checked():
    with pytest.raises(ValueError, match="backend"):
        junction.fit_junctions(np.zeros((10, 10)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0),
                               backend="cuda")  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["frontal", "barrel", "small"])
@pytest.mark.parametrize("with_linear", [False, True])
@pytest.mark.parametrize("gap", [True, False])
def test_select_junction_pixels_same_pixels_and_sums(scenes, name, with_linear, gap):
    scene, coarse = scenes[name]
    fit = calib.refine_corners(scene.image, coarse, pattern_size=(9, 6))
    j = fit.junction
    gray = scene.image.astype(np.float64)
    kw: dict = dict(linear=j.params[:, 5:], noise=j.residual_rms) if with_linear else {}
    if gap:
        kw["fit_sigmas"] = junction.FIT_BAND_SIGMAS
    a, b = (junction.select_junction_pixels(gray, j.corners, j.theta, j.sigma_blur, fit.radius, backend=be, **kw)
            for be in ("numpy", "numba"))
    assert a.x.shape == b.x.shape
    for i in range(len(coarse)):
        used_a, used_b = a.w[i] > 0, b.w[i] > 0
        pix_a = sorted(zip(a.x[i][used_a], a.y[i][used_a], a.v[i][used_a]))
        pix_b = sorted(zip(b.x[i][used_b], b.y[i][used_b], b.v[i][used_b]))
        assert pix_a == pix_b
    np.testing.assert_array_equal(b.n_plateau, a.n_plateau)
    np.testing.assert_allclose(b.hp, a.hp, rtol=0, atol=1e-12 * np.abs(a.hp).max())
    np.testing.assert_allclose(b.bp, a.bp, rtol=0, atol=1e-12 * np.abs(a.bp).max())
    np.testing.assert_allclose(b.vvp, a.vvp, rtol=1e-12)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_band_pixels_stop_at_the_fitted_band_and_the_plateau_starts_beyond_the_band(scenes, backend):
    """The gap: band pixels within 2 sigma + 0.5 of an edge, none between that and the band, the plateau unchanged."""
    scene, coarse = scenes["barrel"]
    fit = calib.refine_corners(scene.image, coarse, pattern_size=(9, 6))
    j = fit.junction
    gray = scene.image.astype(np.float64)
    kw = dict(linear=j.params[:, 5:], noise=j.residual_rms, backend=backend)
    sigma = j.sigma_blur
    whole = junction.select_junction_pixels(gray, j.corners, j.theta, sigma, fit.radius, **kw)
    gapped = junction.select_junction_pixels(gray, j.corners, j.theta, sigma, fit.radius, fit_sigmas=2.0, **kw)
    band = np.maximum(1.5, 2.5 * sigma) + 1.0
    band_fit = np.minimum(band, 2.0 * sigma + 0.5)
    assert (band_fit < band - 0.9).all()  # a real gap at this blur (sigma 1.0 px: 2.5 against 3.5 px)
    assert (fit.radius >= 4.0 * band).all()  # windows of at least 4 bands: the gap applies

    def band_pixels(s, i):
        """Corner i's band pixels (x, y) and their distance to the nearer edge line, pixels."""
        used = s.w[i] > 0
        x, y = s.x[i, used], s.y[i, used]
        normals = np.stack([-np.sin(j.theta[i]), np.cos(j.theta[i])], axis=1)  # (2 edges, 2 xy)
        d = np.abs(normals @ np.stack([x - j.corners[i, 0], y - j.corners[i, 1]])).min(axis=0)
        return list(zip(x, y)), d

    for i in range(len(coarse)):
        px_whole, d_whole = band_pixels(whole, i)
        px_gap, d_gap = band_pixels(gapped, i)
        assert d_gap.max() <= band_fit[i]
        # the fitted band is exactly the whole band's pixels within band_fit: none lost, none added
        assert set(px_gap) == {p for p, d in zip(px_whole, d_whole) if d <= band_fit[i]}
        assert len(px_gap) < 0.8 * len(px_whole)
    np.testing.assert_array_equal(gapped.n_plateau, whole.n_plateau)
    np.testing.assert_array_equal(gapped.hp, whole.hp)
    np.testing.assert_array_equal(gapped.bp, whole.bp)
    np.testing.assert_array_equal(gapped.vvp, whole.vvp)


def test_no_gap_in_small_windows():
    """Below 4 bands of radius the whole band is fitted even when a gap is asked for; at 4 bands the gap applies."""
    gray = np.zeros((80, 80))
    centre, theta, sigma = np.array([[40.2, 39.7]] * 2), np.array([[0.1, 1.7]] * 2), np.ones(2)
    radius = np.array([13.9, 14.0])  # the band is 3.5 px at sigma 1
    for backend in ("numpy", "numba"):
        whole = junction.select_junction_pixels(gray, centre, theta, sigma, radius, backend=backend)
        gapped = junction.select_junction_pixels(gray, centre, theta, sigma, radius, fit_sigmas=2.0, backend=backend)
        assert gapped.w[0].sum() == whole.w[0].sum()
        assert gapped.w[1].sum() < 0.8 * whole.w[1].sum()


def test_arctan_profiles_same_with_both_backends():
    from calib.refine.arctan import fit_arctan_profiles

    rng = np.random.default_rng(0)
    x = np.arange(1.0, 6.0)
    edge, width = rng.uniform(2.0, 4.0, 2000), rng.uniform(0.5, 2.0, 2000)
    y = 100.0 * np.arctan((x - edge[:, None]) / width[:, None]) + 120.0 + rng.normal(0.0, 2.0, (2000, 5))
    (pa, ra, oka), (pb, rb, okb) = (fit_arctan_profiles(y, backend=b) for b in ("numpy", "numba"))
    np.testing.assert_array_equal(okb, oka)
    assert oka.mean() > 0.95
    np.testing.assert_allclose(-pb[oka, 2] / pb[oka, 1], -pa[oka, 2] / pa[oka, 1], rtol=0, atol=1e-11)
    np.testing.assert_allclose(rb[oka], ra[oka], rtol=1e-9)


@pytest.mark.parametrize("name", ["frontal", "small"])
def test_fast_stop_keeps_the_corners(scenes, name, monkeypatch):
    """The last step taken unevaluated: the same corners, sigma_px within 2 % (all passes at STEP_TOL)."""
    scene, coarse = scenes[name]
    monkeypatch.setattr(corners_module, "REFIT_STEP_TOL", junction.STEP_TOL)
    results = {}
    for fast in (False, True):
        monkeypatch.setattr(junction, "FAST_STOP", fast)
        results[fast] = calib.refine_corners(scene.image, coarse, pattern_size=(9, 6))
    np.testing.assert_allclose(results[True].corners, results[False].corners, rtol=0, atol=1e-9)
    np.testing.assert_allclose(results[True].sigma_px, results[False].sigma_px, rtol=0.02)
    assert list(results[True].status) == list(results[False].status)


@pytest.mark.parametrize("name", ["frontal", "small"])
def test_looser_refit_stop_keeps_the_corners_and_their_sigma(scenes, name, monkeypatch):
    """Passes after the first stop at REFIT_STEP_TOL: corners within 5e-4 px, sigma_px within 1.5 % on average."""
    scene, coarse = scenes[name]
    results = {}
    for tol in (junction.STEP_TOL, corners_module.REFIT_STEP_TOL):
        monkeypatch.setattr(corners_module, "REFIT_STEP_TOL", tol)
        results[tol] = calib.refine_corners(scene.image, coarse, pattern_size=(9, 6))
    tight, loose = results[junction.STEP_TOL], results[corners_module.REFIT_STEP_TOL]
    assert list(loose.status) == list(tight.status)
    assert np.max(np.linalg.norm(loose.corners - tight.corners, axis=1)) < 5e-4
    assert np.mean(loose.sigma_px / tight.sigma_px) == pytest.approx(1.0, abs=0.015)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_integer_image_read_in_place_gives_the_float_result(scenes, backend, monkeypatch):
    """uint8 / uint16 images are read where they are (no float64 copy of the whole image): same corners."""
    from calib._image import gray_in_place

    scene, coarse = scenes["barrel"]
    assert scene.image.dtype == np.uint8
    assert gray_in_place(scene.image) is scene.image
    assert gray_in_place(scene.image.astype(np.float64)) is None
    monkeypatch.setattr(junction, "BACKEND", backend)
    results = [calib.refine_corners(image, coarse, pattern_size=(9, 6))
               for image in (scene.image, scene.image.astype(np.float64), scene.image.astype(np.uint16))]
    ok = results[1].status == "ok"
    assert ok.sum() == 54
    for other in (results[0], results[2]):
        assert list(other.status) == list(results[1].status)
        np.testing.assert_array_equal(other.corners, results[1].corners)
        np.testing.assert_array_equal(other.sigma_px, results[1].sigma_px)


def test_erf_and_gauss_are_erf_and_exp_to_rounding():
    """The model's polynomial erf (both backends) against scipy's erf and numpy's exp, |z| <= 8."""
    from scipy.special import erf

    z = np.linspace(-8.0, 8.0, 1_600_001)
    e, g = junction.erf_and_gauss(z)
    assert np.abs(e - erf(z)).max() <= 3.4e-16
    assert np.abs(g - np.exp(-z * z)).max() <= 3.8e-14  # the derivative of degree 6 on intervals of 1/64, at z = 0
    assert (e[z >= junction.ERF_FAR] == 1.0).all() and (g[np.abs(z) >= junction.ERF_FAR] == 0.0).all()
    e_neg, g_neg = junction.erf_and_gauss(-z)
    nonzero = z != 0.0  # erf(0) from the series about 1/128, for both signs of zero
    np.testing.assert_array_equal(e_neg[nonzero], -e[nonzero])  # odd
    np.testing.assert_array_equal(g_neg, g)  # even


def test_kernel_erf_is_the_reference_formula():
    from calib.refine.junction_kernel import _erf_gauss

    z = np.concatenate([np.random.default_rng(5).uniform(-7.0, 7.0, 3000), [-6.0, 6.0, -6.03, 6.07, 1e3, -0.0, 0.0]])
    got = np.array([_erf_gauss(zi) for zi in z])
    e, g = junction.erf_and_gauss(z)
    np.testing.assert_allclose(got[:, 0], e, rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(got[:, 1], g, rtol=0, atol=2.3e-16)


def test_a_looser_step_tolerance_stops_near_the_tight_fit(scenes):
    """``step_tol``: both backends agree to 1e-9 px with it, and the loose fit ends near the tight one."""
    rng, gray, seed, ref = _offset_seeds(scenes["barrel"])
    args = (gray, seed, ref.junction.theta + 0.02, np.full(54, 1.2), ref.radius)
    loose = [junction.fit_junctions(*args, n_passes=1, step_tol=0.02, backend=b) for b in ("numpy", "numba")]
    tight = junction.fit_junctions(*args, n_passes=1)
    np.testing.assert_allclose(loose[1].corners, loose[0].corners, rtol=0, atol=1e-9)
    assert loose[1].converged.all()
    gap = np.linalg.norm(loose[1].corners - tight.corners, axis=1)
    assert 0 < gap.max() < 2.5e-3  # 1.7e-3 px at most here, under the corners' own sigma (3.9e-3 px median)
    with pytest.raises(ValueError, match="step_tol"):
        junction.fit_junctions(*args, step_tol=0.0)


def test_corner_covariance_is_the_inverse_block_and_survives_singular_matrices():
    from calib.refine.junction_kernel import corner_covariance

    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 11, 11))
    h = a @ a.transpose(0, 2, 1) + 1e-3 * np.eye(11)
    want = np.linalg.inv(h)[:, 0:2, 0:2]
    np.testing.assert_allclose(corner_covariance(h), want, rtol=1e-10, atol=0)
    h[2] = 0.0  # a corner without pixels
    h[4, 7, :] = h[4, :, 7] = 0.0  # a parameter without information
    block = corner_covariance(h)
    assert not np.isfinite(block[2]).all() and not np.isfinite(block[4]).all()  # no exception
    # fit_junctions's covariance takes the pseudo-inverse's block there, as numpy's inv path does
    got = junction._corner_covariance(h, "numba")
    np.testing.assert_allclose(got[[0, 1, 3, 5]], want[[0, 1, 3, 5]], rtol=1e-10, atol=0)
    np.testing.assert_allclose(got[[2, 4]], np.linalg.pinv(h[[2, 4]])[:, 0:2, 0:2], rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(junction._corner_covariance(h, "numpy")[[2, 4]], got[[2, 4]], rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("with_linear", [False, True])
def test_select_pixels_on_awkward_geometry_same_as_numpy(with_linear):
    """Edges at 0, 45, 90 degrees and at random angles, centres on pixel centres, half pixels and near the
    border, a masked patch: the compiled selection keeps the reference's band pixels in its order of scan
    (the same set) and its plateau sums to 1e-12."""
    rng = np.random.default_rng(3)
    gray = rng.uniform(0, 255, (120, 150))
    gray[30:38, 40:52] = np.nan  # a masked patch (ChArUco marker)
    n = 40
    centre = np.column_stack([rng.uniform(5, 145, n), rng.uniform(5, 115, n)])
    centre[:8] = np.round(centre[:8])  # on a pixel centre
    centre[8:16] = np.round(centre[8:16]) + 0.5  # half way between
    centre[16:20] = [[2.0, 60.0], [147.5, 3.0], [44.0, 34.0], [75.0, 118.0]]  # by the border, in the mask
    theta = rng.uniform(0, np.pi, n)[:, None] + np.column_stack([np.zeros(n), rng.uniform(0.6, np.pi - 0.6, n)])
    theta[:6] = [[0.0, np.pi / 2], [np.pi / 4, 3 * np.pi / 4], [-np.pi / 4, np.pi / 4],
                 [np.pi / 4, 0.0], [np.arctan(0.5), np.pi / 2 + np.arctan(2.0)], [1.0, 2.5]]
    sigma = rng.uniform(0.3, 2.0, n)
    radius = rng.uniform(6.0, 30.0, n)
    kw: dict = dict(fit_sigmas=junction.FIT_BAND_SIGMAS)
    if with_linear:
        kw.update(linear=np.column_stack([np.full(n, 128.0), rng.normal(0, 5, (n, 2)), np.full(n, 60.0),
                                          rng.normal(0, 5, (n, 2))]), noise=np.full(n, 20.0))
    a, b = (junction.select_junction_pixels(gray, centre, theta, sigma, radius, backend=be, **kw)
            for be in ("numpy", "numba"))
    assert a.x.shape == b.x.shape
    for i in range(n):
        used_a, used_b = a.w[i] > 0, b.w[i] > 0
        assert sorted(zip(a.x[i][used_a], a.y[i][used_a])) == sorted(zip(b.x[i][used_b], b.y[i][used_b]))
        np.testing.assert_array_equal(np.isnan(b.v[i][used_b]), False)
    assert (b.w.sum(axis=1) > 0).sum() >= n - 1  # (the corner inside the mask may have none)
    np.testing.assert_array_equal(b.n_plateau, a.n_plateau)
    assert (b.n_plateau > 0).sum() >= 0.9 * n  # not vacuous: most corners have plateau pixels
    np.testing.assert_allclose(b.hp, a.hp, rtol=0, atol=1e-12 * np.abs(a.hp).max())
    np.testing.assert_allclose(b.bp, a.bp, rtol=0, atol=1e-12 * np.abs(a.bp).max())
    np.testing.assert_allclose(b.vvp, a.vvp, rtol=1e-12)


def _band_pixels(half=40):
    """Integer pixels of a 2*half+1 window, in rows, around a corner at (0.3, -0.2) with edges at 0.4 and 2.1 rad."""
    ys, xs = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
    return xs.ravel().copy(), ys.ravel().copy(), (0.3, -0.2, 0.4, 2.1)


def test_far_chunks_give_the_table_profiles_to_the_bit():
    """`_profiles` takes an edge wholly beyond |z| = 6 of a chunk as its constant: the same bits as the table loop."""
    from calib.refine import junction_kernel as jk

    x, y, (cx, cy, th1, th2) = _band_pixels()
    npix = len(x)
    kap0, kap1 = 2e-3, -1.5e-3
    c1, s1, c2, s2 = np.cos(th1), np.sin(th1), np.cos(th2), np.sin(th2)
    seen = np.zeros(3, int)  # chunks wholly far from the first edge, from the second, near both
    for sig in (0.4, 1.1, 2.7):
        inv = 1.0 / (np.sqrt(2.0) * sig)
        got, want = np.full((6, npix), np.nan), np.full((6, npix), np.nan)
        jk._profiles(x, y, npix, cx, cy, c1, s1, c2, s2, kap0, kap1, inv, sig, 0.0, True, got)
        jk._profiles_both(x, y, 0, npix, cx, cy, c1, s1, c2, s2, kap0, kap1, inv, sig, 0.0, True, want)
        np.testing.assert_array_equal(got, want)
        counts = [jk._count_far(x, y, k0, min(k0 + jk._CHUNK, npix), cx, cy, c1, s1, c2, s2, kap0, kap1, inv)
                  for k0 in range(0, npix, jk._CHUNK)]
        size = [min(jk._CHUNK, npix - k0) for k0 in range(0, npix, jk._CHUNK)]
        far1 = sum(n1 == m for (n1, _), m in zip(counts, size))
        far2 = sum(n2 == m for (_, n2), m in zip(counts, size))
        near = sum(n1 < m and n2 < m for (n1, n2), m in zip(counts, size))
        seen += (far1, far2, near)
    assert (seen > 10).all(), seen  # the test sees both kinds of far chunk, and chunks near both edges


def test_blocked_normal_sums_are_the_matrix_products():
    """`_normal_sums`: ``J J^T`` and ``J r`` to 1e-13 relative (rows 5..7 from `_constant_rows`, as in the fit)."""
    from calib.refine import junction_kernel as jk

    rng = np.random.default_rng(11)
    npix = 1003
    ux, uy, w = rng.uniform(-1, 1, npix), rng.uniform(-1, 1, npix), rng.uniform(0.5, 1.5, npix)
    jac = rng.normal(size=(11, npix))
    r = rng.normal(size=npix)
    h_const = np.empty((3, 3))
    jk._constant_rows(ux, uy, w, npix, jac, h_const)
    jac[9] = ux * jac[8]  # the contrast basis, so that the three copied duplicates are the sums
    jac[10] = uy * jac[8]
    h, g = np.full((11, 11), np.nan), np.full(11, np.nan)
    jk._normal_sums(jac, r, npix, h_const, h, g, 0)
    scale = np.sqrt(np.outer(np.diag(jac @ jac.T), np.diag(jac @ jac.T)))
    np.testing.assert_array_less(np.abs(h - jac @ jac.T) / scale, 1e-13)
    np.testing.assert_allclose(g, jac @ r, rtol=1e-12, atol=1e-12 * np.abs(jac).sum(axis=1).max())
    np.testing.assert_array_equal(h, h.T)
    h5, g5 = np.full((11, 11), np.nan), np.full(11, np.nan)
    jk._normal_sums(jac, r, npix, h_const, h5, g5, 5)  # the linear start's rows 5..10 only
    np.testing.assert_array_equal(h5[5:, 5:], h[5:, 5:])
    np.testing.assert_array_equal(g5[5:], g[5:])
    assert np.isnan(h5[:5, :5]).all()
