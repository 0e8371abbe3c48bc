"""Compiled (numba) pass of the junction fit for one chunk of corners, in one call.

:func:`calib.refine.junction._pass_compiled` runs each chunk of corners in
one thread: the pixel selection (:func:`calib.refine.junction_select_kernel.select_pixels`),
then the Levenberg-Marquardt fit (:func:`calib.refine.junction_kernel.lm_fit`),
then, in the last pass, the corner block of the covariance
(:func:`calib.refine.junction_kernel.corner_covariance`).  Called from
Python one after the other, each kernel released and took back the GIL,
and with two threads a chunk could wait for the other thread's GIL between
them; here they run in one compiled call with the same arguments, so the
results are the same to the last bit (``tests/test_junction_passes.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from calib.refine.junction_kernel import corner_covariance, lm_fit
from calib.refine.junction_select_kernel import select_pixels

__all__ = ["select_and_fit"]


@njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
def select_and_fit(gray, centre, theta, band, band_fit, radius, max_band, half_p, stride, extent, has_linear, linear,
                   scale, outlier_sigmas, params, kappa, prior_scale, prior_mean, linear_start, max_iter, step_tol,
                   ls_lo, ls_hi, area, fast_tol, covariance):
    """Select the pixels of a chunk of corners and fit them.

    Parameters
    ----------
    gray, centre, theta, band, band_fit, radius, max_band, half_p, stride, extent, has_linear, linear, scale, outlier_sigmas
        As :func:`calib.refine.junction_select_kernel.select_pixels` (`radius`
        is also the fit's).
    params, kappa, prior_scale, prior_mean, linear_start, max_iter, step_tol, ls_lo, ls_hi, area, fast_tol
        As :func:`calib.refine.junction_kernel.lm_fit`.
    covariance : bool
        Also solve for the corner block of each normal matrix's inverse.

    Returns
    -------
    params : (N, 11), cost : (N,), h : (N, 11, 11), converged : (N,) bool
        :func:`calib.refine.junction_kernel.lm_fit`'s outputs.
    count : (N,) int64, n_plateau : (N,) float64
        Band and plateau pixels per corner.
    block : (N, 2, 2) float64
        :func:`calib.refine.junction_kernel.corner_covariance` of `h` with
        `covariance`, else an empty (0, 2, 2) array.
    """
    bx, by, bv, bw, ux, uy, count, hp, bp, vvp, n_plateau = select_pixels(
        gray, centre, theta, band, band_fit, radius, max_band, half_p, stride, extent, has_linear, linear, scale,
        outlier_sigmas)
    fitted, cost, h, converged = lm_fit(params, kappa, bx, by, bv, bw, ux, uy, count, hp, bp, vvp, n_plateau, radius,
                                        prior_scale, prior_mean, linear_start, max_iter, step_tol, ls_lo, ls_hi, area,
                                        fast_tol)
    block = corner_covariance(h) if covariance else np.empty((0, 2, 2))
    return fitted, cost, h, converged, count, n_plateau, block
