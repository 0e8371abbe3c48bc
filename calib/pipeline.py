"""Orchestration of a run: images -> corners -> calibration -> output files.

The functions here are what the CLI commands call, and they are usable from
Python too::

    cfg = calib.load_config("board.yaml")
    run = calib.run_calibration("photos/", cfg, out_dir="out/", jobs=2)
    print(run.summary())

Per-image problems (unreadable file, no board) become an :class:`ImageRecord`
with a status and a reason, and the run goes on; whole-run problems raise a
:class:`calib.errors.CalibError`.  Detection runs in parallel across
processes (``jobs``); all output files of a run are written to a staging
folder and moved into the output folder only once all were written, so an
error leaves the output folder as it was.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import multiprocessing
import os
import shutil
import signal
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from calib.config import Config, DetectorConfig, parse_config
from calib.errors import CalibrationError, ConfigError, InputError

__all__ = [
    "DemoResult",
    "ImageRecord",
    "RunResult",
    "compare_to_truth",
    "detect_image",
    "detect_images",
    "run_calibration",
    "run_demo",
    "run_detection",
    "suggest_pattern",
]

log = logging.getLogger("calib")

OUTPUT_NAMES = {
    "opencv-yaml": "camera.yaml",
    "ros-yaml": "camera_info.yaml",
    "cameramodel": "camera.cameramodel",
    "corners-vnl": "corners.vnl",
    "json": "run.json",
}

STATUS_FOUND = "found"
STATUS_USED = "used"
STATUS_REJECTED = "rejected"
STATUS_NO_BOARD = "no board"
STATUS_UNREADABLE = "unreadable"
STATUS_SIZE = "size mismatch"
STATUS_ERROR = "error"


# --------------------------------------------------------------------------- per image


@dataclass
class ImageRecord:
    """What happened to one image.

    Attributes
    ----------
    path : Path
    status : str
        ``"found"`` (board located; after calibration ``"used"`` or
        ``"rejected"``), ``"no board"``, ``"unreadable"``, ``"size mismatch"``
        or ``"error"`` (the detector failed unexpectedly).
    reason : str
        Why, for every status but found/used.
    image_size : (int, int) or None
        (width, height) in pixels, None if unreadable.
    corners : (N, 2) float64 ndarray or None
        (x, y) pixels in OpenCV's grid order, NaN rows for corners the
        refiner could not place.
    sigma_px : (N,) float64 ndarray or None
        1-sigma corner uncertainty from the detector, in pixels (NaN if none).
    corner_status : (N,) object ndarray or None
        The detector's per-corner status.
    method : str
        Detector method.
    seconds : float
        Time spent reading and detecting this image.
    """

    path: Path
    status: str
    reason: str = ""
    image_size: tuple[int, int] | None = None
    corners: NDArray[np.float64] | None = None
    sigma_px: NDArray[np.float64] | None = None
    corner_status: NDArray | None = None
    method: str = ""
    seconds: float = 0.0

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def has_board(self) -> bool:
        return self.corners is not None and self.status in (STATUS_FOUND, STATUS_USED, STATUS_REJECTED)


def detect_image(path: str | Path, pattern_size: tuple[int, int], detector: DetectorConfig) -> ImageRecord:
    """Read one image and detect its corners; never raises for a bad image.

    Parameters
    ----------
    path : str or Path
        The image file.
    pattern_size : (int, int)
        Inner corners per row, per column.
    detector : DetectorConfig
        Method and options for :func:`calib.detect.detect_corners`.

    Returns
    -------
    ImageRecord
    """
    from calib.detect import detect_corners
    from calib.io.images import read_image

    path = Path(path)
    t0 = time.perf_counter()
    try:
        image = read_image(path)
    except InputError as exc:
        return ImageRecord(path, STATUS_UNREADABLE, reason=str(exc).removeprefix(f"{path}: "),
                           method=detector.method, seconds=time.perf_counter() - t0)
    size = (int(image.shape[1]), int(image.shape[0]))
    try:
        det = detect_corners(image, pattern_size, method=detector.method, coarse=detector.coarse,
                             flags=detector.flags, half_window=detector.half_window)
    except Exception as exc:  # noqa: BLE001 - a detector bug must not stop the batch; it is recorded
        return ImageRecord(path, STATUS_ERROR, reason=f"detector failed: {type(exc).__name__}: {exc}",
                           image_size=size, method=detector.method, seconds=time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    if not det.found:
        return ImageRecord(path, STATUS_NO_BOARD, reason=det.reason or "board not found", image_size=size,
                           method=detector.method, seconds=seconds)
    n = len(det.corners)
    sigma = det.sigma_px if det.sigma_px is not None else np.full(n, np.nan)
    status = det.status if det.status is not None else np.full(n, "ok", dtype=object)
    return ImageRecord(path, STATUS_FOUND, image_size=size, corners=np.asarray(det.corners, dtype=np.float64),
                       sigma_px=np.asarray(sigma, dtype=np.float64), corner_status=np.asarray(status, dtype=object),
                       method=detector.method, seconds=seconds)


def _worker_init() -> None:
    # Ctrl-C goes to the whole process group; the parent handles it and stops the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["NUMBA_NUM_THREADS"] = "1"  # before numba loads: the pool is the parallelism
    import cv2

    cv2.setNumThreads(1)


def _mp_context():
    # fork() of a process with threads (OpenCV, BLAS) can deadlock and warns on 3.12+
    methods = multiprocessing.get_all_start_methods()
    if "forkserver" not in methods:
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    # the server imports these once; each worker forked from it starts warm
    ctx.set_forkserver_preload(["calib.pipeline", "calib.detect", "calib.refine"])
    return ctx


@contextlib.contextmanager
def _sigint_deferred():
    """Hold back Ctrl-C for the duration of the block and raise it on leaving.

    Python runs signal handlers in the main thread, so swapping the handler
    defers the interrupt whichever thread the operating system delivered it to.
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


