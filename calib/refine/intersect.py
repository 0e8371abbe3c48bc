"""Step 6 of the paper: the corner from the edge lines' intersections (Fig. 4).

Each corner has two edges and each edge two arms (its halves on either side
of the corner).  If an edge's two arms are collinear they are one line,
otherwise two.  The paper's Fig. 4 distinguishes the three resulting cases:

* form 1: both edges straight -> 2 lines, 1 intersection, which is the corner;
* form 2: one edge straight, one bent -> 3 lines, 2 intersections, the
  corner is their midpoint;
* form 3: both edges bent -> 4 lines, 4 intersections, the corner is their
  centroid.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["intersect_lines", "arms_collinear", "corner_from_arm_lines"]


def intersect_lines(n1: NDArray, rho1: NDArray, n2: NDArray, rho2: NDArray) -> NDArray[np.float64]:
    """Intersection points of line pairs ``n1.q = rho1`` and ``n2.q = rho2``.

    Parameters
    ----------
    n1, n2 : (..., 2) ndarray
        Unit normals (x, y).
    rho1, rho2 : (...) ndarray
        Offsets, pixels.

    Returns
    -------
    q : (..., 2) float64 ndarray
        (x, y) pixels; NaN for parallel lines.

    Examples
    --------
    >>> intersect_lines(np.array([1.0, 0.0]), np.array(3.0), np.array([0.0, 1.0]), np.array(4.0))
    array([3., 4.])
    """
    det = n1[..., 0] * n2[..., 1] - n1[..., 1] * n2[..., 0]
    det = np.where(np.abs(det) < 1e-9, np.nan, det)
    x = (rho1 * n2[..., 1] - rho2 * n1[..., 1]) / det
    y = (n1[..., 0] * rho2 - n2[..., 0] * rho1) / det
    return np.stack([x, y], axis=-1)


def arms_collinear(
    n_a: NDArray, rho_a: NDArray, n_b: NDArray, rho_b: NDArray, centre: NDArray,
    *, angle_tol_deg: float, offset_tol: float,
) -> NDArray[np.bool_]:
    """Whether two arm lines of one edge are the same straight line.

    They are when their directions differ by less than `angle_tol_deg` and
    both pass within `offset_tol` pixels of each other at `centre` (the
    corner estimate), i.e. the edge does not bend or step at the corner.
    """
    cosang = np.abs(np.einsum("...i,...i->...", n_a, n_b))
    angle_ok = cosang >= np.cos(np.deg2rad(angle_tol_deg))
    sign = np.sign(np.einsum("...i,...i->...", n_a, n_b))
    off_a = np.einsum("...i,...i->...", n_a, centre) - rho_a
    off_b = sign * (np.einsum("...i,...i->...", n_b, centre) - rho_b)
    return angle_ok & (np.abs(off_a - off_b) <= offset_tol)


def corner_from_arm_lines(
    arm_normal: NDArray,
    arm_rho: NDArray,
    edge_normal: NDArray,
    edge_rho: NDArray,
    straight: NDArray,
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Corner as the centroid of the edge-line intersections (Fig. 4).

    Parameters
    ----------
    arm_normal : (N, 2, 2, 2) ndarray
        Normal of the line of each corner's [edge, arm].
    arm_rho : (N, 2, 2) ndarray
        Offsets of those lines.
    edge_normal : (N, 2, 2) ndarray, edge_rho : (N, 2) ndarray
        Lines fitted to both arms of each edge together.
    straight : (N, 2) bool ndarray
        Whether each edge is one straight line (its arms collinear).

    Returns
    -------
    corners : (N, 2) float64 ndarray
        (x, y) pixels.
    form : (N,) int ndarray
        1, 2 or 3 (the paper's Fig. 4 forms: 1, 2 or 4 intersections).
    """
    n = len(arm_rho)
    # Lines of each edge: 2 candidates; a straight edge repeats its one line.
    lines_n = np.where(straight[:, :, None, None], edge_normal[:, :, None, :], arm_normal)
    lines_rho = np.where(straight[:, :, None], edge_rho[:, :, None], arm_rho)
    pts = intersect_lines(
        lines_n[:, 0, :, None, :], lines_rho[:, 0, :, None], lines_n[:, 1, None, :, :], lines_rho[:, 1, None, :]
    ).reshape(n, 4, 2)
    # With repeated lines the 4 intersections hold 1 or 2 distinct points,
    # each equally often, so the plain mean is the centroid of the distinct ones.
    finite = np.isfinite(pts).all(axis=2)
    count = finite.sum(axis=1)
    total = np.where(finite[..., None], pts, 0.0).sum(axis=1)
    corners = np.where(count[:, None] > 0, total / np.maximum(count, 1)[:, None], np.nan)
    n_straight = straight.sum(axis=1)
    form = np.select([n_straight == 2, n_straight == 1], [1, 2], 3)
    return corners, form
