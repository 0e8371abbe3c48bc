"""End to end on rendered ChArUco views: projection error vs truth, calib's corners vs OpenCV's.

``--views`` views (default 20) of a 10 x 8 ChArUco board (25 mm squares,
18.75 mm DICT_5X5_100 markers) through a 640x480 camera of 80 deg hfov with
strong distortion (k1 -0.25, k2 0.06), rendered by
:func:`calib.synth.charuco.render_charuco`; every other view has the board's
centre 170-250 px and 120-180 px from the image centre towards one of the
image corners in turn (one in eight towards an edge's middle instead), so
that part of the board is cut off where the distortion is largest.  Each detector
(OpenCV's ``CharucoDetector`` corners; calib's) feeds the same solve
(``calibrate``, OpenCV backend, 5 coefficients, outlier rejection on; a
ChArUco view counts with any subset of its corners).
Printed per seed: the projection error vs the true camera, RMS over a 33 x 25
grid of pixels over the whole image (each pixel's true ray projected by the
estimate), also after the best rotation of the rays (as mrcal's projection
difference) and over the grid points inside the convex hull of calib's
corners (the observed region), for calib's and OpenCV's corners, for calib's
with the full-board views only, and for the truth of calib's corners plus
i.i.d. Gaussian noise of calib's corner RMS (the floor of corners as accurate
as calib's with no systematic part).  Then the mean over the seeds.

One set of 20 views is one draw: the projection error of the same corner
noise varies 4x from draw to draw (the principal point against the poses'
rotation is weakly fixed by these views), so the targets are read on the
means over ``--seeds`` sets.  Targets: calib <= 0.5x OpenCV; calib with
partial views < calib with full views alone.

    uv run python benchmarks/calibration_charuco.py --views 20 --seeds 3
"""

from __future__ import annotations

import argparse
import sys

import cv2
import numpy as np
from numpy.typing import NDArray


def projection_error(lens, camera, *, align: bool = False, region=None) -> float:
    """RMS over a pixel grid of |estimate(true ray) - pixel|, pixels.

    The grid is 33 x 25 pixels over the whole image, or its points inside
    `region` (a convex polygon, (K, 1, 2) float32 as ``cv2.convexHull``
    returns) when given.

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

    if region is not None:
        q = q[[cv2.pointPolygonTest(region, (float(x), float(y)), False) >= 0 for x, y in q]]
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


def observed_region(views) -> NDArray[np.bool_] | None:
    """The convex hull of every corner of `views`, as a test for the metric's grid (None: no corners)."""
    pts = np.concatenate([o.points[np.isfinite(o.points).all(1)] for o in views]) if views else None
    return None if pts is None or len(pts) < 3 else cv2.convexHull(pts.astype(np.float32))


