"""The compiled edge stage (steps 1-3, :mod:`calib.refine.edge_kernel`) against the numpy reference."""

from __future__ import annotations

import numpy as np
import pytest

from calib.refine.edge_method import IMPROVED, PAPER, refine_by_edges

SCENES = ("frontal", "barrel", "small", "lowcontrast", "sharp05", "wide")


@pytest.fixture(scope="module")
def scenes(scenarios_with_coarse_corners):
    return scenarios_with_coarse_corners(SCENES)


@pytest.mark.parametrize("name", SCENES)
@pytest.mark.parametrize("options", [IMPROVED, PAPER], ids=["improved", "paper"])
def test_edge_stage_same_with_both_backends(scenes, name, options):
    scene, coarse, radius = scenes[name]
    if options is IMPROVED:
        radius = np.minimum(radius, 10.0)  # as refine_corners seeds the junction fit
    ref = refine_by_edges(scene.image, coarse, radius, options, backend="numpy")
    fast = refine_by_edges(scene.image, coarse, radius, options, backend="numba")
    placed = np.isfinite(ref.corners).all(axis=1)
    assert placed.sum() >= 50
    np.testing.assert_array_equal(np.isfinite(fast.corners).all(axis=1), placed)
    np.testing.assert_allclose(fast.corners[placed], ref.corners[placed], rtol=0, atol=1e-9)
    # the same edge pixels, edge points and Fig. 4 forms
    for field in ("point_corner", "point_edge", "form", "n_points"):
        np.testing.assert_array_equal(getattr(fast, field), getattr(ref, field))
    np.testing.assert_allclose(fast.points, ref.points, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.theta_initial, ref.theta_initial, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(fast.blur, ref.blur)


def test_edge_stage_near_the_border_and_on_float_images(scenes):
    """Windows cut by the image border, and a float image: still the reference's result."""
    scene, coarse, radius = scenes["frontal"]
    image = scene.image.astype(np.float64)[:, : int(coarse[:, 0].max()) + 3]  # right column 3 px from the border
    radius = np.minimum(radius, 10.0)
    ref = refine_by_edges(image, coarse, radius, IMPROVED, backend="numpy")
    fast = refine_by_edges(image, coarse, radius, IMPROVED, backend="numba")
    placed = np.isfinite(ref.corners).all(axis=1)
    assert placed.sum() >= 45
    np.testing.assert_array_equal(np.isfinite(fast.corners).all(axis=1), placed)
    np.testing.assert_allclose(fast.corners[placed], ref.corners[placed], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.point_corner, ref.point_corner)


def test_edge_backend_is_checked(scenes):
    scene, coarse, radius = scenes["frontal"]
    with pytest.raises(ValueError, match="backend"):
        refine_by_edges(scene.image, coarse, radius, IMPROVED, backend="cuda")


@pytest.mark.parametrize("robust", [True, False])
def test_line_fits_same_with_both_backends(robust):
    """Robust TLS lines (step 5): noisy points with outliers, groups of 0, 1 and many points."""
    from calib.refine.lines import fit_lines_tls

    rng = np.random.default_rng(5)
    n_groups = 40
    sizes = rng.integers(0, 30, n_groups)
    sizes[:2] = (0, 1)
    group = np.repeat(np.arange(n_groups), sizes)
    theta = rng.uniform(0, np.pi, n_groups)[group]
    t = rng.uniform(-10, 10, len(group))
    points = np.stack([100 + t * np.cos(theta), 50 + t * np.sin(theta)], axis=1) + rng.normal(0, 0.05, (len(group), 2))
    points[rng.random(len(group)) < 0.1] += rng.normal(0, 2.0, 2)  # outliers
    order = rng.permutation(len(group))  # groups interleaved, as the edge stage's are not
    points, group = points[order], group[order]
    prior = rng.uniform(0.5, 2.0, len(group))
    ref, fast = (fit_lines_tls(points, group, n_groups, weights=prior, robust=robust, backend=b)
                 for b in ("numpy", "numba"))
    np.testing.assert_array_equal(fast.count, ref.count)
    np.testing.assert_array_equal(fast.valid, ref.valid)
    assert ref.valid.sum() >= 30 and not ref.valid[:2].any()
    np.testing.assert_allclose(fast.normal[ref.valid], ref.normal[ref.valid], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.rho[ref.valid], ref.rho[ref.valid], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.weight, ref.weight, rtol=0, atol=1e-12)
    if robust:
        assert (ref.weight == 0).sum() >= 10  # the outliers were rejected


def test_blur_percentiles_from_the_used_pixels_alone():
    """The blur's percentiles over the used pixels plus the fill values equal numpy's over the whole window."""
    from calib.refine.quickselect import kth_smallest, kth_smallest_with_fill

    rng = np.random.default_rng(11)
    for trial in range(400):
        n = int(rng.integers(1, 80))
        used = rng.integers(0, 6, n).astype(np.float64) if trial % 2 else rng.normal(size=n)  # ties, then none
        fill = float(rng.integers(0, 6)) if trial % 2 else float(rng.normal())
        n_fill = int(rng.integers(0, 60))
        full = np.concatenate([used, np.full(n_fill, fill)])
        for k in (0, int(rng.integers(0, len(full))), len(full) - 1):
            assert kth_smallest_with_fill(used.copy(), n, n_fill, fill, k) == np.partition(full, k)[k]
        k = int(rng.integers(0, n))
        assert kth_smallest(used.copy(), n, k) == np.partition(used, k)[k]


def test_angle_modulo_pi_is_pythons_bit_for_bit():
    """The histogram's ``atan2 % pi`` without fmod: the same doubles, signed zeros and +-pi included."""
    import math

    from calib.refine.edge_kernel import _mod_pi

    rng = np.random.default_rng(12)
    g = rng.normal(size=(20000, 2))
    angles = [math.atan2(y, x) for x, y in g] + [math.pi, -math.pi, 0.0, -0.0, 5e-324, -5e-324,
                                                 math.nextafter(math.pi, 0.0), math.nextafter(-math.pi, 0.0)]
    for a in angles:
        assert np.float64(_mod_pi(a)).tobytes() == np.float64(a % math.pi).tobytes(), a


def test_blur_on_integer_images_by_counting_is_the_selections():
    """uint8 windows: the grey percentiles by a histogram of the levels and the peak gradient from the
    squared gradients give the same angles, blur and windows as the selections over all used pixels."""
    from calib.refine.edge_kernel import edge_windows

    rng = np.random.default_rng(13)
    image = np.clip(rng.normal(128, 60, (120, 160)), 0, 255).astype(np.uint8)
    image[:40, :50] = 77  # flat: every gradient 0 (no square above 0 to select by)
    image[40:80, 60:100] = np.where(np.add.outer(np.arange(40), np.arange(40)) % 7 < 3, 10, 250)  # ties of squares
    image[80:, :] = np.round(np.linspace(0, 255, 160))[None, :]  # one gradient everywhere: all tied
    centres = np.array([[20.0, 20.0], [80.2, 60.4], [130.0, 100.0], [3.0, 117.0], [159.0, 0.0], [70.0, 30.0],
                        [40.5, 40.5]])
    radius = np.array([10.0, 10.0, 10.0, 10.0, 6.0, 3.0, 10.0])
    half = 12
    counted = edge_windows(image, centres, radius, half, 20.0, 256)
    selected = edge_windows(image, centres, radius, half, 20.0, 0)
    for a, b in zip(counted, selected):
        np.testing.assert_array_equal(a, b)
    assert len(np.unique(counted[6])) >= 4  # the blur differs between the windows: the test sees it


def test_edge_map_indices_are_numpys_nonzero(scenes):
    """The edge pixels' indices from the maps kernel: np.nonzero(maps) in its order, corners counted from `first`."""
    from calib.refine.edge_kernel import edge_maps, edge_windows

    scene, coarse, radius = scenes["barrel"]
    radius = np.minimum(radius, 10.0)
    _, gx, gy, inside, _, theta, _ = edge_windows(scene.image, coarse, radius, 12, 20.0, 256)
    maps, *index = edge_maps(gx, gy, inside, theta, radius, 2.5, 2.0, 0.25, 7)
    expected = np.nonzero(maps)
    assert len(expected[0]) > 20 * len(coarse)
    np.testing.assert_array_equal(index[0], expected[0] + 7)
    for got, want in zip(index[1:], expected[1:]):
        np.testing.assert_array_equal(got, want)
