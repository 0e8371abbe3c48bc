"""Detector comparison: calib's corners and the baselines', calibrated the same way.

For each method, :func:`run_comparison` runs the run's own pipeline
(:func:`calib.pipeline.run_calibration` without output files) on the same
image folder with the same configuration, changing only
``detector.method``; the detections and the calibration are stored as
``compare/<method>.json`` in the run's ``run.json`` schema, so that
``calib report RUN_DIR`` rebuilds the report from them without detecting
again.  :func:`load_methods` reads them back, together with the run's own
``run.json``, as :class:`MethodData` arrays.

Layout of a run folder::

    run.json                    the run's own method (calib run)
    camera.cameramodel          (mrcal runs) with its optimisation inputs
    compare/index.json          which methods, for which run
    compare/<method>.json       one per compared method, run.json schema
    truth.json                  (synthetic runs, calib demo) the ground truth
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from calib.calibrate.lens import Lens
from calib.errors import CalibrationError, ConfigError, InputError

__all__ = [
    "BASELINE_METHODS",
    "BASELINE_SETS",
    "CHEAP_BASELINES",
    "baseline_methods",
    "CALIB_METHOD",
    "COMPARE_DIR",
    "MethodData",
    "REFINES_COARSE",
    "compared_methods",
    "config_from_dict",
    "load_methods",
    "method_data",
    "run_comparison",
]

log = logging.getLogger("calib")

CALIB_METHOD = "subpixel-edge"
"""calib's own detector."""

BASELINE_METHODS = ("opencv", "sb", "harris")
"""What calib is compared against: ``findChessboardCorners`` + ``cornerSubPix``
(11x11), ``findChessboardCornersSB`` (``CALIB_CB_ACCURACY``), and the Harris
baseline of the paper's comparison (:func:`calib.baselines.harris_refine`)."""

CHEAP_BASELINES = ("opencv",)
"""What a default run compares against: OpenCV's classic corners, the cheap one
(``findChessboardCornersSB`` and Harris take most of a run's time; ``--baselines all``)."""

BASELINE_SETS = ("cheap", "all", "none")

COMPARE_DIR = "compare"
INDEX_NAME = "index.json"
RUN_JSON = "run.json"

_USED, _REJECTED = "used", "rejected"


def compared_methods(primary: str, *, baselines: bool = True) -> list[str]:
    """The methods a report compares, the run's own first.

    Examples
    --------
    >>> compared_methods("subpixel-edge")
    ['subpixel-edge', 'opencv', 'sb', 'harris']
    >>> compared_methods("opencv")
    ['opencv', 'subpixel-edge', 'sb', 'harris']
    >>> compared_methods("paper", baselines=False)
    ['paper']
    """
    if not baselines:
        return [primary]
    return [primary] + [m for m in (CALIB_METHOD, *BASELINE_METHODS) if m != primary]


def baseline_methods(primary: str, which: str = "cheap") -> list[str]:
    """The methods a run compares its own against, for ``--baselines cheap|all|none``.

    Examples
    --------
    >>> baseline_methods("subpixel-edge"), baseline_methods("opencv")
    (['opencv'], ['subpixel-edge'])
    >>> baseline_methods("subpixel-edge", "all"), baseline_methods("sb", "none")
    (['opencv', 'sb', 'harris'], [])
    """
    if which not in BASELINE_SETS:
        raise ValueError(f"baselines must be one of {', '.join(BASELINE_SETS)}; got {which!r}")
    if which == "none":
        return []
    if which == "all":
        return compared_methods(primary)[1:]
    if primary in CHEAP_BASELINES:  # a run of OpenCV's own corners is compared with calib's
        return [CALIB_METHOD]
    return list(CHEAP_BASELINES)


def config_from_dict(d: dict[str, Any]):
    """The run's :class:`calib.config.Config` from run.json's ``config`` (see :meth:`calib.config.Config.from_dict`).

    Validated again by :func:`calib.config.parse_config`; run.json files of
    calib 0.1.0 are read too.

    Raises
    ------
    ConfigError
        ``run.json: key.path: problem`` when the stored config is not valid.
    """
    from calib.config import Config

    return Config.from_dict(d, source=RUN_JSON)


