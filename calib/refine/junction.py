"""Beyond the paper: maximum-likelihood fit of a blurred X-junction model.

The edge stage (:mod:`calib.refine.edge_method`) places each corner from
lines through sub-pixel edge points.  Its accuracy is limited by what it
leaves out: the grey values between the edge points, and the blended region
near the corner.  This module fits a model of the whole neighbourhood to the
grey values directly, seeded by the edge result, which for Gaussian noise is
the maximum-likelihood estimate and attains the Cramér-Rao bound of the
model (:mod:`calib.crlb`) up to model error.

Model (grey value of the pixel centred at q, d = q - c)::

    I(q) = A + B . u + (C + D . u) * E1(q) * E2(q)
    E_k  = P(s_k)
    s_k  = n_k . d - kappa_k (t_k . d)^2

with ``t_k = (cos theta_k, sin theta_k)`` the tangent and ``n_k =
(-sin theta_k, cos theta_k)`` the normal of edge k, ``u = (q - q0) / R`` the
position in the window (q0 its centre, R its radius), so that A, B, C, D
describe an affine illumination field on both the mean level and the
contrast, ``sigma`` the optical blur, and ``kappa_k`` the curvature of edge k
(zero for a pinhole camera; from the board's grid neighbours under lens
distortion; held fixed in the fit).  The product ``E1 E2`` is the blurred
``sign(s1) sign(s2)`` exactly for perpendicular edges and a point-symmetric
approximation otherwise; a point-symmetric model error leaves the
least-squares corner unbiased on a window centred at the corner.

Edge profile P (``pixel_model``).  A pixel records the blurred edge averaged
over its area, i.e. the step convolved with the optical Gaussian *and* the
unit pixel box.  Across an edge of normal n the box projects to the sum of
two uniform variables of widths |n_x| and |n_y| (a trapezoid of variance
1/12 for every direction); ``"area"`` (the default) replaces it by a unit
box along the normal, which is exact for edges along the rows or columns,
where the pixel area matters most (sharp focus), and has the right variance
for every other direction.  With ``F(x) = x erf(x) + exp(-x^2) / sqrt(pi)``
(an antiderivative of erf), ``z_pm = (s +- 1/2) / (sqrt(2) sigma)``::

    P(s)            = sqrt(2) sigma [F(z_+) - F(z_-)]                 (B1)
    dP/ds           = erf(z_+) - erf(z_-)                             (B2)
    dP/d(log sigma) = sqrt(2/pi) sigma [exp(-z_+^2) - exp(-z_-^2)]    (B3)

(B1 is the mean of erf(t / (sqrt 2 sigma)) over t in [s - 1/2, s + 1/2].)
``"gaussian"``, the earlier model, uses ``P(s) = erf(s / (sqrt(2) sigma))``
at the pixel centre, the box folded into sigma (``sigma^2 = sigma_optical^2
+ 1/12``): at sharp focus the profile then has the wrong shape, and on an
axis-aligned board with 0.5 px of optical blur and no noise it leaves a
corner error of 1.4e-3 px (half the noise bound at 1.5 grey levels) that
the area profile takes to 2e-6 px (``tests/test_sharp_focus.py``).  With
``"area"`` the fitted sigma is the optical blur alone (0.500 px there).

Implementations (``backend``).  :mod:`calib.refine.junction_kernel` and
:mod:`calib.refine.junction_select_kernel` are the default, compiled with
numba: per corner, one pass over its band pixels evaluates the model and the
Jacobian and a second sums the normal equations, and the corners run in
parallel.  Both backends take erf and exp(-z^2) from the same polynomials
(:func:`erf_and_gauss`).
The numpy code of this module is the reference (``backend="numpy"``); the
two agree to 1e-9 px (``tests/test_junction_kernel.py``).

Unknowns: c (2), theta (2), log sigma, A, B (2), C, D (2): 11 per corner,
solved by Levenberg-Marquardt batched over all corners of an image.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["BACKEND", "PIXEL_MODEL", "Backend", "JunctionFit", "PixelModel", "fit_junctions",
           "junction_pixels", "select_junction_pixels"]

Backend = Literal["numba", "numpy"]

BACKEND: Backend = "numba"
"""Default implementation of the fit: the compiled kernel
(:mod:`calib.refine.junction_kernel`) or the numpy reference of this module."""

_SQRT2 = np.sqrt(2.0)
_SQRT_2_OVER_PI = np.sqrt(2.0 / np.pi)
_SQRT_PI = np.sqrt(np.pi)
PixelModel = Literal["area", "gaussian"]

PIXEL_MODEL: PixelModel = "area"
"""Default edge profile of the model (module docstring): ``"area"``, the
pixel-area average of the blurred edge, or ``"gaussian"``, the erf at the
pixel centre with the pixel area folded into sigma."""
PARAM_NAMES = ("cx", "cy", "theta1", "theta2", "log_sigma", "A", "Bx", "By", "C", "Dx", "Dy")
"""The fit's parameters, in the order of ``JunctionFit.params`` (see the module docstring)."""
N_PARAMS = len(PARAM_NAMES)
P_CORNER = slice(0, 2)
"""cx, cy: the corner, (x, y) pixels."""
P_THETA = slice(2, 4)
"""theta1, theta2: the edges' tangent angles, radians."""
P_LOG_SIGMA = 4
"""log of the blur sigma, pixels."""
P_LINEAR = slice(5, 11)
"""A, Bx, By, C, Dx, Dy: the six grey-level parameters (the model is linear in them)."""
P_LEVEL = 5
"""A: the mean grey level at the window centre."""
P_CONTRAST = 8
"""C: half the grey-level step across the edges at the window centre."""
P_GRADIENTS = [6, 7, 9, 10]
"""Bx, By, Dx, Dy: the illumination gradients of level and contrast over the window."""


@dataclass
class JunctionFit:
    """Result of the junction-model fit, per corner.

    Attributes
    ----------
    corners : (N, 2) float64 ndarray
        (x, y) pixels.
    theta : (N, 2) float64 ndarray
        Edge tangent angles, radians.
    sigma_blur : (N,) float64 ndarray
        Fitted Gaussian blur, pixels: the optical blur alone with the default
        pixel model ``"area"``; optical blur and pixel area together with
        ``"gaussian"`` (module docstring).
    contrast : (N,) float64 ndarray
        ``|C|``: half the grey-level step across the edges at the window centre.
    covariance : (N, 2, 2) float64 ndarray
        Covariance of the corner position, pixels^2, from the residual
        variance and the Gauss-Newton normal matrix.
    residual_rms : (N,) float64 ndarray
        RMS grey-level residual of the fit.
    n_pixels : (N,) int ndarray
        Pixels used.
    converged : (N,) bool ndarray
    params : (N, 11) float64 ndarray
        All parameters, named by :data:`PARAM_NAMES` (see module docstring).
    """

    corners: NDArray[np.float64]
    theta: NDArray[np.float64]
    sigma_blur: NDArray[np.float64]
    contrast: NDArray[np.float64]
    covariance: NDArray[np.float64]
    residual_rms: NDArray[np.float64]
    n_pixels: NDArray[np.intp]
    converged: NDArray[np.bool_]
    params: NDArray[np.float64]

    @property
    def level(self) -> NDArray[np.float64]:
        """(N,) ``A``: the mean grey level at the window centre."""
        return self.params[:, P_LEVEL]