def _parallel_map(fn: Callable, items: list, *, jobs: int, progress: bool, desc: str, unit: str) -> list:
    """``[fn(*item) for item in items]`` over `jobs` processes with a tqdm bar on stderr."""
    from tqdm import tqdm

    results: list = [None] * len(items)
    bar = tqdm(total=len(items), desc=desc, unit=unit, file=sys.stderr, disable=not progress, leave=False)
    try:
        if jobs <= 1 or len(items) <= 1:
            for i, item in enumerate(items):
                results[i] = fn(*item)
                bar.update()
            return results
        # Ctrl-C is held back while the workers start, so that it lands in the
        # wait below with every worker known (and so stoppable).
        executor = None
        try:
            with _sigint_deferred():  # a Ctrl-C meanwhile is raised on leaving the block
                executor = ProcessPoolExecutor(max_workers=min(jobs, len(items)), mp_context=_mp_context(),
                                               initializer=_worker_init)
                futures = {executor.submit(fn, *item): i for i, item in enumerate(items)}
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                bar.update()
        except BaseException:
            # Ctrl-C or a crash: stop the workers this pool started (before the
            # pool tears down what a starting worker may still be reading), then
            # drop the queued work
            if executor is None:
                raise
            processes = list((getattr(executor, "_processes", None) or {}).values())
            for p in processes:
                with contextlib.suppress(Exception):
                    p.terminate()
            for p in processes:
                with contextlib.suppress(Exception):
                    p.join(timeout=5)
            executor.shutdown(wait=False, cancel_futures=True)
            raise
        executor.shutdown()
        return results
    finally:
        bar.close()


def detect_images(
    paths: list[Path],
    pattern_size: tuple[int, int],
    detector: DetectorConfig,
    *,
    jobs: int = 1,
    progress: bool = False,
) -> list[ImageRecord]:
    """Detect corners in many images, in parallel; one record per path, in order.

    Parameters
    ----------
    paths : list of Path
    pattern_size : (int, int)
    detector : DetectorConfig
    jobs : int
        Worker processes (1 = in this process).
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    list of ImageRecord
        Unreadable files are logged as warnings on the ``calib`` logger.
    """
    items = [(Path(p), tuple(pattern_size), detector) for p in paths]
    records = _parallel_map(detect_image, items, jobs=jobs, progress=progress, desc="detect", unit="image")
    for rec in records:
        if rec.status in (STATUS_UNREADABLE, STATUS_ERROR):
            log.warning("%s: %s (skipped)", rec.path, rec.reason)
    return records


