"""End to end on rendered ChArUco views: projection error vs truth, calib's corners vs OpenCV's.

``--views`` views (default 20) of a 10 x 8 ChArUco board (25 mm squares,
18.75 mm DICT_5X5_100 markers) through a 640x480 camera of 80 deg hfov with
strong distortion (k1 -0.25, k2 0.06), rendered by
:func:`calib.synth.charuco.render_charuco`; every other view has the board's
centre 170-250 px and 120-180 px from the image centre towards one of the
image corners in turn (one in eight towards an edge's middle instead), so
that part of the board is cut off where the distortion is largest.  Each detector
(OpenCV's ``CharucoDetector`` corners; calib's) feeds the same solve
(``calibrate``, OpenCV backend, 5 coefficients, outlier rejection on).
Printed: the projection error vs the true camera, RMS over a 33 x 25 grid of
pixels over the whole image (each pixel's true ray projected by the estimate;
also after the best rotation of the rays, as mrcal's projection difference),
for calib's and OpenCV's corners, and for calib's with the full-board views
only.  Targets: calib <= 0.5x OpenCV; calib with partial views < calib with
full views alone.

    uv run python benchmarks/calibration_charuco.py --views 20
"""

from __future__ import annotations

import argparse
import sys

import cv2
import numpy as np


def projection_error(lens, camera, *, align: bool = False) -> float:
    """RMS over a pixel grid of |estimate(true ray) - pixel|, pixels.

    With `align`, the rays are first turned by the rotation that fits the
    estimate best (least squares over the grid, as mrcal's projection
    difference does): a principal point off by a little and every pose
    turned by as little fit the views nearly as well, so the plain figure
    charges the estimate for a near-gauge freedom of the solve.
    """
    w, h = camera.image_size
    gx, gy = np.meshgrid(np.linspace(0, w - 1, 33), np.linspace(0, h - 1, 25))
    q = np.stack([gx.ravel(), gy.ravel()], 1)
    from calib.synth import undistort_points_exact

    rays, ok = undistort_points_exact(q, camera)
    q, rays = q[ok], rays[ok]
    p3 = np.column_stack([rays, np.ones(len(rays))])

    def residual(rvec):
        est, _ = cv2.projectPoints(p3, np.asarray(rvec, np.float64), np.zeros(3), lens.K, lens.dist)
        return (est.reshape(-1, 2) - q).ravel()

    rvec = np.zeros(3)
    if align:
        from scipy.optimize import least_squares

        rvec = least_squares(residual, rvec, x_scale=1e-3).x
    return float(np.sqrt(np.mean(residual(rvec).reshape(-1, 2) ** 2) * 2))


