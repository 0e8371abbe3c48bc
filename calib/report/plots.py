"""The report's figures, as PNG bytes (matplotlib, imported inside each function).

Each function draws one figure on a fresh :class:`matplotlib.figure.Figure`
(no pyplot, so no global state and no display needed) and returns its PNG
encoding.  Inputs are plain arrays; pixels are (x, y) with integer values at
pixel centres, and image plots put the origin at the top left, as the image.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "warm_up",
    "plot_board_error",
    "plot_coverage",
    "plot_projection_uncertainty",
    "plot_residual_histogram",
    "plot_residual_vectors",
    "plot_truth",
    "plot_view_errors",
    "plot_view_values",
]

DPI = 96
COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")


def _figure(width_in: float, height_in: float, *, left_in: float = 0.8, right_in: float = 0.25,
            bottom_in: float = 0.55, top_in: float = 0.35, hspace: float = 0.35, wspace: float = 0.3):
    """A figure with fixed margins in inches.

    No layout engine: constrained layout measures every text several times
    and took half of the figures' time; the margins here fit the labels each
    figure draws (a colorbar takes its room from its axes).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    fig.subplots_adjust(left=left_in / width_in, right=1.0 - right_in / width_in, bottom=bottom_in / height_in,
                        top=1.0 - top_in / height_in, hspace=hspace, wspace=wspace)
    return fig


def warm_up() -> None:
    """Import matplotlib's figure and Agg modules and lay out text once; returns nothing.

    The first figure of a process pays for the import of :mod:`matplotlib.figure`
    (with the 3D projection it registers) and for loading the font and laying out
    its first glyphs: about 1.5 s of CPU in all.  Drawing one small axes with a
    tick label and a title here pays it up front, so that a caller can do it in a
    background thread while other work runs (``calib run`` does it during the
    detection).  It changes no setting: the report's figures are the same bytes
    with or without it.
    """
    fig = _figure(1.5, 1.0)
    ax = fig.subplots()
    ax.set_title("x", fontsize=8)
    ax.tick_params(labelsize=7)
    _png(fig)


PNG_COMPRESS_LEVEL = 3
"""zlib level of the figures' PNG files: the same pixels as Pillow's default 6 in 0.7x its encoding time (59 ->
42 ms of CPU over a default run's 5 figures on bouguet), for files -4 to +20 % the size."""


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None},
                pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    return buf.getvalue()


def _values(v) -> NDArray[np.float64]:
    return np.array([np.nan if x is None else float(x) for x in v], dtype=np.float64)


def _grouped_bars(ax, views: list[str], series: dict[str, list], *, log: bool = False) -> None:
    n = max(1, len(series))
    width = 0.8 / n
    x = np.arange(len(views))
    for k, (name, vals) in enumerate(series.items()):
        y = _values(vals)
        if log:
            y = np.where(y > 0, y, np.nan)
        ax.bar(x + (k - (n - 1) / 2) * width, np.nan_to_num(y, nan=0.0), width, label=name,
               color=COLOURS[k % len(COLOURS)])
    ax.set_xticks(x, views, rotation=60, ha="right", fontsize=7)
    ax.set_xlim(-0.6, len(views) - 0.4)
    if log:
        ax.set_yscale("log")
    ax.grid(axis="y", alpha=0.3)


def plot_view_errors(views: list[str], rms_px: dict[str, list], holdout_px: dict[str, list]) -> bytes:
    """Grouped bars per view: calibration RMS (top) and hold-out RMS (bottom), pixels.

    Parameters
    ----------
    views : list of str
        Image names, the x axis.
    rms_px, holdout_px : dict
        Method -> per-view values in pixels (None where absent).
    """
    fig = _figure(10, 6, left_in=1.05, bottom_in=1.25, hspace=0.12)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    _grouped_bars(ax1, views, rms_px, log=True)
    ax1.set_ylabel("RMS reprojection (px)")
    ax1.legend(fontsize=8, ncols=len(rms_px))
    _grouped_bars(ax2, views, holdout_px, log=True)
    ax2.set_ylabel("hold-out RMS (px)")
    return _png(fig)


