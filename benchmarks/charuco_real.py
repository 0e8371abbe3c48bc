"""Leave-one-view-out hold-out error on real ChArUco photos: calib's corners vs OpenCV's.

For a folder of ChArUco photos and its board.yaml, both detectors run on every
image: OpenCV's ``cv2.aruco.CharucoDetector`` (``detectBoard``'s corners) and
calib (the same coarse corners refined with the markers masked out, and, for
comparison, in their marker-free disc alone).  Over the
views both found, each view in turn is held out: the camera is calibrated
from the others with the config's ``calibration`` settings (the same solve for
both detectors) and the held-out view's pose fitted to its own corners with
those intrinsics; its RMS reprojection error is the hold-out error
(:func:`calib.report.metrics.holdout_view`).  Printed: mean and median over
the views, per detector, and calib's ratio to OpenCV's (the target is <= 0.8),
and the structure of the hold-out residuals (:func:`residual_structure`): each
corner set's own error, what is left once the board-fixed part and a smooth
field per view are out, and how much of it the other corner sets share
(:func:`print_own_error`), and, as pointers that are not calib's solve, the
hold-out with the board's points fitted (:func:`holdout_board_fit`) and with
its columns and rows fitted (:func:`holdout_row_column_board`).

    uv run python benchmarks/charuco_real.py \\
        --images ../shared/data/photonvision-lifecam1280-charuco8x8/images \\
        --config configs/charuco-8x8-photonvision.yaml

The hold-out with ``calibration.board_geometry`` nominal and columns_rows,
both corner sets and the paired sign test between them, is printed too: the
cross-validation that chooses the board geometry (:func:`board_geometry_table`).

``--models all`` (or names of :func:`lens_models`) also runs the same hold-out
for each lens model and backend, both corner sets, and prints one markdown
table row per model: the cross-validation that chooses the model
(:func:`model_table`).

A missing folder or config is reported and the script exits 0 (nothing to measure).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

DEFAULT_IMAGES = Path(__file__).resolve().parents[2] / "shared/data/photonvision-lifecam1280-charuco8x8/images"
DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "configs/charuco-8x8-photonvision.yaml"


def detect_all(paths, board):
    """{method: ((V, N, 2) points by id, (V, N) sigma)} for opencv and calib, over every path."""
    import cv2

    from calib.charuco import detect_charuco

    n = board.n_points
    out = {"opencv": ([], []), "calib": ([], []), "calib-disc": ([], [])}
    for p in paths:
        image = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        for key, method, support in (("opencv", "opencv", "mask"), ("calib", "subpixel-edge", "mask"),
                                     ("calib-disc", "subpixel-edge", "disc")):
            det = detect_charuco(image, board, method=method, support=support)
            pts = np.full((n, 2), np.nan)
            sig = np.full(n, np.nan)
            if det.found:
                pts[det.ids] = det.corners
                sig[det.ids] = det.sigma_px
            out[key][0].append(pts)
            out[key][1].append(sig)
    return {k: (np.array(v[0]), np.array(v[1])) for k, v in out.items()}


def holdout_errors(points, sigma, board, image_size, config, *, residuals: bool = False):
    """(V,) hold-out RMS of each view, pixels; with `residuals`, also the (V, N, 2) hold-out residuals.

    With mrcal's board warp (``config.board_warp``) the held-out view's pose
    is fitted to the board the training solve estimated (:func:`holdout_warped`);
    otherwise this is :func:`calib.report.metrics.holdout_view` for each view.
    """
    from calib.report.metrics import holdout_view

    if config.backend == "mrcal" and config.board_warp:
        folds = [holdout_warped(points, sigma, board, image_size, i, config) for i in range(len(points))]
        rms = np.array([f[0] for f in folds])
        return (rms, np.array([f[1] for f in folds])) if residuals else rms
    folds = [holdout_view(points, board, image_size, i, config=config, sigma_px=sigma) for i in range(len(points))]
    rms = np.array([f.rms_px for f in folds])
    return (rms, np.array([f.residuals_px for f in folds])) if residuals else rms


def holdout_warped(points, sigma, board, image_size, i_view, config):
    """(RMS px, (N, 2) residuals px) of view `i_view` held out, on the board warp of the other views' solve.

    mrcal's ``calobject_warp`` is a property of the board, estimated with the
    camera from the training views; the held-out view's pose is fitted
    (6 parameters, the lens fixed) to the board points with that warp
    (``mrcal.ref_calibration_object``), so the warp is judged on a view it
    did not see.  A failed fold gives NaN.
    """
    import mrcal

    from calib.calibrate import calibrate
    from calib.errors import CalibrationError
    from calib.observations import Observations
    from calib.report.metrics import rms_px

    nan = (float("nan"), np.full((board.n_points, 2), np.nan))
    keep = np.isfinite(points).all(-1).any(-1)
    keep[i_view] = False
    try:
        obs = Observations.from_arrays(board, points[keep], sigma_px=None if sigma is None else sigma[keep],
                                       image_size=image_size)
        result = calibrate(obs, config=config, uncertainty=False)
    except (CalibrationError, ValueError, RuntimeError, np.linalg.LinAlgError):
        return nan
    obj = board.object_points
    if result.board_warp is not None:
        cols, rows = board.pattern
        obj = mrcal.ref_calibration_object(cols, rows, board.square_size,
                                           calobject_warp=result.board_warp).reshape(-1, 3)
    q = points[i_view]
    pose = result.lens.fit_pose(obj, q)
    if pose is None:
        return nan
    r = q - result.lens.project_board(obj, *pose)
    return rms_px(r), r


def _board_jacobians(points, board):
    """(V, N, 2, 2) d(image)/d(board) of each view's board-to-image homography at every corner, px per unit.

    From ``cv2.findHomography`` on the view's located corners (NaN for a view
    with fewer than 6): it maps a residual between the board's plane and the
    image, to first order.
    """
    import cv2

    obj = board.object_points[:, :2]
    n_views, n = points.shape[:2]
    out = np.full((n_views, n, 2, 2), np.nan)
    xh = np.c_[obj, np.ones(n)]
    for v in range(n_views):
        m = np.isfinite(points[v]).all(-1)
        if m.sum() < 6:
            continue
        H, _ = cv2.findHomography(obj[m], points[v][m])
        w = xh @ H[2]
        xy = (xh @ H[:2].T) / w[:, None]
        out[v] = (H[None, :2, :2] - xy[:, :, None] * H[None, None, 2, :2]) / w[:, None, None]
    return out


def residual_structure(points, residuals, board, image_size) -> dict:
    """Where the hold-out residuals come from: image radius, the board, each view.

    Parameters
    ----------
    points : (V, N, 2) array_like
        The corners, (x, y) pixels, NaN where missing.
    residuals : (V, N, 2) array_like
        Their hold-out residuals, pixels (NaN where missing).
    board : Board
    image_size : (int, int)
        (width, height), pixels.

    Returns
    -------
    dict
        ``rms`` -- residual RMS per corner (px); ``bands`` -- that RMS in
        three bands of the distance to the image centre, as a fraction of the
        half diagonal: < 0.4, 0.4-0.6, >= 0.6; ``board`` -- the RMS left after
        subtracting from each view the board-fixed part, the mean residual of
        each id over the *other* views taken into the board's plane (through
        each view's homography) and back: what a board off its nominal
        geometry, the same in every view, leaves; ``field`` -- the RMS left
        after also subtracting, per view, a quadratic field in image
        coordinates (12 parameters a view, least squares) and ``field_chance``
        what that fit would leave of residuals without structure
        (``board * sqrt(1 - 12 V / (2 n))``).  A smooth field that differs from
        view to view is neither the lens (one model for every view) nor the
        board's fixed shape.
    """
    pts = np.asarray(points, dtype=np.float64)
    res = np.asarray(residuals, dtype=np.float64)
    ok = np.isfinite(res).all(-1) & np.isfinite(pts).all(-1)
    n = int(ok.sum())
    centre = (np.asarray(image_size, dtype=np.float64) - 1.0) / 2.0
    radius = np.linalg.norm(pts - centre, axis=-1) / np.linalg.norm(centre)
    sq = np.where(ok, np.sum(np.nan_to_num(res) ** 2, -1), 0.0)
    bands = []
    for lo, hi in ((0.0, 0.4), (0.4, 0.6), (0.6, np.inf)):
        b = ok & (radius >= lo) & (radius < hi)
        bands.append(float(np.sqrt(sq[b].mean())) if b.any() else float("nan"))
    corrected = without_board_part(pts, res, board)
    board_rms = float(np.sqrt(np.nansum(corrected**2) / n))
    field = view_fields(pts, corrected, image_size)
    left = float(np.nansum((corrected - np.nan_to_num(field)) ** 2))
    n_fit = 12 * int(np.isfinite(field).all(-1).any(-1).sum())
    return dict(rms=float(np.sqrt(sq.sum() / n)), bands=bands, board=board_rms, field=float(np.sqrt(left / n)),
                field_chance=board_rms * float(np.sqrt(max(1.0 - n_fit / (2.0 * n), 0.0))))


def without_board_part(points, residuals, board):
    """(V, N, 2) hold-out residuals less their board-fixed part, pixels (NaN where missing).

    The board-fixed part of view v at each id is the mean residual of that id
    over the *other* views, taken into the board's plane through each view's
    homography and back (:func:`_board_jacobians`): what a board off its
    nominal geometry, the same in every view, leaves.
    """
    pts = np.asarray(points, dtype=np.float64)
    res = np.asarray(residuals, dtype=np.float64)
    ok = np.isfinite(res).all(-1) & np.isfinite(pts).all(-1)
    jac = _board_jacobians(np.where(ok[..., None], pts, np.nan), board)
    in_board = np.einsum("vnij,vnj->vni", np.linalg.inv(np.nan_to_num(jac) + np.isnan(jac) * np.eye(2)),
                         np.nan_to_num(res))
    in_board[~ok] = np.nan
    total = np.nansum(in_board, axis=0)
    count = ok.sum(axis=0)
    corrected = np.full_like(res, np.nan)
    for v in range(len(res)):
        others = np.maximum(count - ok[v], 1)
        mean_others = (total - np.where(ok[v][:, None], in_board[v], 0.0)) / others[:, None]
        corrected[v] = res[v] - np.einsum("nij,nj->ni", np.nan_to_num(jac[v]), mean_others)
    corrected[~ok] = np.nan
    return corrected


def own_errors(points, residuals, board, image_size):
    """(V, N, 2) each corner's hold-out residual less the board-fixed part and a per-view field, pixels.

    :func:`without_board_part`, then less each view's quadratic field
    (:func:`view_fields`): the residual that neither the board's geometry nor
    a smooth field of the view explains.  Its RMS is
    :func:`residual_structure`'s ``field``.
    """
    corrected = without_board_part(points, residuals, board)
    return corrected - view_fields(points, corrected, image_size)


def shared_own_error(errors: dict) -> dict:
    """How much of each corner set's own error (:func:`own_errors`) the other corner sets share.

    Parameters
    ----------
    errors : {name: (V, N, 2) ndarray}
        Own errors of corner sets of the same views, pixels.

    Returns
    -------
    dict
        ``names``; ``n`` -- corners present in every set; ``cov`` -- (K, K)
        covariance of the sets' own errors per coordinate (x and y pooled,
        px^2); ``alone`` -- (K,) for each set the RMS per coordinate of the
        part it does not share with the set it shares most with,
        ``sqrt(max(var - max_k cov, 0))``, px.  An error that every detector
        has, with supports as different as a marker-free disc and half a
        square, is in the image, not in a detector; a detector's error
        beyond it is its own.
    """
    names = list(errors)
    arrays = [np.asarray(errors[k], dtype=np.float64) for k in names]
    m = np.logical_and.reduce([np.isfinite(a).all(-1) for a in arrays])
    x = np.array([a[m].ravel() for a in arrays])
    cov = x @ x.T / x.shape[1]  # each view's own errors have mean 0 (its field's constant term)
    alone = []
    for k in range(len(names)):
        others = np.delete(cov[k], k)
        alone.append(float(np.sqrt(max(cov[k, k] - others.max(), 0.0))) if len(others) else float("nan"))
    return dict(names=names, n=int(m.sum()), cov=cov, alone=np.array(alone))


def board_offsets(points, residuals, board, image_size, *, per_view_field: bool = True):
    """(N, 2) mean offset of each board point from its nominal place, board units, from the hold-out residuals.

    Each view's residuals less its quadratic field (:func:`view_fields`;
    not with `per_view_field` False), taken into the board's plane through
    the view's homography (:func:`_board_jacobians`) and averaged over the
    views: a board whose points are off their nominal places, the same in
    every view.
    """
    pts = np.asarray(points, dtype=np.float64)
    res = np.asarray(residuals, dtype=np.float64)
    e = res - view_fields(pts, res, image_size) if per_view_field else res
    ok = np.isfinite(e).all(-1)
    jac = _board_jacobians(np.where(ok[..., None], pts, np.nan), board)
    in_board = np.einsum("vnij,vnj->vni", np.linalg.inv(np.nan_to_num(jac) + np.isnan(jac) * np.eye(2)),
                         np.nan_to_num(e))
    in_board[~ok] = np.nan
    return np.nanmean(in_board, axis=0)


def row_column_share(offsets, pattern) -> tuple[float, float]:
    """(RMS of `offsets`, RMS left after each column's mean x and each row's mean y), board units.

    A board drawn on a screen at a scale that is not a whole number of
    screen pixels a square has squares of alternating whole-pixel widths:
    the points of one column share an x offset and those of one row a y
    offset.  `offsets` is (N, 2) in :class:`calib.observations.Board` order,
    `pattern` (columns, rows) of points.
    """
    cols, rows = pattern
    g = np.asarray(offsets, dtype=np.float64).reshape(rows, cols, 2)
    left = np.stack([g[..., 0] - g[..., 0].mean(axis=0, keepdims=True),
                     g[..., 1] - g[..., 1].mean(axis=1, keepdims=True)], axis=-1)
    return float(np.sqrt(np.mean(np.sum(g**2, -1)))), float(np.sqrt(np.mean(np.sum(left**2, -1))))


def view_fields(points, residuals, image_size):
    """(V, N, 2) least-squares quadratic field of each view's residuals in image coordinates, pixels.

    The 6 monomials ``1, x, y, x^2, y^2, xy`` of the position relative to the
    image centre in half diagonals, per coordinate; NaN where a residual is
    missing and for views with fewer than 12 corners.
    """
    pts = np.asarray(points, dtype=np.float64)
    res = np.asarray(residuals, dtype=np.float64)
    centre = (np.asarray(image_size, dtype=np.float64) - 1.0) / 2.0
    ok = np.isfinite(res).all(-1) & np.isfinite(pts).all(-1)
    out = np.full(res.shape, np.nan)
    for v in range(len(res)):
        m = ok[v]
        if m.sum() < 12:
            continue
        q = (pts[v][m] - centre) / np.linalg.norm(centre)
        design = np.c_[np.ones(len(q)), q, q**2, q[:, :1] * q[:, 1:]]
        coef, *_ = np.linalg.lstsq(design, res[v][m], rcond=None)
        out[v][m] = design @ coef
    return out


def print_common_field(points_a, res_a, points_b, res_b, image_size) -> None:
    """Whether two detectors' hold-out residuals share one smooth field per view (then it is in the images)."""
    a, b = view_fields(points_a, res_a, image_size), view_fields(points_b, res_b, image_size)
    ok = np.isfinite(a).all(-1) & np.isfinite(b).all(-1)

    def rms(x):
        return float(np.sqrt(np.mean(np.sum(x[ok] ** 2, -1))))

    print(f"    the quadratic field per view (view_fields): RMS OpenCV {rms(a):.4f} px, calib {rms(b):.4f} px, "
          f"of their difference {rms(a - b):.4f} px, correlation {np.corrcoef(a[ok].ravel(), b[ok].ravel())[0, 1]:.3f}")


