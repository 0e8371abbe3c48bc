"""Corner accuracy of calib against OpenCV and the Harris baseline, on synthetic boards.

For every scenario of :data:`calib.synth.SCENARIO_NAMES` and a few noise
seeds, detect the board with each method, match the corners to the exact
ground truth and report the RMS and 95th-percentile error, in pixels, next to
the Cramér–Rao lower bound (:mod:`calib.crlb`).  A final table checks the
targets: calib's RMS at most half the best OpenCV baseline's and at most twice
the bound, and calib finding every board that ``cv2.findChessboardCorners``
finds, in the same corner order.

The ChArUco scenarios (:data:`calib.synth.charuco.CHARUCO_SCENARIOS`) follow
in their own section, from ``benchmarks/accuracy_charuco.py`` (its
``run_scenario`` and ``markdown_rows``): OpenCV's ``CharucoDetector`` corners,
those through ``cv2.cornerSubPix`` 11x11, and calib's, against the bound for
the pixels the fit uses in the support the markers leave
(``--charuco none`` leaves them out).

Usage::

    uv run python benchmarks/accuracy.py                       # all scenarios, 3 seeds
    uv run python benchmarks/accuracy.py --scenarios frontal small --seeds 5
    uv run python benchmarks/accuracy.py --out                 # also write benchmarks/results/accuracy.md

The markdown goes to stdout (and to ``--out``); progress goes to stderr.
See ``docs/benchmarks.md`` for what the columns mean.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

import calib
from calib._image import as_gray_uint8
from calib.baselines import harris_refine
from calib.crlb import crlb_for_synthetic
from calib.synth import SCENARIO_NAMES, SyntheticImage, make_scenario, match_to_truth, reorder_to_truth

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "accuracy.md"
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)  # as OpenCV's samples
CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE  # OpenCV's default

TARGET_VS_OPENCV = 0.5  # calib RMS <= 0.5 x best OpenCV baseline
TARGET_VS_CRLB = 2.0  # calib RMS <= 2 x CRLB

CALIB_METHOD = "calib subpixel-edge"
OPENCV_BASELINES = ("cv2 cornerSubPix (5,5)", "cv2 cornerSubPix (11,11)", "cv2 SB accuracy")


# ---------------------------------------------------------------------------------------------
# Methods.  Each takes the image and a per-image context (OpenCV's coarse corners, computed once)
# and returns (corners (N, 2) float64 with NaN rows, or None if the board was not found; note).
# ---------------------------------------------------------------------------------------------


def _coarse_context(image: NDArray, pattern_size: tuple[int, int]) -> dict:
    gray8 = as_gray_uint8(image)
    t0 = time.perf_counter()
    found, coarse = cv2.findChessboardCorners(gray8, pattern_size, None, CLASSIC_FLAGS)
    seconds = time.perf_counter() - t0
    coarse = coarse.reshape(-1, 2).astype(np.float64) if found else None
    subpix_image = gray8 if image.dtype == np.uint8 and image.ndim == 2 else _gray_float32(image)
    return dict(gray8=gray8, coarse=coarse, coarse_seconds=seconds, subpix_image=subpix_image)


def _gray_float32(image: NDArray) -> NDArray[np.float32]:
    from calib._image import as_gray_float

    return as_gray_float(image).astype(np.float32)


def run_calib(image, ctx, pattern_size):
    """The drop-in ``calib.findChessboardCorners`` (default method), as users call it."""
    found, corners = calib.findChessboardCorners(image, pattern_size)
    if not found:
        return None, ""
    diagnostics = calib.last_diagnostics()
    n_fallback = 0 if diagnostics is None else int(np.sum(diagnostics.status != "ok"))
    ctx["calib_corners"] = corners.reshape(-1, 2).astype(np.float64)
    return ctx["calib_corners"], f"{n_fallback} fallback" if n_fallback else ""


def run_paper(image, ctx, pattern_size):
    """``calib.detect_corners(method="paper")``: the paper's method as published."""
    detection = calib.detect_corners(image, pattern_size, method="paper")
    return (detection.corners if detection.found else None), ""


