"""The compiled arctan fit's start values (step 4, :mod:`calib.refine.arctan_kernel`) and the blur start."""

from __future__ import annotations

import numpy as np

from calib.refine.arctan import _initial_guess, blur_start, fit_arctan_profiles


def _profiles(rng, m=3000, n=7, blur=1.2):
    x = np.arange(1.0, n + 1.0)
    edge = rng.uniform(3.0, n - 2.0, m)
    y = 80.0 * np.tanh((x - edge[:, None]) / (1.3 * blur)) + 120.0 + rng.normal(0.0, 1.5, (m, n))
    return x, y, edge


def test_compiled_start_is_numpys_bit_for_bit():
    """Ties of the steepest step (the first wins), NaN values (the first NaN step wins), any length."""
    from calib.refine.arctan_kernel import initial_guess

    rng = np.random.default_rng(3)
    for n in (4, 5, 7, 11):
        x = np.arange(1.0, n + 1.0)
        y = rng.integers(0, 4, (500, n)).astype(np.float64)  # many ties
        y[rng.random(y.shape) < 0.03] = np.nan
        np.testing.assert_array_equal(initial_guess(x, y), _initial_guess(y, x))
        y = rng.normal(100.0, 30.0, (500, n))
        np.testing.assert_array_equal(initial_guess(x + 0.25, y), _initial_guess(y, x + 0.25))


def test_blur_start_fits_the_same_edges_in_fewer_iterations():
    """From the blur's slope and the steps' centroid: the same edges (to the tolerance) in fewer iterations."""
    rng = np.random.default_rng(4)
    blur = 1.2
    x, y, _ = _profiles(rng, blur=blur)
    start = blur_start(y, np.full(len(y), blur))
    np.testing.assert_allclose(start[:, 1], np.sqrt(np.pi / 2) / blur)
    paper, _, ok_p = fit_arctan_profiles(y, edge_tol=1e-6)
    ours, _, ok_b = fit_arctan_profiles(y, edge_tol=1e-6, start=start)
    ok = ok_p & ok_b
    assert ok.mean() > 0.99
    diff = np.abs(ours[ok, 2] / ours[ok, 1] - paper[ok, 2] / paper[ok, 1])
    assert np.percentile(diff, 99) < 1e-5 and diff.max() < 1e-3  # a few stop on the damping, not the step
    # fewer iterations: within 5 the blur start has converged on 99.9 % of the profiles, the paper's on 7.9 %
    _, _, ok5_p = fit_arctan_profiles(y, max_iter=5)
    _, _, ok5_b = fit_arctan_profiles(y, max_iter=5, start=start)
    assert ok5_b.mean() > 0.99 and ok5_p.mean() < 0.2


def test_compiled_blur_start_is_numpys():
    """The compiled blur start: numpy's values to rounding (its sums run in sample order), NaN profiles alike."""
    rng = np.random.default_rng(5)
    for n in (5, 7, 11):
        _, y, _ = _profiles(rng, m=400, n=n)
        y[:3] = 50.0  # flat: no step, the edge at the middle
        y[3, 1] = np.nan
        blur = rng.uniform(0.5, 3.0, len(y))
        ref = blur_start(y, blur, backend="numpy")
        fast = blur_start(y, blur, backend="numba")
        np.testing.assert_allclose(fast, ref, rtol=1e-13, atol=1e-12)
        np.testing.assert_array_equal(np.isnan(fast), np.isnan(ref))
        np.testing.assert_array_equal(fast[:3, 2], -fast[:3, 1] * 0.5 * (1.0 + n))


def test_usable_fits_are_numpys_test():
    """Converged, finite and a2 != 0, as ``converged & isfinite(params).all(axis=1) & (params[:, 1] != 0)``."""
    from calib.refine.arctan_kernel import usable

    rng = np.random.default_rng(21)
    params = rng.normal(size=(400, 4))
    params[rng.random((400, 4)) < 0.05] = np.nan
    params[rng.random((400, 4)) < 0.03] = np.inf
    params[rng.random(400) < 0.05, 1] = 0.0
    converged = rng.random(400) < 0.8
    expected = converged & np.isfinite(params).all(axis=1) & (params[:, 1] != 0)
    assert 200 < expected.sum() < 350
    np.testing.assert_array_equal(usable(params, converged), expected)
