"""Stage 2 of the pipeline: sub-pixel refinement of checkerboard corners.

:func:`refine_corners` runs, for all corners of an image at once, either the
paper's sub-pixel-edge method as published (``method="paper"``) or calib's
default (``method="subpixel-edge"``): the paper's steps with the
improvements of :data:`calib.refine.edge_method.IMPROVED`, followed by the
blurred X-junction model fit of :mod:`calib.refine.junction` seeded by the
edge result, and, for a whole board, a self-check of every corner against
its grid neighbours with re-location of the doubtful ones
(:mod:`calib.refine.grid_check`, :mod:`calib.refine.relocate`).

Coordinates are (x, y) pixels; integer values are pixel centres.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from calib._image import check_image, fill_gray_float, gray_in_place
from calib.refine.chunks import one_thread_count
from calib.refine.curvature import curvature_per_edge, grid_line_curvature
from calib.refine.edge_method import IMPROVED, PAPER, EdgeResult, refine_by_edges
from calib.refine.grid import check_corners, vector_lengths, window_radius
from calib.refine.grid_check import GRID_REJECT_SQUARE, grid_disagreement
from calib.refine.junction import FIT_BAND_SIGMAS, P_GRADIENTS, JunctionFit, fit_junctions
from calib.refine.relocate import corner_subpix_by_square, local_square_size
from calib.refine.result import RefineResult
from calib.refine.status import CornerStatus

__all__ = ["REFINE_METHODS", "RefineMethod", "refine_corners"]

REFINE_METHODS = ("subpixel-edge", "paper")

RefineMethod = Literal["subpixel-edge", "paper"]


def _edge_covariance(edges: EdgeResult) -> NDArray[np.float64]:
    """Corner covariance of the edge stage from its two line fits.

    The corner solves ``N c = rho`` with N the 2x2 matrix of the two edge
    normals; each offset rho_k has variance ``rms_k^2 / n_k`` (line-fit
    residual over the number of points), so ``cov = N^-1 diag(var) N^-T``.
    """
    n = len(edges.corners)
    rms = np.nan_to_num(edges.line_rms, nan=np.inf)
    counts = np.stack([np.bincount(edges.point_corner[edges.point_edge == k], minlength=n) for k in (0, 1)], 1)
    var = np.where(counts > 0, rms[:, None] ** 2 / np.maximum(counts, 1), np.inf)
    mat = edges.edge_normal  # (N, 2 edges, 2)
    det = mat[:, 0, 0] * mat[:, 1, 1] - mat[:, 0, 1] * mat[:, 1, 0]
    ok = np.isfinite(det) & (np.abs(det) > 1e-6) & np.isfinite(var).all(axis=1)
    inv = np.zeros((n, 2, 2))
    safe = np.where(ok, det, 1.0)
    inv[:, 0, 0], inv[:, 0, 1] = mat[:, 1, 1] / safe, -mat[:, 1, 0] / safe
    inv[:, 1, 0], inv[:, 1, 1] = -mat[:, 0, 1] / safe, mat[:, 0, 0] / safe
    cov = np.einsum("nij,nj,nkj->nik", inv, np.where(ok[:, None], var, 0.0), inv)
    cov[~ok] = np.nan
    return cov


_SEED_RADIUS = 10.0
"""Largest radius of the edge stage when it seeds the junction fit, pixels."""

_MAX_SAGITTA = 2.0
"""Largest plausible sag of an edge over the window radius, pixels
(``|kappa| R^2``); a larger curvature comes from a bad neighbour and is
clipped."""

_CURVATURE_PASSES = 2
"""Passes with grid-line curvature, at most (see `_fit_junctions_to_grid`)."""

PASS1_RADIUS = 32.0
"""Largest window radius of the junction fit's first pass, pixels.

The first pass only places the corners for the grid-line curvature and
starts the later passes, which use the whole window (half the local square).
At 32 px its window already holds about 950 band pixels: on 5- and 13-MP
images (radii of 60 and 100 px) a whole window costs 2-4x the time for
a start the later passes do not need, and the smaller window's corners
carry less of the bias of the first pass's model, which has no curvature."""

