"""The drop-in against OpenCV, as a user swapping ``cv2.`` for ``calib.`` sees it.

    uv run python benchmarks/dropin.py [--data ../shared/data] [--views 12] [--out benchmarks/results/dropin.md]
                                       [--skip-noise]

For every real chessboard set in ``--data`` (each camera of a stereo pair on
its own) and for synthetic calibration sets (the default set of
:func:`calib.synth.render_calibration_set` and a wide-angle 11x8 set with
the board reaching the border), three corner sets from the same coarse
corners of ``cv2.findChessboardCorners`` go into ``cv2.calibrateCamera``
(5 coefficients): (a) ``calib.findChessboardCorners``, (b) ``cornerSubPix``
5x5, (c) ``cornerSubPix`` 11x11.  Printed per set: the views each method
kept, the leave-one-view-out hold-out RMS reprojection error (calibrate on
the other views, ``solvePnP`` on the held-out one with the intrinsics
fixed, RMS over all its corners; a gross corner error shows as a large
hold-out error), the target calib <= both, and the largest distance
between calib's corners and the better OpenCV refinement's (the one with
the lower hold-out error).  On the synthetic sets also every calib corner's
error against its Cramér-Rao bound (:func:`calib.crlb.crlb_for_synthetic`),
and on the single-image scenarios of :func:`calib.synth.make_scenario`
the corner RMS of the three.  Last, the time of
``calib.findChessboardCorners`` on a 24-MP uniform-noise image (OpenCV's
classic search on it runs for minutes, opencv#23558) and on a 24-MP board.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import time
from pathlib import Path

import cv2
import numpy as np

import calib
from calib.crlb import crlb_for_synthetic
from calib.synth import (
    SCENARIO_NAMES,
    WIDE_ANGLE_DIST,
    Board,
    Camera,
    make_scenario,
    render_calibration_set,
)

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "dropin.md"
DEFAULT_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
METHODS = ("calib", "cornerSubPix 5x5", "cornerSubPix 11x11")

REAL_SETS = {  # name: (folder, subfolder, patternSize)
    "bouguet left": ("opencv-bouguet-stereo-640x480", "left", (9, 6)),
    "bouguet right": ("opencv-bouguet-stereo-640x480", "right", (9, 6)),
    "udacity": ("udacity-carnd-camera_cal-1280x720", "images", (9, 6)),
    "southeastleo left": ("southeastleo-stereo-752x480", "left", (11, 8)),
    "southeastleo right": ("southeastleo-stereo-752x480", "right", (11, 8)),
}


def corners_three_ways(gray: np.ndarray, pattern_size) -> dict[str, np.ndarray | None] | None:
    """(N, 2) corners of each method from one image; None if OpenCV finds no board."""
    found, coarse = cv2.findChessboardCorners(gray, pattern_size, None, CLASSIC_FLAGS)
    if not found:
        return None
    ok, ours = calib.findChessboardCorners(gray, pattern_size)
    out: dict[str, np.ndarray | None] = {"calib": ours.reshape(-1, 2).astype(np.float64) if ok else None}
    for name, win in (("cornerSubPix 5x5", (5, 5)), ("cornerSubPix 11x11", (11, 11))):
        out[name] = cv2.cornerSubPix(gray, coarse.copy(), win, (-1, -1), SUBPIX_CRITERIA).reshape(-1, 2).astype(
            np.float64)
    return out


def holdout_errors(image_points: list[np.ndarray], object_points: np.ndarray, image_size) -> np.ndarray:
    """Leave-one-view-out RMS reprojection error of each view, pixels (``cv2.calibrateCamera``, 5 coefficients)."""
    obj = object_points.astype(np.float32)
    errs = []
    for i in range(len(image_points)):
        train = [q.astype(np.float32) for j, q in enumerate(image_points) if j != i]
        _, K, dist, _, _ = cv2.calibrateCamera([obj] * len(train), train, image_size, None, None)
        q = image_points[i]
        _, rvec, tvec = cv2.solvePnP(obj, q.astype(np.float32), K, dist)
        proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
        errs.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - q) ** 2, axis=1)))))
    return np.array(errs)


def compare_set(name: str, views: list[dict], object_points: np.ndarray, image_size) -> dict:
    """Hold-out errors of the three methods on one set and calib's largest distance to the better one."""
    row: dict = {"set": name, "views": len(views)}
    for m in METHODS:
        pts = [v[m] for v in views if v[m] is not None]
        row[f"{m} views"] = len(pts)
        row[m] = float(np.mean(holdout_errors(pts, object_points, image_size))) if len(pts) >= 4 else float("nan")
    better = min(METHODS[1:], key=lambda m: row[m])
    row["better"] = better
    dists = [np.linalg.norm(v["calib"] - v[better], axis=1).max() for v in views if v["calib"] is not None]
    row["max dist"] = float(max(dists)) if dists else float("nan")
    row["pass"] = bool(row["calib"] <= min(row[m] for m in METHODS[1:]))
    return row


