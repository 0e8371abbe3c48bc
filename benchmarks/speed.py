"""Speed of calib.findChessboardCorners against cv2.findChessboardCorners + cv2.cornerSubPix.

Both pipelines run in the same process on the same synthetic images of about
0.7, 5 and 13 megapixels (a 9x6 board rendered by :mod:`calib.synth`, blur
1 px, noise 2 levels), alternating call by call so that both see the same
machine state.  Reported: the median wall time per image over ``--repeats``
runs after one warm-up run, and the refinement alone per corner
(``calib.refine_corners`` against ``cv2.cornerSubPix`` with an 11x11 window,
both from the same coarse corners), with PASS/FAIL against the targets
(calib at most 2x OpenCV's time at 0.7 MP, 1.2x at 5 and 13 MP).

Rendered images are cached as PNG in ``benchmarks/.cache/`` (not in git).

Usage::

    uv run python benchmarks/speed.py
    uv run python benchmarks/speed.py --sizes 0.7MP --repeats 15 --out benchmarks/results/speed.md
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

import calib

HERE = Path(__file__).resolve().parent
CACHE = HERE / ".cache"
DEFAULT_OUT = HERE / "results" / "speed.md"
PATTERN = (9, 6)
SUBPIX_WINDOW = (5, 5)  # half size, i.e. an 11x11 window
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
RENDER_VERSION = 1  # bump when the render parameters below change (invalidates the cache)

# label -> (width, height, target ratio calib / OpenCV)
SIZES: dict[str, tuple[int, int, float]] = {
    "0.7MP": (1024, 680, 2.0),
    "5MP": (2592, 1944, 1.2),
    "13MP": (4208, 3120, 1.2),
}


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog="example: uv run python benchmarks/speed.py --sizes 0.7MP 5MP --repeats 9")
    parser.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES), metavar="SIZE",
                        help=f"image sizes (default: {' '.join(SIZES)})")
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per measurement (default 7)")
    parser.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads (default: OpenCV's)")
    parser.add_argument("--out", nargs="?", const=DEFAULT_OUT, type=Path, default=None,
                        help=f"also write the markdown here (default when given without a value: {DEFAULT_OUT})")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1; got {args.repeats}")
    if args.threads is not None:
        cv2.setNumThreads(args.threads)

    run_calib, calib_name = calib_pipeline()
    rows, all_ok = [], True
    for label in tqdm(args.sizes, file=sys.stderr, unit="size"):
        width, height, target = SIZES[label]
        image = load_image(label)
        found_cv, coarse = cv2.findChessboardCorners(image, PATTERN)
        found_calib, _ = run_calib(image)
        t_calib, t_cv = time_pair(lambda: run_calib(image), lambda: opencv_pipeline(image), args.repeats)
        if found_cv:
            coarse64 = coarse.reshape(-1, 2).astype(np.float64)
            coarse32 = coarse.reshape(-1, 1, 2)
            r_calib, r_cv = time_pair(
                lambda: calib.refine_corners(image, coarse64, pattern_size=PATTERN),
                lambda: cv2.cornerSubPix(image, coarse32.copy(), SUBPIX_WINDOW, (-1, -1), SUBPIX_CRITERIA),
                args.repeats,
            )
            n = len(coarse64)
            refine = (1e6 * r_calib / n, 1e6 * r_cv / n)
        else:
            refine = (np.nan, np.nan)
        ratio = t_calib / t_cv
        ok = bool(ratio <= target) and bool(found_calib) == bool(found_cv)
        all_ok &= ok
        rows.append(
            f"| {label} ({width}x{height}) | {1e3 * t_calib:.1f} | {1e3 * t_cv:.1f} | {ratio:.2f} | <= {target:g} | "
            f"{'PASS' if ok else 'FAIL'} | {refine[0]:.1f} | {refine[1]:.1f} | {refine[0] / refine[1]:.1f} | "
            f"{'yes' if found_calib else 'NO'} / {'yes' if found_cv else 'NO'} |"
        )

    text = "\n".join([
        "# Detection speed",
        "",
        f"Generated {datetime.datetime.now().isoformat(timespec='seconds')} by `benchmarks/speed.py` "
        f"(commit {_git_describe()}; OpenCV {cv2.__version__} with {cv2.getNumThreads()} threads, "
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}).  calib: {calib_name}; OpenCV: "
        "cv2.findChessboardCorners + cv2.cornerSubPix(winSize=(5,5), i.e. 11x11).  Median of "
        f"{args.repeats} runs after a warm-up, the two alternating.",
        "",
        "| image | calib (ms) | OpenCV (ms) | calib / OpenCV | target | verdict | refine_corners (us/corner) | "
        "cornerSubPix (us/corner) | refine ratio | board found calib / OpenCV |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *rows,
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
