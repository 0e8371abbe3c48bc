"""The report's figures drawn in a separate process, started and warmed up before they are needed.

matplotlib is pure Python for most of a figure, so a thread drawing them holds
the GIL and barely overlaps the report's other work (its baseline, its hold-out
fits); another process does, on another CPU.  ``calib run`` starts it
(:func:`start_figure_process`) before the detection, so that its interpreter,
matplotlib's import and the first text layout are done by the time the
calibration is; :func:`calib.report.build.build_report` then hands it the
arrays of each figure (:meth:`FigureProcess.submit`) and collects the PNG
bytes at the end (:meth:`FigureProcess.collect`).

The process ignores Ctrl-C (the parent handles it, and stops the process in a
``finally``), and exits when the parent closes the task queue or dies.  When it
cannot be started, or stops answering, the report draws the figures in its own
process instead, with the same bytes.
"""

from __future__ import annotations

import itertools
import pickle
import queue
import signal
import threading
import time
from typing import Any, Callable

__all__ = ["FIGURE_PROCESS_NAME", "FigureProcess", "draw_all", "start_figure_process",
           "stop_figure_process"]

FIGURE_PROCESS_NAME = "calib-report-figures"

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


def _sendable(results: dict[str, Any]) -> dict[str, Any]:
    """`results` with every exception that does not pickle replaced by a RuntimeError of the same text."""
    out = {}
    for name, value in results.items():
        if isinstance(value, Exception):
            try:
                pickle.dumps(value)
            except Exception:  # noqa: BLE001 - any exception type may be raised by a figure
                value = RuntimeError(f"{type(value).__name__}: {value}")
        out[name] = value
    return out


def _serve(tasks, results) -> None:  # pragma: no cover - runs in the child process
    """The child's loop: warm up, then draw each (token, calls) task and put (token, results) back."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's; it stops this process
    from calib.report import plots

    try:
        plots.warm_up()
    except Exception:  # noqa: BLE001 - a failing figure is reported when it is drawn
        pass
    while True:
        try:
            task = tasks.get()
        except (EOFError, OSError):
            return
        if task is None:
            return
        token, calls = pickle.loads(task)
        results.put((token, _sendable(draw_all(calls))))


class FigureProcess:
    """A child process that draws figure calls, started by :meth:`start`.

    Submit with :meth:`submit` (it pickles the calls at once and returns
    without waiting), then :meth:`collect` the results of every submission;
    :meth:`stop` ends the process.  One report at a time uses it.
    """

    def __init__(self) -> None:
        self._process: Any = None
        self._tasks: Any = None
        self._results: Any = None
        self._pending: set[int] = set()
        self._tokens = itertools.count()

    def start(self) -> bool:
        """Start the process (spawned: no state of this one is copied); False if it cannot be started."""
        import multiprocessing

        try:
            ctx = multiprocessing.get_context("spawn")
            self._tasks, self._results = ctx.Queue(), ctx.Queue()
            # a task left in the queue of a process that was stopped must not hold up this one's exit
            self._tasks.cancel_join_thread()
            self._process = ctx.Process(target=_serve, args=(self._tasks, self._results), name=FIGURE_PROCESS_NAME,
                                        daemon=True)
            self._process.start()
        except (OSError, ValueError, RuntimeError):
            self.stop()
            return False
        return True

    def alive(self) -> bool:
        return self._process is not None and self._process.is_alive()

    @property
    def pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    def submit(self, calls: Calls) -> bool:
        """Queue `calls` for drawing; False (nothing queued) if they cannot be pickled or the process is gone."""
        if not self.alive():
            return False
        token = next(self._tokens)
        try:
            data = pickle.dumps((token, calls), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # noqa: BLE001 - an argument that does not pickle: the caller draws it itself
            return False
        try:
            self._tasks.put(data)
        except (OSError, ValueError):
            self.stop()
            return False
        self._pending.add(token)
        return True

    def collect(self, timeout_s: float = WAIT_S) -> dict[str, Any]:
        """Wait for every submitted call; name -> result, without the ones the process did not return.

        A process that dies or does not answer within `timeout_s` is stopped; what it did not draw is
        missing from the result (the caller draws it).
        """
        out: dict[str, Any] = {}
        deadline = time.monotonic() + timeout_s
        while self._pending:
            try:
                token, results = self._results.get(timeout=0.2)
            except queue.Empty:
                if not self.alive() or time.monotonic() > deadline:
                    self.stop()
                    break
                continue
            except (EOFError, OSError, ValueError):
                self.stop()
                break
            if token in self._pending:  # an earlier report's leftovers are dropped
                self._pending.discard(token)
                out.update(results)
        return out

    def discard(self) -> None:
        """Forget what was submitted and not collected: the process is stopped if it still owes results."""
        if self._pending:
            self.stop()

    def stop(self) -> None:
        """End the process (at once: it holds nothing that must be saved) and close its queues."""
        process, self._process = self._process, None
        self._pending.clear()
        if process is not None:
            if process.is_alive():
                process.terminate()
            process.join(timeout=5)
            if process.is_alive():  # pragma: no cover - terminate is SIGTERM, which matplotlib does not catch
                process.kill()
                process.join(timeout=5)
        for q in (self._tasks, self._results):
            if q is not None:
                q.close()
        self._tasks = self._results = None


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


def stop_figure_process() -> None:
    """Stop this process's figure process, if any."""
    with _LOCK:
        while _PROCESS:
            _PROCESS.pop().stop()
