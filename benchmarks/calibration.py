"""Calibration benchmarks: calib's corners against OpenCV's, end to end.

Three parts (run all, or name one)::

    uv run python benchmarks/calibration.py synthetic [--trials 10] [--views 20] [--jobs 2]
    uv run python benchmarks/calibration.py real      [--data ../shared/data]
    uv run python benchmarks/calibration.py speed     [--views 20]

synthetic
    Renders ``--views`` photos (1280x960, 80 deg field of view, barrel
    distortion k1 = -0.30, fx != fy, principal point off centre, Gaussian
    blur 1 px, noise 2 grey levels), detects the corners with calib's
    detector and with OpenCV's (``findChessboardCorners`` + ``cornerSubPix``
    11x11), calibrates both with the same model and settings (OpenCV
    backend, 5 coefficients, default outlier rejection), and prints the
    errors of fx, fy, cx, cy against the truth and of the projection over the
    image (RMS over a 32x24 grid of |q_calibrated - q_true| for the same
    camera ray), RMS over ``--trials`` independent sets.  The issue's bar:
    calib's errors are at most half of OpenCV's.

real
    On each real set: leave-one-out hold-out reprojection error.  For every
    view found by both detectors, the intrinsics come from the other views
    and the pose from the held-out view's own corners (``solvePnP``); the
    held-out RMS is printed per detector, for each model of
    ``--real-models`` (5 and 8 coefficients).  The bar: calib's is no worse.

speed
    Renders ``--views`` 1280x960 photos once and runs ``run_calibration`` on
    them with ``--jobs 1`` and ``--jobs 2``, printing the wall time of each
    stage (detect = read + detect + refine, calibrate, write).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data"
REAL_SETS = {
    "bouguet-left": ("opencv-bouguet-stereo-640x480/left", (9, 6), "30 mm"),
    "bouguet-right": ("opencv-bouguet-stereo-640x480/right", (9, 6), "30 mm"),
    "udacity": ("udacity-carnd-camera_cal-1280x720/images", (9, 6), "1 mm"),
    "southeastleo-left": ("southeastleo-stereo-752x480/left", (11, 8), "1 mm"),
    "southeastleo-right": ("southeastleo-stereo-752x480/right", (11, 8), "1 mm"),
}


def _config(method: str, pattern=(9, 6), square="25 mm", **calibration):
    from calib.config import parse_config

    return parse_config({
        "board": {"pattern": list(pattern), "square_size": square},
        "images": {"size_mismatch": "skip"},
        "detector": {"method": method},
        "calibration": {"coefficients": 5, **calibration},
        "output": {"formats": ["opencv-yaml", "corners-vnl", "json"]},
    })


def render_set(folder: Path, n_views: int, seed: int, jobs: int) -> object:
    """Render the demo camera's photos into `folder`; return the true camera."""
    from calib.demo import demo_camera, demo_poses, render_view
    from calib.parallel import parallel_map
    from calib.synth import Board

    camera = demo_camera()
    board = Board((9, 6), 25.0, margin=1.0)
    poses = demo_poses(n_views, camera, board, seed, 1.0)
    items = [(camera, r, t, board, 1.0, 2.0, seed, i, folder / f"view{i:02d}.png") for i, (r, t) in enumerate(poses)]
    parallel_map(render_view, items, jobs=jobs, progress=False, desc="render", unit="image")
    return camera, board, poses


def _true_corners(camera, board, poses):
    import cv2

    return [cv2.projectPoints(board.object_points, r, t, camera.K, camera.dist_cv)[0].reshape(-1, 2) for r, t in poses]