def plot_view_values(views: list[str], values: dict[str, list], *, ylabel: str, log: bool = False) -> bytes:
    """Grouped bars of one per-view quantity per method."""
    fig = _figure(10, 3.6, left_in=1.05, bottom_in=1.25)
    ax = fig.subplots()
    _grouped_bars(ax, views, values, log=log)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8, ncols=len(values))
    return _png(fig)


def _frame(ax, image_size) -> None:
    w, h = image_size
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.plot([-0.5, w - 0.5, w - 0.5, -0.5, -0.5], [-0.5, -0.5, h - 0.5, h - 0.5, -0.5], color="0.3", lw=0.8)
    ax.tick_params(labelsize=7)


def plot_residual_vectors(per_method: dict[str, tuple[NDArray, NDArray, NDArray]], image_size) -> bytes | None:
    """Residual vectors drawn at their corners over the image frame, one panel per method.

    Parameters
    ----------
    per_method : dict
        Method -> (corners (V, N, 2) px, residuals (V, N, 2) px, status (V, N)
        with "inlier" / "outlier" / "missing").
    image_size : (int, int)
        (width, height), pixels.

    Notes
    -----
    Each panel has its own scale, chosen so that the 99th percentile of that
    method's inlier residuals is drawn 4% of the image width long; the key
    arrow in the corner gives the length in pixels.
    """
    if not per_method:
        return None
    w, h = image_size
    n = len(per_method)
    ncols = 2 if n > 1 else 1
    nrows = (n + ncols - 1) // ncols
    fig = _figure(10 if ncols == 2 else 6, (10 / ncols) * h / w * nrows + 0.6 * nrows)
    axes = np.atleast_1d(fig.subplots(nrows, ncols)).ravel()
    for ax, (name, (q, r, s)) in zip(axes, per_method.items()):
        lengths = np.linalg.norm(r[s == "inlier"], axis=-1)
        lengths = lengths[np.isfinite(lengths)]
        ref = float(np.percentile(lengths, 99)) if lengths.size else 1.0
        ref = ref if ref > 0 else 1.0
        key = float(f"{ref:.1g}")
        scale = 0.04 * w / ref  # drawn pixels per residual pixel
        _frame(ax, image_size)
        for status, colour in (("inlier", "#1f77b4"), ("outlier", "#d62728")):
            sel = (s == status) & np.isfinite(r).all(axis=-1) & np.isfinite(q).all(axis=-1)
            if sel.any():
                ax.quiver(q[sel][:, 0], q[sel][:, 1], r[sel][:, 0] * scale, r[sel][:, 1] * scale,
                          angles="xy", scale_units="xy", scale=1.0, color=colour, width=0.003)
        ax.quiver([0.05 * w], [0.95 * h], [key * scale], [0.0], angles="xy", scale_units="xy", scale=1.0,
                  color="k", width=0.004)
        ax.text(0.05 * w, 0.92 * h, f"{key:g} px", fontsize=8)
        ax.set_title(name, fontsize=9)
    for ax in axes[n:]:
        ax.set_axis_off()
    return _png(fig)


def plot_residual_histogram(per_method: dict[str, NDArray]) -> bytes | None:
    """Histogram of residual lengths (pixels), one step line per method."""
    data = {k: np.asarray(v, float)[np.isfinite(v)] for k, v in per_method.items()}
    data = {k: v for k, v in data.items() if v.size}
    if not data:
        return None
    top = max(float(np.percentile(v, 99.5)) for v in data.values())
    top = top if top > 0 else 1.0
    bins = np.linspace(0.0, top, 41)
    fig = _figure(7, 3.6)
    ax = fig.subplots()
    for k, (name, v) in enumerate(data.items()):
        ax.hist(np.clip(v, 0, top), bins=bins, histtype="step", lw=1.5, label=f"{name} (n={v.size})",
                color=COLOURS[k % len(COLOURS)])
    ax.set_xlabel("|residual| (px)")
    ax.set_ylabel("corners")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _png(fig)


