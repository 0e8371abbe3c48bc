"""Run a fleet on a Dask cluster: one task per camera, results written here as they come back.

Design
------
* **Where the work runs.** A local ``distributed.LocalCluster`` (worker
  processes, one thread each) unless a scheduler address is given
  (``--scheduler tcp://host:8786`` or ``DASK_SCHEDULER_ADDRESS``).
* **What crosses the network.** Per camera, a :class:`~calib.fleet.tasks.CameraJob`
  (config and image URLs, a few kB) goes out; the workers read the images
  from their URLs themselves; the outcome comes back with the bytes of the
  camera's output files (run.json, camera.yaml, corners.vnl, report: some
  hundred kB to a few MB).  The images never pass through the scheduler or
  this machine.
* **Where results are written.** Only here, on the submitting machine, into
  ``out/<camera>/``: the files go to a staging folder in `out` and the folder
  is renamed into place, so a camera's folder is complete or absent (or the
  previous complete one), never half-written or mixed.
* **Faults.** A camera's own problem (no board, unreadable images, too few
  views, its time limit) comes back as a failed outcome with its reason; a
  worker that dies mid-camera makes the scheduler run that camera again on
  another worker (Dask's ``distributed.scheduler.allowed-failures``, 3 by
  default, after which the camera fails with that reason); Ctrl-C cancels
  what is left: finished cameras keep their folders and a re-run goes on
  from there.
* **Resume.** Each camera's run.json carries the content hash of its config
  and images (:func:`input_hash`); a camera whose folder has run.json with
  the same hash is skipped unless `force`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from calib.config import Config, parse_config
from calib.errors import CalibError, ConfigError, InputError
from calib.fleet.manifest import CameraSpec, ImageRef, list_camera_images, list_rig_images
from calib.fleet.tasks import FLEET_KEY, CameraJob, CameraOutcome, run_camera_job
from calib.refine.warm import ensure_kernels_compiled

__all__ = ["CameraState", "FleetProgress", "input_hash", "run_fleet", "publish_camera"]


@dataclass
class CameraState:
    """Where one camera of the fleet stands.

    Attributes
    ----------
    name : str
    status : {"queued", "done", "skipped", "failed", "interrupted"}
        ``skipped``: complete from an earlier run with the same inputs.
    reason : str
        Why it failed (one line naming its folder or file).
    seconds : float
        Wall time of the camera on its worker (0 when skipped).
    worker : str
    source : str
    cpu_s : float
        CPU time of the camera's run in its helper process, seconds (NaN when unknown).
    """

    name: str
    status: str = "queued"
    reason: str = ""
    seconds: float = 0.0
    worker: str = ""
    source: str = ""
    cpu_s: float = math.nan


@dataclass
class FleetProgress:
    """Counts handed to the progress callback after every change, and at least every second.

    Attributes
    ----------
    total, done, failed, skipped, running, queued : int
    elapsed_s : float
    left_s : float
        Estimated seconds to the end: mean wall time per finished camera
        in this run, times the cameras left, over the workers' threads;
        NaN until a camera has finished.
    dashboard : str
    """

    total: int
    done: int = 0
    failed: int = 0
    skipped: int = 0
    running: int = 0
    queued: int = 0
    elapsed_s: float = 0.0
    left_s: float = float("nan")
    dashboard: str = ""
    last: CameraState | None = None
    states: list[CameraState] = field(default_factory=list)


def input_hash(config: Config, images: list[ImageRef], kind: str = "camera") -> str:
    """SHA-256 of a camera's inputs: its config (:meth:`Config.to_dict`) and its images' names, sizes and stamps.

    The image bytes are not read: a file's name, size and modification time
    (or its store's ETag) stand for its content, as for ``make`` and ``rsync``.
    """
    doc = {"kind": kind, "config": config.to_dict(),
           "images": [[r.name, r.size, r.stamp] for r in images]}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode("utf-8")).hexdigest()


def completed_hash(camera_dir: Path) -> str | None:
    """The input hash in ``camera_dir/run.json``'s fleet block (a rig's: ``fleet.json``), or None when absent."""
    for name in ("run.json", "fleet.json"):
        try:
            doc = json.loads((camera_dir / name).read_text(encoding="utf-8"))
            return str(doc[FLEET_KEY]["input_hash"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return None


def publish_camera(out_dir: Path, name: str, files: dict[str, bytes]) -> Path:
    """Write one camera's files to ``out_dir/name`` as a whole: staged beside it, then renamed into place.

    An earlier folder of that name is replaced only once the new one is
    complete; at no moment does ``out_dir/name`` hold a mix of both.
    """
    final = out_dir / name
    stage = Path(tempfile.mkdtemp(prefix=f".{name}.staging-", dir=out_dir))
    old = None
    try:
        for rel, data in files.items():
            path = stage / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        if final.exists():
            old = out_dir / f".{name}.old-{uuid.uuid4().hex[:8]}"
            os.replace(final, old)
        os.replace(stage, final)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    return final


def camera_config(base: Config, spec: CameraSpec) -> Config:
    """The fleet's config with `spec`'s overrides on top (ConfigError naming the camera and the key)."""
    if not spec.overrides:
        return base
    try:
        return parse_config(base.to_dict(), overrides=spec.overrides,
                            override_origins={k: "the manifest" for k in spec.overrides})
    except ConfigError as exc:
        raise ConfigError(f"camera {spec.name}: {exc}") from None


def _local_folder(spec: CameraSpec) -> str | None:
    src = spec.source
    if any(c in src for c in "*?["):
        return None
    if src.startswith("file://"):
        src = src[len("file://"):]
    elif "://" in src:
        return None
    return src


def _make_client(scheduler: str | None, workers: int | None):
    from distributed import Client, LocalCluster

    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    if address:
        return Client(address), None
    # the local workers share this machine's numba cache: compile the kernels once here, not in each of them
    ensure_kernels_compiled()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0")
    return Client(cluster), cluster


def run_fleet(
    specs: list[CameraSpec],
    config: Config,
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    force: bool = False,
    time_limit_s: float | None = 1800.0,
    report: bool = True,
    baselines: bool = False,
    progress: Callable[[FleetProgress], None] | None = None,
    client: Any = None,
    task: Callable[[CameraJob], CameraOutcome] = run_camera_job,
    states_out: list[CameraState] | None = None,
) -> list[CameraState]:
    """Calibrate every camera of a fleet, each one as one ``calib run`` on a Dask worker.

    Parameters
    ----------
    specs : list of CameraSpec
        :func:`~calib.fleet.manifest.discover_cameras` or :func:`~calib.fleet.manifest.load_manifest`.
    config : Config
        The fleet's config; a camera's overrides go on top.
    out_dir : str or Path
        ``out/<camera>/`` for each camera (written on this machine).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); else
        ``DASK_SCHEDULER_ADDRESS``; else a local cluster is started.
    workers : int, optional
        Worker processes of the local cluster (default: one per core).
    force : bool
        Redo cameras whose outputs are complete for the same inputs.
    time_limit_s : float or None
        Per-camera wall-clock limit, in seconds (the camera runs in a
        helper process of the worker, killed at the limit); None for none.
    report, baselines : bool
        Build each camera's report; with the baselines' comparison.
    progress : callable, optional
        Called with a :class:`FleetProgress` after every change and about every second.
    client : distributed.Client, optional
        Use this client (its cluster is left running).
    task : callable
        The per-camera task (tests substitute one that kills its worker).
    states_out : list, optional
        Filled with the states as soon as they exist, so that a caller
        interrupted by Ctrl-C still has them.

    Returns
    -------
    list of CameraState
        One per spec, in order.

    Raises
    ------
    ConfigError
        A camera's overrides are invalid (before anything runs).
    KeyboardInterrupt
        Re-raised after the cancelled cameras are marked ``interrupted``.
    """
    from distributed import wait

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    states = [CameraState(s.name, source=s.source) for s in specs]
    if states_out is not None:
        states_out[:] = states
    jobs: list[tuple[CameraState, CameraJob]] = []
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(f"{out}: two cameras named {dup[0]}")
    for spec, state in zip(specs, states):
        cfg = camera_config(config, spec)
        try:
            images = list_camera_images(spec) if spec.kind == "camera" else list_rig_images(spec)
        except CalibError as exc:
            state.status, state.reason = "failed", str(exc)
            continue
        h = input_hash(cfg, images, spec.kind)
        if not force and completed_hash(out / spec.name) == h:
            state.status = "skipped"
            continue
        folder = _local_folder(spec)
        jobs.append((state, CameraJob(spec.name, spec.kind, spec.source, folder,
                                      tuple((r.url, r.name) for r in images), cfg.to_dict(), h, report=report,
                                      baselines=baselines, time_limit_s=time_limit_s)))
    info = FleetProgress(total=len(states), states=states)
    t_start = time.perf_counter()

    def tell(last: CameraState | None = None) -> None:
        if progress is None:
            return
        info.done = sum(s.status == "done" for s in states)
        info.failed = sum(s.status == "failed" for s in states)
        info.skipped = sum(s.status == "skipped" for s in states)
        info.elapsed_s = time.perf_counter() - t_start
        finished = [s for s in states if s.status in ("done", "failed") and s.seconds > 0]
        if finished and pending:
            info.left_s = info.elapsed_s / len(finished) * len(pending)
        elif not pending:
            info.left_s = 0.0
        info.last = last
        progress(info)

    pending: dict[Any, CameraState] = {}
    if not jobs:
        tell()
        return states
    own_client, own = client is None, None
    if client is None:
        client, own = _make_client(scheduler, workers)
    try:
        info.dashboard = str(getattr(client, "dashboard_link", "") or "")
        tag = uuid.uuid4().hex[:8]
        for state, job in jobs:
            fut = client.submit(task, job, key=f"calib-camera-{job.name}-{tag}", pure=False)
            pending[fut] = state
        keys = {f.key: s for f, s in pending.items()}
        tell()
        try:
            while pending:
                try:
                    wait(list(pending), timeout=1.0, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    pass
                for fut in [f for f in pending if f.done()]:
                    state = pending.pop(fut)
                    _settle(fut, state, out)
                    _count_running(client, keys, pending, info)
                    tell(state)
                _count_running(client, keys, pending, info)
                tell()
        except KeyboardInterrupt:
            for fut, state in pending.items():
                fut.cancel()
                state.status, state.reason = "interrupted", "interrupted before it finished (Ctrl-C)"
            pending.clear()
            raise
    finally:
        if own_client:
            client.close()
        if own is not None:
            own.close()
    return states


def _count_running(client: Any, keys: dict[Any, CameraState], pending: dict[Any, CameraState],
                   info: FleetProgress) -> None:
    """Running cameras: the pending ones the scheduler has handed to a worker (one thread each)."""
    try:
        processing = client.processing()
    except Exception:  # noqa: BLE001 - the count is only for the progress line
        processing = {}
    on_workers = {k for tasks in processing.values() for k in tasks}
    try:
        threads = sum(client.nthreads().values())
    except Exception:  # noqa: BLE001
        threads = len(processing)
    info.running = min(threads, sum(1 for f in pending if f.key in on_workers))
    info.queued = len(pending) - info.running


def _settle(fut: Any, state: CameraState, out: Path) -> None:
    """Record a finished future: publish a done camera's files, or note why it failed."""
    try:
        outcome: CameraOutcome = fut.result()
    except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker after repeated worker deaths
        state.status = "failed"
        state.reason = f"{state.source}: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}".rstrip(": ")
        return
    state.seconds, state.worker, state.cpu_s = outcome.seconds, outcome.worker, outcome.cpu_s
    if outcome.status != "done":
        state.status, state.reason = "failed", outcome.reason
        return
    try:
        publish_camera(out, state.name, outcome.files)
    except OSError as exc:
        state.status, state.reason = "failed", f"{out / state.name}: cannot write the outputs ({exc.strerror or exc})"
        return
    state.status = "done"