def suggest_pattern(paths: list[Path], pattern_size: tuple[int, int], *, max_images: int = 3) -> list[tuple[str, tuple[int, int]]]:
    """Look for a nearby pattern size that the board finder does accept.

    Tries (cols + dc, rows + dr) for dc, dr in -2..2 on up to `max_images`
    readable images (downscaled to at most 1000 pixels, with
    ``CALIB_CB_FAST_CHECK``).

    Returns
    -------
    list of (image name, (cols, rows))
        The largest accepted size per image (a board also shows its smaller
        sub-boards), at most one per image.
    """
    import cv2

    from calib._image import as_gray_uint8
    from calib.io.images import read_image

    cols, rows = pattern_size
    candidates = sorted(
        {(cols + dc, rows + dr) for dc in range(-2, 3) for dr in range(-2, 3)} - {(cols, rows)},
        key=lambda s: (abs(s[0] - cols) + abs(s[1] - rows), -s[0] * s[1]),
    )
    candidates = [c for c in candidates if min(c) >= 3]
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    found = []
    tried = 0
    for path in paths:
        if tried >= max_images:
            break
        try:
            gray = as_gray_uint8(read_image(path))
        except (InputError, ValueError, TypeError):
            continue
        tried += 1
        scale = min(1.0, 1000.0 / max(gray.shape))
        if scale < 1.0:
            gray = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        # A board also shows every smaller sub-board, so the largest accepted
        # size is the likely one.
        accepted = [size for size in candidates if cv2.findChessboardCorners(gray, size, flags=flags)[0]]
        if accepted:
            found.append((path.name, max(accepted, key=lambda s: (s[0] * s[1], s))))
    return found


# --------------------------------------------------------------------------- a run


@dataclass
class RunResult:
    """Everything a run produced.

    Attributes
    ----------
    config : Config
    image_dir : Path
    out_dir : Path or None
    records : list of ImageRecord
    image_size : (int, int) or None
        (width, height) of the images calibrated.
    calibration : CalibrationResult or None
        None for a detection-only run.
    files : dict
        Output format -> written path.
    timings_s : dict
        Wall time per stage, in seconds: ``detect`` (read and detect, all
        images), ``calibrate``, ``write``, ``report``.
    report_error : str
        Why the report was not written ("" if it was, or was not asked for).
    """

    config: Config
    image_dir: Path
    out_dir: Path | None
    records: list[ImageRecord]
    image_size: tuple[int, int] | None = None
    calibration: Any = None
    files: dict[str, Path] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    report_error: str = ""

    def count(self, *statuses: str) -> int:
        return sum(r.status in statuses for r in self.records)

    def summary(self) -> str:
        """A few lines for the terminal: images, RMS, fx fy cx cy with 1-sigma, files."""
        n = len(self.records)
        lines = []
        c = self.calibration
        if c is None:
            lines.append(
                f"images: {n}, board found in {self.count(STATUS_FOUND)}, not found in "
                f"{self.count(STATUS_NO_BOARD)}, unreadable {self.count(STATUS_UNREADABLE, STATUS_ERROR)}"
                + (f", size mismatch {self.count(STATUS_SIZE)}" if self.count(STATUS_SIZE) else "")
            )
        else:
            lines.append(
                f"images: {n}, used {self.count(STATUS_USED)}, rejected {self.count(STATUS_REJECTED)}, "
                f"no board {self.count(STATUS_NO_BOARD)}, unreadable {self.count(STATUS_UNREADABLE, STATUS_ERROR)}"
                + (f", size mismatch {self.count(STATUS_SIZE)}" if self.count(STATUS_SIZE) else "")
            )
            for rec, reason in zip(self._calibrated_records(), c.view_reasons):
                if reason:
                    lines.append(f"  rejected {rec.name}: {reason}")
            model = c.lensmodel or (f"{c.model}, {len(c.dist)} coefficients" if c.dist is not None else c.model)
            lines.append(f"model: {model} ({c.backend} backend), image {c.image_size[0]}x{c.image_size[1]}")
            n_out = int(np.count_nonzero(c.corner_status == "outlier"))
            lines.append(f"RMS reprojection error: {c.rms_px:.3f} px ({n_out} outlier corners)")
            for name in ("fx", "fy", "cx", "cy"):
                std = c.std_of(name)
                if std > 0:
                    lines.append(f"  {name} = {c.value_of(name):10.3f} +- {std:.3f} px")
                else:
                    held = "the splined model's core, held fixed" if c.K is None else "held fixed"
                    lines.append(f"  {name} = {c.value_of(name):10.3f} px ({held})")
            if c.projection_uncertainty_px:
                u = c.projection_uncertainty_px
                lines.append(
                    f"projection uncertainty (1-sigma): centre {u.get('centre', math.nan):.3f} px, "
                    f"corners up to {max(v for k, v in u.items() if k != 'centre'):.3f} px"
                )
        for fmt, path in self.files.items():
            lines.append(f"wrote {path}")
        if self.report_error:
            lines.append(f"report not written: {self.report_error}")
        return "\n".join(lines)

    def _calibrated_records(self) -> list[ImageRecord]:
        return [r for r in self.records if r.status in (STATUS_USED, STATUS_REJECTED)]


