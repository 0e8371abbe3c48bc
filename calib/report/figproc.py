"""The report's figures drawn in a separate process, started and warmed up before they are needed.

matplotlib is pure Python for most of a figure, so a thread drawing them holds
the GIL and barely overlaps the report's other work (its baseline, its hold-out
fits); another process does, on another CPU.  ``calib run`` starts it
(:func:`start_figure_process`) before the detection, so that its interpreter,
matplotlib's import and the first text layout are done by the time the
calibration is; :func:`calib.report.build.build_report` then hands it the
arrays of each figure (:meth:`FigureProcess.submit`) and collects the PNG
bytes at the end (:meth:`FigureProcess.collect`).

The process is a fresh interpreter in its own session: a terminal's Ctrl-C
reaches only the parent, which stops it in a ``finally`` (and at exit); it
also exits when its stdin ends, so it does not outlive a parent that was
killed.  When it cannot be started, or stops answering, the report draws the
figures in its own process instead, with the same bytes.
"""

from __future__ import annotations

import atexit
import itertools
import pickle
import queue
import signal
import struct
import subprocess
import sys
import threading
import time
from typing import Any, Callable

__all__ = ["FigureProcess", "draw_all", "start_figure_process",
           "stop_figure_process"]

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


_FRAME = struct.Struct(">Q")


def _write_frame(stream, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_FRAME.pack(len(data)) + data)
    stream.flush()


def _read_frame(stream) -> Any:
    """The next pickled object of `stream`; raises EOFError at its end."""
    head = stream.read(_FRAME.size)
    if len(head) < _FRAME.size:
        raise EOFError
    size = _FRAME.unpack(head)[0]
    data = stream.read(size)
    if len(data) < size:
        raise EOFError
    return pickle.loads(data)


def serve() -> None:  # pragma: no cover - runs in the child process
    """The child's loop: warm up, then draw each ``(token, calls)`` read from stdin, writing ``(token, results)``.

    stdin is read by a thread, so that the parent never waits for a task to be taken; the answers go to what
    was stdout, and stdout itself is pointed at stderr (which the parent drops), so that nothing printed can
    break the stream.  It
    returns when stdin ends (the parent closed it, or died).
    """
    import os

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C, and stops this process
    answers = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    tasks: queue.SimpleQueue = queue.SimpleQueue()

    def read() -> None:
        try:
            while True:
                tasks.put(_read_frame(sys.stdin.buffer))
        except (EOFError, OSError, pickle.UnpicklingError):
            tasks.put(None)

    threading.Thread(target=read, name="calib-figure-tasks", daemon=True).start()
    from calib.report import plots

    try:
        plots.warm_up()
    except Exception:  # noqa: BLE001 - a failing figure is reported when it is drawn
        pass
    while (task := tasks.get()) is not None:
        token, calls = task
        try:
            _write_frame(answers, (token, _sendable(draw_all(calls))))
        except (OSError, ValueError):
            return


class FigureProcess:
    """A child process that draws figure calls, started by :meth:`start`.

    :meth:`submit` pickles the calls and returns a token without waiting for them to be drawn;
    :meth:`collect` waits for the results of the tokens given; :meth:`stop` ends the process.  Several
    reports (threads) may use one process: each collects its own tokens.  The child is a fresh
    interpreter (``python -c``, not :mod:`multiprocessing`: nothing of the caller's ``__main__`` is run
    again in it) in its own session, so a terminal's Ctrl-C reaches only the parent, which stops it.
    """

    def __init__(self) -> None:
        self._process: subprocess.Popen | None = None
        self._tokens = itertools.count()
        self._done: dict[int, dict[str, Any]] = {}
        self._cond = threading.Condition()
        self._write = threading.Lock()
        self._eof = False

    def start(self) -> bool:
        """Start the process; False if it cannot be started."""
        import os
        from pathlib import Path

        import calib

        # the child imports the caller's calib (whatever put it on sys.path); its stderr is dropped: a figure
        # that fails comes back as its exception, and a child that fails to start is one that does not answer
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(Path(calib.__file__).resolve().parents[1])]
                                            + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        try:
            process = subprocess.Popen(
                [sys.executable, "-c", "from calib.report.figproc import serve; serve()"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env,
                start_new_session=True, close_fds=True)
        except (OSError, ValueError):
            return False
        with self._cond:
            self._process, self._eof = process, False
            self._done.clear()
        threading.Thread(target=self._read, args=(process,), name="calib-figure-answers", daemon=True).start()
        return True

    def _read(self, process: subprocess.Popen) -> None:
        """The parent's reader of the child's answers (a thread: the child never waits to hand one over)."""
        try:
            while True:
                token, results = _read_frame(process.stdout)
                with self._cond:
                    self._done[token] = results
                    self._cond.notify_all()
        except (EOFError, OSError, ValueError, pickle.UnpicklingError):
            pass
        with self._cond:
            if process is self._process:
                self._eof = True
            self._cond.notify_all()
        try:
            if process.stdout is not None:  # this thread's stream: closed here, as stop() would wait for the read
                process.stdout.close()
        except OSError:
            pass

    def alive(self) -> bool:
        process = self._process
        return process is not None and process.poll() is None and not self._eof

    @property
    def pid(self) -> int | None:
        process = self._process
        return None if process is None else process.pid

    def submit(self, calls: Calls) -> int | None:
        """Queue `calls` for drawing; their token, or None (nothing queued) if they do not pickle or the
        process is gone."""
        process = self._process
        if not self.alive() or process is None or process.stdin is None:
            return None
        token = next(self._tokens)
        try:
            data = pickle.dumps((token, calls), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # noqa: BLE001 - an argument that does not pickle: the caller draws it itself
            return None
        try:
            with self._write:
                process.stdin.write(_FRAME.pack(len(data)) + data)
                process.stdin.flush()
        except (OSError, ValueError):
            self.stop()
            return None
        return token

    def collect(self, tokens: list[int], timeout_s: float = WAIT_S) -> dict[str, Any]:
        """Wait for the results of `tokens`; name -> result, without those the process did not return.

        A process that dies or does not answer within `timeout_s` is stopped; what it did not draw is
        missing from the result (the caller draws it).
        """
        out: dict[str, Any] = {}
        wanted = set(tokens)
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while (wanted - self._done.keys() and not self._eof and self._process is not None
                   and time.monotonic() < deadline):
                self._cond.wait(timeout=0.5)
                if self._process is not None and self._process.poll() is not None:
                    break
            got = [t for t in sorted(wanted) if t in self._done]
            for token in got:
                out.update(self._done.pop(token))
        if len(got) < len(wanted):
            self.stop()
        return out

    def discard(self, tokens: list[int]) -> None:
        """Forget `tokens`: the process is stopped if it still owes one of them (it would draw for no one)."""
        with self._cond:
            owed = [t for t in tokens if t not in self._done]
            for t in tokens:
                self._done.pop(t, None)
        if owed:
            self.stop()

    def stop(self) -> None:
        """End the process (at once: it holds nothing that must be saved)."""
        with self._cond:
            process, self._process = self._process, None
            self._cond.notify_all()
        if process is None:
            return
        try:
            if process.stdin is not None:
                process.stdin.close()  # the child reads to the end and exits
        except OSError:
            pass
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=5)
            except subprocess.TimeoutExpired:  # pragma: no cover - matplotlib does not catch SIGTERM
                process.kill()
                process.wait(timeout=5)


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


atexit.register(stop_figure_process)