def _run_subpix(window: tuple[int, int]):
    def run(image, ctx, pattern_size):
        if ctx["coarse"] is None:
            return None, ""
        refined = cv2.cornerSubPix(
            ctx["subpix_image"], ctx["coarse"].astype(np.float32).reshape(-1, 1, 2), window, (-1, -1),
            SUBPIX_CRITERIA,
        )
        return refined.reshape(-1, 2).astype(np.float64), ""

    run.uses_coarse = True
    return run


def run_sb(image, ctx, pattern_size):
    found, corners = cv2.findChessboardCornersSB(ctx["gray8"], pattern_size, None, cv2.CALIB_CB_ACCURACY)
    return (corners.reshape(-1, 2).astype(np.float64) if found else None), ""


def run_harris(image, ctx, pattern_size):
    if ctx["coarse"] is None:
        return None, ""
    return harris_refine(image, ctx["coarse"]), ""


run_harris.uses_coarse = True

METHODS: dict[str, Callable] = {
    CALIB_METHOD: run_calib,
    "calib paper": run_paper,
    "cv2 cornerSubPix (5,5)": _run_subpix((5, 5)),
    "cv2 cornerSubPix (11,11)": _run_subpix((11, 11)),
    "cv2 SB accuracy": run_sb,
    "Harris (calib.baselines)": run_harris,
}


# ---------------------------------------------------------------------------------------------
# Matching and aggregation
# ---------------------------------------------------------------------------------------------


def errors_to_truth(corners: NDArray, truth: NDArray, pattern_size: tuple[int, int]) -> NDArray[np.float64]:
    """Per-corner error vectors (N, 2) in the truth's order, NaN where a method gave no corner.

    :func:`calib.synth.match_to_truth` picks the grid ordering by RMS, which NaN
    rows would poison; they are filled with distinct points near the centroid
    for the choice (a few such rows cannot flip it) and put back as NaN.
    """
    finite = np.isfinite(corners).all(axis=1)
    if finite.all():
        return match_to_truth(corners, truth, pattern_size)
    if not finite.any():
        return np.full_like(truth, np.nan)
    filled = corners.copy()
    tags = 1e-6 * np.arange(len(corners))[:, None]
    filled[~finite] = corners[finite].mean(axis=0) + tags[~finite]
    reordered = reorder_to_truth(filled, truth, pattern_size)
    perm = np.argmin(np.linalg.norm(reordered[:, None, :] - filled[None, :, :], axis=-1), axis=1)
    return np.where(finite[perm][:, None], corners[perm] - truth, np.nan)


@dataclasses.dataclass
class Tally:
    """Results of one method on one scenario, over its seeds."""

    boards_found: int = 0
    images: int = 0
    corners_ok: int = 0
    corners_total: int = 0
    seconds: float = 0.0
    errors: list = dataclasses.field(default_factory=list)  # |e| per corner, px
    bounds: list = dataclasses.field(default_factory=list)  # CRLB of the same corners, px
    notes: list = dataclasses.field(default_factory=list)

    def rms(self) -> float:
        e = np.concatenate(self.errors) if self.errors else np.zeros(0)
        return float(np.sqrt(np.mean(e**2))) if e.size else np.nan

    def p95(self) -> float:
        e = np.concatenate(self.errors) if self.errors else np.zeros(0)
        return float(np.percentile(e, 95)) if e.size else np.nan

    def crlb(self) -> float:
        b = np.concatenate(self.bounds) if self.bounds else np.zeros(0)
        return float(np.sqrt(np.mean(b**2))) if b.size else np.nan


@dataclasses.dataclass
class ScenarioResult:
    name: str
    description: str
    tallies: dict[str, Tally]
    crlb_all: NDArray[np.float64]  # bound of every truth corner (one image: noise does not change it)
    parity_images: int = 0  # images where cv2.findChessboardCorners found the board
    parity_missed: int = 0  # ... and calib did not
    parity_misordered: int = 0  # ... and calib's corner order differs


