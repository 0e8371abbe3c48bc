"""``run.json``: everything a run found, per image, in one JSON file.

Top-level keys (see ``docs/cli.md`` for the full schema)::

    calib_version, created, command, config, image_folder, image_size,
    pattern_size, images: [ {file, status, reason, image_size, n_corners,
    corners, sigma_px, corner_status, weights, residuals_px, view_rms_px,
    rvec, tvec}, ... ], calibration: { ... } or null, timings_s

Non-finite numbers are written as ``null`` (JSON has no NaN).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from calib.io.atomic import atomic_open

__all__ = ["to_jsonable", "write_run_json", "read_run_json"]


def to_jsonable(value: Any) -> Any:
    """Convert numpy arrays and scalars, tuples and NaN (to None) into plain JSON data.

    Examples
    --------
    >>> to_jsonable({"a": np.array([1.5, np.nan]), "b": (np.int64(2),)})
    {'a': [1.5, None], 'b': [2]}
    """
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, Path):
        return str(value)
    return value


def write_run_json(path: str | Path, run: dict[str, Any]) -> Path:
    """Write the run record as indented JSON (atomically)."""
    path = Path(path)
    text = json.dumps(to_jsonable(run), indent=1, allow_nan=False)
    with atomic_open(path) as f:
        f.write(text + "\n")
    return path


def read_run_json(path: str | Path) -> dict[str, Any]:
    """Read a run record written by :func:`write_run_json`."""
    return json.loads(Path(path).read_text(encoding="utf-8"))
