"""Is the calibration usable, where in the image, and what to shoot next.

Pure functions on numbers: the report (:mod:`calib.report.build`) feeds them
the run's projection-uncertainty grid, the used views' corners, residuals and
poses, and prints what they return as the report's first section.

The verdict has three levels, decided in this order (the thresholds are the
module constants and are printed with the verdict):

1. **not usable** -- fewer than :data:`MIN_VIEWS` used views; or the
   projection uncertainty at the image centre is above the level
   :data:`calib.calibrate.valid_region.VALID_REGION_LEVEL_PX`; or the
   residuals have structure (:func:`residual_structure`) whose size is above
   that level, i.e. the lens model is too simple for the lens;
2. **whole image** -- the uncertainty is at most the level everywhere on the
   grid (corners included);
3. **central region** -- otherwise: the region where it is at most the level
   holds the centre but not the whole image (its share of the image area is
   stated).

The projection uncertainty is the worst-direction 1-sigma of the projection
of a far-away point (mrcal's ``projection_uncertainty(atinfinity=True)``); it
is the sampling error of the calibration data under the model and does not
include lens-model error, which is why the residual-structure check is there:
it looks, in the spirit of mrcal's cross-validation, for error the
uncertainty cannot show.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "FEW_VIEWS",
    "MIN_VIEWS",
    "STRUCTURE_CELLS",
    "STRUCTURE_MIN_PX",
    "STRUCTURE_RATIO",
    "TILT_DEG",
    "Usability",
    "assess",
    "coverage_advice",
    "residual_structure",
    "view_tilts_deg",
]

MIN_VIEWS = 8
"""Fewer used views than this and the calibration is not usable: its
uncertainty estimate rests on the residual spread of too few boards."""

FEW_VIEWS = 10
"""Below this many used views the verdict adds a caution (OpenCV's tutorial asks for 10 or more)."""

STRUCTURE_CELLS = (8, 6)
"""(columns, rows) of the cells the image is split into for the residual-structure check."""

STRUCTURE_MIN_CORNERS = 5
"""A cell takes part in the check when at least this many inlier corners fall in it."""

STRUCTURE_RATIO = 3.0
"""Residuals have structure when the cells' mean residuals are this many times
larger (in the mean of ``n_c |mean_c|^2 / (2 s^2)``) than independent noise would make them."""

STRUCTURE_MIN_PX = 0.1
"""...and when their systematic part is at least this large, in pixels; below it the structure is noted in
the checks table but is too small to matter for any use of the calibration."""

TILT_DEG = 20.0
"""A view counts as tilted about an axis when its board is turned by at least this much about it."""

LEVELS = ("whole image", "central region", "not usable")

_ZONES = (("top-left", "top", "top-right"), ("left", "centre", "right"), ("bottom-left", "bottom", "bottom-right"))


@dataclass
class Usability:
    """The verdict on one calibration.

    Attributes
    ----------
    level : {"whole image", "central region", "not usable", "unknown"}
    text : str
        One line: the verdict, its reason and its thresholds.
    checks : list of dict
        ``name``, ``value``, ``threshold``, ``unit``, ``passed`` (bool or None
        when it cannot be computed), ``text``.
    cautions : list of str
        Remarks that do not change the level.
    """

    level: str
    text: str
    checks: list[dict[str, Any]] = field(default_factory=list)
    cautions: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"level": self.level, "text": self.text, "checks": self.checks, "cautions": self.cautions}


