"""Short status codes of refined corners; the reason goes beside them as text.

Every refiner result carries, per corner, a :class:`CornerStatus` code and a
free-text reason.  Code that decides something tests the code
(``status == CornerStatus.OK``); the reason is for people (run.json, the
report, :func:`calib.last_diagnostics`).
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["CornerStatus"]


class CornerStatus(StrEnum):
    """What happened to one corner (a ``str``, so it compares with and serialises as its value).

    Placed corners are ``OK``, ``FALLBACK`` and ``OPENCV``; the others are NaN.
    """

    OK = "ok"
    """Refined by calib's method and checked."""
    OUTSIDE = "outside"
    """The coarse corner lies outside the image."""
    EDGE_FAILED = "edge-failed"
    """``method="paper"``: too few edge points, or the lines met outside the window."""
    NOT_JUNCTION = "not-junction"
    """The junction fit does not describe a checkerboard X-junction (the reason says which check failed)."""
    OFF_GRID = "off-grid"
    """Still disagrees with its grid neighbours after re-location."""
    FALLBACK = "fallback"
    """calib could not refine it; ``cv2.cornerSubPix`` with a square-sized window placed it, and it was checked."""
    OPENCV = "opencv"
    """The ``cornerSubPix`` drop-in kept OpenCV's own result for the same arguments (unchecked)."""
    UNREFINED = "unrefined"
    """No route gave a trustworthy corner."""

    @property
    def placed(self) -> bool:
        """Whether a corner with this status has a position."""
        return self in (CornerStatus.OK, CornerStatus.FALLBACK, CornerStatus.OPENCV)
