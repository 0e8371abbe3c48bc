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
the views, per detector, and calib's ratio to OpenCV's (the target is <= 0.8).

    uv run python benchmarks/charuco_real.py \\
        --images ../shared/data/photonvision-lifecam1280-charuco8x8/images \\
        --config configs/charuco-8x8-photonvision.yaml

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
    """(V,) hold-out RMS of each view, pixels; with `residuals`, also the (V, N, 2) hold-out residuals."""
    from calib.report.metrics import holdout_view

    folds = [holdout_view(points, board, image_size, i, config=config, sigma_px=sigma) for i in range(len(points))]
    rms = np.array([f.rms_px for f in folds])
    return (rms, np.array([f.residuals_px for f in folds])) if residuals else rms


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=Path, default=DEFAULT_IMAGES)
    ap.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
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
                                  ("calib, disc support (weighted)", "calib-disc", True)):
        pts, sig = dets[key]
        err, residuals[label] = holdout_errors(pts[both], sig[both] if use_sigma else None, board, image_size,
                                               config.calibration, residuals=True)
        rows[label] = err
        print(f"  {label:28s} hold-out RMS over {int(np.isfinite(err).sum())} views: mean {np.nanmean(err):.4f} px, "
              f"median {np.nanmedian(err):.4f} px")
    ref = np.nanmean(rows["opencv CharucoDetector"])
    for label in ("calib (weighted by sigma)", "calib (unweighted)", "calib, disc support (weighted)"):
        print(f"  ratio {label} / opencv: {np.nanmean(rows[label]) / ref:.3f} (target <= 0.8)")
    per_corner_report(residuals["opencv CharucoDetector"], residuals["calib (unweighted)"], dets["opencv"][0][both],
                      dets["calib"][0][both], dets["calib"][1][both])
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
