"""Corners in chunks over threads (calib.refine.chunks): same results whatever the thread count."""

from __future__ import annotations

import collections
import os
import threading

import cv2
import numpy as np
import pytest

import calib
from calib.refine import chunks
from calib.synth import make_scenario


@pytest.fixture(autouse=True)
def _no_helper_state_leaks(monkeypatch):
    """Calls here with a patched thread count set the module's last helper count: restored after each test."""
    monkeypatch.setattr(chunks, "_last_helpers", 0)
    monkeypatch.setattr(chunks, "_others", collections.deque(maxlen=chunks.OTHERS_WINDOW))


def _rows(lo: int, hi: int) -> tuple:
    i = np.arange(lo, hi)
    return np.sqrt(i + 0.5), np.stack([i, i * i], axis=1)


@pytest.mark.parametrize("threads", [1, 2, 3])
@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 50])
def test_in_chunks_equals_one_call(monkeypatch, threads, n):
    monkeypatch.setattr(chunks, "thread_count", lambda: threads)
    got = chunks.in_chunks(_rows, n, min_rows=4)
    want = _rows(0, n)
    for g, w in zip(got, want):
        assert g.shape == w.shape
        assert np.array_equal(g, w)


def test_chunk_bounds_cover_rows_once(monkeypatch):
    monkeypatch.setattr(chunks, "thread_count", lambda: 2)
    seen: list[tuple[int, int]] = []
    chunks.map_chunks(lambda lo, hi: seen.append((lo, hi)), 50, min_rows=4)
    assert sorted(seen) == [(0, 12), (12, 25), (25, 38), (38, 50)]


def test_caller_computes_a_chunk_a_stalled_helper_holds(monkeypatch):
    """A helper that never finishes its chunk (a busy core): the caller computes it and returns."""
    monkeypatch.setattr(chunks, "thread_count", lambda: 2)
    main = threading.get_ident()
    release = threading.Event()
    by_caller: list[int] = []

    def call(lo: int, hi: int) -> np.ndarray:
        if threading.get_ident() == main:
            by_caller.append(lo)
        else:
            release.wait(30.0)  # held back until the call below has returned
        return np.arange(lo, hi)

    try:
        got = chunks.in_chunks(call, 40, min_rows=10)
    finally:
        release.set()
    assert np.array_equal(got, np.arange(40))
    assert sorted(by_caller) == [0, 10, 20, 30]  # the helper's chunk too


def test_refine_corners_same_on_one_and_two_threads(monkeypatch):
    """Bit-identical corners, sigmas and junction parameters, chunked or not (band-pixel padding included)."""
    scene = make_scenario("barrel")
    found, coarse = cv2.findChessboardCorners(scene.image, (9, 6))
    assert found
    results = {}
    for threads in (1, 2, 3):
        monkeypatch.setattr(chunks, "thread_count", lambda t=threads: t)
        results[threads] = calib.refine_corners(scene.image, coarse, pattern_size=(9, 6))
    ref = results[1]
    assert (ref.status == "ok").sum() == 54
    for t in (2, 3):
        assert np.array_equal(results[t].corners, ref.corners)
        assert np.array_equal(results[t].sigma_px, ref.sigma_px)
        assert np.array_equal(results[t].junction.params, ref.junction.params)


