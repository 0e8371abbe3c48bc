"""End to end on rendered ChArUco views: projection error vs truth, calib's corners vs OpenCV's.

``--views`` views (default 20) of a 10 x 8 ChArUco board (25 mm squares,
18.75 mm DICT_5X5_100 markers) through a 640x480 camera of 80 deg hfov with
strong distortion (k1 -0.25, k2 0.06), rendered by
:func:`calib.synth.charuco.render_charuco`; about half the views are pushed
towards the image border so that part of the board is cut off.  Each detector
(OpenCV's ``CharucoDetector`` corners; calib's) feeds the same solve
(``calibrate``, OpenCV backend, 5 coefficients, outlier rejection on).
Printed: the projection error vs the true camera, RMS over a 33 x 25 grid of
pixels over the whole image (each pixel's true ray projected by the estimate),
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


def projection_error(lens, camera) -> float:
    """RMS over a pixel grid of |estimate(true ray) - pixel|, pixels."""
    w, h = camera.image_size
    gx, gy = np.meshgrid(np.linspace(0, w - 1, 33), np.linspace(0, h - 1, 25))
    q = np.stack([gx.ravel(), gy.ravel()], 1)
    from calib.synth import undistort_points_exact

    rays, ok = undistort_points_exact(q, camera)
    q, rays = q[ok], rays[ok]
    p3 = np.column_stack([rays, np.ones(len(rays))])
    est, _ = cv2.projectPoints(p3, np.zeros(3), np.zeros(3), lens.K, lens.dist)
    return float(np.sqrt(np.mean(np.sum((est.reshape(-1, 2) - q) ** 2, 1))))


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
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    board = Board.charuco((10, 8), 25.0, 18.75, "DICT_5X5_100")
    camera = Camera.from_fov((640, 480), 80.0, dist=(-0.25, 0.06, 0.0, 0.0), principal_offset=(3.7, -2.6))
    chess = ChessBoard(board.pattern, board.square_size, margin=0.0)
    views: dict[str, list] = {"opencv": [], "calib": []}
    full: list[tuple[str, bool]] = []
    v = -1
    while len(full) < args.views and v < 3 * args.views:
        v += 1
        cut = v % 2 == 1
        shift = (rng.uniform(-1, 1) * (230 if cut else 60), rng.uniform(-1, 1) * (170 if cut else 40))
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
                views[key].append(Observation("camera", f"v{v}", det.ids, det.corners, det.sigma_px, det.status,
                                              image_size=camera.image_size))
        full.append((f"v{v}", bool(inside.all())))
        print(f"view {v}: {int(inside.sum())} of {board.n_points} corners in the image", flush=True)
    config = CalibrationConfig(backend="opencv", coefficients=5)
    res = {}
    for key in ("opencv", "calib"):
        res[key] = projection_error(calibrate(Observations(board, views[key]), config=config).lens, camera)
    full_names = {name for name, whole in full if whole}
    only_full = [o for o in views["calib"] if o.frame in full_names]
    res["calib, full views only"] = (projection_error(calibrate(Observations(board, only_full), config=config).lens,
                                                      camera) if len(only_full) >= 3 else float("nan"))
    print(f"views: {len(views['opencv'])} found by OpenCV, {len(views['calib'])} by calib, "
          f"{len(only_full)} with the whole board in the image; corners found: OpenCV "
          f"{sum(len(o.ids) for o in views['opencv'])}, calib {sum(len(o.ids) for o in views['calib'])}")
    for key, err in res.items():
        print(f"  projection error vs truth, {key:24s}: {err:.4f} px")
    print(f"  calib / opencv: {res['calib'] / res['opencv']:.3f} (target <= 0.5); partial views help: "
          f"{'yes' if res['calib'] < res['calib, full views only'] else 'NO'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