def _check_jobs(jobs: int) -> int:
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be an integer >= 1; got {jobs!r}")
    return jobs


def _apply_size_policy(records: list[ImageRecord], config: Config) -> tuple[int, int] | None:
    sizes = collections.Counter(r.image_size for r in records if r.image_size is not None)
    if not sizes:
        return None
    size, _ = max(sizes.items(), key=lambda kv: (kv[1], kv[0][0] * kv[0][1]))
    odd = [r for r in records if r.image_size is not None and r.image_size != size]
    if odd:
        if config.images.size_mismatch == "error":
            listed = ", ".join(f"{r.name} ({r.image_size[0]}x{r.image_size[1]})" for r in odd[:10])
            more = f" and {len(odd) - 10} more" if len(odd) > 10 else ""
            raise InputError(
                f"{records[0].path.parent}: images differ in size: most are {size[0]}x{size[1]}, "
                f"but {listed}{more}; set images.size_mismatch: skip in the config to leave them out"
            )
        for r in odd:
            r.status = STATUS_SIZE
            r.reason = f"{r.image_size[0]}x{r.image_size[1]}, not {size[0]}x{size[1]} like the others"
            log.warning("%s: %s (skipped)", r.path, r.reason)
    return size


def _breakdown(records: list[ImageRecord]) -> str:
    counts = collections.Counter(r.status for r in records)
    parts = [f"{n} {status}" for status, n in sorted(counts.items())]
    return f"{len(records)} images: " + ", ".join(parts)


def _no_board_error(image_dir: Path, records: list[ImageRecord], config: Config) -> ConfigError:
    cols, rows = config.board.pattern
    readable = [r.path for r in records if r.image_size is not None]
    hits = suggest_pattern(readable, (cols, rows))
    where = f"{config.source}: " if config.source else ""
    message = (
        f"{where}board.pattern: no image in {image_dir} shows a board of [{cols}, {rows}] inner corners "
        f"({_breakdown(records)}); check board.pattern (inner corners per row and per column, "
        f"one less than the squares)"
    )
    if hits:
        message += "; the board finder accepts " + ", ".join(f"[{s[0]}, {s[1]}] in {name}" for name, s in hits)
    elif readable:
        message += f"; no size within +-2 of it was found in the first {min(3, len(readable))} images either"
    return ConfigError(message)


def _detect_folder(image_dir, config: Config, *, jobs: int, progress: bool):
    from calib.io.images import list_images

    image_dir = Path(image_dir)
    paths = list_images(image_dir)
    t0 = time.perf_counter()
    records = detect_images(paths, config.board.pattern, config.detector, jobs=jobs, progress=progress)
    t_detect = time.perf_counter() - t0
    if all(r.image_size is None for r in records):
        raise InputError(f"{image_dir}: none of the {len(records)} image files could be read")
    size = _apply_size_policy(records, config)
    return image_dir, records, size, t_detect


@contextlib.contextmanager
def _staging(out_dir: Path):
    """A temporary folder inside `out_dir`; its files are moved into `out_dir` on success.

    Raises
    ------
    InputError
        ``out_dir: cannot write the outputs (...)`` for any file-system error.
    """
    stage = None
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=".calib-staging-", dir=out_dir))
        yield stage
    except OSError as exc:
        raise InputError(f"{out_dir}: cannot write the outputs ({exc.strerror or exc})") from None
    finally:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)


def _publish(stage: Path, out_dir: Path, names: dict[str, str]) -> dict[str, Path]:
    written = {}
    for fmt, name in names.items():
        src = stage / name
        if src.exists():
            os.replace(src, out_dir / name)
            written[fmt] = out_dir / name
    return written


def _record_json(rec: ImageRecord, calib_info: dict | None) -> dict:
    d: dict[str, Any] = {
        "file": rec.name,
        "status": rec.status,
        "reason": rec.reason,
        "image_size": rec.image_size,
        "method": rec.method,
        "seconds": round(rec.seconds, 4),
        "n_corners": None if rec.corners is None else int(np.isfinite(rec.corners).all(axis=1).sum()),
        "corners": rec.corners,
        "sigma_px": rec.sigma_px,
        "detector_status": None if rec.corner_status is None else [str(s) for s in rec.corner_status],
    }
    if calib_info is not None:
        d.update(calib_info)
    return d


