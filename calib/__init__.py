"""calib: OpenCV-compatible camera calibration with sub-pixel-edge corners.

The public API is flat::

    import calib
    found, corners = calib.findChessboardCorners(gray, (9, 6))      # drop-in for cv2
    corners = calib.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria)
    result = calib.refine_corners(gray, coarse, method="subpixel-edge")
    detection = calib.detect_corners(gray, (9, 6), method="paper")
    run = calib.run_calibration("photos/", calib.load_config("board.yaml"))

Coordinates are (x, y) pixels; integer values are pixel centres (OpenCV's
convention; see docs/conventions.md).  Heavy optional modules (mrcal,
matplotlib) are imported only by the functions that need them.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from calib.compat import cornerSubPix, findChessboardCorners, last_diagnostics
from calib.detect import DETECTOR_METHODS, Detection, detect_corners, find_coarse_corners
from calib.errors import CalibError, CalibrationError, ConfigError, InputError
from calib.refine import REFINE_METHODS, ArctanFit, RefineResult, fit_arctan_edge, refine_corners

# The pipeline, configuration and report pull in more (mrcal, matplotlib
# inside their functions); they are imported on first use.
_LAZY = {
    "run_calibration": "calib.pipeline",
    "run_detection": "calib.pipeline",
    "run_demo": "calib.demo",
    "Config": "calib.config",
    "load_config": "calib.config",
    "parse_config": "calib.config",
    "CalibrationResult": "calib.calibrate",
    "Lens": "calib.calibrate",
    "calibrate": "calib.calibrate",
    "Board": "calib.observations",
    "Observation": "calib.observations",
    "Observations": "calib.observations",
    "board_object_points": "calib.observations",
    "build_report": "calib.report",
    "compare_detectors": "calib.report",
    **{
        name: "calib.io"
        for name in (
            "list_images", "read_image",
            "read_opencv_yaml", "write_opencv_yaml", "read_ros_yaml", "write_ros_yaml",
            "read_cameramodel", "write_cameramodel", "read_corners_vnl", "write_corners_vnl",
        )
    },
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'calib' has no attribute {name!r}")


try:
    __version__ = version("calib")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0"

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
    "CalibrationError",
    "CalibrationResult",
    "compare_detectors",
    "Config",
    "ConfigError",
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
    "run_calibration",
    "run_demo",
    "run_detection",
    "write_cameramodel",
    "write_corners_vnl",
    "write_opencv_yaml",
    "write_ros_yaml",
]
