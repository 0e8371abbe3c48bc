"""numba and the compiled kernels, loaded once in the process pool's fork server.

:mod:`calib.parallel` names this module in the forkserver's preload list, so
that the server imports numba and the kernel modules once and every worker
forked from it starts with them in memory.  Without it each worker imported
numba and loaded its typing and lowering registries itself on its first
corner fit: about 0.5 s CPU per worker (issue 9).  Each worker then sets
numba's thread count to 1 (:func:`calib.parallel._worker_init`: the pool is
the parallelism).

Nothing here runs a kernel: a parallel kernel would start numba's thread
pool, and the server must not hold threads when it forks.  A tiny serial
function, compiled once per machine and cached, stands in for the first
call, which is what loads numba's registries.
"""

from __future__ import annotations

from numba import njit

import calib._downscale_kernel  # noqa: F401 - loaded for the workers
import calib._gray_kernel  # noqa: F401
import calib.refine.arctan_kernel  # noqa: F401
import calib.refine.edge_chunk_kernel  # noqa: F401
import calib.refine.edge_corner_kernel  # noqa: F401
import calib.refine.edge_kernel  # noqa: F401
import calib.refine.grid_kernel  # noqa: F401
import calib.refine.junction_kernel  # noqa: F401
import calib.refine.junction_pass_kernel  # noqa: F401
import calib.refine.junction_select_kernel  # noqa: F401
import calib.refine.lines_kernel  # noqa: F401

__all__: list[str] = []


@njit(cache=True)
def _first_call(x: float) -> float:
    """A serial function whose first call loads numba's registries (its result is not used)."""
    return x + 1.0


_first_call(1.0)
