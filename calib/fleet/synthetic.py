"""A synthetic fleet with known truth, from the renderer: for the fleet's tests and benchmark.

:func:`make_fleet` draws cameras of one model with a production spread of
focal length, principal point and distortion, and can make some defective:

* ``"shifted sensor"`` -- the principal point off by ``(+15, -10)`` px;
* ``"focus error"`` -- the lens 3 % off its focus distance: focal length
  times 0.97 and a blurrier image (blur sigma 1.8 px instead of 0.8);
* ``"no views"`` -- the camera's photos show no board (plain grey with noise).

:func:`render_fleet` writes one folder of PNG views per camera.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calib.parallel import parallel_map

__all__ = ["FleetTruth", "make_fleet", "render_fleet", "FLEET_BOARD", "SPREAD"]

FLEET_BOARD: dict[str, Any] = {"pattern": [9, 6], "square_size": "25 mm"}
"""The board of the synthetic fleet (config ``board`` block); one-square margin."""

SPREAD = {"fx_rel": 0.004, "principal_px": 2.0, "k1": 0.006, "k2": 0.004}
"""1-sigma production spread: focal length (relative, fx and fy together), principal point (px, each axis),
k1 and k2 (unitless)."""

IMAGE_SIZE = (640, 480)
"""The fleet's camera model: (width, height) pixels, ..."""
HFOV_DEG = 60.0
"""...horizontal field of view (fx 554.3 px), ..."""
DIST = (-0.12, 0.05, 0.0, 0.0, 0.0)
"""...OpenCV distortion (k1, k2, p1, p2, k3), ..."""
FX_OVER_FY = 1.002
"""...and pixel aspect ratio."""

BLUR_PX = 0.8
FOCUS_BLUR_PX = 1.8
NOISE_LEVELS = 2.0


@dataclass(frozen=True)
class FleetTruth:
    """One synthetic camera: its name, true camera and defect ("" if none)."""

    name: str
    camera: Any
    defect: str = ""

    @property
    def truth(self) -> dict[str, float]:
        """fx, fy, cx, cy (px) and k1, k2, p1, p2, k3 of the true camera."""
        K, d = self.camera.K, np.asarray(self.camera.dist, float)
        out = {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2])}
        out.update(zip(("k1", "k2", "p1", "p2", "k3"), map(float, np.pad(d, (0, 5))[:5])))
        return out


def make_fleet(n_cameras: int = 24, *, seed: int = 0, defects: dict[int, str] | None = None) -> list[FleetTruth]:
    """Cameras ``cam00 .. cam{n-1}`` of the model (:data:`IMAGE_SIZE`, ...) with :data:`SPREAD`; `defects` maps index -> defect.

    Examples
    --------
    >>> fleet = make_fleet(3, defects={1: "shifted sensor"})
    >>> [(t.name, t.defect) for t in fleet]
    [('cam00', ''), ('cam01', 'shifted sensor'), ('cam02', '')]
    """
    from calib.synth import Camera

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_cameras):
        defect = (defects or {}).get(i, "")
        scale = 1.0 + rng.normal(0, SPREAD["fx_rel"])
        offset = rng.normal(0, SPREAD["principal_px"], 2)
        k1 = DIST[0] + rng.normal(0, SPREAD["k1"])
        k2 = DIST[1] + rng.normal(0, SPREAD["k2"])
        if defect == "shifted sensor":
            offset = offset + (15.0, -10.0)
        base = Camera.from_fov(IMAGE_SIZE, HFOV_DEG, dist=(k1, k2, 0.0, 0.0, 0.0),
                               fx_over_fy=FX_OVER_FY, principal_offset=(float(offset[0]), float(offset[1])))
        K = base.K.copy()
        K[0, 0] *= scale * (0.97 if defect == "focus error" else 1.0)
        K[1, 1] *= scale * (0.97 if defect == "focus error" else 1.0)
        out.append(FleetTruth(f"cam{i:02d}", Camera(K=K, dist=base.dist, image_size=base.image_size), defect))
    return out


def _render_camera(truth: FleetTruth, folder: Path, n_views: int, seed: int) -> Path:
    import cv2

    from calib.synth import Board, render_calibration_set

    folder.mkdir(parents=True, exist_ok=True)
    w, h = truth.camera.image_size
    if truth.defect == "no views":
        rng = np.random.default_rng(seed)
        for i in range(n_views):
            img = np.clip(128 + rng.normal(0, 8, (h, w)), 0, 255).astype(np.uint8)
            cv2.imwrite(str(folder / f"view{i:02d}.png"), img)
        return folder
    board = Board((9, 6), 25.0, margin=1.0)
    blur = FOCUS_BLUR_PX if truth.defect == "focus error" else BLUR_PX
    views = render_calibration_set(n_views, camera=truth.camera, board=board, seed=seed, blur_sigma=blur,
                                   noise_sigma=NOISE_LEVELS, max_tilt_deg=45.0)
    for v in views:
        cv2.imwrite(str(folder / f"{v.name}.png"), v.image)
    return folder


def render_fleet(root: str | Path, fleet: list[FleetTruth], *, n_views: int = 8, seed: int = 0,
                 jobs: int = 1) -> list[Path]:
    """Write ``root/<camera>/viewNN.png`` for every camera of `fleet` (seeded per camera)."""
    root = Path(root)
    items = [(t, root / t.name, n_views, seed * 1000 + i) for i, t in enumerate(fleet)]
    return parallel_map(_render_camera, items, jobs=jobs, progress=False, desc="render", unit="camera")