def print_structure(label: str, s: dict) -> None:
    """One line of :func:`residual_structure`'s numbers."""
    print(f"    {label}: per corner {s['rms']:.4f} px; by distance from the centre (< 0.4, 0.4-0.6, >= 0.6 of the half "
          f"diagonal) {s['bands'][0]:.4f} / {s['bands'][1]:.4f} / {s['bands'][2]:.4f} px; without the board-fixed part "
          f"{s['board']:.4f} px; without also a quadratic field per view {s['field']:.4f} px "
          f"(a fit to structureless residuals would leave {s['field_chance']:.4f} px)")


def per_corner_report(res_opencv, res_calib, points_opencv, points_calib, sigma_calib) -> None:
    """Print where calib's hold-out residuals exceed OpenCV's, and whether calib's own sigma marks those corners.

    `res_*` are (V, N, 2) hold-out residuals (pixels) of the same solve; the
    floor line is the hold-out RMS that perfect corners would leave if calib's
    corners erred by their own median sigma, independent of the rest.
    """
    eo = np.linalg.norm(res_opencv, axis=-1)
    ec = np.linalg.norm(res_calib, axis=-1)
    both = np.isfinite(eo) & np.isfinite(ec)
    eo, ec, sig = eo[both], ec[both], sigma_calib[both]
    rms_o, rms_c = np.sqrt(np.mean(eo**2)), np.sqrt(np.mean(ec**2))
    offset = np.linalg.norm(points_calib - points_opencv, axis=-1)[both]
    print(f"  per corner ({int(both.sum())} corners, unweighted solve): hold-out |r| RMS OpenCV {rms_o:.4f} px, "
          f"calib {rms_c:.4f} px; calib's larger at {np.mean(ec > eo):.0%} of the corners; "
          f"|calib - OpenCV| corner RMS {np.sqrt(np.mean(offset**2)):.4f} px")
    excess = ec**2 - eo**2
    order = np.argsort(-excess)
    for k in (10, 50):
        kept = np.ones(len(ec), bool)
        kept[order[:k]] = False
        print(f"    without the {k} corners where calib's excess is largest (an oracle, not a rule): "
              f"calib {np.sqrt(np.mean(ec[kept]**2)):.4f} px, OpenCV {np.sqrt(np.mean(eo[kept]**2)):.4f} px")
    high = sig > np.nanpercentile(sig, 95)
    print(f"    the 5 % of corners with calib's largest sigma (> {np.nanpercentile(sig, 95):.4f} px): "
          f"hold-out |r| RMS calib {np.sqrt(np.mean(ec[high]**2)):.4f} px, OpenCV {np.sqrt(np.mean(eo[high]**2)):.4f} px")
    s = float(np.nanmedian(sig))
    floor = np.sqrt(max(rms_c**2 - 2 * s**2, 0.0))
    print(f"    calib's median sigma {s:.4f} px per coordinate: perfect corners would leave >= {floor:.4f} px, "
          f"{floor / rms_o:.3f}x OpenCV's (the floor of this solve on this board)")