PASS1_STEP_TOL = 0.003
"""Corner step below which the first junction pass stops, pixels.

Its last step (below this) is taken without evaluating the model there
(:data:`calib.refine.junction.FAST_STOP`).  The later passes' window is
centred on this pass's corners, and on a noise-free axis-aligned board at
0.5 px blur (``tests/test_sharp_focus.py``) the worst corner's error
depends on how close: 2.4e-7 px with a stop at 1e-3 px
(:data:`calib.refine.junction.STEP_TOL`), 1.2e-5 px at 2e-3 to 5e-3, 1.2e-4 at
1e-2 and 5.4e-4 at 2e-2 (against a noise bound of 2.7e-3 px at 1.5 grey
levels).  At 3e-3 px the first pass takes 3-4 % off ``refine_corners`` at
0.7 and 5 MP and the chessboard gate is unchanged (every group within
-0.3 % and +0.01 %)."""

REFIT_STEP_TOL = 0.01
"""Corner step below which the passes after the first stop, pixels.

They start from the first pass's fit, within about 0.01 px of their own
optimum, and their last step (below this) is taken without evaluating the
model there (:data:`calib.refine.junction.FAST_STOP`): a Gauss-Newton step
from that close leaves an error of second order, ~1e-4 px at 1 px of blur.
Against :data:`calib.refine.junction.STEP_TOL` (1e-3 px) it saves one
evaluation of about half the corners: 7 / 12 / 13 % of ``refine_corners`` at
0.7 / 5 / 13 MP; the chessboard gate moves by -0.3 % to +0.8 % per group
(geometric mean +0.04 %), the noise-free sharp-focus corners stay below
5e-5 px (``tests/test_sharp_focus.py``)."""

_KAPPA_TOL = 0.005
"""Change of curvature, as sag over the window radius in pixels, below which
the curvature passes stop."""

_FIT_SAGITTA = 0.25
"""Largest sag over the window that the junction model's parabola is trusted
with, pixels.  Where a grid line bends more, the window radius shrinks to
``sqrt(_FIT_SAGITTA / |kappa|)``: the higher-order bending that the
parabola leaves out grows like R^4, the noise only falls like 1/sqrt(R).
On the barrel-distortion scenario this takes the error from 1.5x to 1.0x
the fit's own uncertainty."""


def _edge_corner_ok(edges: EdgeResult, coarse: NDArray, edge_radius: NDArray, *, seed: bool) -> NDArray[np.bool_]:
    """Which edge-stage corners are corners it found: the paper method's result, or the junction fit's seeds.

    A corner is not one the edge stage found when it is not finite or lies
    beyond the pixels the stage looked at (farther than `edge_radius` from
    its coarse corner).  A seed must also have its two edge lines at least
    `_MIN_EDGE_ANGLE` apart (else they are two lines of one edge, not an X).
    On low-contrast, noisy, blurred boards of large squares the 10-px
    seeding stage returns such corners, some hundreds of pixels away; a
    junction fit started from them walks for several passes, or ends on a
    poor fit that passes its checks.  Such a corner's fit starts from its
    coarse corner and the edge-orientation histogram's angles instead.
    """
    ok = np.isfinite(edges.corners).all(axis=1)
    moved = vector_lengths(np.where(ok[:, None], edges.corners - coarse, 0.0))
    ok &= moved <= edge_radius
    if seed:
        ok &= _edge_angle(edges.theta) >= _MIN_EDGE_ANGLE
    return ok


_MIN_EDGE_ANGLE = np.deg2rad(15.0)
"""Smallest angle between the two edges of a corner, radians."""


def _edge_angle(theta: NDArray) -> NDArray:
    """The angle between two lines of tangent angles ``theta[:, 0]`` and ``theta[:, 1]``, radians in [0, pi/2]."""
    return np.abs(np.mod(theta[:, 0] - theta[:, 1] + 0.5 * np.pi, np.pi) - 0.5 * np.pi)


