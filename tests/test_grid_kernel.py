"""The compiled grid-line fits (calib.refine.grid_kernel) against their numpy references."""

from __future__ import annotations

import numpy as np
import pytest

from calib.refine.curvature import curvature_per_edge, grid_line_curvature
from calib.refine.grid_check import grid_disagreement, grid_predictions


def _distorted_grid(rng, cols, rows, *, k1=3e-7, noise=0.3):
    """A 30-px grid with barrel distortion and noise, (N, 2) pixels in OpenCV's grid order."""
    x, y = np.meshgrid(np.arange(cols) * 30.0, np.arange(rows) * 30.0)
    g = np.stack([x, y], -1).reshape(-1, 2) + rng.normal(0.0, noise, (cols * rows, 2))
    centred = g - g.mean(axis=0)
    return centred * (1.0 - k1 * (centred**2).sum(axis=1, keepdims=True)) + 400.0


@pytest.mark.parametrize("partial_board", [False, True])
def test_curvature_kernel_matches_numpy(partial_board):
    rng = np.random.default_rng(7)
    worst_kappa = worst_normal = 0.0
    for _ in range(150):
        cols, rows = (int(v) for v in rng.integers(3, 12, 2))
        corners = _distorted_grid(rng, cols, rows, k1=rng.uniform(0.0, 1e-6))
        valid = rng.random(cols * rows) > rng.uniform(0.0, 0.5)  # some lines short, some with no valid corner
        k1, n1 = grid_line_curvature(corners, (cols, rows), valid, partial_board=partial_board, backend="numba")
        k0, n0 = grid_line_curvature(corners, (cols, rows), valid, partial_board=partial_board, backend="numpy")
        np.testing.assert_array_equal(np.isnan(n1), np.isnan(n0))
        np.testing.assert_array_equal(k1 == 0.0, k0 == 0.0)
        worst_kappa = max(worst_kappa, float(np.max(np.abs(k1 - k0)) / max(float(np.max(np.abs(k0))), 1e-12)))
        worst_normal = max(worst_normal, float(np.nanmax(np.abs(n1 - n0), initial=0.0)))
    assert worst_kappa < 1e-9  # relative to the grid's largest curvature
    assert worst_normal < 1e-11


def test_predictions_kernel_matches_numpy():
    rng = np.random.default_rng(8)
    worst_p = worst_t = 0.0
    for _ in range(150):
        cols, rows = (int(v) for v in rng.integers(2, 14, 2))
        corners = _distorted_grid(rng, cols, rows, k1=rng.uniform(0.0, 1e-6))
        valid = rng.random(cols * rows) > rng.uniform(0.0, 0.6)
        p1, t1 = grid_predictions(corners, (cols, rows), valid, backend="numba")
        p0, t0 = grid_predictions(corners, (cols, rows), valid, backend="numpy")
        np.testing.assert_array_equal(np.isnan(p1), np.isnan(p0))
        np.testing.assert_array_equal(np.isnan(t1), np.isnan(t0))
        worst_p = max(worst_p, float(np.nanmax(np.abs(p1 - p0), initial=0.0)))
        worst_t = max(worst_t, float(np.nanmax(np.abs(t1 - t0), initial=0.0)))
    assert worst_p < 1e-9  # pixels, on coordinates of about 400 px
    assert worst_t < 1e-10


def test_disagreement_kernel_matches_numpy():
    rng = np.random.default_rng(10)
    for _ in range(100):
        cols, rows = (int(v) for v in rng.integers(2, 12, 2))
        n = cols * rows
        corners = _distorted_grid(rng, cols, rows, k1=rng.uniform(0.0, 1e-6))
        spoiled = rng.random(n) < 0.1
        corners[spoiled] += rng.normal(0.0, 4.0, (int(spoiled.sum()), 2))
        valid = rng.random(n) > rng.uniform(0.0, 0.5)
        square = np.where(rng.random(n) < 0.1, np.nan, rng.uniform(5.0, 40.0, n))  # NaN: no finite step
        for tol in (0.05, 0.15):
            d1, p1, bad1 = grid_disagreement(corners, (cols, rows), valid, square, tol_square=tol, backend="numba")
            d0, p0, bad0 = grid_disagreement(corners, (cols, rows), valid, square, tol_square=tol, backend="numpy")
            np.testing.assert_array_equal(bad1, bad0)
            np.testing.assert_array_equal(np.isnan(d1), np.isnan(d0))
            np.testing.assert_array_equal(np.isnan(p1), np.isnan(p0))
            np.testing.assert_allclose(d1, d0, rtol=0, atol=1e-9)  # pixels
            np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-9)


