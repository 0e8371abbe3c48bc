"""Corners in chunks over a small thread pool, for the serial compiled kernels.

The kernels of :mod:`calib.refine` are compiled serially with ``nogil=True``:
while one runs, the GIL is free, so a second Python thread can run the same
kernel on other corners.  :func:`in_chunks` splits the rows (corners, edge
pixels or profiles) of one kernel call into a few contiguous chunks, and the
calling thread and the pool's threads take them one at a time until none is
left.  A thread that the operating system holds back (the other core busy)
takes fewer chunks, and the calling thread waits for a chunk a helper holds
only as long as that chunk should take; then it computes the chunk itself
(the first result is kept; both are the same).  No thread spins.
This replaced numba's ``parallel=True`` loops, which on this 2-core machine
gained nothing with the work-queue layer (every loop went to numba's
workers while the calling thread slept, on 1 thread too) and with OpenMP on a
busy machine took 5-10x the wall time and 7x the CPU of one thread (its
threads spin at each loop's end; issue 9).

Every row is computed by the same compiled code whatever the chunk it lies
in, so the results do not depend on the thread count (:func:`thread_count`:
numba's, 1 in the workers of :func:`calib.parallel.parallel_map`, and 1 when
other processes keep the other cores busy).
"""

from __future__ import annotations

import collections
import os
import queue
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, Callable

import numpy as np

__all__ = ["gather_chunks", "in_chunks", "map_chunks", "one_thread_count", "thread_count", "wake_helpers"]

CHUNKS_PER_THREAD = 2
"""Chunks per thread: more than one, so that a thread held back takes fewer."""

_PENDING = object()
"""A chunk's result slot before its first result."""

_last_helpers = 0
"""Helper threads of the last chunked call (for :func:`thread_count` without a runnable count)."""

_RUNNABLE_FILE = "/proc/loadavg"
"""Linux's load file; its fourth field starts with the threads running or waiting for a CPU now."""

OTHERS_WINDOW = 4
"""Samples of the load (one per :func:`thread_count` call: per ``refine_corners`` call, or per chunked call
outside one) over which the fewest other runnable threads is taken."""

_others: collections.deque[int] = collections.deque(maxlen=OTHERS_WINDOW)
"""Other processes' runnable threads at the last `OTHERS_WINDOW` samples."""

_pool: list[_Helper] = []
_pool_lock = threading.Lock()
_pool_cpus: frozenset[int] = frozenset()
"""The CPUs the pool's threads may run on: the affinity of the thread that made the pool."""


_runnable_fd: int | None = None
"""`_RUNNABLE_FILE` kept open (None before the first call, -1 after a failure: then it is opened each time).

A read at offset 0 makes Linux write the file anew: 1 us, against 6 us to open, read and close it."""


def _runnable_now() -> int | None:
    """Threads of the machine running or waiting for a CPU at this moment, the caller included; None if unknown."""
    global _runnable_fd
    try:
        if _runnable_fd is None:
            _runnable_fd = os.open(_RUNNABLE_FILE, os.O_RDONLY)
        if _runnable_fd >= 0:
            data = os.pread(_runnable_fd, 128, 0)
        else:
            with open(_RUNNABLE_FILE, "rb") as f:
                data = f.read()
        return int(data.split()[3].split(b"/")[0])
    except (OSError, ValueError, IndexError, AttributeError):  # not Linux (Windows has no pread)
        # never closed here: after a failure the descriptor may no longer be ours
        _runnable_fd = -1
        return None


