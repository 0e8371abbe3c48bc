"""Keep freed memory in the process's heap, so that the kernels' arrays are not page-faulted in on every call.

A refinement allocates a few MB of arrays per image and frees them: windows
and gradients of the edge stage, the (N, P) band-pixel arrays of the
junction fit.  With glibc's defaults, arrays above 128 kB (or, after the first,
above the dynamic threshold) are mmap'ed, and freed memory at the heap's top
beyond twice that is returned to the system: the next call page-faults the
same memory in again, and the kernel zeroes every page.  On the 0.7-MP speed
image that was 1735 minor page faults per ``refine_corners`` call, 16 % of
its CPU time (404 -> 340 us per corner with the settings below, none left).

:func:`keep_heap` raises glibc's mmap threshold to 32 MB (its maximum), its
trim threshold to 64 MB and its top pad to 64 MB, once per process, unless
the environment sets them (``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_``,
``MALLOC_TOP_PAD_``, ``MALLOC_MMAP_MAX_``).  It does nothing where there is
no glibc ``mallopt`` (macOS, Windows, musl).  The cost is memory: up to
64 MB that the process has freed stays mapped (and counts in its RSS once
touched).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

__all__ = ["MMAP_THRESHOLD", "TOP_PAD", "TRIM_THRESHOLD", "keep_heap"]

MMAP_THRESHOLD = 32 * 1024 * 1024
"""Allocations below this come from the heap, bytes (glibc's largest allowed value)."""

TRIM_THRESHOLD = 64 * 1024 * 1024
"""Free memory at the heap's top kept before returning it to the system, bytes."""

TOP_PAD = 64 * 1024 * 1024
"""Free memory kept at the heap's top when glibc does return some, bytes.

glibc returns all but this (128 kB by default): after a large temporary
allocation (``cv2.findChessboardCornersSB`` between two frames, say), the
whole heap top went back and the next refinement faulted its arrays in
again (1004 faults per call at 0.7 MP with the two thresholds above alone,
0 with this)."""

_M_TRIM_THRESHOLD = -1  # glibc's malloc.h
_M_TOP_PAD = -2
_M_MMAP_THRESHOLD = -3
_ENV = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "MALLOC_MMAP_MAX_")

_state: bool | None = None
"""None before the first call of :func:`keep_heap`, then its result."""


def keep_heap() -> bool:
    """Set glibc's mmap threshold, trim threshold and top pad, on the first call in a process (module docstring).

    Returns
    -------
    bool
        Whether the three were set (False without glibc's ``mallopt``,
        or when the environment sets them).
    """
    global _state
    if _state is None:
        _state = _set_thresholds()
    return _state


def _set_thresholds() -> bool:
    if any(name in os.environ for name in _ENV):
        return False
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return all(bool(mallopt(option, value)) for option, value in (
        (_M_MMAP_THRESHOLD, MMAP_THRESHOLD), (_M_TRIM_THRESHOLD, TRIM_THRESHOLD), (_M_TOP_PAD, TOP_PAD)))
