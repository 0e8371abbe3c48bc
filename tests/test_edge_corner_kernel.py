"""Steps 5-6 of the edge stage compiled (:mod:`calib.refine.edge_corner_kernel`) against the numpy reference."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.refine.edge_method import (
    IMPROVED,
    PAPER,
    EdgeOptions,
    _steps_1_to_4,
    _steps_5_and_6,
    _steps_5_and_6_compiled,
)

SCENES = ("frontal", "barrel", "small", "lowcontrast")
PLAIN = dataclasses.replace(IMPROVED, robust=False, weight_by_fit=False, min_distance=1.5)


@pytest.fixture(scope="module")
def scenes(scenarios_with_coarse_corners):
    return {name: (scene.image, coarse, radius)
            for name, (scene, coarse, radius) in scenarios_with_coarse_corners(SCENES).items()}


def _inputs(scenes, name, options):
    image, coarse, radius = scenes[name]
    if options is not PAPER:
        radius = np.minimum(radius, 10.0)  # as refine_corners seeds the junction fit
    return coarse, _steps_1_to_4(image, coarse, radius, options, "numba")


def _assert_same(fast, ref):
    """Every field equal to the last bit (NaN where the reference has NaN), the same dtype kind."""
    for field in dataclasses.fields(ref):
        a, b = getattr(fast, field.name), getattr(ref, field.name)
        assert a.shape == b.shape and a.dtype.kind == b.dtype.kind, field.name
        np.testing.assert_array_equal(a, b, err_msg=field.name, strict=False)


@pytest.mark.parametrize("name", SCENES)
@pytest.mark.parametrize("options", [IMPROVED, PAPER, PLAIN], ids=["improved", "paper", "plain"])
def test_compiled_steps_5_and_6_are_the_references(scenes, name, options: EdgeOptions):
    coarse, steps = _inputs(scenes, name, options)
    ref = _steps_5_and_6(coarse, options, *steps, backend="numba")
    fast = _steps_5_and_6_compiled(coarse, options, *steps)
    assert np.isfinite(ref.corners).all(axis=1).sum() >= 45
    assert len(ref.points) > 8 * len(coarse)
    _assert_same(fast, ref)
    # and the all-numpy reference, line fits included, to 1e-9 px
    slow = _steps_5_and_6(coarse, options, *steps, backend="numpy")
    np.testing.assert_allclose(fast.corners, slow.corners, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.point_weight, slow.point_weight, rtol=1e-9, atol=1e-12)


def test_compiled_steps_5_and_6_on_degenerate_corners(scenes):
    """Corners without points, with one point on an arm, NaN fits, offsets beyond a pixel: still the reference's."""
    coarse, steps = _inputs(scenes, "frontal", IMPROVED)
    theta0, blur, min_distance_px, n_samples, c, e, xy, normals, params, rms, good = steps
    params, rms, good = params.copy(), rms.copy(), good.copy()
    good[c == 0] = False  # corner 0: no points at all
    arm_1 = np.flatnonzero((c == 1) & (e == 0))
    good[arm_1[1:]] = False  # corner 1: one point on edge 0
    params[np.flatnonzero(c == 2)[::3]] = np.nan  # corner 2: every third fit NaN (and still "good")
    rms[np.flatnonzero(c == 3)[::2]] = np.nan
    params[np.flatnonzero(c == 4), 2] *= 1.5  # corner 4: edges moved off their pixels
    good[(c == 5) & (e == 1)] = False  # corner 5: no second edge
    args = (theta0, blur, min_distance_px, n_samples, c, e, xy, normals, params, rms, good)
    ref = _steps_5_and_6(coarse, IMPROVED, *args, backend="numba")
    fast = _steps_5_and_6_compiled(coarse, IMPROVED, *args)
    assert np.isnan(ref.corners[[0, 1, 5]]).all() and (ref.form[[0, 1, 5]] == 0).all()
    assert np.isfinite(ref.corners[6:]).all()
    _assert_same(fast, ref)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("options", [IMPROVED, PAPER], ids=["improved", "paper"])
def test_chunked_edge_stage_is_the_staged_one(scenes, monkeypatch, options: EdgeOptions, threads):
    """`refine_by_edges` runs steps 1-6 per chunk of corners (``_edges_by_chunks``): the staged kernels' results
    to the bit, in one chunk and in four (two threads), on a frontal and a barrel-distorted board."""
    from calib.refine import chunks
    from calib.refine.edge_method import refine_by_edges

    monkeypatch.setattr(chunks, "thread_count", lambda: threads)
    for name in ("frontal", "barrel"):
        coarse, steps = _inputs(scenes, name, options)
        image, _, radius = scenes[name]
        if options is not PAPER:
            radius = np.minimum(radius, 10.0)
        staged = _steps_5_and_6_compiled(coarse, options, *steps)
        assert np.isfinite(staged.corners).all(axis=1).sum() >= 45  # not vacuous
        _assert_same(refine_by_edges(image, coarse, radius, options, backend="numba"), staged)


@pytest.mark.parametrize("threads", [(2, 1), (1, 2)], ids=["windows-4-chunks-edges-1", "windows-1-chunk-edges-4"])
def test_chunked_edge_stage_with_other_bounds_than_its_windows(scenes, monkeypatch, threads):
    """The edge stage's chunks read their windows' arrays as the windows' chunks left them
    (``_CompiledWindows.pixels``); when the thread count changed between the two calls, so that the
    bounds differ, the windows are gathered first: the staged kernels' results to the bit either way."""
    from calib.refine import chunks
    from calib.refine.edge_method import _window_half, _windows_compiled, refine_by_edges

    coarse, steps = _inputs(scenes, "barrel", IMPROVED)
    image, _, radius = scenes["barrel"]
    radius = np.minimum(radius, 10.0)
    staged = _steps_5_and_6_compiled(coarse, IMPROVED, *steps)
    counts = iter(threads)  # the windows' call, then the edge stage's
    monkeypatch.setattr(chunks, "thread_count", lambda: next(counts))
    _assert_same(refine_by_edges(image, coarse, radius, IMPROVED, backend="numba"), staged)
    # and the windows' arrays of any bounds, from four chunks, are the one-chunk arrays' slices
    monkeypatch.setattr(chunks, "thread_count", lambda: 2)
    four = _windows_compiled(image, coarse, radius, _window_half(radius), IMPROVED)
    monkeypatch.setattr(chunks, "thread_count", lambda: 1)
    one = _windows_compiled(image, coarse, radius, _window_half(radius), IMPROVED)
    assert len(four.chunks) == 4 and len(one.chunks) == 1
    for lo, hi in [(0, len(coarse)), (3, 17), (14, 27)]:
        for a, b in zip(four.pixels(lo, hi), one.pixels(0, len(coarse))):
            np.testing.assert_array_equal(a, b[lo:hi])
