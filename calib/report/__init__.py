"""Stage 4 of the pipeline: the report -- calib's corners against the baselines, on the run's own images.

:func:`build_report` writes ``report.html`` (one self-contained file),
``report.md`` and ``report.json`` into a run folder: for calib's detector and
the baselines (OpenCV ``findChessboardCorners`` + ``cornerSubPix``,
``findChessboardCornersSB``, and the Harris baseline of the paper's
comparison), each calibrated the same way, the RMS reprojection error per
view and overall, the leave-one-out hold-out error, the corner-distance
variance of the paper's eq. (11) in the image and in the board plane, the
refiner's per-corner uncertainty, what was rejected and why, detections and
time per method, and on synthetic runs the error against the truth and the
Cramér–Rao bound.  Every number and its unit is explained in
``docs/report.md``.

Modules: :mod:`~calib.report.metrics` (pure numerics),
:mod:`~calib.report.compare` (runs and stores the baselines),
:mod:`~calib.report.build` (assembles the numbers),
:mod:`~calib.report.plots` (matplotlib figures), :mod:`~calib.report.render`
(HTML, Markdown, JSON), :mod:`~calib.report.truth` (synthetic ground truth),
:mod:`~calib.report.rig` (a rig run's section: baseline, rotation, epipolar
error, a rectified pair).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the lazy names below, for type checkers
    from calib.report.build import (ReportResult, build_report, build_report_or_reason, compare_detectors,
                                    compute_report)
    from calib.report.compare import BASELINE_METHODS, compared_methods, run_comparison
    from calib.report.metrics import (
        DistanceVariance,
        adjacent_distances,
        corner_distance_variance,
        corners_to_board,
        corners_to_board_homography,
        holdout_view,
        pooled_distance_variance,
        rms_px,
        view_rms_px,
    )
    from calib.report.rig import build_rig_report, build_rig_report_or_reason
    from calib.report.truth import compare_to_truth

# name -> module; each is imported on first use (PEP 562), so that the figure process
# (:mod:`calib.report.figproc`), which needs only :mod:`calib.report.plots`, does not load OpenCV and the
# calibration code
_LAZY = {
    **dict.fromkeys(("ReportResult", "build_report", "build_report_or_reason", "compare_detectors",
                     "compute_report"), "calib.report.build"),
    **dict.fromkeys(("build_rig_report", "build_rig_report_or_reason"), "calib.report.rig"),
    **dict.fromkeys(("BASELINE_METHODS", "compared_methods", "run_comparison"), "calib.report.compare"),
    "compare_to_truth": "calib.report.truth",
    **dict.fromkeys(("DistanceVariance", "adjacent_distances", "corner_distance_variance", "corners_to_board",
                     "corners_to_board_homography", "holdout_view", "pooled_distance_variance", "rms_px",
                     "view_rms_px"), "calib.report.metrics"),
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'calib.report' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "BASELINE_METHODS",
    "DistanceVariance",
    "ReportResult",
    "adjacent_distances",
    "build_report",
    "build_report_or_reason",
    "build_rig_report",
    "build_rig_report_or_reason",
    "compare_detectors",
    "compare_to_truth",
    "compared_methods",
    "compute_report",
    "corner_distance_variance",
    "corners_to_board",
    "corners_to_board_homography",
    "holdout_view",
    "pooled_distance_variance",
    "rms_px",
    "run_comparison",
    "view_rms_px",
]
