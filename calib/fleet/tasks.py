"""One camera of a fleet, as a Dask task: fetch its images, ``calib run`` it, return its files.

:func:`run_camera_job` runs on a worker.  It reads the camera's images from
their URLs into a private temporary folder (a local folder is used in place),
runs exactly what ``calib run`` runs (:func:`calib.pipeline.run_calibration`,
then :func:`calib.report.build_report_or_reason`) into a private temporary
output folder, and returns every output file's bytes in a
:class:`CameraOutcome`; the submitting machine writes them (see
:mod:`calib.fleet.runner`).  Nothing is written on a shared file system, so a
worker that dies mid-camera leaves nothing behind but its own temporary
folder, and the camera is simply run again elsewhere by the scheduler.

The camera runs in a helper process of the worker
(``python -m calib.fleet.child --serve``, one per worker thread, started
once and replaced every :data:`HELPER_MAX_CAMERAS` cameras), killed when the
limit passes: a detector stuck on a pathological image cannot hold a worker
for ever; and the pipeline's own per-image time limit, which needs child
processes, works there (Dask's worker processes are daemonic and may not
have any).  The helper ends itself when its worker dies.
"""

from __future__ import annotations

import json
import math
import os
import select
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["CameraJob", "CameraOutcome", "calibrate_folder", "helper_pids", "one_core", "run_camera_job"]

FLEET_KEY = "fleet"
"""The key of run.json's fleet block: ``input_hash``, ``camera``, ``source``."""


@dataclass(frozen=True)
class CameraJob:
    """Everything a worker needs for one camera (a few kB: no image data).

    Attributes
    ----------
    name : str
    kind : {"camera", "rig"}
    source : str
        The folder or glob as given (written into run.json).
    folder : str or None
        The local folder to read in place, when `source` is one; else None
        and `images` are fetched.
    images : tuple of (url, name)
    config : dict
        :meth:`calib.config.Config.to_dict` of the camera's config.
    input_hash : str
        The content hash of config and images (:func:`calib.fleet.runner.input_hash`).
    report, baselines : bool
        Build the report; with the baselines' comparison.
    time_limit_s : float or None
        Wall-clock limit of the camera, in seconds; None for none.
    """

    name: str
    kind: str
    source: str
    folder: str | None
    images: tuple[tuple[str, str], ...]
    config: dict[str, Any]
    input_hash: str
    report: bool = True
    baselines: bool = False
    time_limit_s: float | None = None


@dataclass
class CameraOutcome:
    """What a worker sends back for one camera.

    Attributes
    ----------
    name : str
    status : {"done", "failed"}
    reason : str
        One line, naming the camera's folder or file ("" when done).
    files : dict of str -> bytes
        Output file name (relative to the camera's folder) -> content.
    seconds : float
        Wall time on the worker, fetching included.
    worker : str
        The worker's address.
    timings_s : dict
        The run's stages (``fetch``, ``detect``, ``calibrate``, ``write``, ``report``), seconds.
    cpu_s : float
        CPU time (user + system) the camera's run took in the helper process
        and its children, seconds; NaN when the helper did not report it
        (stopped at the time limit, or died).
    """

    name: str
    status: str
    reason: str = ""
    files: dict[str, bytes] = field(default_factory=dict)
    seconds: float = 0.0
    worker: str = ""
    timings_s: dict[str, float] = field(default_factory=dict)
    cpu_s: float = math.nan


def one_core() -> None:
    """One thread for OpenCV, numba and the BLAS in this process: a fleet's parallelism is one camera per worker thread.

    Without it a single worker's OpenCV would use every core, and N workers
    would oversubscribe the machine N times.
    """
    numba = sys.modules.get("numba")
    # read when numba loads, and again on each compilation: once loaded, it must keep the loaded value
    os.environ["NUMBA_NUM_THREADS"] = "1" if numba is None else str(numba.config.NUMBA_NUM_THREADS)
    import cv2
    from threadpoolctl import threadpool_limits

    cv2.setNumThreads(1)
    threadpool_limits(1)
    if numba is not None:
        numba.set_num_threads(1)


