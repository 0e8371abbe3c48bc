"""Building the report: read a run folder, compute every number once, write three views of it.

:func:`build_report` is what ``calib run`` (through the pipeline),
``calib report`` and ``calib compare`` call.  :func:`compute_report` turns the
methods' arrays into one dict of plain numbers; ``report.json`` is that dict,
and ``report.md`` and ``report.html`` are rendered from it
(:mod:`calib.report.render`), so the three always agree.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import logging
import math
import queue
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.parallel import default_jobs, parallel_map
from calib.report import metrics
from calib.report.compare import (
    COMPARE_DIR,
    RUN_JSON,
    MethodData,
    baseline_methods,
    compared_methods,
    config_from_dict,
    load_methods,
    method_data,
    run_comparison,
)
from calib.report.figproc import FigureProcess, draw_all, start_figure_process

__all__ = [
    "FRONTAL_TILT_DEG",
    "PER_VIEW_FIGURES_FROM",
    "REPORT_FILES",
    "ReportResult",
    "build_report",
    "build_report_or_reason",
    "compare_detectors",
    "compute_report",
    "FiguresAhead",
    "figures_ahead",
    "start_plotting_warm_up",
    "submit_coverage_ahead",
    "submit_own_figures",
]

log = logging.getLogger("calib")

FRONTAL_TILT_DEG = 15.0
"""Views whose board normal is within this angle of the optical axis count as
near-frontal, where the image form of eq. (11) is meaningful."""

PER_VIEW_FIGURES_FROM = 3
"""The per-view bar charts (hold-out and eq. 11 per view and method) are drawn when at least this many methods
are compared (``--baselines all``, ``calib compare``).  With fewer, the two per-view tables give the same numbers,
and the charts were the report's two most expensive figures (0.35-0.5 s of CPU of a default run's 1.5-2.2 s)."""

REPORT_FILES = ("report.html", "report.md", "report.json")
REPORT_VERSION = 1


@dataclass
class ReportResult:
    """What :func:`build_report` wrote.

    Attributes
    ----------
    files : dict
        ``html``, ``md``, ``json`` -> path, and ``figures`` -> folder.
    report : dict
        The numbers (the content of report.json).
    verdict : str
        The verdict line.
    timings_s : dict
        Wall seconds per stage: ``baselines`` (their detection and
        calibration, when run), ``holdout`` (the hold-out calibrations, and
        the Cramér–Rao bounds of a synthetic run), ``figures``, ``total``
        (everything but writing the files) and ``write``.
    """

    files: dict[str, Path]
    report: dict[str, Any]
    verdict: str
    timings_s: dict[str, float] = field(default_factory=dict)


def build_report(
    run_dir: str | Path,
    *,
    baselines: bool = True,
    detect: bool = True,
    jobs: int | None = None,
    progress: bool = False,
    baseline_set: str = "cheap",
    folder: str | Path | None = None,
    refined: dict[str, dict] | None = None,
    ahead: FiguresAhead | None = None,
) -> ReportResult:
    """Write report.html, report.md and report.json for a run folder.

    Parameters
    ----------
    run_dir : str or Path
        A folder written by ``calib run`` (or ``calib compare``).
    baselines : bool
        Compare against the baselines (OpenCV ``findChessboardCorners`` +
        ``cornerSubPix``, ``findChessboardCornersSB``, Harris) and calib's
        own detector; False reports the run's method alone.
    detect : bool
        Run the baselines' detection and calibration now, on the run's
        images, storing them in ``compare/`` (what ``calib run`` does); False
        uses only what ``compare/`` already holds and never detects (what
        ``calib report`` does).
    jobs : int, optional
        Worker processes for the baselines' detection and for the hold-out
        calibrations; default all CPUs.
    progress : bool
        Progress bars on stderr.
    baseline_set : {"cheap", "all"}
        Which baselines `detect` runs (:func:`calib.report.compare.baseline_methods`):
        OpenCV's classic corners only, or also ``findChessboardCornersSB`` and Harris.
    folder : str or Path, optional
        The folder the report will be read in, for its header, when it is
        built in a staging folder (default `run_dir`).
    refined : dict, optional
        The baselines' records made during the run's detection
        (:attr:`calib.pipeline.RunResult.refined`, ``run_calibration(also=...)``),
        so that `detect` does not read the images again.
    ahead : FiguresAhead, optional
        The run's own figures, already submitted to the figure process
        (:func:`submit_own_figures`, before the run's files were written);
        used if their inputs equal those of the run.json read here, else
        drawn again.

    Returns
    -------
    ReportResult

    Raises
    ------
    InputError
        The folder holds no run (no run.json or compare/index.json), or its
        files cannot be read.

    Notes
    -----
    numpy's BLAS runs one thread meanwhile: the report's matrices are small (a
    calibration's covariance, the hold-out fits' normal equations), and a
    multi-threaded OpenBLAS spins its threads on them, which doubled the
    baseline calibration's CPU time (0.35 s against 0.16 s on southeastleo).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return _build_report(run_dir, baselines=baselines, detect=detect, jobs=jobs, progress=progress,
                             baseline_set=baseline_set, folder=folder, refined=refined, ahead=ahead)


