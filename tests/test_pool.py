"""The process pool's workers start with numba and the compiled kernels loaded (issue 9)."""

from __future__ import annotations

import multiprocessing
import sys

import pytest

from calib.parallel import parallel_map


def _worker_state(_: int) -> tuple[bool, bool, int]:
    """What a worker holds when its task starts: numba, the kernels, numba's thread count."""
    loaded = "numba" in sys.modules, "calib.refine.junction_kernel" in sys.modules
    import numba

    return (*loaded, numba.get_num_threads())


@pytest.mark.skipif("forkserver" not in multiprocessing.get_all_start_methods(), reason="needs the forkserver")
def test_pool_workers_start_with_the_kernels_loaded():
    states = parallel_map(_worker_state, [(i,) for i in range(4)], jobs=2, progress=False, desc="", unit="")
    assert states == [(True, True, 1)] * 4


def _compile_in_worker(x: float) -> tuple[float, int]:
    """Compile a new function in a worker, as a cold numba cache does on the first corner fit."""
    import numba

    return numba.njit(lambda v: v * 2.0)(x), numba.get_num_threads()


@pytest.mark.skipif("forkserver" not in multiprocessing.get_all_start_methods(), reason="needs the forkserver")
def test_pool_workers_can_compile_after_setting_one_thread():
    # numba re-reads NUMBA_NUM_THREADS on every compilation; a worker must keep the value the fork server
    # loaded numba with, else each compile in a worker raised "Cannot set NUMBA_NUM_THREADS ..." and a run
    # with a cold cache lost every image at -j 2
    out = parallel_map(_compile_in_worker, [(float(i),) for i in range(4)], jobs=2, progress=False, desc="", unit="")
    assert out == [(0.0, 1), (2.0, 1), (4.0, 1), (6.0, 1)]
