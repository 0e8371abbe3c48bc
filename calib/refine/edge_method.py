"""The paper's sub-pixel-edge corner, steps 1-6, for all corners of an image.

This module chains the named steps::

    edge pixels (step 1)  ->  5x5 normals (step 2)  ->  virtual pixels (step 3, eq. 6)
    ->  arctan fit (step 4, eqs. 7-10)  ->  edge lines (step 5)  ->  Fig. 4 corner (step 6)

With :data:`PAPER` options it is the method as published (5 samples, every
edge pixel, plain least-squares lines).  calib's default options go beyond it
where that buys accuracy: more virtual pixels when the blur is wide, no edge
points where the two edges blend near the corner, fit-quality weights and
robust line fits.  Its result then seeds the junction-model fit
(:mod:`calib.refine.junction`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from calib.refine.arctan import ARCTAN_MAX_ITER, blur_start, fit_arctan_compiled, fit_arctan_profiles
from calib.refine.edge_pixels import EDGE_BAND, EDGE_REL_THRESHOLD, find_edge_pixels
from calib.refine.intersect import arms_collinear, corner_from_arm_lines, intersect_lines
from calib.refine.lines import MIN_SCALE, N_ITER, TUKEY_C, fit_lines_tls
from calib.refine.normals import edge_normals_5x5
from calib.refine.orientation import estimate_edge_angles
from calib.refine.profiles import PROFILE_STEP, sample_normal_profiles
from calib.refine.windows import gather_windows

__all__ = ["EdgeOptions", "EdgeResult", "PAPER", "IMPROVED", "refine_by_edges"]


@dataclass(frozen=True)
class EdgeOptions:
    """Options of the sub-pixel-edge stage.

    Attributes
    ----------
    n_samples : int or None
        Virtual pixels per normal profile; None chooses ``2*ceil(2*blur)+1``
        (at least 5) from the image's median estimated blur.
    min_distance : float or None
        Edge points closer than this to the corner (along the edge) are left
        out, pixels; None uses ``max(2, 2*blur + 1)``.
    robust : bool
        Tukey re-weighted line fits instead of plain least squares.
    weight_by_fit : bool
        Weight edge points by the inverse variance of their profile fit.
    angle_tol_deg, offset_tol : float
        Collinearity test of an edge's two arms (Fig. 4 form decision).
    arctan_start : {"paper", "blur"}
        Start values of the arctan fits (step 4): ``"paper"``, from each
        profile's range and steepest step (``arctan._initial_guess``), or
        ``"blur"``, the slope of the window's estimated blur and the
        centroid of the profile's steps (:func:`calib.refine.arctan.blur_start`:
        fewer iterations, a start nearer the fit).
    arctan_tol : float
        The arctan fit has converged when a step moves its edge by less
        than this, pixels.
    """

    n_samples: int | None = 5
    min_distance: float | None = 1.0
    robust: bool = False
    weight_by_fit: bool = False
    angle_tol_deg: float = 1.0
    offset_tol: float = 0.1
    arctan_start: Literal["paper", "blur"] = "paper"
    arctan_tol: float = 1e-4


PAPER = EdgeOptions()
"""The paper's method as published."""

IMPROVED = EdgeOptions(n_samples=None, min_distance=None, robust=True, weight_by_fit=True, arctan_start="blur",
                       arctan_tol=1e-3)
"""calib's improved edge stage, in its role as the seed of the junction fit.

Its arctan fits start from the window's blur (``arctan_start="blur"``) and
stop when a step moves the edge by less than 1e-3 px, not the paper's
1e-4 px: the junction fit re-fits the corner from the pixels.  On the
0.7-MP speed image this takes the fits from 6.3 to 2.9 iterations per
profile, the edge stage from 87 to 71 us per corner of CPU (10-px seed
radius) and ``refine_corners`` from 250 to 232, the junction fit's time
unchanged.  Either change alone moved random scene 15 of
``benchmarks/random_scenes.py`` by +1.5 % (blur start at 1e-4 px) or
scene 13 by +0.8 % (1e-3 px from the paper's start); both together,
+0.25 % at most.  A smaller seed radius (8 or 9 px) took another 20 us
off the stage but lost corners whose seed it placed several pixels off
(``tests/test_accuracy.py``'s distorted board; random scenes 13 and 22),
and every other edge pixel moved scene 13 by +3.8 to +6 % (s13e notes)."""


