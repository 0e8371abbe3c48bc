"""The solved camera: one lens model with project, unproject, pose fit and its plain-data form.

:class:`Lens` is the only place in calib that projects and unprojects with a
calibrated model: the backends return it, the writers and the report use it,
and run.json stores its :meth:`Lens.to_dict` form, which
:meth:`Lens.from_dict` reads back.

Models: ``"pinhole"`` (OpenCV's 4/5/8/12/14 coefficients, ``cv2.projectPoints``),
``"fisheye"`` (``cv2.fisheye``), and mrcal's ``LENSMODEL_SPLINED_...`` models,
which have no camera matrix and go through ``mrcal.project`` with the
lens model name and its intrinsics vector.

Conventions: pixels are (x, y) with integer values at pixel centres; camera
frame z forward; a pose ``(rvec, tvec)`` is ``rt_cam_board``,
``p_cam = R(rvec) @ p_board + tvec``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["Lens"]

_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


@dataclass(frozen=True)
class Lens:
    """A calibrated lens model.

    Attributes
    ----------
    model : str
        ``"pinhole"``, ``"fisheye"`` or an mrcal ``LENSMODEL_SPLINED_...`` name.
    image_size : (int, int)
        (width, height), pixels.
    K : (3, 3) float64 ndarray or None
        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels; None for a splined model.
    dist : (n,) float64 ndarray or None
        OpenCV distortion coefficients (4 for fisheye); None for a splined model.
    lensmodel : str or None
        mrcal's name of the model (``LENSMODEL_OPENCVn`` for a pinhole model
        solved by mrcal, the splined model's name), None for the OpenCV backend.
    intrinsics : (m,) float64 ndarray or None
        mrcal's intrinsics vector of `lensmodel`, needed for splined models.
    """

    model: str
    image_size: tuple[int, int]
    K: NDArray[np.float64] | None = None
    dist: NDArray[np.float64] | None = None
    lensmodel: str | None = None
    intrinsics: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.K is None and (self.lensmodel is None or self.intrinsics is None):
            raise ValueError(f"a {self.model} lens needs a camera matrix, or mrcal's lensmodel and intrinsics")

    @property
    def is_splined(self) -> bool:
        return self.K is None

    def _opencv(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(K, dist) for OpenCV's functions (a splined lens has none)."""
        if self.K is None:
            raise ValueError(f"the {self.model} lens has no OpenCV camera matrix")
        return self.K, (np.zeros(0) if self.dist is None else self.dist)

    # ------------------------------------------------------------------ projection

    def project(self, p_cam: NDArray) -> NDArray[np.float64]:
        """Project camera-frame points to pixels.

        Parameters
        ----------
        p_cam : (..., 3) array_like
            Points in the camera frame (z forward).

        Returns
        -------
        (..., 2) float64 ndarray
            (x, y) pixels.
        """
        p_cam = np.asarray(p_cam, dtype=np.float64)
        flat = p_cam.reshape(-1, 3)
        if self.model == "fisheye":
            q, _ = cv2.fisheye.projectPoints(flat.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), *self._opencv())
        elif self.K is not None:
            q, _ = cv2.projectPoints(flat, np.zeros(3), np.zeros(3), *self._opencv())
        else:
            import mrcal

            q = mrcal.project(flat, self.lensmodel, self.intrinsics)
        return np.asarray(q, dtype=np.float64).reshape(p_cam.shape[:-1] + (2,))

    def unproject(self, q: NDArray) -> NDArray[np.float64]:
        """Rays ``(x, y, 1)`` (scaled to z = 1) of pixels; NaN in, NaN out.

        Parameters
        ----------
        q : (..., 2) array_like
            (x, y) pixels.

        Returns
        -------
        (..., 3) float64 ndarray
        """
        q = np.asarray(q, dtype=np.float64)
        flat = q.reshape(-1, 2)
        out = np.full((len(flat), 3), np.nan)
        ok = np.isfinite(flat).all(axis=1)
        if ok.any():
            src = flat[ok].reshape(-1, 1, 2)
            if self.model == "fisheye":
                xy = cv2.fisheye.undistortPoints(src, *self._opencv(), criteria=_CRITERIA).reshape(-1, 2)
            elif self.K is not None:
                xy = cv2.undistortPoints(src, *self._opencv(), criteria=_CRITERIA).reshape(-1, 2)
            else:
                import mrcal

                v = mrcal.unproject(flat[ok], self.lensmodel, self.intrinsics)
                xy = v[:, :2] / v[:, 2:3]
            out[ok] = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        return out.reshape(q.shape[:-1] + (3,))

    def project_board(self, object_points: NDArray, rvec: NDArray, tvec: NDArray) -> NDArray[np.float64]:
        """(N, 2) pixels of board points (N, 3) seen at pose ``rt_cam_board = (rvec, tvec)``."""
        obj = np.asarray(object_points, dtype=np.float64)
        r = np.asarray(rvec, dtype=np.float64)
        t = np.asarray(tvec, dtype=np.float64)
        if self.model == "fisheye":
            q, _ = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), r, t, *self._opencv())
            return np.asarray(q, dtype=np.float64).reshape(-1, 2)
        if self.K is not None:
            q, _ = cv2.projectPoints(obj, r, t, *self._opencv())
            return np.asarray(q, dtype=np.float64).reshape(-1, 2)
        R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
        return self.project(obj @ R.T + np.asarray(tvec, dtype=np.float64).reshape(3))

    # ------------------------------------------------------------------ pose

    def fit_pose(self, object_points: NDArray, q: NDArray) -> tuple[NDArray, NDArray] | None:
        """Pose of one view with this lens held fixed, minimising the pixel error.

        Parameters
        ----------
        object_points : (N, 3) array_like
            Board points, in the board's unit.
        q : (N, 2) array_like
            The view's image points, (x, y) pixels; NaN rows are skipped.

        Returns
        -------
        (rvec, tvec) or None
            ``rt_cam_board``; None with fewer than 4 points or if the fit fails.

        Notes
        -----
        Pinhole models use ``cv2.solvePnP`` (iterative, pixel error).  Others
        (fisheye, mrcal's splined models) start from ``solvePnP`` on the
        unprojected points and refine the six pose parameters by least
        squares on the pixel error through the model's own projection.
        """
        q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
        obj = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
        ok = np.isfinite(q).all(axis=1)
        if ok.sum() < 4:
            return None
        if self.model == "pinhole" and self.K is not None:
            good, rvec, tvec = cv2.solvePnP(obj[ok], q[ok], *self._opencv(), flags=cv2.SOLVEPNP_ITERATIVE)
            return (rvec.ravel(), tvec.ravel()) if good else None
        from scipy.optimize import least_squares

        v = self.unproject(q[ok])
        # solvePnP takes contiguous (N, 2) points only: a column slice fails its point count check
        good, rvec, tvec = cv2.solvePnP(obj[ok], np.ascontiguousarray(v[:, :2]), np.eye(3), None,
                                        flags=cv2.SOLVEPNP_ITERATIVE)
        if not good:
            return None

        def residual(x):
            return (self.project_board(obj[ok], x[:3], x[3:]) - q[ok]).ravel()

        fit = least_squares(residual, np.concatenate([rvec.ravel(), tvec.ravel()]), method="lm", xtol=1e-12)
        return fit.x[:3].copy(), fit.x[3:].copy()

    # ------------------------------------------------------------------ plain data

    def to_dict(self) -> dict[str, Any]:
        """The plain-data form (run.json's calibration block carries these keys)."""
        return {
            "model": self.model,
            "image_size": list(self.image_size),
            "camera_matrix": None if self.K is None else self.K.tolist(),
            "distortion_coefficients": None if self.dist is None else self.dist.tolist(),
            "lensmodel": self.lensmodel,
            "intrinsics": None if self.intrinsics is None else self.intrinsics.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Lens:
        """Read back :meth:`to_dict`'s form (or run.json's calibration block).

        Raises
        ------
        ValueError
            When the dict has neither a camera matrix nor mrcal's intrinsics.
        """
        K = d.get("camera_matrix")
        dist = d.get("distortion_coefficients")
        intrinsics = d.get("intrinsics")
        return cls(
            model=d["model"],
            image_size=(int(d["image_size"][0]), int(d["image_size"][1])),
            K=None if K is None else np.asarray(K, dtype=np.float64).reshape(3, 3),
            dist=None if dist is None else np.asarray(dist, dtype=np.float64).ravel(),
            lensmodel=d.get("lensmodel"),
            # mrcal's intrinsics vector only means something with its lens model's name
            intrinsics=(None if intrinsics is None or d.get("lensmodel") is None
                        else np.asarray(intrinsics, dtype=np.float64).ravel()),
        )