def renoise(base: SyntheticImage, seed: int) -> SyntheticImage:
    """``make_scenario(name, seed=seed)`` from ``base = make_scenario(name, seed=0)``, without rendering again.

    The scenario's pose and optics do not depend on the seed; only the noise
    does, and :func:`calib.synth.render_board` draws it as
    ``rng.normal(0, noise_sigma * scale, shape)`` from ``default_rng(seed)``
    on top of ``image_float``, then rounds and clips.  Doing the same here
    gives the identical image (checked in ``--check-renoise``).
    """
    if seed == 0:
        return base
    scale = 257.0 if base.bit_depth == 16 else 1.0
    top = 65535.0 if base.bit_depth == 16 else 255.0
    rng = np.random.default_rng(seed)
    noisy = base.image_float + rng.normal(0.0, base.noise_sigma * scale, base.image_float.shape) \
        if base.noise_sigma > 0 else base.image_float
    image = np.clip(np.rint(noisy), 0.0, top).astype(base.image.dtype)
    return dataclasses.replace(base, image=image)


def _same_order(calib_corners: NDArray, coarse: NDArray) -> bool:
    nearest = np.argmin(np.linalg.norm(calib_corners[:, None, :] - coarse[None, :, :], axis=-1), axis=1)
    return bool(np.array_equal(nearest, np.arange(len(coarse))))


def run_scenario(name: str, seeds: list[int], progress: tqdm, *, pixel_model: str) -> ScenarioResult:
    progress.set_postfix_str(f"{name}: rendering")
    base = make_scenario(name, seed=0)
    pattern_size = tuple(base.pattern_size)
    crlb_all = crlb_for_synthetic(base, pixel_model=pixel_model)
    height, width = base.image.shape[:2]
    description = (
        f"{width}x{height} {base.image.dtype}, blur {base.blur_sigma:g} px, noise {base.noise_sigma:g}, "
        f"levels {base.black:g}/{base.white:g}, {pattern_size[0]}x{pattern_size[1]} corners"
    )
    result = ScenarioResult(name, description, {m: Tally() for m in METHODS}, crlb_all)
    for seed in seeds:
        shot = renoise(base, seed)
        image, truth = shot.image, shot.corners
        ctx = _coarse_context(image, pattern_size)
        for method, run in METHODS.items():
            progress.set_postfix_str(f"{name} seed {seed}: {method}", refresh=False)
            tally = result.tallies[method]
            tally.images += 1
            tally.corners_total += len(truth)
            t0 = time.perf_counter()
            try:
                corners, note = run(image, ctx, pattern_size)
            except Exception as exc:  # a method that breaks is reported, not fatal
                corners, note = None, f"error: {type(exc).__name__}: {exc}"[:80]
            tally.seconds += time.perf_counter() - t0 + (ctx["coarse_seconds"] if getattr(run, "uses_coarse", False) else 0.0)
            if note and note not in tally.notes:
                tally.notes.append(note)
            if corners is None:
                continue
            tally.boards_found += 1
            err = np.linalg.norm(errors_to_truth(corners, truth, pattern_size), axis=1)
            ok = np.isfinite(err)
            tally.corners_ok += int(ok.sum())
            tally.errors.append(err[ok])
            tally.bounds.append(crlb_all[ok])
        if ctx["coarse"] is not None:
            result.parity_images += 1
            calib_corners = ctx.get("calib_corners")
            if calib_corners is None:
                result.parity_missed += 1
            elif not _same_order(calib_corners, ctx["coarse"]):
                result.parity_misordered += 1
        progress.update(1)
    return result


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------


def _fmt(x: float, digits: int = 4) -> str:
    return "n/a" if not np.isfinite(x) else f"{x:.{digits}f}"


def _verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("PASS" if ok else "FAIL")


