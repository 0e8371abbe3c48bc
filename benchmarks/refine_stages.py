"""CPU time per corner of the stages of ``calib.refine_corners``, side by side in one process.

On the images of ``benchmarks/speed.py`` (0.7, 5 and 13 MP, cached in
``benchmarks/.cache/``), every library on one thread, median of
``--repeats`` alternating runs after a warm-up:

- the edge stage (``refine_by_edges`` with the options and radius that
  seed the junction fit) by the compiled kernels and by the numpy reference;
- ``refine_corners`` reading the uint8 image in place and, as before, from a
  float64 copy of the whole image;
- the shares of ``refine_corners`` (wrapped timers, the same calls): the
  junction fit (``fit_junctions``, pixel selection included), of which the
  junction pixel selection; the edge stage; the grid line curvature and the
  grid checks (``grid_line_curvature``, ``curvature_per_edge``,
  ``grid_disagreement``, ``local_square_size``); the rest (the re-location's
  ``cornerSubPix``, the checks, the result, Python overhead).

Usage::

    uv run python benchmarks/refine_stages.py [--sizes 0.7MP 13MP] [--repeats 7]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before calib loads numba

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

import calib  # noqa: E402
import calib.refine.corners as corners_module  # noqa: E402
import calib.refine.junction_select_kernel as select_kernel_module  # noqa: E402
from calib._image import as_gray_float, gray_in_place  # noqa: E402
from calib.refine.edge_method import IMPROVED, refine_by_edges  # noqa: E402
from calib.refine.grid import window_radius  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import speed  # noqa: E402


def medians(fns: dict[str, Callable], repeats: int) -> dict[str, float]:
    """Median CPU seconds of each function, called in turn, after one warm-up call of each."""
    for f in fns.values():
        f()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            t0 = time.process_time()
            f()
            times[k].append(time.process_time() - t0)
    return {k: statistics.median(t) for k, t in times.items()}


# (module, function name, stage): the functions refine_corners calls, wrapped by a CPU timer in stage_shares
_STAGES = [
    (corners_module, "fit_junctions", "junction"),
    (select_kernel_module, "select_pixels", "selection"),
    (corners_module, "refine_by_edges", "edge"),
    (corners_module, "grid_line_curvature", "grid"),
    (corners_module, "curvature_per_edge", "grid"),
    (corners_module, "grid_disagreement", "grid"),
    (corners_module, "local_square_size", "grid"),
]


def stage_shares(run: Callable, k: int) -> dict[str, float]:
    """Fractions of the CPU time of `k` calls of `run` spent in each stage of `_STAGES` (and the rest)."""
    spent = {stage: 0.0 for _, _, stage in _STAGES}
    originals = [(module, name, getattr(module, name)) for module, name, _ in _STAGES]

    def timed(f, stage):
        def wrapper(*a, **kw):
            t0 = time.process_time()
            try:
                return f(*a, **kw)
            finally:
                spent[stage] += time.process_time() - t0
        return wrapper

    for (module, name, f), (_, _, stage) in zip(originals, _STAGES):
        setattr(module, name, timed(f, stage))
    try:
        t0 = time.process_time()
        for _ in range(k):
            run()
        total = time.process_time() - t0
    finally:
        for module, name, f in originals:
            setattr(module, name, f)
    share = {stage: v / total for stage, v in spent.items()}
    share["rest"] = 1.0 - share["junction"] - share["edge"] - share["grid"]  # selection is inside the junction fit
    return share


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", nargs="+", default=list(speed.SIZES), choices=list(speed.SIZES))
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    threadpool_limits(1)
    cv2.setNumThreads(1)
    print("| image | edge stage numba (us/corner) | edge stage numpy (us/corner) | numpy / numba | "
          "refine_corners (us/corner) | with a float64 copy (us/corner) | junction fit (us/corner) | "
          "of which pixel selection (us/corner) | edge stage (us/corner) | curvature + grid checks (us/corner) | "
          "rest (us/corner) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for label in args.sizes:
        image = speed.load_image(label)
        found, coarse = cv2.findChessboardCorners(image, speed.PATTERN)
        if not found:
            print(f"| {label} | board not found | | | | | | | | | |")
            continue
        c = coarse.reshape(-1, 2).astype(np.float64)
        n = len(c)
        seed_radius = np.minimum(window_radius(c, pattern_size=speed.PATTERN), corners_module._SEED_RADIUS)

        def refine(convert):
            def run():
                corners_module.gray_in_place = convert
                try:
                    calib.refine_corners(image, c, pattern_size=speed.PATTERN)
                finally:
                    corners_module.gray_in_place = gray_in_place
            return run

        t = medians({
            "edge numba": lambda: refine_by_edges(image, c, seed_radius, IMPROVED, backend="numba"),
            "edge numpy": lambda: refine_by_edges(image, c, seed_radius, IMPROVED, backend="numpy"),
            "refine": refine(gray_in_place),
            "refine float64": refine(as_gray_float),
        }, args.repeats)
        share = stage_shares(lambda: calib.refine_corners(image, c, pattern_size=speed.PATTERN),
                             max(1, args.repeats // 2))
        us = {key: 1e6 * v / n for key, v in t.items()}
        part = {key: f"{v * us['refine']:.0f} ({100 * v:.0f} %)" for key, v in share.items()}
        print(f"| {label} | {us['edge numba']:.0f} | {us['edge numpy']:.0f} | {us['edge numpy'] / us['edge numba']:.1f} | "
              f"{us['refine']:.0f} | {us['refine float64']:.0f} | {part['junction']} | {part['selection']} | "
              f"{part['edge']} | {part['grid']} | {part['rest']} |")
    print(f"\nLoad average at the end: {', '.join(f'{v:.1f}' for v in os.getloadavg())}.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
