"""Compiled (numba) steps 1-3 of the edge stage: the paper's method, fused per corner.

The same arithmetic as the numpy reference, step by step, one corner (or
one edge pixel) per loop iteration, serial and free of the GIL (the callers split
the corners over threads: :mod:`calib.refine.chunks`):

- :func:`edge_windows`: the corner's window (:func:`calib.refine.windows.gather_windows`),
  its central-difference gradients, the two edge angles from the
  gradient-orientation histogram (:func:`calib.refine.orientation.estimate_edge_angles`)
  and the blur (``calib.refine.edge_method._estimate_blur``);
- :func:`edge_maps`: step 1, the thin edge pixels of both edges
  (:func:`calib.refine.edge_pixels.find_edge_pixels`);
- :func:`normals_and_profiles`: step 2, the normal of each edge pixel from
  its 5x5 neighbourhood (:func:`calib.refine.normals.edge_normals_5x5`), and
  step 3, the virtual pixels along it by bilinear interpolation, eq. (6)
  (:func:`calib.refine.profiles.sample_normal_profiles`).

Sums are taken in the reference's order (the histogram's two vote passes
separately, as its two ``bincount`` calls), so the results agree with it to
the last bits of ``atan2``/``sin``/``cos`` (``tests/test_edge_kernel.py``:
corners within 1e-9 px).  Coordinates are (x, y) pixels, integer values
pixel centres; windows are indexed ``[row, col]`` = ``[y, x]``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from calib.refine import junction_kernel as _junction_kernel  # noqa: F401  (sets the threading layer)
from calib.refine.quickselect import kth_smallest, kth_smallest_with_fill

__all__ = ["edge_maps", "edge_windows", "normals_and_profiles"]

_N_BINS = 72
_PI = math.pi


@njit(cache=True, fastmath=False, nogil=True)
def _window_one(gray, cx, cy, half, values, inside, gx, gy):
    """Window values, inside flags and gradients of one corner (see `gather_windows`, `Windows.gradients`)."""
    h, w = gray.shape
    size = 2 * half + 1
    ox = int(np.rint(cx))
    oy = int(np.rint(cy))
    for r in range(size):
        y = oy + r - half
        yin = y >= 0 and y < h
        yc = min(max(y, 0), h - 1)
        for c in range(size):
            x = ox + c - half
            xc = min(max(x, 0), w - 1)
            values[r, c] = float(gray[yc, xc])
            inside[r, c] = yin and x >= 0 and x < w
    for r in range(size):
        for c in range(size):
            gx[r, c] = 0.5 * (values[r, c + 1] - values[r, c - 1]) if 0 < c < size - 1 else 0.0
            gy[r, c] = 0.5 * (values[r + 1, c] - values[r - 1, c]) if 0 < r < size - 1 else 0.0
    return ox, oy


@njit(cache=True, fastmath=False, nogil=True)
def _mod_pi(a):
    """``a % pi`` (Python's float modulo, no ``fmod`` call) for an angle a in [-pi, pi]."""
    if a < 0.0:
        return a + _PI if a > -_PI else 0.0  # fmod(a, pi) is a itself inside (-pi, pi); -pi gives +0.0
    return a if 0.0 < a < _PI else 0.0  # ±0 and pi give +0.0


@njit(cache=True, fastmath=False, nogil=True)
def _angles_one(gx, gy, inside, half, radius, sep, theta):
    """The two edge tangent angles of one window into theta (see `estimate_edge_angles`)."""
    size = 2 * half + 1
    h_lo = np.zeros(_N_BINS)
    h_hi = np.zeros(_N_BINS)
    lim = (radius - 1.0) ** 2
    for r in range(size):
        dy = float(r - half)
        for c in range(size):
            dx = float(c - half)
            r2 = dx**2 + dy**2
            inner = inside[r, c] and r2 <= lim and r2 >= 1.0
            weight = gx[r, c] * gx[r, c] + gy[r, c] * gy[r, c] if inner else 0.0
            if weight == 0.0:
                continue  # a vote of 0 (the reference adds it; the sums are the same)
            phi = _mod_pi(math.atan2(gy[r, c], gx[r, c]))
            pos = phi / _PI * _N_BINS
            fl = math.floor(pos)
            lo = int(fl)
            if lo >= _N_BINS or lo < 0:  # pos = N (phi just below pi), or NaN gradients: the reference's ``% N``
                lo %= _N_BINS
            frac = pos - fl
            hi = lo + 1 if lo + 1 < _N_BINS else 0
            h_lo[lo] += weight * (1 - frac)
            h_hi[hi] += weight * frac
    hist = h_lo + h_hi
    smooth = np.empty(_N_BINS)
    for k in range(_N_BINS):
        smooth[k] = 0.25 * hist[(k - 1) % _N_BINS] + 0.5 * hist[k] + 0.25 * hist[(k + 1) % _N_BINS]
    k1 = 0
    for k in range(1, _N_BINS):
        if smooth[k] > smooth[k1]:
            k1 = k
    k2 = -1
    best = 0.0
    for k in range(_N_BINS):
        circ = abs((k - k1 + _N_BINS // 2) % _N_BINS - _N_BINS // 2)
        val = smooth[k] if circ >= sep else -1.0
        if k2 < 0 or val > best:
            k2 = k
            best = val
    for i in range(2):
        peak = k1 if i == 0 else k2
        h0 = smooth[peak % _N_BINS]
        hm = smooth[(peak - 1) % _N_BINS]
        hp = smooth[(peak + 1) % _N_BINS]
        denom = hm - 2 * h0 + hp
        shift = 0.5 * (hm - hp) / (1.0 if denom == 0 else denom) if abs(denom) > 1e-300 else 0.0
        shift = min(max(shift, -0.5), 0.5)
        normal_angle = (peak + shift) * (_PI / _N_BINS)
        theta[i] = (normal_angle + 0.5 * _PI) % _PI


@njit(cache=True, fastmath=False, nogil=True)
def _blur_one(values, gx, gy, inside, half, radius, levels, work_g, work_v, work_x, work_y, counts):
    """Blur sigma of one window (see ``edge_method._estimate_blur``).

    The reference takes percentiles of all W*W window pixels, the unused ones
    (outside the disc or the image) standing in as gradient 0 and grey value
    the centre's; here only the used pixels are selected from, with the
    unused ones counted in (:func:`calib.refine.quickselect.kth_smallest_with_fill`): the same values.
    On an integer image (``levels > 0``: grey values 0 .. levels - 1) the
    grey percentiles are counted in a histogram of the levels
    (:func:`_kth_level`) and the peak gradient is selected by
    :func:`_peak_gradient`: the same values again, in less time.
    """
    size = 2 * half + 1
    m = size * size
    centre = values[half, half]
    lim = (radius - 1) ** 2
    k_lo, k_hi, k_g = int(0.05 * m), int(0.95 * m), int(0.99 * m)
    if levels > 0:  # integer grey values: no NaN, exact squared gradients
        for j in range(levels):
            counts[j] = 0
        k = 0
        for r in range(size):
            dy = float(r - half)
            for c in range(size):
                dx = float(c - half)
                if inside[r, c] and dx**2 + dy**2 <= lim:
                    work_x[k] = gx[r, c]
                    work_y[k] = gy[r, c]
                    work_g[k] = gx[r, c] * gx[r, c] + gy[r, c] * gy[r, c]
                    counts[int(values[r, c])] += 1
                    k += 1
        counts[int(centre)] += m - k
        g_peak = _peak_gradient(work_g, work_x, work_y, k, m - k_g, work_v) if m - k_g <= k else 0.0
        v_lo = _kth_level(counts, levels, k_lo)
        v_hi = _kth_level(counts, levels, k_hi)
        sigma = (v_hi - v_lo) / (math.sqrt(2 * _PI) * max(g_peak, 1e-9))
        return min(max(sigma, 0.5), 8.0)
    k = 0
    finite = not math.isnan(centre)
    for r in range(size):
        dy = float(r - half)
        for c in range(size):
            dx = float(c - half)
            if inside[r, c] and dx**2 + dy**2 <= lim:
                work_g[k] = math.hypot(gx[r, c], gy[r, c])
                work_v[k] = values[r, c]
                finite = finite and not (math.isnan(work_g[k]) or math.isnan(work_v[k]))
                k += 1
    if finite:
        g_peak = kth_smallest_with_fill(work_g, k, m - k, 0.0, k_g)
        v_hi = kth_smallest_with_fill(work_v, k, m - k, centre, k_hi)
        v_lo = kth_smallest_with_fill(work_v, k, m - k, centre, k_lo)
    else:  # NaN grey values (masked pixels): numpy's order, NaN last, over the full window
        k = 0
        for r in range(size):
            dy = float(r - half)
            for c in range(size):
                dx = float(c - half)
                use = inside[r, c] and dx**2 + dy**2 <= lim
                work_g[k] = math.hypot(gx[r, c], gy[r, c]) if use else 0.0
                work_v[k] = values[r, c] if use else centre
                k += 1
        g_peak = np.partition(work_g, k_g)[k_g]
        upper = np.partition(work_v, k_hi)  # the k_hi smallest first: the k_lo-th of them is the k_lo-th of all
        v_hi = upper[k_hi]
        v_lo = np.partition(upper[:k_hi], k_lo)[k_lo] if k_lo < k_hi else upper[k_lo]
    sigma = (v_hi - v_lo) / (math.sqrt(2 * _PI) * max(g_peak, 1e-9))
    return min(max(sigma, 0.5), 8.0)


@njit(cache=True, fastmath=False, nogil=True)
def _kth_level(counts, levels, k):
    """The k-th smallest (0-based) grey level of a histogram ``counts[:levels]``, as a float."""
    seen = 0
    for j in range(levels):
        seen += counts[j]
        if seen > k:
            return float(j)
    return math.nan  # k beyond the count: not reached by the callers


@njit(cache=True, fastmath=False, nogil=True)
def _peak_gradient(sq, gx, gy, n, t, work):
    """The t-th largest ``hypot(gx, gy)`` of n gradients (``1 <= t <= n``) whose squares ``sq`` are exact.

    ``math.hypot`` is only computed for the gradients whose square is
    within 1e-12 (relative) of the t-th largest square: every other one is
    smaller than each of the t largest by far more than hypot's rounding,
    so the t-th largest of these few is the t-th largest of all, the same
    value as selecting among all n hypots.  Reorders nothing but `work`.
    """
    for j in range(n):
        work[j] = sq[j]
    s_t = kth_smallest(work, n, n - t)
    if not s_t > 1e-200 or math.isinf(s_t):  # underflow or overflow: select among all
        for j in range(n):
            work[j] = math.hypot(gx[j], gy[j])
        return kth_smallest(work, n, n - t)
    floor = s_t * (1.0 - 1e-12)
    nc = 0
    for j in range(n):
        if sq[j] >= floor:
            work[nc] = math.hypot(gx[j], gy[j])
            nc += 1
    return kth_smallest(work, nc, nc - t)


@njit(cache=True, fastmath=False, nogil=True)
def edge_windows(gray, centres, radius, half, min_separation_deg, levels):
    """Windows, gradients, edge angles and blur of every corner.

    Parameters
    ----------
    gray : (H, W) uint8, uint16 or float64 ndarray
    centres : (N, 2) float64 ndarray
        Coarse corners (x, y), pixels.
    radius : (N,) float64 ndarray
        Disc radius per corner, pixels.
    half : int
        Half side of the windows (one for all corners), pixels.
    min_separation_deg : float
        Least angle between the two edges.
    levels : int
        Grey levels of an integer image (256 for uint8, 65536 for uint16),
        0 for a float image: the blur's percentiles are then counted in a
        histogram of the levels (the same values).

    Returns
    -------
    values, gx, gy : (N, W, W) float64 ndarrays
        Grey values (border pixels repeated) and gradients, W = 2 half + 1.
    inside : (N, W, W) bool ndarray
    origin : (N, 2) int64 ndarray
        (x, y) of each window's centre pixel.
    theta : (N, 2) float64 ndarray
        Edge tangent angles, radians in [0, pi).
    blur : (N,) float64 ndarray
        Blur sigma, pixels.
    """
    n = centres.shape[0]
    size = 2 * half + 1
    values = np.empty((n, size, size))
    gx = np.empty((n, size, size))
    gy = np.empty((n, size, size))
    inside = np.empty((n, size, size), dtype=np.bool_)
    origin = np.empty((n, 2), dtype=np.int64)
    theta = np.empty((n, 2))
    blur = np.empty(n)
    sep = int(math.ceil(min_separation_deg / 180.0 * _N_BINS))
    work_g = np.empty(size * size)
    work_v = np.empty(size * size)
    work_x = np.empty(size * size)
    work_y = np.empty(size * size)
    counts = np.empty(max(levels, 1), dtype=np.int64)
    for i in range(n):
        ox, oy = _window_one(gray, centres[i, 0], centres[i, 1], half, values[i], inside[i], gx[i], gy[i])
        origin[i, 0] = ox
        origin[i, 1] = oy
        _angles_one(gx[i], gy[i], inside[i], half, radius[i], sep, theta[i])
        blur[i] = _blur_one(values[i], gx[i], gy[i], inside[i], half, radius[i], levels, work_g, work_v, work_x, work_y,
                            counts)
    return values, gx, gy, inside, origin, theta, blur


@njit(cache=True, fastmath=False, nogil=True)
def edge_maps(gx, gy, inside, theta, radius, band, min_distance, rel_threshold, first):
    """Step 1: thin edge pixels of both edges of every corner (see `find_edge_pixels`), and their indices.

    Parameters
    ----------
    gx, gy : (N, W, W) float64 ndarrays
        Window gradients.
    inside : (N, W, W) bool ndarray
    theta : (N, 2) float64 ndarray
        Edge tangent angles, radians.
    radius : (N,) float64 ndarray
        Disc radius, pixels.
    band, min_distance, rel_threshold : float
        As `find_edge_pixels`.
    first : int
        Index of the first of these corners among all (the chunk's start).

    Returns
    -------
    maps : (N, 2, W, W) bool ndarray
    corner, edge, row, col : (M,) int64 ndarrays
        The edge pixels, ``np.nonzero(maps)`` in its order (row-major), the
        corner counted from `first`.
    """
    n, size, _ = gx.shape
    half = size // 2
    maps = np.zeros((n, 2, size, size), dtype=np.bool_)
    idx = np.empty((4, n * 2 * size * size), dtype=np.int64)
    m = 0
    for i in range(n):
        mag = np.empty((size, size))
        near = np.empty((size, size), dtype=np.bool_)
        r2 = radius[i] ** 2
        for e in range(2):
            nx = -math.sin(theta[i, e])
            ny = math.cos(theta[i, e])
            ct = math.cos(theta[i, e])
            st = math.sin(theta[i, e])
            peak = 0.0
            for r in range(size):
                dy = float(r - half)
                for c in range(size):
                    dx = float(c - half)
                    mag[r, c] = abs(gx[i, r, c] * nx + gy[i, r, c] * ny)
                    dn = dx * nx + dy * ny
                    da = dx * ct + dy * st
                    near[r, c] = (abs(dn) <= band and abs(da) >= min_distance and dn**2 + da**2 <= r2
                                  and inside[i, r, c])
                    if near[r, c] and mag[r, c] > peak:
                        peak = mag[r, c]
            if not peak > 0:
                continue
            ox = int(np.rint(nx))
            oy = int(np.rint(ny))
            for r in range(size):
                for c in range(size):
                    if not (near[r, c] and mag[r, c] >= rel_threshold * peak):
                        continue
                    rf, cf, rb, cb = r + oy, c + ox, r - oy, c - ox
                    fwd = mag[rf, cf] if 0 <= rf < size and 0 <= cf < size else 0.0
                    bwd = mag[rb, cb] if 0 <= rb < size and 0 <= cb < size else 0.0
                    if mag[r, c] >= fwd and mag[r, c] > bwd:
                        maps[i, e, r, c] = True
                        idx[0, m] = first + i
                        idx[1, m] = e
                        idx[2, m] = r
                        idx[3, m] = c
                        m += 1
    return maps, idx[0, :m].copy(), idx[1, :m].copy(), idx[2, :m].copy(), idx[3, :m].copy()


@njit(cache=True, fastmath=False, nogil=True)
def normals_and_profiles(gray, maps, gx, gy, origin, theta, corner, edge, row, col, n_samples, step):
    """Steps 2 and 3 for every edge pixel: its 5x5 normal and its profile of virtual pixels.

    Parameters
    ----------
    gray : (H, W) uint8, uint16 or float64 ndarray
    maps : (N, 2, W, W) bool ndarray
        Edge maps (:func:`edge_maps`).
    gx, gy : (N, W, W) float64 ndarrays
    origin : (N, 2) int64 ndarray
    theta : (N, 2) float64 ndarray
        Edge tangent angles (the reference normals' directions), radians.
    corner, edge, row, col : (M,) int64 ndarrays
        The edge pixels, in ``np.nonzero(maps)`` order.
    n_samples : int
        Odd number of virtual pixels per profile.
    step : float
        Their spacing, pixels.

    Returns
    -------
    xy : (M, 2) float64 ndarray
        Pixel centres (x, y).
    gradient : (M,) float64 ndarray
        Gradient along the edge normal, grey levels per pixel.
    normals : (M, 2) float64 ndarray
        Unit normals (x, y), oriented like the edge's.
    profiles : (M, n_samples) float64 ndarray
    """
    m = corner.shape[0]
    size = maps.shape[2]
    half = size // 2
    h, w = gray.shape
    xy = np.empty((m, 2))
    gradient = np.empty(m)
    normals = np.empty((m, 2))
    profiles = np.empty((m, n_samples))
    for j in range(m):
        i, e, r, c = corner[j], edge[j], row[j], col[j]
        refx = -math.sin(theta[i, e])
        refy = math.cos(theta[i, e])
        gradient[j] = gx[i, r, c] * refx + gy[i, r, c] * refy
        px = float(origin[i, 0] + c - half)
        py = float(origin[i, 1] + r - half)
        xy[j, 0] = px
        xy[j, 1] = py
        # the outermost pair: a farthest from the centre, b farthest from a (first of equals, row-major)
        ar, ac, best = 0, 0, -1.0
        for dr in range(-2, 3):
            for dc in range(-2, 3):
                rr, cc = r + dr, c + dc
                if 0 <= rr < size and 0 <= cc < size and maps[i, e, rr, cc]:
                    d2 = float(dr * dr + dc * dc)
                    if d2 > best:
                        ar, ac, best = dr, dc, d2
        br, bc, best = 0, 0, -1.0
        for dr in range(-2, 3):
            for dc in range(-2, 3):
                rr, cc = r + dr, c + dc
                if 0 <= rr < size and 0 <= cc < size and maps[i, e, rr, cc]:
                    d2 = float((dr - ar) ** 2 + (dc - ac) ** 2)
                    if d2 > best:
                        br, bc, best = dr, dc, d2
        d_row = float(br - ar)
        d_col = float(bc - ac)
        length = math.hypot(d_row, d_col)
        if length > 0:
            nx = d_row / length
            ny = -d_col / length
            if nx * refx + ny * refy < 0:
                nx, ny = -nx, -ny
        else:
            nx, ny = refx, refy
        normals[j, 0] = nx
        normals[j, 1] = ny
        for k in range(n_samples):
            t = (k - n_samples // 2) * step
            x = min(max(px + t * nx, 0.0), w - 1.0)
            y = min(max(py + t * ny, 0.0), h - 1.0)
            x0 = min(int(math.floor(x)), w - 2)
            y0 = min(int(math.floor(y)), h - 2)
            fx = x - x0
            fy = y - y0
            i00 = float(gray[y0, x0])
            i10 = float(gray[y0, x0 + 1])
            i01 = float(gray[y0 + 1, x0])
            i11 = float(gray[y0 + 1, x0 + 1])
            profiles[j, k] = (i11 + i00 - i10 - i01) * fx * fy + (i10 - i00) * fx + (i01 - i00) * fy + i00
    return xy, gradient, normals, profiles
