"""calib: OpenCV-compatible camera calibration with sub-pixel-edge corners.

The public API is flat::

    import calib
    found, corners = calib.findChessboardCorners(gray, (9, 6))      # drop-in for cv2
    corners = calib.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria)
    result = calib.refine_corners(gray, coarse, method="subpixel-edge")
    detection = calib.detect_corners(gray, (9, 6), method="paper")
    run = calib.run_calibration("photos/", calib.load_config("board.yaml"))
    rig = calib.run_rig_calibration([("left", "left/"), ("right", "right/")], config)

Coordinates are (x, y) pixels; integer values are pixel centres (OpenCV's
convention; see docs/conventions.md).

Every name is imported on first use (PEP 562), so ``import calib`` and
``calib --help`` do not load OpenCV, mrcal or matplotlib until something
needs them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # what the lazy names are, for type checkers and IDEs
    from calib.calibrate import CalibrationResult, Lens, calibrate
    from calib.compat import cornerSubPix, findChessboardCorners, last_diagnostics
    from calib.config import Config, load_config, parse_config
    from calib.detect import DETECTOR_METHODS, Detection, detect_corners, find_coarse_corners
    from calib.errors import CalibError, CalibrationError, ConfigError, InputError
    from calib.io import (
        list_images,
        read_cameramodel,
        read_corners_vnl,
        read_image,
        read_opencv_yaml,
        read_ros_yaml,
        write_cameramodel,
        write_corners_vnl,
        write_opencv_yaml,
        write_ros_yaml,
    )
    from calib.demo import run_demo
    from calib.observations import Board, Observation, Observations, board_object_points
    from calib.pipeline import run_calibration, run_detection
    from calib.calibrate.rig import RigResult, calibrate_rig
    from calib.refine import REFINE_METHODS, ArctanFit, CornerStatus, RefineResult, fit_arctan_edge, refine_corners
    from calib.rig import RigRun, run_rig_calibration
    from calib.report import build_report, compare_detectors

    __version__: str

# public name -> the module that defines it
_LAZY = {
    **dict.fromkeys(("cornerSubPix", "findChessboardCorners", "last_diagnostics"), "calib.compat"),
    **dict.fromkeys(("DETECTOR_METHODS", "Detection", "detect_corners", "find_coarse_corners"), "calib.detect"),
    **dict.fromkeys(("CalibError", "CalibrationError", "ConfigError", "InputError"), "calib.errors"),
    **dict.fromkeys(("REFINE_METHODS", "ArctanFit", "CornerStatus", "RefineResult", "fit_arctan_edge",
                     "refine_corners"), "calib.refine"),
    **dict.fromkeys(("run_calibration", "run_detection"), "calib.pipeline"),
    **dict.fromkeys(("RigRun", "run_rig_calibration"), "calib.rig"),
    **dict.fromkeys(("RigResult", "calibrate_rig"), "calib.calibrate.rig"),
    "run_demo": "calib.demo",
    **dict.fromkeys(("Config", "load_config", "parse_config"), "calib.config"),
    **dict.fromkeys(("CalibrationResult", "Lens", "calibrate"), "calib.calibrate"),
    **dict.fromkeys(("Board", "Observation", "Observations", "board_object_points"), "calib.observations"),
    **dict.fromkeys(("build_report", "compare_detectors"), "calib.report"),
    **dict.fromkeys(
        (
            "list_images", "read_image",
            "read_opencv_yaml", "write_opencv_yaml", "read_ros_yaml", "write_ros_yaml",
            "read_cameramodel", "write_cameramodel", "read_corners_vnl", "write_corners_vnl",
        ),
        "calib.io",
    ),
}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("calib")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "0.0.0"


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
    elif name == "__version__":
        value = _version()
    else:
        raise AttributeError(f"module 'calib' has no attribute {name!r}")
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "DETECTOR_METHODS",
    "REFINE_METHODS",
    "__version__",
    "ArctanFit",
    "Board",
    "board_object_points",
    "build_report",
    "CalibError",
    "calibrate",
    "calibrate_rig",
    "CalibrationError",
    "CalibrationResult",
    "compare_detectors",
    "Config",
    "ConfigError",
    "CornerStatus",
    "cornerSubPix",
    "detect_corners",
    "Detection",
    "find_coarse_corners",
    "findChessboardCorners",
    "fit_arctan_edge",
    "InputError",
    "last_diagnostics",
    "Lens",
    "list_images",
    "load_config",
    "Observation",
    "Observations",
    "parse_config",
    "read_cameramodel",
    "read_corners_vnl",
    "read_image",
    "read_opencv_yaml",
    "read_ros_yaml",
    "refine_corners",
    "RefineResult",
    "RigResult",
    "RigRun",
    "run_calibration",
    "run_demo",
    "run_detection",
    "run_rig_calibration",
    "write_cameramodel",
    "write_corners_vnl",
    "write_opencv_yaml",
    "write_ros_yaml",
]