def _junction_checks(junction: JunctionFit, coarse: NDArray, radius: NDArray):
    """Which junction fits describe a checkerboard X-junction, and why not.

    Returns the boolean of good fits and the list of (failed, reason) pairs.
    """
    refined = junction.corners
    angle = _edge_angle(junction.theta)
    shift = vector_lengths(refined - coarse)
    level = np.abs(junction.level) + junction.contrast  # grey level, for a floor on the contrast
    checks = [
        (~(np.isfinite(refined).all(axis=1) & junction.converged), "junction fit did not converge"),
        (~(shift <= radius), "junction fit moved out of the window"),
        (~(angle >= _MIN_EDGE_ANGLE), "edges less than 15 degrees apart"),
        (~(junction.contrast >= np.maximum(4.0 * junction.residual_rms, 1e-3 * level)),
         "contrast below 4x the residual"),
        (~(junction.sigma_blur <= 0.5 * radius), "blur wider than half the window"),
    ]
    return ~_any_failed(checks), checks


def _any_failed(checks) -> NDArray[np.bool_]:
    """Where any check of `_junction_checks`' (failed, reason) pairs failed (an OR, not np.any of a stacked list: 10 us)."""
    failed = checks[0][0].copy()
    for bad, _ in checks[1:]:
        failed |= bad
    return failed


def _fit_junctions_to_grid(gray, corners, edges, edge_ok, radius, pattern_size):
    """The junction fit in two passes, seeded by the edge stage.

    Pass 1 starts from the edge-stage corners and angles (the coarse corner
    and histogram angles where the edge stage failed), on a window of at most
    `PASS1_RADIUS`, and stops at `PASS1_STEP_TOL`.  Pass 1 fits only
    the band pixels within 2 sigma + 0.5 px of an edge (the gap of
    :data:`calib.refine.junction.FIT_BAND_SIGMAS`, in windows of at least 4
    bands): a quarter fewer band pixels in that pass, 5-15 % less CPU time
    a corner at 0.7-13 MP on its own, 9 % at 0.7 and 5 MP with the 32-px
    window, the accuracy gate within 0.9 %; the later passes fit the whole
    band (a gap there moved the gate by 2.9 %).  Pass 2 re-centres
    the window on the fitted corner and, for a whole board, fixes each
    edge's curvature from the grid lines through the pass-1 corners (those
    that passed the checks; the others are left out of the line fits),
    shrinking the window
    where a line bends more than the parabola model is trusted with.  The
    pass-1 corners are themselves biased where lines bend (they had no
    curvature), and a polynomial's second derivative at the end of a grid
    line leans on them heavily, so while the curvature still changes by more
    than `_KAPPA_TOL` px of sag over the window, one more pass follows (at
    most `_CURVATURE_PASSES` in all; on a strongly distorted demo view the
    third pass took the last column from 0.15 to 0.01 px).

    Returns the final fit, the radii it used, and its `_junction_checks`
    (None where they were not computed: without a whole board, or when the
    last pass ran).
    """
    n = len(corners)
    seed = np.where(edge_ok[:, None], edges.corners, corners)
    seed_theta = np.where(edge_ok[:, None], edges.theta, edges.theta_initial)
    fitted_radius = _pass1_radius(radius)
    # its covariance is not needed: a later pass always follows
    junction = fit_junctions(gray, seed, seed_theta, edges.blur, fitted_radius, n_passes=1,
                             fit_sigmas=FIT_BAND_SIGMAS, step_tol=PASS1_STEP_TOL, covariance=False)
    grid = pattern_size is not None and n == pattern_size[0] * pattern_size[1]
    kappa = None
    for i_pass in range(1 + (_CURVATURE_PASSES if grid else 0)):
        if grid:
            good, checks = _junction_checks(junction, corners, fitted_radius)
            positions = np.where(good[:, None], junction.corners, corners)
            new_kappa = curvature_per_edge(*grid_line_curvature(positions, pattern_size, good), junction.theta)
            r2 = radius[:, None] ** 2
            limit = _MAX_SAGITTA / r2
            new_kappa = np.minimum(np.maximum(new_kappa, -limit), limit)  # np.clip's values
            if kappa is not None and (np.abs(new_kappa - kappa) * r2).max() < _KAPPA_TOL:
                return junction, radius, checks  # the checks of this fit, on its own radius
            kappa = new_kappa
            bend = np.abs(kappa).max(axis=1)
            radius = np.maximum(np.minimum(radius, np.sqrt(_FIT_SAGITTA / np.maximum(bend, 1e-12))), 3.0)
        start = _start_for_radius(junction.params, fitted_radius, radius)
        junction = fit_junctions(gray, junction.corners, junction.theta, junction.sigma_blur, radius,
                                 kappa=kappa, n_passes=1, start=start, noise=junction.residual_rms,
                                 step_tol=REFIT_STEP_TOL)
        fitted_radius = radius
    return junction, radius, None