def _calibration_json(c) -> dict:
    return {
        "backend": c.backend,
        "model": c.model,
        "lensmodel": c.lensmodel,
        "image_size": c.image_size,
        "camera_matrix": c.K,
        "distortion_coefficients": c.dist,
        "param_names": list(c.param_names),
        "intrinsics": c.intrinsics,
        "param_std": c.param_std,
        "flags": c.flags,
        "rms_px": c.rms_px,
        "n_views_used": c.n_views_used,
        "n_views_rejected": int(len(c.view_used) - c.n_views_used),
        "n_outlier_corners": int(np.count_nonzero(c.corner_status == "outlier")),
        "projection_uncertainty_px": c.projection_uncertainty_px,
        "board_warp": c.board_warp,
        "iterations": c.iterations,
    }


def _run_json(config: Config, image_dir: Path, records, size, calibration, weights_by_name, timings, command):
    import calib

    calib_rows: dict[str, dict] = {}
    if calibration is not None:
        names = [r.name for r in records if r.status in (STATUS_USED, STATUS_REJECTED)]
        for i, name in enumerate(names):
            calib_rows[name] = {
                "used": bool(calibration.view_used[i]),
                "rejection_reason": calibration.view_reasons[i],
                "view_rms_px": calibration.view_rms_px[i],
                "calibration_status": [str(s) for s in calibration.corner_status[i]],
                "residuals_px": calibration.residuals_px[i],
                "rvec": calibration.rvecs[i],
                "tvec": calibration.tvecs[i],
                "pose_std": calibration.pose_std[i],
            }
    images = []
    for rec in records:
        d = _record_json(rec, calib_rows.get(rec.name))
        d["weights"] = weights_by_name.get(rec.name)
        images.append(d)
    return {
        "calib_version": calib.__version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": command,
        "image_folder": str(image_dir.resolve()),
        "image_size": size,
        "pattern_size": config.board.pattern,
        "square_size": config.board.square_size,
        "unit": config.board.unit,
        "config": config.to_dict(),
        "images": images,
        "calibration": None if calibration is None else _calibration_json(calibration),
        "timings_s": timings,
    }


def _weights(records: list[ImageRecord]) -> dict[str, NDArray]:
    from calib.calibrate import corner_weights

    found = [r for r in records if r.has_board]
    if not found:
        return {}
    sigma = np.stack([r.sigma_px for r in found])
    w = corner_weights(sigma, sigma.shape)
    return {r.name: w[i] for i, r in enumerate(found)}


def _write_corner_files(stage: Path, config: Config, records, weights, payload) -> dict[str, str]:
    from calib.io.corners_vnl import write_corners_vnl
    from calib.io.run_json import write_run_json

    names = {}
    if "corners-vnl" in config.output.formats:
        obs = [(r.name, r.corners if r.has_board else None, weights.get(r.name)) for r in records
               if r.image_size is not None]
        write_corners_vnl(stage / OUTPUT_NAMES["corners-vnl"], obs)
        names["corners-vnl"] = OUTPUT_NAMES["corners-vnl"]
    if "json" in config.output.formats:
        write_run_json(stage / OUTPUT_NAMES["json"], payload)
        names["json"] = OUTPUT_NAMES["json"]
    return names


def run_detection(
    image_dir: str | Path,
    config: Config,
    *,
    out_dir: str | Path | None = None,
    jobs: int = 1,
    progress: bool = False,
) -> RunResult:
    """Detect the board in every image of a folder and write the corner files.

    Parameters
    ----------
    image_dir : str or Path
        Folder of images (jpg, png, tif, bmp, pgm; 8/16-bit; grey or colour).
    config : Config
        Board and detector settings (``output.formats``: corners-vnl, json).
    out_dir : str or Path, optional
        Where ``corners.vnl`` and ``run.json`` go; nothing is written if None.
    jobs : int
        Worker processes.
    progress : bool
        Progress bar on stderr.

    Returns
    -------
    RunResult
        With ``calibration`` None.

    Raises
    ------
    InputError
        Missing or empty folder, no readable image, images of different sizes.
    """
    jobs = _check_jobs(jobs)
    image_dir, records, size, t_detect = _detect_folder(image_dir, config, jobs=jobs, progress=progress)
    run = RunResult(config, image_dir, None if out_dir is None else Path(out_dir), records, image_size=size,
                    timings_s={"detect": t_detect})
    if out_dir is not None:
        t0 = time.perf_counter()
        weights = _weights(records)
        payload = _run_json(config, image_dir, records, size, None, weights, run.timings_s, "detect")
        with _staging(run.out_dir) as stage:
            names = _write_corner_files(stage, config, records, weights, payload)
            run.files = _publish(stage, run.out_dir, names)
        run.timings_s["write"] = time.perf_counter() - t0
    return run


