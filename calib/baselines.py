"""Baseline corner refiners that calib is compared against.

The paper (Ai et al. 2019, sec. 3.2) measures its sub-pixel-edge corners
against the Harris detector; :func:`harris_refine` is that baseline: the
Harris response around each coarse corner, its peak, and a quadratic
sub-pixel fit of the peak.  It is a reference for the benchmarks
(``benchmarks/accuracy.py``) and the ``"harris"`` method of
:func:`calib.detect_corners`, not a recommended refiner.

Coordinates are (x, y) pixels; integer values are pixel centres (OpenCV's
convention, see ``docs/conventions.md``).
"""

from __future__ import annotations

import math
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from calib._image import as_gray_float

__all__ = ["harris_refine", "harris_response"]

# Least-squares fit of f(u, v) = c0 + c1 u + c2 v + c3 u^2 + c4 u v + c5 v^2 to
# the 3x3 neighbourhood u, v in {-1, 0, 1} (row-major, v = row offset): the
# coefficients are _PARABOLOID_PINV @ f.ravel().
_V3, _U3 = np.mgrid[-1:2, -1:2]
_U3, _V3 = _U3.ravel().astype(np.float64), _V3.ravel().astype(np.float64)
_PARABOLOID_PINV = np.linalg.pinv(
    np.stack([np.ones(9), _U3, _V3, _U3**2, _U3 * _V3, _V3**2], axis=1)
)
_MAX_OFFSET = 1.0  # pixels; the 3x3 fit says nothing about a vertex farther out


def _check_corners(corners) -> NDArray[np.float64]:
    corners = np.asarray(corners)
    if corners.ndim == 3 and corners.shape[1:] == (1, 2):
        corners = corners.reshape(-1, 2)
    if corners.ndim != 2 or corners.shape[1] != 2:
        raise ValueError(f"corners must have shape (N, 2) or (N, 1, 2); got {corners.shape}")
    if not np.issubdtype(corners.dtype, np.number):
        raise TypeError(f"corners must be a numeric array; got {corners.dtype}")
    return corners.astype(np.float64)


def _unit_scale(image: NDArray) -> float:
    """Factor that maps the image's grey range to about [0, 1] (keeps float32 safe)."""
    if image.dtype == np.uint8:
        return 1.0 / 255.0
    if image.dtype == np.uint16:
        return 1.0 / 65535.0
    return 1.0


def harris_response(
    gray: NDArray,
    *,
    window: Literal["gaussian", "box"] = "gaussian",
    integration_sigma: float = 2.5,
    block_size: int = 3,
    ksize: int = 3,
    k: float = 0.04,
) -> NDArray[np.float32]:
    """Harris corner response ``R = det(M) - k tr(M)^2`` of a grey image.

    Parameters
    ----------
    gray : (H, W) ndarray, float32
        Single-channel image (any grey scale; R scales with its 4th power).
    window : {"gaussian", "box"}
        Weighting of the structure tensor ``M``: a Gaussian of standard
        deviation `integration_sigma` (Harris & Stephens' original), or
        OpenCV's ``cornerHarris`` box of side `block_size`.
    integration_sigma : float
        Standard deviation of the Gaussian window, in pixels.
    block_size : int
        Side of the box window in pixels (OpenCV's ``blockSize``).
    ksize : int
        Sobel aperture (OpenCV's ``ksize``): 1, 3, 5 or 7.
    k : float
        Harris free parameter.

    Returns
    -------
    (H, W) float32 ndarray
        The response; ``window="box"`` is exactly ``cv2.cornerHarris``.
    """
    if window == "box":
        return np.asarray(cv2.cornerHarris(gray, block_size, ksize, k), dtype=np.float32)
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=ksize)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=ksize)
    m_xx = cv2.GaussianBlur(gx * gx, (0, 0), integration_sigma)
    m_xy = cv2.GaussianBlur(gx * gy, (0, 0), integration_sigma)
    m_yy = cv2.GaussianBlur(gy * gy, (0, 0), integration_sigma)
    return m_xx * m_yy - m_xy * m_xy - np.float32(k) * (m_xx + m_yy) ** 2


