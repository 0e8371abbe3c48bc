"""Compiled (numba) steps 1-6 of the edge stage for one chunk of corners, in one call.

:func:`calib.refine.edge_method._edges_by_chunks` runs each chunk of
corners in one thread: from the windows' gradients and edge angles to the
Fig. 4 corner.  Called from Python, a chunk was five kernel calls with numpy
and Python glue between them, and each call released and took back the GIL;
with two threads the chunks waited for each other's GIL at each of those
steps (a chunk took about 20 % longer on two threads than on one).  Here the
same kernels run one after the other inside one compiled call, which
releases the GIL once:

1. the thin edge pixels of both edges (:func:`calib.refine.edge_kernel.edge_maps`);
2. their 5x5 normals and the virtual pixels along them, eq. (6)
   (:func:`calib.refine.edge_kernel.normals_and_profiles`);
3. the start of each arctan fit, from the window's blur or the paper's
   (:mod:`calib.refine.arctan_kernel`);
4. the arctan fits, eqs. (7)-(9) (:func:`calib.refine.arctan_kernel.arctan_lm`);
5. and 6. the edge points, eq. (10), the lines and the corner
   (:func:`calib.refine.edge_corner_kernel.edge_corners`).

The kernels and their arguments are those of the calls from Python, so the
results are the same to the last bit (``tests/test_edge_corner_kernel.py``).
Coordinates are (x, y) pixels, integer values pixel centres.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from calib.refine.arctan_kernel import arctan_lm, blur_start, initial_guess, usable
from calib.refine.edge_corner_kernel import edge_corners
from calib.refine.edge_kernel import edge_maps, normals_and_profiles

__all__ = ["edge_chunk"]


@njit(cache=True, fastmath=False, nogil=True)
def edge_chunk(image, gx, gy, inside, origin, theta0, radius, blur, centres, cos_t, sin_t, min_distance, d_min,
               band, rel_threshold, n_samples, step, start_from_blur, max_iter, edge_tol, use_min_distance, weight_by_fit, n_iter, tukey_c,
               min_scale, cos_angle_tol, offset_tol):
    """Steps 1-6 of the edge stage for the corners of one chunk.

    Parameters
    ----------
    image : (H, W) uint8, uint16 or float64 ndarray
        The grey image the windows were cut from.
    gx, gy : (N, W, W) float64 ndarrays
        The chunk's window gradients (:func:`calib.refine.edge_kernel.edge_windows`).
    inside : (N, W, W) bool ndarray
    origin : (N, 2) int64 ndarray
        (x, y) of each window's centre pixel.
    theta0 : (N, 2) float64 ndarray
        Histogram edge tangent angles, radians.
    radius : (N,) float64 ndarray
        Edge-pixel radius per corner, pixels.
    blur : (N,) float64 ndarray
        Blur sigma per corner, pixels.
    centres : (N, 2) float64 ndarray
        Coarse corners (x, y), pixels.
    cos_t, sin_t : (N, 2) float64 ndarrays
        Cosine and sine of `theta0` (numpy's).
    min_distance : (N,) float64 ndarray
        Least distance of an edge point from its corner, pixels.
    d_min : float
        The whole image's least `min_distance` (step 1's edge pixels), pixels.
    band, rel_threshold : float
        Step 1's band half-width (pixels) and gradient threshold
        (:data:`calib.refine.edge_pixels.EDGE_BAND`, ``EDGE_REL_THRESHOLD``).
    n_samples : int
        Virtual pixels per profile, the whole image's one length.
    step : float
        Their spacing, pixels (:data:`calib.refine.profiles.PROFILE_STEP`).
    start_from_blur : bool
        The arctan fits start from the window's blur (``arctan_start="blur"``),
        else from the paper's start.
    max_iter : int
    edge_tol : float
        The arctan fits' iteration cap and edge-step stop, pixels.
    use_min_distance, weight_by_fit, n_iter, tukey_c, min_scale, cos_angle_tol, offset_tol
        Steps 5-6's options, as :func:`calib.refine.edge_corner_kernel.edge_corners`.

    Returns
    -------
    tuple
        :func:`calib.refine.edge_corner_kernel.edge_corners`' outputs, the
        point corners indexing the chunk's corners from 0.
    """
    maps, c, e, row, col = edge_maps(gx, gy, inside, theta0, radius, band, d_min, rel_threshold, 0)
    xy, _, normals, profiles = normals_and_profiles(image, maps, gx, gy, origin, theta0, c, e, row, col, n_samples,
                                                    step)
    x = np.arange(1.0, n_samples + 1.0)
    m = profiles.shape[0]
    if start_from_blur:
        profile_blur = np.empty(m)
        for k in range(m):
            profile_blur[k] = blur[c[k]]
        start = blur_start(x, profiles, profile_blur)
    else:
        start = initial_guess(x, profiles)
    params, cost, converged = arctan_lm(start, x, profiles, max_iter, edge_tol)
    fit_rms = np.empty(m)
    for k in range(m):
        fit_rms[k] = math.sqrt(cost[k] / n_samples)
    good = usable(params, converged)
    return edge_corners(params, fit_rms, good, xy, normals, c, e, centres, cos_t, sin_t, min_distance,
                        use_min_distance, weight_by_fit, n_samples, n_iter, tukey_c, min_scale, cos_angle_tol,
                        offset_tol)