def print_own_error(sets: dict, dets, residuals, both, board, image_size, config, rows) -> None:
    """Print each corner set's error left once the board and each view's field are out, and who shares it.

    `sets` maps a label to (key of `dets`, key of `residuals` and `rows`),
    unweighted solves.  Printed: :func:`own_errors` per coordinate for each
    set, their covariances (:func:`shared_own_error`), the hold-out with
    calib's corners less their whole own error (an oracle: what corners
    without any error of their own beyond the board and a smooth field per
    view would give), and the board's offsets from its nominal geometry
    (:func:`board_offsets`, :func:`row_column_share`).
    """
    errors = {label: own_errors(dets[d][0][both], residuals[r], board, image_size) for label, (d, r) in sets.items()}
    s = shared_own_error(errors)
    sd = np.sqrt(np.diag(s["cov"]))
    print(f"  own error, the hold-out residual less the board-fixed part and a quadratic field per view "
          f"({s['n']} corners, per coordinate): " + ", ".join(f"{k} {v:.4f} px" for k, v in zip(s["names"], sd)))
    names = s["names"]
    for i, a in enumerate(names):
        for j in range(i + 1, len(names)):
            c = s["cov"][i, j]
            print(f"    {a} and {names[j]}: covariance {c:.5f} px^2 (correlation {c / (sd[i] * sd[j]):.3f})")
    print("    not shared with the set that shares most (sqrt(max(var - max cov, 0))): "
          + ", ".join(f"{k} {v:.4f} px" for k, v in zip(names, s["alone"])))
    d, r = sets["calib"]
    pts = dets[d][0][both] - np.nan_to_num(errors["calib"])
    oracle = holdout_errors(pts, None, board, image_size, config)
    ref = np.nanmean(rows[sets["OpenCV"][1]])
    print(f"    hold-out with calib's corners less their whole own error (an oracle): "
          f"mean {np.nanmean(oracle):.4f} px, "
          f"{np.nanmean(oracle) / ref:.3f}x OpenCV's {ref:.4f} px; as measured {np.nanmean(rows[r]):.4f} px")
    for label, (d, r) in sets.items():
        off = board_offsets(dets[d][0][both], residuals[r], board, image_size)
        total, left = row_column_share(off, board.pattern)
        print(f"    board offsets from the nominal geometry seen by {label}: RMS {total:.4f} (board units), "
              f"{left:.4f} left after each column's mean x and each row's mean y")