@pytest.mark.parametrize(("load", "helpers_before", "want"), [
    (0.3, 0, 2), (1.0, 0, 2), (1.4, 0, 2), (1.6, 0, 1), (2.2, 0, 1),  # alone; another process busy
    (1.9, 1, 2), (2.4, 1, 2), (2.6, 1, 1), (3.5, 1, 1),  # our helper is in the load: not other work
])
def test_thread_count_from_the_load_average_without_a_runnable_count(monkeypatch, load, helpers_before, want):
    import numba

    monkeypatch.setattr(numba, "get_num_threads", lambda: 2)
    monkeypatch.setattr(chunks.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(chunks, "_runnable_now", lambda: None)
    monkeypatch.setattr(chunks.os, "getloadavg", lambda: (load, load, load))
    monkeypatch.setattr(chunks, "_last_helpers", helpers_before)
    assert chunks.thread_count() == want


def test_thread_count_is_numbas_in_a_pool_worker(monkeypatch):
    import numba

    monkeypatch.setattr(numba, "get_num_threads", lambda: 1)
    monkeypatch.setattr(chunks.os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert chunks.thread_count() == 1


@pytest.mark.parametrize(("runnable", "want"), [
    ([1] * 5, 2),  # only this thread runs: the other core is free
    ([3] * 5, 1),  # two other threads run on 2 CPUs
    ([2] * 5, 1),  # one other busy thread takes the other core
    ([12] * 5, 1),  # an oversubscribed machine
    ([1, 1, 1, 1, 2], 2),  # one other thread for a moment among idle ones
    ([1, 2, 2, 2], 2),  # a helper on its way back to wait at three calls in a row: the fourth call's idle moment
    ([1, 2, 2, 2, 2], 1),  # another thread runnable at the last 4 calls: a busy core
    ([2, 2, 2, 2, 2, 1, 2, 2, 2, 2], 1),  # an old idle moment is forgotten after 4 calls
    ([3, 3, 3, 3, 1], 2),  # a core free at one of the last 4 calls
    ([3, 1, 1, 1, 1, 1, 1, 1], 2),
])
def test_thread_count_from_the_threads_runnable_now(monkeypatch, runnable, want):
    import numba

    monkeypatch.setattr(numba, "get_num_threads", lambda: 2)
    monkeypatch.setattr(chunks.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(chunks.os, "getloadavg", lambda: (9.0, 9.0, 9.0))  # not used: a load of 9 gives 1 thread
    samples = iter(runnable)
    monkeypatch.setattr(chunks, "_runnable_now", lambda: next(samples))
    counts = [chunks.thread_count() for _ in runnable]
    assert counts[-1] == want


def test_runnable_now_counts_this_thread():
    running = chunks._runnable_now()
    if running is None:
        pytest.skip("no /proc/loadavg (not Linux)")
    assert running >= 1


@pytest.mark.parametrize(("caller_cpu", "helper_cpu", "pool_cpus", "want"), [
    (0, 0, {0, 1}, {1}),  # woken on the caller's CPU: moved to the other one
    (1, 1, {0, 1, 2}, {0, 2}),
    (0, 1, {0, 1}, None),  # woken elsewhere: left alone
    (0, 0, {0}, None),  # no other CPU to go to
    (None, 0, {0, 1}, None),  # the caller's CPU unknown (not Linux)
])
def test_helper_leaves_the_callers_cpu(monkeypatch, caller_cpu, helper_cpu, pool_cpus, want):
    moved = []
    monkeypatch.setattr(chunks, "_current_cpu", lambda: helper_cpu)
    monkeypatch.setattr(chunks, "_pool_cpus", frozenset(pool_cpus))
    monkeypatch.setattr(chunks.os, "sched_setaffinity", lambda pid, cpus: moved.append((pid, set(cpus))), raising=False)
    chunks._leave_cpu(caller_cpu)
    assert moved == ([] if want is None else [(0, want)])


def test_current_cpu_is_one_this_thread_may_run_on():
    cpu = chunks._current_cpu()
    if cpu is None:
        pytest.skip("no sched_getcpu (not Linux)")
    assert cpu in os.sched_getaffinity(0)


def test_wake_helpers_hands_each_existing_helper_one_no_op(monkeypatch):
    submitted = []

    class Helper:
        def submit(self, fn):
            submitted.append(fn)

    monkeypatch.setattr(chunks, "_pool", [])
    chunks.wake_helpers()
    assert submitted == []  # none made yet: nothing to wake
    monkeypatch.setattr(chunks, "_pool", [Helper(), Helper()])
    chunks.wake_helpers()
    assert submitted == [chunks._no_op] * 2


def test_one_thread_count_asks_once_for_all_calls_inside(monkeypatch):
    asked = []
    monkeypatch.setattr(chunks, "thread_count", lambda: asked.append(1) or 2)
    with chunks.one_thread_count():
        for _ in range(3):
            assert chunks.in_chunks(_rows, 50, min_rows=4)[0].tolist() == _rows(0, 50)[0].tolist()
        with chunks.one_thread_count():  # nested: the outer count
            chunks.in_chunks(_rows, 50, min_rows=4)
    assert len(asked) == 1
    chunks.in_chunks(_rows, 50, min_rows=4)
    chunks.in_chunks(_rows, 50, min_rows=4)
    assert len(asked) == 3  # outside: every call asks


def test_one_thread_count_is_per_calling_thread(monkeypatch):
    counts = iter([2, 1])
    monkeypatch.setattr(chunks, "thread_count", lambda: next(counts))
    seen = {}

    def in_thread():
        with chunks.one_thread_count():
            seen["other"] = chunks._call_thread_count()

    with chunks.one_thread_count():
        seen["main"] = chunks._call_thread_count()
        t = threading.Thread(target=in_thread)
        t.start()
        t.join()
        assert chunks._call_thread_count() == seen["main"]
    assert seen == {"main": 2, "other": 1}


def test_a_helper_survives_a_call_that_raises():
    helper = chunks._Helper(99)
    helper.start()
    ran = threading.Event()

    def fails():
        raise ValueError("boom")

    helper.submit(fails)
    helper.submit(ran.set)
    assert ran.wait(5.0)


def test_a_chunk_whose_call_raises_in_the_helper_is_computed_by_the_caller(monkeypatch):
    monkeypatch.setattr(chunks, "thread_count", lambda: 2)
    main = threading.get_ident()
    in_helper = []

    def call(lo, hi):
        if threading.get_ident() != main:
            in_helper.append(lo)
            raise ValueError("helper fails")
        return _rows(lo, hi)

    got = chunks.in_chunks(call, 50, min_rows=4)
    want = _rows(0, 50)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_a_forked_child_starts_its_own_helpers(monkeypatch):
    monkeypatch.setattr(chunks, "_pool", [object()])
    chunks._forget_helpers()
    assert chunks._pool == []


def test_own_threads_runnable_counts_the_others_in_state_r(monkeypatch, tmp_path):
    me = threading.get_native_id()
    stats = {me: f"{me} (python) R 1 2", 11: "11 (calib-kernel_0) R 1", 12: "12 (a) b) S 1", 13: "13 (x) R) D 1",
             14: "14 (cv2 (pool)) R 0"}
    for tid, text in stats.items():
        (tmp_path / str(tid)).mkdir()
        (tmp_path / str(tid) / "stat").write_text(text)
    (tmp_path / "15").mkdir()  # a thread that ended between the listing and the read: no stat
    monkeypatch.setattr(chunks, "_TASKS_DIR", str(tmp_path))
    assert chunks._own_threads_runnable() == 2  # 11 and 14; not the caller, 12 (S), 13 (D: the state after the last ")")


def test_thread_count_leaves_out_this_process_runnable_threads(monkeypatch):
    import numba

    monkeypatch.setattr(numba, "get_num_threads", lambda: 2)
    monkeypatch.setattr(chunks.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(chunks, "_runnable_now", lambda: 2)  # the caller and one more
    monkeypatch.setattr(chunks, "_own_threads_runnable", lambda: 1)  # ... which is ours
    assert [chunks.thread_count() for _ in range(5)] == [2] * 5
    monkeypatch.setattr(chunks, "_own_threads_runnable", lambda: 0)  # another process's
    assert [chunks.thread_count() for _ in range(5)][-1] == 1
