"""The report's figure process (calib.report.figproc): the same bytes as in this process, errors and a dead
process come back as such, and nothing is left running."""

import os
import signal

import numpy as np
import pytest

from calib.report import plots
from calib.report.figproc import FigureProcess, draw_all

RNG = np.random.default_rng(7)
CORNERS = RNG.uniform(0, 1, size=(5, 54, 2)) * [639.0, 479.0]
RESIDUALS = RNG.normal(0, 0.1, size=(5, 54, 2))
STATUS = np.where(RNG.uniform(size=(5, 54)) < 0.05, "outlier", "inlier").astype(object)


@pytest.fixture
def process():
    fp = FigureProcess()
    assert fp.start()
    yield fp
    fp.stop()
    assert not fp.alive()


def _calls():
    return {"coverage": (plots.plot_coverage, (CORNERS, (9, 6), (640, 480)), {}),
            "board_error": (plots.plot_board_error, ({"a": (RESIDUALS, STATUS), "b": (2 * RESIDUALS, STATUS)},
                                                      (9, 6)), {})}


def test_the_figure_process_draws_the_same_bytes_as_this_process(process):
    future = process.submit(_calls())
    assert future is not None
    got = process.collect([future], timeout_s=120)
    want = draw_all(_calls())
    assert sorted(got) == ["board_error", "coverage"]
    for name in want:
        assert got[name][:8] == b"\x89PNG\r\n\x1a\n"
        assert got[name] == want[name], name
    # it stays up for the next report
    assert process.alive()
    future = process.submit({"coverage": _calls()["coverage"]})
    assert process.collect([future], timeout_s=120) == {"coverage": want["coverage"]}


def test_two_reports_at_once_each_get_their_own_figures(process):
    """Two threads (``calib fleet`` runs one camera per worker thread) share the process; figures of the same
    name must not cross."""
    import threading

    coverage = {k: (plots.plot_coverage, (CORNERS * s, (9, 6), (640, 480)), {}) for k, s in (("a", 1.0), ("b", 0.5))}
    want = {k: draw_all({"coverage": c})["coverage"] for k, c in coverage.items()}
    assert want["a"] != want["b"]
    got = {}

    def report(k):
        futures = [process.submit({"coverage": coverage[k]}) for _ in range(2)]
        got[k] = process.collect(futures, timeout_s=120)

    threads = [threading.Thread(target=report, args=(k,)) for k in coverage]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert got == {k: {"coverage": want[k]} for k in coverage}


def test_a_figure_that_fails_comes_back_as_its_error(process):
    bad = {"board_error": (plots.plot_board_error, ({"a": (RESIDUALS, STATUS)}, (8, 6)), {})}  # 54 corners != 48
    got = process.collect([process.submit(bad)], timeout_s=120)
    assert isinstance(got["board_error"], ValueError)
    assert "reshape" in str(got["board_error"])
    assert process.alive()


def test_calls_that_do_not_pickle_are_refused_and_nothing_is_waited_for(process):
    assert process.submit({"coverage": (lambda: b"", (), {})}) is None
    assert process.collect([], timeout_s=5) == {}
    assert process.alive()


def test_a_figure_process_that_dies_is_noticed_and_stopped(process):
    pid = process.pid
    future = process.submit({"exit": (os._exit, (3,), {})})
    assert future is not None
    assert process.collect([future], timeout_s=120) == {}
    assert not process.alive()
    assert process.submit(_calls()) is None  # nothing is queued for a process that is gone
    assert _gone(pid)


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_discard_stops_a_process_that_still_owes_figures(process):
    pid = process.pid
    future = process.submit(_calls())
    process.discard([future])
    assert not process.alive()
    assert _gone(pid)


def _sigint_ignored(pid: int) -> bool:
    """Whether `pid` ignores SIGINT (Linux: the SigIgn mask of /proc/PID/status)."""
    with open(f"/proc/{pid}/status") as f:
        mask = next(line.split()[1] for line in f if line.startswith("SigIgn:"))
    return bool(int(mask, 16) & (1 << (signal.SIGINT - 1)))


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs Linux's /proc")
def test_a_ctrl_c_to_the_figure_process_while_it_starts_and_after_is_ignored(process):
    """A terminal's Ctrl-C goes to the whole foreground process group; the parent alone handles it.  The
    worker is spawned with SIGINT blocked, so one that arrives while it still imports matplotlib is dropped
    too."""
    pid = process.pid
    assert pid is not None and pid != os.getpid()
    os.kill(pid, signal.SIGINT)  # at once: the worker is still starting
    want = draw_all(_calls())
    got = process.collect([process.submit(_calls())], timeout_s=120)
    assert got == want
    assert _sigint_ignored(pid)
    os.kill(pid, signal.SIGINT)
    assert process.collect([process.submit(_calls())], timeout_s=120) == want
    assert process.alive() and not _gone(pid)
    assert os.getsid(pid) == pid != os.getsid(0)  # out of the terminal's process group


def test_the_figure_process_ends_when_its_parent_is_killed(tmp_path):
    """A parent killed with SIGKILL runs no ``finally`` and no atexit: the worker must notice and exit."""
    import subprocess
    import sys
    import time

    script = ("import sys, time\n"
              "from calib.report.figproc import start_figure_process\n"
              "fp = start_figure_process()\n"
              "fp.collect([fp.submit({'n': (int, ('7',), {})})], timeout_s=120)\n"
              "print(fp.pid, flush=True)\n"
              "time.sleep(600)\n")
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              text=True)
    try:
        pid = int(parent.stdout.readline())
        assert not _gone(pid)
    finally:
        parent.kill()
        parent.wait()
        parent.stdout.close()
    deadline = time.monotonic() + 30
    while not _gone(pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _gone(pid)