def lens_models(config, image_size, fx_px: float) -> dict:
    """{name: CalibrationConfig} of the lens models the hold-out compares, on the config's other settings.

    OpenCV's pinhole with 4, 5, 8 (rational), 12 (thin prism) and 14 (tilted
    sensor) coefficients; mrcal's ``LENSMODEL_OPENCV5/8/12`` without and
    ``OPENCV8`` with the board warp (``calobject_warp``); mrcal's splined
    stereographic model (order 3) on 8 x 5 and 12 x 7 knots, its field of view
    1.1x the horizontal one of a pinhole of focal `fx_px` (pixels), rounded up
    to whole degrees.
    """
    import dataclasses
    import math

    fov = math.ceil(1.1 * 2.0 * math.degrees(math.atan(image_size[0] / (2.0 * fx_px))))
    c = config

    def with_(**kw):
        return dataclasses.replace(c, **kw)

    models = {f"opencv {n}": with_(backend="opencv", model="pinhole", coefficients=n) for n in (4, 5, 8, 12, 14)}
    models.update({f"mrcal OPENCV{n}": with_(backend="mrcal", model="pinhole", coefficients=n, board_warp=False)
                   for n in (5, 8, 12)})
    models["mrcal OPENCV8 + board warp"] = with_(backend="mrcal", model="pinhole", coefficients=8, board_warp=True)
    for nx, ny in ((8, 5), (12, 7)):
        models[f"mrcal SPLINED {nx}x{ny}"] = with_(
            backend="mrcal", coefficients=None, board_warp=False,
            model=f"LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx={nx}_Ny={ny}_fov_x_deg={fov}")
    return models