def run_seed(seed: int, n_views: int, coefficients: int) -> dict:
    """Render `n_views` views with `seed`, detect, calibrate; the projection errors of each corner set, pixels."""
    from calib.calibrate import calibrate
    from calib.charuco import detect_charuco
    from calib.config import CalibrationConfig
    from calib.observations import Board, Observation, Observations
    from calib.synth import Board as ChessBoard
    from calib.synth import Camera, pose_looking_at
    from calib.synth.charuco import render_charuco

    rng = np.random.default_rng(seed)
    board = Board.charuco((10, 8), 25.0, 18.75, "DICT_5X5_100")
    camera = Camera.from_fov((640, 480), 80.0, dist=(-0.25, 0.06, 0.0, 0.0), principal_offset=(3.7, -2.6))
    chess = ChessBoard(board.pattern, board.square_size, margin=0.0)
    views: dict[str, list] = {"opencv": [], "calib": []}
    truth: list[tuple] = []
    errors: dict[str, list] = {"opencv": [], "calib": []}
    full: list[tuple[str, bool]] = []
    v = -1
    while len(full) < n_views and v < 3 * n_views:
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
            print(f"seed {seed} view {v}: skipped ({exc})")
            continue
        for key, method in (("opencv", "opencv"), ("calib", "subpixel-edge")):
            det = detect_charuco(synthetic.image, board, method=method)
            if det.found:
                placed = np.isfinite(det.corners).all(1)
                errors[key].append(det.corners[placed] - synthetic.corners[det.ids[placed]])
                views[key].append(Observation("camera", f"v{v}", det.ids, det.corners, det.sigma_px, det.status,
                                              image_size=camera.image_size))
                if key == "calib":  # the truth of the same corners, for the noise floor below
                    truth.append((f"v{v}", det.ids, np.where(placed[:, None], synthetic.corners[det.ids], np.nan),
                                  det.status))
        full.append((f"v{v}", bool(inside.all())))
        err = {k: np.sqrt(np.mean(np.sum(e[-1] ** 2, 1))) if e else np.nan for k, e in errors.items()}
        print(f"seed {seed} view {v}: {int(inside.sum())} of {board.n_points} corners in the image; corner RMS "
              f"vs truth OpenCV {err['opencv']:.4f} px, calib {err['calib']:.4f} px", flush=True)
    corner_rms = {k: float(np.sqrt(np.mean(np.sum(np.concatenate(e) ** 2, 1)))) for k, e in errors.items()}
    # The truth of calib's corners plus i.i.d. Gaussian noise of calib's corner RMS: what the solve gives
    # corners as accurate as calib's but without any systematic part.
    noise = np.random.default_rng(10_000 + seed)
    views["truth + noise"] = [
        Observation("camera", frame, ids, q + noise.normal(0.0, corner_rms["calib"] / np.sqrt(2), q.shape),
                    np.full(len(ids), np.nan), status, image_size=camera.image_size)
        for frame, ids, q, status in truth]
    full_names = {name for name, whole in full if whole}
    views["calib, full views only"] = [o for o in views["calib"] if o.frame in full_names]
    config = CalibrationConfig(backend="opencv", coefficients=coefficients)
    region = observed_region(views["calib"])
    out: dict = {"corner_rms": corner_rms, "n_views": {k: len(o) for k, o in views.items()},
                 "n_cut": len(full) - len(full_names), "n_corners": {k: sum(len(x.ids) for x in o)
                                                                     for k, o in views.items()}}
    for key in ("opencv", "calib", "calib, full views only", "truth + noise"):
        if len(views[key]) < 3:
            out[key] = (float("nan"),) * 3 + (0,)
            continue
        result = calibrate(Observations(board, views[key]), config=config)
        lens = result.lens
        out[key] = (projection_error(lens, camera), projection_error(lens, camera, align=True),
                    projection_error(lens, camera, region=region), int(result.view_used.sum()))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--seeds", type=int, default=1, help="number of seeds (independent sets of views)")
    ap.add_argument("--coefficients", type=int, default=5, help="distortion coefficients of the solve")
    args = ap.parse_args(argv)
    keys = ("opencv", "calib", "calib, full views only", "truth + noise")
    per_seed = []
    for seed in range(args.seed, args.seed + args.seeds):
        r = run_seed(seed, args.views, args.coefficients)
        per_seed.append(r)
        print(f"seed {seed}: views used (of found) "
              + ", ".join(f"{k} {r[k][3]} of {r['n_views'][k]}" for k in keys)
              + f"; {r['n_cut']} views cut off by the border; corners found: OpenCV {r['n_corners']['opencv']}, "
              f"calib {r['n_corners']['calib']}; corner RMS vs truth: OpenCV {r['corner_rms']['opencv']:.4f} px, "
              f"calib {r['corner_rms']['calib']:.4f} px")
        for k in keys:
            print(f"  projection error vs truth, {k:24s}: {r[k][0]:.4f} px; best rotation {r[k][1]:.4f} px; "
                  f"over the observed region {r[k][2]:.4f} px")
    mean = {k: np.mean([r[k][:3] for r in per_seed], axis=0) for k in keys}
    print(f"mean over {len(per_seed)} seed(s) ({args.seed}..{args.seed + len(per_seed) - 1}), {args.views} views each:")
    for k in keys:
        print(f"  {k:24s}: projection error {mean[k][0]:.4f} px; best rotation {mean[k][1]:.4f} px; "
              f"observed region {mean[k][2]:.4f} px")
    for i, label in enumerate(("projection error", "best rotation", "observed region")):
        ratios = [r["calib"][i] / r["opencv"][i] for r in per_seed]
        helps = ("n/a" if not np.isfinite(mean["calib, full views only"][i])
                 else "yes" if mean["calib"][i] < mean["calib, full views only"][i] else "NO")
        print(f"  {label:16s}: calib / opencv of the means {mean['calib'][i] / mean['opencv'][i]:.3f} (target <= 0.5; "
              f"per seed {', '.join(f'{x:.2f}' for x in ratios)}); partial views help: {helps}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
