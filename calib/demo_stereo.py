"""``calib demo --stereo``: a synthetic two-camera rig with known truth, calibrated end to end.

Two cameras of different intrinsics and distortion, camera 1 about 12 cm to
the right of camera 0 and turned by a few degrees, look at a 9x6 board
(25 mm squares) in poses where both see all of it; the renderer
(:mod:`calib.synth`) writes ``left/`` and ``right/`` images with exact truth,
:func:`calib.rig.run_rig_calibration` solves the rig, and the recovered R, T
and intrinsics are compared with the true ones.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.config import parse_config
from calib.parallel import parallel_map
from calib.pipeline import check_jobs
from calib.rig import RigRun, run_rig_calibration

__all__ = ["StereoDemoResult", "StereoTruth", "demo_rig", "rig_errors", "render_rig", "rig_poses", "rotation_angle_rad",
           "run_stereo_demo"]


@dataclass(frozen=True)
class StereoTruth:
    """The true rig.

    Attributes
    ----------
    cameras : (calib.synth.Camera, calib.synth.Camera)
        Camera 0 (left, the reference) and camera 1 (right).
    rt_10 : (6,) float64 ndarray
        To camera 1 from camera 0 (rvec, tvec in mm): ``p_1 = R p_0 + t``.
    """

    cameras: tuple[Any, Any]
    rt_10: NDArray[np.float64]

    @property
    def R(self) -> NDArray[np.float64]:  # noqa: N802 - OpenCV's name
        import cv2

        return np.asarray(cv2.Rodrigues(self.rt_10[:3].reshape(3, 1))[0], dtype=np.float64)

    @property
    def T(self) -> NDArray[np.float64]:  # noqa: N802 - OpenCV's name
        return self.rt_10[3:].copy()


def demo_rig() -> StereoTruth:
    """Two 960x720 cameras (66 and 62 deg fields of view, different distortion), 120 mm apart, turned 3 deg."""
    from calib.synth import Camera

    left = Camera.from_fov((960, 720), 66.0, dist=(-0.28, 0.09, 4e-4, -2e-4, -0.01), fx_over_fy=1.004,
                           principal_offset=(4.1, -3.3))
    right = Camera.from_fov((960, 720), 62.0, dist=(-0.22, 0.06, -3e-4, 3e-4, -0.005), fx_over_fy=0.997,
                            principal_offset=(-5.2, 2.7))
    r = np.radians([0.6, -3.0, 0.4])
    # camera 1's centre sits at C = (120, 1, -2) mm in camera 0's frame: t = -R C
    import cv2

    R, _ = cv2.Rodrigues(r.reshape(3, 1))
    t = -R @ np.array([120.0, 1.0, -2.0])
    return StereoTruth((left, right), np.concatenate([r, t]))


def rig_poses(truth: StereoTruth, board, n_frames: int, seed: int, *, clearance_px: float = 8.0
              ) -> list[tuple[NDArray, NDArray]]:
    """Board poses ``rt_cam0_board`` spread over the images, tilted up to 40 deg, fully in view of both cameras."""
    import cv2

    from calib.synth import board_in_view, pose_looking_at

    rng = np.random.default_rng(seed)
    cam0, cam1 = truth.cameras
    w, h = cam0.image_size
    width_board = board.square_size * (board.pattern_size[0] + 1 + 2 * board.margin)
    r10, t10 = truth.rt_10[:3].reshape(3, 1), truth.rt_10[3:].reshape(3, 1)
    poses: list[tuple[NDArray, NDArray]] = []
    while len(poses) < n_frames:
        for _ in range(500):
            fill = rng.uniform(0.3, 0.5)
            distance = cam0.K[0, 0] * width_board / (fill * w)
            shift = (rng.uniform(-0.25, 0.15) * w, rng.uniform(-0.25, 0.25) * h)
            rvec, tvec = pose_looking_at(board, cam0, distance=distance, tilt_deg=rng.uniform(5.0, 40.0),
                                         tilt_axis_deg=rng.uniform(0.0, 180.0), roll_deg=rng.uniform(-20, 20),
                                         shift_px=shift)
            r1, t1 = cv2.composeRT(rvec.reshape(3, 1), tvec.reshape(3, 1), r10, t10)[:2]
            if (board_in_view(board, cam0, rvec, tvec, clearance_px=clearance_px)
                    and board_in_view(board, cam1, r1.ravel(), t1.ravel(), clearance_px=clearance_px)):
                poses.append((np.asarray(rvec, float).ravel(), np.asarray(tvec, float).ravel()))
                break
        else:  # pragma: no cover - the ranges above always leave room
            raise RuntimeError("could not place the board in view of both cameras")
    return poses


def _render(camera, rvec, tvec, board, blur_sigma, noise_sigma, seed, path) -> Path:
    import cv2

    from calib.io.atomic import atomic_path
    from calib.synth import render_board

    view = render_board(camera, rvec, tvec, board, blur_sigma=blur_sigma, noise_sigma=noise_sigma,
                        rng=np.random.default_rng(seed))
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), view.image):
            raise OSError(f"{path}: could not write the image")
    return path


def render_rig(out_dir: str | Path, truth: StereoTruth, board, poses, *, seed: int = 0, blur_sigma: float = 1.0,
               noise_sigma: float = 2.0, jobs: int = 1, progress: bool = False) -> tuple[Path, Path]:
    """Render every pose in both cameras to ``out_dir/left/leftNN.png`` and ``out_dir/right/rightNN.png``.

    Returns
    -------
    (Path, Path)
        The left and right folders.
    """
    import cv2

    out_dir = Path(out_dir)
    folders = (out_dir / "left", out_dir / "right")
    for f in folders:
        f.mkdir(parents=True, exist_ok=True)
    r10, t10 = truth.rt_10[:3].reshape(3, 1), truth.rt_10[3:].reshape(3, 1)
    items = []
    for i, (rvec, tvec) in enumerate(poses):
        r1, t1 = cv2.composeRT(rvec.reshape(3, 1), tvec.reshape(3, 1), r10, t10)[:2]
        for c, (name, rv, tv) in enumerate((("left", rvec, tvec), ("right", r1.ravel(), t1.ravel()))):
            items.append((truth.cameras[c], rv, tv, board, blur_sigma, noise_sigma, [seed, i, c],
                          folders[c] / f"{name}{i:02d}.png"))
    parallel_map(_render, items, jobs=jobs, progress=progress, desc="render", unit="image")
    return folders


def rotation_angle_rad(R_a: NDArray, R_b: NDArray) -> float:
    """Angle of the rotation ``R_a R_b^T``, radians, accurate for tiny angles.

    ``|R_a - R_b|_F = 2 sqrt(2) sin(theta / 2)``; unlike ``cv2.Rodrigues``,
    which returns a zero vector below about 1e-5 rad (2 arc-seconds), this
    keeps full precision near zero.

    Examples
    --------
    >>> import cv2
    >>> R = cv2.Rodrigues(np.array([1e-7, 0.0, 0.0]))[0]
    >>> f"{rotation_angle_rad(R, np.eye(3)):.3e}"
    '1.000e-07'
    """
    d = float(np.linalg.norm(np.asarray(R_a) - np.asarray(R_b)))
    return 2.0 * math.asin(min(d / (2.0 * math.sqrt(2.0)), 1.0))


def rig_errors(run: RigRun, truth: StereoTruth) -> dict[str, float]:
    """Errors of the recovered rig against the truth.

    Returns
    -------
    dict
        ``T_mm``: |T - T_true| (mm); ``R_arcsec``: angle of ``R R_true^T``
        (arc-seconds); ``baseline_mm``: |T| - |T_true| (mm).
    """
    cam = run.rig.cameras[1]
    T, R = run.rig.T(cam), run.rig.R(cam)
    return {"T_mm": float(np.linalg.norm(T - truth.T)),
            "R_arcsec": rotation_angle_rad(R, truth.R) * 180.0 / math.pi * 3600.0,
            "baseline_mm": float(np.linalg.norm(T) - np.linalg.norm(truth.T))}


@dataclass
class StereoDemoResult:
    """A synthetic rig run with its truth."""

    run: RigRun
    truth: StereoTruth
    errors: dict[str, float]

    def summary(self) -> str:
        rig = self.run.rig
        cam = rig.cameras[1]
        lines = [self.run.summary(), "", f"{'':10s}{'true':>12s}{'recovered':>12s}{'1-sigma':>10s}{'error':>10s}"]
        T, std = rig.T(cam), rig.rt_std[1]
        for k, name in enumerate(("Tx mm", "Ty mm", "Tz mm")):
            lines.append(f"{name:10s}{self.truth.T[k]:12.4f}{T[k]:12.4f}{std[3 + k]:10.4f}{T[k] - self.truth.T[k]:+10.4f}")
        r_true, r = np.degrees(self.truth.rt_10[:3]), np.degrees(rig.rt_cam_ref[1, :3])
        for k, name in enumerate(("rx deg", "ry deg", "rz deg")):
            lines.append(f"{name:10s}{r_true[k]:12.5f}{r[k]:12.5f}{np.degrees(std[k]):10.5f}{r[k] - r_true[k]:+10.5f}")
        for c, name in enumerate(rig.cameras):
            K, res = self.truth.cameras[c].K, rig.mono[name]
            for p, v in (("fx", K[0, 0]), ("fy", K[1, 1]), ("cx", K[0, 2]), ("cy", K[1, 2])):
                lines.append(f"{name + ' ' + p:10s}{v:12.4f}{res.value_of(p):12.4f}{res.std_of(p):10.4f}"
                             f"{res.value_of(p) - v:+10.4f}")
        e = self.errors
        lines.append(f"error of T: {e['T_mm']:.4f} mm; of R: {e['R_arcsec']:.2f} arcsec; "
                     f"of the baseline: {e['baseline_mm']:+.4f} mm")
        return "\n".join(lines)


def run_stereo_demo(out_dir: str | Path, *, n_frames: int = 16, jobs: int = 1, backend: str | None = None,
                    method: str | None = None, seed: int = 0, progress: bool = False, report: bool = True
                    ) -> StereoDemoResult:
    """Render the demo rig (:func:`demo_rig`), calibrate it and compare with the truth.

    Parameters
    ----------
    out_dir : str or Path
        Images go to ``out_dir/images/{left,right}``, the run's files to `out_dir`.
    n_frames : int
        Frames (>= 3), each seen by both cameras.
    jobs, backend, method, seed, progress, report
        As for :func:`calib.demo.run_demo`.

    Returns
    -------
    StereoDemoResult
    """
    from calib.synth import Board

    jobs = check_jobs(jobs)
    if isinstance(n_frames, bool) or not isinstance(n_frames, int) or n_frames < 3:
        raise ValueError(f"n_frames must be an integer >= 3; got {n_frames!r}")
    out_dir = Path(out_dir)
    truth = demo_rig()
    board = Board((9, 6), 25.0, margin=1.0)
    poses = rig_poses(truth, board, n_frames, seed)
    t0 = time.perf_counter()
    left, right = render_rig(out_dir / "images", truth, board, poses, seed=seed, jobs=jobs, progress=progress)
    t_render = time.perf_counter() - t0
    raw: dict[str, Any] = {"board": {"pattern": [9, 6], "square_size": "25 mm"}, "calibration": {"coefficients": 5}}
    if backend == "mrcal":
        raw["calibration"]["backend"] = "mrcal"
    config = parse_config(raw, overrides={"detector.method": method})
    (out_dir / "rig_truth.json").write_text(json.dumps({
        "rt_10": truth.rt_10.tolist(),
        "cameras": [{"K": c.K.tolist(), "dist": c.dist.tolist(), "image_size": list(c.image_size)}
                    for c in truth.cameras]}, indent=1) + "\n")
    run = run_rig_calibration([("left", left), ("right", right)], config, out_dir=out_dir, jobs=jobs,
                              progress=progress)
    if report and "report" in config.formats:
        from calib.report import build_rig_report_or_reason

        t0 = time.perf_counter()
        run.report_error = build_rig_report_or_reason(out_dir, jobs=jobs, progress=progress)
        run.timings_s["report"] = time.perf_counter() - t0
    run.timings_s = {"render": t_render, **run.timings_s}
    return StereoDemoResult(run, truth, rig_errors(run, truth))