def synthetic(args) -> bool:
    from calib.calibrate import calibrate
    from calib.config import CalibrationConfig
    from calib.observations import Observations
    from calib.pipeline import run_calibration
    from calib.report.truth import compare_to_truth
    from calib.synth import reorder_to_truth

    methods = [args.method, "opencv"]
    names = ("fx", "fy", "cx", "cy")
    err = {m: {k: [] for k in (*names, "proj", "corner")} for m in methods}
    # |opencv backend - mrcal backend| / sigma on calib's corners: uniform weights (the same
    # estimator up to mrcal's regularisation and board warp), and mrcal with the refiner's weights
    agreement = {k: [] for k in names}
    agreement_weighted = {k: [] for k in names}
    for trial in range(args.trials):
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            camera, board, poses = render_set(folder, args.views, 1000 + trial, args.jobs)
            truth_q = _true_corners(camera, board, poses)
            truth = dict(fx=camera.K[0, 0], fy=camera.K[1, 1], cx=camera.K[0, 2], cy=camera.K[1, 2])
            for m in methods:
                run = run_calibration(folder, _config(m), jobs=args.jobs)
                c = run.calibration
                for k in names:
                    err[m][k].append(c.value_of(k) - truth[k])
                err[m]["proj"].append(compare_to_truth(c, camera)["rms"])
                for rec, q in zip(run.records, truth_q):
                    if rec.corners is not None:
                        d = reorder_to_truth(rec.corners, q, board.pattern_size) - q
                        err[m]["corner"].extend(np.linalg.norm(d, axis=1)[np.isfinite(d[:, 0])])
                if m == args.method:
                    observed = run.observations
                    q, sigma_px = observed.dense("camera")
                    mrcal_config = CalibrationConfig(backend="mrcal", coefficients=5)
                    for sigma, table in ((None, agreement), (sigma_px, agreement_weighted)):
                        views = Observations.from_arrays(observed.board, q, sigma_px=sigma, image_size=run.image_size)
                        mc = calibrate(views, config=mrcal_config)
                        for k in names:
                            table[k].append(abs(mc.value_of(k) - c.value_of(k)) / max(mc.std_of(k), c.std_of(k)))
                print(f"trial {trial}: {m:14s} views used {c.n_views_used}/{args.views}, RMS {c.rms_px:.4f} px, "
                      + ", ".join(f"{k} {err[m][k][-1]:+.4f}" for k in names)
                      + f", projection {err[m]['proj'][-1]:.4f} px", flush=True)

    def rms(v):
        return float(np.sqrt(np.mean(np.square(v))))

    print(f"\nsynthetic: {args.trials} sets of {args.views} views, 1280x960, barrel distortion, blur 1 px, "
          f"noise 2 levels; OpenCV backend, 5 coefficients")
    print("RMS over trials of the error vs truth, in pixels")
    header = f"{'corners':16s}" + "".join(f"{k:>10s}" for k in names) + f"{'proj.':>10s}{'corner':>10s}"
    print(header)
    for m in methods:
        print(f"{m:16s}" + "".join(f"{rms(err[m][k]):10.4f}" for k in (*names, "proj", "corner")))
    ratios = {k: rms(err[args.method][k]) / rms(err["opencv"][k]) for k in (*names, "proj")}
    print(f"{'ratio':16s}" + "".join(f"{ratios[k]:10.2f}" for k in (*names, "proj")))
    ok = all(r <= 0.5 for r in ratios.values())
    print(f"calib's errors at most half of OpenCV's: {'yes' if ok else 'NO'}")
    print("OpenCV vs mrcal backend (LENSMODEL_OPENCV5) on calib's corners, |difference| / sigma, "
          "largest and RMS over the trials:")
    for label, table in (("same weights", agreement), ("mrcal weighted by the refiner's sigma", agreement_weighted)):
        print(f"  {label}: " + ", ".join(f"{k} {max(v):.2f} ({np.sqrt(np.mean(np.square(v))):.2f})"
                                         for k, v in table.items()))
    agree = all(max(v) <= 1.0 for v in agreement.values())
    print(f"backends agree within their uncertainties (same weights): {'yes' if agree else 'NO'}")
    return ok and agree


def _leave_one_out(image_points, board, image_size, coefficients: int) -> np.ndarray:
    import cv2

    from calib.calibrate import calibrate
    from calib.config import CalibrationConfig
    from calib.observations import Observations

    out = []
    n = len(image_points)
    object_points = board.object_points
    for i in range(n):
        train = Observations.from_arrays(board, np.delete(image_points, i, axis=0), image_size=image_size)
        res = calibrate(train, config=CalibrationConfig(coefficients=coefficients))
        q = image_points[i]
        ok = np.isfinite(q).all(axis=1)
        _, rvec, tvec = cv2.solvePnP(object_points[ok], q[ok], res.K, res.dist, flags=cv2.SOLVEPNP_ITERATIVE)
        proj, _ = cv2.projectPoints(object_points[ok], rvec, tvec, res.K, res.dist)
        out.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - q[ok]) ** 2, axis=1)))))
    return np.array(out)


