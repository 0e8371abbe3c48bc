"""calib.crlb with the junction fit's illumination gradients as unknowns (``gradient_prior``)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.special import erf

from calib.crlb import corner_crlb, junction_fisher

# A small window, so that the gradients trade visibly against the corner position.
CORNER = np.array([10.3, 9.6])
THETA = (0.3, 1.9)
KW = dict(low=40.0, high=200.0, blur_sigma=1.0, noise_sigma=2.0, radius=8.0, quantization_step=0.0)


def bound(**extra):
    return corner_crlb(CORNER, *THETA, **KW, **extra)


def test_prior_limits_and_order():
    known = bound()
    tight = bound(gradient_prior=1e-8)
    assert tight == pytest.approx(known, rel=1e-6)  # a prior this tight: the gradients are known
    values = [bound(gradient_prior=g) for g in (1e-4, 1e-3, 1e-2, np.inf)]
    assert known < values[0] < values[1] < values[2] <= values[3]  # less prior, more charged to the position
    assert values[2] == pytest.approx(values[3], rel=3e-3)  # 1 % of the grey level a pixel: about free already
    assert values[3] / known > 1.1  # the gradients cost this window more than 10 % of its bound


def test_information_has_the_prior_on_the_gradient_diagonal():
    free = junction_fisher(CORNER, *THETA, **KW, gradient_prior=np.inf)[0]
    prior = junction_fisher(CORNER, *THETA, **KW, gradient_prior=1e-3)[0]
    assert free.shape == (10, 10)
    radius, level, half_contrast = 8.0, 120.0 + 80.0, 80.0  # |m| + |a|/2 for B, |a|/2 for D
    expected = np.zeros((10, 10))
    expected[[6, 7], [6, 7]] = 1.0 / (1e-3 * radius * level) ** 2
    expected[[8, 9], [8, 9]] = 1.0 / (1e-3 * radius * half_contrast) ** 2
    np.testing.assert_allclose(prior - free, expected, rtol=1e-12, atol=1e-12)
    six = junction_fisher(CORNER, *THETA, **KW)[0]
    np.testing.assert_allclose(free[:6, :6], six, rtol=1e-12)  # the first six rows are today's matrix


def test_maximum_likelihood_fit_attains_the_free_gradient_bound():
    """Monte Carlo: the least-squares fit of all 10 parameters scatters by the free-gradient bound."""
    half = 9
    g = np.arange(-half, half + 1, dtype=float)
    qy, qx = (a.ravel() for a in np.meshgrid(np.rint(CORNER[1]) + g, np.rint(CORNER[0]) + g, indexing="ij"))
    keep = np.hypot(qx - CORNER[0], qy - CORNER[1]) <= KW["radius"]
    qx, qy = qx[keep], qy[keep]
    s_e = np.sqrt(KW["blur_sigma"] ** 2 + 1.0 / 12.0)

    def model(p):
        cx, cy, t1, t2, m, a, bx, by, dx, dy = p
        e1 = erf((-np.sin(t1) * (qx - cx) + np.cos(t1) * (qy - cy)) / (np.sqrt(2) * s_e))
        e2 = erf((-np.sin(t2) * (qx - cx) + np.cos(t2) * (qy - cy)) / (np.sqrt(2) * s_e))
        ux, uy = (qx - cx) / KW["radius"], (qy - cy) / KW["radius"]
        return m + bx * ux + by * uy + (0.5 * a + dx * ux + dy * uy) * e1 * e2

    truth = np.array([*CORNER, *THETA, 120.0, 160.0, 0.0, 0.0, 0.0, 0.0])
    clean = model(truth)
    rng = np.random.default_rng(7)
    errors = []
    for _ in range(400):
        image = clean + rng.normal(0.0, KW["noise_sigma"], clean.shape)
        fit = least_squares(lambda p, image=image: model(p) - image, truth, x_scale="jac")
        errors.append(fit.x[:2] - CORNER)
    rms = np.sqrt(np.mean(np.sum(np.square(errors), axis=1)))
    free, known = bound(gradient_prior=np.inf), bound()
    assert rms == pytest.approx(free, rel=0.08), (rms, free, known)  # 400 draws: about 3.5 % of scatter
    assert abs(rms / known - 1.0) > 0.1  # and the bound without the gradients is not what the fit attains


@pytest.mark.parametrize("value", [0.0, -1e-3, np.nan, [1e-3, 1e-3]])
def test_gradient_prior_is_checked(value):
    with pytest.raises(ValueError, match="gradient_prior must be > 0"):
        bound(gradient_prior=value)
