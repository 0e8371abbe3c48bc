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


def _compile_in_worker(offset: float) -> str:
    """Compile a new numba function in a worker (what a cold kernel cache makes every worker do)."""
    from numba import njit

    @njit(cache=False)
    def shifted(x):
        return x + offset

    try:
        return f"{shifted(1.0):.1f}"
    except RuntimeError as error:  # e.g. numba's thread count changed after its threads were launched
        return str(error)


def test_pool_workers_can_compile():
    results = parallel_map(_compile_in_worker, [(1.0,), (2.0,), (3.0,)], jobs=2, progress=False, desc="", unit="")
    assert results == ["2.0", "3.0", "4.0"]
