"""``camera.cameramodel``: mrcal's camera model file.

With the mrcal backend the model carries its optimisation inputs, so mrcal's
tools (``mrcal-show-projection-uncertainty``, ``mrcal-show-residuals`` ...)
work on it.  An OpenCV pinhole result with 4, 5, 8 or 12 coefficients can be
written too, as ``LENSMODEL_OPENCVn`` without optimisation inputs (the two
use the same parameters in the same order).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib.calibrate.result import CalibrationResult
from calib.io.atomic import atomic_path

__all__ = ["to_cameramodel", "write_cameramodel", "read_cameramodel"]


def to_cameramodel(result: CalibrationResult):
    """The result as a ``mrcal.cameramodel`` (the camera at the reference frame).

    Raises
    ------
    ValueError
        For models mrcal has no equivalent of (fisheye, 14 coefficients).
    """
    if result.cameramodel is not None:
        return result.cameramodel
    import mrcal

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
