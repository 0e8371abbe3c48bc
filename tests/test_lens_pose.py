"""Lens.fit_pose recovers a known pose through each model's own projection."""

import numpy as np
import pytest

from calib.calibrate.lens import Lens

K = np.array([[600.0, 0.0, 330.0], [0.0, 605.0, 245.0], [0.0, 0.0, 1.0]])


def _board():
    xs, ys = np.meshgrid(np.arange(9) * 25.0, np.arange(6) * 25.0)
    return np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)


@pytest.mark.parametrize(
    "model, dist",
    [
        ("pinhole", np.array([-0.2, 0.05, 0.001, -0.0005, 0.0])),
        ("fisheye", np.array([0.05, -0.02, 0.003, -0.001])),
    ],
)
def test_fit_pose_recovers_the_pose(model, dist):
    lens = Lens(model=model, image_size=(640, 480), K=K, dist=dist)
    obj = _board()
    rvec = np.array([0.2, -0.3, 0.1])
    tvec = np.array([-100.0, -60.0, 500.0])
    q = lens.project_board(obj, rvec, tvec)
    q[3] = np.nan  # a corner not found is skipped
    fit = lens.fit_pose(obj, q)
    assert fit is not None
    np.testing.assert_allclose(fit[0], rvec, atol=1e-8)
    np.testing.assert_allclose(fit[1], tvec, atol=1e-5)