def _with_method(config, method: str):
    return dataclasses.replace(config, detector=dataclasses.replace(config.detector, method=method))


def _method_payload(run, command: str, error: str = "") -> dict[str, Any]:
    # the run.json schema, from the pipeline's own record, so both read the same way
    payload = run.to_record(command)
    payload["calibration_error"] = error
    return payload


REFINES_COARSE = ("subpixel-edge", "paper", "opencv", "harris")
"""The methods that refine the classic board finder's coarse corners (all but ``sb``)."""


def _earlier_records(image_dir: Path, run_payload: dict[str, Any] | None, config) -> list | None:
    """The run's images as records with their coarse corners, if another refiner can start from them.

    None unless the run used the same board finder, pattern and detector
    flags on a chessboard, and every image where it found the board stored
    its coarse corners (run.json's ``coarse_corners``).
    """
    from calib.observations import STATUS_FOUND, STATUS_REJECTED, STATUS_USED, ImageRecord

    if run_payload is None or config.board.type != "chessboard" or config.detector.method not in REFINES_COARSE:
        return None
    try:
        earlier = config_from_dict(run_payload["config"])
    except (KeyError, ConfigError):
        return None
    if (earlier.detector.method not in REFINES_COARSE or earlier.detector.coarse != config.detector.coarse
            or earlier.detector.flags != config.detector.flags or earlier.board != config.board):
        return None
    records = []
    for im in run_payload.get("images", []):
        board = im["status"] in (STATUS_USED, STATUS_REJECTED, STATUS_FOUND)
        coarse = im.get("coarse_corners")
        if board and coarse is None:
            return None
        size = tuple(im["image_size"]) if im.get("image_size") else None
        rec = ImageRecord(image_dir / im["file"], STATUS_FOUND if board else im["status"],
                          reason=im.get("reason") or "", image_size=size,
                          coarse=None if coarse is None else np.array(coarse, dtype=np.float64))
        rec.named(im["file"])
        records.append(rec)
    return records


def _run_lens(run_payload: dict[str, Any] | None) -> Lens | None:
    """The run's own calibrated lens, from its run.json (None without one)."""
    cal = None if run_payload is None else run_payload.get("calibration")
    if not cal:
        return None
    try:
        return Lens.from_dict(cal)
    except (KeyError, TypeError, ValueError):
        return None


def _refine_and_calibrate(image_dir: Path, records: list, size, config, *, jobs: int, progress: bool,
                          guess: Lens | None = None, ready: dict | None = None) -> dict[str, Any]:
    """:func:`_detect_and_calibrate` from the run's coarse corners: a read and a refinement per image.

    `guess`, the run's own calibration of the same views, starts the OpenCV solver (the same solution in
    fewer iterations: on the real sets every number of compare/opencv.json within 2e-6 of a cold start).
    `ready`: the records of this refiner made during the run's detection (:func:`calib.pipeline.refine_records`)."""
    from calib.pipeline import RunResult, calibrate_records, check_found, refine_records

    t0 = time.perf_counter()
    # cornerSubPix and Harris take milliseconds an image: less than starting the worker processes
    cheap = config.detector.method in ("opencv", "harris")
    records = refine_records(records, config, jobs=1 if cheap else jobs, progress=progress, ready=ready)
    # the records the run's workers made count their refinement's seconds (their image read was the run's)
    kept = {id(rec) for rec in records}
    made_before = sum(r.seconds for r in (ready or {}).values() if id(r) in kept)
    timings = {"detect": time.perf_counter() - t0 + made_before}
    try:
        check_found(image_dir, records, config, check_pattern=False)
        t0 = time.perf_counter()
        _, result = calibrate_records(image_dir, records, config, guess=guess)
        timings["calibrate"] = time.perf_counter() - t0
    except (CalibrationError, ConfigError) as exc:
        log.warning("%s: %s could not be calibrated: %s", image_dir, config.detector.method, exc)
        run = RunResult(config, image_dir, None, records, image_size=size, timings_s=timings)
        return _method_payload(run, "compare", error=str(exc))
    run = RunResult(config, image_dir, None, records, image_size=size, calibration=result, timings_s=timings)
    return _method_payload(run, "compare")