def _pass1_radius(radius: NDArray) -> NDArray:
    """The window radius of the junction fit's first pass, pixels: at most `PASS1_RADIUS`."""
    return np.minimum(radius, PASS1_RADIUS)


def _start_for_radius(params: NDArray, old_radius: NDArray, new_radius: NDArray) -> NDArray:
    """Junction parameters fitted on windows of `old_radius`, for windows of `new_radius` (pixels).

    The illumination gradients (:data:`calib.refine.junction.P_GRADIENTS`)
    are grey levels per window radius, so they scale with it; the other
    parameters do not depend on the window.
    """
    start = params.copy()
    start[:, P_GRADIENTS] *= (new_radius / old_radius)[:, None]
    return start


def refine_corners(
    image: NDArray,
    corners: NDArray,
    *,
    method: RefineMethod = "subpixel-edge",
    half_window: float | NDArray | None = None,
    pattern_size: tuple[int, int] | None = None,
) -> RefineResult:
    """Refine checkerboard corners to sub-pixel accuracy.

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray, uint8, uint16 or float
        The photo (BGR order for colour).  Refinement works on the grey
        values in the image's own units, so 16-bit images keep their
        precision.
    corners : (N, 2) or (N, 1, 2) array_like
        Coarse corners (x, y), pixels; integer values are pixel centres.
    method : {"subpixel-edge", "paper"}
        ``"paper"``: the paper's method as published (steps 1-6).
        ``"subpixel-edge"`` (default): the improved edge stage, then the
        blurred X-junction model fit seeded by it.
    half_window : float or (N,) array_like, optional
        Upper bound of the neighbourhood radius, pixels (OpenCV's winSize),
        one for all corners or one per corner (e.g. the marker-free radius
        of ChArUco corners).
    pattern_size : (cols, rows), optional
        If the corners are a whole board in OpenCV's grid order, the
        neighbourhood radius comes from the local square size and the
        junction fit accounts for the curvature of the grid lines.

    Returns
    -------
    RefineResult
        Never raises for a corner that cannot be refined: its row is NaN
        and its `status` says why.
    """
    if method not in REFINE_METHODS:
        raise ValueError(f"method must be one of {', '.join(REFINE_METHODS)}; got {method!r}")
    image = check_image(image)
    corners = check_corners(corners)
    gray, source = _grey_near_corners(image, corners, pattern_size, half_window)
    with one_thread_count():  # one look at the machine's load for all the kernels' chunked calls
        result = _refine_once(gray, corners, method, half_window, pattern_size)
        if method == "subpixel-edge" and pattern_size is not None and len(corners) == pattern_size[0] * pattern_size[1]:
            relocated = np.zeros(len(corners), dtype=bool)
            centres = corners
            for _ in range(_RELOCATE_ROUNDS):
                result, redo, centres = _relocate_and_refit(gray, source, centres, result, pattern_size,
                                                            half_window)
                relocated |= redo
                if not redo.any():
                    break
            result.relocated = relocated
    return result


def _grey_near_corners(image, corners, pattern_size, half_window):
    """The grey values the refinement reads, without converting the whole image where possible.

    Returns
    -------
    gray : (H, W) ndarray
        A single-channel uint8 or uint16 image as it is (a view,
        :func:`calib._image.gray_in_place`: the kernels read these types directly);
        any other image as float64 grey values (the image's units) filled
        near the corners only (:func:`calib._image.fill_gray_float`), zero
        elsewhere.
    source : ndarray or None
        The image to fill more of `gray` from when corners are re-located,
        or None when `gray` already holds every pixel.
    """
    gray = gray_in_place(image)
    if gray is not None:
        return gray, None
    gray = np.zeros(image.shape[:2])
    radius = window_radius(corners, pattern_size=pattern_size, half_window=half_window)
    fill_gray_float(gray, image, corners, _read_margin(radius))
    return gray, image


