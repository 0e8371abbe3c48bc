"""Step 1 of the paper: integer edge pixels of the two edges meeting at a corner.

For each corner and each of its two edges (directions from
:func:`calib.refine.orientation.estimate_edge_angles`), an edge pixel is a
window pixel whose gradient component along the edge normal is a local
maximum across the edge (non-maximum suppression, as in Canny's detector),
strong relative to the window's strongest, and close to the edge's line
through the coarse corner.  The result is the thin, one-pixel-wide edge of
the paper's Fig. 5(b), one map per edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.refine.windows import Windows

__all__ = ["EDGE_BAND", "EDGE_REL_THRESHOLD", "EdgePixels", "find_edge_pixels"]

EDGE_BAND = 2.5
"""Half-width of the band around each edge's line holding its edge pixels, pixels (step 1)."""

EDGE_REL_THRESHOLD = 0.25
"""Least gradient of an edge pixel, as a fraction of its edge's strongest (step 1)."""


@dataclass(frozen=True)
class EdgePixels:
    """Edge pixels of all corners, flattened.

    Attributes
    ----------
    maps : (N, 2, W, W) bool ndarray
        Edge map of each corner's two edges (window coordinates).
    corner : (M,) int ndarray
        Corner index of each edge pixel.
    edge : (M,) int ndarray
        Which of the corner's two edges (0 or 1) the pixel belongs to.
    row, col : (M,) int ndarray
        Window coordinates of the pixel.
    xy : (M, 2) float64 ndarray
        Image coordinates (x, y) of the pixel centre.
    gradient : (M,) float64 ndarray
        Gradient component along the edge normal, grey levels per pixel.
    """

    maps: NDArray[np.bool_]
    corner: NDArray[np.intp]
    edge: NDArray[np.intp]
    row: NDArray[np.intp]
    col: NDArray[np.intp]
    xy: NDArray[np.float64]
    gradient: NDArray[np.float64]


def find_edge_pixels(
    windows: Windows,
    theta: NDArray,
    radius: NDArray,
    *,
    band: float = EDGE_BAND,
    min_distance: float = 1.0,
    rel_threshold: float = EDGE_REL_THRESHOLD,
) -> EdgePixels:
    """Thin edge pixels of each corner's two edges.

    Parameters
    ----------
    windows : Windows
        Windows centred on the pixels nearest the coarse corners.
    theta : (N, 2) ndarray
        Edge tangent angles, radians (x towards y).
    radius : (N,) ndarray
        Only pixels within this distance of the coarse corner are used, px.
    band : float
        Largest distance of an edge pixel from the edge's line through the
        window centre, in pixels (covers the coarse corner's error).
    min_distance : float
        Smallest distance along the edge from the window centre, in pixels.
    rel_threshold : float
        Least normal gradient as a fraction of the window's strongest.

    Returns
    -------
    EdgePixels
    """
    gx, gy = windows.gradients()
    n, w, _ = gx.shape
    half = windows.half
    nx = -np.sin(theta)  # (N, 2) edge normals
    ny = np.cos(theta)
    g_n = gx[:, None] * nx[:, :, None, None] + gy[:, None] * ny[:, :, None, None]  # (N,2,W,W)
    mag = np.abs(g_n)

    dx = windows.dx[None, None, None, :]
    dy = windows.dy[None, None, :, None]
    dist_normal = dx * nx[:, :, None, None] + dy * ny[:, :, None, None]
    dist_along = dx * np.cos(theta)[:, :, None, None] + dy * np.sin(theta)[:, :, None, None]
    near = (
        (np.abs(dist_normal) <= band)
        & (np.abs(dist_along) >= min_distance)
        & (dist_normal**2 + dist_along**2 <= radius[:, None, None, None] ** 2)
        & windows.inside[:, None]
    )

    # Non-maximum suppression across the edge: compare with the two
    # neighbours along the 8-neighbourhood direction nearest the normal.
    ox = np.rint(nx).astype(np.intp)
    oy = np.rint(ny).astype(np.intp)
    padded = np.pad(mag, ((0, 0), (0, 0), (1, 1), (1, 1)))
    flat = padded.reshape(n, 2, -1)
    rr, cc = np.meshgrid(np.arange(w) + 1, np.arange(w) + 1, indexing="ij")
    base = (rr * (w + 2) + cc).ravel()[None, None, :]
    shift = (oy * (w + 2) + ox)[:, :, None]
    fwd = np.take_along_axis(flat, base + shift, axis=2).reshape(n, 2, w, w)
    bwd = np.take_along_axis(flat, base - shift, axis=2).reshape(n, 2, w, w)
    local_max = (mag >= fwd) & (mag > bwd)

    peak = np.max(np.where(near, mag, 0.0), axis=(2, 3), keepdims=True)
    maps = near & local_max & (mag >= rel_threshold * peak) & (peak > 0)
    corner, edge, row, col = np.nonzero(maps)
    xy = np.stack(
        [windows.origin[corner, 0] + col - half, windows.origin[corner, 1] + row - half], axis=1
    ).astype(np.float64)
    return EdgePixels(maps, corner, edge, row, col, xy, g_n[corner, edge, row, col])
