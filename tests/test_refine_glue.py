"""The numpy glue around the refiner's kernels: the shortcuts it takes give what the long way gave."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

import calib
from calib.refine import junction
from calib.refine.grid import neighbour_distances, vector_lengths
from calib.synth import make_scenario


@pytest.fixture(scope="module")
def barrel():
    scene = make_scenario("barrel")
    found, coarse = cv2.findChessboardCorners(scene.image, (9, 6))
    assert found
    result = calib.refine_corners(scene.image, coarse.reshape(-1, 2).astype(np.float64), pattern_size=(9, 6))
    return scene, result


def test_vector_lengths_are_numpys_norms_to_the_bit():
    rng = np.random.default_rng(0)
    d = rng.normal(0.0, 50.0, (500, 2)) * 10.0 ** rng.integers(-8, 8, (500, 1))
    np.testing.assert_array_equal(vector_lengths(d), np.linalg.norm(d, axis=1))
    grid = rng.uniform(0, 1000, (6, 9, 2))
    along_rows, along_cols = neighbour_distances(grid)
    np.testing.assert_array_equal(along_rows, np.linalg.norm(np.diff(grid, axis=1), axis=2))
    np.testing.assert_array_equal(along_cols, np.linalg.norm(np.diff(grid, axis=0), axis=2))


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("gap", [False, True])
def test_the_selections_band_count_is_the_count_of_used_slots(barrel, backend, gap):
    scene, result = barrel
    j = result.junction
    kw = {"fit_sigmas": junction.FIT_BAND_SIGMAS} if gap else {}
    s = junction.select_junction_pixels(scene.image, j.corners, j.theta, j.sigma_blur, result.radius,
                                        linear=j.params[:, 5:], noise=j.residual_rms, backend=backend, **kw)
    counted = np.count_nonzero(s.w, axis=1)
    assert s.n_band is not None and s.n_band.dtype == np.int64
    np.testing.assert_array_equal(s.n_band, counted)
    assert counted.min() > 100  # a real band: hundreds of pixels per corner
    # the used slots lead each row
    assert all((s.w[i, : counted[i]] == 1.0).all() and (s.w[i, counted[i]:] == 0.0).all() for i in range(len(s.w)))
    # a hand-made sample set without the count counts its weights
    bare = junction._Samples(s.x, s.y, s.v, s.w, s.ux, s.uy, s.hp, s.bp, s.vvp, s.n_plateau)
    np.testing.assert_array_equal(bare.band_count(), counted)


def test_a_fit_without_covariance_is_the_same_fit_with_a_nan_covariance(barrel):
    scene, result = barrel
    j = result.junction
    args = (scene.image, j.corners + 0.2, j.theta, j.sigma_blur, result.radius)
    full = junction.fit_junctions(*args, n_passes=1)
    bare = junction.fit_junctions(*args, n_passes=1, covariance=False)
    assert np.isnan(bare.covariance).all() and bare.covariance.shape == (54, 2, 2)
    assert np.isfinite(full.covariance).all() and (full.covariance[:, 0, 0] > 0).all()
    for name in ("corners", "theta", "sigma_blur", "contrast", "residual_rms", "n_pixels", "converged", "params"):
        np.testing.assert_array_equal(getattr(bare, name), getattr(full, name))


def test_the_runnable_count_survives_a_descriptor_closed_under_it(monkeypatch):
    from calib.refine import chunks

    if chunks._runnable_now() is None:
        pytest.skip("no /proc/loadavg (not Linux)")
    fd = os.open(os.devnull, os.O_RDONLY)
    os.close(fd)
    monkeypatch.setattr(chunks, "_runnable_fd", fd)  # closed: the read fails
    assert chunks._runnable_now() is None
    assert chunks._runnable_fd == -1  # forgotten, not closed (it may be another file's by now)
    running = chunks._runnable_now()  # opened each time from then on
    assert running is not None and running >= 1