def residual_structure(q_px: NDArray, residuals_px: NDArray, image_size: tuple[int, int], *,
                       cells: tuple[int, int] = STRUCTURE_CELLS,
                       min_corners: int = STRUCTURE_MIN_CORNERS) -> dict[str, Any]:
    """How much of the residual is a smooth field over the image rather than noise.

    The image is cut into `cells`; in each cell with at least `min_corners`
    corners the mean residual vector ``m_c`` of its ``n_c`` corners is taken.
    With independent noise of per-axis variance ``s^2`` (estimated from all
    residuals), ``n_c |m_c|^2 / s^2`` is chi-square with 2 degrees of
    freedom, so ``ratio = mean_c(n_c |m_c|^2) / (2 s^2)`` is near 1; a lens
    model too simple for the lens leaves the same error at the same place in
    every view, and the ratio grows with the number of corners.  The size of
    the field is ``systematic_px = sqrt(mean_c max(0, |m_c|^2 - 2 s^2 / n_c))``
    (the noise's share removed), pixels.

    Parameters
    ----------
    q_px : (K, 2) float ndarray
        Observed corner (x, y) pixels of the inlier corners of the used views.
    residuals_px : (K, 2) float ndarray
        Their residuals (observed minus projected), pixels.
    image_size : (int, int)
        (width, height), pixels.
    cells : (int, int)
    min_corners : int

    Returns
    -------
    dict
        ``ratio`` (NaN with fewer than 2 cells), ``systematic_px``,
        ``noise_px`` (s, per axis), ``n_cells``, ``n_corners``.

    Notes
    -----
    The corners of one view share a fitted pose, so the ratio of pure noise
    sits slightly below 1; :data:`STRUCTURE_RATIO` leaves a wide margin above it.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> q = rng.uniform([0, 0], [640, 480], (4000, 2))
    >>> noise = rng.normal(0, 0.2, (4000, 2))
    >>> 0.6 < residual_structure(q, noise, (640, 480))["ratio"] < 1.5    # noise only: near 1
    True
    >>> field = (q - [320, 240]) / 800.0     # a radial error of RMS 0.289 px over the image
    >>> s = residual_structure(q, noise + field, (640, 480))
    >>> s["ratio"] > 10, round(s["systematic_px"], 2)    # the cell means smooth it a little
    (True, 0.28)
    """
    q = np.asarray(q_px, dtype=np.float64).reshape(-1, 2)
    r = np.asarray(residuals_px, dtype=np.float64).reshape(-1, 2)
    if q.shape != r.shape:
        raise ValueError(f"q_px and residuals_px must have the same shape (K, 2); got {q.shape} and {r.shape}")
    ok = np.isfinite(q).all(axis=1) & np.isfinite(r).all(axis=1)
    q, r = q[ok], r[ok]
    out: dict[str, Any] = {"ratio": math.nan, "systematic_px": math.nan, "noise_px": math.nan, "n_cells": 0,
                           "n_corners": int(len(q))}
    if len(q) < 2 * min_corners:
        return out
    w, h = image_size
    ix = np.clip((q[:, 0] / w * cells[0]).astype(int), 0, cells[0] - 1)
    iy = np.clip((q[:, 1] / h * cells[1]).astype(int), 0, cells[1] - 1)
    cell = iy * cells[0] + ix
    s2 = float(np.mean(r**2))  # per-axis variance
    out["noise_px"] = math.sqrt(s2)
    stats, excess = [], []
    for c in np.unique(cell):
        sel = cell == c
        n = int(sel.sum())
        if n < min_corners:
            continue
        m = r[sel].mean(axis=0)
        m2 = float(m @ m)
        stats.append(n * m2)
        excess.append(max(0.0, m2 - 2 * s2 / n))
    out["n_cells"] = len(stats)
    if len(stats) < 2 or s2 <= 0:
        return out
    out["ratio"] = float(np.mean(stats)) / (2 * s2)
    out["systematic_px"] = math.sqrt(float(np.mean(excess)))
    return out


