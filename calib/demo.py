"""``calib demo``: a synthetic calibration set with known truth, calibrated end to end.

Renders views of a 9x6 board (25 mm squares) with the renderer's exact
ground truth (:mod:`calib.synth`), runs the pipeline on them, builds the
report (which compares with the truth and the Cramér–Rao bound), and
compares the recovered intrinsics with the true ones.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calib.config import parse_config
from calib.parallel import parallel_map
from calib.pipeline import RunResult, check_jobs, run_calibration
from calib.report.build import build_report_or_reason
from calib.report.truth import compare_to_truth

__all__ = ["DemoResult", "demo_camera", "demo_poses", "render_view", "run_demo"]


@dataclass
class DemoResult:
    """A synthetic run with known truth.

    Attributes
    ----------
    run : RunResult
    camera : calib.synth.Camera
        The true camera.
    comparison : list of (name, true, recovered, std)
        fx, fy, cx, cy (px) and the distortion coefficients.
    projection_error_px : dict
        ``rms`` and ``max`` over the image of |q_recovered - q_true| for the
        same camera-frame ray, in pixels.
    """

    run: RunResult
    camera: Any
    comparison: list[tuple[str, float, float, float]]
    projection_error_px: dict[str, float]

    def summary(self) -> str:
        lines = [self.run.summary(), "", f"{'':4s}{'true':>12s}{'recovered':>12s}{'1-sigma':>10s}{'error':>10s}"]
        for name, true, got, std in self.comparison:
            d = 4 if name in ("fx", "fy", "cx", "cy") else 6  # px, or unitless coefficients
            lines.append(f"{name:4s}{true:12.{d}f}{got:12.{d}f}{std:10.{d}f}{got - true:+10.{d}f}")
        p = self.projection_error_px
        lines.append(f"projection error over the image: RMS {p['rms']:.4f} px, max {p['max']:.4f} px")
        return "\n".join(lines)


def demo_poses(n_views: int, camera, board, seed: int, blur_sigma: float):
    """Board poses spread over the image (centre, corners, sides), tilted up to 45 degrees."""
    from calib.synth import board_in_view, pose_looking_at

    rng = np.random.default_rng(seed)
    w, h = camera.image_size
    cols, _ = board.pattern_size
    width_board = board.square_size * (cols + 1 + 2 * board.margin)
    anchors = np.array([[0, 0], [-1, -1], [1, -1], [-1, 1], [1, 1], [0, -1], [0, 1], [-1, 0], [1, 0]], float)
    order = np.concatenate([rng.permutation(len(anchors)) for _ in range(n_views // len(anchors) + 1)])
    poses = []
    for i in range(n_views):
        for attempt in range(300):
            shrink = 0.985**attempt
            fill = rng.uniform(0.35, 0.6) * shrink
            distance = camera.K[0, 0] * width_board / (fill * w)
            shift = anchors[order[i]] * np.array([0.5 * w, 0.5 * h]) * (1.0 - fill) * shrink
            rvec, tvec = pose_looking_at(board, camera, distance=distance, tilt_deg=rng.uniform(5.0, 45.0),
                                         tilt_axis_deg=rng.uniform(0.0, 180.0), roll_deg=rng.uniform(-20, 20),
                                         shift_px=tuple(shift))
            if board_in_view(board, camera, rvec, tvec, clearance_px=4.0 * blur_sigma + 3.0):
                break
        else:  # pragma: no cover - the shrinking schedule ends at a small centred board
            raise RuntimeError("could not place the board in the image")
        poses.append((rvec, tvec))
    return poses


def render_view(camera, rvec, tvec, board, blur_sigma, noise_sigma, seed, index, path):
    from calib.io.atomic import atomic_path
    from calib.synth import render_board

    import cv2

    view = render_board(camera, rvec, tvec, board, blur_sigma=blur_sigma, noise_sigma=noise_sigma,
                        rng=np.random.default_rng([seed, index]))
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), view.image):
            raise OSError(f"{path}: could not write the image")
    return path


def demo_camera():
    """The demo's true camera: 1280x960, 80 deg field of view, barrel distortion, fx != fy, cx, cy off centre."""
    from calib.synth import Camera

    return Camera.from_fov((1280, 960), 80.0, dist=(-0.30, 0.09, 3e-4, -2e-4, -0.01), fx_over_fy=1.01,
                           principal_offset=(3.7, -2.6))