def real(args) -> bool:
    from calib.observations import Board
    from calib.pipeline import run_detection

    data = Path(args.data)
    if not data.is_dir():
        print(f"real: {data} not present; skipped")
        return True
    methods = [args.method, "opencv"]
    models = [int(n) for n in args.real_models.split(",")]
    detections = {}
    for name, (folder, pattern, square) in REAL_SETS.items():
        image_dir = data / folder
        if image_dir.is_dir():
            detections[name] = (pattern, {m: run_detection(image_dir, _config(m, pattern, square), jobs=args.jobs)
                                          for m in methods})
    all_ok = True
    for n in models:
        print(f"\nreal: leave-one-out hold-out RMS reprojection error (px) over the views found by both "
              f"detectors; OpenCV backend, {n} coefficients")
        print(f"{'set':20s}{'views':>6s}" + "".join(f"{m + ' mean':>20s}{'median':>9s}" for m in methods)
              + f"{'ratio':>8s}")
        for name, (pattern, runs) in detections.items():
            common = [i for i, recs in enumerate(zip(*(runs[m].records for m in methods)))
                      if all(r.status == "found" and np.isfinite(r.corners).all() for r in recs)]
            board = Board.chessboard(pattern, 1.0)
            size = runs[methods[0]].image_size
            errs = {m: _leave_one_out(np.stack([runs[m].records[i].corners for i in common]), board, size, n)
                    for m in methods}
            ratio = errs[args.method].mean() / errs["opencv"].mean()
            ok = ratio <= 1.0
            all_ok &= ok
            print(f"{name:20s}{len(common):6d}" + "".join(f"{errs[m].mean():20.4f}{np.median(errs[m]):9.4f}"
                                                        for m in methods) + f"{ratio:8.2f}{'' if ok else '  WORSE'}",
                  flush=True)
    print(f"calib's hold-out error no worse than OpenCV's on every set and model: {'yes' if all_ok else 'NO'}")
    return all_ok


def speed(args) -> bool:
    from calib.pipeline import run_calibration

    print(f"\nspeed: {args.views} images of 1280x960, end to end (detector {args.method}), {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "images"
        folder.mkdir()
        render_set(folder, args.views, 7, max(2, args.jobs))
        totals = {}
        for jobs in (1, 2):
            t0 = time.perf_counter()
            run = run_calibration(folder, _config(args.method), jobs=jobs, out_dir=Path(tmp) / f"out{jobs}")
            totals[jobs] = time.perf_counter() - t0
            stages = ", ".join(f"{k} {v:.2f} s" for k, v in run.timings_s.items())
            per_image = sum(r.seconds for r in run.records) / len(run.records)
            print(f"--jobs {jobs}: total {totals[jobs]:.2f} s ({stages}); {per_image:.3f} s per image in the detector",
                  flush=True)
    faster = totals[2] < totals[1]
    print(f"--jobs 2 faster than --jobs 1: {'yes' if faster else 'NO'} ({totals[1] / totals[2]:.2f}x)")
    return faster


def main(argv=None) -> int:
    import logging

    logging.basicConfig(level=logging.ERROR, format="%(levelname)s: %(message)s")
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("parts", nargs="*", default=["all"], choices=("all", "synthetic", "real", "speed"),
                        help="which parts to run (default all)")
    parser.add_argument("--method", default="subpixel-edge", help="calib's detector method (default subpixel-edge)")
    parser.add_argument("--trials", type=int, default=10, help="synthetic sets (default 10)")
    parser.add_argument("--views", type=int, default=20, help="views per synthetic set (default 20)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--data", default=str(DEFAULT_DATA), help="real photo sets (default ../shared/data)")
    parser.add_argument("--real-models", default="5,8", help="distortion coefficient counts for 'real' (default 5,8)")
    args = parser.parse_args(argv)
    ok = True
    parts = {"synthetic", "real", "speed"} if "all" in args.parts else set(args.parts)
    if "synthetic" in parts:
        ok &= synthetic(args)
    if "real" in parts:
        ok &= real(args)
    if "speed" in parts:
        ok &= speed(args)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