def helper_pids() -> list[int]:
    """Process ids of this worker's live helper processes (for memory measurements)."""
    return [proc.pid for proc, _ in _helpers.values() if proc.poll() is None]


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return ""


def _fetch(job: CameraJob, into: Path) -> Path:
    """The folder the run reads: `job.folder` itself, or `into` filled from the URLs."""
    if job.folder is not None:
        return Path(job.folder)
    import fsspec

    into.mkdir()
    for url, name in job.images:
        (into / name).parent.mkdir(parents=True, exist_ok=True)   # a rig's <camera>/<file>
        if "://" not in url or url.startswith("file://"):
            local = url[len("file://"):] if url.startswith("file://") else url
            os.symlink(os.path.abspath(local), into / name)
        else:
            with fsspec.open(url, "rb") as src, open(into / name, "wb") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
    return into


def calibrate_folder(job: CameraJob, image_dir: Path, out_dir: Path) -> dict[str, float]:
    """``calib run`` of one camera into `out_dir`, with the fleet block added to run.json.

    Returns
    -------
    dict
        The run's timings, seconds.

    Raises
    ------
    CalibError
        What ``calib run`` raises (too few views, no board, no readable image).
    """
    from calib.config import parse_config
    from calib.io.run_json import read_run_json, write_run_json
    from calib.pipeline import run_calibration

    config = parse_config(job.config, source=None)
    if job.kind == "rig":
        return _calibrate_rig(job, config, image_dir, out_dir)
    run = run_calibration(image_dir, config, out_dir=out_dir, jobs=1, progress=False)
    timings = dict(run.timings_s)
    if "report" in config.formats and job.report:
        from calib.report import build_report_or_reason

        t0 = time.perf_counter()
        build_report_or_reason(out_dir, baselines=job.baselines, jobs=1, progress=False)
        timings["report"] = time.perf_counter() - t0
    run_json = out_dir / "run.json"
    if run_json.exists():
        doc = read_run_json(run_json)
        doc[FLEET_KEY] = {"camera": job.name, "source": job.source, "input_hash": job.input_hash,
                          "seconds": timings}
        write_run_json(run_json, doc)
    return timings


def _calibrate_rig(job: CameraJob, config: Any, image_dir: Path, out_dir: Path) -> dict[str, float]:
    """The hook for multi-camera rigs (issue 10): ``calib.rig.run_rig_calibration`` over the rig's camera folders.

    The rig's input hash goes to ``fleet.json`` (a rig's run files are the rig
    module's); the fleet summary lists a rig without per-camera intrinsics.
    """
    import importlib

    from calib.errors import CalibrationError
    from calib.io.atomic import atomic_open

    try:
        run_rig = importlib.import_module("calib.rig").run_rig_calibration
    except (ImportError, AttributeError):
        raise CalibrationError(f"{job.source}: a rig (one folder per camera); "
                               f"rig calibration is not in this version of calib") from None
    cameras = [(p.name, p) for p in sorted(image_dir.iterdir()) if p.is_dir()]
    t0 = time.perf_counter()
    run_rig(cameras, config, out_dir=out_dir, jobs=1, progress=False)
    timings = {"rig": time.perf_counter() - t0}
    with atomic_open(out_dir / "fleet.json") as f:
        json.dump({FLEET_KEY: {"camera": job.name, "source": job.source, "input_hash": job.input_hash,
                               "kind": "rig", "seconds": timings}}, f)
    return timings


def _read_outputs(out_dir: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out_dir)): p.read_bytes() for p in sorted(out_dir.rglob("*"))
            if p.is_file() and not p.name.startswith(".")}


HELPER_MAX_CAMERAS = 20
"""A worker's helper process is replaced after this many cameras, so that its memory stays that of one camera."""

_helpers: dict[int, tuple[subprocess.Popen, int]] = {}
"""Thread id -> (helper process, cameras it has run): one helper per worker thread."""


def _stop_helper(key: int) -> None:
    proc, _ = _helpers.pop(key, (None, 0))
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()


