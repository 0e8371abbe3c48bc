"""``truth.json``: the ground truth of a synthetic run, so its report can show errors and the bound.

``calib demo`` writes it beside run.json; :func:`calib.report.build_report`
then adds, per method, the corner error against the true corners, the
Cramér–Rao bound of those corners (:func:`calib.crlb.crlb_for_synthetic`),
and the calibration's error against the true camera.

Schema::

    {"kind": "calib synthetic truth", "camera": {"K", "dist", "image_size"},
     "board": {"pattern_size", "square_size", "margin"},
     "render": {"blur_sigma", "noise_sigma", "black", "white", "bit_depth"},
     "views": [{"file", "rvec", "tvec", "corners"}, ...]}

``corners`` are ``cv2.projectPoints`` of the board's inner corners, (x, y)
pixels, integer values pixel centres, in OpenCV's object-point order.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError

__all__ = ["SyntheticTruth", "read_truth", "write_truth"]

TRUTH_NAME = "truth.json"
_KIND = "calib synthetic truth"


def write_truth(
    path: str | Path,
    camera,
    board,
    poses: list[tuple[NDArray, NDArray]],
    files: list[str],
    *,
    blur_sigma: float,
    noise_sigma: float,
    black: float = 30.0,
    white: float = 220.0,
    bit_depth: int = 8,
) -> Path:
    """Write the ground truth of rendered views (atomically).

    Parameters
    ----------
    path : str or Path
        Usually ``<run folder>/truth.json``.
    camera : calib.synth.Camera
    board : calib.synth.Board
    poses : list of (rvec, tvec)
        ``rt_cam_board`` of each view, tvec in the board's unit.
    files : list of str
        The image file name of each view.
    blur_sigma : float
        Optical blur, pixels (Gaussian sigma).
    noise_sigma : float
        Image noise, 8-bit grey levels.
    black, white : float
        Grey levels of the squares, 8-bit (:func:`calib.synth.render_board`'s).
    bit_depth : int
        8 or 16.
    """
    import cv2

    from calib.io.run_json import write_run_json

    if len(poses) != len(files):
        raise ValueError(f"poses and files must have the same length; got {len(poses)} and {len(files)}")
    views = []
    for (rvec, tvec), name in zip(poses, files):
        q, _ = cv2.projectPoints(board.object_points, np.asarray(rvec, float), np.asarray(tvec, float),
                                 camera.K, camera.dist_cv)
        views.append({"file": str(name), "rvec": np.ravel(rvec), "tvec": np.ravel(tvec), "corners": q.reshape(-1, 2)})
    return write_run_json(path, {
        "kind": _KIND,
        "camera": {"K": camera.K, "dist": camera.dist, "image_size": camera.image_size},
        "board": {"pattern_size": board.pattern_size, "square_size": board.square_size, "margin": board.margin},
        "render": {"blur_sigma": blur_sigma, "noise_sigma": noise_sigma, "black": black, "white": white,
                   "bit_depth": bit_depth},
        "views": views,
    })


@dataclass
class SyntheticTruth:
    """A read-back truth.json.

    Attributes
    ----------
    camera : calib.synth.Camera
    pattern_size : (int, int)
    square_size : float
        In the board's unit.
    object_points : (N, 3) float64 ndarray
    render : dict
        blur_sigma (px), noise_sigma (8-bit levels), black, white, bit_depth.
    views : dict
        File name -> {"rvec", "tvec", "corners" (N, 2) px}.
    """

    camera: Any
    pattern_size: tuple[int, int]
    square_size: float
    object_points: NDArray[np.float64]
    render: dict[str, float]
    views: dict[str, dict[str, NDArray[np.float64]]]

    def synthetic_view(self, name: str) -> SimpleNamespace:
        """The view as :func:`calib.crlb.crlb_for_synthetic` takes it (no image, no illumination)."""
        v = self.views[name]
        dtype = np.uint16 if int(self.render.get("bit_depth", 8)) == 16 else np.uint8
        return SimpleNamespace(corners=v["corners"], object_points=self.object_points, camera=self.camera,
                               rvec=v["rvec"], tvec=v["tvec"], blur_sigma=float(self.render["blur_sigma"]),
                               noise_sigma=float(self.render["noise_sigma"]), black=float(self.render["black"]),
                               white=float(self.render["white"]), image=np.zeros((1, 1), dtype), illumination=None)


def read_truth(path: str | Path) -> SyntheticTruth:
    """Read a truth.json written by :func:`write_truth`.

    Raises
    ------
    InputError
        ``path: not a calib truth file`` or unreadable.
    """
    import json

    from calib.observations import board_object_points
    from calib.synth import Camera

    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        if d.get("kind") != _KIND:
            raise ValueError(f"kind is {d.get('kind')!r}, expected {_KIND!r}")
        cam = d["camera"]
        camera = Camera(K=np.array(cam["K"], float), dist=np.array(cam["dist"], float),
                        image_size=tuple(cam["image_size"]))
        cols, rows = (int(v) for v in d["board"]["pattern_size"])
        pattern = (cols, rows)
        square = float(d["board"]["square_size"])
        views = {v["file"]: {"rvec": np.array(v["rvec"], float), "tvec": np.array(v["tvec"], float),
                             "corners": np.array(v["corners"], float)} for v in d["views"]}
        return SyntheticTruth(camera, pattern, square, board_object_points(pattern, square), dict(d["render"]), views)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: not a usable calib truth file ({exc})") from None


def compare_to_truth(result, camera, *, grid: tuple[int, int] = (32, 24)) -> dict[str, float]:
    """Projection error of a calibration against a known camera, over the image.

    For a grid of pixels q over the image, the true camera's ray through q
    (exact inverse of its distortion) is projected with the calibrated model;
    the error is ``|q_calibrated - q|`` in pixels.

    Parameters
    ----------
    result : CalibrationResult
    camera : calib.synth.Camera
        The truth.
    grid : (int, int)
        Samples across and down.

    Returns
    -------
    dict
        ``rms`` and ``max`` of the error, in pixels.
    """
    from calib.synth import undistort_points_exact

    w, h = camera.image_size
    xs = np.linspace(0, w - 1, grid[0])
    ys = np.linspace(0, h - 1, grid[1])
    q = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    xy, ok = undistort_points_exact(q, camera)
    rays = np.concatenate([xy[ok], np.ones((int(ok.sum()), 1))], axis=1)
    err = np.linalg.norm(result.project(rays) - q[ok], axis=1)
    return {"rms": float(np.sqrt(np.mean(err**2))), "max": float(err.max())}
