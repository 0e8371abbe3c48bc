"""``camera.yaml``: OpenCV FileStorage YAML with the keys of OpenCV's calibration sample.

The file holds the keys that ``samples/cpp/calibration.cpp`` writes, so code
that reads that sample's output reads this one, and ``cv2.FileStorage``
reads it back::

    calibration_time, nframes, image_width, image_height, board_width,
    board_height, square_size, flags, camera_matrix, distortion_coefficients,
    avg_reprojection_error, per_view_reprojection_errors, extrinsic_parameters

plus calib's additions: ``square_size_unit``, ``camera_model`` (pinhole or
fisheye), ``backend``, ``std_dev_intrinsics`` (1-sigma of fx, fy, cx, cy and
each distortion coefficient, in that order), ``std_dev_extrinsics`` (1-sigma
of each view's rvec, tvec), ``projection_uncertainty`` (worst-direction
1-sigma in pixels at the image centre, top-left, top-right, bottom-left and
bottom-right).  The used views' file names are listed in a comment above
``extrinsic_parameters``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from calib.calibrate.result import UNCERTAINTY_POINTS, CalibrationResult
from calib.io.atomic import atomic_path

__all__ = ["write_opencv_yaml", "read_opencv_yaml"]


def write_opencv_yaml(
    path: str | Path,
    result: CalibrationResult,
    *,
    pattern_size: tuple[int, int],
    square_size: float,
    unit: str = "mm",
    view_names: list[str] | None = None,
    calibration_time: str | None = None,
) -> Path:
    """Write a calibration as OpenCV FileStorage YAML (atomically).

    Parameters
    ----------
    path : str or Path
        Output file, normally ``camera.yaml``.
    result : CalibrationResult
        Must have an OpenCV camera matrix (not a splined model).
    pattern_size : (int, int)
        Inner corners per row, per column (``board_width``, ``board_height``).
    square_size : float
        Side of a square, in `unit`; ``extrinsic_parameters`` translations are
        in the same unit.
    unit : str
        Unit of `square_size`.
    view_names : list of str, optional
        File names of the used views, listed in a comment in the order of
        ``extrinsic_parameters``.
    calibration_time : str, optional
        Defaults to now, formatted as the sample does (``%c``).

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    ValueError
        For a result without a camera matrix (splined models).
    """
    if result.K is None or result.dist is None:
        raise ValueError(f"result must have an OpenCV camera matrix; model {result.model!r} has none")
    path = Path(path)
    used = np.flatnonzero(result.view_used)
    extrinsics = np.concatenate([result.rvecs[used], result.tvecs[used]], axis=1)
    with atomic_path(path) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
        try:
            fs.write("calibration_time", calibration_time or time.strftime("%c"))
            fs.write("nframes", int(len(used)))
            fs.write("image_width", int(result.image_size[0]))
            fs.write("image_height", int(result.image_size[1]))
            fs.write("board_width", int(pattern_size[0]))
            fs.write("board_height", int(pattern_size[1]))
            fs.write("square_size", float(square_size))
            fs.write("square_size_unit", unit)
            fs.write("camera_model", result.model)
            fs.write("backend", result.backend if result.lensmodel is None else f"{result.backend} ({result.lensmodel})")
            fs.write("flags", int(result.flags))
            fs.write("camera_matrix", np.asarray(result.K, dtype=np.float64))
            fs.write("distortion_coefficients", np.asarray(result.dist, dtype=np.float64).reshape(-1, 1))
            fs.write("avg_reprojection_error", float(result.rms_px))
            fs.write("per_view_reprojection_errors", result.view_rms_px[used].reshape(-1, 1).astype(np.float64))
            fs.writeComment("a set of 6-tuples (rotation vector + translation vector) for each view")
            if view_names is not None:
                fs.writeComment("views, in order: " + " ".join(view_names[i] for i in used))
            fs.write("extrinsic_parameters", extrinsics.astype(np.float64))
            fs.writeComment("1-sigma of " + ", ".join(result.param_names[: 4 + len(result.dist)]))
            fs.write("std_dev_intrinsics", result.param_std[: 4 + len(result.dist)].reshape(-1, 1).astype(np.float64))
            fs.write("std_dev_extrinsics", np.asarray(result.pose_std, dtype=np.float64)[used])
            fs.writeComment("worst-direction 1-sigma in px at the " + ", ".join(UNCERTAINTY_POINTS))
            unc = np.array([result.projection_uncertainty_px.get(k, np.nan) for k in UNCERTAINTY_POINTS])
            fs.write("projection_uncertainty", unc.reshape(-1, 1))
        finally:
            fs.release()
    return path


def read_opencv_yaml(path: str | Path) -> dict[str, Any]:
    """Read a FileStorage YAML file into a dict of numbers, strings and arrays.

    Raises
    ------
    ValueError
        ``path: not an OpenCV FileStorage file``.
    """
    path = Path(path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):  # OpenCV's parser error surfaces as either
        raise ValueError(f"{path}: not an OpenCV FileStorage file") from None
    try:
        if not fs.isOpened():
            raise ValueError(f"{path}: not an OpenCV FileStorage file")
        root = fs.root()
        out: dict[str, Any] = {}
        for key in root.keys():
            node = root.getNode(key)
            if node.isString():
                out[key] = node.string()
            elif node.isInt():
                out[key] = int(node.real())
            elif node.isReal():
                out[key] = float(node.real())
            else:
                out[key] = node.mat()
        return out
    finally:
        fs.release()
