"""``corners.vnl``: detected corners in the vnlog layout mrcal's tools read.

One row per corner, in OpenCV's corner order, one block per image::

    # filename x y weight
    left01.jpg 244.12 94.37 1.08
    left01.jpg - - -            <- a corner that was not located
    left05.jpg - - -            <- an image with no board (a single row)

``weight`` is ``median(sigma) / sigma`` (1 when the detector gives no
uncertainty), the per-observation weight mrcal uses, so
``mrcal-calibrate-cameras --corners-cache corners.vnl
--corners-cache-has-weights --image-directory DIR ...`` reads the file.
File names are the images' base names.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable

import numpy as np
from numpy.typing import NDArray

from calib.io.atomic import atomic_open

__all__ = ["write_corners_vnl", "read_corners_vnl"]


def write_corners_vnl(
    path: str | Path,
    observations: Iterable[tuple[str, NDArray | None, NDArray | None]],
) -> Path:
    """Write corners as ``filename x y weight`` rows (atomically).

    Parameters
    ----------
    path : str or Path
        Output file, normally ``corners.vnl``.
    observations : iterable of (name, corners, weights)
        `name` is the image's file name (no spaces); `corners` is (N, 2)
        (x, y) pixels with NaN rows for corners not located, or None for an
        image with no board; `weights` is (N,) or None (all 1).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        For a name with whitespace (vnlog fields are space-separated) or
        arrays of the wrong shape.
    """
    path = Path(path)
    rows = ["# filename x y weight"]
    for name, corners, weights in observations:
        if not name or any(c.isspace() for c in name):
            raise ValueError(f"image names in corners.vnl must be non-empty without whitespace; got {name!r}")
        if corners is None:
            rows.append(f"{name} - - -")
            continue
        corners = np.asarray(corners, dtype=np.float64)
        if corners.ndim != 2 or corners.shape[1] != 2:
            raise ValueError(f"corners of {name} must have shape (N, 2); got {corners.shape}")
        w = np.ones(len(corners)) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (len(corners),):
            raise ValueError(f"weights of {name} must have shape ({len(corners)},); got {w.shape}")
        for (x, y), wi in zip(corners, w):
            if math.isfinite(x) and math.isfinite(y) and math.isfinite(wi) and wi > 0:
                rows.append(f"{name} {x:.4f} {y:.4f} {wi:.4f}")
            else:
                rows.append(f"{name} - - -")
    with atomic_open(path) as f:
        f.write("\n".join(rows) + "\n")
    return path


def read_corners_vnl(path: str | Path) -> dict[str, tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]]:
    """Read a ``corners.vnl`` file written by :func:`write_corners_vnl` (or mrgingham).

    Returns
    -------
    dict
        name -> (corners (N, 2) with NaN rows for missing corners, weights
        (N,) with NaN for missing), or (None, None) for an image without a
        board.  A 3-column file (no weight) gives weights of 1.

    Raises
    ------
    ValueError
        ``path:line: ...`` for a malformed row.
    """
    path = Path(path)
    blocks: dict[str, list[tuple[float, ...]]] = {}
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) not in (3, 4):
            raise ValueError(f"{path}:{number}: expected 'filename x y [weight]'; got {line!r}")
        name, *values = fields
        try:
            parsed = [float("nan") if v == "-" else float(v) for v in values]
        except ValueError:
            raise ValueError(f"{path}:{number}: expected numbers or '-'; got {line!r}") from None
        if len(parsed) == 2:
            parsed.append(1.0 if math.isfinite(parsed[0]) else float("nan"))
        blocks.setdefault(name, []).append(tuple(parsed))
    out: dict[str, tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]] = {}
    for name, rows in blocks.items():
        arr = np.array(rows, dtype=np.float64)
        if len(arr) == 1 and not np.isfinite(arr[0, 0]):
            out[name] = (None, None)
        else:
            out[name] = (arr[:, :2].copy(), arr[:, 2].copy())
    return out