def model_table(names, dets, both, board, image_size, config) -> list[str]:
    """Markdown rows: the hold-out of every model in `names` (:func:`lens_models`), both corner sets.

    Each row: mean hold-out over the views with OpenCV's and calib's (weighted)
    corners, calib's ratio, the paired sign test of each corner set against
    the config's own model (:func:`calib.report.significance.paired_sign_test`:
    views where this model is lower / higher, p), and
    :func:`residual_structure`'s outer band, board-fixed and per-view-field
    figures for calib / OpenCV.  The model to use is the one whose hold-out is
    lowest; another model replaces the config's only where the sign test
    says it is lower (p < 0.05).
    """
    from calib.report.significance import paired_sign_test

    fx = _config_focal(dets, both, board, image_size, config)
    models = lens_models(config, image_size, fx)
    unknown = [n for n in names if n not in models]
    if unknown:
        raise SystemExit(f"--models: unknown {', '.join(unknown)}; known: {', '.join(models)}")
    runs: dict = {}
    done: dict = {}  # repr(config) -> its run, so the config's own model is not solved twice
    for name in [None, *names]:
        conf = config if name is None else models[name]
        if repr(conf) not in done:
            out = {}
            for key in ("opencv", "calib"):
                pts, sig = dets[key]
                err, res = holdout_errors(pts[both], sig[both] if key == "calib" else None, board, image_size,
                                          conf, residuals=True)
                out[key] = (err, residual_structure(pts[both], res, board, image_size))
            done[repr(conf)] = out
        runs[name] = done[repr(conf)]
    rows = ["| model | hold-out OpenCV px | calib px | calib / OpenCV | vs the config's model: OpenCV corners "
            "(lower / higher, p) | calib corners | outer band (>= 0.6) calib / OpenCV px | without the board-fixed part "
            "| without also a per-view quadratic field |", "|" + "---|" * 9]
    for name in names:
        r = runs[name]
        o, c = r["opencv"], r["calib"]
        tests = []
        for key in ("opencv", "calib"):
            t = paired_sign_test(r[key][0], runs[None][key][0])
            tests.append(f"{t['a_lower']} / {t['b_lower']}, {t['p']:.2f}")
        rows.append(f"| {name} | {np.nanmean(o[0]):.4f} | {np.nanmean(c[0]):.4f} | "
                    f"{np.nanmean(c[0]) / np.nanmean(o[0]):.3f} | {tests[0]} | {tests[1]} | "
                    f"{c[1]['bands'][2]:.4f} / {o[1]['bands'][2]:.4f} | {c[1]['board']:.4f} / {o[1]['board']:.4f} | "
                    f"{c[1]['field']:.4f} / {o[1]['field']:.4f} |")
    return rows