def view_tilts_deg(rvecs: NDArray) -> NDArray[np.float64]:
    """Each board's turn about the camera's vertical and horizontal axes, degrees.

    Parameters
    ----------
    rvecs : (V, 3) float ndarray
        ``rt_cam_board`` rotations (Rodrigues vectors).

    Returns
    -------
    (V, 2) float64 ndarray
        Column 0: about the vertical (y) axis, ``atan2(n_x, n_z)``; column 1:
        about the horizontal (x) axis, ``atan2(n_y, n_z)``, where ``n`` is the
        board's normal in the camera frame, sign chosen towards the camera's
        +z.  0 for a board facing the camera.

    Examples
    --------
    >>> np.round(view_tilts_deg(np.array([[0.0, np.radians(30), 0.0], [np.radians(-40), 0.0, 0.0]])), 1)
    array([[30.,  0.],
           [ 0., 40.]])
    """
    import cv2

    rv = np.asarray(rvecs, dtype=np.float64).reshape(-1, 3)
    out = np.full((len(rv), 2), np.nan)
    for i, r in enumerate(rv):
        if not np.isfinite(r).all():
            continue
        n = cv2.Rodrigues(r.reshape(3, 1))[0][:, 2]
        if n[2] < 0:
            n = -n
        out[i] = np.degrees([math.atan2(n[0], n[2]), math.atan2(n[1], n[2])])
    return out


def _zone_of(q: NDArray, image_size: tuple[int, int]) -> NDArray:
    w, h = image_size
    zx = np.clip((q[:, 0] / w * 3).astype(int), 0, 2)
    zy = np.clip((q[:, 1] / h * 3).astype(int), 0, 2)
    return zy * 3 + zx


def coverage_advice(view_corners: list[NDArray], tilts_deg: NDArray, image_size: tuple[int, int], *,
                    grid: dict[str, Any] | None = None, level_px: float = 1.0) -> dict[str, Any]:
    """Where in the image, and at what tilt, the next views should go.

    The image is cut into thirds (nine zones: top-left ... bottom-right).  A
    zone needs views when fewer than 3 used views put corners in it, or when
    the projection uncertainty somewhere in it is above `level_px`.  Tilt is
    short when fewer than 3 views are turned by :data:`TILT_DEG` or more about
    an axis: boards at one angle leave focal length and distance confounded.

    Parameters
    ----------
    view_corners : list of (N, 2) float ndarray
        The corners of each used view, (x, y) pixels (NaN rows are ignored).
    tilts_deg : (V, 2) float ndarray
        :func:`view_tilts_deg` of the same views.
    image_size : (int, int)
    grid : dict, optional
        ``x_px``, ``y_px``, ``sigma_px`` of the uncertainty grid.
    level_px : float

    Returns
    -------
    dict
        ``zones``: name -> {``views``, ``max_sigma_px``}; ``zones_needing_views``
        (worst first); ``n_tilted_vertical_axis``, ``n_tilted_horizontal_axis``;
        ``advice``: list of sentences.

    Examples
    --------
    >>> frontal = [np.array([[50.0 + 20 * i, 50.0 + 20 * j] for i in range(5) for j in range(4)])] * 6
    >>> a = coverage_advice(frontal, np.zeros((6, 2)), (640, 480))
    >>> a["zones_needing_views"][:3], a["advice"][1][:40]
    (['top', 'top-right', 'left'], 'Tilt the board: 0 of 6 views are turned ')
    """
    n_views = len(view_corners)
    views_in = np.zeros(9, dtype=int)
    for q in view_corners:
        q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
        q = q[np.isfinite(q).all(axis=1)]
        if len(q):
            views_in[np.unique(_zone_of(q, image_size))] += 1
    max_sigma = np.full(9, np.nan)
    if grid is not None:
        xs, ys = np.asarray(grid["x_px"], float), np.asarray(grid["y_px"], float)
        sig = np.asarray(grid["sigma_px"], dtype=np.float64)
        gx, gy = np.meshgrid(xs, ys)
        zone = _zone_of(np.stack([gx.ravel(), gy.ravel()], axis=1), image_size)
        flat = np.where(np.isfinite(sig.ravel()), sig.ravel(), np.inf)
        for z in range(9):
            if np.any(zone == z):
                max_sigma[z] = float(flat[zone == z].max())
    names = [n for row in _ZONES for n in row]
    need = [z for z in range(9)
            if views_in[z] < 3 or (not np.isnan(max_sigma[z]) and not max_sigma[z] <= level_px)]
    need.sort(key=lambda z: (-(max_sigma[z] if not np.isnan(max_sigma[z]) else 0.0), views_in[z], z))
    tilts = np.asarray(tilts_deg, dtype=np.float64).reshape(-1, 2)
    n_vert = int(np.count_nonzero(np.abs(tilts[:, 0]) >= TILT_DEG))
    n_horz = int(np.count_nonzero(np.abs(tilts[:, 1]) >= TILT_DEG))
    advice = []
    if need:
        where = ", ".join(f"{names[z]} ({views_in[z]} of {n_views} views"
                          + (f", uncertainty up to {max_sigma[z]:.3g} px" if np.isfinite(max_sigma[z]) else "")
                          + ")" for z in need)
        advice.append(f"Put the board in the {where}, filling the zone to the image edge.")
    else:
        advice.append(f"Every ninth of the image holds corners of 3 or more of the {n_views} views.")
    short = [(label, n) for label, n in (("vertical", n_vert), ("horizontal", n_horz)) if n < 3]
    if short:
        advice.append("Tilt the board: " + "; ".join(
            f"{n} of {n_views} views are turned by {TILT_DEG:g} degrees or more about the camera's {label} axis"
            for label, n in short) + "; take some at 30-45 degrees, both ways, near the image edges as well as "
                                     "the centre.")
    else:
        advice.append(f"Tilt is varied: {n_vert} views turned by {TILT_DEG:g} degrees or more about the vertical "
                      f"axis, {n_horz} about the horizontal one.")
    return {"zones": {names[z]: {"views": int(views_in[z]),
                                 "max_sigma_px": None if np.isnan(max_sigma[z]) else float(max_sigma[z])}
                      for z in range(9)},
            "zones_needing_views": [names[z] for z in need],
            "n_tilted_vertical_axis": n_vert, "n_tilted_horizontal_axis": n_horz, "advice": advice}