def run_calibration(
    image_dir: str | Path,
    config: Config,
    *,
    out_dir: str | Path | None = None,
    jobs: int = 1,
    progress: bool = False,
    report: bool | None = None,
    baselines: bool = True,
) -> RunResult:
    """Detect, calibrate and write every output file of a run.

    Parameters
    ----------
    image_dir : str or Path
        Folder of images.
    config : Config
        The validated configuration (:func:`calib.config.load_config`).
    out_dir : str or Path, optional
        Output folder (created if needed); nothing is written if None.
    jobs : int
        Worker processes for detection.
    progress : bool
        Progress bar on stderr.
    report : bool, optional
        Build the report (``calib.report.build_report``); default: when
        ``output.formats`` lists ``report``.  A missing or failing report
        module does not fail the run (see ``RunResult.report_error``).
    baselines : bool
        Compare the corners with the baselines' in the report (their
        detection and calibration take time; False reports this method alone).

    Returns
    -------
    RunResult

    Raises
    ------
    InputError
        Missing or empty folder, no readable image, images of different sizes.
    ConfigError
        No image shows a board of the configured pattern (with suggestions).
    CalibrationError
        Too few usable views, or the solver failed.
    """
    from calib.calibrate import board_object_points, calibrate

    jobs = _check_jobs(jobs)
    image_dir, records, size, t_detect = _detect_folder(image_dir, config, jobs=jobs, progress=progress)
    timings = {"detect": t_detect}
    found = [r for r in records if r.status == STATUS_FOUND]
    if not found:
        raise _no_board_error(image_dir, records, config)
    if len(found) < config.calibration.min_views:
        raise CalibrationError(
            f"{image_dir}: too few usable views to calibrate: {len(found)} found, "
            f"{config.calibration.min_views} needed ({_breakdown(records)})"
        )

    t0 = time.perf_counter()
    image_points = np.stack([r.corners for r in found])
    sigma = np.stack([r.sigma_px for r in found])
    object_points = board_object_points(config.board.pattern, config.board.square_size)
    try:
        result = calibrate(image_points, object_points, size, config=config.calibration, sigma_px=sigma)
    except CalibrationError as exc:
        raise CalibrationError(f"{image_dir}: {exc}") from None
    for i, rec in enumerate(found):
        rec.status = STATUS_USED if result.view_used[i] else STATUS_REJECTED
        rec.reason = result.view_reasons[i]
    timings["calibrate"] = time.perf_counter() - t0

    run = RunResult(config, image_dir, None if out_dir is None else Path(out_dir), records, image_size=size,
                    calibration=result, timings_s=timings)
    if out_dir is None:
        return run
    t0 = time.perf_counter()
    _write_outputs(run, found)
    timings["write"] = time.perf_counter() - t0

    want_report = ("report" in config.output.formats) if report is None else report
    if want_report:
        t0 = time.perf_counter()
        run.report_error = _build_report(run.out_dir, baselines=baselines, jobs=jobs, progress=progress)
        timings["report"] = time.perf_counter() - t0
    return run


def _write_outputs(run: RunResult, found: list[ImageRecord]) -> None:
    from calib.io.cameramodel import write_cameramodel
    from calib.io.opencv_yaml import write_opencv_yaml
    from calib.io.ros_yaml import write_ros_yaml

    config, result = run.config, run.calibration
    formats = config.output.formats
    weights = _weights(run.records)
    names: dict[str, str] = {}
    with _staging(run.out_dir) as stage:
        if "opencv-yaml" in formats and result.K is not None:
            write_opencv_yaml(stage / OUTPUT_NAMES["opencv-yaml"], result, pattern_size=config.board.pattern,
                              square_size=config.board.square_size, unit=config.board.unit,
                              view_names=[r.name for r in found])
            names["opencv-yaml"] = OUTPUT_NAMES["opencv-yaml"]
        if "ros-yaml" in formats:
            write_ros_yaml(stage / OUTPUT_NAMES["ros-yaml"], result, camera_name=config.output.camera_name)
            names["ros-yaml"] = OUTPUT_NAMES["ros-yaml"]
        if "cameramodel" in formats:
            note = f"calib {result.backend} backend, RMS {result.rms_px:.3f} px (per point, OpenCV's definition)"
            write_cameramodel(stage / OUTPUT_NAMES["cameramodel"], result, note=note)
            names["cameramodel"] = OUTPUT_NAMES["cameramodel"]
        payload = _run_json(config, run.image_dir, run.records, run.image_size, result, weights,
                            run.timings_s, "run")
        names.update(_write_corner_files(stage, config, run.records, weights, payload))
        run.files = _publish(stage, run.out_dir, names)


