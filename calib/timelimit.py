"""Run a function with a wall-clock time limit, in a forked child process.

OpenCV's board search cannot be interrupted from Python, and on some images
it runs for minutes (opencv#23558).  :func:`call_with_time_limit` runs the
call in a child process (``fork``, so the image is shared, not copied) and
stops the child when the limit passes.  The pipeline uses it for the board
search of each image (:func:`calib.detect.find_coarse_corners`).
"""

from __future__ import annotations

import multiprocessing
import pickle
from collections.abc import Callable
from typing import Any

__all__ = ["IMAGE_TIME_LIMIT_S", "TimeLimitExceeded", "call_with_time_limit"]

IMAGE_TIME_LIMIT_S = 30.0
"""Wall-clock limit of OpenCV's board search on one image in the pipeline,
seconds (the only unbounded step: the refinement's time grows with the number
of corners only).  Three times the target for a 24-MP image (10 s), which
the search on a downscaled copy meets (:data:`calib.detect.COARSE_MAX_SIDE`);
an image that still takes longer is recorded as an error and the run goes on."""


class TimeLimitExceeded(Exception):
    """The call did not finish within its time limit."""


def _child(conn, fn, args, kwargs) -> None:
    try:
        result = ("ok", fn(*args, **kwargs))
    except BaseException as exc:  # noqa: BLE001 - passed back to the parent, which re-raises it
        result = ("error", exc)
    try:
        conn.send_bytes(pickle.dumps(result))
    except Exception as exc:  # noqa: BLE001 - an unpicklable result or exception
        conn.send_bytes(pickle.dumps(("error", RuntimeError(f"{type(exc).__name__}: {exc}"))))
    finally:
        conn.close()


def call_with_time_limit(fn: Callable, *args: Any, seconds: float, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)``, stopped after `seconds` of wall-clock time.

    Parameters
    ----------
    fn : callable
        Must be picklable-result; runs in a forked child process.
    seconds : float, keyword-only
        Time limit; ``inf`` or None-like values are not accepted (call `fn`
        directly then).

    Returns
    -------
    The return value of `fn`.

    Raises
    ------
    TimeLimitExceeded
        When the limit passes (the child is terminated, then killed).
    Exception
        Whatever `fn` raised, re-raised in the caller.

    Notes
    -----
    Falls back to calling `fn` directly where ``fork`` is not available.
    """
    if "fork" not in multiprocessing.get_all_start_methods():
        return fn(*args, **kwargs)
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(child, fn, args, kwargs), daemon=True)
    proc.start()
    child.close()
    try:
        if not parent.poll(seconds):
            raise TimeLimitExceeded(f"took longer than {seconds:g} s")
        status, value = pickle.loads(parent.recv_bytes())
    except EOFError:
        raise RuntimeError(f"the worker process died (exit code {proc.exitcode})") from None
    finally:
        parent.close()
        if proc.is_alive():
            proc.terminate()
            proc.join(2.0)
            if proc.is_alive():
                proc.kill()
        proc.join()
    if status == "error":
        raise value
    return value