def thread_count() -> int:
    """Threads a kernel call may use: numba's thread count, less the cores other work keeps busy.

    numba's count is that of the calling thread (1 in the workers of
    :func:`calib.parallel.parallel_map`).  Of it, ``1 + CPUs - 1 -
    others`` threads are used (at least one), where others is the fewest
    threads of other processes that were runnable at the last
    `OTHERS_WINDOW` samples (Linux's instantaneous count,
    :func:`_runnable_now`, less this process's runnable threads,
    :func:`_own_threads_runnable`).  So with the other cores idle both are used,
    and with another process keeping a core busy one: on a machine
    oversubscribed by other processes a helper thread gained nothing and
    cost 10-40 % at 0.7 MP (a thread that sleeps waits long for a core
    there).  The fewest, not the mean: a busy process is runnable at every
    sample, while this process's own threads are runnable for a moment
    after their work, on their way back to wait (a helper of the last call,
    OpenCV's threads after a board search; on this 2-core virtual machine
    for up to about 0.2 ms after the process had slept, while their CPU
    woke from its halt).  The running mean of the samples used before had
    taken those moments for other work: after a 20-ms sleep (a frame of a
    live stream) 9 in 10 chunked calls ran on one thread.  Without that count (not Linux) the
    1-minute load average stands in for it, with the helpers of the last
    chunked call taken off (the load counts them); without either
    (Windows), numba's count is used.

    The load average alone, used before, also counts this process's main
    thread and lags by a minute: a process that had fallen back to one
    thread at a load of 1.5 or more on 2 CPUs (its own thread, OpenCV's
    threads of a board search, a short job) stayed on one thread until the
    load decayed.
    """
    import numba

    if getattr(numba.config, "NUMBA_NUM_THREADS", 2) <= 1:  # numba's count cannot exceed it: no need to ask (1 us)
        return 1
    n = int(numba.get_num_threads())
    if n <= 1:
        return n
    cpus = os.cpu_count() or 1
    running = _runnable_now()
    if running is not None:
        if running > 1:  # this process's own threads are not other work
            running -= _own_threads_runnable()
        _others.append(max(0, running - 1))
        idle: float = cpus - 1 - min(_others)
    else:
        try:
            idle = cpus - os.getloadavg()[0] + _last_helpers
        except (AttributeError, OSError):  # no load average (Windows): numba's count
            return n
    return min(n, 1 + max(0, round(idle)))


_local = threading.local()
"""Per calling thread: ``count``, the thread count inside :func:`one_thread_count` (None before its first call)."""


@contextmanager
def one_thread_count() -> Iterator[None]:
    """The chunked calls inside share one :func:`thread_count`: the first call's.

    :func:`thread_count` asks numba (through ctypes) and reads Linux's load
    file, and both let the GIL go: a helper thread waiting for the GIL, to
    get back to its queue after the last chunked call, takes it then, and
    the calling thread waits for it.  That cost 30-40 us at the start of
    every chunked call on this 2-core machine; ``refine_corners`` makes
    four or more.  Nested uses keep the outermost count.
    """
    outer = hasattr(_local, "count")
    if not outer:
        _local.count = None
    try:
        yield
    finally:
        if not outer:
            del _local.count


def _call_thread_count() -> int:
    """:func:`thread_count`, or inside :func:`one_thread_count` the count of its first chunked call."""
    if not hasattr(_local, "count"):
        return thread_count()
    if _local.count is None:
        _local.count = thread_count()
    return int(_local.count)


_TASKS_DIR = "/proc/self/task"
"""Linux's folder of this process's threads; each ``<tid>/stat`` holds the thread's state after its name."""


def _own_threads_runnable() -> int:
    """This process's threads besides the calling one that are running or waiting for a CPU now (0 if unknown).

    They are not other work: right after a board search, one of them (an
    OpenCV worker or calib's helper, winding down or waking up) was
    runnable at the first chunked call of 2 in 3 frames of a 30-fps live
    loop, which then ran on one thread.  About 30 us, and only read when
    the machine's count says another thread is runnable.
    """
    me = str(threading.get_native_id())
    n = 0
    try:
        tids = os.listdir(_TASKS_DIR)
    except OSError:
        return 0
    for tid in tids:
        if tid == me:
            continue
        try:
            with open(f"{_TASKS_DIR}/{tid}/stat", "rb") as f:
                stat = f.read()
        except OSError:  # the thread ended
            continue
        end = stat.rfind(b")")  # the name, in parentheses, may hold anything
        n += end >= 0 and stat[end + 2:end + 3] == b"R"
    return n


