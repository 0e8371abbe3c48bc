"""Compiled (numba) k-th smallest value of an array, in place: Hoare's quickselect.

The value ``np.partition(a[:n], k)[k]`` is, without the copy and without a
full sort; the kernels of the edge stage take their percentiles and medians
with it.  For NaN-free values only (the callers check or cannot have NaN).
"""

from __future__ import annotations

from numba import njit

__all__ = ["kth_smallest", "kth_smallest_with_fill"]


@njit(cache=True, fastmath=False, nogil=True)
def kth_smallest(a, n, k):
    """The k-th smallest of ``a[:n]`` (0-based, ``0 <= k < n``); reorders ``a[:n]`` in place."""
    lo, hi = 0, n - 1
    while lo < hi:
        pivot = a[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return a[k]


@njit(cache=True, fastmath=False, nogil=True)
def kth_smallest_with_fill(used, n_used, n_fill, fill, k):
    """The k-th smallest (0-based) of ``used[:n_used]`` and `n_fill` copies of `fill`.

    Reorders ``used[:n_used]`` in place.  The same value as
    ``np.partition(all, k)[k]`` of the whole array: the copies of `fill`
    sit between the values below it and the others.
    """
    below = 0
    for j in range(n_used):
        if used[j] < fill:
            below += 1
    if k < below:
        return kth_smallest(used, n_used, k)
    if k < below + n_fill:
        return fill
    return kth_smallest(used, n_used, k - n_fill)