@dataclass
class EdgeResult:
    """Per-corner result of the edge stage.

    Attributes
    ----------
    corners : (N, 2) float64 ndarray
        (x, y) pixels; NaN where the corner could not be placed.
    form : (N,) int ndarray
        Fig. 4 form (1, 2 or 3), 0 where no corner.
    theta : (N, 2) float64 ndarray
        Tangent angles of the two edge lines, radians.
    theta_initial : (N, 2) float64 ndarray
        The edge angles from the gradient-orientation histogram that chose
        the edge pixels (a fallback where the line fits failed).
    edge_normal : (N, 2, 2), edge_rho : (N, 2)
        The two edges' lines (both arms), ``normal . q = rho``.
    arm_normal : (N, 2, 2, 2), arm_rho : (N, 2, 2)
        Lines of each [edge, arm].
    line_rms : (N,) float64 ndarray
        RMS orthogonal residual of the edge points about their lines, px.
    n_points : (N,) int ndarray
        Edge points used.
    blur : (N,) float64 ndarray
        Estimated Gaussian blur sigma of the edges, pixels.
    contrast : (N,) float64 ndarray
        Grey-level step across the edges (fitted ``pi * |a1|``).
    points : (M, 2) float64 ndarray
        All sub-pixel edge points; ``point_corner`` / ``point_edge`` /
        ``point_weight`` give their corner, edge and line-fit weight.
    """

    corners: NDArray[np.float64]
    form: NDArray[np.intp]
    theta: NDArray[np.float64]
    theta_initial: NDArray[np.float64]
    edge_normal: NDArray[np.float64]
    edge_rho: NDArray[np.float64]
    arm_normal: NDArray[np.float64]
    arm_rho: NDArray[np.float64]
    line_rms: NDArray[np.float64]
    n_points: NDArray[np.intp]
    blur: NDArray[np.float64]
    contrast: NDArray[np.float64]
    points: NDArray[np.float64]
    point_corner: NDArray[np.intp]
    point_edge: NDArray[np.intp]
    point_weight: NDArray[np.float64]