def _detect_and_calibrate(image_dir: Path, config, *, jobs: int, progress: bool) -> dict[str, Any]:
    from calib.pipeline import run_calibration, run_detection

    try:
        run = run_calibration(image_dir, config, out_dir=None, jobs=jobs, progress=progress, check_pattern=False)
        return _method_payload(run, "compare")
    except (CalibrationError, ConfigError) as exc:
        # too few views or no board with this detector: keep its detections, say why it did not calibrate
        log.warning("%s: %s could not be calibrated: %s", image_dir, config.detector.method, exc)
        run = run_detection(image_dir, config, jobs=jobs, progress=progress)
        return _method_payload(run, "compare", error=str(exc))


def run_comparison(
    image_dir: str | Path,
    config,
    out_dir: str | Path,
    *,
    methods: list[str] | None = None,
    primary: str | None = None,
    for_run: str = "",
    run_payload: dict[str, Any] | None = None,
    jobs: int = 1,
    progress: bool = False,
    refined: dict[str, dict] | None = None,
    on_calibrated: Callable[[dict[str, dict[str, Any]]], None] | None = None,
) -> dict[str, float]:
    """Detect and calibrate with every compared method; store each under ``out_dir/compare``.

    Parameters
    ----------
    image_dir : str or Path
        The run's image folder.
    config : Config
        The run's configuration; only ``detector.method`` changes per method.
    out_dir : str or Path
        The run folder; ``compare/<method>.json`` are written there
        atomically, then ``compare/index.json``.
    methods : list of str, optional
        Methods to run; default the baselines of ``config.detector.method``
        (:func:`compared_methods` without the first).
    primary : str, optional
        The method the report leads with (default ``config.detector.method``).
    for_run : str
        The ``created`` stamp of the run.json these baselines belong to
        ("" when there is none, as for ``calib compare``).
    run_payload : dict, optional
        That run.json.  A method that refines the board finder's coarse
        corners (:data:`REFINES_COARSE`) starts from the run's own
        (``coarse_corners``) instead of searching the board again: the same
        corners for a read and a refinement per image.
    jobs : int
        Worker processes for detection.
    progress : bool
        Progress bars on stderr.
    refined : dict, optional
        method -> {image name: record} made by the run's detection from the same coarse corners
        (:attr:`calib.pipeline.RunResult.refined`): those images are not read again.
    on_calibrated : callable, optional
        Called with {method: its run.json-schema payload}, in `methods`' order, once every method is
        calibrated and before any file is written (the report hands them to its figure process from there).

    Returns
    -------
    dict
        Wall time per method (detection and calibration), in seconds.

    Raises
    ------
    InputError
        Missing or empty image folder (a method that finds no board, or too
        few views to calibrate, is stored with its detections and the reason).
    """
    from calib.io.run_json import write_run_json
    from calib.pipeline import quiet_per_image

    image_dir = Path(image_dir)
    out = Path(out_dir) / COMPARE_DIR
    primary = primary or config.detector.method
    if methods is None:
        methods = compared_methods(config.detector.method)[1:]
    out.mkdir(parents=True, exist_ok=True)
    seconds = {}
    payloads: dict[str, dict[str, Any]] = {}
    for i, method in enumerate(methods):
        t0 = time.perf_counter()
        # an image's problem is the same for every detector: printed once, by the run (or the first method)
        quiet = quiet_per_image() if (for_run or i > 0) else contextlib.nullcontext()
        method_config = _with_method(config, method)
        earlier = _earlier_records(image_dir, run_payload, method_config)
        with quiet:
            if earlier is not None:
                size = None if run_payload is None else run_payload.get("image_size")
                payload = _refine_and_calibrate(image_dir, earlier, None if size is None else tuple(size),
                                                method_config, jobs=jobs, progress=progress,
                                                guess=_run_lens(run_payload), ready=(refined or {}).get(method))
            else:
                payload = _detect_and_calibrate(image_dir, method_config, jobs=jobs, progress=progress)
        seconds[method] = time.perf_counter() - t0
        payloads[method] = payload
    if on_calibrated is not None:
        on_calibrated(payloads)
    for method, payload in payloads.items():
        write_run_json(out / f"{method}.json", payload)
    write_run_json(out / INDEX_NAME, {
        "primary": primary,
        "methods": [primary] + [m for m in methods if m != primary],
        "image_folder": str(image_dir.resolve()),
        "for_run": for_run,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "seconds": seconds,
    })
    return seconds


