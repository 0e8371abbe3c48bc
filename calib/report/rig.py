"""The rig section of the report: baseline, rotation, epipolar error, a rectified pair.

:func:`build_rig_report` reads a rig run's folder (``rig.json``, each
camera's ``<camera>/run.json``, ``stereo.yaml``), builds each camera's own
report in ``<camera>/`` (:func:`calib.report.build.build_report`), and writes
``rig_report.html``, ``rig_report.md`` and ``rig_report.json`` with, for every
camera against the first:

* the baseline ``|T|`` and the rotation angle with their 1-sigma;
* the epipolar error per frame: the RMS over the frame's corners of the
  distance of each corner to its epipolar line, in rectified pixels
  (:func:`calib.calibrate.rig.epipolar_errors_px`), and its leave-one-frame-out
  version (:func:`calib.calibrate.rig.leave_one_frame_out`), the error a new
  frame can expect;
* with baselines, the same rig solve fed OpenCV's corners
  (``findChessboardCorners`` + ``cornerSubPix``, detected again on the same
  images), so the two corner sets compare through one solver;
* for two cameras, one frame rectified with ``stereo.yaml``
  (``cv2.initUndistortRectifyMap``) side by side with horizontal lines across
  both: a corner must sit on the same line in both images.
"""

from __future__ import annotations

import base64
import html
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from calib.calibrate.rig import calibrate_rig, epipolar_errors_px, leave_one_frame_out
from calib.config import Config
from calib.errors import InputError
from calib.observations import Board, Observation, Observations

__all__ = ["build_rig_report", "build_rig_report_or_reason", "load_rig_observations", "rectified_pair"]

log = logging.getLogger("calib")

RIG_JSON = "rig.json"


def load_rig_observations(out_dir: str | Path) -> tuple[dict[str, Any], Config, Observations]:
    """(rig.json, its config, every camera's observations keyed by frame) of a rig run folder.

    Raises
    ------
    InputError
        ``out_dir: no rig.json`` or a camera's run.json missing.
    """
    from calib.io.run_json import read_run_json

    out_dir = Path(out_dir)
    if not (out_dir / RIG_JSON).exists():
        raise InputError(f"{out_dir}: no {RIG_JSON} (not the folder of a rig run)")
    rig_doc = read_run_json(out_dir / RIG_JSON)
    config = Config.from_dict(rig_doc["config"], source=str(out_dir / RIG_JSON))
    board = Board.from_config(config.board)
    views = []
    for cam in rig_doc["cameras"]:
        path = out_dir / cam["run_json"]
        if not path.exists():
            raise InputError(f"{path}: missing; the rig run's camera {cam['name']!r} has no run.json")
        run = read_run_json(path)
        folder = Path(run["image_folder"])
        for img in run["images"]:
            if img.get("corners") is None or img["file"] not in cam["frames"]:
                continue
            q = np.array([[np.nan, np.nan] if c is None or c[0] is None else c for c in img["corners"]], dtype=float)
            s = np.array([np.nan if v is None else v for v in (img.get("sigma_px") or [None] * len(q))], dtype=float)
            views.append(Observation.full_view(cam["name"], cam["frames"][img["file"]], q, sigma_px=s,
                                               path=folder / img["file"], image_size=tuple(img["image_size"])))
    return rig_doc, config, Observations(board, views)


def rectified_pair(stereo_yaml: str | Path, left_image: str | Path, right_image: str | Path, *,
                   n_lines: int = 16) -> np.ndarray:
    """Both images of a frame rectified with ``stereo.yaml``, side by side, with horizontal lines.

    Parameters
    ----------
    stereo_yaml : str or Path
        The rig's stereo.yaml (M1 D1 R1 P1, M2 D2 R2 P2, image_width/height).
    left_image, right_image : str or Path
        Camera 1's and camera 2's image of the same frame.
    n_lines : int
        Horizontal lines drawn across both images.

    Returns
    -------
    (h, 2 w, 3) uint8 ndarray
        BGR image; each rectified image is (width, height) of stereo.yaml.
    """
    import cv2

    from calib._image import as_gray_uint8
    from calib.io.images import read_image
    from calib.io.opencv_yaml import read_opencv_yaml

    s = read_opencv_yaml(stereo_yaml)
    size = (int(s["image_width"]), int(s["image_height"]))
    halves = []
    for image, M, D, R, P in ((left_image, "M1", "D1", "R1", "P1"), (right_image, "M2", "D2", "R2", "P2")):
        gray = as_gray_uint8(read_image(image))
        mx, my = cv2.initUndistortRectifyMap(s[M], s[D], s[R], s[P], size, cv2.CV_32FC1)
        halves.append(cv2.cvtColor(cv2.remap(gray, mx, my, cv2.INTER_LINEAR), cv2.COLOR_GRAY2BGR))
    pair = np.concatenate(halves, axis=1)
    for k in range(1, n_lines + 1):
        y = int(round(k * size[1] / (n_lines + 1)))
        cv2.line(pair, (0, y), (pair.shape[1] - 1, y), (0, 200, 0) if k % 2 else (0, 0, 230), 1)
    return pair