def _build_report(out_dir: Path, **options) -> str:
    """Call ``calib.report.build_report(out_dir, **options)`` if that module exists; return why not, or ""."""
    try:
        from calib.report import build_report
    except ImportError as exc:
        return f"calib.report is not installed ({exc})"
    try:
        build_report(out_dir, **options)
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # the report is optional: never fail a finished calibration for it
        log.warning("%s: report failed: %s: %s", out_dir, type(exc).__name__, exc)
        return f"{type(exc).__name__}: {exc}"
    return ""


# --------------------------------------------------------------------------- demo


@dataclass
class DemoResult:
    """A synthetic run with known truth.

    Attributes
    ----------
    run : RunResult
    camera : calib.synth.Camera
        The true camera.
    comparison : list of (name, true, recovered, std)
        fx, fy, cx, cy (px) and the distortion coefficients.
    projection_error_px : dict
        ``rms`` and ``max`` over the image of |q_recovered - q_true| for the
        same camera-frame ray, in pixels.
    """

    run: RunResult
    camera: Any
    comparison: list[tuple[str, float, float, float]]
    projection_error_px: dict[str, float]

    def summary(self) -> str:
        lines = [self.run.summary(), "", f"{'':4s}{'true':>12s}{'recovered':>12s}{'1-sigma':>10s}{'error':>10s}"]
        for name, true, got, std in self.comparison:
            d = 4 if name in ("fx", "fy", "cx", "cy") else 6  # px, or unitless coefficients
            lines.append(f"{name:4s}{true:12.{d}f}{got:12.{d}f}{std:10.{d}f}{got - true:+10.{d}f}")
        p = self.projection_error_px
        lines.append(f"projection error over the image: RMS {p['rms']:.4f} px, max {p['max']:.4f} px")
        return "\n".join(lines)


def compare_to_truth(result, camera, *, grid: tuple[int, int] = (32, 24)) -> dict[str, float]:
    """Projection error of a calibration against a known camera, over the image.

    For a grid of pixels q over the image, the true camera's ray through q
    (exact inverse of its distortion) is projected with the calibrated model;
    the error is ``|q_calibrated - q|`` in pixels.

    Parameters
    ----------
    result : CalibrationResult
    camera : calib.synth.Camera
        The truth.
    grid : (int, int)
        Samples across and down.

    Returns
    -------
    dict
        ``rms`` and ``max`` of the error, in pixels.
    """
    from calib.synth import undistort_points_exact

    w, h = camera.image_size
    xs = np.linspace(0, w - 1, grid[0])
    ys = np.linspace(0, h - 1, grid[1])
    q = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    xy, ok = undistort_points_exact(q, camera)
    rays = np.concatenate([xy[ok], np.ones((int(ok.sum()), 1))], axis=1)
    err = np.linalg.norm(result.project(rays) - q[ok], axis=1)
    return {"rms": float(np.sqrt(np.mean(err**2))), "max": float(err.max())}