def _config_focal(dets, both, board, image_size, config) -> float:
    """fx (pixels) of the config's model calibrated on every view with OpenCV's corners: seeds the spline's field of view."""
    from calib.calibrate import calibrate
    from calib.observations import Observations

    obs = Observations.from_arrays(board, dets["opencv"][0][both], image_size=image_size)
    lens = calibrate(obs, config=config, uncertainty=False).lens
    return float(lens.K[0, 0]) if lens.K is not None else float(lens.intrinsics[0])


def board_geometry_table(dets, both, board, image_size, config) -> list[str]:
    """Markdown rows: the hold-out with ``board_geometry`` nominal and columns_rows, both corner sets, and the sign test.

    The cross-validation that chooses ``calibration.board_geometry``: the
    same leave-one-view-out hold-out (:func:`holdout_errors`, calib's corners
    weighted by their sigma) with the config's solve and each board
    geometry; with columns_rows every fold fits the board's columns and rows
    to its training views only (:func:`calib.calibrate.calibrate`).  Each
    corner set's columns_rows is compared with its nominal by issue 12's
    paired sign test (:func:`calib.report.significance.paired_sign_test`).
    """
    import dataclasses

    from calib.report.significance import paired_sign_test

    runs = {}
    for geometry in ("nominal", "columns_rows"):
        cfg = dataclasses.replace(config, board_geometry=geometry)
        runs[geometry] = {key: holdout_errors(dets[key][0][both], dets[key][1][both] if key == "calib" else None,
                                              board, image_size, cfg) for key in ("opencv", "calib")}
    rows = ["| board_geometry | hold-out OpenCV corners px | calib corners px | calib / OpenCV | "
            "vs nominal: OpenCV corners (lower / higher, p) | calib corners (lower / higher, p) |", "|" + "---|" * 6]
    for geometry, r in runs.items():
        tests = []
        for key in ("opencv", "calib"):
            t = paired_sign_test(r[key], runs["nominal"][key])
            tests.append(f"{t['a_lower']} / {t['b_lower']}, {t['p']:.2g}")
        rows.append(f"| {geometry} | {np.nanmean(r['opencv']):.4f} | {np.nanmean(r['calib']):.4f} | "
                    f"{np.nanmean(r['calib']) / np.nanmean(r['opencv']):.3f} | {tests[0]} | {tests[1]} |")
    return rows


def holdout_board_fit(points, board, image_size, config):
    """(V,) hold-out RMS of each view with the board's geometry fitted to the training views, pixels.

    A board shown on a screen, or printed, is not exactly its nominal
    geometry.  Each fold first fits the board points to the training views
    with the whole board in view (``cv2.calibrateCameraRO``, the point of
    id ``cols - 1`` fixed, as OpenCV recommends), then calibrates every
    training view, partial ones too, on that board (``cv2.calibrateCamera``
    with the config's number of coefficients; no weights, no outlier
    rejection), fits the held-out view's pose to the fitted board
    (``cv2.solvePnP``) and returns its RMS reprojection error.  Nothing of the
    held-out view enters the board or the camera.
    """
    import cv2

    from calib.report.metrics import rms_px

    flags = {4: 0, 5: 0, 8: cv2.CALIB_RATIONAL_MODEL, 12: cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL}
    flag = flags.get(int(config.coefficients or 5), 0) | (cv2.CALIB_FIX_K3 if config.coefficients == 4 else 0)
    obj = board.object_points.astype(np.float32)
    seen = np.isfinite(points).all(-1)
    errors = []
    for i in range(len(points)):
        train = [j for j in range(len(points)) if j != i and seen[j].sum() >= 6]
        full = [j for j in train if seen[j].all()]
        n = len(full)
        _, K, d, _, _, fitted = cv2.calibrateCameraRO([obj] * n, [points[j].astype(np.float32) for j in full],
                                                      image_size, board.pattern[0] - 1, None, None, flags=flag)[:6]
        fitted = np.asarray(fitted, np.float32).reshape(-1, 3)
        _, K, d, _, _ = cv2.calibrateCamera([fitted[seen[j]] for j in train],
                                            [points[j][seen[j]].astype(np.float32) for j in train],
                                            image_size, K, d, flags=flag | cv2.CALIB_USE_INTRINSIC_GUESS)
        m = seen[i]
        ok, rvec, tvec = cv2.solvePnP(fitted[m], points[i][m], K, d, flags=cv2.SOLVEPNP_ITERATIVE)
        proj, _ = cv2.projectPoints(fitted[m], rvec, tvec, K, d)
        errors.append(rms_px(points[i][m] - proj.reshape(-1, 2)) if ok else np.nan)
    return np.array(errors)


