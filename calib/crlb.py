"""Cramér–Rao lower bound of a checkerboard corner's position.

The bound answers "how well could *any* unbiased refiner place this corner,
given the blur, the noise, the contrast and the pixels around it?".  The
benchmarks divide each method's RMS error by it (``benchmarks/accuracy.py``),
so a ratio near 1 means a refiner has no accuracy left to gain under the
model.

Model
-----
A blurred X-junction of two straight lines through the corner ``c``,

.. math::

    I(q) = m + \\frac{a}{2} E_1(q) E_2(q), \\qquad
    E_i(q) = \\operatorname{erf}\\Big(\\frac{s_i(q)}{\\sqrt{2}\\,\\sigma_e}\\Big), \\qquad
    s_i(q) = n_i \\cdot (q - c),

with ``n_i = (-sin theta_i, cos theta_i)`` the normal of line ``i`` (direction
``theta_i``), ``sigma_e^2 = sigma_blur^2 + 1/12`` (the unit pixel box
approximated by a Gaussian of the same variance), ``m = (low + high) / 2``
and ``a = high - low``.  The unknowns are ``p = (c_x, c_y, theta_1, theta_2,
m, a)``; the blur is known.  With ``gradient_prior`` (:func:`corner_crlb`) the
four illumination gradients of the junction fit (:mod:`calib.refine.junction`)
are unknowns too, ``I(q) = m + B . u + (a / 2 + D . u) E_1 E_2`` with ``u =
(q - c) / radius``, under a Gaussian prior of their size or none.  The pixels used are those whose centres lie in
the disc ``|q - c| <= radius``, normally half the local square size, where
the two-line model holds.

Coordinates are (x, y) pixels; integer values are pixel centres (OpenCV's
convention, see ``docs/conventions.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import erf

__all__ = [
    "corner_crlb",
    "crlb_for_synthetic",
    "fisher_information",
    "junction_fisher",
    "junction_intensity",
    "synthetic_edge_angles",
]

PixelModel = Literal["gaussian", "area"]

_MAX_CHUNK_VALUES = 2_000_000  # model values per evaluation chunk (memory bound)
_POSITION_STEP = 1e-3  # pixels, central-difference step of c_x, c_y
_EDGE_SHIFT_STEP = 1e-3  # pixels that a theta step moves the line at the disc's rim


def junction_intensity(
    q_x: ArrayLike,
    q_y: ArrayLike,
    params: ArrayLike,
    *,
    blur_sigma: float,
    pixel_model: PixelModel = "gaussian",
    subsamples: int = 4,
) -> NDArray[np.float64]:
    """Grey level of the blurred X-junction model at pixel centres.

    Parameters
    ----------
    q_x, q_y : (..., M) array_like
        Pixel-centre coordinates, in pixels.
    params : (..., 6) array_like
        ``(c_x, c_y, theta_1, theta_2, m, a)``: the corner in pixels, the two
        line directions in radians, the mean grey level and the contrast
        ``high - low``, in grey units.  Broadcast against `q_x` as
        ``params[..., None, k]``.
    blur_sigma : float
        Standard deviation of the Gaussian optical blur, in pixels.
    pixel_model : {"gaussian", "area"}
        ``"gaussian"``: the value at the pixel centre with
        ``sigma_e^2 = blur_sigma^2 + 1/12``.  ``"area"``: the mean over
        ``subsamples^2`` points spread over the unit pixel, each with
        ``sigma_e = blur_sigma``.
    subsamples : int
        Sub-samples per pixel side for ``pixel_model="area"``.

    Returns
    -------
    (..., M) float64 ndarray
        Model grey levels.
    """
    q_x = np.asarray(q_x, dtype=np.float64)
    q_y = np.asarray(q_y, dtype=np.float64)
    p = np.asarray(params, dtype=np.float64)
    c_x, c_y, theta_1, theta_2, mean, amplitude = (p[..., k, None] for k in range(6))
    if pixel_model == "gaussian":
        offsets = np.zeros(1)
        sigma_e = math.sqrt(blur_sigma**2 + 1.0 / 12.0)
    else:
        offsets = (np.arange(subsamples) + 0.5) / subsamples - 0.5
        sigma_e = blur_sigma
    scale = 1.0 / (math.sqrt(2.0) * sigma_e)
    d_x = q_x - c_x
    d_y = q_y - c_y
    n1_x, n1_y = -np.sin(theta_1), np.cos(theta_1)
    n2_x, n2_y = -np.sin(theta_2), np.cos(theta_2)
    total = np.zeros(np.broadcast_shapes(d_x.shape, amplitude.shape))
    for o_y in offsets:
        for o_x in offsets:
            e_1 = erf(scale * (n1_x * (d_x + o_x) + n1_y * (d_y + o_y)))
            e_2 = erf(scale * (n2_x * (d_x + o_x) + n2_y * (d_y + o_y)))
            total += e_1 * e_2
    return mean + 0.5 * amplitude * total / offsets.size**2


def fisher_information(
    model: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    params: ArrayLike,
    steps: ArrayLike,
    *,
    weights: ArrayLike,
    noise_variance: ArrayLike,
) -> NDArray[np.float64]:
    """Fisher information of a pixel model under white Gaussian noise.

    Parameters
    ----------
    model : callable
        ``model(params) -> (N, M)`` grey levels of the M pixels of each of N
        problems, for ``params`` of shape (N, P).
    params : (N, P) array_like
        Parameter values at which the information is evaluated.
    steps : (N, P) or (P,) array_like
        Central-difference step of each parameter, in its own unit.
    weights : (N, M) array_like
        1 for the pixels that take part, 0 for the others.
    noise_variance : (N,) array_like or float
        Variance of the noise of one pixel, in grey units squared.

    Returns
    -------
    (N, P, P) float64 ndarray
        ``F = J^T W J / sigma_n^2`` with ``J[m, k] = dI_m / dp_k`` from
        central differences, ``(I(p + h_k) - I(p - h_k)) / (2 h_k)``
        (truncation error ``O(h^2)``).

    Notes
    -----
    For observations ``I_m + n_m`` with ``n_m ~ N(0, sigma_n^2)`` independent,
    the log-likelihood's curvature is ``F_kl = sum_m (dI_m/dp_k)(dI_m/dp_l) /
    sigma_n^2``, and any unbiased estimator of ``p`` has covariance at least
    ``F^-1``.
    """
    p = np.asarray(params, dtype=np.float64)
    n, n_params = p.shape
    h = np.broadcast_to(np.asarray(steps, dtype=np.float64), (n, n_params))
    w = np.asarray(weights, dtype=np.float64)
    columns = []
    for k in range(n_params):
        dp = np.zeros_like(p)
        dp[:, k] = h[:, k]
        columns.append((model(p + dp) - model(p - dp)) / (2.0 * h[:, k, None]))
    jac = np.stack(columns, axis=-1)  # (N, M, P)
    info = np.einsum("nmk,nm,nml->nkl", jac, w, jac)
    return info / np.broadcast_to(np.asarray(noise_variance, dtype=np.float64), (n,))[:, None, None]


def _as_1d(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] not in (1, n)):
        raise ValueError(f"{name} must be a scalar or have shape ({n},); got {arr.shape}")
    arr = np.broadcast_to(arr.reshape(-1), (n,)) if arr.ndim == 1 else np.full(n, float(arr))
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {value!r}")
    return arr


def junction_fisher(
    corner: ArrayLike,
    theta1: ArrayLike,
    theta2: ArrayLike,
    *,
    low: ArrayLike,
    high: ArrayLike,
    blur_sigma: ArrayLike,
    noise_sigma: ArrayLike,
    radius: ArrayLike,
    quantization_step: ArrayLike = 1.0,
    pixel_model: PixelModel = "gaussian",
    subsamples: int = 4,
    support: ArrayLike | None = None,
    pixels: Sequence[ArrayLike] | None = None,
    gradient_prior: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Fisher information of the X-junction parameters over a disc of pixels.

    Parameters are those of :func:`corner_crlb`.

    Returns
    -------
    (N, 6, 6) or (N, 10, 10) float64 ndarray
        Information matrix of ``(c_x, c_y, theta_1, theta_2, m, a)``, in
        units of 1 / (parameter unit)^2: pixels, radians, grey units; with
        `gradient_prior`, of ``(..., B_x, B_y, D_x, D_y)`` too (grey units at
        ``|u| = 1``), the prior's precision added.
    """
    corner = np.asarray(corner, dtype=np.float64)
    if corner.ndim == 1 and corner.shape == (2,):
        corner = corner[None]
    if corner.ndim != 2 or corner.shape[1] != 2:
        raise ValueError(f"corner must have shape (2,) or (N, 2); got {corner.shape}")
    if not np.all(np.isfinite(corner)):
        raise ValueError("corner must be finite")
    n = len(corner)
    theta1 = _as_1d("theta1", theta1, n)
    theta2 = _as_1d("theta2", theta2, n)
    low = _as_1d("low", low, n)
    high = _as_1d("high", high, n)
    blur = _as_1d("blur_sigma", blur_sigma, n)
    noise = _as_1d("noise_sigma", noise_sigma, n)
    radius = _as_1d("radius", radius, n)
    q_step = _as_1d("quantization_step", quantization_step, n)
    if np.any(np.abs(np.sin(theta1 - theta2)) < 1e-6):
        raise ValueError("theta1 and theta2 must differ modulo pi (the lines must cross)")
    if np.any(high == low):
        raise ValueError("high must differ from low (zero contrast carries no information)")
    if np.any(blur < 0.0):
        raise ValueError(f"blur_sigma must be >= 0 pixels; got {blur_sigma!r}")
    if np.any(noise < 0.0) or np.any(q_step < 0.0):
        raise ValueError(f"noise_sigma and quantization_step must be >= 0; got {noise_sigma!r}, {quantization_step!r}")
    noise_variance = noise**2 + q_step**2 / 12.0
    if np.any(noise_variance == 0.0):
        raise ValueError("noise_sigma and quantization_step are both 0: the bound is 0")
    if np.any(radius < 1.0):
        raise ValueError(f"radius must be >= 1 pixel; got {radius!r}")
    if pixel_model not in ("gaussian", "area"):
        raise ValueError(f"pixel_model must be 'gaussian' or 'area'; got {pixel_model!r}")
    if pixel_model == "area" and (not isinstance(subsamples, (int, np.integer)) or subsamples < 1):
        raise ValueError(f"subsamples must be an integer >= 1; got {subsamples!r}")
    if pixel_model == "area" and np.any(blur == 0.0):
        raise ValueError("blur_sigma must be > 0 pixels for pixel_model='area' (a sharp step has no derivative)")
    slope = None
    if gradient_prior is not None:
        slope = np.asarray(gradient_prior, dtype=np.float64).reshape(-1)
        if slope.size == 1:
            slope = np.full(n, slope[0])
        if slope.shape != (n,) or not np.all(slope > 0.0):
            raise ValueError(f"gradient_prior must be > 0 (or inf), a scalar or ({n},); got {gradient_prior!r}")

    params = np.stack([corner[:, 0], corner[:, 1], theta1, theta2, 0.5 * (low + high), high - low], axis=1)
    contrast = np.abs(high - low)
    steps = np.stack(
        [
            np.full(n, _POSITION_STEP),
            np.full(n, _POSITION_STEP),
            _EDGE_SHIFT_STEP / radius,
            _EDGE_SHIFT_STEP / radius,
            1e-3 * contrast,
            1e-3 * contrast,
        ],
        axis=1,
    )
    if slope is not None:  # B_x, B_y, D_x, D_y at 0 (the model is linear in them: any step is exact)
        params = np.concatenate([params, np.zeros((n, 4))], axis=1)
        steps = np.concatenate([steps, np.repeat(1e-3 * contrast[:, None], 4, axis=1)], axis=1)

    support_mask = None if support is None else np.asarray(support, dtype=bool)
    if support_mask is not None and support_mask.ndim != 2:
        raise ValueError(f"support must be an (H, W) bool image; got shape {support_mask.shape}")
    info = np.empty((n, params.shape[1], params.shape[1]))
    half = int(math.ceil(radius.max())) + 1
    centre_px = np.rint(corner).astype(np.intp)
    if pixels is not None:
        if len(pixels) != n:
            raise ValueError(f"pixels must hold one (K, 2) array per corner; got {len(pixels)} for {n} corners")
        pixel_lists = [np.asarray(p, dtype=np.intp).reshape(-1, 2) for p in pixels]
        reach = max((int(np.abs(p - c).max()) for p, c in zip(pixel_lists, centre_px) if p.size), default=0)
        half = max(half, reach)
    grid = np.arange(-half, half + 1, dtype=np.float64)
    off_y, off_x = (g.ravel() for g in np.meshgrid(grid, grid, indexing="ij"))
    per_corner = off_x.size * (1 if pixel_model == "gaussian" else subsamples**2)
    chunk = max(1, _MAX_CHUNK_VALUES // per_corner)
    # Group corners by blur so that each chunk has one scalar blur.
    for blur_value in np.unique(blur):
        idx_all = np.flatnonzero(blur == blur_value)
        for start in range(0, idx_all.size, chunk):
            idx = idx_all[start : start + chunk]
            q_x = np.rint(corner[idx, 0, None]) + off_x[None]  # (n_chunk, M) pixel centres
            q_y = np.rint(corner[idx, 1, None]) + off_y[None]
            if pixels is None:
                inside = np.hypot(q_x - corner[idx, 0, None], q_y - corner[idx, 1, None]) <= radius[idx, None]
            else:
                inside = _pixel_weights([pixel_lists[i] for i in idx], centre_px[idx], half)
            if support_mask is not None:
                inside &= _in_support(support_mask, q_x, q_y)

            def model(p, q_x=q_x, q_y=q_y, r=radius[idx]):
                value = junction_intensity(
                    q_x, q_y, p[:, :6], blur_sigma=float(blur_value), pixel_model=pixel_model, subsamples=subsamples
                )
                if p.shape[1] == 6:
                    return value
                # I = m + B.u + (a/2 + D.u) E1 E2, u = (q - c) / radius, with E1 E2 = (I6 - m) / (a/2)
                u_x = (q_x - p[:, 0, None]) / r[:, None]
                u_y = (q_y - p[:, 1, None]) / r[:, None]
                half_a = 0.5 * p[:, 5, None]
                product = (value - p[:, 4, None]) / half_a
                return (value + p[:, 6, None] * u_x + p[:, 7, None] * u_y
                        + (p[:, 8, None] * u_x + p[:, 9, None] * u_y) * product)

            info[idx] = fisher_information(
                model, params[idx], steps[idx], weights=inside, noise_variance=noise_variance[idx]
            )
    if slope is not None:
        # the junction fit's prior (calib.refine.junction._gradient_prior): sd of B over the radius
        # slope * radius * (|m| + |a|/2), of D slope * radius * |a|/2; inf: no prior
        with np.errstate(divide="ignore"):
            prec_b = 1.0 / (slope * radius * (np.abs(params[:, 4]) + 0.5 * contrast)) ** 2
            prec_d = 1.0 / (slope * radius * 0.5 * contrast) ** 2
        for k, prec in ((6, prec_b), (7, prec_b), (8, prec_d), (9, prec_d)):
            info[:, k, k] += prec
    return info


def _pixel_weights(pixels: list[NDArray], centre_px: NDArray, half: int) -> NDArray[np.bool_]:
    """(n, (2 half + 1)^2) membership of the window pixels (rows along y) in each corner's pixel list."""
    side = 2 * half + 1
    out = np.zeros((len(pixels), side * side), dtype=bool)
    for k, (p, c) in enumerate(zip(pixels, centre_px)):
        local = p - c + half
        ok = (local >= 0).all(axis=1) & (local < side).all(axis=1)
        out[k, local[ok, 1] * side + local[ok, 0]] = True
    return out


def _in_support(mask: NDArray[np.bool_], q_x: NDArray, q_y: NDArray) -> NDArray[np.bool_]:
    """Whether the pixel centres (q_x, q_y) lie in the image and in `mask` (indexed ``mask[y, x]``)."""
    h, w = mask.shape
    ix, iy = q_x.astype(np.intp), q_y.astype(np.intp)
    ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    return ok & mask[np.clip(iy, 0, h - 1), np.clip(ix, 0, w - 1)]


def corner_crlb(
    corner: ArrayLike,
    theta1: ArrayLike,
    theta2: ArrayLike,
    *,
    low: ArrayLike,
    high: ArrayLike,
    blur_sigma: ArrayLike,
    noise_sigma: ArrayLike,
    radius: ArrayLike,
    quantization_step: ArrayLike = 1.0,
    pixel_model: PixelModel = "gaussian",
    subsamples: int = 4,
    return_covariance: bool = False,
    support: ArrayLike | None = None,
    pixels: Sequence[ArrayLike] | None = None,
    gradient_prior: ArrayLike | None = None,
) -> float | NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Cramér–Rao lower bound of the RMS position error of X-junction corners.

    Parameters
    ----------
    corner : (2,) or (N, 2) array_like
        (x, y) corner positions in pixels; integer values are pixel centres.
        Only the sub-pixel phase relative to the pixel grid matters.
    theta1, theta2 : float or (N,) array_like
        Directions of the two edge lines through each corner, in radians
        (modulo pi; they must differ).
    low, high : float or (N,) array_like
        Grey levels of the dark and bright squares at the corner, in grey
        units (e.g. 8-bit levels).
    blur_sigma : float or (N,) array_like
        Standard deviation of the Gaussian optical blur, in pixels.
    noise_sigma : float or (N,) array_like
        Standard deviation of the additive white noise per pixel, in the
        grey units of `low` and `high`.
    radius : float or (N,) array_like
        Radius of the disc of pixels used, in pixels (>= 1); normally half
        the local square size.
    quantization_step : float or (N,) array_like
        Grey-level quantisation step in the same units (1 for 8-bit levels,
        1/257 for a 16-bit image in 8-bit units, 0 for none); it adds
        ``step^2 / 12`` to the noise variance.
    pixel_model : {"gaussian", "area"}
        How the pixel integrates light, see :func:`junction_intensity`.
    subsamples : int
        Sub-samples per pixel side for ``pixel_model="area"``.
    return_covariance : bool
        Also return the (N, 2, 2) bound on the covariance of (c_x, c_y).
    support : (H, W) bool array_like, optional
        Image pixels the estimator may use (indexed ``[y, x]``, pixel
        centres at integers), e.g. those the markers of a ChArUco board leave
        (:func:`calib.charuco.marker_mask`); the disc is cut to it and to
        the image.  Default: the whole disc.
    pixels : sequence of N (K_i, 2) int array_like, optional
        The exact pixels each corner's estimator uses, integer (x, y) pixel
        centres (e.g. :func:`calib.refine.junction.junction_pixels`, the
        junction fit's own selection): they replace the disc, which then
        only scales the angle steps (and, with `gradient_prior`, the unit of
        ``u``).  `support` still cuts them.
    gradient_prior : float or (N,) array_like, optional
        Make the four illumination gradients of the junction fit unknowns
        too (``B``: the level's, ``D``: the contrast's, over ``u = (q - c) /
        radius``), under the fit's own zero-mean Gaussian prior: its standard
        deviation as a fraction of the grey level per pixel (the fit's
        ``ILLUMINATION_SLOPE`` times its ``gradient_prior_scale``), applied
        as in the fit (``B``: of ``|m| + |a| / 2``, ``D``: of ``|a| / 2``,
        times `radius`); ``inf`` for no prior.  The bound then charges the
        position for the gradients (a Bayesian bound, Van Trees: the prior's
        information added).  Default None: the gradients are known (zero).

    Returns
    -------
    float or (N,) float64 ndarray
        ``sqrt(trace(F^-1)[:2, :2])``: the smallest RMS radial error
        ``sqrt(E|c_hat - c|^2)``, in pixels, of any unbiased estimator that
        uses those pixels (inf for a corner whose `support` is too small to pin all six parameters); a
        float when `corner` has shape (2,).  With
        `return_covariance`, the tuple ``(bound (N,), covariance (N, 2, 2))``.

    Raises
    ------
    ValueError
        If an argument has the wrong shape or value (named in the message).

    Notes
    -----
    *Bound.*  With white Gaussian noise of variance ``sigma_n^2 = noise^2 +
    step^2 / 12`` (quantisation as uniform noise), the Fisher information of
    ``p = (c_x, c_y, theta_1, theta_2, m, a)`` is ``F = J^T J / sigma_n^2``,
    ``J_mk = dI(q_m)/dp_k`` over the pixels of the disc, and
    ``Cov(c_hat) >= (F^-1)[:2, :2]``.  The inverse of the full matrix (not of
    its 2x2 block) charges the position for the unknown angles and grey
    levels.  ``J`` is computed by central differences
    (:func:`fisher_information`).

    *What to expect.*  ``dI/dc_x = -a E_2 phi(s_1) n_1x - a E_1 phi(s_2) n_2x``
    with ``phi`` the normal density of standard deviation ``sigma_e``, since
    ``d erf(s / (sqrt(2) sigma_e)) / ds = 2 phi(s)``.  Each line contributes,
    per unit length, ``a^2 int phi^2 ds / sigma_n^2 = a^2 / (2 sqrt(pi) sigma_e
    sigma_n^2)``; the factor ``E_j^2`` removes about ``int (1 - erf^2) =
    4 sigma_e / sqrt(pi)`` of the chord ``2 r`` near the centre.  For
    perpendicular lines the cross terms vanish by symmetry, so

    .. math::

        \\operatorname{Var}(c_x) = \\operatorname{Var}(c_y) \\approx
        \\frac{2\\sqrt{\\pi}\\,\\sigma_e\\,\\sigma_n^2}{a^2\\,(2r - 4\\sigma_e/\\sqrt{\\pi})},
        \\qquad \\text{bound} = \\sqrt{2 \\operatorname{Var}(c_x)}:

    proportional to the noise, to 1 / contrast, to ``sqrt(sigma_e)`` and
    about to ``1 / sqrt(r)``.  Lines crossing at angle ``alpha`` raise it by
    about ``1 / sin(alpha)``.

    *What it does not mean.*  It is a bound under this model: straight edges
    within the disc, uniform squares, known Gaussian blur, white Gaussian
    noise.  Lens distortion bending the lines, vignetting, blur that is not
    Gaussian or a refiner that uses more pixels than the disc (e.g. fits
    the whole board) are outside it; a biased estimator can beat it, and a
    method at ratio 1 is efficient only within the model.

    Examples
    --------
    >>> b = corner_crlb([10.3, 20.7], 0.0, np.pi / 2, low=40, high=200,
    ...                 blur_sigma=1.0, noise_sigma=2.0, radius=15)
    >>> print(f"{b:.4f} px")
    0.0065 px
    """
    scalar = np.ndim(corner) == 1
    info = junction_fisher(
        corner,
        theta1,
        theta2,
        low=low,
        high=high,
        blur_sigma=blur_sigma,
        noise_sigma=noise_sigma,
        radius=radius,
        quantization_step=quantization_step,
        pixel_model=pixel_model,
        subsamples=subsamples,
        support=support,
        pixels=pixels,
        gradient_prior=gradient_prior,
    )
    # a corner whose support is too small to pin every parameter (e.g. outside the image) has no bound: inf
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.linalg.cond(info)
    solvable = np.isfinite(cond) & (cond < 1e14)
    cov = np.full((len(info), 2, 2), np.inf)
    if solvable.any():
        cov[solvable] = np.linalg.inv(info[solvable])[:, :2, :2]
    bound = np.sqrt(cov[:, 0, 0] + cov[:, 1, 1])
    if return_covariance:
        return bound, cov
    return float(bound[0]) if scalar else bound


def crlb_for_synthetic(
    synthetic,
    *,
    pixel_model: PixelModel = "gaussian",
    subsamples: int = 4,
    radius: ArrayLike | None = None,
    support: ArrayLike | None = None,
    pixels: Sequence[ArrayLike] | None = None,
    gradient_prior: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Cramér–Rao bound of every ground-truth corner of a synthetic image.

    Parameters
    ----------
    synthetic : calib.synth.SyntheticImage
        A rendered board with its ground truth: ``corners`` (N, 2),
        ``object_points`` (N, 3), ``camera`` (``K``, ``dist``), ``rvec``,
        ``tvec``, ``blur_sigma`` (pixels), ``noise_sigma``, ``black`` and
        ``white`` (8-bit grey levels), ``image`` (its dtype sets the
        quantisation step) and, if present, the illumination gain.
    pixel_model, subsamples
        As in :func:`corner_crlb`.
    radius : float or (N,) array_like, optional
        The support disc of each corner, pixels: by default half the
        smallest image distance to a grid neighbour; for a ChArUco board the
        disc its markers leave (:func:`calib.charuco.marker_free_radius`).
    support : (H, W) bool array_like, optional
        Pixels the estimator may use, as in :func:`corner_crlb` (e.g. a
        ChArUco board's marker mask).
    pixels : sequence of N (K_i, 2) int array_like, optional
        The exact pixels of each corner, as in :func:`corner_crlb`.
    gradient_prior : float or (N,) array_like, optional
        The illumination gradients as unknowns under this prior, as in
        :func:`corner_crlb`.

    Returns
    -------
    (N,) float64 ndarray
        Bound on the RMS radial position error of each corner, in pixels,
        in the order of ``synthetic.corners``.

    Notes
    -----
    Per corner ``P`` (board frame):

    - the edge directions are the tangents of the projected board lines,
      ``theta = atan2`` of ``project(P + eps e) - project(P - eps e)`` for
      ``e`` the board's x and y axes (``cv2.projectPoints``, distortion
      included; ``eps`` a thousandth of a square);
    - the radius is half the smallest image distance to a grid neighbour
      (points one square away in the board frame);
    - the grey levels are ``black`` and ``white`` times the illumination
      gain at the corner when the synthetic image exposes one;
    - the quantisation step is 1 grey level for 8-bit images and 1/257
      (in 8-bit units) for 16-bit ones.
    """
    corners = np.asarray(synthetic.corners, dtype=np.float64).reshape(-1, 2)
    p_board = np.asarray(synthetic.object_points, dtype=np.float64).reshape(-1, 3)
    if len(p_board) != len(corners):
        raise ValueError(
            f"synthetic.object_points must have one point per corner; got {len(p_board)} for {len(corners)} corners"
        )
    n = len(corners)

    # Grid neighbours in the board frame: points one square apart.
    d_board = np.linalg.norm(p_board[:, None, :] - p_board[None, :, :], axis=-1)
    np.fill_diagonal(d_board, np.inf)
    square = float(d_board.min())
    neighbours = np.abs(d_board - square) <= 1e-6 * square
    d_image = np.linalg.norm(corners[:, None, :] - corners[None, :, :], axis=-1)
    if radius is None:
        radius = 0.5 * np.where(neighbours, d_image, np.inf).min(axis=1)
    else:
        radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))

    theta1, theta2 = synthetic_edge_angles(synthetic).T

    gain = _illumination_gain(synthetic, corners)
    low = float(synthetic.black) * gain
    high = float(synthetic.white) * gain
    dtype = np.asarray(synthetic.image).dtype
    q_step = 1.0 / 257.0 if dtype == np.uint16 else 1.0 if dtype == np.uint8 else 0.0
    bound = corner_crlb(
        corners,
        theta1,
        theta2,
        low=low,
        high=high,
        blur_sigma=float(synthetic.blur_sigma),
        noise_sigma=float(synthetic.noise_sigma),
        radius=radius,
        quantization_step=q_step,
        pixel_model=pixel_model,
        subsamples=subsamples,
        support=support,
        pixels=pixels,
        gradient_prior=gradient_prior,
    )
    return np.atleast_1d(np.asarray(bound, dtype=np.float64))