def _read_margin(radius: NDArray) -> float:
    """Pixels around the window centres that one refinement may read.

    A junction window may be re-centred on its fit (up to its radius away)
    and its plateau reaches 1.5 radii beyond that; a re-location's
    ``cornerSubPix`` window is 0.8 radius at most: 3 radii, plus 8 pixels of
    filter stencils and interpolation.
    """
    return 3.0 * float(np.max(radius)) + 8.0 if len(radius) else 0.0


def _refine_once(gray, corners, method, half_window, pattern_size) -> RefineResult:
    """One refinement of all corners from their coarse positions (see :func:`refine_corners`)."""
    n = len(corners)
    radius = window_radius(corners, pattern_size=pattern_size, half_window=half_window)
    status = np.full(n, CornerStatus.OK, dtype=object)
    reason = np.full(n, "", dtype=object)
    if n == 0:
        empty = np.zeros((0, 2))
        edges = refine_by_edges(gray, empty, np.zeros(0))
        return RefineResult(empty, np.zeros(0), np.zeros((0, 2, 2)), status, reason, np.zeros(0, np.intp),
                            np.zeros(0), radius, method, edges)

    h, w = gray.shape
    outside = ((corners < 0.0) | (corners > (w - 1.0, h - 1.0))).any(axis=1)

    if method == "paper":
        edge_radius = radius
        edges = refine_by_edges(gray, corners, edge_radius, PAPER)
    else:
        # The edge stage only seeds the junction fit: a radius of 10 px gives
        # seeds to a few hundredths of a pixel at a fraction of the cost.
        edge_radius = np.minimum(radius, _SEED_RADIUS)
        edges = refine_by_edges(gray, corners, edge_radius, IMPROVED)
    edge_ok = _edge_corner_ok(edges, corners, edge_radius, seed=method != "paper")

    if method == "paper":
        refined = np.where(edge_ok[:, None], edges.corners, np.nan)
        cov = _edge_covariance(edges)
        residual = edges.line_rms
        status[~edge_ok] = CornerStatus.EDGE_FAILED
        reason[~edge_ok] = "too few edge points, or the corner outside the window"
        junction = None
    else:
        junction, radius, checks = _fit_junctions_to_grid(gray, corners, edges, edge_ok, radius, pattern_size)
        refined = junction.corners.copy()
        residual = junction.residual_rms
        if checks is None:
            checks = _junction_checks(junction, corners, radius)[1]
        failed = _any_failed(checks)
        if failed.any():
            status[failed] = CornerStatus.NOT_JUNCTION
            for bad, why in reversed(checks):
                reason[bad] = why
            refined[failed] = np.nan
            cov = np.where(failed[:, None, None], np.nan, junction.covariance)
        else:
            cov = junction.covariance.copy()

    if outside.any():
        status[outside] = CornerStatus.OUTSIDE
        reason[outside] = "the coarse corner lies outside the image"
        refined[outside] = np.nan
    sigma = np.sqrt(0.5 * (cov[:, 0, 0] + cov[:, 1, 1]))
    return RefineResult(refined, sigma, cov, status, reason, edges.form, residual, radius, method, edges, junction)


_RECENTRE_FRACTION = 0.25
"""A fit that passed its checks but ended more than this fraction of its window
radius from the window's centre is fitted again with the window centred on
it (the neighbourhood should be the corner's own, symmetric about it)."""

_RELOCATE_ROUNDS = 3
"""Rounds of self-check and re-location at most (each round refines the
board again when some corner is doubtful; a round with none stops)."""