def _load_getcpu() -> Callable[[], int] | None:
    """glibc's or musl's ``sched_getcpu`` (the CPU the calling thread runs on now), or None where there is none.

    Called with the GIL held (``ctypes.PyDLL``): a call that lets the GIL
    go lets a helper thread waiting for it take it, and the calling thread
    then waits to get it back (see :func:`one_thread_count`).
    """
    if not hasattr(os, "sched_setaffinity"):
        return None
    try:
        import ctypes

        getcpu = ctypes.PyDLL(None).sched_getcpu  # keeps the GIL (50 ns): a helper waiting for it would take it
    except (OSError, AttributeError):
        return None
    getcpu.restype = ctypes.c_int
    getcpu.argtypes = []
    return getcpu


_getcpu = _load_getcpu()


def _current_cpu() -> int | None:
    """The CPU the calling thread runs on now, or None where that is unknown."""
    if _getcpu is None:
        return None
    cpu = _getcpu()
    return cpu if cpu >= 0 else None


def _leave_cpu(caller_cpu: int | None) -> None:
    """Move the calling helper thread off `caller_cpu`, the calling thread's CPU, when it was woken there.

    Linux may wake a helper on the CPU of the thread that handed it the
    work while the other CPU idles, and the two then share one CPU: on this
    2-core virtual machine, after the process had slept for 20 ms (a frame
    of a live stream) or after a board search, 4-20 % of the chunked calls,
    each taking 1.5-2x its time on two CPUs.  Such a helper narrows its own
    CPU affinity to the pool's other CPUs, which moves it at once; a helper
    woken elsewhere does nothing (1 us).
    """
    if caller_cpu is None or _current_cpu() != caller_cpu:
        return
    others = _pool_cpus - {caller_cpu}
    if others:
        try:
            os.sched_setaffinity(0, others)
        except OSError:  # not allowed: leave it to the scheduler
            pass


class _Helper(threading.Thread):
    """A daemon thread that runs the calls handed to it, one after another (:meth:`submit`).

    Between calls it waits in its queue without the GIL.  A call that
    raises is dropped here: :func:`map_chunks` then computes that chunk on
    the calling thread, where the error is raised.  This replaced a
    ``ThreadPoolExecutor``, whose worker, after each call, needs the GIL for
    its own bookkeeping (the future's result and waiters, its idle count, an
    empty-queue exception) before it waits again, while the calling thread
    goes on: ``refine_corners`` took 4.42-4.53 ms at 0.7 MP on two threads
    with these helpers against 4.41-5.00 with the executor (four
    alternating runs).
    """

    def __init__(self, index: int) -> None:
        super().__init__(name=f"calib-kernel_{index}", daemon=True)
        self._calls: queue.SimpleQueue[Callable[[], Any]] = queue.SimpleQueue()

    def submit(self, call: Callable[[], Any]) -> None:
        """Run ``call()`` in this thread."""
        self._calls.put(call)

    def run(self) -> None:
        while True:
            call = self._calls.get()
            try:
                call()
            except BaseException:  # noqa: BLE001 - the calling thread computes the chunk again and raises
                pass
            del call


def _helpers(size: int) -> list[_Helper]:
    """The process's first `size` helper threads, started on first use (none before a fork)."""
    global _pool_cpus
    with _pool_lock:
        if len(_pool) < size and hasattr(os, "sched_getaffinity"):
            _pool_cpus = frozenset(os.sched_getaffinity(0))
        while len(_pool) < size:
            helper = _Helper(len(_pool))
            helper.start()
            _pool.append(helper)
        return _pool[:size]


def _forget_helpers() -> None:
    """In a forked child: the parent's helper threads do not run there."""
    global _pool_lock
    _pool.clear()
    _pool_lock = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_helpers)


