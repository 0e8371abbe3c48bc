"""Step 2 of the paper: the edge normal of each edge pixel from its 5x5 neighbourhood."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["edge_normals_5x5"]

_OFF = np.stack(np.meshgrid(np.arange(-2, 3), np.arange(-2, 3), indexing="ij"), -1).reshape(25, 2)
# _OFF[k] = (d_row, d_col); pairwise squared distances of the 25 positions:
_D2 = ((_OFF[:, None, :] - _OFF[None, :, :]) ** 2).sum(-1).astype(np.float64)
_R2 = (_OFF**2).sum(-1).astype(np.float64)


def edge_normals_5x5(
    maps: NDArray[np.bool_],
    corner: NDArray,
    edge: NDArray,
    row: NDArray,
    col: NDArray,
    reference: NDArray,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Edge normals from the two outermost edge pixels of each 5x5 neighbourhood.

    Parameters
    ----------
    maps : (N, 2, W, W) bool ndarray
        Edge maps per corner and edge (window coordinates).
    corner, edge, row, col : (M,) int ndarray
        The edge pixels (see :class:`calib.refine.edge_pixels.EdgePixels`).
    reference : (M, 2) ndarray
        A reference normal (x, y) per pixel; each result is oriented to
        agree with it, and it is returned where the neighbourhood holds no
        other edge pixel.

    Returns
    -------
    normals : (M, 2) float64 ndarray
        Unit normals (x, y).
    from_neighbourhood : (M,) bool ndarray
        False where the reference was used.

    Notes
    -----
    Paper, section 1.2 and Fig. 2: of the edge pixels in the 5x5
    neighbourhood of the current edge pixel, the line through the two
    outermost gives the edge direction; the normal F_n is perpendicular.
    "Outermost" is taken as the edge pixel farthest from the centre and
    the edge pixel farthest from that one.  In Fig. 5(b) the pair
    is (row 0, col 3) and (row 4, col 1), so the edge runs along
    (dx, dy) = (-2, 4) and the normal is (2, 1) / sqrt(5).
    """
    padded = np.pad(maps, ((0, 0), (0, 0), (2, 2), (2, 2)))
    rr = row[:, None] + 2 + _OFF[None, :, 0]
    cc = col[:, None] + 2 + _OFF[None, :, 1]
    present = padded[corner[:, None], edge[:, None], rr, cc]  # (M, 25)
    # The outermost pair: a = the edge pixel farthest from the centre,
    # b = the edge pixel farthest from a (exact for a thin, straight run).
    a = np.argmax(np.where(present, _R2[None, :], -1.0), axis=1)
    b = np.argmax(np.where(present, _D2[a], -1.0), axis=1)
    d_row = (_OFF[b, 0] - _OFF[a, 0]).astype(np.float64)
    d_col = (_OFF[b, 1] - _OFF[a, 1]).astype(np.float64)
    length = np.hypot(d_row, d_col)
    ok = length > 0
    safe = np.where(ok, length, 1.0)
    normals = np.stack([d_row / safe, -d_col / safe], axis=1)  # tangent (d_col, d_row) rotated
    flip = np.einsum("mi,mi->m", normals, reference) < 0
    normals[flip] *= -1.0
    normals[~ok] = reference[~ok]
    return normals, ok
