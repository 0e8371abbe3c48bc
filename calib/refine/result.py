"""The refiner's result: corners with per-corner diagnostics.

Coordinates are (x, y) pixels; integer values are pixel centres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.refine.edge_method import EdgeResult
from calib.refine.junction import JunctionFit

__all__ = ["RefineResult"]


@dataclass
class RefineResult:
    """Refined corners of one image, with per-corner diagnostics.

    Attributes
    ----------
    corners : (N, 2) float64 ndarray
        Refined (x, y) pixels, in the input order; NaN where `status` says
        the corner could not be refined.
    sigma_px : (N,) float64 ndarray
        Estimated 1-sigma position uncertainty per axis, pixels:
        ``sqrt(trace(covariance) / 2)``.  It is the statistical
        uncertainty of the fit under the local model (image noise, via the
        fit residuals); it does not include model error (e.g. a lens blur
        that is far from Gaussian) and is a weight, not a guarantee.
    covariance : (N, 2, 2) float64 ndarray
        Position covariance, pixels^2.
    status : (N,) object ndarray of CornerStatus
        A short code per corner (:class:`calib.refine.status.CornerStatus`):
        ``ok``, or why the corner is NaN or was placed by another route.
    reason : (N,) object ndarray of str
        Why, in words ("" for ``ok``), e.g. ``"contrast below 4x the
        residual"`` for ``not-junction``.
    form : (N,) int ndarray
        The paper's Fig. 4 intersection form of the edge stage: 1, 2 or 3
        (1, 2 or 4 line intersections); 0 if the edge stage failed.
    residual_rms : (N,) float64 ndarray
        RMS residual of the final fit: grey levels for the junction fit
        (``subpixel-edge``), pixels (edge points about their lines) for
        ``paper``.
    radius : (N,) float64 ndarray
        Radius of the neighbourhood used, pixels.
    method : str
    edges : EdgeResult
        The edge stage: sub-pixel edge points and fitted lines.
    junction : JunctionFit or None
        The junction-model fit (``subpixel-edge`` only).  For re-located
        corners, `edges` and `junction` describe the first attempt.
    grid_distance : (N,) float64 ndarray or None
        Distance of each refined corner across its grid row and column
        curves through the neighbours, pixels
        (:func:`calib.refine.grid_check.grid_disagreement`); None without a
        whole board.
    relocated : (N,) bool ndarray or None
        Corners that failed or disagreed with their grid neighbours at first
        and were re-located and fitted again (:mod:`calib.refine.relocate`);
        None without a whole board.
    """

    corners: NDArray[np.float64]
    sigma_px: NDArray[np.float64]
    covariance: NDArray[np.float64]
    status: NDArray
    reason: NDArray
    form: NDArray[np.intp]
    residual_rms: NDArray[np.float64]
    radius: NDArray[np.float64]
    method: str
    edges: EdgeResult
    junction: JunctionFit | None = None
    grid_distance: NDArray[np.float64] | None = None
    relocated: NDArray[np.bool_] | None = None

    def edge_points(self, i_corner: int) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
        """Sub-pixel edge points of one corner and the edge (0 or 1) of each.

        Returns
        -------
        points : (M, 2) float64 ndarray
            (x, y) pixels, as used by the line fits (points that the robust
            fit rejected included; see ``edges.point_weight``).
        edge : (M,) int ndarray
        """
        sel = self.edges.point_corner == i_corner
        return self.edges.points[sel], self.edges.point_edge[sel]

    def edge_lines(self, i_corner: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The two edge lines of one corner from the edge stage, ``normal . q = rho``.

        Returns
        -------
        normal : (2, 2) float64 ndarray
            Unit normals (x, y) of edge 0 and edge 1.
        rho : (2,) float64 ndarray
            Offsets, pixels.
        """
        return self.edges.edge_normal[i_corner], self.edges.edge_rho[i_corner]