def plot_coverage(corners: NDArray, pattern_size, image_size, *, cells: tuple[int, int] = (16, 12)) -> bytes | None:
    """Where the corners fell on the sensor: count per cell, corners and each view's board outline.

    Parameters
    ----------
    corners : (V, N, 2) array_like
        Corners of every view, pixels (NaN where missing).
    pattern_size : (int, int)
        (cols, rows) of the grid, for the outlines.
    image_size : (int, int)
    cells : (int, int)
        Cells across and down for the counts.
    """
    q = np.asarray(corners, dtype=np.float64)
    if q.size == 0:
        return None
    w, h = image_size
    cols, rows = pattern_size
    fig = _figure(7, 7 * h / w + 0.6)
    ax = fig.subplots()
    flat = q.reshape(-1, 2)
    flat = flat[np.isfinite(flat).all(axis=1)]
    counts, _, _ = np.histogram2d(flat[:, 1], flat[:, 0], bins=[cells[1], cells[0]],
                                  range=[[-0.5, h - 0.5], [-0.5, w - 0.5]])
    im = ax.imshow(counts, extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="Greens", alpha=0.8,
                   vmin=0, interpolation="nearest")
    fig.colorbar(im, ax=ax, shrink=0.8, label="corners per cell")
    outline = np.r_[np.arange(cols), np.arange(1, rows) * cols + cols - 1,
                    (rows - 1) * cols + np.arange(cols - 2, -1, -1), np.arange(rows - 2, -1, -1) * cols]
    for view in q:
        ring = view[outline]
        if np.isfinite(ring).all():
            ax.plot(np.r_[ring[:, 0], ring[0, 0]], np.r_[ring[:, 1], ring[0, 1]], lw=0.7, color="#1f77b4")
    ax.plot(flat[:, 0], flat[:, 1], ".", ms=1.5, color="k")
    _frame(ax, image_size)
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    return _png(fig)


