"""The report's figures drawn in a separate process, started and warmed up before they are needed.

matplotlib is pure Python for most of a figure, so a thread drawing them holds
the GIL and barely overlaps the report's other work (its baseline, its hold-out
fits); another process does, on another CPU.  The process is a one-worker
:class:`concurrent.futures.ProcessPoolExecutor` with the ``spawn`` start method
(a fresh interpreter: no copy of the caller's threads, OpenCV or BLAS).
``calib run`` starts it (:func:`start_figure_process`) before the detection,
and its initializer imports matplotlib and lays out a first text meanwhile;
:func:`calib.report.build.build_report` hands it each figure's arrays
(:meth:`FigureProcess.submit`, a future per call) and collects the PNG bytes at
the end (:meth:`FigureProcess.collect`).

Ctrl-C reaches only the parent: the worker is spawned with SIGINT blocked,
ignores it from its initializer on, and moves to a session of its own there.  The parent stops it in a ``finally`` of a
failed or interrupted report (and at exit); a watcher thread in the worker ends
it when the parent is gone, so it does not outlive a parent that was killed.
When it cannot be started, or breaks, the report draws the figures in its own
process instead, with the same bytes.
"""

from __future__ import annotations

import atexit
import contextlib
import pickle
import signal
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, Callable

from calib.parallel import stop_pool

__all__ = ["FigureProcess", "draw_all", "running_figure_process", "start_figure_process", "stop_figure_process"]

WAIT_S = 300.0
"""Longest wait for the figures of one report, seconds; past it they are drawn in the calling process."""

Calls = dict[str, tuple[Callable[..., Any], tuple, dict]]


def draw_all(calls: Calls) -> dict[str, Any]:
    """Draw each figure; name -> its function's result (PNG bytes, a dict, None) or the exception it raised."""
    out: dict[str, Any] = {}
    for name, (fn, args, kwargs) in calls.items():
        try:
            out[name] = fn(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - reported by the report as a note
            out[name] = exc
    return out


def _draw_sendable(calls: Calls) -> dict[str, Any]:  # pragma: no cover - runs in the worker
    """:func:`draw_all`, with every exception that does not pickle replaced by a RuntimeError of its text."""
    out = draw_all(calls)
    for name, value in out.items():
        if isinstance(value, Exception):
            try:
                pickle.dumps(value)
            except Exception:  # noqa: BLE001 - any exception type may be raised by a figure
                out[name] = RuntimeError(f"{type(value).__name__}: {value}")
    return out


def _worker_init() -> None:  # pragma: no cover - runs in the worker
    """Ignore Ctrl-C (the parent handles it), leave the parent's session, exit with the parent, import
    matplotlib and lay out a text."""
    import multiprocessing
    import os
    from multiprocessing.connection import wait

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # discards a Ctrl-C held back while the worker started
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    # a session of its own: out of the terminal's process group, and (Linux's autogroup scheduling) a CPU share
    # of its own on a loaded machine, beside calib's detection workers rather than taken from them
    with contextlib.suppress(OSError):
        os.setsid()
    parent = multiprocessing.parent_process()
    if parent is not None:
        def watch() -> None:
            wait([parent.sentinel])
            os._exit(0)

        threading.Thread(target=watch, name="calib-figure-parent", daemon=True).start()
    from calib.report import plots

    with contextlib.suppress(Exception):  # a failing figure is reported when it is drawn
        plots.warm_up()


class FigureProcess:
    """A one-worker process pool that draws figure calls, started by :meth:`start`.

    :meth:`submit` returns a future without waiting for the calls to be drawn; :meth:`collect` waits for
    the futures given; :meth:`stop` ends the process.  Several reports (threads) may use one process: each
    collects its own futures.
    """

    def __init__(self) -> None:
        self._pool: ProcessPoolExecutor | None = None
        self._pid: int | None = None
        self._lock = threading.Lock()

    def start(self) -> bool:
        """Start the worker (its import of matplotlib goes on meanwhile); False if it cannot be started."""
        import multiprocessing

        try:
            pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                       initializer=_worker_init)
            # the worker is spawned here, with SIGINT blocked: a Ctrl-C while it imports is the parent's alone
            blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            try:
                pool.submit(int)
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        except (OSError, ValueError, RuntimeError):
            return False
        with self._lock:
            self._pool = pool
            self._pid = next(iter(getattr(pool, "_processes", None) or {}), None)
        return True

    def alive(self) -> bool:
        pool = self._pool
        return pool is not None and not getattr(pool, "_broken", False)

    @property
    def pid(self) -> int | None:
        return self._pid if self._pool is not None else None

    def submit(self, calls: Calls) -> Future | None:
        """Queue `calls` for drawing; their future, or None (nothing queued) if they do not pickle or the
        process is gone."""
        pool = self._pool
        if pool is None or not self.alive():
            return None
        try:
            pickle.dumps(calls, protocol=pickle.HIGHEST_PROTOCOL)  # refused here, not in the pool's feeder thread
            return pool.submit(_draw_sendable, calls)
        except Exception:  # noqa: BLE001 - does not pickle, or the pool broke or shut down: the caller draws it
            return None

    def collect(self, futures: list[Future], timeout_s: float = WAIT_S) -> dict[str, Any]:
        """Wait for `futures`; name -> result, without those the process did not return.

        A process that breaks or does not answer within `timeout_s` is stopped; what it did not draw is
        missing from the result (the caller draws it).
        """
        out: dict[str, Any] = {}
        deadline = time.monotonic() + timeout_s
        for future in futures:
            try:
                out.update(future.result(timeout=max(0.0, deadline - time.monotonic())))
            except Exception:  # noqa: BLE001 - BrokenProcessPool, a timeout, cancelled: drawn by the caller
                self.stop()
        return out

    def discard(self, futures: list[Future]) -> None:
        """Forget `futures`: the process is stopped if it still owes one of them (it would draw for no one)."""
        if any(not f.done() for f in futures):
            self.stop()

    def stop(self) -> None:
        """End the process (at once: it holds nothing that must be saved)."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is None:
            return
        stop_pool(pool)


_PROCESS: list[FigureProcess] = []
_LOCK = threading.Lock()


def start_figure_process() -> FigureProcess | None:
    """The figure process of this process, started (once) if it is not running; None if it cannot start."""
    with _LOCK:
        if _PROCESS and _PROCESS[0].alive():
            return _PROCESS[0]
        _PROCESS.clear()
        fp = FigureProcess()
        if not fp.start():
            return None
        _PROCESS.append(fp)
        return fp


def running_figure_process() -> FigureProcess | None:
    """This process's figure process if it is running (none is started here), else None."""
    with _LOCK:
        return _PROCESS[0] if _PROCESS and _PROCESS[0].alive() else None


def stop_figure_process() -> None:
    """Stop this process's figure process, if any."""
    with _LOCK:
        while _PROCESS:
            _PROCESS.pop().stop()


atexit.register(stop_figure_process)