def scenario_table(res: ScenarioResult) -> str:
    lines = [
        f"### {res.name}",
        "",
        f"{res.description}.",
        "",
        "| method | boards | corners | RMS (px) | p95 (px) | RMS / CRLB | ms / image | notes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for method, t in res.tallies.items():
        rms, crlb = t.rms(), t.crlb()
        lines.append(
            f"| {method} | {t.boards_found}/{t.images} | {t.corners_ok}/{t.corners_total} | {_fmt(rms)} | "
            f"{_fmt(t.p95())} | {_fmt(rms / crlb, 2)} | {1e3 * t.seconds / max(t.images, 1):.0f} | "
            f"{'; '.join(t.notes)} |"
        )
    b = res.crlb_all
    lines.append(
        f"| **CRLB** | | {len(b)} per image | {_fmt(float(np.sqrt(np.mean(b**2))))} | "
        f"{_fmt(float(np.percentile(b, 95)))} | 1.00 | | sqrt(mean bound^2) |"
    )
    return "\n".join(lines)


def summary(results: list[ScenarioResult]) -> tuple[str, bool]:
    lines = [
        "## Summary",
        "",
        f"Targets: calib RMS <= {TARGET_VS_OPENCV} x the best OpenCV baseline "
        f"(min of {', '.join(OPENCV_BASELINES)}), calib RMS <= {TARGET_VS_CRLB} x CRLB, and calib finds "
        "every board cv2.findChessboardCorners finds, in the same order.",
        "",
        "| scenario | calib RMS (px) | best OpenCV (px) | calib / OpenCV | "
        f"<= {TARGET_VS_OPENCV} | calib / CRLB | <= {TARGET_VS_CRLB} | parity |",
        "|---|---|---|---|---|---|---|---|",
    ]
    all_ok = True
    for res in results:
        t = res.tallies[CALIB_METHOD]
        rms = t.rms()
        baselines = {m: res.tallies[m].rms() for m in OPENCV_BASELINES}
        finite = {m: v for m, v in baselines.items() if np.isfinite(v)}
        best_name = min(finite, key=finite.get) if finite else None
        best = finite[best_name] if best_name else np.nan
        ratio_cv = rms / best if best_name else np.nan
        ratio_crlb = rms / t.crlb()
        ok_cv = bool(ratio_cv <= TARGET_VS_OPENCV) if np.isfinite(ratio_cv) else (None if best_name is None else False)
        ok_crlb = bool(ratio_crlb <= TARGET_VS_CRLB) if np.isfinite(ratio_crlb) else False
        ok_parity = res.parity_missed == 0 and res.parity_misordered == 0
        parity = f"{_verdict(ok_parity)} ({res.parity_images - res.parity_missed - res.parity_misordered}/{res.parity_images})"
        all_ok &= ok_cv is not False and ok_crlb and ok_parity
        best_label = f"{_fmt(best)} ({best_name.removeprefix('cv2 ')})" if best_name else "n/a"
        lines.append(
            f"| {res.name} | {_fmt(rms)} | {best_label} | {_fmt(ratio_cv, 2)} | {_verdict(ok_cv)} | "
            f"{_fmt(ratio_crlb, 2)} | {_verdict(ok_crlb)} | {parity} |"
        )
    lines += ["", f"Overall: **{'PASS' if all_ok else 'FAIL'}**"]
    return "\n".join(lines), all_ok


def _git_describe() -> str:
    try:
        root = Path(__file__).resolve().parent.parent
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "calib"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.strip()
        return commit + (" (calib/ modified)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def charuco_section(names: list[str], seeds: int, progress: tqdm) -> tuple[str, bool]:
    """The ChArUco rows: ``benchmarks/accuracy_charuco.py``'s scenarios, as one markdown section."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import accuracy_charuco  # benchmarks/accuracy_charuco.py, the one implementation

    results = []
    for name in names:
        progress.set_postfix_str(f"{name}: {seeds} seeds")
        results.append(accuracy_charuco.run_scenario(name, seeds))
        progress.update(seeds)
    ok = all(accuracy_charuco.verdict(r)[2] for r in results)
    text = "\n".join(["## ChArUco", "", accuracy_charuco.markdown_rows(results, seeds), "",
                      f"ChArUco overall: **{'PASS' if ok else 'FAIL'}**"])
    return text, ok


def report(results: list[ScenarioResult], seeds: list[int], pixel_model: str, seconds: float,
           charuco: str = "") -> tuple[str, bool]:
    text_summary, ok = summary(results)
    head = [
        "# Corner accuracy on synthetic boards",
        "",
        f"Generated {datetime.datetime.now().isoformat(timespec='seconds')} by `benchmarks/accuracy.py` "
        f"(commit {_git_describe()}; OpenCV {cv2.__version__}, numpy {np.__version__}, "
        f"Python {platform.python_version()}; {seconds:.0f} s).",
        f"Seeds {', '.join(map(str, seeds))} per scenario (noise realisations of the same render).  "
        "Errors are |detected - truth| in pixels after matching the grid order; RMS = sqrt(mean |e|^2) over "
        "all corners of all seeds; CRLB = sqrt(mean bound^2) over the same corners "
        f"(`calib.crlb.crlb_for_synthetic`, pixel model '{pixel_model}'); see docs/benchmarks.md.",
        "",
        text_summary,
        "",
        "## Per scenario",
        "",
    ]
    tail = f"\n\n{charuco}\n" if charuco else "\n"
    return "\n".join(head) + "\n" + "\n\n".join(scenario_table(r) for r in results) + tail, ok


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="example: uv run python benchmarks/accuracy.py --scenarios frontal --seeds 2")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIO_NAMES), choices=SCENARIO_NAMES,
                        metavar="NAME", help=f"scenarios to run (default: all of {', '.join(SCENARIO_NAMES)})")
    parser.add_argument("--seeds", type=int, default=3, help="noise seeds per scenario, 0..N-1 (default 3)")
    parser.add_argument("--out", nargs="?", const=DEFAULT_OUT, type=Path, default=None,
                        help=f"also write the markdown here (default when given without a value: {DEFAULT_OUT})")
    parser.add_argument("--charuco", nargs="+", default=None, metavar="NAME",
                        help="ChArUco scenarios to run after the chessboard ones (default: all of "
                             "calib.synth.charuco.CHARUCO_SCENARIOS; 'none' for none)")
    parser.add_argument("--crlb-pixel-model", choices=("gaussian", "area"), default="gaussian",
                        help="pixel model of the bound (see calib.crlb.corner_crlb)")
    parser.add_argument("--check-renoise", action="store_true",
                        help="check that re-noising equals make_scenario(name, seed) for seed 1, then exit")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1; got {args.seeds}")

    if args.check_renoise:
        for name in args.scenarios:
            same = np.array_equal(renoise(make_scenario(name, seed=0), 1).image, make_scenario(name, seed=1).image)
            print(f"{name}: {'identical' if same else 'DIFFERENT'}")
            if not same:
                return 1
        return 0

    from calib.synth.charuco import CHARUCO_SCENARIOS

    charuco_names = list(CHARUCO_SCENARIOS) if args.charuco is None else [n for n in args.charuco if n != "none"]
    unknown = sorted(set(charuco_names) - set(CHARUCO_SCENARIOS))
    if unknown:
        parser.error(f"--charuco: unknown scenario {unknown[0]!r}; one of {', '.join(CHARUCO_SCENARIOS)} or none")
    seeds = list(range(args.seeds))
    t0 = time.perf_counter()
    results = []
    total = (len(args.scenarios) + len(charuco_names)) * len(seeds)
    with tqdm(total=total, file=sys.stderr, unit="image") as progress:
        for name in args.scenarios:
            results.append(run_scenario(name, seeds, progress, pixel_model=args.crlb_pixel_model))
        charuco = charuco_section(charuco_names, args.seeds, progress)[0] if charuco_names else ""
    text, ok = report(results, seeds, args.crlb_pixel_model, time.perf_counter() - t0, charuco)
    print(text)
    if args.out is not None:
        write_atomic(args.out, text)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