def _demo_poses(n_views: int, camera, board, seed: int, blur_sigma: float):
    """Board poses spread over the image (centre, corners, sides), tilted up to 45 degrees."""
    from calib.synth import board_in_view, pose_looking_at

    rng = np.random.default_rng(seed)
    w, h = camera.image_size
    cols, _ = board.pattern_size
    width_board = board.square_size * (cols + 1 + 2 * board.margin)
    anchors = np.array([[0, 0], [-1, -1], [1, -1], [-1, 1], [1, 1], [0, -1], [0, 1], [-1, 0], [1, 0]], float)
    order = np.concatenate([rng.permutation(len(anchors)) for _ in range(n_views // len(anchors) + 1)])
    poses = []
    for i in range(n_views):
        for attempt in range(300):
            shrink = 0.985**attempt
            fill = rng.uniform(0.35, 0.6) * shrink
            distance = camera.K[0, 0] * width_board / (fill * w)
            shift = anchors[order[i]] * np.array([0.5 * w, 0.5 * h]) * (1.0 - fill) * shrink
            rvec, tvec = pose_looking_at(board, camera, distance=distance, tilt_deg=rng.uniform(5.0, 45.0),
                                         tilt_axis_deg=rng.uniform(0.0, 180.0), roll_deg=rng.uniform(-20, 20),
                                         shift_px=tuple(shift))
            if board_in_view(board, camera, rvec, tvec, clearance_px=4.0 * blur_sigma + 3.0):
                break
        else:  # pragma: no cover - the shrinking schedule ends at a small centred board
            raise RuntimeError("could not place the board in the image")
        poses.append((rvec, tvec))
    return poses


def _render_one(camera, rvec, tvec, board, blur_sigma, noise_sigma, seed, index, path):
    from calib.io.atomic import atomic_path
    from calib.synth import render_board

    import cv2

    view = render_board(camera, rvec, tvec, board, blur_sigma=blur_sigma, noise_sigma=noise_sigma,
                        rng=np.random.default_rng([seed, index]))
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), view.image):
            raise OSError(f"{path}: could not write the image")
    return path


def demo_camera():
    """The demo's true camera: 1280x960, 80 deg field of view, barrel distortion, fx != fy, cx, cy off centre."""
    from calib.synth import Camera

    return Camera.from_fov((1280, 960), 80.0, dist=(-0.30, 0.09, 3e-4, -2e-4, -0.01), fx_over_fy=1.01,
                           principal_offset=(3.7, -2.6))


def run_demo(
    out_dir: str | Path,
    *,
    n_views: int = 20,
    jobs: int = 1,
    backend: str | None = None,
    method: str | None = None,
    seed: int = 0,
    blur_sigma: float = 1.0,
    noise_sigma: float = 2.0,
    progress: bool = False,
) -> DemoResult:
    """Render a synthetic calibration set with known truth and calibrate it.

    Parameters
    ----------
    out_dir : str or Path
        The images go to ``out_dir/images``, the run's files to `out_dir`.
    n_views : int
        Number of views (>= 3).
    jobs : int
        Worker processes, for rendering and detection.
    backend, method : str, optional
        Override the calibration backend and the detector method.
    seed : int
        Seed of the poses and the noise.
    blur_sigma : float
        Optical blur, in pixels (Gaussian sigma).
    noise_sigma : float
        Image noise, in 8-bit grey levels.
    progress : bool
        Progress bars on stderr.

    Returns
    -------
    DemoResult
    """
    from calib.synth import Board

    jobs = _check_jobs(jobs)
    if isinstance(n_views, bool) or not isinstance(n_views, int) or n_views < 3:
        raise ValueError(f"n_views must be an integer >= 3; got {n_views!r}")
    out_dir = Path(out_dir)
    image_dir = out_dir / "images"
    image_dir.mkdir(parents=True, exist_ok=True)
    camera = demo_camera()
    board = Board((9, 6), 25.0, margin=1.0)
    poses = _demo_poses(n_views, camera, board, seed, blur_sigma)
    items = [(camera, rvec, tvec, board, blur_sigma, noise_sigma, seed, i, image_dir / f"view{i:02d}.png")
             for i, (rvec, tvec) in enumerate(poses)]
    t0 = time.perf_counter()
    _parallel_map(_render_one, items, jobs=jobs, progress=progress, desc="render", unit="image")
    t_render = time.perf_counter() - t0

    raw: dict[str, Any] = {"board": {"pattern": [9, 6], "square_size": "25 mm"},
                           "calibration": {"coefficients": 5}}
    if backend == "mrcal":
        raw["calibration"]["backend"] = "mrcal"
    config = parse_config(raw, overrides={"detector.method": method})
    from calib.report.truth import write_truth  # the report's error against the truth and the bound

    write_truth(out_dir / "truth.json", camera, board, poses, [item[-1].name for item in items],
                blur_sigma=blur_sigma, noise_sigma=noise_sigma)
    run = run_calibration(image_dir, config, out_dir=out_dir, jobs=jobs, progress=progress)
    run.timings_s = {"render": t_render, **run.timings_s}
    c = run.calibration
    K = camera.K
    truth = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}
    truth.update(zip(("k1", "k2", "p1", "p2", "k3"), camera.dist_cv[:5]))
    comparison = [(name, float(v), c.value_of(name), c.std_of(name)) for name, v in truth.items()]
    return DemoResult(run, camera, comparison, compare_to_truth(c, camera))