def _estimate_blur(windows, radius):
    """Gaussian blur sigma per corner from the steepest gradient and the contrast.

    For an edge of step ``a`` blurred by a Gaussian of sigma s, the peak
    gradient is ``a / (sqrt(2 pi) s)``.  The contrast is taken as the spread
    between the 5th and 95th percentile of the window.
    """
    gx, gy = windows.gradients()
    n = len(gx)
    r2 = windows.dx[None, None, :] ** 2 + windows.dy[None, :, None] ** 2
    use = (windows.inside & (r2 <= (radius[:, None, None] - 1) ** 2)).reshape(n, -1)
    g = np.where(use, np.hypot(gx, gy).reshape(n, -1), 0.0)
    v = windows.values.reshape(n, -1)
    centre = v[:, v.shape[1] // 2 : v.shape[1] // 2 + 1]
    v = np.where(use, v, centre)  # unused pixels take a mid value: no effect on the extremes
    m = v.shape[1]
    k_lo, k_hi, k_g = int(0.05 * m), int(0.95 * m), int(0.99 * m)
    g_peak = np.partition(g, k_g, axis=1)[:, k_g]
    part = np.partition(v, (k_lo, k_hi), axis=1)
    lo, hi = part[:, k_lo], part[:, k_hi]
    # Central differences of a box-integrated pixel blur the edge a little more.
    sigma = (hi - lo) / (np.sqrt(2 * np.pi) * np.maximum(g_peak, 1e-9))
    return np.clip(sigma, 0.5, 8.0)


def _backend(backend: str | None) -> str:
    if backend is None:
        from calib.refine.junction import BACKEND as backend
    if backend not in ("numba", "numpy"):
        raise ValueError(f"backend must be 'numba' or 'numpy'; got {backend!r}")
    return backend


def _n_samples(options: EdgeOptions, blur: NDArray) -> int:
    """One profile length per image (one batched fit); from the median blur if not given."""
    return options.n_samples or 2 * max(2, int(np.ceil(2.0 * _median(blur)))) + 1


def _median(values: NDArray) -> float:
    """``np.median`` of a 1-d array, the same value, by one sort (np.median's checks cost more on 54 values)."""
    s = np.sort(values)
    n = len(s)
    if n == 0 or np.isnan(s[-1]):
        return float("nan")
    return float(s[n // 2]) if n % 2 else float((s[n // 2 - 1] + s[n // 2]) / 2.0)


def _min_distance(options: EdgeOptions, blur: NDArray) -> NDArray:
    if options.min_distance is None:
        return np.maximum(2.0, 2.0 * blur + 1.0)
    return np.full(len(blur), float(options.min_distance))


def _window_half(radius: NDArray) -> int:
    """Half side of every corner's window, pixels: the largest radius and 2 pixels of stencil."""
    return int(np.ceil(radius.max())) + 2


def _steps_1_to_3(gray, corners, radius, half, options):
    """Windows, edge angles, blur, edge pixels (step 1), 5x5 normals (step 2), virtual pixels (step 3): numpy."""
    windows = gather_windows(gray, corners, half)
    theta0, _ = estimate_edge_angles(windows, radius)
    blur = _estimate_blur(windows, radius)
    min_distance_px = _min_distance(options, blur)
    pixels = find_edge_pixels(windows, theta0, radius, min_distance=float(min_distance_px.min()))
    c, e = pixels.corner, pixels.edge
    ref = np.stack([-np.sin(theta0[c, e]), np.cos(theta0[c, e])], axis=1)
    normals, _ = edge_normals_5x5(pixels.maps, c, e, pixels.row, pixels.col, ref)
    n_samples = _n_samples(options, blur)
    prof = sample_normal_profiles(gray, pixels.xy, normals, n_samples=n_samples)
    return theta0, blur, min_distance_px, n_samples, c, e, pixels.xy, normals, prof


@dataclass
class _CompiledWindows:
    """What the compiled edge paths share before the edge pixels: the windows, angles and blur of all corners.

    The per-pixel window arrays stay in the chunks that computed them
    (:meth:`pixels`): the chunked edge stage reads each chunk's own arrays,
    and only a caller with other bounds has them gathered (with two threads
    the gathering of the 0.7-MP image's 0.5 MB of gradients took about
    0.1 ms of the calling thread).
    """

    image: NDArray  # the image as the kernels read it (:func:`calib.refine.junction._kernel_image`)
    centres: NDArray  # (N, 2) coarse corners, pixels
    radius: NDArray  # (N,) edge-pixel radius, pixels
    theta0: NDArray  # (N, 2) histogram edge angles, radians
    blur: NDArray  # (N,) estimated blur, pixels
    min_distance_px: NDArray  # (N,) least edge-point distance from the corner, pixels
    d_min: float  # its least value: the edge pixels' (step 1)
    n_samples: int  # virtual pixels per profile, the image's one length
    chunks: dict  # first corner of each chunk -> (end, gx, gy, inside, origin) of its corners
    _whole: tuple | None = None  # the chunks' arrays gathered, once asked for

    def pixels(self, lo: int, hi: int) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Window gradients ``gx, gy`` (n, W, W), ``inside`` (n, W, W) and ``origin`` (n, 2) of corners ``lo:hi``.

        A chunk's own arrays when ``lo:hi`` is one, else slices of all
        chunks' arrays gathered (the same values).
        """
        part = self.chunks.get(lo)
        if part is not None and part[0] == hi:
            return part[1:]
        if self._whole is None:
            self._whole = tuple(np.concatenate(a) for a in zip(*(self.chunks[k][1:] for k in sorted(self.chunks))))
        return tuple(a[lo:hi] for a in self._whole)  # type: ignore[return-value]


def _windows_compiled(gray, corners, radius, half, options) -> _CompiledWindows:
    """Windows, gradients, edge angles and blur of every corner by :func:`calib.refine.edge_kernel.edge_windows`.

    The profile length and the least edge-point distance are the whole
    image's (:func:`_n_samples`, :func:`_min_distance`).
    """
    from calib.refine import edge_kernel  # here: numba loads on the first fit only
    from calib.refine.chunks import gather_chunks, map_chunks
    from calib.refine.heap import keep_heap
    from calib.refine.junction import _kernel_image

    keep_heap()  # the kernels' arrays stay in the heap between calls: no page faults
    image = _kernel_image(gray)
    kernels: Any = edge_kernel  # numba dispatchers
    centres, rad = np.ascontiguousarray(corners), np.ascontiguousarray(radius)
    levels = 256 if image.dtype == np.uint8 else 0  # a uint16 image's 65536 levels: selection, not counting

    def chunk(lo, hi):  # not the grey values (unused)
        _, gx, gy, inside, origin, theta0, blur = kernels.edge_windows(image, centres[lo:hi], rad[lo:hi], half, 20.0,
                                                                       levels)
        return lo, (hi, gx, gy, inside, origin), theta0, blur

    parts = map_chunks(chunk, len(centres), min_rows=_WINDOW_ROWS)
    theta0, blur = gather_chunks([p[2:] for p in parts])
    min_distance_px = np.ascontiguousarray(_min_distance(options, blur))
    return _CompiledWindows(image, centres, rad, theta0, blur, min_distance_px, float(min_distance_px.min()),
                            _n_samples(options, blur), {p[0]: p[1] for p in parts})


_WINDOW_ROWS = 8
"""Fewest corners in a chunk of the windows and of the chunked edge stage: the same, so that the edge
stage's chunks are the windows' (:meth:`_CompiledWindows.pixels`)."""


def _steps_1_to_3_compiled(gray, corners, radius, half, options):
    """`_steps_1_to_3` by the kernels of :mod:`calib.refine.edge_kernel` (same results)."""
    from calib.refine import edge_kernel  # here: numba loads on the first fit only
    from calib.refine.chunks import in_chunks

    kernels: Any = edge_kernel  # numba dispatchers
    win = _windows_compiled(gray, corners, radius, half, options)
    gx, gy, inside, origin = win.pixels(0, len(win.centres))
    theta0 = win.theta0
    # the maps and the same indices as np.nonzero(maps), in the same order
    maps, c, e, row, col = in_chunks(
        lambda lo, hi: kernels.edge_maps(gx[lo:hi], gy[lo:hi], inside[lo:hi], theta0[lo:hi], win.radius[lo:hi],
                                         EDGE_BAND, win.d_min, EDGE_REL_THRESHOLD, lo), len(win.centres), min_rows=64)
    xy, _, normals, prof = in_chunks(
        lambda lo, hi: kernels.normals_and_profiles(win.image, maps, gx, gy, origin, theta0, c[lo:hi], e[lo:hi],
                                                    row[lo:hi], col[lo:hi], win.n_samples, PROFILE_STEP), len(c),
        min_rows=1024)
    return theta0, win.blur, win.min_distance_px, win.n_samples, c, e, xy, normals, prof


def refine_by_edges(
    gray: NDArray, corners: NDArray, radius: NDArray, options: EdgeOptions = PAPER, *, backend: str | None = None
) -> EdgeResult:
    """Sub-pixel-edge corners (paper, sections 1-2) for all `corners` at once.

    Parameters
    ----------
    gray : (H, W) ndarray
        Single-channel image, any grey unit.
    corners : (N, 2) ndarray
        Coarse corners (x, y), pixels; integer values are pixel centres.
    radius : (N,) ndarray
        Radius of the disc around each corner whose edge pixels are used,
        pixels (about half the local square size).
    options : EdgeOptions
        :data:`PAPER` or :data:`IMPROVED` or a variant.
    backend : {"numba", "numpy"}, optional
        Steps 1-3 (windows, edge angles, blur, edge pixels, 5x5 normals,
        virtual pixels), the arctan fits and steps 5-6 (edge points, lines,
        corner) by the compiled kernels of :mod:`calib.refine.edge_kernel`,
        :mod:`calib.refine.arctan_kernel` and
        :mod:`calib.refine.edge_corner_kernel`, or by the numpy reference
        modules; the same results (``tests/test_edge_kernel.py``,
        ``tests/test_edge_corner_kernel.py``).  Default
        :data:`calib.refine.junction.BACKEND`.

    Returns
    -------
    EdgeResult
    """
    n = len(corners)
    corners = np.asarray(corners, dtype=np.float64)
    radius = np.asarray(radius, dtype=np.float64)
    if n == 0:
        z = np.zeros
        return EdgeResult(z((0, 2)), z(0, np.intp), z((0, 2)), z((0, 2)), z((0, 2, 2)), z((0, 2)), z((0, 2, 2, 2)),
                          z((0, 2, 2)), z(0), z(0, np.intp), z(0), z(0), z((0, 2)), z(0, np.intp), z(0, np.intp), z(0))
    backend = _backend(backend)
    if options.arctan_start not in ("paper", "blur"):
        raise ValueError(f"arctan_start must be 'paper' or 'blur'; got {options.arctan_start!r}")
    if backend == "numba":
        return _edges_by_chunks(gray, corners, radius, options)
    steps = _steps_1_to_4(gray, corners, radius, options, backend)
    return _steps_5_and_6(corners, options, *steps, backend=backend)


def _edges_by_chunks(gray, corners, radius, options) -> EdgeResult:
    """Steps 1-6 by the compiled kernels, each chunk of corners in one thread from its edge pixels to its corner.

    The same results as ``_steps_5_and_6_compiled(corners, options,
    *_steps_1_to_4(..., "numba"))`` (``tests/test_edge_corner_kernel.py``).
    The windows, edge angles and blur of all corners come first (the
    profile length and the least edge-point distance of step 1 are the
    whole image's: :func:`_n_samples`, :func:`_min_distance`); then each
    chunk of corners (:func:`calib.refine.chunks.in_chunks`) runs its edge
    pixels, 5x5 normals, virtual pixels, arctan fits and steps 5-6 in one
    thread.  The per-pixel arrays of a chunk are never gathered into
    arrays of the whole image, and they are used on the core that wrote
    them: with two threads, the staged path's copies between its kernels
    took what the threads gained.  The windows' gradients are no exception:
    each chunk reads those of its windows' chunk (the same bounds,
    :data:`_WINDOW_ROWS`; :meth:`_CompiledWindows.pixels`).  Gathering them
    had cost 0.14-0.20 ms of ``refine_corners`` at 0.7 MP on two threads
    (paired medians of 100 alternating calls in one process).
    """
    from calib.refine.chunks import in_chunks
    from calib.refine.edge_chunk_kernel import edge_chunk  # numba loads on the first fit only

    kernel: Any = edge_chunk  # a numba dispatcher
    win = _windows_compiled(gray, corners, radius, _window_half(radius), options)
    cos_t, sin_t = np.cos(win.theta0), np.sin(win.theta0)
    line_options = _line_options(options)

    def chunk(lo, hi):
        out = kernel(win.image, *win.pixels(lo, hi), win.theta0[lo:hi], win.radius[lo:hi], win.blur[lo:hi],
                     win.centres[lo:hi], cos_t[lo:hi], sin_t[lo:hi], win.min_distance_px[lo:hi], win.d_min, EDGE_BAND, EDGE_REL_THRESHOLD,
                     win.n_samples, PROFILE_STEP, options.arctan_start == "blur", ARCTAN_MAX_ITER,
                     float(options.arctan_tol), *line_options)
        return out[:10] + (out[10] + lo,) + out[11:]  # point_corner: the chunk's corners from lo

    return _edge_result(win.theta0, win.blur, in_chunks(chunk, len(win.centres), min_rows=_WINDOW_ROWS))


def _steps_1_to_4(gray, corners, radius, options, backend):
    """Steps 1-3 (:func:`_steps_1_to_3` or its compiled twin) and the arctan fits of step 4 (eqs. 7-9).

    Returns ``theta0, blur, min_distance_px, n_samples, c, e, xy, normals,
    params, rms, good``: the inputs of steps 5 and 6.
    """
    half = _window_half(radius)
    steps = _steps_1_to_3_compiled if backend == "numba" else _steps_1_to_3
    theta0, blur, min_distance_px, n_samples, c, e, xy, normals, prof = steps(gray, corners, radius, half, options)
    start = blur_start(prof, blur[c], backend=backend) if options.arctan_start == "blur" else None
    params, rms, good = fit_arctan_profiles(prof, max_iter=ARCTAN_MAX_ITER, edge_tol=options.arctan_tol, start=start,
                                            backend=backend)
    return theta0, blur, min_distance_px, n_samples, c, e, xy, normals, params, rms, good


def _steps_5_and_6(corners, options, theta0, blur, min_distance_px, n_samples, c, e, xy, normals, params, rms, good,
                   *, backend):
    """Edge points (eq. 10), arm and edge lines (step 5), Fig. 4 corner (step 6): the numpy reference.

    `backend` is the line fits' (:func:`calib.refine.lines.fit_lines_tls`).
    """
    n = len(corners)
    offset = -params[:, 2] / params[:, 1] - (n_samples + 1) / 2.0  # eq. (10), from the centre pixel
    good = good & (np.abs(offset) <= 1.0)
    points = xy + offset[:, None] * normals
    amp = np.pi * np.abs(params[:, 0])

    # Arms: which side of the corner each edge point lies on, along its edge.
    along = (points[:, 0] - corners[c, 0]) * np.cos(theta0[c, e]) + (points[:, 1] - corners[c, 1]) * np.sin(
        theta0[c, e]
    )
    if options.min_distance is None:
        good &= np.abs(along) >= min_distance_px[c]
    good &= np.isfinite(points).all(axis=1)
    arm = (along > 0).astype(np.intp)
    weight = np.ones(len(c))
    if options.weight_by_fit:
        weight = 1.0 / np.maximum(rms, 1e-3 * np.maximum(amp, 1.0)) ** 2
    keep = np.flatnonzero(good)
    pc, pe, pa, pw, pts = c[keep], e[keep], arm[keep], weight[keep], points[keep]

    arm_group = (pc * 2 + pe) * 2 + pa
    arm_fit = fit_lines_tls(pts, arm_group, 4 * n, weights=pw, robust=options.robust, backend=backend)
    edge_group = pc * 2 + pe
    edge_fit = fit_lines_tls(pts, edge_group, 2 * n, weights=pw, robust=options.robust, backend=backend)

    edge_normal = edge_fit.normal.reshape(n, 2, 2)
    edge_rho = edge_fit.rho.reshape(n, 2)
    arm_normal = arm_fit.normal.reshape(n, 2, 2, 2)
    arm_rho = arm_fit.rho.reshape(n, 2, 2)
    # Orient arm normals like their edge's, so their offsets compare.
    flip = np.einsum("neai,nei->nea", arm_normal, edge_normal) < 0
    arm_normal = np.where(flip[..., None], -arm_normal, arm_normal)
    arm_rho = np.where(flip, -arm_rho, arm_rho)

    centre = intersect_lines(edge_normal[:, 0], edge_rho[:, 0], edge_normal[:, 1], edge_rho[:, 1])
    arm_ok = arm_fit.valid.reshape(n, 2, 2).all(axis=2)
    straight = ~arm_ok | arms_collinear(
        arm_normal[:, :, 0], arm_rho[:, :, 0], arm_normal[:, :, 1], arm_rho[:, :, 1], centre[:, None, :],
        angle_tol_deg=options.angle_tol_deg, offset_tol=options.offset_tol,
    )
    refined, form = corner_from_arm_lines(arm_normal, arm_rho, edge_normal, edge_rho, straight)
    edge_ok = edge_fit.valid.reshape(n, 2).all(axis=1)
    placed = edge_ok & np.isfinite(refined).all(axis=1)
    refined[~placed] = np.nan
    form = np.where(placed, form, 0)

    theta = np.mod(np.arctan2(-edge_normal[..., 0], edge_normal[..., 1]), np.pi)
    theta = np.where(np.isfinite(edge_rho), theta, theta0)
    resid = np.einsum("mi,mi->m", pts, edge_fit.normal[edge_group]) - edge_fit.rho[edge_group]
    line_ss = np.bincount(pc, weights=edge_fit.weight * np.nan_to_num(resid) ** 2, minlength=n)
    wsum = np.bincount(pc, weights=edge_fit.weight, minlength=n)
    line_rms = np.sqrt(line_ss / np.where(wsum > 0, wsum, np.nan))
    n_points = np.bincount(pc, weights=(edge_fit.weight > 0).astype(float), minlength=n).astype(np.intp)
    amp_sum = np.bincount(pc, weights=amp[keep], minlength=n)
    contrast = amp_sum / np.maximum(np.bincount(pc, minlength=n), 1)
    return EdgeResult(
        refined, form, theta, theta0, edge_normal, edge_rho, arm_normal, arm_rho, line_rms, n_points, blur,
        contrast, pts, pc, pe, edge_fit.weight,
    )


def _steps_5_and_6_compiled(corners, options, theta0, blur, min_distance_px, n_samples, c, e, xy, normals, params,
                            rms, good):
    """`_steps_5_and_6` by :func:`calib.refine.edge_corner_kernel.edge_corners` (the same results).

    The angles' cosines and sines and the final ``arctan2`` stay in numpy, as
    in the reference (numpy's vectorised functions may round differently).
    """
    return _edge_result(theta0, blur, _edge_corners_compiled(params, rms, good, xy, normals, c, e, corners,
                                                             np.cos(theta0), np.sin(theta0), min_distance_px, options,
                                                             n_samples))


def _edge_corners_compiled(params, rms, good, xy, normals, c, e, corners, cos_t, sin_t, min_distance_px, options,
                           n_samples):
    """The outputs of :func:`calib.refine.edge_corner_kernel.edge_corners` for these profiles and corners.

    `c` indexes `corners` (and `cos_t`, `sin_t`, `min_distance_px`, the
    cosines and sines of the histogram angles, the least edge-point
    distances); the options are `options`' (robust lines: Tukey's passes).
    """
    from calib.refine.edge_corner_kernel import edge_corners  # here: numba loads on the first fit only

    kernel: Any = edge_corners  # a numba dispatcher
    use_min_distance, weight_by_fit, n_iter, tukey_c, min_scale, cos_angle_tol, offset_tol = _line_options(options)
    return kernel(params, rms, good, xy, normals, c.astype(np.int64), e.astype(np.int64), corners, cos_t, sin_t,
                  np.ascontiguousarray(min_distance_px), use_min_distance, weight_by_fit, int(n_samples), n_iter,
                  tukey_c, min_scale, cos_angle_tol, offset_tol)


def _line_options(options: EdgeOptions) -> tuple:
    """Steps 5-6's options as :func:`calib.refine.edge_corner_kernel.edge_corners` takes them.

    ``use_min_distance, weight_by_fit, n_iter, tukey_c, min_scale,
    cos_angle_tol, offset_tol``: the robust lines' Tukey passes (0 for plain
    TLS), constant and scale floor, the cosine of the arms' collinearity
    tolerance and their offset tolerance (pixels).
    """
    return (options.min_distance is None, bool(options.weight_by_fit), N_ITER if options.robust else 0, TUKEY_C,
            MIN_SCALE, float(np.cos(np.deg2rad(options.angle_tol_deg))), float(options.offset_tol))


def _edge_result(theta0, blur, corners_out) -> EdgeResult:
    """The EdgeResult of :func:`_edge_corners_compiled`'s outputs; the edge angles from the lines (the histogram's where none)."""
    (refined, form, edge_normal, edge_rho, arm_normal, arm_rho, line_rms, n_points, contrast, pts, pc, pe,
     weight) = corners_out
    theta = np.mod(np.arctan2(-edge_normal[..., 0], edge_normal[..., 1]), np.pi)
    theta = np.where(np.isfinite(edge_rho), theta, theta0)
    return EdgeResult(
        refined, form.astype(np.intp), theta, theta0, edge_normal, edge_rho, arm_normal, arm_rho, line_rms,
        n_points.astype(np.intp), blur, contrast, pts, pc.astype(np.intp), pe.astype(np.intp), weight,
    )