def _worst_place(grid: dict[str, Any], image_size: tuple[int, int] | None = None) -> tuple[str, float, float, float]:
    """Where on the grid the uncertainty is largest: (zone name, sigma px, x px, y px)."""
    sig = np.asarray(grid["sigma_px"], dtype=np.float64)
    flat = np.where(np.isfinite(sig), sig, np.inf)
    iy, ix = np.unravel_index(int(np.argmax(flat)), flat.shape)
    x, y = float(np.asarray(grid["x_px"])[ix]), float(np.asarray(grid["y_px"])[iy])
    w = image_size[0] if image_size else float(np.asarray(grid["x_px"])[-1]) + 1
    h = image_size[1] if image_size else float(np.asarray(grid["y_px"])[-1]) + 1
    zone = _ZONES[min(2, int(y / h * 3))][min(2, int(x / w * 3))]
    return zone, float(sig[iy, ix]), x, y


def _px(v: float) -> str:
    """A pixel value for the verdict's text: 3 significant digits, trailing zeros kept (1.00, 0.0952, 26.6)."""
    return f"{v:#.3g}".rstrip(".")


def assess(*, n_views_used: int, grid: dict[str, Any] | None, level_px: float,
           structure: dict[str, Any] | None = None, region_fraction: float | None = None) -> Usability:
    """The verdict: usable over the whole image, only in a central region, or not usable.

    Parameters
    ----------
    n_views_used : int
        Views the calibration used.
    grid : dict or None
        ``x_px`` (gx,), ``y_px`` (gy,), ``sigma_px`` (gy, gx): the
        worst-direction 1-sigma projection uncertainty over the image, pixels.
    level_px : float
        The uncertainty level, pixels.
    structure : dict, optional
        :func:`residual_structure` of the calibration's residuals.
    region_fraction : float, optional
        Share of the image area at or below the level (for the text).

    Returns
    -------
    Usability

    Examples
    --------
    >>> g = {"x_px": [0, 320, 639], "y_px": [0, 240, 479], "sigma_px": [[3, .4, 3], [.4, .1, .4], [3, .4, 3]]}
    >>> u = assess(n_views_used=15, grid=g, level_px=1.0, region_fraction=0.8)
    >>> u.level, u.text[:58]
    ('central region', 'Usable only in a central region (80% of the image): there ')
    >>> assess(n_views_used=5, grid=g, level_px=1.0).level
    'not usable'
    """
    checks: list[dict[str, Any]] = []
    cautions: list[str] = []
    checks.append({"name": "views used", "value": int(n_views_used), "threshold": MIN_VIEWS, "unit": "views",
                   "passed": n_views_used >= MIN_VIEWS,
                   "text": f"{n_views_used} views used; at least {MIN_VIEWS} needed"})
    if MIN_VIEWS <= n_views_used < FEW_VIEWS:
        cautions.append(f"only {n_views_used} views: OpenCV's tutorial asks for {FEW_VIEWS} or more, from "
                        f"different places and angles")
    sig = None if grid is None else np.asarray(grid["sigma_px"], dtype=np.float64)
    have_grid = sig is not None and bool(np.isfinite(sig).any())
    centre = math.nan
    worst = math.nan
    if have_grid and sig is not None:
        gy, gx = sig.shape
        centre = float(sig[(gy - 1) // 2, (gx - 1) // 2])
        worst = float(np.nanmax(np.where(np.isfinite(sig), sig, np.inf)))
    checks.append({"name": "uncertainty at the centre", "value": centre if have_grid else None,
                   "threshold": level_px, "unit": "px", "passed": (centre <= level_px) if have_grid else None,
                   "text": f"worst-direction 1-sigma projection uncertainty at the image centre, at most "
                           f"{level_px:g} px"})
    checks.append({"name": "uncertainty over the image", "value": worst if have_grid else None,
                   "threshold": level_px, "unit": "px", "passed": (worst <= level_px) if have_grid else None,
                   "text": f"the largest uncertainty on the {sig.shape[1]}x{sig.shape[0]} grid (corners "
                           f"included), at most {level_px:g} px" if have_grid and sig is not None else
                           "no uncertainty grid in run.json"})
    structured = False
    systematic = math.nan
    ratio = math.nan
    if structure is not None and math.isfinite(structure.get("ratio", math.nan)):
        ratio = float(structure["ratio"])
        systematic = float(structure["systematic_px"])
        structured = ratio > STRUCTURE_RATIO and systematic >= STRUCTURE_MIN_PX
        checks.insert(2, {"name": "residual structure", "value": ratio, "threshold": STRUCTURE_RATIO, "unit": "",
                       "passed": not (structured and systematic > level_px),
                       "text": f"mean residual per image cell over what noise gives (1 = noise only; above "
                               f"{STRUCTURE_RATIO:g} with a systematic part of {STRUCTURE_MIN_PX:g} px or more = "
                               f"structure, failed when that part exceeds {level_px:g} px); systematic part {systematic:.3g} px, noise "
                               f"{structure['noise_px']:.3g} px per axis, {structure['n_cells']} cells"})
        if structured and systematic <= level_px:
            cautions.append(f"the residuals have structure ({ratio:.3g} times what noise gives, a systematic "
                            f"{systematic:.3g} px): the lens model may be too simple; try more distortion "
                            f"coefficients, or mrcal's splined model")

    rule = f"threshold {level_px:g} px of 1-sigma projection uncertainty (worst direction, far-away point)"
    if n_views_used < MIN_VIEWS:
        level, text = "not usable", (f"Not usable: too few views ({n_views_used} used, {MIN_VIEWS} needed); "
                                     f"take more views of the board, at different places and tilts.")
    elif not have_grid:
        level, text = "unknown", ("Usability unknown: the calibration gives no projection uncertainty; "
                                  "check the residuals and the coverage below.")
    elif not centre <= level_px:
        level, text = "not usable", (f"Not usable: the projection uncertainty is {_px(centre)} px even at the image "
                                     f"centre ({rule}); the views do not constrain the lens.")
    elif structured and systematic > level_px:
        level, text = "not usable", (f"Not usable as fitted: the residuals have structure of {_px(systematic)} px "
                                     f"({ratio:.3g} times what noise gives, threshold "
                                     f"{STRUCTURE_RATIO:g}), so the lens model is too simple for this lens; "
                                     f"try more distortion coefficients, or mrcal's splined model.")
    elif worst <= level_px:
        level, text = "whole image", (f"Usable over the whole image: the projection uncertainty is at most "
                                      f"{_px(worst)} px everywhere (centre {_px(centre)} px; {rule}).")
    else:
        zone, at, x, y = _worst_place(grid) if grid is not None else ("", math.nan, math.nan, math.nan)
        where = f"the {zone} corner" if zone in ("top-left", "top-right", "bottom-left", "bottom-right") else \
            ("the centre" if zone == "centre" else f"the {zone} edge")
        share = f" ({100 * region_fraction:.0f}% of the image)" if region_fraction is not None else ""
        level, text = "central region", (f"Usable only in a central region{share}: there the projection "
                                         f"uncertainty is at most {level_px:g} px (centre {_px(centre)} px), but "
                                         f"it reaches {_px(at)} px towards {where} (at x = {x:.0f}, y = {y:.0f} "
                                         f"px; {rule}).")
    return Usability(level, text, checks, cautions)


def usability_block(*, corners: NDArray, residuals_px: NDArray, corner_status: NDArray, used: NDArray,
                    rvecs: NDArray, calibration: dict[str, Any], image_size: tuple[int, int]) -> dict[str, Any]:
    """The report's first section, from one calibration's arrays and its run.json ``calibration`` block.

    Parameters
    ----------
    corners : (V, N, 2) float ndarray
        Observed (x, y) pixels of every view with a board, NaN where missing.
    residuals_px : (V, N, 2) float ndarray
    corner_status : (V, N) str ndarray
        "inlier", "outlier", "missing".
    used : (V,) bool ndarray
    rvecs : (V, 3) float ndarray
    calibration : dict
        run.json's ``calibration`` block (``projection_uncertainty_grid``,
        ``valid_region``, ``param_names``, ``intrinsics``, ``param_std``).
    image_size : (int, int)

    Returns
    -------
    dict
        ``level``, ``text``, ``checks``, ``cautions`` (:class:`Usability`),
        ``level_px``, ``region_fraction``, ``structure``, ``coverage``
        (:func:`coverage_advice`), ``parameters`` (name, value, std).
    """
    from calib.calibrate.valid_region import VALID_REGION_LEVEL_PX

    used = np.asarray(used, dtype=bool)
    inlier = (np.asarray(corner_status) == "inlier") & used[:, None]
    structure = residual_structure(np.asarray(corners)[inlier], np.asarray(residuals_px)[inlier], image_size)
    grid = calibration.get("projection_uncertainty_grid")
    if grid is not None:
        grid = {k: np.asarray(v, dtype=np.float64) for k, v in grid.items()}
    region = calibration.get("valid_region") or {}
    level_px = float(region.get("level_px") or VALID_REGION_LEVEL_PX)
    fraction = region.get("fraction")
    verdict = assess(n_views_used=int(used.sum()), grid=grid, level_px=level_px, structure=structure,
                     region_fraction=fraction)
    corners_used = [np.asarray(corners)[i] for i in np.flatnonzero(used)]
    coverage = coverage_advice(corners_used, view_tilts_deg(np.asarray(rvecs)[used]), image_size, grid=grid,
                               level_px=level_px)
    names = calibration.get("param_names") or []
    values = calibration.get("intrinsics") or []
    std = calibration.get("param_std") or [None] * len(values)
    params = [{"name": n, "value": v, "std": s} for n, v, s in zip(names, values, std)]
    return {**verdict.to_dict(), "level_px": level_px, "region_fraction": fraction, "structure": structure,
            "coverage": coverage, "parameters": params}