# --------------------------------------------------------------------------- reading back


def _array(values, shape_tail: tuple[int, ...], n: int) -> NDArray[np.float64]:
    if values is None:
        return np.full((n, *shape_tail), np.nan)
    a = np.array(values, dtype=np.float64)  # JSON null -> nan
    return a.reshape((n, *shape_tail)) if a.size else np.full((n, *shape_tail), np.nan)


@dataclass
class MethodData:
    """One method's detections and calibration, as arrays.

    Attributes
    ----------
    method : str
    source : str
        The file it was read from, relative to the run folder.
    payload : dict
        The whole file (run.json schema).
    files : list of str
        Every image file of the run, in order.
    status : list of str
        Per image: ``used``, ``rejected``, ``no board``, ... (run.json).
    reasons : list of str
        Per image, why it was not used ("" if it was).
    views : list of str
        The images with a board (status used or rejected), in order.
    corners : (V, N, 2) float64 ndarray
        Their corners, (x, y) pixels, NaN where not located.
    sigma_px : (V, N) float64 ndarray
        The detector's per-axis 1-sigma, pixels (NaN where it gives none).
    residuals_px : (V, N, 2) float64 ndarray
        Calibration residuals ``q_obs - q_proj``, pixels (NaN if none).
    corner_status : (V, N) object ndarray
        ``inlier``, ``outlier`` or ``missing``.
    used : (V,) bool ndarray
        Whether the calibration used the view.
    rvecs, tvecs : (V, 3) float64 ndarray
        Pose of each view under the final calibration (NaN if none).
    seconds : list of float
        Detection time per image, seconds.
    lens : Lens or None
        The calibration (None if the method could not calibrate).
    calibration : dict or None
        run.json's calibration block.
    calibration_error : str
        Why there is no calibration.
    """

    method: str
    source: str
    payload: dict[str, Any]
    files: list[str]
    status: list[str]
    reasons: list[str]
    views: list[str]
    corners: NDArray[np.float64]
    sigma_px: NDArray[np.float64]
    residuals_px: NDArray[np.float64]
    corner_status: NDArray
    used: NDArray[np.bool_]
    rvecs: NDArray[np.float64]
    tvecs: NDArray[np.float64]
    seconds: list[float]
    lens: Lens | None = None
    calibration: dict[str, Any] | None = None
    calibration_error: str = ""
    view_index: dict[str, int] = field(default_factory=dict)

    @property
    def timings_s(self) -> dict[str, float]:
        return dict(self.payload.get("timings_s") or {})


