"""Names shared by the configuration and the detectors, free of OpenCV.

The config validates ``board.yaml`` against these names without importing
cv2 (which takes most of a second), and :mod:`calib.detect` takes them from
here, so both always agree.
"""

from __future__ import annotations

__all__ = ["CB_FLAGS", "COARSE_FINDERS", "DETECTOR_METHODS"]

DETECTOR_METHODS = ("subpixel-edge", "paper", "opencv", "sb", "harris")
"""Names accepted by :func:`calib.detect.detect_corners` (and the config's ``detector.method``)."""

COARSE_FINDERS = ("classic", "sb")
"""OpenCV board finders giving the grid order: ``findChessboardCorners`` or ``findChessboardCornersSB``."""

CB_FLAGS: dict[str, int] = {
    "adaptive_thresh": 1,
    "normalize_image": 2,
    "filter_quads": 4,
    "fast_check": 8,
    "exhaustive": 16,
    "accuracy": 32,
    "larger": 64,
    "marker": 128,
}
"""Board-finder flag names (``detector.flags``) and their ``cv2.CALIB_CB_*`` values.

The values are OpenCV's (part of its stable API; ``tests/test_config.py``
checks them against cv2).  :func:`calib.detect.cb_flags` turns a list of names
into the int OpenCV takes.
"""