def map_chunks(call: Callable[[int, int], Any], n: int, *, min_rows: int) -> list:
    """``[call(lo, hi) for each chunk]``: rows ``0:n`` in contiguous chunks, computed in threads.

    Parameters
    ----------
    call : callable
        ``call(lo, hi)`` runs a kernel on rows ``lo:hi``.
    n : int
        Number of rows.
    min_rows : int
        Fewest rows in a chunk: below ``2 min_rows`` rows there is one chunk,
        run on the calling thread (a hand-off costs some 20-50 us).

    Returns
    -------
    list
        The chunks' results, in row order (one item: ``[call(0, n)]``).
    """
    global _last_helpers
    if n < 2 * min_rows:
        return [call(0, n)]
    threads = _call_thread_count()
    _last_helpers = threads - 1
    n_chunks = min(threads * CHUNKS_PER_THREAD, n // max(min_rows, 1))
    if threads <= 1 or n_chunks <= 1:
        return [call(0, n)]
    step = n / n_chunks  # np.linspace(0, n, n_chunks + 1).round()'s bounds, without its 10 us
    bounds = [round(i * step) for i in range(n_chunks)] + [n]
    results: list[Any] = [_PENDING] * n_chunks
    started = [0.0] * n_chunks  # perf_counter when a chunk was taken
    done = [threading.Lock() for _ in range(n_chunks)]  # held until the chunk's first result
    for d in done:
        d.acquire()
    own: list[float] = []  # the calling thread's chunk times, s
    taken = [0]  # chunks handed out so far
    lock = threading.Lock()

    def run(i: int) -> None:
        out = call(bounds[i], bounds[i + 1])
        with lock:
            if results[i] is _PENDING:  # the first of two identical results is kept
                results[i] = out
                done[i].release()

    def take() -> int | None:
        with lock:
            if taken[0] == n_chunks:
                return None
            taken[0] += 1
            started[taken[0] - 1] = time.perf_counter()
            return taken[0] - 1

    def help_out(caller_cpu: int | None) -> None:
        _leave_cpu(caller_cpu)
        while (i := take()) is not None:
            run(i)

    caller_cpu = _current_cpu()
    for helper in _helpers(threads - 1):
        helper.submit(lambda: help_out(caller_cpu))
    while (i := take()) is not None:
        t0 = time.perf_counter()
        run(i)
        own.append(time.perf_counter() - t0)
    # none left to take.  A chunk a helper still holds is waited for as long as it should take (1.5x the
    # calling thread's mean chunk time from its start), then computed here too: a helper that a busy core
    # holds back costs at most that wait, and the call never takes much longer than on one thread.
    expected = 1.5 * (sum(own) / len(own) if own else 0.0)
    for i in range(n_chunks):
        wait = max(0.0, started[i] + expected - time.perf_counter())
        if results[i] is _PENDING and not done[i].acquire(timeout=wait):
            run(i)
    return results


def in_chunks(call: Callable[[int, int], Any], n: int, *, min_rows: int) -> Any:
    """``call(0, n)``, computed as ``call(lo, hi)`` over chunks of rows in threads (:func:`map_chunks`).

    `call` returns an ndarray or a tuple of ndarrays whose first axis is
    the rows ``lo:hi``; the chunks' results are concatenated along it.
    """
    return gather_chunks(map_chunks(call, n, min_rows=min_rows))


def gather_chunks(results: list) -> Any:
    """:func:`map_chunks`' results as one: each ndarray (or each item of tuples of them) concatenated along its first axis.

    A single chunk's result is returned as it is, without a copy.
    """
    if len(results) == 1:
        return results[0]
    if isinstance(results[0], tuple):
        return tuple(np.concatenate(parts) for parts in zip(*results))
    return np.concatenate(results)


def wake_helpers() -> None:
    """Hand each helper thread that exists a no-op, so that its CPU is awake for the chunked calls that follow.

    Call it before other work that precedes a refinement, such as a board
    search.  A process that was idle, as a live loop is between frames,
    finds its helper's CPU halted, and waking it took up to 1-2 ms on this
    2-core virtual machine: the first chunked calls of the refinement then
    ran on the calling thread alone.  Woken during the board search, the
    helper is there: a 0.7 MP frame every 33 ms took 6.8 ms in
    ``calib.findChessboardCorners`` against 7.8 without (median of 160
    frames each, alternating).  About 1 us
    and nothing that lets the GIL go (no :func:`thread_count`: the first
    chunked call decides how many threads work; a helper woken for nothing
    runs a no-op).  Nothing before the first chunked call made the helpers.
    """
    for helper in tuple(_pool):
        helper.submit(_no_op)


def _no_op() -> None:
    """The work of :func:`wake_helpers`."""
