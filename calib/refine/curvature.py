"""Curvature of the board's grid lines at each corner, from its grid neighbours.

Under lens distortion a straight board line images as a curve.  Fitting a
straight line to a curved edge moves the corner towards the concave side by
about ``kappa * R^2 / 3`` (R: window radius), which for strong distortion
is a tenth of a pixel.  The junction model therefore carries a curvature per
edge; rather than fitting it (which would cost precision: a curvature and an
offset are strongly correlated over one window), it is measured from the
neighbouring corners along the same grid line, one square away on either
side, where it is well determined.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["grid_line_curvature", "curvature_per_edge"]


def _parabola_through(p_prev, p_mid, p_next):
    """Curvature coefficient k of h = a t + k t^2 through three points, in a frame
    with origin p_mid and t along the chord p_prev -> p_next.  Returns k and the
    unit normal v of that frame (h measured along v)."""
    chord = p_next - p_prev
    u = chord / np.maximum(np.linalg.norm(chord, axis=-1, keepdims=True), 1e-12)
    v = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    d1, d2 = p_prev - p_mid, p_next - p_mid
    t1, t2 = (d1 * u).sum(-1), (d2 * u).sum(-1)
    h1, h2 = (d1 * v).sum(-1), (d2 * v).sum(-1)
    det = t1 * t2 * t2 - t2 * t1 * t1  # | t1 t1^2 ; t2 t2^2 |
    with np.errstate(invalid="ignore", divide="ignore"):
        k = (t1 * h2 - t2 * h1) / det
    return np.where(np.isfinite(k), k, 0.0), v


def grid_line_curvature(corners: NDArray, pattern_size: tuple[int, int]) -> tuple[NDArray, NDArray]:
    """Curvature of the grid row and column through every corner.

    Parameters
    ----------
    corners : (N, 2) ndarray
        (x, y) pixels in OpenCV's grid order (row-major, `pattern_size[0]`
        corners per row).
    pattern_size : (cols, rows)

    Returns
    -------
    kappa : (N, 2) float64 ndarray
        Curvature coefficient (1/pixels) of the row line [:, 0] and the
        column line [:, 1]: the line deviates from its tangent by
        ``kappa * t^2`` towards `normal`.
    normal : (N, 2, 2) float64 ndarray
        The unit normal (x, y) each curvature refers to.

    Notes
    -----
    Inner corners use their two neighbours; corners on the border of the
    grid use the next two corners inwards (a one-sided parabola), and lines
    of only two corners get zero curvature.
    """
    cols, rows = pattern_size
    grid = np.asarray(corners, dtype=np.float64).reshape(rows, cols, 2)
    kappa = np.zeros((rows, cols, 2))
    normal = np.zeros((rows, cols, 2, 2))
    for axis, (length, g) in enumerate(((cols, grid), (rows, grid.transpose(1, 0, 2)))):
        if length < 3:
            normal[..., axis, :] = np.nan
            continue
        idx = np.arange(length)
        mid = np.clip(idx, 1, length - 2)
        prev, nxt = mid - 1, mid + 1
        # For a border corner the parabola through (prev, mid, next) is
        # evaluated at the border point; its curvature is the same.
        k, v = _parabola_through(g[:, prev], g[:, mid], g[:, nxt])
        if axis == 0:
            kappa[..., 0], normal[..., 0, :] = k, v
        else:
            kappa[..., 1], normal[..., 1, :] = k.T, v.transpose(1, 0, 2)
    return kappa.reshape(-1, 2), normal.reshape(-1, 2, 2)


def curvature_per_edge(
    kappa_grid: NDArray, normal_grid: NDArray, theta: NDArray
) -> NDArray[np.float64]:
    """Assign grid-line curvatures to a corner's two fitted edges.

    Parameters
    ----------
    kappa_grid, normal_grid : from :func:`grid_line_curvature`.
    theta : (N, 2) ndarray
        Tangent angles of the two edges, radians.

    Returns
    -------
    kappa : (N, 2) float64 ndarray
        Curvature of each edge in the junction model's sign convention
        (``s = n . d - kappa (t . d)^2`` with ``n = (-sin theta, cos theta)``).
    """
    n_edge = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)  # (N, 2, 2)
    # |n_edge . normal_grid[line]|: which grid line each edge follows.
    align = np.abs(np.einsum("nei,nli->nel", n_edge, np.nan_to_num(normal_grid)))
    line = np.argmax(align, axis=2)  # (N, 2)
    k = np.take_along_axis(kappa_grid, line, axis=1)
    v = np.take_along_axis(np.nan_to_num(normal_grid), line[..., None], axis=1)
    sign = np.sign(np.einsum("nei,nei->ne", n_edge, v))
    # The grid line deviates by +k t^2 along v, i.e. n.d = sign * k t^2 on it.
    return sign * k