def _rms(values) -> float:
    v = np.asarray(list(values), dtype=np.float64)
    return float(np.sqrt(np.mean(v ** 2))) if v.size else float("nan")


def _opencv_observations(observations: Observations, config: Config, jobs: int) -> Observations:
    """The same images' corners from OpenCV's findChessboardCorners + cornerSubPix, same frame keys."""
    import dataclasses

    from calib.pipeline import detect_images

    detector = dataclasses.replace(config.detector, method="opencv")
    views = []
    for cam in observations.cameras:
        obs = observations.of_camera(cam)
        paths = [o.path for o in obs if o.path is not None]
        records = detect_images(paths, config.board.pattern, detector, jobs=jobs, camera=cam)
        for o, rec in zip(obs, records):
            if rec.observation is not None:
                rec.observation.frame = o.frame
                views.append(rec.observation)
    return Observations(observations.board, views)


def _pair_numbers(observations: Observations, config, camera: str) -> dict[str, Any]:
    rig = calibrate_rig(observations, config=config)
    b, sb = rig.baseline(camera)
    a, sa = rig.rotation_deg(camera)
    frames = rig.pairs[camera].frames
    epi = epipolar_errors_px(rig, observations, camera, frames=frames)
    loo = leave_one_frame_out(observations, camera, config=config, frames=frames)
    return {"baseline": b, "baseline_std": sb, "rotation_deg": a, "rotation_std_deg": sa,
            "T": rig.T(camera).tolist(), "pair_rms_px": rig.pairs[camera].rms_px, "n_frames": len(frames),
            "epipolar_px": epi, "epipolar_rms_px": _rms(epi.values()),
            "loo_epipolar_px": loo, "loo_epipolar_rms_px": _rms(loo.values())}


def build_rig_report(out_dir: str | Path, *, baselines: bool = True, detect: bool = True, jobs: int | None = None,
                     progress: bool = False) -> dict[str, Path]:
    """Write each camera's report and ``rig_report.{html,md,json}`` for a rig run folder.

    Parameters
    ----------
    out_dir : str or Path
        A folder written by a rig run (``calib run --images A --images B``).
    baselines : bool
        Also solve the rig with OpenCV's corners (detected again on the images).
    detect : bool
        Passed to each camera's :func:`calib.report.build.build_report`.
    jobs : int, optional
        Worker processes.
    progress : bool

    Returns
    -------
    dict
        ``html``, ``md``, ``json`` -> path.
    """
    from calib.io.atomic import atomic_open, atomic_path
    from calib.parallel import default_jobs
    from calib.report.build import build_report_or_reason

    out_dir = Path(out_dir)
    jobs = default_jobs() if jobs is None else int(jobs)
    rig_doc, config, observations = load_rig_observations(out_dir)
    camera_reports = {}
    for cam in rig_doc["cameras"]:
        reason = build_report_or_reason(out_dir / cam["name"], baselines=baselines, detect=detect, jobs=jobs,
                                        progress=progress)
        camera_reports[cam["name"]] = reason or f"{cam['name']}/report.html"
    cameras = observations.cameras
    section: dict[str, Any] = {"unit": config.board.unit, "backend": config.calibration.backend,
                               "reference": cameras[0], "pairs": {}, "camera_reports": camera_reports}
    opencv_obs = _opencv_observations(observations, config, jobs) if baselines else None
    for cam in cameras[1:]:
        entry: dict[str, Any] = {"calib": _pair_numbers(observations, config.calibration, cam)}
        if opencv_obs is not None:
            try:
                entry["opencv"] = _pair_numbers(opencv_obs, config.calibration, cam)
            except Exception as exc:  # noqa: BLE001 - a baseline that cannot be solved is reported, not raised
                entry["opencv_error"] = f"{type(exc).__name__}: {exc}"
        section["pairs"][cam] = entry
    figure = None
    if len(cameras) == 2 and (out_dir / "stereo.yaml").exists():
        frames = section["pairs"][cameras[1]]["calib"]["epipolar_px"]
        if frames:
            f = next(iter(frames))
            o0, o1 = observations.get(cameras[0], f), observations.get(cameras[1], f)
            if o0 is not None and o1 is not None and o0.path is not None and o1.path is not None:
                import cv2

                pair = rectified_pair(out_dir / "stereo.yaml", o0.path, o1.path)
                figure = out_dir / "rig-figures" / "rectified.png"
                figure.parent.mkdir(exist_ok=True)
                with atomic_path(figure) as tmp:
                    cv2.imwrite(str(tmp), pair)
                section["rectified_frame"] = {"frame": f, "left": o0.path.name, "right": o1.path.name,
                                              "figure": "rig-figures/rectified.png"}
    files = {"json": out_dir / "rig_report.json", "md": out_dir / "rig_report.md", "html": out_dir / "rig_report.html"}
    from calib.io.run_json import to_jsonable

    with atomic_open(files["json"]) as fh:
        fh.write(json.dumps(to_jsonable(section), indent=1) + "\n")
    md = render_rig_markdown(section)
    with atomic_open(files["md"]) as fh:
        fh.write(md)
    with atomic_open(files["html"]) as fh:
        fh.write(render_rig_html(section, figure))
    return files