def real_rows(data: Path) -> list[dict]:
    rows = []
    for name, (folder, sub, pattern) in REAL_SETS.items():
        paths = sorted((data / folder / sub).glob("*.jpg")) + sorted((data / folder / sub).glob("*.png"))
        if not paths:
            continue
        grays = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
        sizes = [g.shape for g in grays]
        common = max(set(sizes), key=sizes.count)  # udacity: two photos are 1281x721
        views = []
        for g in grays:
            if g.shape == common and (c := corners_three_ways(g, pattern)) is not None:
                views.append(c)
        rows.append(compare_set(name, views, calib.synth.board_object_points(pattern, 1.0),
                                (common[1], common[0])))
        print(_row_text(rows[-1]), flush=True)
    return rows


def synthetic_sets(n_views: int) -> dict[str, list]:
    wide = Camera.from_fov((1280, 960), 85.0, dist=WIDE_ANGLE_DIST, fx_over_fy=1.01, principal_offset=(3.7, -2.6))
    return {
        "synthetic default (9x6, k1 -0.30)": render_calibration_set(n_views, seed=11),
        "synthetic wide (11x8, k1 -0.40, to the border)": render_calibration_set(
            n_views, camera=wide, board=Board((11, 8), 25.0, margin=1.0), seed=12, fill_range=(0.6, 0.95),
            max_tilt_deg=40.0),
    }


def synthetic_rows(sets: dict[str, list]) -> tuple[list[dict], list[dict]]:
    rows, bounds = [], []
    for name, images in sets.items():
        views, ratios, coarse_err = [], [], []
        for s in images:
            c = corners_three_ways(s.image, s.pattern_size)
            if c is None:
                continue
            views.append(c)
            _, coarse = cv2.findChessboardCorners(s.image, s.pattern_size, None, CLASSIC_FLAGS)
            coarse_err.append(np.linalg.norm(calib.synth.match_to_truth(coarse.reshape(-1, 2), s.corners,
                                                                        s.pattern_size), axis=1).max())
            if c["calib"] is not None:
                e = np.linalg.norm(calib.synth.match_to_truth(c["calib"], s.corners, s.pattern_size), axis=1)
                ratios.append(e / crlb_for_synthetic(s))
        size = images[0].camera.image_size
        rows.append(compare_set(name, views, images[0].object_points, size))
        print(_row_text(rows[-1]), flush=True)
        r = np.concatenate(ratios) if ratios else np.array([np.nan])
        bounds.append({"set": name, "corners": r.size, "median": float(np.median(r)),
                       "p95": float(np.percentile(r, 95)), "max": float(r.max()),
                       "within 1.5": float(np.mean(r <= 1.5)), "coarse max": float(max(coarse_err))})
    return rows, bounds


def scenario_rows() -> list[dict]:
    rows = []
    for name in SCENARIO_NAMES:
        s = make_scenario(name, seed=0)
        c = corners_three_ways(s.image if s.image.ndim == 2 else cv2.cvtColor(s.image, cv2.COLOR_BGR2GRAY),
                               s.pattern_size)
        b = crlb_for_synthetic(s)
        row = {"scenario": name}
        for m in METHODS:
            if c is None or c[m] is None:
                row[m] = float("nan")
                continue
            e = np.linalg.norm(calib.synth.match_to_truth(c[m], s.corners, s.pattern_size), axis=1)
            row[m] = float(np.sqrt(np.mean(e**2)))
        row["crlb"] = float(np.sqrt(np.mean(b**2)))
        rows.append(row)
        print(row, flush=True)
    return rows


