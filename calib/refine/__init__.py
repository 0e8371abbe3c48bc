"""Stage 2 of the pipeline: sub-pixel refinement of checkerboard corners.

The modules, in the order the refiner runs them:

* :mod:`~calib.refine.corners` -- :func:`refine_corners`, the orchestration
  (the paper's method, or calib's: edge stage, junction fit, grid self-check
  and re-location);
* the paper's steps, one module each: :mod:`~calib.refine.windows`,
  :mod:`~calib.refine.orientation`, :mod:`~calib.refine.edge_pixels` (step 2),
  :mod:`~calib.refine.normals` (step 3), :mod:`~calib.refine.profiles`
  (step 4, eq. 6), :mod:`~calib.refine.arctan` (step 5, eqs. 7-10),
  :mod:`~calib.refine.lines`, :mod:`~calib.refine.intersect` (step 6, Fig. 4),
  assembled by :mod:`~calib.refine.edge_method`;
* beyond the paper: :mod:`~calib.refine.junction` (the blurred X-junction
  fit), :mod:`~calib.refine.curvature` (grid-line curvature),
  :mod:`~calib.refine.grid_check`, :mod:`~calib.refine.relocate`,
  :mod:`~calib.refine.fallback`;
* :mod:`~calib.refine.grid` (grid shape, window radius),
  :mod:`~calib.refine.result` (:class:`RefineResult`),
  :mod:`~calib.refine.status` (:class:`CornerStatus`).

This package only re-exports.  Coordinates are (x, y) pixels; integer values
are pixel centres.
"""

from calib.refine.arctan import ArctanFit, fit_arctan_edge, fit_arctan_profiles
from calib.refine.corners import REFINE_METHODS, RefineMethod, refine_corners
from calib.refine.edge_method import EdgeOptions
from calib.refine.grid import infer_grid, window_radius
from calib.refine.result import RefineResult
from calib.refine.status import CornerStatus

__all__ = [
    "REFINE_METHODS",
    "ArctanFit",
    "CornerStatus",
    "EdgeOptions",
    "RefineMethod",
    "RefineResult",
    "fit_arctan_edge",
    "fit_arctan_profiles",
    "infer_grid",
    "refine_corners",
    "window_radius",
]