def build_rig_report_or_reason(out_dir: str | Path, **options) -> str:
    """:func:`build_rig_report`; why it failed (logged as a warning), or ""."""
    try:
        build_rig_report(out_dir, **options)
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # noqa: BLE001 - the report never fails a finished calibration
        log.warning("%s: rig report failed: %s: %s", out_dir, type(exc).__name__, exc)
        return f"{type(exc).__name__}: {exc}"
    return ""


def _rows(section: dict[str, Any]) -> list[tuple[str, list[list[str]]]]:
    unit = section["unit"]
    tables = []
    for cam, entry in section["pairs"].items():
        head = ["", "baseline", "rotation", "pair RMS", "epipolar RMS", "leave-one-frame-out epipolar RMS", "frames"]
        rows = [head]
        for label in ("calib", "opencv"):
            n = entry.get(label)
            if n is None:
                continue
            rows.append([f"{label} corners", f"{n['baseline']:.3f} ± {n['baseline_std']:.3f} {unit}",
                         f"{n['rotation_deg']:.4f} ± {n['rotation_std_deg']:.4f} deg", f"{n['pair_rms_px']:.3f} px",
                         f"{n['epipolar_rms_px']:.4f} px", f"{n['loo_epipolar_rms_px']:.4f} px", str(n["n_frames"])])
        tables.append((f"{section['reference']} → {cam}", rows))
        frames = list(entry["calib"]["epipolar_px"])
        per = [["frame", "epipolar (calib)", "held out (calib)"] + (["epipolar (opencv)", "held out (opencv)"]
                                                                    if "opencv" in entry else [])]
        for f in frames:
            row = [f, f"{entry['calib']['epipolar_px'][f]:.4f}",
                   f"{entry['calib']['loo_epipolar_px'].get(f, float('nan')):.4f}"]
            if "opencv" in entry:
                row += [f"{entry['opencv']['epipolar_px'].get(f, float('nan')):.4f}",
                        f"{entry['opencv']['loo_epipolar_px'].get(f, float('nan')):.4f}"]
            per.append(row)
        tables.append((f"{section['reference']} → {cam}: epipolar error per frame (px)", per))
    return tables


_EXPLAIN = ("Baseline = |T|, the distance between the optical centres; rotation = the angle of R; ± is the 1-sigma "
            "from the solve's covariance. Epipolar error: RMS over a frame's corners of the distance, in "
            "rectified pixels, between a corner and the epipolar line of its match in the reference camera; "
            "held out = the same with the rig solved without that frame (the error a new frame can expect).")


def render_rig_markdown(section: dict[str, Any]) -> str:
    """The rig section as Markdown."""
    lines = ["# Rig", "", _EXPLAIN, ""]
    for title, rows in _rows(section):
        lines += [f"## {title}", "", "| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
        lines += ["| " + " | ".join(r) + " |" for r in rows[1:]]
        lines.append("")
    rect = section.get("rectified_frame")
    if rect:
        lines += [f"## Rectified frame {rect['frame']} ({rect['left']}, {rect['right']})", "",
                  f"![rectified pair]({rect['figure']})", ""]
    lines += ["Per-camera reports: " + ", ".join(f"{c}: {r}" for c, r in section["camera_reports"].items()), ""]
    return "\n".join(lines)


def render_rig_html(section: dict[str, Any], figure: Path | None) -> str:
    """The rig section as one self-contained HTML page (the figure inlined)."""
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>calib rig report</title>",
             "<style>body{font-family:sans-serif;max-width:1400px;margin:auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}</style></head><body>",
             "<h1>Rig</h1>", f"<p>{html.escape(_EXPLAIN)}</p>"]
    for title, rows in _rows(section):
        parts.append(f"<h2>{html.escape(title)}</h2><table>")
        parts.append("<tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in rows[0]) + "</tr>")
        parts += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows[1:]]
        parts.append("</table>")
    rect = section.get("rectified_frame")
    if rect and figure is not None and figure.exists():
        data = base64.b64encode(figure.read_bytes()).decode("ascii")
        parts.append(f"<h2>Rectified frame {html.escape(rect['frame'])} ({html.escape(rect['left'])}, "
                     f"{html.escape(rect['right'])})</h2><p>Each line must cross the same board corners in both "
                     f"images.</p><img style='max-width:100%' src='data:image/png;base64,{data}'>")
    links = ", ".join(f"<a href='{html.escape(r)}'>{html.escape(c)}</a>" if r.endswith(".html")
                      else f"{html.escape(c)}: {html.escape(r)}" for c, r in section["camera_reports"].items())
    parts.append(f"<p>Per-camera reports: {links}</p></body></html>\n")
    return "".join(parts)
