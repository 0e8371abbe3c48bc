"""Compiled (numba) pixel selection of the junction fit, one corner per loop.

The same selection as :func:`calib.refine.junction.select_junction_pixels`
(its docstring says which pixels and why), without the (N, W, W) window
arrays: each corner scans its two edges for band pixels (within the fitted
band) and its plateau grid (beyond the whole band) for the moment sums
directly.  The grid's half size and stride are
passed in, as the reference takes them from the largest radius of the batch.

Coordinates are (x, y) pixels, integer values pixel centres; ``gray`` is
indexed ``gray[y, x]``.  NaN grey values are masked out: never selected.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from calib.refine import junction_kernel as _junction_kernel  # noqa: F401  (sets the threading layer)

__all__ = ["select_pixels"]


@njit(cache=True, fastmath=False, nogil=True)
def _band_one(gray, cx, cy, th0, th1, band, radius, bx, by, bv):
    """Band pixels of one corner (within `band` of an edge, here the fitted band) into bx, by, bv
    (in the reference's order); returns their count."""
    h, w = gray.shape
    half = int(math.ceil(radius)) + 1
    reach = int(math.ceil(math.sqrt(2.0) * band)) + 1
    n0x, n0y = -math.sin(th0), math.cos(th0)
    n1x, n1y = -math.sin(th1), math.cos(th1)
    r2 = radius * radius
    count = 0
    for k in range(2):
        th = th0 if k == 0 else th1
        ct, st = math.cos(th), math.sin(th)
        along_x = abs(ct) >= abs(st)
        if along_x:
            c_major, c_minor, slope = cx, cy, st / ct
        else:
            c_major, c_minor, slope = cy, cx, ct / st
        base = np.rint(c_major)
        for u in range(-half, half + 1):
            m = base + u
            q0 = np.rint(c_minor + (m - c_major) * slope)
            for vv in range(-reach, reach + 1):
                q = q0 + vv
                x = m if along_x else q
                y = q if along_x else m
                dx, dy = x - cx, y - cy
                s0 = abs(n0x * dx + n0y * dy)
                if k == 0:
                    if not s0 <= band:
                        continue
                else:
                    s1 = abs(n1x * dx + n1y * dy)
                    if not (s1 <= band and s0 > band):
                        continue
                if not (dx * dx + dy * dy <= r2 and x >= 0 and x < w and y >= 0 and y < h):
                    continue
                value = float(gray[int(y), int(x)])
                if math.isnan(value):  # masked out (e.g. a ChArUco marker)
                    continue
                bx[count] = x
                by[count] = y
                bv[count] = value
                count += 1
    return count


@njit(cache=True, fastmath=False, nogil=True)
def _plateau_one(gray, cx, cy, th0, th1, band, radius, half, stride, extent, has_linear, lin, scale,
                 outlier_sigmas, hp, bp):
    """Plateau sums of one corner: fills hp (6, 6), bp (6); returns (vvp, n_plateau)."""
    h, w = gray.shape
    x0 = np.rint(cx)
    y0 = np.rint(cy)
    n1x, n1y = -math.sin(th0), math.cos(th0)
    n2x, n2y = -math.sin(th1), math.cos(th1)
    spacing = 2.0 * radius * abs(math.sin(th0 - th1))
    lim = spacing - band
    ext2 = (extent * radius) ** 2
    thresh = outlier_sigmas * max(scale, 0.5)
    # moments m[sign][b][a] = sum uy^b ux^a (sign 0: S = +1, 1: S = -1), vm the same times v
    mom = np.zeros((2, 3, 3))
    vmom = np.zeros((2, 3, 3))
    vv = 0.0
    n_off = (2 * half) // stride + 1
    for iy in range(n_off):
        yy = y0 - half + iy * stride
        dy = yy - cy
        if dy * dy > ext2:
            continue
        uy = dy / radius
        # columns that can be in the disc (the exact test is below)
        reach_x = math.sqrt(ext2 - dy * dy) + 1.0
        ix_lo = max(0, int(math.floor((cx - reach_x - (x0 - half)) / stride)))
        ix_hi = min(n_off - 1, int(math.ceil((cx + reach_x - (x0 - half)) / stride)))
        for ix in range(ix_lo, ix_hi + 1):
            xx = x0 - half + ix * stride
            dx = xx - cx
            if not (xx >= 0 and xx < w and yy >= 0 and yy < h):
                continue
            s1 = n1x * dx + n1y * dy
            s2 = n2x * dx + n2y * dy
            if abs(s1) <= band or abs(s2) <= band:
                continue
            if not (abs(s1) <= lim and abs(s2) <= lim and dx * dx + dy * dy <= ext2):
                continue
            same = (s1 > 0) == (s2 > 0)
            ux = dx / radius
            pv = float(gray[int(yy), int(xx)])
            if math.isnan(pv):  # masked out
                continue
            if has_linear:
                sign = 1.0 if same else -1.0
                level = lin[0] + lin[1] * ux + lin[2] * uy
                gain = lin[3] + lin[4] * ux + lin[5] * uy
                if not abs(level + sign * gain - pv) <= thresh:
                    continue
            sg = 0 if same else 1
            py = 1.0
            for b in range(3):
                px = py
                for a in range(3 - b):
                    mom[sg, b, a] += px
                    vmom[sg, b, a] += px * pv
                    px *= ux
                py *= uy
            vv += pv * pv
    ab_a = (0, 1, 0)
    ab_b = (0, 0, 1)
    for i in range(3):
        for j in range(3):
            a_, b_ = ab_a[i] + ab_a[j], ab_b[i] + ab_b[j]
            plain = mom[0, b_, a_] + mom[1, b_, a_]
            signed = mom[0, b_, a_] - mom[1, b_, a_]
            hp[i, j] = plain
            hp[i + 3, j + 3] = plain
            hp[i, j + 3] = signed
            hp[i + 3, j] = signed
        bp[i] = vmom[0, ab_b[i], ab_a[i]] + vmom[1, ab_b[i], ab_a[i]]
        bp[i + 3] = vmom[0, ab_b[i], ab_a[i]] - vmom[1, ab_b[i], ab_a[i]]
    return vv, mom[0, 0, 0] + mom[1, 0, 0]


@njit(cache=True, fastmath=False, nogil=True)
def select_pixels(gray, centre, theta, band, band_fit, radius, max_band, half_p, stride, extent, has_linear,
                  linear, scale, outlier_sigmas):
    """Band pixels and plateau sums of every corner (serially, without the GIL), packed as the fit reads them.

    Parameters
    ----------
    gray : (H, W) uint8, uint16 or float64 ndarray
        Grey values (read as float64).
    centre : (N, 2), theta : (N, 2), band : (N,), band_fit : (N,), radius : (N,) float64 ndarrays
        Corner (x, y) pixels, edge angles (radians), the band's half width
        (the plateau starts beyond it), the half width of the band pixels
        within it (at most `band`; the pixels between are not used) and
        the disc radius (pixels).
    max_band : int
        Slots per corner of the scan (an upper bound of the band pixels).
    half_p, stride : int
        Plateau grid: offsets ``-half_p, -half_p + stride, ...`` from the
        rounded centre.
    extent : float
        Plateau radius over the disc radius.
    has_linear : bool
        Whether `linear` (N, 6) and `scale` (N,) (noise levels, inf for
        none) are given for the outlier test.
    outlier_sigmas : float

    Returns
    -------
    bx, by, bv, bw, ux, uy : (N, P) float64 ndarrays
        Band pixels, P the largest count: row i holds ``count[i]`` pixels
        (x, y, grey value, weight 1, ``(x - cx) / R``, ``(y - cy) / R``),
        then padding (the centre, value 0, weight 0, offsets 0).
    count : (N,) int64 ndarray
    hp, bp, vvp, n_plateau : (N, 6, 6), (N, 6), (N,), (N,) float64 ndarrays
    """
    n = centre.shape[0]
    # scratch rows: only the slots a corner fills are written and read (no memset of N x max_band)
    sx = np.empty((n, max_band))
    sy = np.empty((n, max_band))
    sv = np.empty((n, max_band))
    count = np.zeros(n, dtype=np.int64)
    hp = np.zeros((n, 6, 6))
    bp = np.zeros((n, 6))
    vvp = np.zeros(n)
    n_plateau = np.zeros(n)
    for i in range(n):
        count[i] = _band_one(gray, centre[i, 0], centre[i, 1], theta[i, 0], theta[i, 1], band_fit[i], radius[i],
                             sx[i], sy[i], sv[i])
        vv, npl = _plateau_one(gray, centre[i, 0], centre[i, 1], theta[i, 0], theta[i, 1], band[i], radius[i],
                               half_p, stride, extent, has_linear, linear[i], scale[i], outlier_sigmas, hp[i], bp[i])
        vvp[i] = vv
        n_plateau[i] = npl
    p = 0
    for i in range(n):
        p = max(p, count[i])
    bx = np.empty((n, p))
    by = np.empty((n, p))
    bv = np.empty((n, p))
    bw = np.empty((n, p))
    ux = np.empty((n, p))
    uy = np.empty((n, p))
    for i in range(n):
        cx, cy, r = centre[i, 0], centre[i, 1], radius[i]
        for j in range(p):
            if j < count[i]:
                x, y = sx[i, j], sy[i, j]
                bv[i, j] = sv[i, j]
                bw[i, j] = 1.0
            else:
                x, y = cx, cy
                bv[i, j] = 0.0
                bw[i, j] = 0.0
            bx[i, j] = x
            by[i, j] = y
            ux[i, j] = (x - cx) / r
            uy[i, j] = (y - cy) / r
    return bx, by, bv, bw, ux, uy, count, hp, bp, vvp, n_plateau