def method_data(payload: dict[str, Any], source: str) -> MethodData:
    """Arrays of one method from its run.json-schema payload."""
    cols, rows = payload["pattern_size"]
    n = int(cols) * int(rows)
    images = payload["images"]
    if not images:
        raise InputError(f"{source}: no images listed")
    method = images[0].get("method") or payload["config"]["detector"]["method"]
    calibrated = payload.get("calibration") is not None
    board_status = (_USED, _REJECTED) if calibrated else ("found",)
    with_board = [im for im in images if im["status"] in board_status and im.get("corners") is not None]
    v = len(with_board)
    corners = np.stack([_array(im["corners"], (2,), n) for im in with_board]) if v else np.zeros((0, n, 2))
    sigma = np.stack([_array(im.get("sigma_px"), (), n) for im in with_board]) if v else np.zeros((0, n))
    residuals = (np.stack([_array(im.get("residuals_px"), (2,), n) for im in with_board]) if v
                 else np.zeros((0, n, 2)))
    status = np.array([im.get("calibration_status") or ["missing" if not np.isfinite(c).all() else "inlier"
                                                        for c in corners[i]]
                       for i, im in enumerate(with_board)], dtype=object).reshape(v, n)
    used = np.array([bool(im.get("used", False)) for im in with_board], dtype=bool)
    rvecs = np.stack([_array(im.get("rvec"), (), 3) for im in with_board]) if v else np.zeros((0, 3))
    tvecs = np.stack([_array(im.get("tvec"), (), 3) for im in with_board]) if v else np.zeros((0, 3))
    lens = None
    if calibrated:
        try:
            lens = Lens.from_dict(payload["calibration"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{source}: calibration: cannot be read back ({exc})") from None
    views = [im["file"] for im in with_board]
    return MethodData(
        method=method, source=source, payload=payload,
        files=[im["file"] for im in images], status=[im["status"] for im in images],
        reasons=[im.get("rejection_reason") or im.get("reason") or "" for im in images],
        views=views, corners=corners, sigma_px=sigma, residuals_px=residuals, corner_status=status, used=used,
        rvecs=rvecs, tvecs=tvecs, seconds=[float(im.get("seconds") or 0.0) for im in images], lens=lens,
        calibration=payload.get("calibration"), calibration_error=payload.get("calibration_error", ""),
        view_index={name: i for i, name in enumerate(views)},
    )


def _read_json(path: Path) -> dict[str, Any]:
    from calib.io.run_json import read_run_json

    try:
        return read_run_json(path)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot be read ({exc})") from None


def load_methods(run_dir: str | Path, *, baselines: bool = True) -> tuple[list[MethodData], list[str]]:
    """Read a run folder's methods: its own (run.json) first, then the stored comparisons.

    Parameters
    ----------
    run_dir : str or Path
        A folder written by ``calib run`` (run.json, maybe compare/) or by
        ``calib compare`` (compare/ only).
    baselines : bool
        Read the stored comparisons too.

    Returns
    -------
    methods : list of MethodData
        The run's method first.
    notes : list of str
        Comparisons skipped, and why (stale, unreadable).

    Raises
    ------
    InputError
        Neither run.json nor compare/index.json is there, or it cannot be
        read.
    """
    run_dir = Path(run_dir)
    index_path = run_dir / COMPARE_DIR / INDEX_NAME
    notes: list[str] = []
    index = _read_json(index_path) if index_path.exists() else None
    run_json = run_dir / RUN_JSON
    run_payload = _read_json(run_json) if run_json.exists() else None
    if run_payload is not None and run_payload.get("calibration") is None:
        run_payload = None  # a `calib detect` record: nothing to report on
    use_compare = index is not None and (
        run_payload is None
        or (index.get("for_run") == "" and str(index.get("created", "")) >= str(run_payload.get("created", "")))
    )
    if use_compare and index is not None:
        # a `calib compare` folder: every method, the primary too, is in compare/
        name = index["primary"]
        path = run_dir / COMPARE_DIR / f"{name}.json"
        if not path.exists():
            raise InputError(f"{path}: missing (the comparison named {name} as its first method)")
        primary = method_data(_read_json(path), f"{COMPARE_DIR}/{name}.json")
    elif run_payload is not None:
        primary = method_data(run_payload, RUN_JSON)
        if index is not None and index.get("for_run") != run_payload.get("created"):
            if baselines:
                notes.append(f"{COMPARE_DIR}/ holds the baselines of another run (made {index.get('created')}); "
                             f"they are left out -- calib run or calib compare makes new ones")
            index = None
    else:
        raise InputError(f"{run_dir}: not a calibration run folder (no {RUN_JSON} with a calibration and no "
                         f"{COMPARE_DIR}/{INDEX_NAME}); make one with calib run or calib compare")
    methods = [primary]
    if not baselines or index is None:
        return methods, notes
    for name in index.get("methods", []):
        if name == primary.method:
            continue
        path = run_dir / COMPARE_DIR / f"{name}.json"
        if not path.exists():
            notes.append(f"{COMPARE_DIR}/{name}.json is missing; {name} is left out")
            continue
        try:
            data = method_data(_read_json(path), f"{COMPARE_DIR}/{name}.json")
        except (InputError, KeyError, ValueError) as exc:
            notes.append(f"{COMPARE_DIR}/{name}.json cannot be used ({exc}); {name} is left out")
            continue
        if data.files != primary.files:
            notes.append(f"{COMPARE_DIR}/{name}.json lists other images than {primary.source}; {name} is left out")
            continue
        methods.append(data)
    return methods, notes