def synthetic_edge_angles(synthetic) -> NDArray[np.float64]:
    """True edge directions at every corner of a synthetic image, radians.

    The tangents of the projected board lines, ``atan2`` of ``project(P +
    eps e) - project(P - eps e)`` for ``e`` the board's x and y axes
    (``cv2.projectPoints``, distortion included; ``eps`` a thousandth of a
    square).

    Returns
    -------
    (N, 2) float64 ndarray
        ``(theta_1, theta_2)`` per corner, in the order of ``synthetic.corners``.
    """
    import cv2

    p_board = np.asarray(synthetic.object_points, dtype=np.float64).reshape(-1, 3)
    n = len(p_board)
    camera = synthetic.camera
    dist = np.asarray(camera.dist, dtype=np.float64).ravel() if camera.dist is not None else np.zeros(5)
    d_board = np.linalg.norm(p_board[:, None, :] - p_board[None, :, :], axis=-1)
    np.fill_diagonal(d_board, np.inf)
    eps = 1e-3 * float(d_board.min())
    shifts = np.array([[eps, 0, 0], [-eps, 0, 0], [0, eps, 0], [0, -eps, 0]])
    p_shifted = (p_board[:, None, :] + shifts[None]).reshape(-1, 3)
    q_shifted, _ = cv2.projectPoints(p_shifted, np.asarray(synthetic.rvec, dtype=np.float64).reshape(3, 1),
                                     np.asarray(synthetic.tvec, dtype=np.float64).reshape(3, 1),
                                     np.asarray(camera.K, dtype=np.float64), dist)
    q_shifted = q_shifted.reshape(n, 4, 2)
    v_x = q_shifted[:, 0] - q_shifted[:, 1]
    v_y = q_shifted[:, 2] - q_shifted[:, 3]
    return np.stack([np.arctan2(v_x[:, 1], v_x[:, 0]), np.arctan2(v_y[:, 1], v_y[:, 0])], axis=1)


def _illumination_gain(synthetic, corners: NDArray[np.float64]) -> NDArray[np.float64]:
    """Illumination gain at each corner, 1 when the synthetic image has none."""
    n = len(corners)
    for name in ("illumination_gain", "gain_at_corners", "corner_gain"):
        value = getattr(synthetic, name, None)
        if value is not None:
            return np.broadcast_to(np.asarray(value, dtype=np.float64).reshape(-1), (n,)).copy()
    field = getattr(synthetic, "illumination", None)
    if field is None:
        return np.ones(n)
    if callable(field):
        return np.asarray(field(corners[:, 0], corners[:, 1]), dtype=np.float64).reshape(n)
    field = np.asarray(field, dtype=np.float64)
    if field.ndim == 0:
        return np.full(n, float(field))
    if field.ndim == 2:  # per-pixel gain map: bilinear at the corners
        import cv2

        q = corners.astype(np.float32).reshape(-1, 1, 2)
        sampled = cv2.remap(field.astype(np.float32), q[..., 0], q[..., 1], cv2.INTER_LINEAR)
        return sampled.reshape(n).astype(np.float64)
    raise ValueError(f"synthetic.illumination must be a scalar, a callable or an (H, W) map; got shape {field.shape}")
