"""Orchestration of a run: images -> observations -> calibration -> output files.

The functions here are what the CLI commands call, and they are usable from
Python too::

    cfg = calib.load_config("board.yaml")
    run = calib.run_calibration("photos/", cfg, out_dir="out/", jobs=2)
    print(run.summary())
    calib.build_report("out/")          # the report is a separate step above this one

Each image becomes an :class:`calib.observations.ImageRecord` (with its
:class:`~calib.observations.Observation` when it shows the board); per-image
problems (unreadable file, no board) are records with a status and a reason,
and the run goes on; whole-run problems raise a
:class:`calib.errors.CalibError`.  Detection runs in parallel across
processes (``jobs``, :mod:`calib.parallel`); all output files of a run are
written to a staging folder and moved into the output folder only once all
were written (:mod:`calib.io.run_folder`), so an error leaves the output
folder as it was.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, cast

import numpy as np
from numpy.typing import NDArray

from calib.config import Config, DetectorConfig
from calib.errors import CalibrationError, ConfigError, InputError
from calib.io.run_folder import CAMERA_FILES, publish_run, staged_run
from calib.observations import (
    STATUS_ERROR,
    STATUS_FOUND,
    STATUS_NO_BOARD,
    STATUS_REJECTED,
    STATUS_SIZE,
    STATUS_UNREADABLE,
    STATUS_USED,
    Board,
    ImageRecord,
    Observation,
    Observations,
)
from calib.parallel import parallel_map
from calib.refine.warm import ensure_kernels_compiled
from calib.timelimit import IMAGE_TIME_LIMIT_S, TimeLimitExceeded

if TYPE_CHECKING:
    from calib.detect import CoarseName

__all__ = [
    "OUTPUT_NAMES",
    "ImageRecord",
    "RunResult",
    "calibrate_records",
    "check_found",
    "check_jobs",
    "check_pattern_not_smaller",
    "detect_folder",
    "detect_image",
    "detect_images",
    "mark_records",
    "refine_image",
    "refine_records",
    "run_calibration",
    "run_detection",
    "mark_other_board_type",
    "suggest_pattern",
    "weights_by_image",
    "write_camera_files",
    "write_run_files",
]

CAMERA = "camera"
"""The camera name of a single-camera run."""

log = logging.getLogger("calib")

PER_IMAGE = "calib_per_image"
"""Set (True) on the log records of per-image problems, so that a caller that
runs the same images again (the report's baselines) can keep them from being
printed twice (:func:`quiet_per_image`)."""


def _pool_map(fn, items: list, *, jobs: int, progress: bool, desc: str, unit: str) -> list:
    """:func:`calib.parallel.parallel_map`; when a pool will run, the refiner's kernels are compiled here first.

    On a cold numba cache each worker would otherwise compile the same
    kernels at once (:mod:`calib.refine.warm`); with a warm cache this costs
    one ``stat``.
    """
    if jobs > 1 and len(items) > 1:
        ensure_kernels_compiled()
    return parallel_map(fn, items, jobs=jobs, progress=progress, desc=desc, unit=unit)


@contextlib.contextmanager
def quiet_per_image():
    """Within the block, per-image warnings (an unreadable file, an odd size) are not printed."""

    def keep(record: logging.LogRecord) -> bool:
        return not getattr(record, PER_IMAGE, False)

    log.addFilter(keep)
    try:
        yield
    finally:
        log.removeFilter(keep)

OUTPUT_NAMES = {
    "opencv-yaml": "camera.yaml",
    "ros-yaml": "camera_info.yaml",
    "cameramodel": "camera.cameramodel",
    "corners-vnl": "corners.vnl",
    "json": "run.json",
}

# --------------------------------------------------------------------------- per image


def detect_image(path: str | Path, board: Board | tuple[int, int], detector: DetectorConfig, *,
                 camera: str = CAMERA) -> ImageRecord:
    """Read one image and detect its corners, for a board of either kind; never raises for a bad image.

    Parameters
    ----------
    path : str or Path
        The image file.
    board : Board or (int, int)
        The board: a chessboard (or its inner corners per row, per column)
        is found by :func:`calib.detect.detect_corners`, a ChArUco board by
        :func:`calib.charuco.detect_charuco`, where the observation holds
        the ids found, any subset of the board (a view with fewer than 6
        corners, or all on one line, is ``no board`` with the reason).
    detector : DetectorConfig
        Method and options (for ChArUco, ``method`` and ``half_window``:
        ``coarse`` and ``flags`` are the chessboard finder's).
    camera : str
        The camera's name in the observation.

    Returns
    -------
    ImageRecord
    """
    return _detect(Path(path), board, detector, camera)[0]


def _detect(path: Path, board: Board | tuple[int, int], detector: DetectorConfig, camera: str
            ) -> tuple[ImageRecord, NDArray | None]:
    """:func:`detect_image`, and the image it read (None if it could not be read)."""
    from calib.io.images import read_image

    charuco = isinstance(board, Board) and board.kind == "charuco"
    method = (detector.method if not charuco or detector.method in ("subpixel-edge", "paper", "opencv")
              else "subpixel-edge")
    t0 = time.perf_counter()
    try:
        image = read_image(path)
    except InputError as exc:
        return ImageRecord(path, STATUS_UNREADABLE, reason=str(exc).removeprefix(f"{path}: "),
                           method=method, seconds=time.perf_counter() - t0), None
    size = (int(image.shape[1]), int(image.shape[0]))
    try:
        found = (_find_charuco(image, cast("Board", board), detector, method) if charuco
                 else _find_chessboard(image, board.pattern if isinstance(board, Board) else board, detector))
    except TimeLimitExceeded as exc:
        return ImageRecord(path, STATUS_ERROR, reason=f"detection stopped: {exc} (the time limit per image)",
                           image_size=size, method=method, seconds=time.perf_counter() - t0), image
    except Exception as exc:  # noqa: BLE001 - a detector bug must not stop the batch; it is recorded
        return ImageRecord(path, STATUS_ERROR, reason=f"detector failed: {type(exc).__name__}: {exc}",
                           image_size=size, method=method, seconds=time.perf_counter() - t0), image
    seconds = time.perf_counter() - t0
    if found.corners is None:
        return ImageRecord(path, STATUS_NO_BOARD, reason=found.reason or "board not found", image_size=size,
                           method=method, seconds=seconds), image
    if found.ids is None:
        observation = Observation.full_view(camera, path.name, found.corners, sigma_px=found.sigma_px,
                                            status=found.status, path=path, image_size=size, method=method,
                                            reason=found.corner_reason)
    else:
        observation = Observation(camera, path.name, found.ids, found.corners, cast("NDArray", found.sigma_px),
                                  cast("NDArray", found.status), path=path, image_size=size, method=method,
                                  reason=cast("NDArray", found.corner_reason))
    return ImageRecord(path, STATUS_FOUND, image_size=size, observation=observation, method=method,
                       seconds=seconds, coarse=found.coarse), image


@dataclass(frozen=True)
class _Found:
    """The corners of one image, from the step that differs by board kind.

    ``corners`` is None when no board was found (then ``reason`` says why);
    ``ids`` is None for a full chessboard view.
    """

    corners: NDArray | None
    reason: str = ""
    ids: NDArray | None = None
    sigma_px: NDArray | None = None
    status: NDArray | None = None
    corner_reason: NDArray | None = None
    coarse: NDArray | None = None


def _find_chessboard(image: NDArray, pattern_size: tuple[int, int], detector: DetectorConfig) -> _Found:
    """Coarse detection and refinement of a chessboard (:func:`calib.detect.detect_corners`)."""
    from calib.detect import cb_flags, detect_corners

    det = detect_corners(image, pattern_size, method=detector.method, coarse=cast("CoarseName", detector.coarse),
                         flags=cb_flags(detector.flags), half_window=detector.half_window,
                         time_limit=IMAGE_TIME_LIMIT_S)
    if not det.found or det.corners is None:
        return _Found(None, det.reason)
    n = len(det.corners)
    return _Found(det.corners, "", None, det.sigma_px if det.sigma_px is not None else np.full(n, np.nan),
                  det.status if det.status is not None else np.full(n, "ok", dtype=object), det.corner_reason,
                  det.coarse)


def _find_charuco(image: NDArray, board: Board, detector: DetectorConfig, method: str) -> _Found:
    """Coarse detection and refinement of a ChArUco board (:func:`calib.charuco.detect_charuco`)."""
    from calib.charuco import detect_charuco

    det = detect_charuco(image, board, method=method, half_window=detector.half_window)
    if not det.found:
        return _Found(None, det.reason)
    return _Found(det.corners, "", det.ids, det.sigma_px, det.status, det.corner_reason)


def refine_image(path: str | Path, coarse: NDArray, pattern_size: tuple[int, int], detector: DetectorConfig, *,
                 camera: str = CAMERA) -> ImageRecord:
    """Read one image and refine coarse corners found in it before (:func:`calib.detect.refine_coarse_corners`).

    What a second detector needs when the board finder already ran on the
    image: the report's baseline (``cornerSubPix`` on the same coarse corners)
    costs a read and a refinement instead of a second board search.  Never
    raises for a bad image.

    Parameters
    ----------
    path : str or Path
    coarse : (N, 2) ndarray
        The earlier detection's coarse corners (:attr:`ImageRecord.coarse`), pixels.
    pattern_size : (int, int)
    detector : DetectorConfig
        ``method`` (not ``"sb"``) and ``half_window``.
    camera : str

    Returns
    -------
    ImageRecord
    """
    from calib.io.images import read_image

    path = Path(path)
    t0 = time.perf_counter()
    try:
        image = read_image(path)
    except InputError as exc:
        return ImageRecord(path, STATUS_UNREADABLE, reason=str(exc).removeprefix(f"{path}: "),
                           method=detector.method, seconds=time.perf_counter() - t0)
    return _refined_record(path, image, coarse, pattern_size, detector, camera=camera, t0=t0)


def _refined_record(path: Path, image: NDArray, coarse: NDArray, pattern_size: tuple[int, int],
                    detector: DetectorConfig, *, camera: str, t0: float) -> ImageRecord:
    """:func:`refine_image` of an image already read (`t0`: when its reading began, for ``seconds``)."""
    from calib.detect import refine_coarse_corners

    size = (int(image.shape[1]), int(image.shape[0]))
    try:
        det = refine_coarse_corners(image, coarse, pattern_size, method=detector.method,
                                    half_window=detector.half_window)
    except Exception as exc:  # noqa: BLE001 - a refiner bug must not stop the batch; it is recorded
        return ImageRecord(path, STATUS_ERROR, reason=f"detector failed: {type(exc).__name__}: {exc}",
                           image_size=size, method=detector.method, seconds=time.perf_counter() - t0)
    n = len(coarse)
    corners = det.corners if det.corners is not None else np.full((n, 2), np.nan)
    sigma = det.sigma_px if det.sigma_px is not None else np.full(n, np.nan)
    status = det.status if det.status is not None else np.full(n, "ok", dtype=object)
    observation = Observation.full_view(camera, path.name, corners, sigma_px=sigma, status=status, path=path,
                                        image_size=size, method=detector.method, reason=det.corner_reason)
    return ImageRecord(path, STATUS_FOUND, image_size=size, observation=observation, method=detector.method,
                       seconds=time.perf_counter() - t0, coarse=det.coarse)


def _refine_image_of(path: Path, coarse: NDArray, pattern_size: tuple[int, int], detector: DetectorConfig,
                     camera: str) -> ImageRecord:
    return refine_image(path, coarse, pattern_size, detector, camera=camera)


def refine_records(records: list[ImageRecord], config: Config, *, jobs: int = 1, progress: bool = False,
                   camera: str = CAMERA, ready: dict[str, ImageRecord] | None = None) -> list[ImageRecord]:
    """Another detector's records for the images of `records`, from their coarse corners.

    Each record with coarse corners is refined again with ``config.detector``
    (:func:`refine_image`, in parallel); every other record (no board,
    unreadable, odd size) keeps its status and reason, since the same board
    finder on the same image gives the same answer.

    Parameters
    ----------
    records : list of ImageRecord
        An earlier detection of a chessboard with the same board finder
        (``detector.coarse`` and ``flags``) and pattern.
    config : Config
        Its ``detector.method`` is the refiner to run (not ``"sb"``).
    jobs : int
    progress : bool
    camera : str
    ready : dict, optional
        Image name (:attr:`ImageRecord.name`) -> this refiner's record made already, from the same coarse corners on the same image
        (:attr:`RunResult.refined`); those images are not read again.

    Returns
    -------
    list of ImageRecord
        One per record, in order, with ``method`` the new one.
    """
    pattern = config.board.pattern
    # a record made from other coarse corners (another run's) is not used
    coarse = {r.name: r.coarse for r in records if r.coarse is not None}
    ready = {name: rec for name, rec in (ready or {}).items()
             if name in coarse and rec.coarse is not None and np.array_equal(coarse[name], rec.coarse)}
    todo = [i for i, r in enumerate(records) if r.coarse is not None and r.status != STATUS_SIZE]
    items = [(records[i].path, records[i].coarse, pattern, config.detector, camera) for i in todo
             if records[i].name not in ready]
    made = iter(_pool_map(_refine_image_of, items, jobs=jobs, progress=progress, desc="refine", unit="image"))
    refined = [ready[records[i].name] if records[i].name in ready else next(made) for i in todo]
    out = [ImageRecord(r.path, r.status if r.status in (STATUS_SIZE, STATUS_NO_BOARD, STATUS_UNREADABLE,
                                                           STATUS_ERROR) else STATUS_NO_BOARD,
                       reason=r.reason, image_size=r.image_size, method=config.detector.method)
           for r in records]
    for i, rec in zip(todo, refined):
        out[i] = rec
    for old, new in zip(records, out):
        new.named(old.name)
    return out


def _detect_image_of(path: Path, board: Board | tuple[int, int], detector: DetectorConfig, camera: str
                     ) -> ImageRecord:
    """:func:`detect_image` with the camera positional (:func:`calib.parallel.parallel_map` passes ``*item``)."""
    return detect_image(path, board, detector, camera=camera)


def _detect_and_refine_of(path: Path, board: Board | tuple[int, int], detector: DetectorConfig, camera: str,
                          also: tuple[str, ...]) -> tuple[ImageRecord, dict[str, ImageRecord]]:
    """:func:`detect_image`, and the records of the refiners `also` on its coarse corners, from the image
    already read (:func:`refine_image` without the second read): method -> record, when the board was found."""
    import dataclasses

    rec, image = _detect(path, board, detector, camera)
    if image is None or rec.coarse is None or rec.status != STATUS_FOUND or isinstance(board, Board):
        return rec, {}
    return rec, {m: _refined_record(path, image, rec.coarse, board, dataclasses.replace(detector, method=m),
                                    camera=camera, t0=time.perf_counter()) for m in also}


def detect_images(
    paths: list[Path],
    board: Board | tuple[int, int],
    detector: DetectorConfig,
    *,
    jobs: int = 1,
    progress: bool = False,
    camera: str = CAMERA,
    also: tuple[str, ...] = (),
    refined: dict[str, dict[Path, ImageRecord]] | None = None,
) -> list[ImageRecord]:
    """Detect corners in many images, in parallel; one record per path, in order.

    Parameters
    ----------
    paths : list of Path
    board : Board or (int, int)
        A board of either kind, or a chessboard's inner corners (:func:`detect_image`).
    detector : DetectorConfig
    jobs : int
        Worker processes (1 = in this process).
    progress : bool
        Show a progress bar on stderr.
    camera : str
        The camera's name in the observations.
    also : tuple of str
        Refiners (not ``"sb"``) to run too on each chessboard's coarse corners, on the image already read:
        the report's baselines (:func:`refine_records`), for a few milliseconds an image instead of a
        second read of every image.
    refined : dict, optional
        Filled with `also`'s records: method -> {path: record}, for the images whose board was found.

    Returns
    -------
    list of ImageRecord
        Unreadable files are logged as warnings on the ``calib`` logger.
    """
    board = board if isinstance(board, Board) else (int(board[0]), int(board[1]))
    if also and not isinstance(board, Board):
        items_also = [(Path(p), board, detector, camera, tuple(also)) for p in paths]
        both = _pool_map(_detect_and_refine_of, items_also, jobs=jobs, progress=progress, desc="detect", unit="image")
        records = [rec for rec, _ in both]
        if refined is not None:
            for method in also:
                refined[method] = {rec.path: more[method] for rec, more in both if method in more}
    else:
        items = [(Path(p), board, detector, camera) for p in paths]
        records = _pool_map(_detect_image_of, items, jobs=jobs, progress=progress, desc="detect", unit="image")
    for rec in records:
        if rec.status in (STATUS_UNREADABLE, STATUS_ERROR):
            log.warning("%s: %s (skipped)", rec.path, rec.reason, extra={PER_IMAGE: True})
    return records


def _board_size_sb(gray: NDArray, seed: tuple[int, int]) -> tuple[int, int] | None:
    """The full inner-corner size of the chessboard in `gray`, by ``findChessboardCornersSB``'s
    ``CALIB_CB_LARGER`` (the board may be larger than `seed`), as (larger, smaller); None if none is found."""
    import cv2

    flags = cv2.CALIB_CB_LARGER | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE
    try:
        ok, _, meta = cv2.findChessboardCornersSBWithMeta(gray, seed, flags)
    except cv2.error:
        return None
    if not ok or meta is None or meta.ndim != 2:
        return None
    a, b = int(meta.shape[0]), int(meta.shape[1])
    return (max(a, b), min(a, b))


def _small_gray(path: Path) -> NDArray | None:
    import cv2

    from calib._image import as_gray_uint8
    from calib.io.images import read_image

    try:
        gray = as_gray_uint8(read_image(path))
    except (InputError, ValueError, TypeError):
        return None
    scale = min(1.0, 1000.0 / max(gray.shape))
    return cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1.0 else gray


def _oriented(size: tuple[int, int], like: tuple[int, int]) -> tuple[int, int]:
    """`size` (larger, smaller) in the order of `like` (cols >= rows or not)."""
    return size if like[0] >= like[1] else (size[1], size[0])


def suggest_pattern(paths: list[Path], pattern_size: tuple[int, int], *, max_images: int = 3) -> list[tuple[str, tuple[int, int]]]:
    """The chessboard sizes the images show, for a pattern that found no board.

    One ``findChessboardCornersSBWithMeta`` call with ``CALIB_CB_LARGER`` per
    seed (3x3 and 5x4 inner corners) on up to `max_images` readable images,
    downscaled to at most 1000 pixels: the detector grows the seed to the
    whole board and reports its size (about 0.2 s an image, where trying
    every size within +-2 took 57 s on 3 images).

    Returns
    -------
    list of (image name, (cols, rows))
        The largest size found per image, in the order of `pattern_size`
        (cols >= rows or not); at most one per image.
    """
    found = []
    tried = 0
    for path in paths:
        if tried >= max_images:
            break
        gray = _small_gray(path)
        if gray is None:
            continue
        tried += 1
        sizes = [s for s in (_board_size_sb(gray, seed) for seed in ((5, 4), (3, 3))) if s is not None]
        if sizes:
            found.append((path.name, _oriented(max(sizes, key=lambda s: (s[0] * s[1], s)), pattern_size)))
    return found


def check_pattern_not_smaller(records: list[ImageRecord], config: Config, *, max_images: int = 3) -> None:
    """Stop when the board in the images is larger than ``board.pattern``.

    ``findChessboardCorners`` accepts any sub-board of a larger board, so an
    8x6 pattern "finds" a 9x6 board -- a grid shifted by one column, which
    ruins the calibration without any error.  The first `max_images` images
    with a board are given to ``findChessboardCornersSBWithMeta`` with
    ``CALIB_CB_LARGER`` seeded with the pattern; if most of them show a board
    larger than it in some direction (and at least as large in the other),
    the run stops.

    Raises
    ------
    ConfigError
        ``board.pattern: [8, 6] is smaller than the board in the images ...``
    """
    cols, rows = config.board.pattern
    want = (max(cols, rows), min(cols, rows))
    checked, larger = 0, []
    for rec in records:
        if checked >= max_images:
            break
        if not rec.has_board:
            continue
        gray = _small_gray(rec.path)
        if gray is None:
            continue
        checked += 1
        size = _board_size_sb(gray, (cols, rows))
        if size is not None and size[0] >= want[0] and size[1] >= want[1] and size != want:
            larger.append((rec.name, _oriented(size, (cols, rows))))
    if larger and 2 * len(larger) > checked:
        where = f"{config.source}: " if config.source else ""
        shown = ", ".join(f"[{s[0]}, {s[1]}] in {name}" for name, s in larger)
        best = max((s for _, s in larger), key=lambda s: s[0] * s[1])
        raise ConfigError(
            f"{where}board.pattern: [{cols}, {rows}] is smaller than the board in the images (the board finder "
            f"sees {shown}); a pattern smaller than the board matches a shifted part of it and ruins the "
            f"calibration; set board.pattern: [{best[0]}, {best[1]}] (inner corners per row and per column)")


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
        Why the report was not written ("" if it was, or was not asked for);
        set by whoever builds the report (the CLI, :mod:`calib.demo`).
    video : dict or None
        When the images are frames taken from a video, run.json's ``video``
        block (:meth:`calib.io.video.VideoFrames.to_dict`).
    refined : dict
        method -> {image name: record} of the refiners run on the coarse corners during the detection
        (``run_calibration(also=...)``), for the report's baselines (:func:`refine_records`); in memory only.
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
    video: dict[str, Any] | None = None
    refined: dict[str, dict[str, ImageRecord]] = field(default_factory=dict, repr=False)

    def count(self, *statuses: str) -> int:
        return sum(r.status in statuses for r in self.records)

    @property
    def board(self) -> Board:
        return Board.from_config(self.config.board)

    @property
    def observations(self) -> Observations:
        """The observations of every image that shows the board, in order."""
        return Observations(self.board, [r.observation for r in self.records
                                         if r.has_board and r.observation is not None])

    def to_record(self, command: str) -> dict[str, Any]:
        """The run.json document of this run (:func:`calib.io.run_json.run_record`)."""
        from calib.io.run_json import run_record

        record = run_record(self.config, self.image_dir, self.records, self.image_size, self.calibration,
                            weights_by_image(self.records, self.board.n_points), self.timings_s, command)
        if self.video is not None:
            record["video"] = self.video
        return record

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
            self._skipped_lines(lines)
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
        if c is None:
            self._skipped_lines(lines)
        for fmt, path in self.files.items():
            lines.append(f"wrote {path}")
        if self.report_error:
            lines.append(f"report not written: {self.report_error}")
        return "\n".join(lines)

    def _skipped_lines(self, lines: list[str]) -> None:
        """The images without a board, unreadable or of another size, named (the first 10 of each)."""
        for label, statuses in (("no board", (STATUS_NO_BOARD,)), ("unreadable", (STATUS_UNREADABLE, STATUS_ERROR)),
                                ("size mismatch", (STATUS_SIZE,))):
            names = [r.name for r in self.records if r.status in statuses]
            if names:
                more = f" and {len(names) - 10} more" if len(names) > 10 else ""
                lines.append(f"  {label}: {', '.join(names[:10])}{more}")

    def _calibrated_records(self) -> list[ImageRecord]:
        return [r for r in self.records if r.status in (STATUS_USED, STATUS_REJECTED)]


def check_jobs(jobs: int) -> int:
    """`jobs` if it is an integer >= 1; ValueError otherwise."""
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
            listed = ", ".join(f"{r.name} ({_size_text(r.image_size)})" for r in odd[:10])
            more = f" and {len(odd) - 10} more" if len(odd) > 10 else ""
            raise InputError(
                f"{records[0].path.parent}: images differ in size: most are {size[0]}x{size[1]}, "
                f"but {listed}{more}; set images.size_mismatch: skip in the config to leave them out"
            )
        for r in odd:
            r.status = STATUS_SIZE
            r.reason = f"{_size_text(r.image_size)}, not {size[0]}x{size[1]} like the others"
            log.warning("%s: %s (skipped)", r.path, r.reason, extra={PER_IMAGE: True})
    return size


def _size_text(size: tuple[int, int] | None) -> str:
    return "unreadable" if size is None else f"{size[0]}x{size[1]}"


def _breakdown(records: list[ImageRecord]) -> str:
    counts = collections.Counter(r.status for r in records)
    parts = [f"{n} {status}" for status, n in sorted(counts.items())]
    return f"{len(records)} images: " + ", ".join(parts)


def _no_charuco_error(image_dir: Path, records: list[ImageRecord], config: Config) -> ConfigError:
    from calib.charuco import suggest_charuco
    from calib.io.images import read_image

    b = config.board
    where = f"{config.source}: " if config.source else ""
    images = []
    for r in [r for r in records if r.image_size is not None][:3]:
        with contextlib.suppress(InputError):
            images.append(read_image(r.path))
    hints = suggest_charuco(images, Board.from_config(b))
    message = (f"{where}board: no image in {image_dir} shows the ChArUco board of {b.squares[0]}x{b.squares[1]} "
               f"squares, {b.dictionary}, legacy_pattern {str(b.legacy_pattern).lower()} ({_breakdown(records)})")
    reasons = collections.Counter(r.reason for r in records if r.status == STATUS_NO_BOARD)
    if reasons:
        message += f"; most often: {reasons.most_common(1)[0][0]}"
    if hints:
        message += f"; in the first {len(images)} images, try " + " or ".join(hints)
    elif images:
        message += f"; no other legacy_pattern or dictionary helps in the first {len(images)} images"
    return ConfigError(message)


_MAX_KIND_CHECKS = 8
"""Most images without the board that :func:`mark_other_board_type` looks at (about 0.06-0.2 s each)."""
OTHER_BOARD_TYPE = "the other board type: "
"""How the reason of an image that shows the other board type starts."""


def mark_other_board_type(records: list[ImageRecord], config: Config) -> list[ImageRecord]:
    """Find the images without the board that show a board of the other type, and say so.

    For ``board.type: chessboard``, ArUco markers in the image
    (:func:`calib.charuco.markers_in_image`) mean a ChArUco board; for
    ``charuco``, an image without any marker of the board's dictionary that
    holds a chessboard (``findChessboardCornersSB``, as :func:`suggest_pattern`)
    is a plain chessboard.  Up to :data:`_MAX_KIND_CHECKS` such images are
    looked at, downscaled to 1000 pixels.  Their reason is rewritten (it
    starts with :data:`OTHER_BOARD_TYPE`) and one warning names them; they
    stay ``no board`` and the run goes on with the others.

    Returns
    -------
    list of ImageRecord
        The records marked.
    """
    from calib.charuco import markers_in_image

    charuco = config.board.type == "charuco"
    candidates = [r for r in records if r.status == STATUS_NO_BOARD
                  and (not charuco or r.reason.startswith("no marker of"))][:_MAX_KIND_CHECKS]
    marked = []
    for rec in candidates:
        gray = _small_gray(rec.path)
        if gray is None:
            continue
        if charuco:  # no marker of any dictionary (else the dictionary is wrong, not the board type)
            sizes = [] if markers_in_image(gray) is not None else [
                s for s in (_board_size_sb(gray, seed) for seed in ((5, 4), (3, 3))) if s is not None]
            if sizes:
                cols, rows = _oriented(max(sizes, key=lambda s: (s[0] * s[1], s)), config.board.pattern)
                rec.reason = (f"{OTHER_BOARD_TYPE}a chessboard of [{cols}, {rows}] inner corners and no marker "
                              f"of {config.board.dictionary}, but board.type is charuco")
                marked.append(rec)
        elif (hit := markers_in_image(gray)) is not None:
            rec.reason = (f"{OTHER_BOARD_TYPE}{hit[1]} ArUco markers of {hit[0]} (a ChArUco board?), "
                          f"but board.type is chessboard")
            marked.append(rec)
    if marked:
        log.warning("board.type: %d image(s) show a board of the other type and are skipped: %s (one board type a "
                    "run)", len(marked), ", ".join(r.name for r in marked))
    return marked


def _other_type_text(records: list[ImageRecord], config: Config) -> str:
    """"; board.type: ..." naming the images that show the other board type, or ""."""
    other = [r for r in records if r.status == STATUS_NO_BOARD and r.reason.startswith(OTHER_BOARD_TYPE)]
    if not other:
        return ""
    names = ", ".join(r.name for r in other[:3]) + (", ..." if len(other) > 3 else "")
    return (f"; board.type: {len(other)} image(s) show "
            f"{other[0].reason.removeprefix(OTHER_BOARD_TYPE)} ({names}): one board type a run")


def _no_board_error(image_dir: Path, records: list[ImageRecord], config: Config) -> ConfigError:
    other = _other_type_text(records, config)
    if other:
        where = f"{config.source}: " if config.source else ""
        return ConfigError(f"{where}board.type: no image in {image_dir} shows the board of board.type "
                           f"{config.board.type} ({_breakdown(records)}):{other.removeprefix('; board.type:')}")
    if config.board.type == "charuco":
        return _no_charuco_error(image_dir, records, config)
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
        message += f"; no chessboard of any size was found in the first {min(3, len(readable))} images either"
    return ConfigError(message)


def detect_folder(image_dir: str | Path, config: Config, *, jobs: int, progress: bool, camera: str = CAMERA,
                  also: tuple[str, ...] = (), refined: dict[str, dict[Path, ImageRecord]] | None = None,
                  ) -> tuple[Path, list[ImageRecord], tuple[int, int] | None, float]:
    """Detect the board in every image of one camera's folder (`also`, `refined`: :func:`detect_images`).

    Returns
    -------
    folder, records, image_size, seconds
        The folder, one record per image (in file-name order), the images'
        (width, height) (odd sizes handled by ``images.size_mismatch``) and
        the detection wall time.

    Raises
    ------
    InputError
        Missing or empty folder, no readable image, images of different sizes.
    """
    from calib.io.images import image_name, list_images

    folder = Path(image_dir)
    paths = list_images(folder, recursive=config.images.recursive, pattern=config.images.glob)
    t0 = time.perf_counter()
    board = Board.from_config(config.board) if config.board.type == "charuco" else config.board.pattern
    records = detect_images(paths, board, config.detector, jobs=jobs, progress=progress, camera=camera, also=also,
                            refined=refined)
    t_detect = time.perf_counter() - t0
    for rec in records:  # images in subfolders are named by their path below the folder
        rec.named(image_name(rec.path, folder))
    if all(r.image_size is None for r in records):
        raise InputError(f"{folder}: none of the {len(records)} image files could be read")
    size = _apply_size_policy(records, config)
    return folder, records, size, t_detect


def weights_by_image(records: list[ImageRecord], n_points: int | None = None) -> dict[str, NDArray]:
    """Image name -> (N,) corner weights by id (:func:`calib.calibrate.corner_weights`) over the run's boards.

    `n_points` is the board's number of points (default: the largest id seen
    plus one); ids a view did not see have weight 1 (their point is absent).
    """
    from calib.calibrate import corner_weights

    found = [r.observation for r in records if r.has_board and r.observation is not None]
    if not found:
        return {}
    n = max(int(o.ids.max()) + 1 if len(o.ids) else 0 for o in found) if n_points is None else n_points
    sigma = np.stack([o.dense_sigma(n) for o in found])
    w = corner_weights(sigma, sigma.shape)
    return {o.frame: w[i] for i, o in enumerate(found)}


def _vnl_row(rec: ImageRecord, weights: NDArray | None, n_points: int) -> tuple[str, NDArray | None, NDArray | None]:
    """One image's (name, (n_points, 2) corners by id, weights by id) for corners.vnl (NaN, weight -1: not seen)."""
    o = rec.observation
    if not rec.has_board or o is None:
        return rec.name, None, None
    if len(o.ids) == n_points and (o.ids == np.arange(n_points)).all():
        return rec.name, o.points, weights
    w = np.ones(n_points) if weights is None else np.array(weights, dtype=np.float64)
    seen = np.zeros(n_points, dtype=bool)
    seen[o.ids] = True
    w[~seen] = -1.0
    return rec.name, o.dense_points(n_points), w


def _write_corner_files(stage: Path, config: Config, records, weights, payload, *, prefix: str = ""
                        ) -> dict[str, str]:
    from calib.io.corners_vnl import write_corners_vnl
    from calib.io.run_json import write_run_json

    names = {}
    if "corners-vnl" in config.formats:
        n_points = Board.from_config(config.board).n_points
        obs = [_vnl_row(r, weights.get(r.name), n_points) for r in records if r.image_size is not None]
        names["corners-vnl"] = prefix + OUTPUT_NAMES["corners-vnl"]
        write_corners_vnl(stage / names["corners-vnl"], obs)
    if "json" in config.formats:
        names["json"] = prefix + OUTPUT_NAMES["json"]
        write_run_json(stage / names["json"], payload)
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
    jobs = check_jobs(jobs)
    folder, records, size, t_detect = detect_folder(image_dir, config, jobs=jobs, progress=progress)
    mark_other_board_type(records, config)
    out = None if out_dir is None else Path(out_dir)
    run = RunResult(config, folder, out, records, image_size=size, timings_s={"detect": t_detect})
    if out is not None:
        t0 = time.perf_counter()
        weights = weights_by_image(records, Board.from_config(config.board).n_points)
        payload = run.to_record("detect")
        with staged_run(out) as stage:
            names = _write_corner_files(stage, config, records, weights, payload)
            publish_run(stage, out, owned=CAMERA_FILES)
        run.files = {fmt: out / name for fmt, name in names.items()}
        run.timings_s["write"] = time.perf_counter() - t0
    return run


def check_found(folder: Path, records: list[ImageRecord], config: Config, *, check_pattern: bool = True) -> None:
    """Raise if no image of `folder` shows the board, the pattern is smaller than the board, or fewer than
    ``calibration.min_views`` images show it.

    Raises
    ------
    ConfigError
        No image shows a board of the configured pattern (with suggestions), or the board is larger than
        the pattern (:func:`check_pattern_not_smaller`, when `check_pattern`).
    CalibrationError
        Too few views.
    """
    found = [r for r in records if r.status == STATUS_FOUND]
    if not found:
        raise _no_board_error(folder, records, config)
    if check_pattern:
        check_pattern_not_smaller(found, config)
    if len(found) < config.calibration.min_views:
        raise CalibrationError(
            f"{folder}: too few usable views to calibrate: {len(found)} found, "
            f"{config.calibration.min_views} needed ({_breakdown(records)})"
        )


def calibrate_records(folder: Path, records: list[ImageRecord], config: Config, *, guess=None
                      ) -> tuple[list[ImageRecord], Any]:
    """Calibrate one camera from its records' observations and mark each record used or rejected.

    `guess` (a :class:`calib.calibrate.Lens`) starts the OpenCV solver from a calibration of the same
    views (:func:`calib.calibrate.calibrate`): the report's baseline starts from the run's own.

    Returns
    -------
    found : list of ImageRecord
        The records that showed the board, in order: the result's views.
    result : CalibrationResult

    Raises
    ------
    CalibrationError
        ``folder: ...`` when the camera cannot be calibrated.
    """
    from calib.calibrate import calibrate

    found = [r for r in records if r.status == STATUS_FOUND]
    observations = Observations(Board.from_config(config.board),
                                [r.observation for r in found if r.observation is not None])
    try:
        result = calibrate(observations, config=config.calibration, guess=guess)
    except CalibrationError as exc:
        raise CalibrationError(f"{folder}: {exc}") from None
    mark_records(found, result)
    return found, result


def mark_records(found: list[ImageRecord], result) -> None:
    """Set each record's status to used or rejected (with the reason) from a result over their views."""
    for i, rec in enumerate(found):
        rec.status = STATUS_USED if result.view_used[i] else STATUS_REJECTED
        rec.reason = result.view_reasons[i]


def run_calibration(
    image_dir: str | Path,
    config: Config,
    *,
    out_dir: str | Path | None = None,
    jobs: int = 1,
    progress: bool = False,
    check_pattern: bool = True,
    also: tuple[str, ...] = (),
    on_detected: Callable[[list[ImageRecord], tuple[int, int] | None], None] | None = None,
) -> RunResult:
    """Detect, calibrate and write every output file of a run (the report is a step of its own).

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
    check_pattern : bool
        Stop when the board is larger than the pattern
        (:func:`check_pattern_not_smaller`, about 0.2 s an image on 3 images);
        False for a second detection of images already checked (the report's baselines).
    also : tuple of str
        The report's baselines that refine the board finder's coarse corners, refined in the detection's
        workers too (:func:`detect_images`); their records are :attr:`RunResult.refined`.
    on_detected : callable, optional
        Called with the records and the image size (width, height) once the detection is checked, before the
        calibration (``calib run`` hands the report's coverage figure to its figure process there).

    Returns
    -------
    RunResult

    Raises
    ------
    InputError
        Missing or empty folder, no readable image, images of different sizes.
    ConfigError
        No image shows a board of the configured pattern (with suggestions), or
        the board is larger than the pattern.
    CalibrationError
        Too few usable views, or the solver failed.
    """
    jobs = check_jobs(jobs)
    by_path: dict[str, dict[Path, ImageRecord]] = {}
    folder, records, size, t_detect = detect_folder(image_dir, config, jobs=jobs, progress=progress, also=also,
                                                    refined=by_path)
    names = {r.path: r.name for r in records}
    refined = {m: {names[p]: r for p, r in recs.items()} for m, recs in by_path.items()}
    timings = {"detect": t_detect}
    if check_pattern:
        mark_other_board_type(records, config)
    check_found(folder, records, config, check_pattern=check_pattern)
    if on_detected is not None:
        on_detected(records, size)
    t0 = time.perf_counter()
    with _single_blas_thread():
        found, result = calibrate_records(folder, records, config)
    timings["calibrate"] = time.perf_counter() - t0

    out = None if out_dir is None else Path(out_dir)
    run = RunResult(config, folder, out, records, image_size=size, calibration=result, timings_s=timings,
                    refined=refined)
    if out is None:
        return run
    t0 = time.perf_counter()
    _write_outputs(run, out, found)
    timings["write"] = time.perf_counter() - t0
    return run


def _single_blas_thread():
    """numpy's BLAS on one thread while the calibration's small matrices are solved.

    A calibration's matrices are small (normal equations and covariances of
    tens of parameters); a multi-threaded OpenBLAS spins its threads on them,
    and with ``calib run``'s figure process drawing on the other CPU the spinning
    threads lost to it (bouguet's calibrate stage 0.05-0.08 s alone, 0.11-0.19 s
    beside the figures).  The same limit as the report's
    (:func:`calib.report.build.build_report`).
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1)


def _write_outputs(run: RunResult, out_dir: Path, found: list[ImageRecord]) -> None:
    with staged_run(out_dir) as stage:
        names = write_camera_files(stage, run, found)
        publish_run(stage, out_dir, owned=CAMERA_FILES)
    run.files = {fmt: out_dir / name for fmt, name in names.items()}


def write_run_files(run: RunResult, folder: str | Path, *, payload: dict[str, Any] | None = None
                    ) -> dict[str, Path]:
    """Write a calibrated run's camera files straight into `folder` (a run's staging folder).

    ``calib run`` builds the whole run -- these files and the report -- in one
    staging folder (:func:`calib.io.run_folder.staged_run`) and publishes it
    at once; this writes its first part.  Sets ``run.files`` and
    ``run.timings_s["write"]``.

    Parameters
    ----------
    run : RunResult
        A run with its calibration (:func:`run_calibration` with ``out_dir=None``).
    folder : str or Path
        An existing folder.
    payload : dict, optional
        The run's run.json document, ``run.to_record("run")``, when the caller has built it already (``calib run``
        hands it to the report's figures before the files are written); default built here.

    Returns
    -------
    dict
        Format -> written path.
    """
    folder = Path(folder)
    t0 = time.perf_counter()
    found = [r for r in run.records if r.status in (STATUS_USED, STATUS_REJECTED)]
    names = write_camera_files(folder, run, found, payload=payload)
    run.files = {fmt: folder / name for fmt, name in names.items()}
    run.timings_s["write"] = time.perf_counter() - t0
    return run.files


def write_camera_files(stage: Path, run: RunResult, found: list[ImageRecord], *, prefix: str = "",
                       camera_name: str | None = None, payload: dict[str, Any] | None = None) -> dict[str, str]:
    """Write one camera's files (camera.yaml, camera_info.yaml, .cameramodel, corners.vnl, run.json) into `stage`.

    Parameters
    ----------
    stage : Path
        The staging folder.
    run : RunResult
        The camera's run, with its calibration.
    found : list of ImageRecord
        The records of the calibration's views, in order.
    prefix : str
        Sub-folder of `stage` to write into (``"left/"`` for a rig's camera).
    camera_name : str, optional
        ROS camera_info's ``camera_name``; default ``output.camera_name``.
    payload : dict, optional
        The run.json document, ``run.to_record("run")``; default built here.

    Returns
    -------
    dict
        Format -> file name relative to `stage`.
    """
    from calib.io.cameramodel import write_cameramodel
    from calib.io.opencv_yaml import write_opencv_yaml
    from calib.io.ros_yaml import write_ros_yaml

    config, result = run.config, run.calibration
    formats = config.formats
    weights = weights_by_image(run.records, run.board.n_points)
    names: dict[str, str] = {}
    if prefix:
        (stage / prefix).mkdir(parents=True, exist_ok=True)
    if "opencv-yaml" in formats and result.K is not None:
        names["opencv-yaml"] = prefix + OUTPUT_NAMES["opencv-yaml"]
        write_opencv_yaml(stage / names["opencv-yaml"], result, pattern_size=config.board.pattern,
                          square_size=config.board.square_size, unit=config.board.unit,
                          view_names=[r.name for r in found])
    if "ros-yaml" in formats:
        names["ros-yaml"] = prefix + OUTPUT_NAMES["ros-yaml"]
        write_ros_yaml(stage / names["ros-yaml"], result, camera_name=camera_name or config.output.camera_name)
    if "cameramodel" in formats:
        names["cameramodel"] = prefix + OUTPUT_NAMES["cameramodel"]
        note = f"calib {result.backend} backend, RMS {result.rms_px:.3f} px (per point, OpenCV's definition)"
        write_cameramodel(stage / names["cameramodel"], result, note=note)
    payload = run.to_record("run") if payload is None else payload
    names.update(_write_corner_files(stage, config, run.records, weights, payload, prefix=prefix))
    return names