@dataclass(frozen=True)
class _Samples:
    """Pixels of the fit: the band near the edges explicitly, the plateau as sums.

    Plateau pixels (farther than the band from both edges) see the model as
    exactly linear in the six grey-level parameters, ``I = b . lin`` with
    ``b = (1, ux, uy, S, S ux, S uy)`` and S = +-1 the quadrant's sign, so
    their whole contribution to the least-squares problem is the 6x6 matrix
    ``hp = sum b b^T``, the vector ``bp = sum b v`` and ``vvp = sum v^2``,
    computed once per pass.  They pin down the illumination terms, which the
    band alone confuses with a corner shift.
    """

    x: NDArray  # (N, P) pixel centre coordinates of band pixels
    y: NDArray
    v: NDArray  # grey values
    w: NDArray  # 0/1 weights (padding and unused pixels are 0)
    ux: NDArray  # (x - x0) / R
    uy: NDArray
    hp: NDArray  # (N, 6, 6) plateau normal matrix of the linear parameters
    bp: NDArray  # (N, 6)
    vvp: NDArray  # (N,)
    n_plateau: NDArray  # (N,)
    n_band: NDArray | None = None  # (N,) int64: the band pixels in use (the leading slots); None: count `w`

    def band_count(self) -> NDArray:
        """(N,) int64: the band pixels in use per corner (the slots of weight 1, at the front of each row)."""
        if self.n_band is not None:
            return self.n_band
        return np.count_nonzero(self.w, axis=1).astype(np.int64) if self.w.shape[1] else np.zeros(len(self.w), np.int64)


def _band_candidates(centre, theta, band, radius, shape):
    """Integer pixels within `band` of either edge line and `radius` of the corner.

    Each edge is scanned along its major axis (x for edges nearer the
    horizontal, y otherwise): one column (or row) per integer step, and in
    it the pixels within the band across the edge.  Pixels near edge 0 are
    not repeated for edge 1.  This visits O(R * band) pixels per corner
    instead of the O(R^2) of a full window.

    Returns
    -------
    x, y : (N, M) int ndarrays
        Candidate pixel coordinates (clipped into the image).
    use : (N, M) bool ndarray
        Which candidates are band pixels of the disc.
    """
    h, w = shape
    n = len(centre)
    half = int(np.ceil(radius.max())) + 1 if n else 1
    major = np.arange(-half, half + 1)
    reach = int(np.ceil(np.sqrt(2.0) * band.max())) + 1 if n else 1
    minor = np.arange(-reach, reach + 1)
    xs, ys = [], []
    normals = []
    for k in range(2):
        ct, st = np.cos(theta[:, k]), np.sin(theta[:, k])
        normals.append((-st, ct))
        along_x = np.abs(ct) >= np.abs(st)  # scan columns
        # Major coordinate (integer), and the line's minor coordinate there.
        c_major = np.where(along_x, centre[:, 0], centre[:, 1])
        c_minor = np.where(along_x, centre[:, 1], centre[:, 0])
        slope = np.where(along_x, st / np.where(along_x, ct, 1.0), ct / np.where(along_x, 1.0, st))
        m = np.rint(c_major)[:, None] + major[None, :]  # (N, U)
        line_minor = c_minor[:, None] + (m - c_major[:, None]) * slope[:, None]
        q = np.rint(line_minor)[:, :, None] + minor[None, None, :]  # (N, U, V)
        m = np.broadcast_to(m[:, :, None], q.shape)
        x = np.where(along_x[:, None, None], m, q).reshape(n, -1)
        y = np.where(along_x[:, None, None], q, m).reshape(n, -1)
        xs.append(x)
        ys.append(y)
    x = np.concatenate(xs, axis=1)
    y = np.concatenate(ys, axis=1)
    dx, dy = x - centre[:, 0:1], y - centre[:, 1:2]
    s = [np.abs(nx[:, None] * dx + ny[:, None] * dy) for nx, ny in normals]
    m0 = xs[0].shape[1]
    from_edge = np.zeros(x.shape, dtype=bool)
    from_edge[:, m0:] = True
    b = band[:, None]
    use = np.where(from_edge, (s[1] <= b) & (s[0] > b), s[0] <= b)
    use &= (dx * dx + dy * dy <= radius[:, None] ** 2) & (x >= 0) & (x < w) & (y >= 0) & (y < h)
    return np.clip(x, 0, w - 1).astype(np.intp), np.clip(y, 0, h - 1).astype(np.intp), use


FIT_BAND_SIGMAS = 2.0
"""The gap (:func:`select_junction_pixels` ``fit_sigmas``): band pixels within
``FIT_BAND_SIGMAS * sigma + FIT_BAND_OFFSET`` px of an edge (at most the band),
in windows of at least :data:`GAP_MIN_BANDS` bands.

It is for a fit that only seeds another one (the first pass of
:func:`calib.refine.corners.refine_corners`).  On the corner and the angles
alone, the pixels it leaves out carry almost nothing: for one straight edge
under the area model, 0.009 / 0.021 / 0.068 / 0.12 / 0.16 / 0.22 % of the
band's position information at sigma = 0.3 / 0.5 / 1 / 1.5 / 2 / 3 px, and
0.25-2.4 % of the blur's.  But they also pin the four illumination
gradients, which the plateau (in the disc only in a first pass, on a grid
of stride ``R // 12``) and the gradient prior pin only loosely, and a
gradient trades against the corner: with the gradients unknown under the
fit's prior, the corner of a first pass loses 5-17 % of its information
(radius 12-80 px, sigma 0.3-3 px), that of a later pass 0.3-7.5 %
(``benchmarks/band_information.py``).  A gap in every pass moved the
accuracy gate by up to +2.9 % RMS (the ``5mp`` scenario); in the first pass
only, by at most +0.9 % (``barrel``)."""
FIT_BAND_OFFSET = 0.5
"""See :data:`FIT_BAND_SIGMAS`, pixels."""
BAND_SIGMAS = 2.5
"""The band of :func:`select_junction_pixels` (``band_sigmas``): ``max(BAND_MIN, BAND_SIGMAS * sigma) + 1`` px."""
BAND_MIN = 1.5
"""See :data:`BAND_SIGMAS`, pixels."""
PLATEAU_EXTENT = 1.5
"""Plateau pixels lie within this many window radii of the corner when a previous fit is given (``plateau_extent``)."""
OUTLIER_SIGMAS = 4.0
"""Plateau pixels farther than this many noise levels from a previous fit's model are left out (``outlier_sigmas``)."""
GAP_MIN_BANDS = 4.0
"""The gap applies only where the window radius is at least this many bands
(``radius >= 4 band``).  In smaller windows the plateau is too small to pin
the grey levels without the gap's pixels: in a 6 px window at 1.7 px blur the
first pass's blur ran away (5.3 px) and the corner was lost; in a 7 px one at
1.4 px the final corner moved by half its ``sigma_px``."""


def _bands(sigma, radius, band_sigmas, band_min, fit_sigmas, fit_offset):
    """The band (N,), where the plateau starts, and the fitted band (N,) within it, pixels.

    Without a gap (`fit_sigmas` None) the two are the same array.
    """
    sigma = np.asarray(sigma, dtype=np.float64)
    band = np.maximum(band_min, band_sigmas * sigma) + 1.0
    if fit_sigmas is None:
        return band, band
    narrow = np.minimum(band, fit_sigmas * sigma + fit_offset)
    return band, np.where(np.asarray(radius, dtype=np.float64) >= GAP_MIN_BANDS * band, narrow, band)


