"""Detection speed on a live stream: one frame every frame period, the process idle in between.

``benchmarks/speed.py`` calls the detectors back to back.  A live loop
(ROS camera_calibration, OpenCV's interactive calibration) detects once per
frame and waits for the next: the process sleeps, its helper thread's CPU
halts, and waking it costs time that back-to-back calls never see.  Here
calib's drop-in (``calib.findChessboardCorners``) and OpenCV's classic pair
(``cv2.findChessboardCorners`` + ``cv2.cornerSubPix`` 11x11) each run on
every frame of a simulated stream (a sleep of the frame period minus the
time taken), on the 0.7 MP image of ``benchmarks/speed.py``, alternating
stream by stream in the same process.  Reported: the median wall time per
frame and the ratio, against issue 9's 3x at 0.7 MP.

Usage::

    uv run python benchmarks/live.py
    uv run python benchmarks/live.py --fps 30 --frames 60 --streams 4 --out benchmarks/results/live.md
"""

from __future__ import annotations

import argparse
import datetime
import os
import statistics
import sys
import time
from pathlib import Path

import cv2

import calib
from speed import PATTERN, _git_describe, load_image, opencv_pipeline

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "results" / "live.md"


def stream_times(detect, image, fps: float, frames: int) -> list[float]:
    """Wall seconds of `detect(image)` on each of `frames` frames, one every 1/`fps` s."""
    period = 1.0 / fps
    times = []
    next_frame = time.perf_counter()
    for _ in range(frames):
        next_frame += period
        t0 = time.perf_counter()
        detect(image)
        times.append(time.perf_counter() - t0)
        time.sleep(max(0.0, next_frame - time.perf_counter()))
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fps", type=float, default=30.0, help="frames per second of the stream")
    parser.add_argument("--frames", type=int, default=60, help="frames per stream")
    parser.add_argument("--streams", type=int, default=4, help="streams per detector, alternating")
    parser.add_argument("--out", type=Path, nargs="?", const=DEFAULT_OUT, default=None,
                        help=f"write the markdown table there (default {DEFAULT_OUT.relative_to(HERE.parent)})")
    args = parser.parse_args(argv)
    image = load_image("0.7MP")
    detectors = {"calib": lambda im: calib.findChessboardCorners(im, PATTERN), "classic": opencv_pipeline}
    for detect in detectors.values():  # warm-up: compiled kernels, OpenCV's threads
        for _ in range(5):
            detect(image)
    times: dict[str, list[float]] = {name: [] for name in detectors}
    for _ in range(args.streams):
        for name, detect in detectors.items():
            times[name] += stream_times(detect, image, args.fps, args.frames)[1:]  # the first frame follows the other stream
    calib_ms = statistics.median(times["calib"]) * 1e3
    classic_ms = statistics.median(times["classic"]) * 1e3
    ratio = calib_ms / classic_ms
    quartiles = {name: statistics.quantiles(t, n=4) for name, t in times.items()}
    table = "\n".join([
        "| image | frames per s | calib (ms) | calib quartiles (ms) | classic (ms) | classic quartiles (ms) | calib / classic |",
        "|---|---|---|---|---|---|---|",
        f"| 0.7MP (1024x680) | {args.fps:g} | {calib_ms:.1f} | {quartiles['calib'][0] * 1e3:.1f}-{quartiles['calib'][2] * 1e3:.1f} "
        f"| {classic_ms:.1f} | {quartiles['classic'][0] * 1e3:.1f}-{quartiles['classic'][2] * 1e3:.1f} | {ratio:.2f} (<= 3) |",
    ])
    header = (
        f"# Detection speed on a live stream\n\nGenerated {datetime.datetime.now().isoformat(timespec='seconds')} by "
        f"`benchmarks/live.py` (commit {_git_describe()}; OpenCV {cv2.__version__}, {os.cpu_count()} CPUs).  "
        f"{args.streams} streams of {args.frames} frames at {args.fps:g} frames per second per detector, alternating; "
        "the process sleeps between frames; median wall time per frame.  "
        f"Load average at the end: {', '.join(f'{v:.1f}' for v in os.getloadavg())}.\n\n"
    )
    print(header + table)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(header + table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