def _build_report(run_dir: str | Path, *, baselines: bool, detect: bool, jobs: int | None, progress: bool,
                  baseline_set: str, folder: str | Path | None, refined: dict[str, dict] | None = None,
                  ahead: FiguresAhead | None = None) -> ReportResult:
    from calib.io.run_json import read_run_json
    from calib.report.render import write_report

    t_start = time.perf_counter()
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: no such folder")
    jobs = default_jobs() if jobs is None else int(jobs)
    timings: dict[str, float] = {}
    run_json = run_dir / RUN_JSON
    # the figures that need no report numbers are drawn meanwhile, in another process (:mod:`figproc`) or else
    # a thread: the run's own as soon as its run.json is read (while the baselines refine and calibrate), the
    # comparison's once every method is loaded (while the hold-out fits run)
    drawer = _figure_drawer(ahead)
    try:
        early = None
        preview_call = None
        meanwhile: _HoldoutsMeanwhile | None = None
        if baselines and detect and run_json.exists():
            payload = read_run_json(run_json)
            if payload.get("calibration") is not None:
                config = config_from_dict(payload["config"])
                image_dir = Path(payload["image_folder"])
                if not image_dir.is_dir():
                    raise InputError(f"{image_dir}: the run's image folder is gone; use calib report to rebuild "
                                     f"from the stored corners")
                early = method_data(payload, RUN_JSON)
                preview_call = drawer.submit_own(_own_figure_calls(early))
                if early.lens is not None and len(early.views) >= 2:
                    meanwhile = _HoldoutsMeanwhile(early, config.calibration)
                    meanwhile.start()
                t0 = time.perf_counter()
                run_comparison(image_dir, config, run_dir,
                               methods=baseline_methods(config.detector.method, baseline_set),
                               for_run=payload.get("created", ""), run_payload=payload, jobs=jobs, progress=progress,
                               refined=refined, on_calibrated=functools.partial(_submit_comparison_ahead, drawer, early))
                timings["baselines"] = time.perf_counter() - t0
        methods, notes = load_methods(run_dir, baselines=baselines)
        if early is None or methods[0].source != early.source:
            preview_call = drawer.submit_own(_own_figure_calls(methods[0]))
        drawer.submit_checked(_comparison_figure_calls(methods))
        if baselines and len(methods) == 1:
            notes.append(f"no baseline detections are stored in {COMPARE_DIR}/ (the run was made with --no-report "
                         f"or --baselines none), so the detectors are not compared; calib run with the report on "
                         f"compares with OpenCV's corners (--baselines all adds SB and Harris), and so does calib "
                         f"compare")
        config = config_from_dict(methods[0].payload["config"])
        truth = None
        truth_path = run_dir / "truth.json"
        if truth_path.exists():
            from calib.report.truth import read_truth

            truth = read_truth(truth_path)
        ready = {}
        if meanwhile is not None:
            fast = meanwhile.result()
            # the run's own method as read here is the one the thread fitted (the same run.json, the same settings)
            if (early is not None and methods[0].source == early.source
                    and methods[0].payload.get("created") == early.payload.get("created")
                    and methods[0].payload["config"] == early.payload["config"]):
                ready[methods[0].method] = fast
        report, arrays = compute_report(methods, calibration_config=config.calibration, truth=truth, jobs=jobs,
                                        progress=progress, notes=notes, timings=timings, ready_holdouts=ready)
        report["run"]["folder"] = str(Path(folder if folder is not None else run_dir).resolve())
        per_view = _per_view_figure_calls(report)
        if per_view:  # 3 methods or more: drawn by the figure process too, while the preview is drawn here
            drawer.submit(per_view)
        t0 = time.perf_counter()
        # the preview is OpenCV's work alone: drawn here while the other process finishes its figures
        drawn = draw_all({"undistorted": preview_call}) if preview_call is not None else {}
        figures = _figures(methods, report, arrays, run_dir, {**drawer.result(), **drawn})
    finally:
        drawer.close()
    timings["figures"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start  # all but writing the files (milliseconds)
    report["timings_s"]["report"] = dict(timings)
    t0 = time.perf_counter()
    files = write_report(run_dir, report, figures)
    timings["write"] = time.perf_counter() - t0
    return ReportResult(files, report, report["verdict"]["text"], timings)


def build_report_or_reason(run_dir: str | Path, **options) -> str:
    """:func:`build_report` for a finished calibration; why it failed, or "".

    The report is optional: a failure is logged as a warning on the ``calib``
    logger and returned, never raised, so that it does not fail the
    calibration whose files are already written (Ctrl-C still stops it).
    """
    try:
        build_report(run_dir, **options)
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # noqa: BLE001 - see the docstring
        log.warning("%s: report failed: %s: %s", options.get("folder") or run_dir, type(exc).__name__, exc)
        return f"{type(exc).__name__}: {exc}"
    return ""


_WARM_UP: list[threading.Thread] = []
_WARM_UP_LOCK = threading.Lock()


def start_plotting_warm_up() -> threading.Thread:
    """Start :func:`calib.report.plots.warm_up` in a thread, once per process; return that thread.

    ``calib run`` calls it before the detection, whose work runs in worker processes, so that
    matplotlib's import and first text layout (about 1.5 s of CPU) are done by the time the report
    draws; :func:`build_report` calls it too, and a second call returns the first thread.
    """
    with _WARM_UP_LOCK:
        if not _WARM_UP:
            # not a daemon: the interpreter waits for it at exit (after a Ctrl-C too) instead of tearing down
            # under a thread inside matplotlib's C code, which crashed the process (SIGSEGV) half the time
            thread = threading.Thread(target=_warm_up_plotting, name="calib-report-preload")
            thread.start()
            _WARM_UP.append(thread)
        return _WARM_UP[0]


def _warm_up_plotting() -> None:
    try:
        from calib.report import plots

        plots.warm_up()
    except Exception:  # noqa: BLE001 - pragma: no cover - the figures report their own failure
        pass


# --------------------------------------------------------------------------- the numbers


def _single_threaded_blas() -> None:
    """In a worker process, keep numpy's BLAS to one thread.

    The workers already share the CPUs between them; a multi-threaded
    OpenBLAS on top of that oversubscribes them, and its threads' spinning
    makes the small matrix products and inverses of a calibration's
    covariance hundreds of times slower (0.1 s for a 123x123 inverse against
    0.5 ms on 2 CPUs).  Nothing is changed in the
    main process.
    """
    import multiprocessing

    from threadpoolctl import threadpool_limits

    if multiprocessing.parent_process() is None or getattr(_single_threaded_blas, "done", False):
        return
    _single_threaded_blas.done = True  # type: ignore[attr-defined]
    threadpool_limits(1)


def _holdout_task(image_points, board, image_size, i_view, config, sigma_px, train_mask, guess=None):
    _single_threaded_blas()
    t0 = time.perf_counter()
    h = metrics.holdout_view(image_points, board, image_size, i_view, config=config, sigma_px=sigma_px,
                             train_mask=train_mask, guess=guess)
    return h, time.perf_counter() - t0


def _crlb_task(synthetic):
    from calib.crlb import crlb_for_synthetic

    _single_threaded_blas()
    return crlb_for_synthetic(synthetic)


def _task(kind: str, args: tuple):
    return _holdout_task(*args) if kind == "holdout" else _crlb_task(*args)


THREADED_FITS = 120
"""Up to this many OpenCV hold-out fits run in threads of this process rather than in worker processes."""


def _threads_suffice(items: list[tuple[str, tuple]], calibration_config) -> bool:
    """Whether the hold-out fits are cheap enough for threads: OpenCV solves only (tens of milliseconds each,
    with the GIL released), no bounds, at most :data:`THREADED_FITS`; starting worker processes that import
    the calibration code costs more than the fits themselves."""
    backend = getattr(calibration_config, "backend", "opencv")
    return (backend == "opencv" and len(items) <= THREADED_FITS
            and all(kind == "holdout" for kind, _ in items))


def _thread_map(fn, items: list[tuple[str, tuple]], *, jobs: int) -> list:
    """``[fn(*item) for item in items]`` in `jobs` threads, in order.

    BLAS runs one thread here: :func:`build_report`, the only caller's
    caller, holds ``threadpool_limits(1)`` for the whole report.
    """
    from concurrent.futures import ThreadPoolExecutor

    if jobs <= 1 or len(items) <= 1:
        return [fn(*item) for item in items]
    with ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="calib-holdout") as pool:
        return list(pool.map(lambda item: fn(*item), items))


def _holdout_config(calibration_config):
    """The hold-out fits' calibration settings: the run's, without the outlier rounds (they train on what the
    full calibration kept); None without settings."""
    if calibration_config is None:
        return None
    return dataclasses.replace(calibration_config,
                               outliers=dataclasses.replace(calibration_config.outliers, enabled=False))


def _fast_holdouts(m: MethodData, primary: MethodData, calibration_config, seconds: dict[str, float]) -> list:
    """:func:`_gauss_newton_holdouts` of a method with at least 2 views and a lens, on the board and image size
    of the run's method `primary` and on its used views' inlier corners, as :func:`compute_report` sets them up."""
    from calib.observations import Board

    p = primary.payload
    cols, rows = (int(v) for v in p["pattern_size"])
    board = Board.chessboard((cols, rows), float(p["square_size"]), str(p.get("unit") or "unit"))
    image_size = (int(p["image_size"][0]), int(p["image_size"][1]))
    train_mask = (m.corner_status == "inlier") & m.used[:, None]
    return _gauss_newton_holdouts(m, board.object_points, image_size, train_mask,
                                  _holdout_config(calibration_config), seconds)