def select_junction_pixels(
    gray: NDArray,
    centre: NDArray,
    theta: NDArray,
    sigma: NDArray,
    radius: NDArray,
    *,
    band_sigmas: float = BAND_SIGMAS,
    band_min: float = BAND_MIN,
    fit_sigmas: float | None = None,
    fit_offset: float = FIT_BAND_OFFSET,
    plateau_extent: float = PLATEAU_EXTENT,
    linear: NDArray | None = None,
    noise: NDArray | None = None,
    outlier_sigmas: float = OUTLIER_SIGMAS,
    backend: Backend | None = None,
) -> _Samples:
    """Pixels of each corner's disc that lie near one of its two edges.

    Parameters
    ----------
    gray : (H, W) ndarray
        Single-channel image; NaN pixels are masked out (never selected), e.g.
        the markers of a ChArUco board.
    centre : (N, 2) ndarray
        Current corner estimates (x, y), pixels; the disc is centred here.
    theta : (N, 2) ndarray
        Current edge angles, radians.
    sigma : (N,) ndarray
        Current blur estimates, pixels.
    radius : (N,) ndarray
        Disc radius, pixels.
    band_sigmas, band_min : float
        The band: ``band = max(band_min, band_sigmas * sigma) + 1`` pixels
        from either edge line.  The plateau (below) starts beyond it, where
        the model is ``E1 E2 = +-1`` to within 1e-3 at any sigma.
    fit_sigmas, fit_offset : float, optional
        A gap: if `fit_sigmas` is given, the band pixels (the full model)
        are only those within ``band_fit = min(band, fit_sigmas * sigma +
        fit_offset)`` pixels of an edge line, in windows of radius at least
        :data:`GAP_MIN_BANDS` bands, and the pixels between ``band_fit`` and
        ``band`` are not used (:data:`FIT_BAND_SIGMAS` says what that
        costs).  None (the default): the whole band is fitted.
    plateau_extent : float
        Plateau pixels (farther than the band from both edges) are taken
        within ``plateau_extent * radius`` of the corner, and only inside
        the four squares that meet there: closer to each edge line than the
        next parallel grid line, which is at least ``2 radius sin(angle)``
        away (2 radius being the distance to the nearest grid neighbour),
        less the band.
    linear : (N, 6) ndarray, optional
        Grey-level parameters of a previous fit.  Without them the plateau
        stays within the disc; with them it extends to `plateau_extent`, but
        keeps only pixels within `outlier_sigmas` noise levels of the
        model: where an outer square of the board is cut short, or
        something covers a square, its pixels do not follow the pattern.
    noise : (N,) ndarray, optional
        Residual RMS of that previous fit, grey levels (the noise level).
    backend : {"numba", "numpy"}, optional
        The compiled selection (:mod:`calib.refine.junction_select_kernel`)
        or this numpy reference; the same pixels.  Default :data:`BACKEND`.
    """
    n = len(centre)
    band, band_fit = _bands(sigma, radius, band_sigmas, band_min, fit_sigmas, fit_offset)
    if (BACKEND if backend is None else backend) == "numba" and n:
        return _select_compiled(gray, centre, theta, band, band_fit, radius, plateau_extent, linear, noise,
                                outlier_sigmas)
    return _select_numpy(gray, centre, theta, band[:, None], band_fit, radius, plateau_extent, linear, noise,
                         outlier_sigmas)[0]


def junction_pixels(
    gray: NDArray,
    centre: NDArray,
    theta: NDArray,
    sigma: NDArray,
    radius: NDArray,
    *,
    band_sigmas: float = BAND_SIGMAS,
    band_min: float = BAND_MIN,
    fit_sigmas: float | None = None,
    fit_offset: float = FIT_BAND_OFFSET,
    plateau_extent: float = PLATEAU_EXTENT,
    linear: NDArray | None = None,
    noise: NDArray | None = None,
    outlier_sigmas: float = OUTLIER_SIGMAS,
) -> list[NDArray[np.intp]]:
    """The pixels :func:`select_junction_pixels` takes for each corner, as coordinates.

    The same selection (the numpy reference, which the compiled kernel
    matches): the band pixels near the two edges within `radius`, and the
    plateau pixels, within `plateau_extent` * `radius` when `linear` is
    given, on the plateau's grid of stride ``radius // 12`` (1 below 24 px),
    inside the four squares, inside the image, NaN pixels skipped.
    Parameters are those of :func:`select_junction_pixels`.

    Returns
    -------
    list of N (K_i, 2) intp ndarrays
        Integer (x, y) pixel coordinates of each corner's pixels (pixel
        centres, OpenCV convention), band pixels first, then plateau ones.
    """
    band, band_fit = _bands(sigma, radius, band_sigmas, band_min, fit_sigmas, fit_offset)
    samples, plateau, p_off, x0, y0 = _select_numpy(gray, centre, theta, band[:, None], band_fit, radius,
                                                    plateau_extent,
                                                    linear, noise, outlier_sigmas)
    out = []
    for i in range(len(centre)):
        used = samples.w[i] > 0
        band_xy = np.stack([samples.x[i, used], samples.y[i, used]], axis=1)
        rows, cols = np.nonzero(plateau[i])
        plateau_xy = np.stack([x0[i] + p_off[cols], y0[i] + p_off[rows]], axis=1)
        out.append(np.rint(np.concatenate([band_xy, plateau_xy])).astype(np.intp))
    return out