def _helper() -> subprocess.Popen:
    """This thread's helper process (``python -m calib.fleet.child --serve``), started on first use."""
    key = threading.get_ident()
    proc, uses = _helpers.get(key, (None, 0))
    if proc is not None and (proc.poll() is not None or uses >= HELPER_MAX_CAMERAS):
        _stop_helper(key)
        proc = None
    if proc is None:
        proc = subprocess.Popen([sys.executable, "-m", "calib.fleet.child", "--serve"], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1)
        uses = 0
    _helpers[key] = (proc, uses + 1)
    return proc


def _in_child(job: CameraJob, image_dir: Path, out_dir: Path, work: Path
              ) -> tuple[str, str, dict[str, float], float]:
    """The camera in this worker thread's helper process, killed (and replaced next time) at the time limit, if any.

    The helper imports calib once and serves camera after camera (a process
    start costs 2-3 s of imports on a loaded 2-core machine).

    Returns
    -------
    (status, reason, timings in seconds, CPU seconds or NaN)
    """
    spec = work / "job.json"
    result = work / "result.json"
    spec.write_text(json.dumps({"job": _job_dict(job), "image_dir": str(image_dir), "out_dir": str(out_dir),
                                "result": str(result)}), encoding="utf-8")
    key = threading.get_ident()
    proc = _helper()
    assert proc.stdin is not None and proc.stdout is not None  # both are pipes
    try:
        proc.stdin.write(f"{spec}\n")
        proc.stdin.flush()
    except OSError:
        _stop_helper(key)
        return "failed", f"{job.source}: the calibration process could not be started", {}, math.nan
    ready, _, _ = select.select([proc.stdout], [], [], job.time_limit_s)
    if not ready:
        _stop_helper(key)
        return ("failed", f"{job.source}: time limit of {job.time_limit_s:g} s exceeded (the camera was stopped)", {},
                math.nan)
    line = proc.stdout.readline()
    if line.strip() == "done" and result.exists():
        doc = json.loads(result.read_text(encoding="utf-8"))
        return doc["status"], doc["reason"], doc["timings_s"], float(doc.get("cpu_s", math.nan))
    code = proc.poll()
    _stop_helper(key)
    return ("failed", f"{job.source}: the calibration process ended{'' if code is None else f' with code {code}'}", {},
            math.nan)


def _job_dict(job: CameraJob) -> dict[str, Any]:
    from dataclasses import asdict

    return asdict(job)


def job_from_dict(doc: dict[str, Any]) -> CameraJob:
    """The inverse of the child's JSON form of a :class:`CameraJob`."""
    doc = dict(doc)
    doc["images"] = tuple(tuple(i) for i in doc["images"])
    return CameraJob(**doc)


def run_camera_job(job: CameraJob) -> CameraOutcome:
    """Run one camera on this worker and return its outcome (never raises for a camera's problem).

    Parameters
    ----------
    job : CameraJob

    Returns
    -------
    CameraOutcome
        ``done`` with every output file's bytes, or ``failed`` with the
        reason; a failed camera returns no files.
    """
    t0 = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix=f"calib-fleet-{job.name}-"))
    try:
        t_fetch = time.perf_counter()
        try:
            image_dir = _fetch(job, work / "images")
        except OSError as exc:
            what = f"no such file: {exc}" if isinstance(exc, FileNotFoundError) else f"{type(exc).__name__}: {exc}"
            return CameraOutcome(job.name, "failed", f"{job.source}: cannot fetch the images ({what})",
                                 seconds=time.perf_counter() - t0, worker=_worker_address())
        t_fetch = time.perf_counter() - t_fetch
        out_dir = work / "out"
        status, reason, timings, cpu_s = _in_child(job, image_dir, out_dir, work)
        files = _read_outputs(out_dir) if status == "done" and out_dir.exists() else {}
        return CameraOutcome(job.name, status, reason, files, seconds=time.perf_counter() - t0,
                             worker=_worker_address(), timings_s={"fetch": t_fetch, **timings}, cpu_s=cpu_s)
    finally:
        shutil.rmtree(work, ignore_errors=True)
