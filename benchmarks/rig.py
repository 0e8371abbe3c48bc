"""Rig benchmarks: calib's pipeline against the OpenCV-only pipeline, on a synthetic rig and on real stereo pairs.

Two parts (run both, or name one)::

    uv run python benchmarks/rig.py synthetic [--trials 3] [--frames 16] [--jobs 2]
    uv run python benchmarks/rig.py real      [--data ../shared/data] [--jobs 2] [--sets bouguet southeastleo]
    ... [--pipelines opencv mrcal]    # calib's backends to run; OpenCV-only always runs
    ... [--coefficients 5|8]          # one model for every pipeline (default: each backend's own)

synthetic
    Renders ``--frames`` frames of the demo rig (:func:`calib.demo_stereo.demo_rig`:
    two 960x720 cameras of different intrinsics and barrel distortion, 120 mm
    apart, turned 3 deg; 9x6 board of 25 mm squares; blur 1 px, noise 2 grey
    levels) per trial, and solves it with

    * calib: subpixel-edge corners, default outlier rejection, the OpenCV
      backend (5 coefficients) and the mrcal backend (LENSMODEL_OPENCV8),
      each its default model;
    * OpenCV-only: ``findChessboardCorners`` + ``cornerSubPix`` ->
      ``calibrateCamera`` -> ``stereoCalibrate``, no outlier rejection;

    and prints the error of T (|T - T_true|, mm) and of R (angle of
    R R_true^T, arc-seconds), RMS over the trials.  The issue's bar: calib's
    errors <= 0.5 x the OpenCV-only pipeline's.

real
    On each stereo set (``opencv-bouguet-stereo-640x480``, 30 mm squares;
    ``southeastleo-stereo-752x480``, square size unknown, so 1 "mm" = one
    square): the baseline with its 1-sigma, and the leave-one-pair-out
    epipolar error (each pair held out of both cameras' calibrations and
    the rig solve, then its corners' RMS distance to their epipolar lines,
    rectified px), RMS over the pairs.  The bar: calib's <= 0.6 x OpenCV-only's.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data"
STEREO_SETS = {
    "bouguet": ("opencv-bouguet-stereo-640x480", (9, 6), "30 mm"),
    "southeastleo": ("southeastleo-stereo-752x480", (11, 8), "1 mm"),
}
PIPELINES = {
    # name: (detector method, backend, outlier rejection)
    "calib (opencv backend)": ("subpixel-edge", "opencv", True),
    "calib (mrcal backend)": ("subpixel-edge", "mrcal", True),
    "OpenCV-only": ("opencv", "opencv", False),
}


COEFFICIENTS: int | None = None
"""--coefficients: every pipeline's model; None = each backend's default."""


def _config(method: str, backend: str, outliers: bool, pattern=(9, 6), square="25 mm"):
    """Each pipeline's default model (5 coefficients with OpenCV, LENSMODEL_OPENCV8 with mrcal), or --coefficients."""
    from calib.config import parse_config

    calibration: dict = {"backend": backend, "outliers": {"enabled": outliers}}
    if COEFFICIENTS is not None:
        calibration["coefficients"] = COEFFICIENTS
    return parse_config({"board": {"pattern": list(pattern), "square_size": square},
                         "detector": {"method": method}, "calibration": calibration, "output": {"formats": []}})