def holdout_row_column_board(points, board, image_size, config, *, rounds: int = 4, per_view_field: bool = True):
    """(V,) hold-out RMS of each view, the board's columns and rows fitted to the training views, px; the offsets.

    A board shown on a screen at a scale that is not a whole number of
    screen pixels a square has columns and rows off their nominal places by
    a fraction of a screen pixel (:func:`row_column_share`).  Each fold
    calibrates the training views (``cv2.calibrateCamera`` with the config's
    number of coefficients; no weights, no outlier rejection) on a board whose
    every column has its own x and every row its own y, ``cols + rows - 2``
    numbers (their means stay nominal): `rounds` times the solve, then the
    column and row means of :func:`board_offsets` of its residuals moved into
    the board.  The held-out view's pose is fitted to that board
    (``cv2.solvePnP``, 6 parameters as with the nominal board) and its RMS
    reprojection error returned.  Nothing of the held-out view enters the
    board or the camera.  With `per_view_field` (the default) each view's
    quadratic field is taken out of its residuals before the board's
    offsets are read (:func:`board_offsets`): on photos whose views each
    have their own smooth field (the LifeCam's: :func:`residual_structure`)
    that keeps it out of the board (hold-out ratio 0.747 against 0.754
    without), at the cost of the part of the offsets that is smooth over the
    image (a rendered board off its grid: 1.2x the hold-out of one on its
    grid, 1.007x without).

    Returns
    -------
    errors : (V,) ndarray
        Pixels; NaN for a fold that failed.
    offsets : (V, N, 2) ndarray
        Each fold's board points less the nominal ones, board units.
    """
    import cv2

    from calib.report.metrics import rms_px

    flags = {4: cv2.CALIB_FIX_K3, 5: 0, 8: cv2.CALIB_RATIONAL_MODEL,
             12: cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL}
    flag = flags.get(int(config.coefficients or 5), 0)
    cols, rows = board.pattern
    pts = np.asarray(points, dtype=np.float64)
    seen = np.isfinite(pts).all(-1)
    nominal = board.object_points.astype(np.float64)

    def solve(obj, views):
        _, K, d, rv, tv = cv2.calibrateCamera([obj[seen[j]].astype(np.float32) for j in views],
                                              [pts[j][seen[j]].astype(np.float32) for j in views], image_size,
                                              None, None, flags=flag)
        res = np.full((len(views), board.n_points, 2), np.nan)
        for k, j in enumerate(views):
            proj, _ = cv2.projectPoints(obj[seen[j]], rv[k], tv[k], K, d)
            res[k][seen[j]] = proj.reshape(-1, 2) - pts[j][seen[j]]  # where the board point is seen to be off
        return K, d, res

    errors = np.full(len(pts), np.nan)
    offsets = np.full((len(pts), board.n_points, 2), np.nan)
    for i in range(len(pts)):
        views = [j for j in range(len(pts)) if j != i and seen[j].sum() >= 6]
        obj = nominal.copy()
        try:
            for _ in range(rounds):
                _, _, res = solve(obj, views)
                g = board_offsets(pts[views], res, board, image_size, per_view_field=per_view_field)
                g = g.reshape(rows, cols, 2)
                dx, dy = np.nanmean(g[..., 0], axis=0), np.nanmean(g[..., 1], axis=1)
                obj[:, 0] -= np.tile(dx - dx.mean(), rows)
                obj[:, 1] -= np.repeat(dy - dy.mean(), cols)
            K, d, _ = solve(obj, views)
        except cv2.error:
            continue
        m = seen[i]
        ok, rvec, tvec = cv2.solvePnP(obj[m], pts[i][m], K, d, flags=cv2.SOLVEPNP_ITERATIVE)
        proj, _ = cv2.projectPoints(obj[m], rvec, tvec, K, d)
        errors[i] = rms_px(pts[i][m] - proj.reshape(-1, 2)) if ok else np.nan
        offsets[i] = (obj - nominal)[:, :2]
    return errors, offsets


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=Path, default=DEFAULT_IMAGES)
    ap.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    ap.add_argument("--models", nargs="+", default=[], metavar="NAME",
                    help="also the hold-out of these lens models ('all': every one of lens_models)")
    args = ap.parse_args(argv)
    if not args.images.is_dir() or not args.config.is_file():
        print(f"skipped: no ChArUco photos at {args.images} or no config {args.config}")
        return 0
    import cv2

    from calib.config import load_config
    from calib.io.images import list_images
    from calib.observations import Board

    config = load_config(args.config)
    board = Board.from_config(config.board)
    if board.kind != "charuco":
        print(f"skipped: {args.config} is not a ChArUco board")
        return 0
    paths = list_images(args.images)
    first = cv2.imread(str(paths[0]), cv2.IMREAD_UNCHANGED)
    image_size = (first.shape[1], first.shape[0])
    dets = detect_all(paths, board)
    both = np.isfinite(dets["opencv"][0]).all(-1).any(-1) & np.isfinite(dets["calib"][0]).all(-1).any(-1)
    ids_opencv = np.isfinite(dets["opencv"][0]).all(-1)
    ids_calib = np.isfinite(dets["calib"][0]).all(-1)
    print(f"{args.images}: {len(paths)} images, board found by OpenCV in {int(ids_opencv.any(-1).sum())}, "
          f"by calib in {int(ids_calib.any(-1).sum())}; corners OpenCV {int(ids_opencv.sum())}, "
          f"calib {int(ids_calib.sum())}, OpenCV's not placed by calib {int((ids_opencv & ~ids_calib).sum())}")
    rows = {}
    residuals = {}
    for label, key, use_sigma in (("opencv CharucoDetector", "opencv", False),
                                  ("calib (weighted by sigma)", "calib", True),
                                  ("calib (unweighted)", "calib", False),
                                  ("calib, disc support (weighted)", "calib-disc", True),
                                  ("calib, disc support (unweighted)", "calib-disc", False)):
        pts, sig = dets[key]
        err, residuals[label] = holdout_errors(pts[both], sig[both] if use_sigma else None, board, image_size,
                                               config.calibration, residuals=True)
        rows[label] = err
        print(f"  {label:28s} hold-out RMS over {int(np.isfinite(err).sum())} views: mean {np.nanmean(err):.4f} px, "
              f"median {np.nanmedian(err):.4f} px")
    ref = np.nanmean(rows["opencv CharucoDetector"])
    for label in ("calib (weighted by sigma)", "calib (unweighted)", "calib, disc support (weighted)",
                  "calib, disc support (unweighted)"):
        print(f"  ratio {label} / opencv: {np.nanmean(rows[label]) / ref:.3f} (target <= 0.8)")
    per_corner_report(residuals["opencv CharucoDetector"], residuals["calib (unweighted)"], dets["opencv"][0][both],
                      dets["calib"][0][both], dets["calib"][1][both])
    unweighted = {"OpenCV": ("opencv", "opencv CharucoDetector"), "calib": ("calib", "calib (unweighted)"),
                  "calib, disc support": ("calib-disc", "calib, disc support (unweighted)")}
    print_own_error(unweighted, dets, residuals, both, board, image_size, config.calibration, rows)
    print("  structure of the hold-out residuals (residual_structure):")
    for label, key, det in (("opencv CharucoDetector", "opencv CharucoDetector", "opencv"),
                            ("calib (weighted by sigma)", "calib (weighted by sigma)", "calib")):
        print_structure(label, residual_structure(dets[det][0][both], residuals[key], board, image_size))
    print_common_field(dets["opencv"][0][both], residuals["opencv CharucoDetector"], dets["calib"][0][both],
                       residuals["calib (weighted by sigma)"], image_size)
    print("  with the board's geometry fitted to the training views (holdout_board_fit):")
    fitted = {}
    for label, key in (("opencv CharucoDetector", "opencv"), ("calib", "calib"), ("calib, disc support", "calib-disc")):
        err = holdout_board_fit(dets[key][0][both], board, image_size, config.calibration)
        fitted[label] = err
        print(f"  {label:28s} hold-out RMS over {int(np.isfinite(err).sum())} views: mean {np.nanmean(err):.4f} px, "
              f"median {np.nanmedian(err):.4f} px")
    ref = np.nanmean(fitted["opencv CharucoDetector"])
    for label in ("calib", "calib, disc support"):
        print(f"  ratio {label} / opencv, board fitted: {np.nanmean(fitted[label]) / ref:.3f} (target <= 0.8)")
    print("  with the board's columns and rows fitted to the training views (holdout_row_column_board, "
          f"{sum(board.pattern) - 2} board numbers):")
    columns_rows = {}
    for label, key in (("opencv CharucoDetector", "opencv"), ("calib", "calib")):
        err, off = holdout_row_column_board(dets[key][0][both], board, image_size, config.calibration)
        columns_rows[label] = err
        print(f"  {label:28s} hold-out RMS over {int(np.isfinite(err).sum())} views: mean {np.nanmean(err):.4f} px, "
              f"median {np.nanmedian(err):.4f} px; column x / row y offsets RMS {np.sqrt(np.nanmean(off**2) * 2):.4f} "
              "(board units)")
    print(f"  ratio calib / opencv, columns and rows fitted: "
          f"{np.nanmean(columns_rows['calib']) / np.nanmean(columns_rows['opencv CharucoDetector']):.3f} "
          "(target <= 0.8; scratch solve, a pointer)")
    print(f"  board geometry (board_geometry_table; the config's: {config.calibration.board_geometry}):")
    for row in board_geometry_table(dets, both, board, image_size, config.calibration):
        print(row)
    if args.models:
        names = list(lens_models(config.calibration, image_size, 1000.0)) if args.models == ["all"] else args.models
        print(f"  lens models (the config's: {config.calibration.backend} {config.calibration.lensmodel}):")
        for row in model_table(names, dets, both, board, image_size, config.calibration):
            print(row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