def plot_board_error(per_method: dict[str, tuple[NDArray, NDArray]], pattern_size) -> bytes | None:
    """Per-corner RMS residual over the views, drawn on the board grid, one panel per method.

    Parameters
    ----------
    per_method : dict
        Method -> (residuals (V, N, 2) px, status (V, N)); only "inlier"
        corners count.
    pattern_size : (int, int)
        (cols, rows); corner k is drawn at row k // cols, column k % cols.
        Each panel has its own colour scale.
    """
    if not per_method:
        return None
    cols, rows = pattern_size
    maps = {}
    for name, (r, s) in per_method.items():
        sq = np.sum(np.asarray(r, float) ** 2, axis=-1)
        ok = (np.asarray(s) == "inlier") & np.isfinite(sq)
        n = ok.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            maps[name] = np.where(n > 0, np.sqrt(np.where(ok, sq, 0).sum(axis=0) / np.maximum(n, 1)),
                                  np.nan).reshape(rows, cols)
    n = len(maps)
    ncols = min(n, 2)
    nrows = (n + ncols - 1) // ncols
    fig = _figure(10 if ncols == 2 else 6, 0.5 + nrows * (4.6 if ncols == 2 else 5.2) * rows / cols + 0.4)
    axes = np.atleast_1d(fig.subplots(nrows, ncols)).ravel()
    for ax, (name, m) in zip(axes, maps.items()):
        vmax = float(np.nanmax(m)) if np.isfinite(m).any() else 1.0
        im = ax.imshow(m, cmap="viridis", vmin=0, vmax=vmax if vmax > 0 else 1.0, interpolation="nearest")
        fig.colorbar(im, ax=ax, shrink=0.8, label="RMS residual (px)")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("column", fontsize=8)
        ax.set_ylabel("row", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes[n:]:
        ax.set_axis_off()
    return _png(fig)


def plot_truth(per_method: dict[str, dict]) -> bytes | None:
    """Bars of each method's RMS corner error against the truth, beside the Cramér–Rao bound."""
    names = [k for k, v in per_method.items() if v.get("corner_rms_px") is not None]
    if not names:
        return None
    fig = _figure(7, 3.6)
    ax = fig.subplots()
    x = np.arange(len(names))
    err = [per_method[k]["corner_rms_px"] for k in names]
    bound = [per_method[k]["crlb_rms_px"] or np.nan for k in names]
    ax.bar(x - 0.2, err, 0.4, label="RMS error vs truth", color=COLOURS[0])
    ax.bar(x + 0.2, bound, 0.4, label="Cramér–Rao bound", color="0.6")
    ax.set_xticks(x, names)
    ax.set_yscale("log")
    ax.set_ylabel("px (radial RMS)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return _png(fig)


def plot_projection_uncertainty(cameramodel_path: str | Path, *, grid: tuple[int, int] = (32, 24)) -> bytes | None:
    """mrcal's projection uncertainty over the image, as a contour map (pixels)."""
    import mrcal

    model = mrcal.cameramodel(str(cameramodel_path))
    if model.optimization_inputs() is None:
        return None
    w, h = model.imagersize()
    xs = np.linspace(0, w - 1, grid[0])
    ys = np.linspace(0, h - 1, grid[1])
    q = np.stack(np.meshgrid(xs, ys), axis=-1)
    v = mrcal.unproject(q.reshape(-1, 2), *model.intrinsics(), normalize=True)
    sigma = mrcal.projection_uncertainty(v, model=model, atinfinity=True, what="worstdirection-stdev")
    sigma = np.asarray(sigma, dtype=np.float64).reshape(grid[1], grid[0])
    fig = _figure(7, 7 * h / w + 0.6)
    ax = fig.subplots()
    levels = np.unique(np.quantile(sigma[np.isfinite(sigma)], np.linspace(0, 1, 12)))
    cs = ax.contourf(xs, ys, sigma, levels=levels if levels.size > 1 else 10, cmap="magma_r")
    fig.colorbar(cs, ax=ax, shrink=0.8, label="1-sigma projection uncertainty (px)")
    _frame(ax, (int(w), int(h)))
    return _png(fig)


def plot_uncertainty_map(grid: dict, image_size, *, level_px: float, region_px: NDArray | None = None) -> bytes | None:
    """The projection uncertainty over the image, with its contour at `level_px` (pixels).

    Parameters
    ----------
    grid : dict
        ``x_px`` (gx,), ``y_px`` (gy,), ``sigma_px`` (gy, gx): worst-direction
        1-sigma projection uncertainty, pixels.
    image_size : (int, int)
    level_px : float
        The level whose contour is drawn (the valid region's).
    region_px : (M, 2) ndarray, optional
        The valid region's polygon, drawn dashed.
    """
    from matplotlib.colors import LogNorm

    xs = np.asarray(grid["x_px"], dtype=np.float64)
    ys = np.asarray(grid["y_px"], dtype=np.float64)
    sigma = np.asarray(grid["sigma_px"], dtype=np.float64)
    finite = sigma[np.isfinite(sigma) & (sigma > 0)]
    if finite.size == 0:
        return None
    w, h = image_size
    fig = _figure(7, 7 * h / w + 0.6)
    ax = fig.subplots()
    lo, hi = float(finite.min()), float(finite.max())
    if hi <= lo * 1.01:
        hi = lo * 1.5
    levels = np.geomspace(lo, hi, 14)
    cs = ax.contourf(xs, ys, np.clip(sigma, lo, hi), levels=levels, cmap="magma_r", norm=LogNorm(lo, hi))
    fig.colorbar(cs, ax=ax, shrink=0.8, label="1-sigma projection uncertainty (px)", format="%.3g")
    if lo < level_px < hi:
        c = ax.contour(xs, ys, sigma, levels=[level_px], colors="#00a0ff", linewidths=2.0)
        ax.clabel(c, fmt=f"{level_px:g} px", fontsize=8)
    if region_px is not None and len(region_px):
        r = np.asarray(region_px, dtype=np.float64)
        ax.plot(r[:, 0], r[:, 1], "--", color="white", lw=1.0)
    _frame(ax, image_size)
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    return _png(fig)