class _HoldoutsMeanwhile(threading.Thread):
    """:func:`_fast_holdouts` of the run's own method in a thread, started before the baselines calibrate.

    OpenCV's solver releases the GIL, so the fits (numpy, one BLAS thread) run beside the baseline's
    calibration instead of after it; :meth:`result` joins and hands them to :func:`compute_report`.
    """

    def __init__(self, m: MethodData, calibration_config) -> None:
        # not a daemon: at exit (after a Ctrl-C too) the interpreter waits for the fits (a fraction of a second)
        # instead of tearing down under a thread inside numpy's or OpenCV's C code
        super().__init__(name="calib-report-holdout")
        self._args = (m, calibration_config)
        self._out: tuple[list, float] | None = None
        self._error: BaseException | None = None

    def run(self) -> None:
        seconds: collections.defaultdict[str, float] = collections.defaultdict(float)
        try:
            out = _fast_holdouts(self._args[0], self._args[0], self._args[1], seconds)
            self._out = (out, seconds[self._args[0].method])
        except BaseException as exc:  # noqa: BLE001 - raised again by result(), in the report's thread
            self._error = exc

    def result(self) -> tuple[list, float]:
        self.join()
        if self._error is not None:
            raise self._error
        assert self._out is not None
        return self._out


def _gauss_newton_holdouts(m: MethodData, object_points: NDArray, image_size: tuple[int, int], train_mask: NDArray,
                           config, seconds: dict[str, float]) -> list:
    """:func:`calib.report.holdout.gauss_newton_holdouts` for an OpenCV calibration: per view
    ``(rms_px, residuals_px)`` or None (to be re-solved); all None for another backend or no config.
    Adds its wall seconds to ``seconds[m.method]``."""
    from calib.report.holdout import gauss_newton_holdouts

    # pinhole only: a fisheye lens's pose fit (Lens.fit_pose) fails, and its re-solve says so
    if (config is None or getattr(config, "backend", "opencv") != "opencv" or m.lens is None or m.lens.K is None
            or m.lens.model != "pinhole" or getattr(config, "model", None) != "pinhole"):
        return [None] * len(m.views)
    t0 = time.perf_counter()
    try:
        out = gauss_newton_holdouts(m.corners, object_points, image_size, m.lens, m.rvecs, m.tvecs, train_mask,
                                    config)
    except (np.linalg.LinAlgError, ValueError, ArithmeticError):
        out = [None] * len(m.views)
    seconds[m.method] += time.perf_counter() - t0
    return out