def run_demo(
    out_dir: str | Path,
    *,
    n_views: int = 20,
    jobs: int = 1,
    backend: str | None = None,
    method: str | None = None,
    seed: int = 0,
    blur_sigma: float = 1.0,
    noise_sigma: float = 2.0,
    progress: bool = False,
    report: bool = True,
) -> DemoResult:
    """Render a synthetic calibration set with known truth and calibrate it.

    Parameters
    ----------
    out_dir : str or Path
        The images go to ``out_dir/images``, the run's files to `out_dir`.
    n_views : int
        Number of views (>= 3).
    jobs : int
        Worker processes, for rendering and detection.
    backend, method : str, optional
        Override the calibration backend and the detector method.
    seed : int
        Seed of the poses and the noise.
    blur_sigma : float
        Optical blur, in pixels (Gaussian sigma).
    noise_sigma : float
        Image noise, in 8-bit grey levels.
    progress : bool
        Progress bars on stderr.
    report : bool
        Build the report (with the baselines, the truth and the bound).

    Returns
    -------
    DemoResult
    """
    from calib.synth import Board

    jobs = check_jobs(jobs)
    if isinstance(n_views, bool) or not isinstance(n_views, int) or n_views < 3:
        raise ValueError(f"n_views must be an integer >= 3; got {n_views!r}")
    out_dir = Path(out_dir)
    image_dir = out_dir / "images"
    image_dir.mkdir(parents=True, exist_ok=True)
    camera = demo_camera()
    board = Board((9, 6), 25.0, margin=1.0)
    poses = demo_poses(n_views, camera, board, seed, blur_sigma)
    items = [(camera, rvec, tvec, board, blur_sigma, noise_sigma, seed, i, image_dir / f"view{i:02d}.png")
             for i, (rvec, tvec) in enumerate(poses)]
    t0 = time.perf_counter()
    parallel_map(render_view, items, jobs=jobs, progress=progress, desc="render", unit="image")
    t_render = time.perf_counter() - t0

    raw: dict[str, Any] = {"board": {"pattern": [9, 6], "square_size": "25 mm"},
                           "calibration": {"coefficients": 5}}
    if backend == "mrcal":
        raw["calibration"]["backend"] = "mrcal"
    config = parse_config(raw, overrides={"detector.method": method})
    from calib.report.truth import write_truth  # the report's error against the truth and the bound

    write_truth(out_dir / "truth.json", camera, board, poses, [item[-1].name for item in items],
                blur_sigma=blur_sigma, noise_sigma=noise_sigma)
    run = run_calibration(image_dir, config, out_dir=out_dir, jobs=jobs, progress=progress)
    if report and "report" in config.formats:
        t0 = time.perf_counter()
        run.report_error = build_report_or_reason(out_dir, jobs=jobs, progress=progress)
        run.timings_s["report"] = time.perf_counter() - t0
        if not run.report_error and (out_dir / "report.html").is_file():
            run.files["report"] = out_dir / "report.html"
    run.timings_s = {"render": t_render, **run.timings_s}
    c = run.calibration
    K = camera.K
    truth = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}
    truth.update(zip(("k1", "k2", "p1", "p2", "k3"), camera.dist_cv[:5]))
    comparison = [(name, float(v), c.value_of(name), c.std_of(name)) for name, v in truth.items()]
    return DemoResult(run, camera, comparison, compare_to_truth(c, camera))
