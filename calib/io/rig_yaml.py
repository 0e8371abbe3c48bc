"""``stereo.yaml`` and ``rig.yaml``: a rig's calibration as OpenCV FileStorage YAML.

``stereo.yaml`` (two cameras) has the keys of OpenCV's ``stereo_calib`` sample
(its intrinsics.yml and extrinsics.yml in one file), so code written for that
sample reads it::

    M1 D1 M2 D2          camera matrices and distortion of camera 1 (the reference) and 2
    R T E F              to camera 2 from camera 1: x_2 = R x_1 + T (T in the board's unit),
                         E = [T]x R, F = K2^-T E K1^-1
    R1 R2 P1 P2 Q        cv2.stereoRectify's rectifying rotations, 3x4 projections, 4x4 Q

plus ``image_width``, ``image_height`` (camera 1's; the rectified size),
``image_width_2``, ``image_height_2``, ``rms`` (the pair solve's RMS, px),
``camera_1``, ``camera_2`` (names), ``unit``, ``baseline`` and
``baseline_std``.  ``cv2.initUndistortRectifyMap(M1, D1, R1, P1, size,
CV_32FC1)`` gives camera 1's rectification map.

``rig.yaml`` (any number of cameras): ``cameras`` (the names, the first is the
reference), ``unit``, ``backend``, and per camera a mapping under its name with
``image_width``, ``image_height``, ``camera_matrix``, ``distortion_coefficients``,
``R``, ``T`` (to this camera from the first) and ``rt_std`` (1-sigma of rvec,
tvec).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from calib.calibrate.rig import RigResult
from calib.io.atomic import atomic_path

__all__ = ["write_rig_yaml", "write_stereo_yaml"]


def _mat(fs, key: str, value) -> None:
    fs.write(key, np.asarray(value, dtype=np.float64))


def write_stereo_yaml(path: str | Path, rig: RigResult, rectification: dict[str, Any], *, camera: str) -> Path:
    """Write a two-camera calibration with the stereo_calib sample's keys (atomically).

    Parameters
    ----------
    path : str or Path
        Output file, normally ``stereo.yaml``.
    rig : RigResult
        Pinhole lenses.
    rectification : dict
        :func:`calib.calibrate.rig.stereo_rectify` of the rig and `camera`.
    camera : str
        The second camera (the first is the rig's reference).

    Returns
    -------
    Path
    """
    ref = rig.cameras[0]
    lens1, lens2 = rig.lens(ref), rig.lens(camera)
    if lens1.K is None or lens2.K is None:
        raise ValueError("stereo.yaml needs pinhole lenses; a splined model has no camera matrix")
    b, sb = rig.baseline(camera)
    path = Path(path)
    with atomic_path(path) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
        try:
            fs.write("camera_1", ref)
            fs.write("camera_2", camera)
            fs.write("image_width", int(lens1.image_size[0]))
            fs.write("image_height", int(lens1.image_size[1]))
            fs.write("image_width_2", int(lens2.image_size[0]))
            fs.write("image_height_2", int(lens2.image_size[1]))
            fs.write("unit", rig.unit)
            fs.write("backend", rig.backend)
            fs.write("rms", float(rig.pairs[camera].rms_px))
            fs.write("baseline", float(b))
            fs.write("baseline_std", float(sb))
            _mat(fs, "M1", lens1.K)
            _mat(fs, "D1", np.asarray(lens1.dist).reshape(1, -1))
            _mat(fs, "M2", lens2.K)
            _mat(fs, "D2", np.asarray(lens2.dist).reshape(1, -1))
            fs.writeComment("x_2 = R x_1 + T: to camera 2 from camera 1, T in the board's unit")
            for key in ("R", "T", "E", "F", "R1", "R2", "P1", "P2", "Q"):
                value = np.asarray(rectification[key], dtype=np.float64)
                _mat(fs, key, value.reshape(3, 1) if key == "T" else value)
        finally:
            fs.release()
    return path


def write_rig_yaml(path: str | Path, rig: RigResult) -> Path:
    """Write every camera's intrinsics and pose relative to the first (atomically).

    Parameters
    ----------
    path : str or Path
        Output file, normally ``rig.yaml``.
    rig : RigResult
        Pinhole lenses (a splined lens is written without camera matrix).

    Returns
    -------
    Path
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
        try:
            fs.startWriteStruct("cameras", cv2.FILE_NODE_SEQ)
            for name in rig.cameras:
                fs.write("", name)
            fs.endWriteStruct()
            fs.write("reference", rig.cameras[0])
            fs.write("unit", rig.unit)
            fs.write("backend", rig.backend)
            fs.writeComment("per camera: R, T take points from the first camera's frame to this camera's, "
                            "x_cam = R x_ref + T")
            for name in rig.cameras:
                lens = rig.lens(name)
                fs.startWriteStruct(name, cv2.FILE_NODE_MAP)
                fs.write("image_width", int(lens.image_size[0]))
                fs.write("image_height", int(lens.image_size[1]))
                fs.write("model", lens.lensmodel or lens.model)
                if lens.K is not None:
                    _mat(fs, "camera_matrix", lens.K)
                    _mat(fs, "distortion_coefficients", np.asarray(lens.dist).reshape(-1, 1))
                elif lens.intrinsics is not None:
                    _mat(fs, "intrinsics", lens.intrinsics.reshape(-1, 1))
                _mat(fs, "R", rig.R(name))
                _mat(fs, "T", rig.T(name).reshape(3, 1))
                _mat(fs, "rt_std", rig.rt_std[rig.index(name)].reshape(6, 1))
                fs.endWriteStruct()
        finally:
            fs.release()
    return path
