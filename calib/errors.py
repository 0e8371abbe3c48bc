"""Exception hierarchy for whole-run problems.

Per-image and per-corner problems never raise: they are recorded as a status
(see :class:`calib.detect.Detection` and :class:`calib.refine.RefineResult`).
Only problems that stop a whole run raise one of these.  None of them depends
on the command-line framework.
"""

from __future__ import annotations

__all__ = ["CalibError", "ConfigError", "InputError", "CalibrationError"]


class CalibError(Exception):
    """Base class of every error calib raises for a whole-run problem."""


class ConfigError(CalibError, ValueError):
    """A configuration file or value is invalid (the message names the key)."""


class InputError(CalibError):
    """The input data cannot be used (the message names the file or folder)."""


class CalibrationError(CalibError):
    """Calibration cannot be carried out (e.g. too few usable views)."""