def synthetic(trials: int, frames: int, jobs: int, pipelines: list[str]) -> None:
    from calib.demo_stereo import demo_rig, render_rig, rig_errors, rig_poses
    from calib.rig import run_rig_calibration
    from calib.synth import Board

    truth = demo_rig()
    board = Board((9, 6), 25.0, margin=1.0)
    errors: dict[str, list[dict[str, float]]] = {name: [] for name in PIPELINES
                                                 if name in pipelines or name == "OpenCV-only"}
    for trial in range(trials):
        with tempfile.TemporaryDirectory(prefix="calib-rig-bench-") as tmp:
            poses = rig_poses(truth, board, frames, seed=100 + trial)
            left, right = render_rig(tmp, truth, board, poses, seed=100 + trial, jobs=jobs)
            for name in errors:
                method, backend, outliers = PIPELINES[name]
                run = run_rig_calibration([("left", left), ("right", right)],
                                          _config(method, backend, outliers), jobs=jobs)
                e = rig_errors(run, truth)
                errors[name].append(e)
                print(f"trial {trial}: {name:24s} T error {e['T_mm']:.4f} mm, R error {e['R_arcsec']:.2f} arcsec",
                      flush=True)
    print(f"\nsynthetic rig, {trials} trials x {frames} frames (RMS over trials):")
    ref = errors["OpenCV-only"]
    ref_t = float(np.sqrt(np.mean([e["T_mm"] ** 2 for e in ref])))
    ref_r = float(np.sqrt(np.mean([e["R_arcsec"] ** 2 for e in ref])))
    for name, es in errors.items():
        t = float(np.sqrt(np.mean([e["T_mm"] ** 2 for e in es])))
        r = float(np.sqrt(np.mean([e["R_arcsec"] ** 2 for e in es])))
        print(f"  {name:24s} T {t:.4f} mm ({t / ref_t:.2f} x OpenCV-only), R {r:.2f} arcsec ({r / ref_r:.2f} x)")


def real(data: Path, jobs: int, sets: list[str], pipelines: list[str]) -> None:
    from calib.calibrate.rig import leave_one_frame_out
    from calib.rig import run_rig_calibration

    for set_name, (folder, pattern, square) in STEREO_SETS.items():
        if set_name not in sets:
            continue
        root = data / folder
        if not (root / "left").is_dir():
            print(f"{set_name}: {root} not found, skipped")
            continue
        results = {}
        for name, (method, backend, outliers) in PIPELINES.items():
            if name not in pipelines and name != "OpenCV-only":
                continue
            t0 = time.perf_counter()
            cfg = _config(method, backend, outliers, pattern, square)
            run = run_rig_calibration([("left", root / "left"), ("right", root / "right")], cfg, jobs=jobs)
            held = leave_one_frame_out(run.observations, "right", config=cfg.calibration)
            inside = run.epipolar_px["right"]
            b, sb = run.rig.baseline("right")
            loo = float(np.sqrt(np.mean(np.square(list(held.values())))))
            results[name] = loo
            print(f"{set_name}: {name:24s} baseline {b:.3f} +- {sb:.3f} {cfg.board.unit}, epipolar RMS in-sample "
                  f"{np.sqrt(np.mean(np.square(list(inside.values())))):.4f} px, leave-one-pair-out {loo:.4f} px "
                  f"({len(held)} pairs; {time.perf_counter() - t0:.0f} s)", flush=True)
        for name, loo in results.items():
            print(f"  {set_name}: {name:24s} {loo / results['OpenCV-only']:.2f} x OpenCV-only")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("part", nargs="?", choices=("synthetic", "real"), default=None)
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--frames", type=int, default=16)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--sets", nargs="+", choices=tuple(STEREO_SETS), default=list(STEREO_SETS))
    parser.add_argument("--pipelines", nargs="+", choices=("opencv", "mrcal"), default=["opencv", "mrcal"],
                        help="calib's backends to run (OpenCV-only always runs)")
    parser.add_argument("--coefficients", type=int, choices=(5, 8), default=None,
                        help="every pipeline's number of distortion coefficients (default: each backend's own)")
    args = parser.parse_args(argv)
    global COEFFICIENTS
    COEFFICIENTS = args.coefficients
    pipelines = [f"calib ({p} backend)" for p in args.pipelines]
    if args.part in (None, "synthetic"):
        synthetic(args.trials, args.frames, args.jobs, pipelines)
    if args.part in (None, "real"):
        real(args.data, args.jobs, args.sets, pipelines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
