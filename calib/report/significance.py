"""When one detector is better than another: a paired per-view sign test.

Two detectors run on the same images; each view gives one number per
detector (its hold-out error, its corner-distance variance).  The views
differ far more among themselves than the detectors do, so the comparison is
paired: for each view, which detector's number is lower.  If neither were
better, each would win a view with probability 1/2, independently of the
others; the two-sided binomial (sign) test gives how often a split at least
as lopsided as the one seen would happen by chance.  The report claims a
winner only when that chance is below :data:`ALPHA`; otherwise it says that
the difference is within its own uncertainty.  The sign test needs no
assumption on the size or distribution of the differences, which matter
little next to which way they go; its price is power: with fewer than 6
views no split reaches ``p < 0.05``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["ALPHA", "paired_sign_test"]

ALPHA = 0.05
"""A winner is claimed when the two-sided sign test's p-value is below this."""


def paired_sign_test(a: ArrayLike, b: ArrayLike) -> dict[str, Any]:
    """Two-sided sign test of "a is lower than b" on paired per-view values.

    Parameters
    ----------
    a, b : (V,) array_like
        One value per view for each of two methods; pairs where either is
        NaN are left out, and ties count for neither.

    Returns
    -------
    dict
        ``n`` (pairs compared, ties excluded), ``a_lower``, ``b_lower``,
        ``ties``, ``p`` (two-sided, 1.0 when ``n`` is 0) and ``significant``
        (``p < ALPHA``).

    Examples
    --------
    >>> r = paired_sign_test([1, 1, 1, 1, 1, 1, 1, 1, 1, 2], [2, 2, 2, 2, 2, 2, 2, 2, 2, 1])
    >>> r["a_lower"], r["b_lower"], round(r["p"], 4), r["significant"]
    (9, 1, 0.0215, True)
    >>> paired_sign_test([1.0, 2.0, 1.0], [2.0, 1.0, 1.5])["significant"]    # 2 of 3: chance
    False
    """
    x = np.asarray(a, dtype=np.float64).ravel()
    y = np.asarray(b, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError(f"a and b must have the same length; got {x.size} and {y.size}")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    a_lower = int(np.count_nonzero(x < y))
    b_lower = int(np.count_nonzero(y < x))
    n = a_lower + b_lower
    k = min(a_lower, b_lower)
    p = 1.0 if n == 0 else min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n)
    return {"n": n, "a_lower": a_lower, "b_lower": b_lower, "ties": int(len(x) - n), "p": p,
            "significant": bool(p < ALPHA)}
