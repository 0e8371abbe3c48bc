"""Compiled (numba) pixel selection of the junction fit, one corner per loop.

The same selection as :func:`calib.refine.junction.select_junction_pixels`
(its docstring says which pixels and why), without the (N, W, W) window
arrays: each corner scans its two edges for band pixels (within the fitted
band) and its plateau grid (beyond the whole band) for the moment sums
directly.  The grid's half size and stride are
passed in, as the reference takes them from the largest radius of the batch.

The band pixels and the plateau pixels are the reference's (the exact tests
of both are kept; bounds computed beforehand only skip pixels that fail
them by a margin).  The plateau sums are added in a vectorised loop, in
another order than the reference's: they equal its sums to rounding, at most
6e-15 of the largest sum on the speed images (1e-12 is what the tests ask).

Coordinates are (x, y) pixels, integer values pixel centres; ``gray`` is
indexed ``gray[y, x]``.  NaN grey values are masked out: never selected.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from calib.refine import junction_kernel as _junction_kernel  # noqa: F401  (sets the threading layer)

__all__ = ["select_pixels"]


_MARGIN = 1e-6
"""Slack of the precomputed scan bounds, pixels: far above the rounding of the exact tests (~1e-12 px),
so a pixel left out by a bound fails its exact test too."""


@njit(cache=True, fastmath=False, nogil=True)
def _band_one(gray, cx, cy, th0, th1, band, radius, bx, by, bv):
    """Band pixels of one corner (within `band` of an edge, here the fitted band) into bx, by, bv
    (in the reference's order); returns their count.

    Each edge is scanned along its major axis (x for an edge nearer the x
    axis); at each step ``m`` the pixels ``q`` across it are visited in
    increasing order, only those within `band` of the line (plus
    :data:`_MARGIN`): the others fail the band test.  (The reference scans
    ``q0 - reach .. q0 + reach``, q0 the line's rounded crossing and
    ``reach = ceil(sqrt(2) band) + 1``, which holds every pixel within
    `band` with at least half a pixel to spare: the same pixels.)
    """
    h, w = gray.shape
    half = int(math.ceil(radius)) + 1
    n_cap = 2 * (int(math.ceil(math.sqrt(2.0) * band)) + 1) + 1  # the reference's offsets per step (a bound)
    n0x, n0y = -math.sin(th0), math.cos(th0)
    n1x, n1y = -math.sin(th1), math.cos(th1)
    r2 = radius * radius
    count = 0
    for k in range(2):
        th = th0 if k == 0 else th1
        ct, st = math.cos(th), math.sin(th)
        along_x = abs(ct) >= abs(st)
        if along_x:
            c_major, c_minor, slope, a_minor = cx, cy, st / ct, ct
        else:
            c_major, c_minor, slope, a_minor = cy, cx, ct / st, st
        # the distance to this edge is a_minor ((q - c_minor) - slope (m - c_major)), up to its sign
        span = band / abs(a_minor) + _MARGIN
        major_size, minor_size = (w, h) if along_x else (h, w)
        base = np.rint(c_major)
        for u in range(-half, half + 1):
            m = base + u
            d_major = m - c_major
            # outside the image or the disc: every pixel of this step fails the exact tests below
            if not (m >= 0 and m < major_size and d_major * d_major <= r2):
                continue
            mid = c_minor + d_major * slope  # the line's crossing
            if not abs(mid - c_minor) <= radius + span:  # no pixel of the disc (or NaN)
                continue
            q_lo = max(np.ceil(mid - span), 0.0)
            q_hi = min(np.floor(mid + span), minor_size - 1.0)
            mi = int(m)
            for iq in range(min(int(q_hi - q_lo) + 1, n_cap)):
                q = q_lo + iq
                if along_x:
                    x, y = m, q
                else:
                    x, y = q, m
                dx, dy = x - cx, y - cy
                s0 = abs(n0x * dx + n0y * dy)
                if k == 0:
                    if not s0 <= band:
                        continue
                else:
                    s1 = abs(n1x * dx + n1y * dy)
                    if not (s1 <= band and s0 > band):
                        continue
                if not dx * dx + dy * dy <= r2:
                    continue
                qi = int(q)
                xi, yi = (mi, qi) if along_x else (qi, mi)
                raw = gray[yi, xi]
                value = float(raw)
                if math.isnan(value):  # masked out (e.g. a ChArUco marker)
                    continue
                bx[count] = xi
                by[count] = yi
                bv[count] = raw
                count += 1
    return count


_STRIP_MARGIN = 1e-4
"""Slack of the band strips skipped in the plateau scan, pixels (only pixels this far inside a band are skipped)."""


@njit(cache=True, fastmath=False, nogil=True, inline="always")
def _strip(nx, ny, dy, band, cx, gx0, stride, ix_lo, ix_hi):
    """Grid columns ``lo..hi`` of a plateau row (``dy`` from the corner) surely within `band` of an edge
    (normal (nx, ny)), which the exact test rejects; ``lo > hi``: none."""
    none = (ix_hi + 1, ix_hi)
    if not abs(nx) > 0.0:  # an edge along x (or NaN): no interval
        return none
    mid = -(ny * dy) / nx + cx - gx0  # the edge's column on this row, from the grid's first column
    span = (band - _STRIP_MARGIN) / abs(nx)
    lo_f = (mid - span) / stride
    hi_f = (mid + span) / stride
    if not (lo_f <= ix_hi and hi_f >= ix_lo):  # (also NaN)
        return none
    lo = max(ix_lo, int(math.ceil(lo_f)) if lo_f > ix_lo else ix_lo)
    hi = min(ix_hi, int(math.floor(hi_f)) if hi_f < ix_hi else ix_hi)
    return (lo, hi) if lo <= hi else none


@njit(cache=True, fastmath=False, nogil=True)
def _plateau_one(gray, cx, cy, th0, th1, band, radius, half, stride, extent, has_linear, lin, scale,
                 outlier_sigmas, buf):
    """Plateau pixels of one corner into buf's columns (rows x - cx, uy, grey value, side S = +-1); returns their count.

    The grid's columns and rows are clipped to the image and to the
    plateau's disc beforehand; the exact tests stay.
    """
    h, w = gray.shape
    x0 = np.rint(cx)
    y0 = np.rint(cy)
    n1x, n1y = -math.sin(th0), math.cos(th0)
    n2x, n2y = -math.sin(th1), math.cos(th1)
    spacing = 2.0 * radius * abs(math.sin(th0 - th1))
    lim = spacing - band
    ext2 = (extent * radius) ** 2
    thresh = outlier_sigmas * max(scale, 0.5)
    l0, l1, l2, l3, l4, l5 = lin[0], lin[1], lin[2], lin[3], lin[4], lin[5]
    count = 0
    n_off = (2 * half) // stride + 1
    gx0 = int(x0) - half  # the grid's first column and row, pixels
    gy0 = int(y0) - half
    # grid columns and rows inside the image: 0 <= g0 + i * stride < w
    ix_img_lo = max(0, -(gx0 // stride))
    ix_img_hi = min(n_off - 1, (w - 1 - gx0) // stride)
    iy_img_lo = max(0, -(gy0 // stride))
    iy_img_hi = min(n_off - 1, (h - 1 - gy0) // stride)
    for iy in range(iy_img_lo, iy_img_hi + 1):
        yy = y0 - half + iy * stride
        dy = yy - cy
        if dy * dy > ext2:
            continue
        uy = dy / radius
        # columns that can be in the disc (the exact test is below)
        reach_x = math.sqrt(ext2 - dy * dy) + 1.0
        ix_lo = max(ix_img_lo, int(math.floor((cx - reach_x - (x0 - half)) / stride)))
        ix_hi = min(ix_img_hi, int(math.ceil((cx + reach_x - (x0 - half)) / stride)))
        row = int(yy)
        # the row in up to three runs of columns, without those surely in a band (the exact tests stay)
        a_lo, a_hi = _strip(n1x, n1y, dy, band, cx, x0 - half, stride, ix_lo, ix_hi)
        b_lo, b_hi = _strip(n2x, n2y, dy, band, cx, x0 - half, stride, ix_lo, ix_hi)
        if b_lo < a_lo:
            a_lo, a_hi, b_lo, b_hi = b_lo, b_hi, a_lo, a_hi
        r0_lo, r0_hi = ix_lo, a_lo - 1
        if b_lo <= a_hi + 1:  # overlapping strips
            r1_lo, r1_hi = max(a_hi, b_hi) + 1, ix_hi
            r2_lo, r2_hi = ix_hi + 1, ix_hi
        else:
            r1_lo, r1_hi = a_hi + 1, b_lo - 1
            r2_lo, r2_hi = b_hi + 1, ix_hi
        for run in range(3):
            run_lo = r0_lo if run == 0 else (r1_lo if run == 1 else r2_lo)
            run_hi = r0_hi if run == 0 else (r1_hi if run == 1 else r2_hi)
            xi = gx0 + run_lo * stride  # the column, as an index and as a coordinate (exact integers)
            xx = x0 - half + run_lo * stride
            for _ in range(run_lo, run_hi + 1):
                dx = xx - cx
                s1 = n1x * dx + n1y * dy
                s2 = n2x * dx + n2y * dy
                pv = float(gray[row, xi])  # read first: every column of a run is in the image
                xi += stride
                xx += stride
                if abs(s1) <= band or abs(s2) <= band:
                    continue
                if not (abs(s1) <= lim and abs(s2) <= lim and dx * dx + dy * dy <= ext2):
                    continue
                sign = 1.0 if (s1 > 0) == (s2 > 0) else -1.0
                if math.isnan(pv):  # masked out
                    continue
                if has_linear:
                    ux = dx / radius
                    level = l0 + l1 * ux + l2 * uy
                    gain = l3 + l4 * ux + l5 * uy
                    if not abs(level + sign * gain - pv) <= thresh:
                        continue
                buf[0, count] = dx
                buf[1, count] = uy
                buf[2, count] = pv
                buf[3, count] = sign
                count += 1
    return count


@njit(cache=True, fastmath={"reassoc"}, nogil=True)
def _plateau_sums(buf, count, radius, hp, bp):
    """The plateau sums of the `count` pixels in buf (:func:`_plateau_one`): fills hp (6, 6), bp (6); returns vvp.

    Summed in any order (``fastmath`` reassociation only, so the loop is
    vectorised): the sums differ from the pixel-order sums by rounding,
    ~1e-15 of the largest.  ``ux = (x - cx) / R`` is the same division as
    in the scan's outlier test.
    """
    c = s_x = s_y = s_xx = s_xy = s_yy = s_v = s_vx = s_vy = 0.0  # sum of S uy^b ux^a, and of S v ...
    p_x = p_y = p_xx = p_xy = p_yy = p_v = p_vx = p_vy = vv = 0.0  # the plain sums
    for j in range(count):
        ux, uy, pv, sg = buf[0, j] / radius, buf[1, j], buf[2, j], buf[3, j]
        xx, xy, yy = ux * ux, uy * ux, uy * uy
        vx, vy = ux * pv, uy * pv
        c += sg
        p_x += ux
        p_y += uy
        p_xx += xx
        p_xy += xy
        p_yy += yy
        p_v += pv
        p_vx += vx
        p_vy += vy
        s_x += sg * ux
        s_y += sg * uy
        s_xx += sg * xx
        s_xy += sg * xy
        s_yy += sg * yy
        s_v += sg * pv
        s_vx += sg * vx
        s_vy += sg * vy
        vv += pv * pv
    n = float(count)
    plain = ((n, p_x, p_y), (p_x, p_xx, p_xy), (p_y, p_xy, p_yy))
    signed = ((c, s_x, s_y), (s_x, s_xx, s_xy), (s_y, s_xy, s_yy))
    for i in range(3):
        for j in range(3):
            hp[i, j] = plain[i][j]
            hp[i + 3, j + 3] = plain[i][j]
            hp[i, j + 3] = signed[i][j]
            hp[i + 3, j] = signed[i][j]
    bp[0], bp[1], bp[2] = p_v, p_vx, p_vy
    bp[3], bp[4], bp[5] = s_v, s_vx, s_vy
    return vv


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
    sx = np.empty((n, max_band), dtype=np.int32)  # pixel columns and rows (within the image)
    sy = np.empty((n, max_band), dtype=np.int32)
    sv = np.empty((n, max_band), dtype=gray.dtype)  # grey values as the image holds them
    count = np.zeros(n, dtype=np.int64)
    hp = np.zeros((n, 6, 6))
    bp = np.zeros((n, 6))
    vvp = np.zeros(n)
    n_plateau = np.zeros(n)
    buf = np.empty((4, ((2 * half_p) // stride + 1) ** 2))  # one corner's plateau pixels
    for i in range(n):
        count[i] = _band_one(gray, centre[i, 0], centre[i, 1], theta[i, 0], theta[i, 1], band_fit[i], radius[i],
                             sx[i], sy[i], sv[i])
        npl = _plateau_one(gray, centre[i, 0], centre[i, 1], theta[i, 0], theta[i, 1], band[i], radius[i],
                           half_p, stride, extent, has_linear, linear[i], scale[i], outlier_sigmas, buf)
        vv = _plateau_sums(buf, npl, radius[i], hp[i], bp[i])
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
        c = count[i]
        zero = (cx - cx) / r  # the padding's offsets
        for j in range(c):  # the pixels, then the padding: two loops without a branch (vectorised)
            x, y = float(sx[i, j]), float(sy[i, j])
            bx[i, j] = x
            by[i, j] = y
            bv[i, j] = float(sv[i, j])
            bw[i, j] = 1.0
            ux[i, j] = (x - cx) / r
            uy[i, j] = (y - cy) / r
        for j in range(c, p):
            bx[i, j] = cx
            by[i, j] = cy
            bv[i, j] = 0.0
            bw[i, j] = 0.0
            ux[i, j] = zero
            uy[i, j] = zero
    return bx, by, bv, bw, ux, uy, count, hp, bp, vvp, n_plateau
