"""``camera_info.yaml``: the ROS ``camera_info`` YAML of ``camera_calibration_parsers``.

Layout (what ``camera_calibration_parsers::readCalibrationYml`` reads)::

    image_width: 640
    image_height: 480
    camera_name: camera
    camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_model: plumb_bob
    distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
    rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
    projection_matrix: {rows: 3, cols: 4, data: [...]}

``distortion_model`` is ``plumb_bob`` (4 or 5 coefficients, padded to 5),
``rational_polynomial`` (8) or ``equidistant`` (fisheye, 4).  For a single
camera the rectification is the identity and the projection matrix is
``[K' | 0]`` with ``K'`` the new camera matrix of the undistorted image at
``alpha = 0`` (all pixels valid), as ROS's ``camera_calibration`` computes it.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from calib.calibrate.result import CalibrationResult
from calib.io.atomic import atomic_open

__all__ = ["write_ros_yaml", "read_ros_yaml", "ros_distortion_model"]


def ros_distortion_model(result: CalibrationResult) -> tuple[str, np.ndarray]:
    """ROS ``distortion_model`` name and coefficient vector for a result.

    Raises
    ------
    ValueError
        For models ROS cannot represent (12 or 14 coefficients, splined).
    """
    if result.model == "fisheye":
        return "equidistant", np.asarray(result.dist, dtype=np.float64)
    if result.model != "pinhole" or result.dist is None:
        raise ValueError(f"ROS camera_info cannot represent the {result.model} model")
    n = len(result.dist)
    if n in (4, 5):
        return "plumb_bob", np.concatenate([result.dist, np.zeros(5 - n)])
    if n == 8:
        return "rational_polynomial", np.asarray(result.dist, dtype=np.float64)
    raise ValueError(
        f"ROS camera_info has no {n}-coefficient model (plumb_bob has 5, rational_polynomial 8)"
    )


def _matrix(rows: int, cols: int, data) -> dict:
    return {"rows": rows, "cols": cols, "data": [float(v) for v in np.asarray(data, dtype=np.float64).ravel()]}


def write_ros_yaml(path: str | Path, result: CalibrationResult, *, camera_name: str = "camera",
                   rectification: np.ndarray | None = None, projection: np.ndarray | None = None) -> Path:
    """Write a calibration as a ROS camera_info YAML file (atomically).

    Parameters
    ----------
    path : str or Path
        Output file, normally ``camera_info.yaml``.
    result : CalibrationResult
        A pinhole (4, 5 or 8 coefficients) or fisheye result.
    camera_name : str
        The ``camera_name`` field.
    rectification, projection : (3, 3) and (3, 4) ndarray, optional
        A stereo pair's ``R1``/``P1`` or ``R2``/``P2`` from ``cv2.stereoRectify``
        (the right camera's ``P[0, 3] = -fx' * B``), as ROS stereo_image_proc
        expects; default the single camera's identity and ``[K' | 0]``.

    Returns
    -------
    Path
    """
    model, dist = ros_distortion_model(result)
    K = np.asarray(result.K, dtype=np.float64)
    size = tuple(int(v) for v in result.image_size)
    if model == "equidistant":
        newK = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(K, dist, size, np.eye(3), balance=0.0)
    else:
        newK, _ = cv2.getOptimalNewCameraMatrix(K, dist, size, 0.0)
    P = np.zeros((3, 4))
    P[:, :3] = newK
    R_rect = np.eye(3) if rectification is None else np.asarray(rectification, dtype=np.float64).reshape(3, 3)
    if projection is not None:
        P = np.asarray(projection, dtype=np.float64).reshape(3, 4)
    doc = {
        "image_width": size[0],
        "image_height": size[1],
        "camera_name": camera_name,
        "camera_matrix": _matrix(3, 3, K),
        "distortion_model": model,
        "distortion_coefficients": _matrix(1, len(dist), dist),
        "rectification_matrix": _matrix(3, 3, R_rect),
        "projection_matrix": _matrix(3, 4, P),
    }
    path = Path(path)
    with atomic_open(path) as f:
        f.write(_dump(doc))
    return path


def _dump(doc: dict) -> str:
    lines = []
    for key, value in doc.items():
        if isinstance(value, dict):
            lines.append(f"{key}:")
            lines.append(f"  rows: {value['rows']}")
            lines.append(f"  cols: {value['cols']}")
            lines.append("  data: [" + ", ".join(repr(v) for v in value["data"]) + "]")
        elif isinstance(value, str) and not re.fullmatch(r"[A-Za-z0-9_./-]+", value):
            lines.append(f"{key}: {json.dumps(value)}")  # a JSON string is a YAML string
        else:
            lines.append(f"{key}: {value}")
    return "\n".join(lines) + "\n"


def read_ros_yaml(path: str | Path) -> dict[str, Any]:
    """Read a ROS camera_info YAML file; matrices come back as arrays of their shape."""
    doc = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    out = dict(doc)
    for key, value in doc.items():
        if isinstance(value, dict) and {"rows", "cols", "data"} <= set(value):
            out[key] = np.asarray(value["data"], dtype=np.float64).reshape(value["rows"], value["cols"])
    return out