def _finite(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _pooled_rms(residuals: list[NDArray]) -> float:
    if not residuals:
        return float("nan")
    return metrics.rms_px(np.concatenate([r.reshape(-1, 2) for r in residuals]))


def _board_points(m: MethodData, i: int, object_points: NDArray) -> tuple[NDArray, str]:
    """Board-plane corners of view i of method m: by its pose, else by a homography."""
    if m.lens is None:
        raise ValueError(f"{m.method} has no calibration to take its corners to the board")
    rays = m.lens.unproject(m.corners[i])
    if np.isfinite(m.rvecs[i]).all() and np.isfinite(m.tvecs[i]).all():
        return metrics.corners_to_board(rays, m.rvecs[i], m.tvecs[i]), "pose"
    return metrics.corners_to_board_homography(rays[:, :2], object_points), "homography"


def compute_report(
    methods: list[MethodData],
    *,
    calibration_config=None,
    truth=None,
    jobs: int = 1,
    progress: bool = False,
    notes: list[str] | None = None,
    timings: dict[str, float] | None = None,
    ready_holdouts: dict[str, tuple[list, float]] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Every number of the report, from the methods' detections and calibrations.

    Parameters
    ----------
    methods : list of MethodData
        The run's method first (:func:`calib.report.compare.load_methods`).
    calibration_config : CalibrationConfig, optional
        How the hold-out calibrations are solved -- the run's settings.
    truth : SyntheticTruth, optional
        Ground truth of a synthetic run.
    jobs : int
        Worker processes for the hold-out calibrations.
    progress : bool
    notes : list of str, optional
        Remarks carried into the report.
    timings : dict, optional
        Filled with seconds per stage.
    ready_holdouts : dict, optional
        method -> (:func:`_fast_holdouts` of that method, its seconds), computed beforehand from the same
        MethodData (:func:`build_report` does the run's own while the baselines calibrate).

    Returns
    -------
    report : dict
        Plain numbers (JSON-ready once NaN becomes None); see docs/report.md.
    arrays : dict
        Per-method arrays for the figures (hold-out residuals, board points).
    """
    from calib.observations import Board

    timings = {} if timings is None else timings
    notes = list(notes or [])
    primary = methods[0]
    p = primary.payload
    cols, rows = (int(v) for v in p["pattern_size"])
    pattern = (cols, rows)
    square = float(p["square_size"])
    unit = str(p.get("unit") or "unit")
    image_size = (int(p["image_size"][0]), int(p["image_size"][1]))
    board = Board.chessboard(pattern, square, unit)
    object_points = board.object_points
    names = [m.method for m in methods]

    # Hold-out calibrations (and the synthetic bound) in worker processes.  Each trains on what the
    # method's full calibration kept -- its used views' inlier corners -- with the same model and
    # backend, so the outlier rounds need not be redone for every left-out view.
    holdout_config = _holdout_config(calibration_config)
    ready_holdouts = ready_holdouts or {}
    items: list[tuple[str, tuple]] = []
    keys: list[tuple[str, Any]] = []
    holdout: dict[str, list] = {m.method: [None] * len(m.views) for m in methods}
    holdout_cpu: collections.defaultdict[str, float] = collections.defaultdict(float)
    t0 = time.perf_counter()
    for m in methods:
        if m.lens is None or len(m.views) < 2:
            continue
        train_mask = (m.corner_status == "inlier") & m.used[:, None]
        # OpenCV's optimum without each view, by Gauss-Newton from the full one; what it cannot do is re-solved
        if m.method in ready_holdouts:
            fast, seconds = ready_holdouts[m.method]
            holdout_cpu[m.method] += seconds
        else:
            fast = _fast_holdouts(m, primary, calibration_config, holdout_cpu)
        for i in range(len(m.views)):
            if fast[i] is not None:
                holdout[m.method][i] = metrics.Holdout(*fast[i])
                continue
            items.append(("holdout", (m.corners, board, image_size, i, holdout_config, m.sigma_px,
                                      train_mask, m.lens)))
            keys.append((m.method, i))
    truth_views = [] if truth is None else [v for v in primary.files if v in truth.views]
    for name in truth_views:
        items.append(("crlb", (truth.synthetic_view(name),)))
        keys.append(("crlb", name))
    if not items:
        results = []
    elif _threads_suffice(items, calibration_config):
        results = _thread_map(_task, items, jobs=jobs)
    else:
        results = parallel_map(_task, items, jobs=jobs, progress=progress, desc="report", unit="fit")
    timings["holdout"] = time.perf_counter() - t0
    crlb: dict[str, NDArray] = {}
    for key, res in zip(keys, results):
        if key[0] == "crlb":
            crlb[key[1]] = res
        else:
            holdout[key[0]][key[1]] = res[0]
            holdout_cpu[key[0]] += res[1]

    # views every calibrated method found the board in: the comparison's common ground
    calibrated = [m for m in methods if m.lens is not None]
    common = [v for v in primary.files if calibrated and all(v in m.view_index for m in calibrated)]

    # tilt of each view, from the first calibrated method that has a pose for it
    tilt: dict[str, float] = {}
    for v in primary.files:
        for m in calibrated:
            j_view = m.view_index.get(v)
            if j_view is not None and np.isfinite(m.rvecs[j_view]).all():
                tilt[v] = metrics.view_tilt_deg(m.rvecs[j_view])
                break
    frontal = [v for v in common if tilt.get(v, 90.0) <= FRONTAL_TILT_DEG]

    per_view: dict[str, dict[str, dict[str, Any]]] = {v: {} for v in primary.files}
    summary: dict[str, dict[str, Any]] = {}
    arrays: dict[str, Any] = {"holdout_residuals": {}, "board_points": {}}
    for m in methods:
        eq_img: dict[str, metrics.DistanceVariance] = {}
        eq_board: dict[str, metrics.DistanceVariance] = {}
        hres: dict[str, NDArray] = {}
        for i, v in enumerate(m.views):
            eq_img[v] = metrics.corner_distance_variance(m.corners[i], pattern)
            row: dict[str, Any] = {
                "n_corners": int(np.isfinite(m.corners[i]).all(axis=1).sum()),
                "used": bool(m.used[i]) if m.lens is not None else None,
                "rms_px": _finite(metrics.rms_px(m.residuals_px[i], m.corner_status[i] == "inlier"))
                if m.lens is not None else None,
                "n_outliers": int(np.count_nonzero(m.corner_status[i] == "outlier")),
                "eq11_image_px2": _finite(eq_img[v].variance),
                "mean_distance_px": _finite(eq_img[v].mean),
            }
            if m.lens is not None:
                xy, mapping = _board_points(m, i, object_points)
                arrays["board_points"].setdefault(m.method, {})[v] = xy
                eq_board[v] = metrics.corner_distance_variance(xy, pattern)
                row["eq11_board_unit2"] = _finite(eq_board[v].variance)
                row["board_mapping"] = mapping
                h = holdout[m.method][i]
                if h is not None:
                    row["holdout_rms_px"] = _finite(h.rms_px)
                    if h.reason:
                        row["holdout_note"] = h.reason
                    if np.isfinite(h.rms_px):
                        hres[v] = h.residuals_px
            per_view[v][m.method] = row
        for j, v in enumerate(m.files):
            if v not in m.view_index:
                per_view[v][m.method] = {"status": m.status[j], "reason": m.reasons[j]}
            else:
                per_view[v][m.method].update(status=m.status[j], reason=m.reasons[j])
        arrays["holdout_residuals"][m.method] = hres
        summary[m.method] = _method_summary(m, eq_img, eq_board, hres, common, frontal, holdout_cpu[m.method])

    truth_block = None
    if truth is not None:
        truth_block = _truth_summary(methods, truth, crlb, common, pattern)

    views = [{"file": v, "tilt_deg": _finite(tilt.get(v, float("nan"))), "common": v in common,
              "methods": per_view[v]} for v in primary.files]
    rejected = [{"method": m.method, "file": v, "status": m.status[j], "reason": m.reasons[j]}
                for m in methods for j, v in enumerate(m.files) if m.status[j] not in ("used", "found")]
    outliers = {}
    for m in methods:
        outlier_rows: list[dict[str, Any]] = []
        for i, v in enumerate(m.views):
            for k in np.flatnonzero(m.corner_status[i] == "outlier"):
                outlier_rows.append({"file": v, "corner": int(k),
                                     "residual_px": _finite(np.linalg.norm(m.residuals_px[i, k]))})
        outliers[m.method] = outlier_rows
    verdict = _verdict(summary, names, common, unit, per_view)
    cal = p.get("calibration") or {}
    usability = _usability(primary, cal, image_size)
    report = {
        "kind": "calib report",
        "report_version": REPORT_VERSION,
        "calib_version": _version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "run": {
            "folder": "",
            "source": primary.source,
            "command": p.get("command"),
            "image_folder": p.get("image_folder"),
            "image_size": list(image_size),
            "pattern_size": list(pattern),
            "square_size": square,
            "unit": unit,
            "backend": cal.get("backend"),
            "model": cal.get("model"),
            "lensmodel": cal.get("lensmodel"),
            "n_images": len(primary.files),
            "image_counts": dict(collections.Counter(str(st) for st in primary.status)),
            "synthetic": truth is not None,
        },
        "units": {
            "rms_px": "px", "holdout_rms_px": "px", "eq11_image_px2": "px^2",
            "eq11_board_unit2": f"{unit}^2", "sigma_px": "px (per axis)", "seconds": "s",
            "tilt_deg": "degrees",
        },
        "primary": primary.method,
        "methods": names,
        "frontal_tilt_deg": FRONTAL_TILT_DEG,
        "common_views": common,
        "frontal_views": frontal,
        "usability": usability,
        "verdict": verdict,
        "summary": summary,
        "intrinsics": {m.method: _intrinsics(m) for m in methods},
        "views": views,
        "rejected": rejected,
        "outliers": outliers,
        "projection_uncertainty_px": cal.get("projection_uncertainty_px") or {},
        "truth": truth_block,
        "notes": notes,
        "timings_s": {"methods": {m.method: {"detect": m.timings_s.get("detect"),
                                             "calibrate": m.timings_s.get("calibrate"),
                                             "holdout_cpu": holdout_cpu[m.method]} for m in methods}},
        "figures": [],
    }
    return report, arrays


def _usability(m: MethodData, cal: dict[str, Any], image_size: tuple[int, int]) -> dict[str, Any] | None:
    """The report's first section (:func:`calib.report.usability.usability_block`); None without a calibration."""
    from calib.report.usability import usability_block

    if m.lens is None or not cal:
        return None
    return usability_block(corners=m.corners, residuals_px=m.residuals_px, corner_status=m.corner_status,
                           used=m.used, rvecs=m.rvecs, calibration=cal, image_size=image_size)


def _version() -> str:
    import calib

    return calib.__version__


def _method_summary(m: MethodData, eq_img, eq_board, hres, common, frontal, holdout_cpu) -> dict[str, Any]:
    located = np.isfinite(m.corners).all(axis=-1)
    sigma = m.sigma_px[located & np.isfinite(m.sigma_px)] if len(m.views) else np.zeros(0)
    s: dict[str, Any] = {
        "n_images": len(m.files),
        "n_board": len(m.views),
        "n_no_board": sum(st == "no board" for st in m.status),
        "n_used": int(np.count_nonzero(m.used)) if m.lens is not None else 0,
        "n_rejected": int(np.count_nonzero(~m.used)) if m.lens is not None else 0,
        "n_corners_located": int(located.sum()),
        "n_corners_missing": int((~located).sum()),
        "n_outlier_corners": int(np.count_nonzero(m.corner_status == "outlier")),
        "calibrated": m.lens is not None,
        "calibration_error": m.calibration_error,
        "rms_px": _finite(m.calibration["rms_px"]) if m.calibration else None,
        "detect_s": _finite(m.timings_s.get("detect", float("nan"))),
        "detect_per_image_s": _finite(np.mean(m.seconds)) if m.seconds else None,
        "calibrate_s": _finite(m.timings_s.get("calibrate", float("nan"))),
        "holdout_cpu_s": float(holdout_cpu),
    }
    c_img = [eq_img[v] for v in common if v in eq_img]
    f_img = [eq_img[v] for v in frontal if v in eq_img]
    c_board = [eq_board[v] for v in common if v in eq_board]
    s["eq11_image_px2"] = _finite(metrics.pooled_distance_variance(c_img))
    s["eq11_image_frontal_px2"] = _finite(metrics.pooled_distance_variance(f_img))
    s["n_frontal_views"] = len(f_img)
    s["eq11_board_unit2"] = _finite(metrics.pooled_distance_variance(c_board))
    s["eq11_board_all_unit2"] = _finite(metrics.pooled_distance_variance(list(eq_board.values())))
    s["holdout_rms_px"] = _finite(_pooled_rms([hres[v] for v in common if v in hres]))
    s["holdout_rms_all_px"] = _finite(_pooled_rms(list(hres.values())))
    per_view = [metrics.rms_px(hres[v]) for v in common if v in hres]
    s["holdout_median_px"] = _finite(np.median(per_view)) if per_view else None
    s["n_holdout_views"] = len(per_view)
    # the refiner's own uncertainty, and how it compares with what the calibration saw
    s["sigma_n"] = int(sigma.size)
    s["sigma_median_px"] = _finite(np.median(sigma)) if sigma.size else None
    s["sigma_p90_px"] = _finite(np.percentile(sigma, 90)) if sigma.size else None
    s["sigma_max_px"] = _finite(sigma.max()) if sigma.size else None
    inlier = (m.corner_status == "inlier") & np.isfinite(m.sigma_px) & np.isfinite(m.residuals_px).all(axis=-1)
    if m.lens is not None and inlier.any():
        per_axis = math.sqrt(float(np.mean(np.sum(m.residuals_px[inlier] ** 2, axis=-1))) / 2.0)
        s["residual_per_axis_over_sigma"] = _finite(per_axis / math.sqrt(float(np.mean(m.sigma_px[inlier] ** 2))))
    else:
        s["residual_per_axis_over_sigma"] = None
    statuses = collections.Counter(str(st) for im in m.payload["images"] for st in (im.get("detector_status") or []))
    s["detector_status"] = dict(statuses)
    return s


def _intrinsics(m: MethodData) -> dict[str, Any]:
    if m.calibration is None:
        return {}
    names = m.calibration.get("param_names") or []
    values = m.calibration.get("intrinsics") or []
    std = m.calibration.get("param_std") or [None] * len(values)
    return {n: {"value": v, "std": s} for n, v, s in zip(names[:4], values[:4], std[:4])}


def _truth_summary(methods: list[MethodData], truth, crlb: dict[str, NDArray], common: list[str], pattern):
    from calib.report.truth import compare_to_truth
    from calib.synth import reorder_to_truth

    out: dict[str, Any] = {
        "blur_sigma_px": float(truth.render["blur_sigma"]),
        "noise_sigma_levels": float(truth.render["noise_sigma"]),
        "camera": {"fx": float(truth.camera.K[0, 0]), "fy": float(truth.camera.K[1, 1]),
                   "cx": float(truth.camera.K[0, 2]), "cy": float(truth.camera.K[1, 2])},
        "methods": {},
    }
    K = truth.camera.K
    true_k = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}
    for m in methods:
        err, bound = [], []
        for v in common:
            if v not in truth.views or v not in m.view_index or v not in crlb:
                continue
            q_true = truth.views[v]["corners"]
            q = reorder_to_truth(m.corners[m.view_index[v]], q_true, pattern)
            ok = np.isfinite(q).all(axis=1)
            err.append(np.linalg.norm(q[ok] - q_true[ok], axis=1))
            bound.append(crlb[v][ok])
        e = np.concatenate(err) if err else np.zeros(0)
        b = np.concatenate(bound) if bound else np.zeros(0)
        row: dict[str, Any] = {
            "n_corners": int(e.size),
            "corner_rms_px": _finite(np.sqrt(np.mean(e**2))) if e.size else None,
            "crlb_rms_px": _finite(np.sqrt(np.mean(b**2))) if b.size else None,
        }
        row["corner_over_crlb"] = (_finite(row["corner_rms_px"] / row["crlb_rms_px"])
                                   if row["corner_rms_px"] is not None and row["crlb_rms_px"] else None)
        if m.lens is not None:
            proj = compare_to_truth(m.lens, truth.camera)
            row["projection_rms_px"] = _finite(proj["rms"])
            row["projection_max_px"] = _finite(proj["max"])
            cal = m.calibration or {}
            values = dict(zip(cal.get("param_names", []), cal.get("intrinsics", [])))
            row["intrinsics_error_px"] = {k: _finite(values[k] - true_k[k]) for k in true_k if k in values}
        out["methods"][m.method] = row
    return out


def _fmt(v) -> str:
    from calib.report.render import fmt

    return fmt(v)


def _verdict(summary: dict[str, dict], names: list[str], common: list[str], unit: str,
             per_view: dict[str, dict[str, dict[str, Any]]] | None = None) -> dict[str, Any]:
    """Which detector gave the lowest hold-out error and corner-distance variance, and whether that is real.

    The hold-out figure is the median over the common views of each view's hold-out RMS: a view that
    covers a part of the image no other view does is extrapolated when it is left out, for every
    detector alike, and its large error would otherwise decide the comparison (the pooled RMS is in
    the summary table).  A winner is claimed only where the paired per-view sign test of the best
    against the runner-up (:func:`calib.report.significance.paired_sign_test`) gives p < 0.05;
    otherwise the text says the difference is within its uncertainty.
    """
    from calib.report.significance import ALPHA, paired_sign_test

    out: dict[str, Any] = {"n_common_views": len(common), "alpha": ALPHA,
                           "test": "two-sided sign test on the per-view values of the common views"}
    sentences = []
    for key, view_key, label, u in (
            ("holdout_median_px", "holdout_rms_px", "hold-out reprojection error (median of the views)", "px"),
            ("eq11_board_unit2", "eq11_board_unit2", "corner-distance variance on the board (eq. 11)",
             f"{unit}\u00b2")):
        values = {n: summary[n].get(key) for n in names}
        ranked = sorted((v, n) for n, v in values.items() if v is not None)
        entry: dict[str, Any] = {"values": values, "best": None, "runner_up": None, "factor": None,
                                 "ratio_to_best": {}, "sign_test": None, "winner": None}
        if ranked:
            best_value, best = ranked[0]
            entry["best"] = best
            entry["ratio_to_best"] = {n: (v / best_value if best_value else None) for v, n in ranked}
            listing = ", ".join(f"{n} {_fmt(v)} {u}" for v, n in ranked)
            if len(ranked) > 1:
                second_value, second = ranked[1]
                entry["runner_up"] = second
                entry["factor"] = second_value / best_value if best_value else None
                test = None
                if per_view is not None:
                    a = [_num(per_view[v].get(best, {}).get(view_key)) for v in common]
                    b = [_num(per_view[v].get(second, {}).get(view_key)) for v in common]
                    test = paired_sign_test(a, b)
                entry["sign_test"] = test
                if test is not None and test["significant"]:
                    entry["winner"] = best
                    text = (f"{label}: {listing}; {best} is lower than {second} in {test['a_lower']} of "
                            f"{test['n']} views (sign test p = {test['p']:.2g}), so {best} is better")
                elif test is not None:
                    text = (f"{label}: {listing}; {best} is lower than {second} in only {test['a_lower']} of "
                            f"{test['n']} views (sign test p = {test['p']:.2g}, {ALPHA:g} needed), so the "
                            f"difference is within its uncertainty: no winner")
                else:
                    text = f"{label}: {listing}"
            else:
                text = f"{label}: {listing}"
            sentences.append(text)
        out[key] = entry
    if len(names) == 1 and sentences:
        out["text"] = (f"Only {names[0]}'s corners are in this run folder, so no detector is compared. "
                       + ". ".join(s[0].upper() + s[1:] for s in sentences) + ".")
    elif not common:
        out["text"] = "No view was found by every calibrated method, so the methods cannot be compared."
    elif not sentences:
        out["text"] = f"No method gave a hold-out error or an eq. (11) variance on the {len(common)} common views."
    else:
        out["text"] = (f"On the {len(common)} views every method found, per view, lower is better. "
                       + ". ".join(s[0].upper() + s[1:] for s in sentences) + ".")
    return out


def _num(v) -> float:
    return float("nan") if v is None else float(v)


# --------------------------------------------------------------------------- figures


def _own_figure_calls(m: MethodData) -> dict[str, tuple[Any, tuple, dict]]:
    """The figures of the run's own method drawn from its arrays alone, as name -> (function, args, kwargs):
    the coverage, the uncertainty map and the undistorted preview (the first section's)."""
    from calib.calibrate.valid_region import VALID_REGION_LEVEL_PX
    from calib.report import plots

    p = m.payload
    image_size = (int(p["image_size"][0]), int(p["image_size"][1]))
    pattern = (int(p["pattern_size"][0]), int(p["pattern_size"][1]))
    calls: dict[str, tuple[Any, tuple, dict]] = {
        "coverage": (plots.plot_coverage, (m.corners, pattern, image_size), {}),
    }
    cal = m.calibration or {}
    if cal.get("projection_uncertainty_grid"):
        region = cal.get("valid_region") or {}
        polygon = region.get("polygon_px")
        calls["uncertainty_map"] = (plots.plot_uncertainty_map, (cal["projection_uncertainty_grid"], image_size),
                                    {"level_px": float(region.get("level_px") or VALID_REGION_LEVEL_PX),
                                     "region_px": None if polygon is None else np.asarray(polygon, dtype=np.float64)})
    calls["undistorted"] = (_preview_figure, (m, image_size), {})
    return calls


def _comparison_figure_calls(methods: list[MethodData]) -> dict[str, tuple[Any, tuple, dict]]:
    """The figures of every calibrated method drawn from their arrays alone (residuals), as
    :func:`_own_figure_calls`; they need none of the report's numbers."""
    from calib.report import plots

    p = methods[0].payload
    image_size = (int(p["image_size"][0]), int(p["image_size"][1]))
    pattern = (int(p["pattern_size"][0]), int(p["pattern_size"][1]))
    calibrated = [m for m in methods if m.lens is not None]
    # the corners each calibration kept: inliers and outliers of its used views (rejected views left out)
    status = {m.method: np.where(m.used[:, None], m.corner_status, "rejected view") for m in calibrated}
    return {
        "residual_vectors": (plots.plot_residual_vectors,
                             ({m.method: (m.corners, m.residuals_px, status[m.method]) for m in calibrated},
                              image_size), {}),
        "residual_histogram": (plots.plot_residual_histogram,
                               ({m.method: np.linalg.norm(m.residuals_px[status[m.method] == "inlier"], axis=-1)
                                 for m in calibrated},), {}),
        "board_error": (plots.plot_board_error,
                        ({m.method: (m.residuals_px, status[m.method]) for m in calibrated}, pattern), {}),
    }


def _data_figure_calls(methods: list[MethodData]) -> dict[str, tuple[Any, tuple, dict]]:
    """Every figure drawn from the methods' arrays alone: :func:`_own_figure_calls` of the first method and
    :func:`_comparison_figure_calls`."""
    return {**_own_figure_calls(methods[0]), **_comparison_figure_calls(methods)}


Call = tuple[Any, tuple, dict]


def figures_ahead() -> FiguresAhead | None:
    """An empty :class:`FiguresAhead` on this process's running figure process; None if none is running."""
    from calib.report.figproc import running_figure_process

    process = running_figure_process()
    return None if process is None else FiguresAhead(process)


def submit_coverage_ahead(ahead: FiguresAhead, records: list, pattern_size: tuple[int, int],
                          image_size: tuple[int, int] | None) -> None:
    """Start drawing the coverage figure from the detection's records, before the calibration.

    The coverage needs only the corners of the images that show the board (those the calibration then
    uses or rejects), so ``calib run`` submits it as soon as the detection is done, and the figure process
    draws it while this process calibrates.  Only for boards whose every found view has all its corners
    (a chessboard): a partial view's corners are written by id (run.json), which :func:`submit_own_figures`
    leaves to the record.

    Parameters
    ----------
    ahead : FiguresAhead
    records : list of ImageRecord
        The detection's records; those with status ``found`` are the calibration's views, in order.
    pattern_size : (int, int)
        (cols, rows) of the board's inner corners.
    image_size : (int, int) or None
        (width, height), pixels.
    """
    from calib.observations import STATUS_FOUND
    from calib.report import plots

    cols, rows = int(pattern_size[0]), int(pattern_size[1])
    found = [r.corners for r in records if r.status == STATUS_FOUND and r.corners is not None]
    if image_size is None or not found or any(c.shape != (cols * rows, 2) for c in found):
        return
    corners = np.stack([np.asarray(c, dtype=np.float64) for c in found])
    ahead.submit_ahead({"coverage": (plots.plot_coverage, (corners, (cols, rows),
                                                            (int(image_size[0]), int(image_size[1]))), {})})


def submit_own_figures(ahead: FiguresAhead, payload: dict[str, Any]) -> None:
    """Start drawing the run's own figures from its run.json document, before run.json is written.

    ``calib run`` calls it right after the calibration, so that the figure
    process (:mod:`calib.report.figproc`) draws them while this process writes
    the camera files and the report computes its baseline; without it they
    were drawn after that, on the report's critical path.  A figure already in
    `ahead` (the coverage, :func:`submit_coverage_ahead`) is not submitted again.

    Parameters
    ----------
    ahead : FiguresAhead
    payload : dict
        ``RunResult.to_record("run")``, as :func:`calib.pipeline.write_run_files` will write it (it is made
        JSON-plain here, as run.json reads back, so that the figures are drawn from the same arrays).
    """
    from calib.io.run_json import to_jsonable

    if payload.get("calibration") is None:
        return
    calls = _own_figure_calls(method_data(to_jsonable(payload), RUN_JSON))
    calls.pop("undistorted", None)  # OpenCV's, drawn by the report itself
    ahead.submit_ahead(calls)


def _submit_comparison_ahead(drawer: _Prerender | FiguresAhead, primary: MethodData,
                             payloads: dict[str, dict[str, Any]]) -> None:
    """Hand the comparison's figures to the figure process as soon as the baselines are calibrated, from their
    payloads (made JSON-plain, as compare/*.json read back), before those files are written and read again;
    :meth:`FiguresAhead.submit_checked` keeps them if they equal the ones the report then reads."""
    from calib.io.run_json import to_jsonable

    if not isinstance(drawer, FiguresAhead):
        return  # the thread draws in order anyway, after the report has read the files
    methods = [primary]
    for name, payload in payloads.items():
        if name != primary.method:
            m = method_data(to_jsonable(payload), f"{COMPARE_DIR}/{name}.json")
            if m.files == primary.files:
                methods.append(m)
    drawer.submit_ahead(_comparison_figure_calls(methods))


def _same_inputs(a: Any, b: Any) -> bool:
    """Whether two figure calls' arguments are equal: arrays element for element (NaN equal to NaN) and of the
    same dtype, containers item for item, the rest by ``==``."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_inputs(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same_inputs(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and bool(a == b)


class _Prerender(threading.Thread):
    """Draws the figure calls given to :meth:`submit`, in order, in the background; :meth:`result` waits for them.

    One thread draws them all, one after the other (matplotlib's font cache is not shared safely between
    threads); :meth:`close` must follow, as :meth:`result` does, or the thread waits for more forever.
    """

    def __init__(self) -> None:
        super().__init__(name="calib-report-figures")  # not a daemon, as start_plotting_warm_up's thread
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._out: dict[str, Any] = {}

    def submit(self, calls: dict[str, tuple[Any, tuple, dict]]) -> None:
        self._queue.put(calls)

    submit_checked = submit

    def submit_own(self, calls: dict[str, tuple[Any, tuple, dict]]) -> None:
        """:meth:`submit` the run's own figures, the preview too; returns None (no call is held back)."""
        self.submit(calls)

    def run(self) -> None:
        start_plotting_warm_up().join()  # matplotlib's first import and text layout, in one thread at a time
        while (calls := self._queue.get()) is not None:
            try:
                self._out.update(draw_all(calls))
            except Exception:  # noqa: BLE001 - pragma: no cover - _figures draws what is missing in the foreground
                pass

    def close(self) -> None:
        """Stop after what was submitted, and wait for it (again: returns at once)."""
        if self.is_alive():
            self._queue.put(None)
            self.join()

    def result(self) -> dict[str, Any]:
        self.close()
        return self._out


class FiguresAhead:
    """The figure process (:mod:`calib.report.figproc`) behind :class:`_Prerender`'s methods, and the figures
    submitted to it before the report has read their inputs back from the run folder.

    ``calib run`` makes one (:func:`figures_ahead`) before its detection; :func:`submit_coverage_ahead` (after
    the detection) and :func:`submit_own_figures` (after the calibration) add to it, and :func:`build_report`
    (``ahead=``) goes on with it.  The undistorted preview is OpenCV's work, not matplotlib's:
    :meth:`submit_own` holds it back, for the report to draw while the process draws the rest.  Calls the
    process cannot take are left out of :meth:`result`, and :func:`_figures` draws them in this process.
    """

    def __init__(self, process: FigureProcess) -> None:
        self.process = process
        self._futures: list[Future] = []
        self._out: dict[str, Any] = {}
        self._ahead: dict[str, tuple[Call, Future]] = {}

    def submit_ahead(self, calls: dict[str, Call]) -> None:
        """Submit each call not already submitted ahead, one future each, before the report has read its
        inputs back: :meth:`submit_checked` uses it if it equals the report's call; :meth:`close` stops the
        process if the run ends while it is drawn (the figures reach ``--out`` only in the report's files)."""
        for name, call in calls.items():
            if name in self._ahead:
                continue
            future = self.process.submit({name: call})
            if future is not None:
                self._ahead[name] = (call, future)
                self._futures.append(future)

    def submit(self, calls: dict[str, Call]) -> None:
        future = self.process.submit(calls)
        if future is not None:
            self._futures.append(future)

    def submit_checked(self, calls: dict[str, Call]) -> None:
        """:meth:`submit` the calls but those submitted ahead with the same function and inputs; one submitted
        ahead from other inputs is dropped from the result (and drawn again here)."""
        rest = {}
        for name, call in calls.items():
            early = self._ahead.pop(name, None)
            if early is not None:
                if early[0][0] is call[0] and _same_inputs(early[0][1:], call[1:]):
                    continue
                self._futures.remove(early[1])  # drawn from other inputs: not this report's figure
            rest[name] = call
        if rest:
            self.submit(rest)

    def submit_own(self, calls: dict[str, tuple[Any, tuple, dict]]) -> tuple[Any, tuple, dict] | None:
        """:meth:`submit_checked` all but the preview; returns the preview's call (None if there is none)."""
        calls = dict(calls)
        preview = calls.pop("undistorted", None)
        self.submit_checked(calls)
        return preview

    def result(self) -> dict[str, Any]:
        unmatched = [future for _, future in self._ahead.values()]  # submitted ahead, never asked for
        self._out.update(self.process.collect([f for f in self._futures if all(f is not u for u in unmatched)]))
        self._futures, self._ahead = unmatched, {}  # left to finish; :meth:`close` stops the process for them
        return self._out

    def close(self) -> None:
        """Forget the figures not collected: the process is stopped if it still draws one of them (after
        :meth:`result`, those submitted ahead and never asked for; before it, a failed or interrupted report's
        or run's)."""
        futures, self._futures = self._futures, []
        self.process.discard(futures)


def _figure_drawer(ahead: FiguresAhead | None = None) -> _Prerender | FiguresAhead:
    """Where the figures are drawn meanwhile: the figure process (`ahead`, when it is on the running one),
    else (it cannot start) a thread, started."""
    process = start_figure_process()
    if process is not None:
        return ahead if ahead is not None and ahead.process is process else FiguresAhead(process)
    drawer = _Prerender()
    drawer.start()
    return drawer


def _per_view_figure_calls(report: dict) -> dict[str, Call]:
    """The per-view bar charts, drawn from the report's numbers when it compares
    :data:`PER_VIEW_FIGURES_FROM` methods or more (else none), as name -> (function, args, kwargs)."""
    from calib.report import plots

    if len(report["methods"]) < PER_VIEW_FIGURES_FROM:
        return {}
    n = len(report["views"])

    def per_view(key: str) -> dict[str, list]:
        return {m: [report["views"][j]["methods"].get(m, {}).get(key) for j in range(n)] for m in report["methods"]}

    views = [v["file"] for v in report["views"]]
    unit = report["run"]["unit"]
    return {
        "view_errors": (plots.plot_view_errors, (views, per_view("rms_px"), per_view("holdout_rms_px")), {}),
        "eq11_views": (plots.plot_view_values, (views, per_view("eq11_board_unit2")),
                       {"ylabel": f"eq. (11), {unit}\u00b2", "log": True}),
    }


def _figures(methods: list[MethodData], report: dict, arrays: dict, run_dir: Path,
             prerendered: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    from calib.report import plots

    figs = []
    rep_run = report["run"]
    image_size = tuple(rep_run["image_size"])
    data_calls = _data_figure_calls(methods)
    prerendered = dict(prerendered or {})

    def add(name, title, caption, fn=None, *args, **kwargs):
        try:
            if name in prerendered:
                png = prerendered[name]
                if isinstance(png, Exception):
                    raise png
            elif fn is None:
                fn, args, kwargs = data_calls[name]
                png = fn(*args, **kwargs)
            else:
                png = fn(*args, **kwargs)
        except Exception as exc:  # a figure must not cost the report its numbers
            log.warning("report figure %s failed: %s: %s", name, type(exc).__name__, exc)
            report["notes"].append(f"figure {name} could not be drawn ({type(exc).__name__}: {exc})")
            return
        if png is not None:
            figs.append({"name": name, "title": title, "caption": caption, "png": png})

    per_view = _per_view_figure_calls(report)
    if per_view:
        fn, args, kwargs = per_view["view_errors"]
        add("view_errors", "Per-view error for each method",
            "Top: RMS reprojection error of each view in the calibration (inlier corners). Bottom: hold-out error "
            "(intrinsics from the other views, pose refitted). Pixels; a missing bar means no board or no "
            "calibration.", fn, *args, **kwargs)
        fn, args, kwargs = per_view["eq11_views"]
        add("eq11_views", "Eq. (11) corner-distance variance per view",
            f"Board-plane form, {rep_run['unit']}\u00b2, log scale: variance of the distances between adjacent "
            f"corners mapped to the board plane, per view.", fn, *args, **kwargs)
    add("residual_vectors", "Residual vectors over the image",
        "Calibration residuals (observed minus projected) of the corners of the used views, drawn at the corner "
        "and scaled per panel as its key says; outlier corners in red; rejected views are left out.")
    add("residual_histogram", "Residual histogram",
        "Length of the calibration residual of every inlier corner of the used views, pixels, per method.")
    primary = methods[0]
    add("coverage", "Coverage of the sensor",
        f"Where the corners of {primary.method} fell on the {image_size[0]}x{image_size[1]} sensor: each view's "
        f"board outline, its corners, and the count of corners per cell.")
    add("board_error", "Per-corner error against position on the board",
        "RMS over the used views of each corner's calibration residual (inliers), at the corner's place on the "
        "board (each method's own grid order), pixels.")
    if report.get("truth"):
        add("truth", "Error against the ground truth and the Cramér–Rao bound",
            "RMS radial corner error against the true corners, and the bound for the same corners (pixels).",
            plots.plot_truth, report["truth"]["methods"])
    cal = primary.calibration or {}
    usability = report.get("usability") or {}
    if "uncertainty_map" in data_calls:
        grid = cal["projection_uncertainty_grid"]
        add("uncertainty_map", "Projection uncertainty over the image",
            f"Worst-direction 1-sigma of the projection of a far-away point, from the calibration's sampling "
            f"uncertainty (mrcal's mean-pcam method), on a {len(grid['x_px'])}x{len(grid['y_px'])} grid, pixels, "
            f"log colour scale; the blue line is the {usability.get('level_px', 1.0):g} px contour, the dashed "
            f"white line the valid region written to the .cameramodel. It does not include lens-model error.")
    elif cal.get("backend") == "mrcal" and (run_dir / "camera.cameramodel").exists():
        add("projection_uncertainty", "Projection uncertainty (mrcal)",
            "Worst-direction 1-sigma of the projection of a far-away point, from the calibration's sampling "
            "uncertainty (mrcal's projection_uncertainty, at infinity), pixels. It does not include lens-model "
            "error.", plots.plot_projection_uncertainty, run_dir / "camera.cameramodel")
    preview = prerendered["undistorted"] if "undistorted" in prerendered else _preview_figure(primary, image_size)
    if isinstance(preview, Exception):
        log.warning("report figure undistorted failed: %s: %s", type(preview).__name__, preview)
        report["notes"].append(f"figure undistorted could not be drawn ({type(preview).__name__}: {preview})")
    elif isinstance(preview, str):
        report["notes"].append(f"the undistorted preview is left out: {preview}")
    elif preview is not None:
        figs.append(preview)
    return figs


def _preview_figure(m: MethodData, image_size) -> dict[str, Any] | str | None:
    """The undistorted preview (:mod:`calib.report.preview`) of up to 3 used views.

    None when there is nothing to preview (no lens, no views, no image folder
    recorded, e.g. ``calib compare``); a one-line reason, for the report's
    notes, when the run's photos cannot be read any more (the folder was moved
    or deleted before ``calib report``).
    """
    from calib.report.preview import choose_views, preview_jpeg, read_views

    folder = m.payload.get("image_folder")
    if m.lens is None or not folder or not len(m.views):
        return None
    if not Path(folder).is_dir():
        return f"the run's image folder {folder} is not found"
    chosen = choose_views(m.corners, m.used, tuple(image_size))
    images = read_views(Path(folder), [m.views[i] for i in chosen])
    views = [(m.views[i], img, m.corners[i]) for i, img in zip(chosen, images) if img is not None]
    if not views:
        return f"none of the chosen views ({', '.join(m.views[i] for i in chosen)}) can be read in {folder}"
    p = m.payload
    try:
        data = preview_jpeg(views, m.lens, (int(p["pattern_size"][0]), int(p["pattern_size"][1])))
    except Exception as exc:  # noqa: BLE001 - a figure must not cost the report its numbers
        log.warning("report figure undistorted failed: %s: %s", type(exc).__name__, exc)
        return None
    return {"name": "undistorted", "format": "jpeg", "png": data,
            "title": "Undistorted preview",
            "caption": f"{len(views)} of the used views as taken (left) and resampled through the fitted lens to an "
                       f"ideal pinhole camera (right). The lines join the first and last corner of each board row "
                       f"and column: on the photo the corners (dots) bow away from them where the lens bends lines; "
                       f"undistorted they lie on them. Views chosen for corners farthest from the image centre."}


def compare_detectors(
    image_dir: str | Path,
    config,
    out_dir: str | Path,
    *,
    jobs: int | None = None,
    progress: bool = False,
) -> ReportResult:
    """The detector comparison alone: every method detected and calibrated, then the report.

    What ``calib compare`` runs: no camera files are written, only
    ``compare/`` (each method's corners and calibration) and the report.

    Parameters
    ----------
    image_dir : str or Path
        Folder of board photos.
    config : Config
        Board, detector (its method leads the report) and calibration settings.
    out_dir : str or Path
        Where ``compare/`` and the report go (created if needed).
    jobs : int, optional
        Worker processes; default all CPUs.
    progress : bool

    Returns
    -------
    ReportResult

    Raises
    ------
    InputError
        Missing or empty image folder, images of different sizes.
    CalibrationError
        No method could calibrate from these images.
    """
    from calib.errors import CalibrationError

    jobs = default_jobs() if jobs is None else int(jobs)
    out_dir = Path(out_dir)
    start_figure_process()  # it imports matplotlib while the methods detect
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out_dir}: cannot create the output folder ({exc.strerror or exc})") from None
    t0 = time.perf_counter()
    run_comparison(image_dir, config, out_dir, methods=compared_methods(config.detector.method), jobs=jobs,
                   progress=progress)
    seconds = time.perf_counter() - t0
    result = build_report(out_dir, detect=False, jobs=jobs, progress=progress)
    if not any(result.report["summary"][m]["calibrated"] for m in result.report["methods"]):
        raise CalibrationError(f"{image_dir}: no method could calibrate: "
                               + "; ".join(f"{m}: {result.report['summary'][m]['calibration_error']}"
                                           for m in result.report["methods"]))
    result.timings_s = {"detect_and_calibrate": seconds, **result.timings_s}
    return result
