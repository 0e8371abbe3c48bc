"""Directions of the two edges that cross at an X-junction.

The paper takes its edges from an edge detector; to know which edge pixels
belong to which of the two edges meeting at a corner, calib first estimates
the two edge directions from a gradient-orientation histogram of the window.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.refine.windows import Windows

__all__ = ["estimate_edge_angles"]

_N_BINS = 72  # 2.5 degree bins over [0, pi)


def estimate_edge_angles(
    windows: Windows,
    radius: NDArray,
    *,
    min_separation_deg: float = 20.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Tangent angles of the two edges through each window's corner.

    Parameters
    ----------
    windows : Windows
        Windows centred on the coarse corners.
    radius : (N,) ndarray
        Radius in pixels of the disc of each window that is used.
    min_separation_deg : float
        Least angle between the two edges, in degrees.

    Returns
    -------
    theta : (N, 2) float64 ndarray
        Edge tangent angles in radians, in [0, pi), measured from the +x axis
        towards +y (image coordinates, y down).
    strength : (N, 2) float64 ndarray
        Share of the window's squared gradient magnitude at each peak; a
        clean X-junction gives two comparable peaks.

    Notes
    -----
    Each pixel votes with weight ``|g|^2`` for its gradient (normal)
    orientation modulo pi into a 72-bin histogram (linear vote between the
    two nearest bins); the histogram is smoothed circularly and the highest
    bin and the highest bin at least `min_separation_deg` away give the two
    normals, each refined by a parabola through the three bins at its peak.
    """
    gx, gy = windows.gradients()
    n = len(gx)
    r2 = windows.dx[None, None, :] ** 2 + windows.dy[None, :, None] ** 2
    inner = windows.inside & (r2 <= (radius[:, None, None] - 1.0) ** 2) & (r2 >= 1.0)
    weight = np.where(inner, gx * gx + gy * gy, 0.0).reshape(n, -1)
    phi = np.mod(np.arctan2(gy, gx), np.pi).reshape(n, -1)
    pos = phi / np.pi * _N_BINS
    lo = np.floor(pos).astype(np.intp) % _N_BINS
    frac = pos - np.floor(pos)
    hi = (lo + 1) % _N_BINS
    rows = np.arange(n)[:, None] * _N_BINS
    hist = np.bincount((rows + lo).ravel(), (weight * (1 - frac)).ravel(), minlength=n * _N_BINS)
    hist += np.bincount((rows + hi).ravel(), (weight * frac).ravel(), minlength=n * _N_BINS)
    hist = hist.reshape(n, _N_BINS)
    hist = 0.25 * np.roll(hist, 1, axis=1) + 0.5 * hist + 0.25 * np.roll(hist, -1, axis=1)
    total = np.maximum(hist.sum(axis=1), 1e-300)

    bins = np.arange(_N_BINS)
    k1 = np.argmax(hist, axis=1)
    sep = int(np.ceil(min_separation_deg / 180.0 * _N_BINS))
    circ = np.abs((bins[None, :] - k1[:, None] + _N_BINS // 2) % _N_BINS - _N_BINS // 2)
    k2 = np.argmax(np.where(circ >= sep, hist, -1.0), axis=1)
    peaks = np.stack([k1, k2], axis=1)
    take = lambda k: np.take_along_axis(hist, k % _N_BINS, axis=1)  # noqa: E731
    h0, hm, hp = take(peaks), take(peaks - 1), take(peaks + 1)
    denom = hm - 2 * h0 + hp
    shift = np.where(np.abs(denom) > 1e-300, 0.5 * (hm - hp) / np.where(denom == 0, 1, denom), 0.0)
    shift = np.clip(shift, -0.5, 0.5)
    normal_angle = (peaks + shift) * (np.pi / _N_BINS)
    theta = np.mod(normal_angle + 0.5 * np.pi, np.pi)
    return theta, h0 / total[:, None]