def harris_refine(
    image: NDArray,
    corners: NDArray,
    *,
    half_window: int = 5,
    window: Literal["gaussian", "box"] = "gaussian",
    integration_sigma: float | None = None,
    block_size: int = 3,
    ksize: int = 3,
    k: float = 0.04,
) -> NDArray[np.float64]:
    """Refine coarse corners to the sub-pixel peak of the Harris response.

    For each coarse corner: the Harris response ``R`` (:func:`harris_response`)
    in the ``(2 half_window + 1)^2`` window centred on the corner's nearest
    pixel, its maximum, and the vertex of the paraboloid fitted by least
    squares to the 3x3 neighbourhood of that maximum.

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray, uint8, uint16 or float
        The photo (BGR order for colour).
    corners : (N, 2) or (N, 1, 2) array_like
        Coarse (x, y) pixel coordinates, integer values at pixel centres
        (e.g. from ``cv2.findChessboardCorners``), within about
        `half_window` pixels of the true corners.
    half_window : int
        Half side of the search window, in pixels, as OpenCV's ``winSize``.
    window : {"gaussian", "box"}
        Structure-tensor weighting; see Notes for why the default is the
        Gaussian and not OpenCV's box.
    integration_sigma : float, optional
        Standard deviation of the Gaussian window, in pixels; default
        ``half_window / 2``.  Ignored for ``window="box"``.
    block_size : int
        Side of the box window, in pixels (``cv2.cornerHarris`` ``blockSize``);
        only for ``window="box"``.
    ksize : int
        Sobel aperture: 1, 3, 5 or 7.
    k : float
        Harris free parameter, 0 < k < 0.25.

    Returns
    -------
    (N, 2) float64 ndarray
        Refined (x, y) pixel coordinates, in the order given.  A corner that
        is not finite or lies outside the image is NaN.  The vertex is
        clipped to 1 pixel from the integer maximum per axis.

    Raises
    ------
    ValueError
        If `corners` has the wrong shape or an option is out of range.

    Notes
    -----
    *Sub-pixel step.*  With ``f(u, v) = c0 + c1 u + c2 v + c3 u^2 + c4 u v +
    c5 v^2`` fitted to the 9 responses around the maximum, the vertex solves
    ``[[2 c3, c4], [c4, 2 c5]] [u, v]^T = -[c1, c2]^T``.  Where that Hessian
    is not negative definite the two 1-D parabolas through the maximum are
    used instead, ``u = (f(1,0) - f(-1,0)) / (2 (2 f(0,0) - f(1,0) - f(-1,0)))``.

    *Why a Gaussian window.*  Near an X-junction ``I = E(x) E(y)`` the
    gradient is ``(E'(x) E(y), E(x) E'(y)) ~ E'(0)^2 (y, x)``: it vanishes at
    the corner and grows linearly away from it.  Summed over a box window
    centred at offset ``(u, 0)`` the structure tensor is
    ``M ~ diag(sum y^2, sum (x + u)^2)``, whose determinant grows with ``|u|``,
    so OpenCV's ``blockSize=3`` box gives a ring of maxima about one blur
    width from the corner, and larger boxes a plateau, with no peak at the
    corner (measured RMS error 0.8-3 px on ideal blurred junctions).  With a
    Gaussian weight of width ``s`` much larger than the blur, each edge line
    contributes ``M_i ~ exp(-d_i^2 / (2 s^2)) n_i n_i^T`` (``d_i`` the
    distance of the window centre to line i, ``n_i`` its normal), so
    ``det M ~ exp(-(d_1^2 + d_2^2) / (2 s^2)) sin^2(angle)`` peaks at the
    intersection for any angle between the lines.  That holds while
    ``integration_sigma`` is above about twice the blur sigma; beyond that
    the Harris peak again drifts off the corner, which is a limit of the
    baseline, not of calib.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.special import erf
    >>> y, x = np.mgrid[0:41, 0:41]
    >>> edge = lambda s: erf(s / np.sqrt(2))
    >>> image = (128 + 100 * edge(x - 20.0) * edge(y - 20.0)).astype(np.float32)
    >>> print(harris_refine(image, [[19.4, 20.6]]).round(3))
    [[20. 20.]]
    """
    gray = as_gray_float(image)
    corners = _check_corners(corners)
    if isinstance(half_window, bool) or not isinstance(half_window, (int, np.integer)) or half_window < 1:
        raise ValueError(f"half_window must be an integer >= 1; got {half_window!r}")
    if window not in ("gaussian", "box"):
        raise ValueError(f"window must be 'gaussian' or 'box'; got {window!r}")
    if ksize not in (1, 3, 5, 7):
        raise ValueError(f"ksize must be 1, 3, 5 or 7; got {ksize!r}")
    if not 0.0 < k < 0.25:
        raise ValueError(f"k must be in (0, 0.25); got {k!r}")
    if window == "box" and (not isinstance(block_size, (int, np.integer)) or block_size < 2):
        raise ValueError(f"block_size must be an integer >= 2; got {block_size!r}")
    if integration_sigma is None:
        integration_sigma = half_window / 2.0
    if not integration_sigma > 0.0:
        raise ValueError(f"integration_sigma must be > 0 pixels; got {integration_sigma!r}")

    n = len(corners)
    refined = np.full((n, 2), np.nan)
    height, width = gray.shape
    with np.errstate(invalid="ignore"):
        valid = np.all(np.isfinite(corners), axis=1)
        valid &= (corners[:, 0] > -0.5) & (corners[:, 0] < width - 0.5)
        valid &= (corners[:, 1] > -0.5) & (corners[:, 1] < height - 0.5)
    if not valid.any():
        return refined

    # Tile one patch per corner into a vertical strip and filter the strip
    # once: each patch is padded by the filters' support, so the response in
    # its central (2 half_window + 3)^2 block does not see its neighbours.
    if window == "box":
        support = block_size // 2 + ksize // 2 + 1
    else:
        support = math.ceil(4.0 * integration_sigma) + 1 + ksize // 2 + 1
    core = half_window + 1  # search window plus the paraboloid's ring
    radius = core + support
    side = 2 * radius + 1
    centre = np.rint(corners[valid]).astype(np.int64)  # (M, 2) column, row
    padded = cv2.copyMakeBorder(
        (gray * _unit_scale(np.asarray(image))).astype(np.float32),
        radius, radius, radius, radius, cv2.BORDER_REFLECT_101,
    )
    offsets = np.arange(side)
    rows = centre[:, 1, None, None] + offsets[None, :, None]  # (M, side, 1) in padded coords
    cols = centre[:, 0, None, None] + offsets[None, None, :]  # (M, 1, side)
    strip = padded[rows, cols].reshape(-1, side)
    response = harris_response(
        strip, window=window, integration_sigma=integration_sigma, block_size=block_size, ksize=ksize, k=k
    ).reshape(-1, side, side)

    # Integer maximum inside the search window.
    search = response[:, radius - half_window : radius + half_window + 1, radius - half_window : radius + half_window + 1]
    flat = search.reshape(len(search), -1).argmax(axis=1)
    peak_row, peak_col = np.divmod(flat, 2 * half_window + 1)
    peak_row = peak_row + radius - half_window  # patch coordinates
    peak_col = peak_col + radius - half_window

    # 3x3 neighbourhood of the maximum, row-major, and the paraboloid fit.
    d = np.arange(-1, 2)
    f = response[
        np.arange(len(response))[:, None, None],
        peak_row[:, None, None] + d[None, :, None],
        peak_col[:, None, None] + d[None, None, :],
    ].reshape(-1, 9).astype(np.float64)
    c = f @ _PARABOLOID_PINV.T  # (M, 6)
    h_uu, h_uv, h_vv = 2.0 * c[:, 3], c[:, 4], 2.0 * c[:, 5]
    det = h_uu * h_vv - h_uv * h_uv
    concave = (h_uu < 0.0) & (det > 0.0)
    safe_det = np.where(concave, det, 1.0)
    u = np.where(concave, (-c[:, 1] * h_vv + c[:, 2] * h_uv) / safe_det, 0.0)
    v = np.where(concave, (c[:, 1] * h_uv - c[:, 2] * h_uu) / safe_det, 0.0)
    # Fallback: separable 1-D parabolas through the maximum (f[:, 4] is the centre).
    curv_u = 2.0 * f[:, 4] - f[:, 3] - f[:, 5]
    curv_v = 2.0 * f[:, 4] - f[:, 1] - f[:, 7]
    u_1d = np.where(curv_u > 0.0, (f[:, 5] - f[:, 3]) / (2.0 * np.where(curv_u > 0.0, curv_u, 1.0)), 0.0)
    v_1d = np.where(curv_v > 0.0, (f[:, 7] - f[:, 1]) / (2.0 * np.where(curv_v > 0.0, curv_v, 1.0)), 0.0)
    u = np.clip(np.where(concave, u, u_1d), -_MAX_OFFSET, _MAX_OFFSET)
    v = np.clip(np.where(concave, v, v_1d), -_MAX_OFFSET, _MAX_OFFSET)

    refined[valid, 0] = centre[:, 0] + (peak_col - radius) + u
    refined[valid, 1] = centre[:, 1] + (peak_row - radius) + v
    return refined
