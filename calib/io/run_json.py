"""``run.json``: everything a run found, per image, in one JSON file.

Top-level keys (see ``docs/cli.md`` for the full schema)::

    calib_version, created, command, config, image_folder, image_size,
    pattern_size, images: [ {file, status, reason, image_size, n_corners,
    corners, sigma_px, corner_status, coarse_corners, weights, residuals_px,
    view_rms_px, rvec, tvec}, ... ], calibration: { ... } or null, timings_s

Non-finite numbers are written as ``null`` (JSON has no NaN).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from calib.io.atomic import atomic_open
from calib.observations import STATUS_REJECTED, STATUS_USED, ImageRecord

if TYPE_CHECKING:
    from calib.calibrate import CalibrationResult
    from calib.config import Config

__all__ = ["calibration_record", "image_record", "run_record", "to_jsonable", "write_run_json", "read_run_json"]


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
        if value.dtype.kind == "f":  # a whole array at once (corners, residuals): NaN and inf -> None
            finite = np.isfinite(value)
            if finite.all():
                return value.tolist()
            plain = value.astype(object)  # Python floats
            plain[~finite] = None
            return plain.tolist()
        if value.dtype.kind in "iub":
            return value.tolist()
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


# --------------------------------------------------------------------------- the schema


def image_record(rec: ImageRecord, calibration_rows: Mapping[str, Any] | None = None, *,
                 n_points: int | None = None) -> dict[str, Any]:
    """One entry of run.json's ``images`` list: what happened to one image.

    `calibration_rows` (``used``, ``rejection_reason``, ``view_rms_px``,
    ``calibration_status``, ``residuals_px``, ``rvec``, ``tvec``,
    ``pose_std``) are added for an image that took part in the calibration.
    With the board's `n_points`, a partial view (a ChArUco board seen in
    part) is written by id like a full one: ``corners``, ``sigma_px`` and
    ``detector_status`` have a row per board point (null and ``not seen``
    where not seen), and ``ids`` lists the ids seen.
    """
    o = rec.observation
    partial = (o is not None and n_points is not None
               and not (len(o.ids) == n_points and (o.ids == np.arange(n_points)).all()))
    if partial and o is not None and n_points is not None:
        d = _image_fields(rec, o.dense_points(n_points), o.dense_sigma(n_points),
                          [str(s) for s in o.dense_status(n_points)], _dense_reason(o, n_points))
        d["ids"] = o.ids
    else:
        d = _image_fields(rec, rec.corners, rec.sigma_px,
                          None if rec.corner_status is None else [str(s) for s in rec.corner_status],
                          None if o is None else [str(s) for s in o.reason])
    if rec.coarse is not None:
        d["coarse_corners"] = rec.coarse  # the board finder's corners, for another refiner (the report's baseline)
    if calibration_rows is not None:
        d.update(calibration_rows)
    return d


def _dense_reason(o, n_points: int) -> list[str]:
    out = [""] * n_points
    for i, r in zip(o.ids, o.reason):
        out[int(i)] = str(r)
    return out


def _image_fields(rec: ImageRecord, corners, sigma, status, reason) -> dict[str, Any]:
    return {
        "file": rec.name,
        "status": rec.status,
        "reason": rec.reason,
        "image_size": rec.image_size,
        "method": rec.method,
        "seconds": round(rec.seconds, 4),
        "n_corners": None if corners is None else int(np.isfinite(corners).all(axis=1).sum()),
        "corners": corners,
        "sigma_px": sigma,
        "detector_status": status,
        "detector_reason": reason,
    }


def calibration_record(c: CalibrationResult) -> dict[str, Any]:
    """run.json's ``calibration`` block; it carries every key of :meth:`calib.calibrate.Lens.to_dict`.

    With a fitted board (``calibration.board_geometry: columns_rows``) it
    also has ``board_offsets``: ``columns_x`` and ``rows_y`` (board unit,
    each column's x and each row's y less the nominal), ``rounds`` and
    ``last_step``; the nominal board's record has no such key.
    """
    out = _calibration_fields(c)
    if c.board_offsets is not None:
        out["board_offsets"] = dict(c.board_offsets)
    return out


def _calibration_fields(c: CalibrationResult) -> dict[str, Any]:
    return {
        "backend": c.backend,
        "model": c.model,
        "lensmodel": c.lensmodel,
        "image_size": c.image_size,
        "camera_matrix": c.K,
        "distortion_coefficients": c.dist,
        "param_names": list(c.param_names),
        "intrinsics": c.intrinsics,
        "param_std": c.param_std,
        "flags": c.flags,
        "rms_px": c.rms_px,
        "n_views_used": c.n_views_used,
        "n_views_rejected": int(len(c.view_used) - c.n_views_used),
        "n_outlier_corners": int(np.count_nonzero(c.corner_status == "outlier")),
        "projection_uncertainty_px": c.projection_uncertainty_px,
        "projection_uncertainty_grid": c.projection_uncertainty_grid,
        "valid_region": _valid_region_record(c),
        "board_warp": c.board_warp,
        "iterations": c.iterations,
    }


def _valid_region_record(c: CalibrationResult) -> dict[str, Any] | None:
    """``level_px``, ``fraction`` of the image area within it, and ``polygon_px`` (M, 2), or None."""
    from calib.calibrate.valid_region import VALID_REGION_LEVEL_PX, region_fraction, valid_region

    grid = c.projection_uncertainty_grid
    if grid is None or not np.isfinite(grid["sigma_px"]).any():
        return None
    poly = valid_region(grid["x_px"], grid["y_px"], grid["sigma_px"], level_px=VALID_REGION_LEVEL_PX)
    return {"level_px": VALID_REGION_LEVEL_PX,
            "fraction": region_fraction(grid["x_px"], grid["y_px"], grid["sigma_px"], level_px=VALID_REGION_LEVEL_PX),
            "polygon_px": np.zeros((0, 2)) if poly is None else poly}


def run_record(
    config: Config,
    image_dir: Path,
    records: Sequence[ImageRecord],
    image_size: tuple[int, int] | None,
    calibration: CalibrationResult | None,
    weights_by_name: Mapping[str, Any],
    timings: Mapping[str, float],
    command: str,
) -> dict[str, Any]:
    """The whole run.json document of a run (see the module docstring for its keys).

    Parameters
    ----------
    config : Config
    image_dir : Path
    records : sequence of ImageRecord
        Every image of the run, in order; those with status used/rejected
        are, in order, the views of `calibration`.
    image_size : (int, int) or None
    calibration : CalibrationResult or None
        None for a detection-only run.
    weights_by_name : mapping
        Image name -> (N,) corner weights (see :func:`calib.calibrate.corner_weights`).
    timings : mapping
        Stage -> wall seconds.
    command : str
        ``run``, ``detect`` or ``compare``.
    """
    from calib import __version__

    calib_rows: dict[str, dict] = {}
    if calibration is not None:
        names = [r.name for r in records if r.status in (STATUS_USED, STATUS_REJECTED)]
        for i, name in enumerate(names):
            calib_rows[name] = {
                "used": bool(calibration.view_used[i]),
                "rejection_reason": calibration.view_reasons[i],
                "view_rms_px": calibration.view_rms_px[i],
                "calibration_status": [str(s) for s in calibration.corner_status[i]],
                "residuals_px": calibration.residuals_px[i],
                "rvec": calibration.rvecs[i],
                "tvec": calibration.tvecs[i],
                "pose_std": calibration.pose_std[i],
            }
    images = []
    n_points = config.board.pattern[0] * config.board.pattern[1]
    for rec in records:
        d = image_record(rec, calib_rows.get(rec.name), n_points=n_points)
        d["weights"] = weights_by_name.get(rec.name)
        images.append(d)
    return {
        "calib_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": command,
        "image_folder": str(Path(image_dir).resolve()),
        "image_size": image_size,
        "pattern_size": config.board.pattern,
        "square_size": config.board.square_size,
        "unit": config.board.unit,
        "config": config.to_dict(),
        "images": images,
        "calibration": None if calibration is None else calibration_record(calibration),
        "timings_s": dict(timings),
    }