def main(argv=None) -> int:
    from calib.calibrate import calibrate
    from calib.charuco import detect_charuco
    from calib.config import CalibrationConfig
    from calib.observations import Board, Observation, Observations
    from calib.synth import Board as ChessBoard
    from calib.synth import Camera, pose_looking_at
    from calib.synth.charuco import render_charuco

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--coefficients", type=int, default=5, help="distortion coefficients of the solve")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    board = Board.charuco((10, 8), 25.0, 18.75, "DICT_5X5_100")
    camera = Camera.from_fov((640, 480), 80.0, dist=(-0.25, 0.06, 0.0, 0.0), principal_offset=(3.7, -2.6))
    chess = ChessBoard(board.pattern, board.square_size, margin=0.0)
    views: dict[str, list] = {"opencv": [], "calib": []}
    errors: dict[str, list] = {"opencv": [], "calib": []}
    full: list[tuple[str, bool]] = []
    v = -1
    while len(full) < args.views and v < 3 * args.views:
        v += 1
        cut = v % 2 == 1
        if cut:  # the board's centre near an image corner (each in turn) or, one view in four, an edge's middle
            corner = (v // 2) % 4
            sx, sy = (1 if corner in (1, 2) else -1), (1 if corner >= 2 else -1)
            if (v // 2) % 4 == 3 and (v // 8) % 2 == 1:
                sy = 0
            shift = (sx * rng.uniform(170, 250), sy * rng.uniform(120, 180))
        else:
            shift = (rng.uniform(-1, 1) * 60, rng.uniform(-1, 1) * 40)
        rvec, tvec = pose_looking_at(chess, camera, distance=rng.uniform(260, 380), tilt_deg=rng.uniform(5, 45),
                                     tilt_axis_deg=rng.uniform(0, 180), roll_deg=rng.uniform(-20, 20),
                                     shift_px=shift)
        try:
            synthetic, inside = render_charuco(camera, rvec, tvec, board, blur_sigma=1.0, noise_sigma=2.0, rng=v)
        except ValueError as exc:  # a pose the renderer cannot draw exactly (the board folds beyond the lens)
            print(f"view {v}: skipped ({exc})")
            continue
        for key, method in (("opencv", "opencv"), ("calib", "subpixel-edge")):
            det = detect_charuco(synthetic.image, board, method=method)
            if det.found:
                placed = np.isfinite(det.corners).all(1)
                errors[key].append(det.corners[placed] - synthetic.corners[det.ids[placed]])
                views[key].append(Observation("camera", f"v{v}", det.ids, det.corners, det.sigma_px, det.status,
                                              image_size=camera.image_size))
        full.append((f"v{v}", bool(inside.all())))
        err = {k: np.sqrt(np.mean(np.sum(e[-1] ** 2, 1))) if e else np.nan for k, e in errors.items()}
        print(f"view {v}: {int(inside.sum())} of {board.n_points} corners in the image; corner RMS vs truth "
              f"OpenCV {err['opencv']:.4f} px, calib {err['calib']:.4f} px", flush=True)
    config = CalibrationConfig(backend="opencv", coefficients=args.coefficients)
    res = {}
    res_aligned = {}
    for key in ("opencv", "calib"):
        lens = calibrate(Observations(board, views[key]), config=config).lens
        res[key] = projection_error(lens, camera)
        res_aligned[key] = projection_error(lens, camera, align=True)
    full_names = {name for name, whole in full if whole}
    only_full = [o for o in views["calib"] if o.frame in full_names]
    lens_full = calibrate(Observations(board, only_full), config=config).lens if len(only_full) >= 3 else None
    res["calib, full views only"] = projection_error(lens_full, camera) if lens_full else float("nan")
    res_aligned["calib, full views only"] = projection_error(lens_full, camera, align=True) if lens_full else float("nan")
    print(f"views: {len(views['opencv'])} found by OpenCV, {len(views['calib'])} by calib, "
          f"{len(only_full)} with the whole board in the image, {len(full) - len(full_names)} cut off by the border; "
          f"corners found: OpenCV "
          f"{sum(len(o.ids) for o in views['opencv'])}, calib {sum(len(o.ids) for o in views['calib'])}")
    for key in ("opencv", "calib"):
        e = np.concatenate(errors[key])
        print(f"  corner RMS vs truth, {key:28s}: {np.sqrt(np.mean(np.sum(e ** 2, 1))):.4f} px "
              f"(max {np.max(np.linalg.norm(e, axis=1)):.3f} px)")
    for key, err in res.items():
        print(f"  projection error vs truth, {key:24s}: {err:.4f} px")
    print(f"  calib / opencv: {res['calib'] / res['opencv']:.3f} (target <= 0.5); partial views help: "
          f"{'yes' if res['calib'] < res['calib, full views only'] else 'NO'}")
    for key, err in res_aligned.items():
        print(f"  projection error vs truth, best rotation, {key:24s}: {err:.4f} px")
    print(f"  best rotation: calib / opencv: {res_aligned['calib'] / res_aligned['opencv']:.3f} (target <= 0.5); "
          f"partial views help: {'yes' if res_aligned['calib'] < res_aligned['calib, full views only'] else 'NO'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
