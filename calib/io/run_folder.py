"""A run's output folder: built aside, published whole, never mixed with an earlier run.

``calib run`` writes every file of a run -- camera files, corners, run.json,
the report with its figures and ``compare/`` -- into a staging folder inside
``--out``, and only when all of it is there moves it into ``--out``
(:func:`staged_run`).  Publishing also removes the files an earlier run left
that this run did not write (:data:`RUN_OWNED`: a ``camera_info.yaml`` of
another camera, a report of an older calibration), so the folder always
holds one run.  Files calib does not own are never touched.  An error or
Ctrl-C before publishing removes the staging folder and leaves ``--out`` as
it was; SIGINT is held off during the few renames of the publish itself.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path
from typing import Iterator

from calib.errors import InputError

__all__ = ["CAMERA_FILES", "RUN_OWNED", "publish_run", "staged_run"]

RUN_OWNED = (
    "camera.yaml", "camera_info.yaml", "camera.cameramodel", "corners.vnl", "run.json",
    "report.html", "report.md", "report.json", "report-figures", "compare", "truth.json", "frames",
)
"""Names in an output folder that belong to a calib run (files and folders)."""

CAMERA_FILES = ("camera.yaml", "camera_info.yaml", "camera.cameramodel", "corners.vnl", "run.json")
"""The files of a calibration without its report (:func:`calib.pipeline.run_calibration` from Python)."""

_STAGE_PREFIX = ".calib-run-"


@contextlib.contextmanager
def _sigint_held() -> Iterator[None]:
    """Delay SIGINT until the block is done (main thread on POSIX; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def publish_run(stage: Path, out_dir: Path, *, owned: tuple[str, ...] = RUN_OWNED) -> list[str]:
    """Move everything in `stage` into `out_dir`, removing run-owned names the stage does not have.

    Parameters
    ----------
    stage : Path
        A folder holding one complete run.
    out_dir : Path
        The output folder.
    owned : tuple of str
        The names this publish may remove: a whole run's (``calib run``), or
        only the camera files (:data:`CAMERA_FILES`) for a step that writes
        those alone and leaves the report, and a ``truth.json`` written
        beside it, to the caller.

    Returns
    -------
    list of str
        The stale names removed from `out_dir`.
    """
    stage, out_dir = Path(stage), Path(out_dir)
    new = {p.name for p in stage.iterdir()}
    trash = Path(tempfile.mkdtemp(prefix=".calib-old-", dir=out_dir))
    removed = []
    with _sigint_held():
        for name in owned:
            old = out_dir / name
            if name not in new and (old.exists() or old.is_symlink()):
                os.replace(old, trash / name)
                removed.append(name)
        for name in sorted(new):
            target = out_dir / name
            if target.is_dir() and not target.is_symlink():
                os.replace(target, trash / name)  # a folder cannot be replaced in one rename
            os.replace(stage / name, target)
    shutil.rmtree(trash, ignore_errors=True)
    return removed


@contextlib.contextmanager
def staged_run(out_dir: str | Path) -> Iterator[Path]:
    """A staging folder inside `out_dir` for one run; the caller publishes it with :func:`publish_run`.

    On leaving the block -- normally, by an error or by Ctrl-C -- the staging
    folder and whatever is left in it are removed, and `out_dir` too if this
    call created it and it is empty.

    Raises
    ------
    InputError
        ``out_dir: cannot write the outputs (...)`` when the folder cannot be
        made or written.
    """
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=_STAGE_PREFIX, dir=out_dir))
    except OSError as exc:
        raise InputError(f"{out_dir}: cannot write the outputs ({exc.strerror or exc})") from None
    try:
        yield stage
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        if created:  # a run that failed leaves no empty folder it made itself
            with contextlib.suppress(OSError):
                out_dir.rmdir()  # only if empty