def _relocate_and_refit(gray, source, corners, result: RefineResult, pattern_size, half_window):
    """Self-check every corner against its grid neighbours and re-locate the doubtful ones.

    A corner is doubtful when its fit failed its checks or it disagrees with
    the row and column curves through the trusted neighbours
    (:func:`calib.refine.grid_check.grid_disagreement`; the check runs twice,
    the second time without the first round's disagreeing corners as
    neighbours).  Each doubtful corner starts again from where its grid
    predicts it (its coarse position where there is no prediction), is
    brought near the true corner by ``cv2.cornerSubPix`` with a window of
    0.4 square (:func:`calib.refine.relocate.corner_subpix_by_square`), and
    the whole board is refined once more from there; the doubtful corners
    take the new fit, the others keep theirs.  A re-located corner whose
    fit still fails is NaN; one that still disagrees by more than
    `GRID_REJECT_SQUARE` (a looser tolerance: real boards are not ideal
    grids) is NaN too.  A good fit that ended more
    than `_RECENTRE_FRACTION` of its radius from its coarse corner is fitted
    again with the window centred on it.
    The status of a NaN corner says why.

    Parameters
    ----------
    gray : (H, W) ndarray
        The grey values of :func:`_grey_near_corners`: a uint8 / uint16 image
        as it is, or float64 values near the corners, extended here around
        the re-located corners.
    source : ndarray or None
        The photo to fill more of `gray` from, or None when `gray` holds
        every pixel already.
    corners : (N, 2) ndarray
        The window centres of the fits in `result` (the coarse corners, or
        the previous round's re-located ones), (x, y) pixels.
    result : RefineResult
    pattern_size, half_window
        As :func:`refine_corners`.

    Returns the merged result, the (N,) bool of the corners re-located and
    the (N, 2) window centres of the merged result's fits.
    """
    outside = result.status == CornerStatus.OUTSIDE
    ok = result.status == CornerStatus.OK
    positions = np.where(ok[:, None], result.corners, corners)
    square = local_square_size(positions, pattern_size)
    distance, predicted, disagrees = grid_disagreement(positions, pattern_size, ok, square)
    if (ok & disagrees).any():  # else the second check, with the same neighbours (the good fits), is the first
        distance, predicted, disagrees = grid_disagreement(positions, pattern_size, ok & ~disagrees, square)
    search = (~ok | disagrees) & ~outside
    # a good fit far from the window's centre: the window saw the corner off-centre; centre it there
    recentre = ok & ~search & (vector_lengths(result.corners - corners) > _RECENTRE_FRACTION * result.radius)
    redo = search | recentre
    if not redo.any():
        result.grid_distance = distance
        return result, redo, corners
    start = np.where(np.isfinite(predicted).all(axis=1)[:, None], predicted, corners)
    if source is not None:
        # the radii before any shrinking for curvature: the refit below starts from them again
        margin = _read_margin(np.maximum(result.radius, window_radius(corners, pattern_size=pattern_size,
                                                                     half_window=half_window)))
        for point in start[search]:  # each corner's own neighbourhood (a box over all could be the whole board)
            fill_gray_float(gray, source, point[None], margin)
    searched, _ = corner_subpix_by_square(gray, start[search], square[search])
    coarse = corners.copy()
    coarse[search] = searched
    coarse[recentre] = result.corners[recentre]
    if source is not None:
        for point in coarse[redo]:
            fill_gray_float(gray, source, point[None], margin)
    second = _refine_once(gray, coarse, result.method, half_window, pattern_size)
    merged = RefineResult(
        result.corners.copy(), result.sigma_px.copy(), result.covariance.copy(), result.status.copy(),
        result.reason.copy(), result.form.copy(), result.residual_rms.copy(), result.radius.copy(), result.method, result.edges,
        result.junction,
    )
    for name in ("corners", "sigma_px", "covariance", "status", "reason", "form", "residual_rms", "radius"):
        getattr(merged, name)[redo] = getattr(second, name)[redo]
    ok = merged.status == CornerStatus.OK
    distance, _, disagrees = grid_disagreement(np.where(ok[:, None], merged.corners, corners), pattern_size,
                                               ok & ~(redo & disagrees), square, tol_square=GRID_REJECT_SQUARE)
    still = ok & disagrees & redo
    merged.status[still] = CornerStatus.OFF_GRID
    merged.reason[still] = [f"disagrees with its grid neighbours after re-location ({d:.2f} px across a line,"
                            " or slipped along one)" for d in distance[still]]
    merged.corners[still] = np.nan
    merged.covariance[still] = np.nan
    merged.sigma_px[still] = np.nan
    merged.grid_distance = distance
    return merged, redo, coarse
