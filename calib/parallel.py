"""Process pool for the pipeline's per-image work, with progress and a clean Ctrl-C.

:func:`parallel_map` runs ``fn(*item)`` for every item in worker processes
(a forkserver that preloads calib's detector, so each worker starts warm),
shows a tqdm bar on stderr, and on Ctrl-C or a crash stops the workers it
started before re-raising, so no worker outlives the call.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Iterator

__all__ = ["default_jobs", "parallel_map", "stop_pool"]


def default_jobs() -> int:
    """Worker processes by default: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _worker_init() -> None:
    # Ctrl-C goes to the whole process group; the parent handles it and stops the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    numba = sys.modules.get("numba")
    if numba is None:
        os.environ["NUMBA_NUM_THREADS"] = "1"  # before numba loads: the pool is the parallelism
    else:  # loaded already by the fork server (calib.refine.preload), with the CPU count as its pool size
        # numba re-reads NUMBA_NUM_THREADS on every compilation and raises if it differs from the size of a
        # pool already launched, so it stays as loaded; one thread of the pool is used
        os.environ["NUMBA_NUM_THREADS"] = str(numba.config.NUMBA_NUM_THREADS)
        numba.set_num_threads(1)
    import cv2

    cv2.setNumThreads(1)


def _mp_context():
    # fork() of a process with threads (OpenCV, BLAS) can deadlock and warns on 3.12+
    methods = multiprocessing.get_all_start_methods()
    if "forkserver" not in methods:
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    # the server imports these once; each worker forked from it starts warm (numba and the compiled
    # kernels included: calib.refine.preload)
    ctx.set_forkserver_preload(["calib.refine.preload", "calib.pipeline", "calib.detect", "calib.refine"])
    return ctx


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold back Ctrl-C for the duration of the block and raise it on leaving.

    Python runs signal handlers in the main thread, so swapping the handler
    defers the interrupt whichever thread the operating system delivered it to.
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


def stop_pool(executor: ProcessPoolExecutor) -> None:
    """Stop a process pool at once: terminate its workers, then drop its queued work.

    The workers are terminated and joined before the pool's shutdown, which
    tears down the queues that a starting worker may still be reading.
    """
    processes = list((getattr(executor, "_processes", None) or {}).values())
    for p in processes:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in processes:
        with contextlib.suppress(Exception):
            p.join(timeout=5)
    executor.shutdown(wait=False, cancel_futures=True)


def parallel_map(fn: Callable, items: list, *, jobs: int, progress: bool, desc: str, unit: str) -> list:
    """``[fn(*item) for item in items]`` over `jobs` processes with a tqdm bar on stderr."""
    from tqdm import tqdm

    results: list = [None] * len(items)
    bar = tqdm(total=len(items), desc=desc, unit=unit, file=sys.stderr, disable=not progress, leave=False)
    try:
        if jobs <= 1 or len(items) <= 1:
            for i, item in enumerate(items):
                results[i] = fn(*item)
                bar.update()
            return results
        # Ctrl-C is held back while the workers start, so that it lands in the
        # wait below with every worker known (and so stoppable).
        executor = None
        try:
            with _sigint_deferred():  # a Ctrl-C meanwhile is raised on leaving the block
                executor = ProcessPoolExecutor(max_workers=min(jobs, len(items)), mp_context=_mp_context(),
                                               initializer=_worker_init)
                futures = {executor.submit(fn, *item): i for i, item in enumerate(items)}
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                bar.update()
        except BaseException:
            # Ctrl-C or a crash: stop the workers this pool started (before the
            # pool tears down what a starting worker may still be reading), then
            # drop the queued work
            if executor is None:
                raise
            stop_pool(executor)
            raise
        executor.shutdown()
        return results
    finally:
        bar.close()