def test_disagreement_backends_agree_on_a_spoiled_grid():
    rng = np.random.default_rng(9)
    corners = _distorted_grid(rng, 9, 6, noise=0.05)
    corners[20] += (4.0, -3.0)  # a corner pixels off its lines
    valid = np.ones(54, dtype=bool)
    square = np.full(54, 30.0)
    d1, p1, bad1 = grid_disagreement(corners, (9, 6), valid, square, backend="numba")
    d0, p0, bad0 = grid_disagreement(corners, (9, 6), valid, square, backend="numpy")
    np.testing.assert_array_equal(bad1, bad0)
    assert bad1[20]
    np.testing.assert_allclose(d1, d0, rtol=0, atol=1e-9)  # pixels
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-9)


def test_edge_curvature_kernel_matches_numpy():
    rng = np.random.default_rng(11)
    corners = _distorted_grid(rng, 9, 6, k1=8e-7)
    valid = rng.random(54) > 0.15
    kappa, normal = grid_line_curvature(corners, (9, 6), valid, backend="numpy")
    normal[3] = np.nan  # a corner without lines
    theta = np.stack([rng.normal(0.0, 0.2, 54), rng.normal(0.5 * np.pi, 0.2, 54)], axis=1)
    theta[5, 0] = np.nan  # a failed fit's angle
    theta[7] = rng.uniform(-np.pi, np.pi, 2)  # edges in any direction: either line, either sign
    k1 = curvature_per_edge(kappa, normal, theta, backend="numba")
    k0 = curvature_per_edge(kappa, normal, theta, backend="numpy")
    np.testing.assert_array_equal(k1, k0)  # a choice and a sign: the same numbers
    assert np.isnan(k1[5, 0]) and np.isfinite(k1[5, 1])
    np.testing.assert_array_equal(k1[3], 0.0)


def test_square_size_kernel_is_numpys_to_the_bit():
    """`local_square_size` (the kernel ``square_sizes``) against its numpy reference: random and distorted
    grids, one-row and one-column boards, ties, NaN and infinite corners (a distance is used only if finite)."""
    import warnings

    from calib.refine.relocate import _local_square_size_numpy, local_square_size

    rng = np.random.default_rng(3)
    n_nan = 0
    for trial in range(600):
        cols, rows = (int(v) for v in rng.integers(1, 12, 2))
        if cols * rows < 2:
            continue
        corners = _distorted_grid(rng, cols, rows) if trial % 2 else rng.normal(0.0, 50.0, (cols * rows, 2))
        if trial % 5 == 1:
            corners = np.round(corners / 20.0) * 20.0  # equal distances
        if trial % 3 == 0:
            corners[rng.random(cols * rows) < 0.4] = np.nan
        if trial % 7 == 0:
            corners[rng.random(cols * rows) < 0.3] = np.inf
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # inf - inf in the reference
            ref = _local_square_size_numpy(corners, (cols, rows))
        fast = local_square_size(corners, (cols, rows))
        np.testing.assert_array_equal(fast, ref)
        n_nan += int(np.isnan(ref).sum())
    assert n_nan > 100  # corners without a finite neighbour distance were among them
    # a 3x2 grid by hand: the corner (1, 0) has neighbours at 10 (left), 30 (right) and 20 (below)
    grid = np.array([[0, 0], [10, 0], [40, 0], [0, 20], [10, 20], [40, 20]], dtype=float)
    np.testing.assert_array_equal(local_square_size(grid, (3, 2)), [15.0, 20.0, 25.0, 15.0, 20.0, 25.0])
