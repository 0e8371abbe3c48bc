"""Speed of calib.findChessboardCorners against OpenCV's two detectors.

The three pipelines run in the same process on the same synthetic images of
about 0.7, 5 and 13 megapixels (a 9x6 board rendered by :mod:`calib.synth`,
blur 1 px, noise 2 levels), alternating call by call so that all see the
same machine state: calib, OpenCV classic (``cv2.findChessboardCorners`` +
``cv2.cornerSubPix`` 11x11) and ``cv2.findChessboardCornersSB`` with
``CALIB_CB_ACCURACY``, the last two swapping places every other round so that
each follows each of the others as often (:func:`time_many`).  Reported: the median wall time per image over
``--repeats`` runs after one warm-up run, the refinement alone per corner
(``calib.refine_corners`` against ``cv2.cornerSubPix`` 11x11, both from the
same coarse corners), and PASS/FAIL against issue 9's targets: calib at most
3x classic at 0.7 MP and 1.5x at 5 and 13 MP, faster than SB at every size,
``refine_corners`` at most 100 us per corner at 0.7 MP.  Last, the first call
in a fresh process (``import calib`` + loading the compiled kernels + one
0.7 MP image), target 2 s.

Rendered images are cached as PNG in ``benchmarks/.cache/`` (not in git).

Usage::

    uv run python benchmarks/speed.py
    uv run python benchmarks/speed.py --sizes 0.7MP --repeats 15
    uv run python benchmarks/speed.py --processes 5 --out    # benchmarks/results/speed.md

With ``--processes N`` the measurements run in N fresh interpreters, one
after the other, and each number is reported as the median over them (the
ratio calib / classic: the median of the processes' ratios), every
process's ratio listed below the table: two processes measuring the same
code differ far more than two runs in one process.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from unittest import mock

import cv2
import numpy as np
from tqdm import tqdm

import calib
import calib.compat
import calib.refine.junction
from calib.detect import find_board

HERE = Path(__file__).resolve().parent
CACHE = HERE / ".cache"
DEFAULT_OUT = HERE / "results" / "speed.md"
PATTERN = (9, 6)
SUBPIX_WINDOW = (5, 5)  # half size, i.e. an 11x11 window
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
RENDER_VERSION = 1  # bump when the render parameters below change (invalidates the cache)

# label -> (width, height, target ratio calib / OpenCV classic)
SIZES: dict[str, tuple[int, int, float]] = {
    "0.7MP": (1024, 680, 3.0),
    "5MP": (2592, 1944, 1.5),
    "13MP": (4208, 3120, 1.5),
}
REFINE_TARGET_US = 100.0  # refine_corners per corner at 0.7 MP
FIRST_CALL_TARGET_S = 2.0


def render(width: int, height: int):
    """A 9x6 board filling ~60% of the width, tilted 20 deg, blur 1 px, noise 2 levels (uint8)."""
    from calib.synth import Board, Camera, pose_looking_at, render_board

    camera = Camera.from_fov((width, height), 60.0, dist=(-0.05, 0.01, 0.0, 0.0))
    board = Board(PATTERN, 25.0, margin=1.0)
    width_board = board.square_size * (PATTERN[0] + 1 + 2 * board.margin)
    distance = camera.K[0, 0] * width_board / (0.6 * width)
    rvec, tvec = pose_looking_at(board, camera, distance=distance, tilt_deg=20.0, tilt_axis_deg=30.0, roll_deg=5.0)
    return render_board(camera, rvec, tvec, board, blur_sigma=1.0, noise_sigma=2.0, rng=0).image


def load_image(label: str) -> np.ndarray:
    width, height, _ = SIZES[label]
    path = CACHE / f"speed_{width}x{height}_v{RENDER_VERSION}.png"
    if path.exists():
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is not None and image.shape == (height, width):
            return image
    image = render(width, height)
    CACHE.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=CACHE, suffix=".png")
    os.close(fd)
    cv2.imwrite(tmp, image)
    os.replace(tmp, path)
    return image


def opencv_pipeline(image: np.ndarray):
    found, corners = cv2.findChessboardCorners(image, PATTERN)
    if found:
        corners = cv2.cornerSubPix(image, corners, SUBPIX_WINDOW, (-1, -1), SUBPIX_CRITERIA)
    return found, corners


def sb_pipeline(image: np.ndarray):
    return cv2.findChessboardCornersSB(image, PATTERN, flags=cv2.CALIB_CB_ACCURACY)


def first_call_seconds(label: str) -> tuple[float, float]:
    """Wall and CPU seconds of a fresh interpreter's import of calib and first detection on the cached image.

    The CPU time (all threads of the process) is what the call costs on an idle machine; the wall time
    also holds the waits for the other processes of a busy one.
    """
    path = CACHE / f"speed_{SIZES[label][0]}x{SIZES[label][1]}_v{RENDER_VERSION}.png"
    code = ("import time; t0, c0 = time.perf_counter(), time.process_time(); import cv2, calib; "
            f"image = cv2.imread({str(path)!r}, cv2.IMREAD_UNCHANGED); "
            f"calib.findChessboardCorners(image, {PATTERN}); "
            "print(time.perf_counter() - t0, time.process_time() - c0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    wall, cpu = out.stdout.strip().splitlines()[-1].split()
    return float(wall), float(cpu)


CLOCK: Callable[[], float] = time.perf_counter  # time.process_time with --cpu


def time_many(fns: list[Callable], repeats: int) -> list[float]:
    """Median seconds of each function, called in turn, after one warm-up call of each.

    Every other round the functions after the first run in reverse order
    (a, b, c, then a, c, b), so that each follows each of the others as
    often: a function runs slower after one that leaves the caches cold
    (at 0.7 MP the drop-in took 7.5 ms after SB's 146 ms, 6.5 after the
    classic pair; the classic pair 1.9 and 1.8), and in a fixed order the
    drop-in had always followed SB.
    """
    for f in fns:
        f()
    times: list[list[float]] = [[] for _ in fns]
    order = list(range(len(fns)))
    for i in range(repeats):
        for k in (order if i % 2 == 0 else order[:1] + order[:0:-1]):
            t0 = CLOCK()
            fns[k]()
            times[k].append(CLOCK() - t0)
    return [statistics.median(t) for t in times]


def calib_pipeline() -> tuple[Callable, str]:
    """``calib.findChessboardCorners``, or a stand-in while it does not exist."""
    drop_in = getattr(calib, "findChessboardCorners", None)
    if drop_in is not None:
        return (lambda image: drop_in(image, PATTERN)), "calib.findChessboardCorners"

    def placeholder(image):  # cv2's board search + calib's refiner
        found, corners = cv2.findChessboardCorners(image, PATTERN)
        if found:
            corners = calib.refine_corners(image, corners.reshape(-1, 2), pattern_size=PATTERN).corners
        return found, corners

    return placeholder, "placeholder (cv2 board search + calib.refine_corners)"


class DropInParts:
    """The board search's and ``refine_corners``' share of each ``calib.findChessboardCorners`` call.

    ``calib.compat``'s two names are wrapped by timers (of `CLOCK`) while a
    call runs, so the parts come from the same calls as the total: the rest
    (total - search - refine: the grey view, the float32 copy, the fallback,
    Python) is what the drop-in adds itself.  Timing the parts in calls of
    their own instead gives a "rest" that is mostly the difference of the
    machine state (caches after SB's seconds of work, the thread count)
    between two sets of calls: 2-3 ms CPU at every size, where the drop-in
    adds 0.1-0.2 ms.
    """

    def __init__(self, drop_in: Callable):
        self.drop_in = drop_in
        self.parts: list[tuple[float, float, float]] = []  # per call: total, board search, refine_corners

    def __call__(self, image):
        spent = {"search": 0.0, "refine": 0.0}

        def timed(key, fn):
            def run(*args, **kwargs):
                t0 = CLOCK()
                try:
                    return fn(*args, **kwargs)
                finally:
                    spent[key] += CLOCK() - t0
            return run

        with mock.patch.object(calib.compat, "find_board", timed("search", calib.compat.find_board)), \
                mock.patch.object(calib.compat, "refine_corners", timed("refine", calib.compat.refine_corners)):
            t0 = CLOCK()
            out = self.drop_in(image)
            self.parts.append((CLOCK() - t0, spent["search"], spent["refine"]))
        return out

    def medians(self) -> tuple[float, float, float]:
        """Median seconds of the board search, of refine_corners and of the rest, over the calls so far."""
        return (statistics.median(p[1] for p in self.parts), statistics.median(p[2] for p in self.parts),
                statistics.median(p[0] - p[1] - p[2] for p in self.parts))


def time_pair(f_a: Callable, f_b: Callable, repeats: int) -> tuple[float, float]:
    """Median seconds of f_a() and f_b(), alternating, after one warm-up call of each."""
    f_a(), f_b()
    t_a, t_b = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f_a()
        t1 = time.perf_counter()
        f_b()
        t2 = time.perf_counter()
        t_a.append(t1 - t0)
        t_b.append(t2 - t1)
    return statistics.median(t_a), statistics.median(t_b)


def _git_describe() -> str:
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE.parent, capture_output=True,
                                text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "calib"], cwd=HERE.parent,
                               capture_output=True, text=True, check=True).stdout.strip()
        return commit + (" (calib/ modified)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def measure_size(label: str, run_calib: Callable, calib_name: str, repeats: int) -> dict:
    """The measurements of one image size in this process: seconds, microseconds per corner, boards found."""
    image = load_image(label)
    found_cv, coarse = cv2.findChessboardCorners(image, PATTERN)
    found_calib, _ = run_calib(image)
    found_sb, _ = sb_pipeline(image)
    parts = DropInParts(run_calib)
    t_calib, t_cv, t_sb = time_many([lambda: parts(image), lambda: opencv_pipeline(image),
                                     lambda: sb_pipeline(image)], repeats)
    in_search, in_refine, in_rest = parts.medians() if calib_name == "calib.findChessboardCorners" else \
        (np.nan, np.nan, np.nan)
    # the board search alone: calib's (on a downscaled copy above COARSE_MAX_SIDE, then brought back
    # to full resolution) against OpenCV's on the full image
    c_calib, c_cv = time_many([lambda: find_board(image, PATTERN), lambda: cv2.findChessboardCorners(image, PATTERN)],
                              repeats)
    if found_cv:
        coarse64 = coarse.reshape(-1, 2).astype(np.float64)
        coarse32 = coarse.reshape(-1, 1, 2)
        r_calib, r_cv = time_many([
            lambda: calib.refine_corners(image, coarse64, pattern_size=PATTERN),
            lambda: cv2.cornerSubPix(image, coarse32.copy(), SUBPIX_WINDOW, (-1, -1), SUBPIX_CRITERIA),
        ], repeats)
        n = len(coarse64)
        refine_us, subpix_us = 1e6 * r_calib / n, 1e6 * r_cv / n
    else:
        refine_us = subpix_us = np.nan
        n = 0
    return {"t_calib": t_calib, "t_cv": t_cv, "t_sb": t_sb, "ratio": t_calib / t_cv, "in_search": in_search,
            "in_refine": in_refine, "in_rest": in_rest, "c_calib": c_calib, "c_cv": c_cv, "refine_us": refine_us,
            "subpix_us": subpix_us, "n": n, "found_calib": bool(found_calib), "found_cv": bool(found_cv),
            "found_sb": bool(found_sb)}


def median_of_processes(runs: list[dict]) -> dict:
    """Each number's median over the processes' measurements of one size (the ratio: of their ratios)."""
    out = {}
    for key, value in runs[0].items():
        if isinstance(value, bool):
            out[key] = all(r[key] for r in runs)
        else:
            out[key] = statistics.median(float(r[key]) for r in runs)
    return out


def _per_process(label: str, runs: list[dict]) -> str:
    """``label: ratio, ratio, ... (us, us, ...)``: each process's calib / classic and refine_corners per corner."""
    ratios = ", ".join(f"{r['ratio']:.2f}" for r in runs)
    per_corner = ", ".join(f"{r['refine_us']:.0f}" for r in runs)
    return f"{label}: {ratios} ({per_corner})"


def _measure_in_children(args, label_order: list[str]) -> dict[str, list[dict]]:
    """`measure_size` of every size in each of ``args.processes`` fresh interpreters, one after the other."""
    runs: dict[str, list[dict]] = {label: [] for label in label_order}
    command = [sys.executable, str(Path(__file__).resolve()), "--child", "--sizes", *label_order,
               "--repeats", str(args.repeats)]
    if args.cpu:
        command.append("--cpu")
    if args.threads is not None:
        command += ["--threads", str(args.threads)]
    for _ in tqdm(range(args.processes), file=sys.stderr, unit="process"):
        out = subprocess.run(command, capture_output=True, text=True, check=True)
        for line in out.stdout.splitlines():
            record = json.loads(line)
            runs[record.pop("label")].append(record)
    return runs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog="example: uv run python benchmarks/speed.py --sizes 0.7MP 5MP --repeats 9")
    parser.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES), metavar="SIZE",
                        help=f"image sizes (default: {' '.join(SIZES)})")
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per measurement (default 7)")
    parser.add_argument("--processes", type=int, default=1,
                        help="measure in this many fresh processes, one after the other, and report each number's "
                             "median over them with the range of the ratios (default 1: in this process)")
    parser.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads (default: OpenCV's)")
    parser.add_argument("--cpu", action="store_true",
                        help="time the process's CPU seconds instead of wall time, every library on one thread "
                             "(cv2, numba, BLAS): robust to the other jobs of a shared machine")
    parser.add_argument("--out", nargs="?", const=DEFAULT_OUT, type=Path, default=None,
                        help=f"also write the markdown here (default when given without a value: {DEFAULT_OUT})")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)  # one process of --processes
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1; got {args.repeats}")
    if args.processes < 1:
        parser.error(f"--processes must be >= 1; got {args.processes}")
    global CLOCK
    if args.cpu:
        from threadpoolctl import threadpool_limits

        CLOCK = time.process_time
        args.threads = 1
        os.environ["NUMBA_NUM_THREADS"] = "1"  # before calib loads numba
        threadpool_limits(1)
    if args.threads is not None:
        cv2.setNumThreads(args.threads)

    run_calib, calib_name = calib_pipeline()
    if args.child:
        for label in args.sizes:
            print(json.dumps({"label": label, **measure_size(label, run_calib, calib_name, args.repeats)}), flush=True)
        return 0
    if args.processes > 1:
        for label in args.sizes:
            load_image(label)  # rendered once, before the children read the cache
        runs = _measure_in_children(args, args.sizes)
    else:
        runs = {label: [measure_size(label, run_calib, calib_name, args.repeats)]
                for label in tqdm(args.sizes, file=sys.stderr, unit="size")}
    rows, all_ok = [], True
    for label in args.sizes:
        width, height, target = SIZES[label]
        m = median_of_processes(runs[label])
        refine_ok = label != "0.7MP" or bool(m["refine_us"] <= REFINE_TARGET_US)
        ok = bool(m["ratio"] <= target) and m["t_calib"] < m["t_sb"] and refine_ok and m["found_calib"] == m["found_cv"]
        all_ok &= ok
        rows.append(
            f"| {label} ({width}x{height}) | {1e3 * m['t_calib']:.1f} | {1e3 * m['t_cv']:.1f} | {1e3 * m['t_sb']:.1f} | "
            f"{m['ratio']:.2f} (<= {target:g}) | {m['t_calib'] / m['t_sb']:.2f} (< 1) | {m['refine_us']:.0f}"
            f"{' (<= 100)' if label == '0.7MP' else ''} | {m['subpix_us']:.1f} | "
            f"{1e3 * m['c_calib']:.1f} / {1e3 * m['refine_us'] * m['n'] / 1e6:.1f} | "
            f"{1e3 * m['in_search']:.1f} / {1e3 * m['in_refine']:.1f} / {1e3 * m['in_rest']:.2f} | "
            f"{1e3 * m['c_cv']:.1f} | {'PASS' if ok else 'FAIL'} | "
            f"{'yes' if m['found_calib'] else 'NO'} / {'yes' if m['found_cv'] else 'NO'} / "
            f"{'yes' if m['found_sb'] else 'NO'} |"
        )
    first = [first_call_seconds(args.sizes[0]) for _ in range(5)]
    first_s = statistics.median(w for w, _ in first)
    first_cpu = statistics.median(c for _, c in first)
    all_ok &= first_s <= FIRST_CALL_TARGET_S

    if args.processes > 1:
        spread = ["", "Per process, in the order run (calib / classic, and refine_corners in us/corner): "
                  + "; ".join(_per_process(label, runs[label]) for label in args.sizes) + "."]
        measured = (f"Each number is the median over {args.processes} fresh processes run one after the other (the "
                    "ratio: of the processes' ratios), each the median of ")
    else:
        spread = []
        measured = "Median of "
    text = "\n".join([
        "# Detection speed",
        "",
        f"Generated {datetime.datetime.now().isoformat(timespec='seconds')} by `benchmarks/speed.py` "
        f"(commit {_git_describe()}; OpenCV {cv2.__version__} with {cv2.getNumThreads()} threads, "
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}).  calib: {calib_name} "
        f"(junction backend {getattr(calib.refine.junction, 'BACKEND', 'numpy')}); classic: cv2.findChessboardCorners + "
        "cv2.cornerSubPix(winSize=(5,5), i.e. 11x11); SB: cv2.findChessboardCornersSB(CALIB_CB_ACCURACY).  "
        f"{measured}{args.repeats} runs after a warm-up, the three alternating (calib, classic, SB, then calib, SB, "
        "classic: each follows each of the others as often); the board searches "
        "(calib.detect.find_board, cv2.findChessboardCorners) and the refinements timed alone the same way; "
        "inside calib: the board search, refine_corners and the rest (grey view, copies, fallback) of the "
        "same calib calls (`DropInParts`); "
        + ("**CPU time** of the process, every library on one thread (`--cpu`)." if args.cpu else "wall time.")
        + f"  Load average at the end: {', '.join(f'{v:.1f}' for v in os.getloadavg())}.",
        "",
        "| image | calib (ms) | classic (ms) | SB (ms) | calib / classic | calib / SB | "
        "refine_corners (us/corner) | cornerSubPix (us/corner) | calib board search / refine_corners, alone (ms) | "
        "inside calib: board search / refine_corners / rest (ms) | "
        "classic board search (ms) | verdict | board found calib / classic / SB |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        *spread,
        "",
        f"First call in a fresh process (import calib + compiled kernels from the cache + one {args.sizes[0]} "
        f"image), median of 5: {first_s:.2f} s wall (target <= {FIRST_CALL_TARGET_S:g} s), {first_cpu:.2f} s CPU "
        f"(runs, wall/CPU: {', '.join(f'{w:.2f}/{c:.2f}' for w, c in first)}).",
        "",
        f"Overall: **{'PASS' if all_ok else 'FAIL'}**",
        "",
    ])
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=args.out.parent, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, args.out)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
