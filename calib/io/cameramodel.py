"""``camera.cameramodel``: mrcal's camera model file.

With the mrcal backend the model carries its optimisation inputs, so mrcal's
tools (``mrcal-show-projection-uncertainty``, ``mrcal-show-residuals`` ...)
work on it.  An OpenCV pinhole result with 4, 5, 8 or 12 coefficients can be
written too, as ``LENSMODEL_OPENCVn`` without optimisation inputs (the two
use the same parameters in the same order).

Both carry a ``valid_intrinsics_region``: the contour of the projection
uncertainty at :data:`calib.calibrate.valid_region.VALID_REGION_LEVEL_PX`
(mrcal's default level), from the calibration's uncertainty grid; a (0, 2)
region means "valid nowhere", as in mrcal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calib.calibrate.result import CalibrationResult
from calib.io.atomic import atomic_path

__all__ = ["result_valid_region", "to_cameramodel", "write_cameramodel", "read_cameramodel"]


def to_cameramodel(result: CalibrationResult):
    """The result as a ``mrcal.cameramodel`` (the camera at the reference frame).

    Its ``valid_intrinsics_region`` is set from the result's uncertainty grid
    (left unset when the result has none).

    Raises
    ------
    ValueError
        For models mrcal has no equivalent of (fisheye, 14 coefficients).
    """
    model = _bare_cameramodel(result)
    region = result_valid_region(result)
    if region is not None:
        model.valid_intrinsics_region(region)
    return model


def result_valid_region(result: CalibrationResult) -> NDArray[np.float64] | None:
    """The valid-intrinsics contour of a result, (M, 2) pixels; (0, 2) if valid nowhere; None if unknown."""
    from calib.calibrate.valid_region import valid_region

    grid = result.projection_uncertainty_grid
    if grid is None or not np.isfinite(grid["sigma_px"]).any():
        return None
    poly = valid_region(grid["x_px"], grid["y_px"], grid["sigma_px"])
    return np.zeros((0, 2)) if poly is None else poly


def _bare_cameramodel(result: CalibrationResult):
    import mrcal

    if result.cameramodel is not None:
        return mrcal.cameramodel(result.cameramodel)

    if result.model != "pinhole" or result.K is None or result.dist is None or len(result.dist) not in (4, 5, 8, 12):
        n = "?" if result.dist is None else len(result.dist)
        raise ValueError(f"mrcal has no lens model for the OpenCV {result.model} model with {n} coefficients")
    K = result.K
    intrinsics = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], result.dist])
    return mrcal.cameramodel(
        intrinsics=(f"LENSMODEL_OPENCV{len(result.dist)}", intrinsics),
        imagersize=np.array(result.image_size, dtype=np.int32),
        rt_cam_ref=np.zeros(6),
    )


def write_cameramodel(path: str | Path, result: CalibrationResult, *, note: str | None = None) -> Path:
    """Write a result as an mrcal ``.cameramodel`` file (atomically).

    Parameters
    ----------
    path : str or Path
        Output file; its name should end in ``.cameramodel`` (mrcal picks the
        format from the suffix).
    result : CalibrationResult
    note : str, optional
        A comment stored in the file.

    Returns
    -------
    Path
    """
    model = to_cameramodel(result)
    path = Path(path)
    with atomic_path(path) as tmp:
        model.write(str(tmp), note=note)
    return path


def read_cameramodel(path: str | Path):
    """Read an mrcal ``.cameramodel`` file.

    Raises
    ------
    ValueError
        ``path: not an mrcal camera model (...)``.
    """
    import mrcal

    try:
        return mrcal.cameramodel(str(path))
    except Exception as exc:  # mrcal raises several kinds
        raise ValueError(f"{path}: not an mrcal camera model ({exc})") from None