def _select_numpy(gray, centre, theta, band, band_fit, radius, plateau_extent, linear, noise, outlier_sigmas):
    """The numpy reference of :func:`select_junction_pixels`; also the plateau mask (N, W, W) and its grid."""
    h, w = gray.shape
    n = len(centre)
    r = radius[:, None]
    n1 = np.stack([-np.sin(theta[:, 0]), np.cos(theta[:, 0])], axis=1)
    n2 = np.stack([-np.sin(theta[:, 1]), np.cos(theta[:, 1])], axis=1)

    x0 = np.rint(centre[:, 0]).astype(np.intp)
    y0 = np.rint(centre[:, 1]).astype(np.intp)

    def grid(half, stride):
        """Window geometry as (N, W, W) arrays (rows along y), built by broadcasting."""
        off = np.arange(-half, half + 1, stride)
        xs = (x0[:, None] + off)[:, None, :]  # (N, 1, W)
        ys = (y0[:, None] + off)[:, :, None]  # (N, W, 1)
        dx = xs - centre[:, 0, None, None]
        dy = ys - centre[:, 1, None, None]
        s1 = n1[:, 0, None, None] * dx + n1[:, 1, None, None] * dy
        s2 = n2[:, 0, None, None] * dx + n2[:, 1, None, None] * dy
        inside = ((xs >= 0) & (xs < w)) & ((ys >= 0) & (ys < h))
        near = (np.abs(s1) <= band[:, :, None]) | (np.abs(s2) <= band[:, :, None])
        return off, dx, dy, s1, s2, inside, near

    def values(off):
        """Grey values of the windows, (N, W, W), border pixels repeated."""
        rows, cols = np.clip(y0[:, None] + off, 0, h - 1)[:, :, None], np.clip(x0[:, None] + off, 0, w - 1)[:, None, :]
        return gray[rows, cols].astype(np.float64)

    r3 = r[:, :, None]
    band3 = band[:, :, None]

    # Band pixels: every pixel of the disc within band_fit of an edge, found along the edges.
    bx_all, by_all, use = _band_candidates(centre, theta, band_fit, radius, (h, w))
    use &= ~np.isnan(gray[by_all, bx_all])  # NaN: masked out

    # Plateau: inside the four squares that meet at the corner, on a grid of
    # stride ~R/12 (they only pin the six grey-level parameters, for which
    # a few hundred pixels per quadrant are plenty; full resolution in
    # windows up to 24 px).
    extent = 1.0 if linear is None else plateau_extent
    half_p = int(np.ceil(extent * radius.max())) + 1 if n else 1
    stride = max(1, int(radius.max() // PLATEAU_STRIDE_DIVISOR)) if n else 1
    p_off, pdx, pdy, s1, s2, p_inside, p_near = grid(half_p, stride)
    spacing = 2.0 * r3 * np.abs(np.sin(theta[:, 0:1] - theta[:, 1:2]))[:, :, None]
    plateau = (
        p_inside & ~p_near & (np.abs(s1) <= spacing - band3) & (np.abs(s2) <= spacing - band3)
        & (pdx * pdx + pdy * pdy <= (extent * r3) ** 2)
    )
    same = (s1 > 0) == (s2 > 0)  # quadrant sign S = +1
    pv = values(p_off).astype(np.float64)
    plateau &= ~np.isnan(pv)  # NaN: masked out
    pv = np.nan_to_num(pv)
    ux_x = pdx / r3  # (N, 1, W): the window's x offsets / R
    uy_y = pdy / r3  # (N, W, 1)
    if linear is not None:
        sign = np.where(same, 1.0, -1.0)
        level = linear[:, 0, None, None] + linear[:, 1, None, None] * ux_x + linear[:, 2, None, None] * uy_y
        gain = linear[:, 3, None, None] + linear[:, 4, None, None] * ux_x + linear[:, 5, None, None] * uy_y
        resid = np.abs(level + sign * gain - pv)
        scale = np.full((n, 1, 1), np.inf) if noise is None else np.asarray(noise, dtype=np.float64)[:, None, None]
        plateau &= resid <= outlier_sigmas * np.maximum(scale, 0.5)
    # Separable sums over the plateau of x^a y^b (a + b <= 2), of the same
    # times the quadrant sign, and of v x^a y^b (a + b <= 1).
    m_pos = (plateau & same).astype(np.float64)
    m_neg = (plateau & ~same).astype(np.float64)
    xp = np.stack([np.ones_like(ux_x[:, 0]), ux_x[:, 0], ux_x[:, 0] ** 2], axis=1)  # (N, 3, W)
    yp = np.stack([np.ones_like(uy_y[:, :, 0]), uy_y[:, :, 0], uy_y[:, :, 0] ** 2], axis=1)  # (N, 3, W)
    moments = lambda mask: np.matmul(np.matmul(yp, mask), xp.transpose(0, 2, 1))  # noqa: E731  (N, 3b, 3a)
    mom_pos, mom_neg = moments(m_pos), moments(m_neg)
    mom_m, mom_s = mom_pos + mom_neg, mom_pos - mom_neg
    vmom_pos, vmom_neg = moments(m_pos * pv), moments(m_neg * pv)
    vmom_m, vmom_s = vmom_pos + vmom_neg, vmom_pos - vmom_neg
    # Basis (1, ux, uy, S, S ux, S uy) = monomials (a, b) = (0,0), (1,0), (0,1).
    ab = [(0, 0), (1, 0), (0, 1)]
    hp = np.empty((n, 6, 6))
    for i, (ai, bi) in enumerate(ab):
        for j, (aj, bj) in enumerate(ab):
            plain = mom_m[:, bi + bj, ai + aj]
            signed = mom_s[:, bi + bj, ai + aj]
            hp[:, i, j] = hp[:, i + 3, j + 3] = plain  # S^2 = 1
            hp[:, i, j + 3] = hp[:, i + 3, j] = signed
    bp = np.stack([vmom_m[:, b_, a_] for a_, b_ in ab] + [vmom_s[:, b_, a_] for a_, b_ in ab], axis=1)
    vvp = np.einsum("nij,nij->n", m_pos + m_neg, pv * pv)
    n_plateau = mom_m[:, 0, 0]

    # Band pixels, compacted to the front of each row.
    count = use.sum(axis=1)
    p = int(count.max()) if n else 0
    rows, cols = np.nonzero(use)
    slot = (np.cumsum(use, axis=1) - 1)[rows, cols]
    bx = np.zeros((n, p))
    by = np.zeros((n, p))
    bw = np.zeros((n, p))
    v = np.zeros((n, p))
    bx[rows, slot] = bx_all[rows, cols]
    by[rows, slot] = by_all[rows, cols]
    bw[rows, slot] = 1.0
    v[rows, slot] = gray[by_all[rows, cols], bx_all[rows, cols]]
    # Padding slots sit at the window centre with weight 0.
    bx = np.where(bw > 0, bx, centre[:, 0:1])
    by = np.where(bw > 0, by, centre[:, 1:2])
    samples = _Samples(
        bx, by, v, bw, (bx - centre[:, 0:1]) / r, (by - centre[:, 1:2]) / r,
        hp, bp, vvp, n_plateau, count.astype(np.int64),
    )
    return samples, plateau, p_off, x0, y0


def _select_arguments(gray, centre, theta, band, band_fit, radius, plateau_extent, linear, noise, outlier_sigmas):
    """The compiled selection's arguments for corners ``lo:hi``, as ``arguments(lo, hi)``.

    ``select_pixels(*arguments(lo, hi))`` selects those corners' pixels
    (:func:`calib.refine.junction_select_kernel.select_pixels`).  The
    window, grid and band sizes the kernel is given (``max_band``,
    ``half_p``, ``stride``) come from the whole batch, so a corner's pixels
    do not depend on the chunk it lies in.  uint8, uint16 and float64 images
    go to the kernel as they are (one compiled version each, read as float64
    values): converting a whole 13-MP image to float64 costs more than the
    fit of its 54 corners.
    """
    from calib.refine.heap import keep_heap

    keep_heap()  # the (N, P) arrays stay in the heap between calls: no page faults
    f64 = np.float64
    n = len(centre)
    extent = 1.0 if linear is None else float(plateau_extent)
    r_max = radius.max()
    half_p = int(np.ceil(extent * r_max)) + 1
    stride = max(1, int(r_max // PLATEAU_STRIDE_DIVISOR))
    half = np.ceil(radius) + 1
    reach = np.ceil(np.sqrt(2.0) * band_fit) + 1
    max_band = int(np.max(2 * (2 * half + 1) * (2 * reach + 1)))
    lin = np.zeros((n, 6)) if linear is None else np.ascontiguousarray(linear, dtype=f64)
    scale = np.full(n, np.inf) if (linear is None or noise is None) else np.ascontiguousarray(noise, dtype=f64)
    image = _kernel_image(gray)
    c, t, b, bf, r = (np.ascontiguousarray(a, dtype=f64) for a in (centre, theta, band, band_fit, radius))
    has_linear, outlier = linear is not None, float(outlier_sigmas)
    return lambda lo, hi: (image, c[lo:hi], t[lo:hi], b[lo:hi], bf[lo:hi], r[lo:hi], max_band, half_p, stride, extent,
                           has_linear, lin[lo:hi], scale[lo:hi], outlier)


def _select_chunks(gray, centre, theta, band, band_fit, radius, plateau_extent, linear, noise, outlier_sigmas):
    """The compiled selection as ``call(lo, hi)``: the kernel's outputs for corners ``lo:hi`` (see :func:`_select_arguments`)."""
    from calib.refine.junction_select_kernel import select_pixels  # here: numba loads on the first fit only

    select: Any = select_pixels  # a numba dispatcher
    arguments = _select_arguments(gray, centre, theta, band, band_fit, radius, plateau_extent, linear, noise,
                                  outlier_sigmas)
    return lambda lo, hi: select(*arguments(lo, hi))


def _select_compiled(gray, centre, theta, band, band_fit, radius, plateau_extent, linear, noise,
                     outlier_sigmas) -> _Samples:
    """:func:`select_junction_pixels` by the compiled kernel (same pixels, same sums), corners in chunks over threads."""
    from calib.refine.chunks import gather_chunks, map_chunks

    c = np.ascontiguousarray(centre, dtype=np.float64)
    parts = map_chunks(_select_chunks(gray, c, theta, band, band_fit, radius, plateau_extent, linear, noise,
                                      outlier_sigmas), len(c), min_rows=12)
    if len(parts) == 1:  # the kernel's arrays as they are
        bx, by, v, bw, ux, uy, count, hp, bp, vvp, n_plateau = parts[0]
        return _Samples(bx, by, v, bw, ux, uy, hp, bp, vvp, n_plateau, count)
    bx, by, v, bw, ux, uy = _pad_slots([part[:6] for part in parts], c)
    count, hp, bp, vvp, n_plateau = gather_chunks([part[6:] for part in parts])
    return _Samples(bx, by, v, bw, ux, uy, hp, bp, vvp, n_plateau, count)


def _pad_slots(parts: list, centre: NDArray) -> tuple[NDArray, ...]:
    """The band-pixel rows of chunks of corners (``bx, by, bv, bw, ux, uy``), as (N, P) arrays.

    A chunk has as many slots as its fullest corner; the narrower chunks are
    padded as the kernel pads: the corner's centre, grey value 0, weight 0,
    offsets 0.
    """
    if len(parts) == 1:
        return tuple(parts[0])
    p = max(part[0].shape[1] for part in parts)
    out = tuple(np.zeros((len(centre), p)) for _ in range(6))
    out[0][:] = centre[:, :1]
    out[1][:] = centre[:, 1:2]
    lo = 0
    for part in parts:
        hi = lo + len(part[0])
        for full, rows in zip(out, part):
            full[lo:hi, : rows.shape[1]] = rows
        lo = hi
    return out


def _kernel_image(gray: NDArray) -> NDArray:
    """`gray` as a C-contiguous uint8, uint16 or float64 array (no copy when it is one already)."""
    dtype = gray.dtype if gray.dtype in (np.uint8, np.uint16, np.float64) else np.float64
    return np.ascontiguousarray(gray, dtype=dtype)


PLATEAU_STRIDE_DIVISOR = 12
"""Plateau pixels are taken on a grid of stride ``R // 12`` (1 below 24 px)."""


ILLUMINATION_SLOPE = 1e-3
"""Prior scale of illumination gradients: fraction of the grey level per pixel.

Vignetting and uneven lighting change the brightness by up to about 0.1 %
per pixel (50 % from the centre to the corner of a 640x480 frame).  Near the
edges a brightness ramp looks much like a corner shift (both are odd about
the corner), so in windows with few plateau pixels the data alone cannot
tell them apart; a zero-mean Gaussian prior of this scale on the four
gradient parameters (MAP estimate) keeps them physical there and is
negligible where the plateau pins them down.  :func:`fit_junctions` can scale
it and move its mean per corner (``gradient_prior_scale``,
``gradient_prior_mean``; the ChArUco fit: :func:`calib.charuco.refine_charuco`)."""


def _gradient_prior(params, radius, noise_var, scale):
    """Diagonal prior precision (N, 11) for the gradient parameters, in the
    least-squares cost's units: ``noise_var / sd^2`` with ``sd`` the prior
    standard deviation of a gradient over the window radius, grey levels
    (`scale` (N,) times :data:`ILLUMINATION_SLOPE` per pixel)."""
    prec = np.zeros(params.shape)
    level = np.abs(params[:, P_LEVEL]) + np.abs(params[:, P_CONTRAST])
    sd_level = np.maximum(ILLUMINATION_SLOPE * radius * level * scale, 1e-3)
    sd_contrast = np.maximum(ILLUMINATION_SLOPE * radius * np.abs(params[:, P_CONTRAST]) * scale, 1e-3)
    bx, by, dx, dy = P_GRADIENTS
    prec[:, bx] = prec[:, by] = noise_var / sd_level**2
    prec[:, dx] = prec[:, dy] = noise_var / sd_contrast**2
    return prec


ERF_STEP = 0.015625
"""Width of the intervals of ``|z|`` on which :func:`erf_and_gauss` is one polynomial (1/64)."""
ERF_DEGREE = 6
"""Degree of those polynomials (Taylor series of erf about each interval's centre)."""
ERF_FAR = 6.0
"""Beyond ``|z| = 6``, erf(z) = +-1 and exp(-z^2) = 0 (both within 2.3e-16)."""


@functools.cache
def erf_table() -> NDArray[np.float64]:
    """Taylor coefficients of erf about the centres of the intervals of [0, `ERF_FAR`].

    Row i holds ``a_n = erf^(n)(c_i) / n!`` for n = 0 .. `ERF_DEGREE`, about
    ``c_i = (i + 1/2) ERF_STEP``, with ``erf^(n)(c) = 2/sqrt(pi) (-1)^(n-1)
    H_(n-1)(c) exp(-c^2)`` (physicists' Hermite polynomials, by their
    recurrence).  On ``|z - c_i| <= ERF_STEP / 2`` the truncated series is
    within 3.4e-16 of erf and its derivative, times sqrt(pi) / 2, within
    3.8e-14 of exp(-z^2) (``tests/test_junction_kernel.py``).  The compiled
    kernel's time per z goes mostly to gathering a row's coefficients for
    its lanes, not to the 12 multiply-adds: degree 6 on intervals of 1/64
    (7 coefficients) took the junction fit's Levenberg-Marquardt 10-13 %
    less time on the speed images' fits than degree 9 on intervals of 1/16
    (10 coefficients; 3.4e-16 and 8.9e-16); degree 5 (6 coefficients,
    8e-12) gained 2-4 % more.

    Returns
    -------
    (384, 7) float64 ndarray
        Read-only; shared by both backends (the kernel holds it as a constant).
    """
    n_int = int(round(ERF_FAR / ERF_STEP))
    c = (np.arange(n_int) + 0.5) * ERF_STEP
    hermite = np.empty((ERF_DEGREE, n_int))
    hermite[0] = 1.0
    hermite[1] = 2.0 * c
    for n in range(1, ERF_DEGREE - 1):
        hermite[n + 1] = 2.0 * c * hermite[n] - 2.0 * n * hermite[n - 1]
    table = np.empty((n_int, ERF_DEGREE + 1))
    table[:, 0] = [math.erf(ci) for ci in c]
    gauss = (2.0 / math.sqrt(math.pi)) * np.exp(-c * c)
    for n in range(1, ERF_DEGREE + 1):
        table[:, n] = gauss * (-1.0) ** (n - 1) * hermite[n - 1] / math.factorial(n)
    table.flags.writeable = False
    return table


def erf_and_gauss(z: NDArray) -> tuple[NDArray, NDArray]:
    """``erf(z)`` and ``exp(-z^2)`` from one polynomial per interval (:func:`erf_table`).

    The model's edge profiles need both at the same points; the polynomial
    and its derivative give both for about the cost of ``exp`` alone (the
    compiled kernel's ``_erf_gauss`` is the same formula, term by term).
    Beyond ``|z| >= ERF_FAR`` they are +-1 and 0.
    """
    table = erf_table()
    az = np.abs(z)
    i = np.minimum((az * (1.0 / ERF_STEP)).astype(np.intp), len(table) - 1)
    u = az - (i + 0.5) * ERF_STEP
    p = table[i, ERF_DEGREE]
    d = np.zeros_like(u)
    for n in range(ERF_DEGREE - 1, -1, -1):
        d = d * u + p
        p = p * u + table[i, n]
    far = az >= ERF_FAR
    e = np.where(far, 1.0, p)
    return np.where(z < 0, -e, e), np.where(far, 0.0, (0.5 * _SQRT_PI) * d)


def _model(params, kappa, s: _Samples, with_jacobian: bool, pixel_model: PixelModel = "area"):
    """Model grey values (N, P) and, optionally, the weighted Jacobian (N, 11, P).

    The Jacobian rows of unused pixels (weight 0) are zero.
    """
    cx, cy, th1, th2, log_sig = (params[:, i : i + 1] for i in range(5))
    a, bx, by, c, ex, ey = (params[:, i : i + 1] for i in range(5, 11))
    sig = np.exp(log_sig)
    dx = s.x - cx
    dy = s.y - cy
    inv = 1.0 / (_SQRT2 * sig)
    E, D, L, along_k, across_k, cs = [], [], [], [], [], []
    for k, th in enumerate((th1, th2)):
        ct, st = np.cos(th), np.sin(th)
        along = ct * dx + st * dy
        across = -st * dx + ct * dy
        sk = across - kappa[:, k : k + 1] * along * along
        if pixel_model == "area":
            # The erf averaged over a unit box along the normal (module docstring, eq. B1-B3).
            za, zb = (sk + 0.5) * inv, (sk - 0.5) * inv
            (ea, xa), (eb, xb) = erf_and_gauss(za), erf_and_gauss(zb)
            E.append((_SQRT2 * sig) * (za * ea - zb * eb + (xa - xb) / _SQRT_PI))
            if with_jacobian:
                D.append(ea - eb)
                L.append((_SQRT_2_OVER_PI * sig) * (xa - xb))
        else:
            ez, xz = erf_and_gauss(sk * inv)
            E.append(ez)
            if with_jacobian:
                dk = (_SQRT_2_OVER_PI / sig) * xz
                D.append(dk)
                L.append(-sk * dk)
        if with_jacobian:
            along_k.append(along)
            across_k.append(across)
            cs.append((ct, st))
    prod = E[0] * E[1]
    gain = c + ex * s.ux + ey * s.uy
    model = a + bx * s.ux + by * s.uy + gain * prod
    if not with_jacobian:
        return model, None
    jac = np.empty((model.shape[0], N_PARAMS, model.shape[1]))  # (N, 11, P): rows contiguous
    scale = gain * s.w
    d1 = scale * E[1] * D[0]  # dI/ds1, weighted
    d2 = scale * E[0] * D[1]
    k1, k2 = 2.0 * kappa[:, 0:1] * along_k[0], 2.0 * kappa[:, 1:2] * along_k[1]
    (c1, s1), (c2, s2) = cs
    jac[:, 0] = d1 * (s1 + k1 * c1) + d2 * (s2 + k2 * c2)
    jac[:, 1] = d1 * (k1 * s1 - c1) + d2 * (k2 * s2 - c2)
    jac[:, 2] = -d1 * (along_k[0] + k1 * across_k[0])
    jac[:, 3] = -d2 * (along_k[1] + k2 * across_k[1])
    jac[:, 4] = scale * (E[1] * L[0] + E[0] * L[1])
    jac[:, 5] = s.w
    jac[:, 6] = s.ux * s.w
    jac[:, 7] = s.uy * s.w
    pw = prod * s.w
    jac[:, 8] = pw
    jac[:, 9] = s.ux * pw
    jac[:, 10] = s.uy * pw
    return model, jac


def _linear_start(params, kappa, s: _Samples, pixel_model: PixelModel = "area"):
    """Solve the six linear parameters for fixed geometry (one LS solve).

    The model is linear in them; its Jacobian rows 5..10 are the basis.
    """
    _, jac = _model(params, kappa, s, True, pixel_model)
    basis = jac[:, 5:, :]  # (N, 6, P), weighted
    h = np.matmul(basis, basis.transpose(0, 2, 1)) + s.hp + 1e-9 * np.eye(6)
    g = np.matmul(basis, (s.v * s.w)[..., None])[..., 0] + s.bp
    params[:, P_LINEAR] = np.linalg.solve(h, g[..., None])[..., 0]
    return params


def fit_junctions(
    gray: NDArray,
    seed_corners: NDArray,
    seed_theta: NDArray,
    seed_sigma: NDArray,
    radius: NDArray,
    *,
    kappa: NDArray | None = None,
    n_passes: int = 2,
    max_iter: int = 20,
    start: NDArray | None = None,
    noise: NDArray | None = None,
    backend: Backend | None = None,
    pixel_model: PixelModel | None = None,
    gradient_prior_scale: NDArray | None = None,
    gradient_prior_mean: NDArray | None = None,
    step_tol: float | None = None,
    fit_sigmas: float | None = None,
    covariance: bool = True,
) -> JunctionFit:
    """Fit the blurred X-junction model at every corner (see module docstring).

    Parameters
    ----------
    gray : (H, W) ndarray
        Single-channel image, any grey unit.
    seed_corners : (N, 2) ndarray
        Start positions (x, y), pixels, e.g. the edge stage's corners.
    seed_theta : (N, 2) ndarray
        Start edge angles, radians.
    seed_sigma : (N,) ndarray
        Start blur, pixels.
    radius : (N,) ndarray
        Radius of the disc of pixels used, pixels (half the square size).
    kappa : (N, 2) ndarray, optional
        Fixed curvature of each edge, 1/pixels (see module docstring);
        zero if None.
    n_passes : int
        Each pass re-selects the pixels around the current estimate (the
        window is re-centred) and iterates from there.
    max_iter : int
        Levenberg-Marquardt iterations per pass.
    start : (N, 11) ndarray, optional
        All parameters of a previous fit to start from (its grey-level
        parameters then need no linear start).
    noise : (N,) ndarray, optional
        Residual RMS of that previous fit, grey levels.
    backend : {"numba", "numpy"}, optional
        ``"numba"``: the compiled kernel of :mod:`calib.refine.junction_kernel`;
        ``"numpy"``: the reference implementation in this module (same
        estimator, same results to 1e-9 px, 10-50x slower).  Default
        :data:`BACKEND`.
    pixel_model : {"area", "gaussian"}, optional
        The model's edge profile (module docstring); default
        :data:`PIXEL_MODEL`.  With ``"area"`` the fitted blur is the optical
        blur alone, and `seed_sigma` (a blur of the pixel values, e.g. the
        edge stage's) loses the pixel box's variance 1/12 px^2 first.
    gradient_prior_scale : (N,) ndarray, optional
        Per corner, the prior standard deviation of the four illumination
        gradients in units of :data:`ILLUMINATION_SLOPE` (dimensionless,
        > 0); 1 (the default) for every corner when None.  A value below 1
        pins the gradients harder where the data leave them loose (e.g. a
        ChArUco window whose white plateau is masked, see
        :func:`calib.charuco.refine_charuco`).
    gradient_prior_mean : (N, 4) ndarray, optional
        Per corner, the prior mean of ``Bx, By, Dx, Dy`` (:data:`P_GRADIENTS`,
        grey levels over the window radius), e.g. an illumination field
        fitted over a whole board; zero (the default) when None.
    step_tol : float, optional
        Corner step below which a corner's fit stops, pixels (see
        `_levenberg_marquardt`); default :data:`STEP_TOL`.  A looser stop
        suits a fit that only seeds another one.
    fit_sigmas : float, optional
        Fit only the band pixels within ``fit_sigmas * sigma + 0.5`` px of an
        edge, with a gap before the plateau
        (:func:`select_junction_pixels`; what it costs:
        :data:`FIT_BAND_SIGMAS`); for a fit that only seeds another one.
        None (the default): the whole band.
    covariance : bool
        False: ``JunctionFit.covariance`` is left NaN, not computed (for a
        fit that only starts another one: the covariance's solves cost
        about 2.5 us a corner).
    """
    backend = BACKEND if backend is None else backend
    step_tol = STEP_TOL if step_tol is None else float(step_tol)
    if not step_tol > 0:
        raise ValueError(f"step_tol must be a positive number of pixels; got {step_tol!r}")
    pixel_model = PIXEL_MODEL if pixel_model is None else pixel_model
    if pixel_model not in ("area", "gaussian"):
        raise ValueError(f"pixel_model must be 'area' or 'gaussian'; got {pixel_model!r}")
    if backend not in ("numba", "numpy"):
        raise ValueError(f"backend must be 'numba' or 'numpy'; got {backend!r}")
    n = len(seed_corners)
    kappa = np.zeros((n, 2)) if kappa is None else np.asarray(kappa, dtype=np.float64)
    if gradient_prior_scale is None:
        prior_scale = np.ones(n)
    else:
        prior_scale = np.asarray(gradient_prior_scale, dtype=np.float64).reshape(-1)
        if prior_scale.shape != (n,) or not np.all(prior_scale > 0):
            raise ValueError(f"gradient_prior_scale must be {n} positive numbers; got shape {prior_scale.shape}")
    prior_mean = np.zeros((n, N_PARAMS))
    if gradient_prior_mean is not None:
        mean4 = np.asarray(gradient_prior_mean, dtype=np.float64)
        if mean4.shape != (n, 4) or not np.isfinite(mean4).all():
            raise ValueError(f"gradient_prior_mean must be ({n}, 4) finite numbers; got shape {mean4.shape}")
        prior_mean[:, P_GRADIENTS] = mean4
    params = np.zeros((n, N_PARAMS))
    if start is not None:
        params[:] = start
    else:
        params[:, P_CORNER] = seed_corners
        params[:, P_THETA] = seed_theta
        seed_sigma = np.asarray(seed_sigma, dtype=np.float64)
        if pixel_model == "area":
            seed_sigma = np.sqrt(np.maximum(seed_sigma**2 - 1.0 / 12.0, 0.09))
        params[:, P_LOG_SIGMA] = np.log(np.maximum(seed_sigma, 0.3))
    converged = np.zeros(n, dtype=bool)
    block: list[NDArray] = []
    for i_pass in range(n_passes):
        linear = None if (i_pass == 0 and start is None) else params[:, P_LINEAR]
        linear_start = i_pass == 0 and start is None
        if backend == "numba" and n:
            last = covariance and i_pass + 1 == n_passes  # the last pass's chunks also solve for the covariance
            params, cost, h, converged, n_band, n_plateau, *block = _pass_compiled(
                gray, params, kappa, radius, fit_sigmas=fit_sigmas, linear=linear, noise=noise, max_iter=max_iter,
                linear_start=linear_start, pixel_model=pixel_model, prior_scale=prior_scale, prior_mean=prior_mean,
                step_tol=step_tol, covariance=last)
        else:
            s = select_junction_pixels(gray, params[:, P_CORNER], params[:, P_THETA], np.exp(params[:, P_LOG_SIGMA]),
                                       radius, linear=linear, noise=noise, backend=backend, fit_sigmas=fit_sigmas)
            n_band, n_plateau = s.band_count(), s.n_plateau
            if linear_start:
                params = _linear_start(params, kappa, s, pixel_model)
            params, cost, h, converged = _levenberg_marquardt(params, kappa, s, max_iter, radius,
                                                              step_tol=step_tol, pixel_model=pixel_model,
                                                              fast_stop=FAST_STOP,
                                                              prior_scale=prior_scale, prior_mean=prior_mean)
        n_used = n_band + n_plateau
        dof = np.maximum(n_used - N_PARAMS, 1.0)
        if i_pass + 1 < n_passes:
            noise = np.sqrt(cost / dof)
    if covariance:
        cov = _corner_covariance(h, backend, block[0] if block else None) * (cost / dof)[:, None, None]
    else:
        cov = np.full((n, 2, 2), np.nan)
    return JunctionFit(
        corners=params[:, P_CORNER].copy(),
        theta=params[:, P_THETA].copy(),
        sigma_blur=np.exp(params[:, P_LOG_SIGMA]),
        contrast=np.abs(params[:, P_CONTRAST]),
        covariance=cov,
        residual_rms=np.sqrt(cost / np.maximum(n_used, 1.0)),
        n_pixels=n_used.astype(np.intp),
        converged=converged,
        params=params,
    )


def _corner_covariance(h: NDArray, backend: Backend, block: NDArray | None = None) -> NDArray:
    """``inv(h)[:, 0:2, 0:2]`` for (N, 11, 11) normal matrices; a singular one's block by the pseudo-inverse.

    With the numba backend, `block` is the compiled solve's block when it
    was computed already (per chunk of corners, :func:`_pass_compiled`).
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        if backend == "numba":
            if block is None:
                from calib.refine.junction_kernel import corner_covariance

                block = corner_covariance(np.ascontiguousarray(h, dtype=np.float64))
            if np.isfinite(block).all():  # the usual case: no corner to look at
                return block
            bad = ~np.isfinite(block).all(axis=(1, 2)) & np.isfinite(h).all(axis=(1, 2))
            if bad.any():
                block[bad] = np.linalg.pinv(h[bad])[:, 0:2, 0:2]
            return block
        try:
            return np.linalg.inv(h)[:, 0:2, 0:2]
        except np.linalg.LinAlgError:
            return np.linalg.pinv(h)[:, 0:2, 0:2]


def _lm_arguments(params, kappa, prior_scale, prior_mean, max_iter, linear_start, pixel_model: PixelModel,
                  step_tol: float):
    """The compiled fit's arguments besides the pixels for corners ``lo:hi``, as ``arguments(lo, hi)``.

    ``params, kappa, prior_scale, prior_mean`` of those corners and
    ``linear_start, max_iter, step_tol, ls_lo, ls_hi, area, fast_tol``, as
    :func:`calib.refine.junction_pass_kernel.select_and_fit` takes them
    after the selection's (:func:`calib.refine.junction_kernel.lm_fit`'s
    arguments but the pixels and the radius).
    """
    f64 = np.float64
    lo_sigma, hi_sigma = LOG_SIGMA_BOUNDS[pixel_model]
    p, k, ps, pm = (np.ascontiguousarray(a, dtype=f64) for a in (params, kappa, prior_scale, prior_mean))
    options = (bool(linear_start), int(max_iter), float(step_tol), lo_sigma, hi_sigma, pixel_model == "area",
               step_tol if FAST_STOP else 0.0)
    return lambda lo, hi: (p[lo:hi], k[lo:hi], ps[lo:hi], pm[lo:hi], *options)


def _pass_compiled(gray, params, kappa, radius, *, fit_sigmas, linear, noise, max_iter, linear_start,
                   pixel_model: PixelModel, prior_scale, prior_mean, step_tol: float, covariance: bool = False):
    """One pass of :func:`fit_junctions` by the compiled kernels: pixel selection, then the fit, per chunk of corners.

    The same pixels and fit as :func:`select_junction_pixels` followed by
    the compiled fit on all corners at once, but each chunk of corners is selected and fitted
    in one thread, one after the other: the selection's (N, P) pixel arrays
    are never gathered from the chunks into one (with two threads that
    copy, about 0.3 ms a pass at 0.7 MP, took what the threads gained), and
    they are fitted on the core that wrote them.

    With `covariance`, each chunk also solves its corners' normal matrices
    for the corner block of their inverse (:func:`calib.refine.junction_kernel.corner_covariance`,
    the same values as on all corners at once).

    Returns ``(params, cost, h, converged, band pixels, plateau pixels)``
    per corner, and the (N, 2, 2) blocks with `covariance`.
    """
    from calib.refine.chunks import in_chunks
    from calib.refine.junction_pass_kernel import select_and_fit  # here: numba loads on the first fit only

    kernel: Any = select_and_fit  # a numba dispatcher
    n = len(params)
    centre = np.ascontiguousarray(params[:, P_CORNER])
    sigma = np.exp(params[:, P_LOG_SIGMA])
    band, band_fit = _bands(sigma, radius, BAND_SIGMAS, BAND_MIN, fit_sigmas, FIT_BAND_OFFSET)
    select_arguments = _select_arguments(gray, centre, params[:, P_THETA], band, band_fit, radius, PLATEAU_EXTENT,
                                         linear, noise, OUTLIER_SIGMAS)
    fit_arguments = _lm_arguments(params, kappa, prior_scale, prior_mean, max_iter, linear_start, pixel_model,
                                  step_tol)

    def chunk(lo, hi):
        out = kernel(*select_arguments(lo, hi), *fit_arguments(lo, hi), covariance)
        return out if covariance else out[:6]

    return in_chunks(chunk, n, min_rows=12)


def _subset(s: _Samples, idx) -> _Samples:
    fields: list[Any] = [None if getattr(s, f) is None else getattr(s, f)[idx] for f in s.__dataclass_fields__]
    return _Samples(*fields)


def _plateau_terms(params, s: _Samples):
    """Plateau contributions: cost (N,), gradient of the linear parameters (N, 6)."""
    lin = params[:, P_LINEAR]
    h_lin = np.matmul(s.hp, lin[..., None])[..., 0]
    grad = h_lin - s.bp
    cost = np.einsum("ni,ni->n", lin, h_lin) - 2.0 * np.einsum("ni,ni->n", lin, s.bp) + s.vvp
    # A sum of squares, expanded: rounding can take a perfect fit below zero.
    return np.maximum(cost, 0.0), grad


STEP_TOL = 1e-3
"""Corner step below which the fit has converged, pixels."""

FAST_STOP = True
"""Take the last step (below `STEP_TOL`) without evaluating the model there
(see `_levenberg_marquardt`); both backends."""

LOG_SIGMA_BOUNDS = {"area": (-1.9, 2.5), "gaussian": (-1.4, 2.5)}
"""Bounds of the fitted log blur per pixel model: 0.15 (optical blur alone,
the pixel box is modelled) or 0.25 px (optical and pixel blur together, at
least the box's 0.29 px) to 12 px."""


def _levenberg_marquardt(params, kappa, s: _Samples, max_iter, radius, *, step_tol=STEP_TOL,
                         log_sigma_bounds=None, pixel_model: PixelModel = "area", fast_stop: bool = True,
                         prior_scale=None, prior_mean=None):
    """Batched Levenberg-Marquardt; corners leave the batch once converged.

    A corner has converged when an accepted step moves it by less than
    `step_tol` pixels or lowers the cost by less than a relative 1e-9 (a fiftieth of the position uncertainty of a typical
    corner, see :mod:`calib.crlb`), or when damping has grown so large that
    no step lowers the cost (it sits at a minimum to numerical precision).
    With `fast_stop`, a step below `step_tol` is the last one and is taken
    without evaluating the model there (the Gauss-Newton step from within
    0.001 px of the minimum): the corner is where the confirming evaluation
    would have accepted it, one model pass per corner and fit sooner; the
    normal matrix and cost for the covariance stay those of the previous
    point, the cost is the quadratic model's prediction there (``sigma_px``
    changes by at most 1.3 % on five test scenes, the corners not at all).
    The blur is kept within ``exp(log_sigma_bounds)`` pixels: below 0.25 px
    a Gaussian no longer describes an edge that the pixel area already
    spreads over sigma = 0.29 px.
    """
    n = len(params)
    params = params.copy()
    log_sigma_bounds = LOG_SIGMA_BOUNDS[pixel_model] if log_sigma_bounds is None else log_sigma_bounds
    lam = np.full(n, 1e-3)
    converged = np.zeros(n, dtype=bool)
    last_move = np.full(n, np.inf)
    eye = np.eye(N_PARAMS)
    model, jac = _model(params, kappa, s, True, pixel_model)
    res = (model - s.v) * s.w
    data_cost = np.einsum("np,np->n", res, res) + _plateau_terms(params, s)[0]
    n_data = s.w.sum(axis=1) + s.n_plateau
    prior_scale = np.ones(n) if prior_scale is None else prior_scale
    prior = _gradient_prior(params, radius, data_cost / np.maximum(n_data - N_PARAMS, 1.0), prior_scale)
    prior_mean = np.zeros(params.shape) if prior_mean is None else prior_mean
    off = params - prior_mean
    cost = data_cost + np.einsum("ni,ni,ni->n", prior, off, off)
    active = np.arange(n)
    sa, ka, res_a, jac_a = s, kappa, res, jac
    for _ in range(max_iter):
        if len(active) == 0:
            break
        h = np.matmul(jac_a, jac_a.transpose(0, 2, 1))
        g = np.matmul(jac_a, res_a[..., None])[..., 0]
        h[:, 5:, 5:] += sa.hp
        g[:, 5:] += _plateau_terms(params[active], sa)[1]
        pa = prior[active]
        h += pa[:, :, None] * eye
        g += pa * (params[active] - prior_mean[active])
        diag = np.einsum("nii->ni", h)
        damped = h + lam[active, None, None] * (diag[:, :, None] * eye) + 1e-12 * eye
        step = -np.linalg.solve(damped, g[..., None])[..., 0]
        # Trust region: at most 1 px of corner motion and 0.1 rad of edge
        # rotation per iteration, so that a fit that is not an X-junction
        # wanders off slowly (and is then rejected) instead of jumping.
        shrink = np.minimum(1.0, np.minimum(1.0 / np.maximum(np.hypot(step[:, 0], step[:, 1]), 1e-12),
                                            0.1 / np.maximum(np.abs(step[:, 2:4]).max(axis=1), 1e-12)))
        step *= shrink[:, None]
        trial = params[active] + step
        trial[:, 4] = np.clip(trial[:, 4], *log_sigma_bounds)
        small = (np.hypot(step[:, 0], step[:, 1]) < step_tol) if fast_stop else np.zeros(len(active), dtype=bool)
        m_trial, j_trial = _model(trial, ka, sa, True, pixel_model)
        r_trial = (m_trial - sa.v) * sa.w
        off = trial - prior_mean[active]
        c_trial = (np.einsum("np,np->n", r_trial, r_trial) + _plateau_terms(trial, sa)[0]
                   + np.einsum("ni,ni,ni->n", prior[active], off, off))
        better = (c_trial <= cost[active]) & ~small
        # taken unevaluated: the quadratic model's cost, the previous residuals and Jacobian
        params[active[small]] = trial[small]
        last_move[active[small]] = np.hypot(step[small, 0], step[small, 1])
        if small.any():
            st = step[small]
            pred = np.einsum("ni,ni->n", st, g[small] + 0.5 * np.einsum("nij,nj->ni", h[small], st))
            cost[active[small]] += np.minimum(pred, 0.0)
        tiny_gain = better & (cost[active] - c_trial <= 1e-9 * cost[active])
        acc = active[better]
        params[acc] = trial[better]
        cost[acc] = c_trial[better]
        last_move[acc] = np.hypot(step[better, 0], step[better, 1])
        res_a = np.where(better[:, None], r_trial, res_a)
        jac_a = np.where(better[:, None, None], j_trial, jac_a)
        lam[active] = np.where(better, np.maximum(lam[active] * 0.2, 1e-7), lam[active] * 10.0)
        done = small | (better & (np.hypot(step[:, 0], step[:, 1]) < step_tol)) | tiny_gain | (lam[active] > 1e5)
        converged[active[done]] = True
        keep = ~done
        if not keep.all():
            res[active[done]] = res_a[done]
            jac[active[done]] = jac_a[done]
            active = active[keep]
            sa, ka, res_a, jac_a = _subset(sa, keep), ka[keep], res_a[keep], jac_a[keep]
    res[active] = res_a
    jac[active] = jac_a
    # Still creeping at the end (a flat valley, typically the blur of a very
    # sharp image): converged if the last steps were below 10 x step_tol.
    converged |= last_move < 10 * step_tol
    h = np.matmul(jac, jac.transpose(0, 2, 1))
    h[:, 5:, 5:] += s.hp
    h += prior[:, :, None] * eye
    off = params - prior_mean
    cost = cost - np.einsum("ni,ni,ni->n", prior, off, off)  # data part only
    return params, cost, h, converged