def timing_rows() -> list[dict]:
    rng = np.random.default_rng(0)
    rows = []
    noise = rng.integers(0, 256, (4000, 6000), dtype=np.uint8)
    for pattern in ((9, 6), (11, 8)):
        t0 = time.perf_counter()
        found, _ = calib.findChessboardCorners(noise, pattern)
        rows.append({"image": f"24 MP uniform noise, {pattern}", "found": found, "seconds": time.perf_counter() - t0})
        print(rows[-1], flush=True)
    s = make_scenario("5mp", seed=0)
    big = cv2.resize(s.image, (6000, 4500), interpolation=cv2.INTER_CUBIC)
    t0 = time.perf_counter()
    found, _ = calib.findChessboardCorners(big, s.pattern_size)
    rows.append({"image": "27 MP board (5mp scenario upscaled 2.3x), (9, 6)", "found": found,
                 "seconds": time.perf_counter() - t0})
    print(rows[-1], flush=True)
    return rows


def _row_text(r: dict) -> str:
    cells = " ".join(f"{m} {r[m]:.4f} ({r[m + ' views']})" for m in METHODS)
    return f"{r['set']}: {cells}; max |calib - {r['better']}| {r['max dist']:.2f} px; {'PASS' if r['pass'] else 'FAIL'}"


def write_markdown(path: Path, rows, bounds, scen, timing, seconds: float, command: str) -> None:
    lines = [
        "# The drop-in against OpenCV",
        "",
        f"Generated {datetime.datetime.now().isoformat(timespec='seconds')} by `{command}` "
        f"(OpenCV {cv2.__version__}, numpy {np.__version__}, Python {platform.python_version()}; "
        f"{seconds:.0f} s).  See docs/benchmarks.md.",
        "",
        "## Hold-out error of cv2.calibrateCamera (5 coefficients) on each method's corners",
        "",
        "Leave-one-view-out RMS reprojection error, mean over views, pixels; (views kept).  "
        "calib's views are those where `calib.findChessboardCorners` returned True.  "
        "Max distance: largest |calib - better OpenCV refinement| over all corners of the set.",
        "",
        "| set | calib | cornerSubPix 5x5 | cornerSubPix 11x11 | calib <= both | max distance (px) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = " | ".join(f"{r[m]:.4f} ({r[m + ' views']})" for m in METHODS)
        lines.append(f"| {r['set']} | {cells} | {'PASS' if r['pass'] else 'FAIL'} | "
                     f"{r['max dist']:.2f} (vs {r['better']}) |")
    lines += ["", "## Synthetic sets: calib corner error / its CRLB", "",
              "Per corner |error| / bound (bound = RMS radial CRLB, so a corner at the bound has a ratio "
              "near 1 on average and above 1 about a third of the time).  Coarse max: largest distance "
              "of OpenCV's coarse corner from the truth.", "",
              "| set | corners | median | p95 | max | share <= 1.5 | coarse max (px) |", "|---|---|---|---|---|---|---|"]
    for b in bounds:
        lines.append(f"| {b['set']} | {b['corners']} | {b['median']:.2f} | {b['p95']:.2f} | {b['max']:.2f} | "
                     f"{b['within 1.5']:.2f} | {b['coarse max']:.2f} |")
    lines += ["", "## Single-image scenarios (seed 0): corner RMS vs truth, pixels", "",
              "| scenario | calib | cornerSubPix 5x5 | cornerSubPix 11x11 | CRLB |", "|---|---|---|---|---|"]
    for r in scen:
        lines.append(f"| {r['scenario']} | " + " | ".join(f"{r[m]:.4f}" for m in METHODS) + f" | {r['crlb']:.4f} |")
    lines += ["", "## Time of calib.findChessboardCorners on large images", "", "| image | found | seconds |",
              "|---|---|---|"]
    for t in timing:
        lines.append(f"| {t['image']} | {t['found']} | {t['seconds']:.2f} |")
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--views", type=int, default=12)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--skip-noise", action="store_true", help="skip the 24-MP timing")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    rows = real_rows(args.data) if args.data.is_dir() else []
    syn_rows, bounds = synthetic_rows(synthetic_sets(args.views))
    rows += syn_rows
    for b in bounds:
        print(b, flush=True)
    scen = scenario_rows()
    timing = [] if args.skip_noise else timing_rows()
    command = "uv run python benchmarks/dropin.py" + (" " + " ".join(argv) if argv else "")
    write_markdown(args.out, rows, bounds, scen, timing, time.perf_counter() - t0, command)
    print(f"written {args.out}")
    return 0 if all(r["pass"] for r in rows) else 1


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
