"""Orchestration of a rig run: one folder per camera -> paired observations -> rig -> files.

:func:`run_rig_calibration` is :func:`calib.pipeline.run_calibration` for
several cameras, built from the same per-camera steps (detect a folder, check
it, calibrate it, write its files into ``out/<camera>/``), plus:

* pairing: the frames of the cameras are matched by the last run of digits
  in the file name (``left07.jpg`` and ``right07.png`` are frame 7) or, with
  ``pair_by="order"``, by position in each folder's sorted list of images;
  the observations' ``frame`` is that key;
* the rig solve (:func:`calib.calibrate.rig.calibrate_rig`);
* the rig's files, written in the same staging folder and published with the
  cameras' files, so an error leaves the output folder as it was:
  ``stereo.yaml`` (two cameras), ``rig.yaml``, ``rig.json``, a
  ``corners.vnl`` of every camera (file names ``<camera>/<image>``) and, with
  the ``ros-yaml`` format and two cameras, ``left.yaml`` / ``right.yaml``
  camera_info files with the rectification.
"""

from __future__ import annotations

import logging
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Sequence

import numpy as np

from calib.calibrate.result import CalibrationResult
from calib.calibrate.rig import RigResult, calibrate_rig, epipolar_errors_px, stereo_rectify
from calib.config import CAMERA_NAME_RE, UNITS_TO_MM, Config
from calib.errors import InputError
from calib.io.run_folder import CAMERA_FILES, publish_run, staged_run
from calib.observations import Board, ImageRecord, Observations
from calib.pipeline import (
    RunResult,
    calibrate_records,
    check_found,
    check_jobs,
    detect_folder,
    mark_records,
    weights_by_image,
    write_camera_files,
)

__all__ = ["PAIR_BY", "RIG_NAMES", "RigRun", "check_pair_by", "frame_keys", "run_rig_calibration"]

log = logging.getLogger("calib")

PAIR_BY = ("number", "order")
"""How frames pair across cameras: the last run of digits in the file name, or sorted position."""

RIG_NAMES = {
    "stereo": "stereo.yaml",
    "rig": "rig.yaml",
    "rig-json": "rig.json",
    "corners-vnl": "corners.vnl",
    "ros-left": "left.yaml",
    "ros-right": "right.yaml",
}

_DIGITS = re.compile(r"(\d+)(?!.*\d)")


def frame_keys(names: Sequence[str], *, pair_by: str = "number", folder: str | Path = "") -> list[str]:
    """The frame key of each image name, shared by the images of one instant across cameras.

    Parameters
    ----------
    names : sequence of str
        One camera's image file names, in sorted order.
    pair_by : {"number", "order"}
        ``number``: the last run of digits in the name, as an integer
        (``left07.jpg`` -> ``"7"``); ``order``: the position in `names`.
    folder : str or Path
        The camera's folder, for messages.

    Returns
    -------
    list of str

    Raises
    ------
    InputError
        A name without digits, or two names with the same number.

    Examples
    --------
    >>> frame_keys(["left01.jpg", "left02.jpg", "left10.jpg"])
    ['1', '2', '10']
    >>> frame_keys(["a.png", "b.png"], pair_by="order")
    ['0', '1']
    """
    if pair_by not in PAIR_BY:
        raise ValueError(f"pair_by must be one of {', '.join(PAIR_BY)}; got {pair_by!r}")
    if pair_by == "order":
        return [str(i) for i in range(len(names))]
    keys = []
    seen: dict[str, str] = {}
    for name in names:
        m = _DIGITS.search(Path(name).stem)
        if m is None:
            raise InputError(f"{Path(folder) / name}: no frame number in the file name to pair it by; "
                             "name the images with their frame number (left07.jpg) or use --pair-by order")
        key = str(int(m.group(1)))
        if key in seen:
            raise InputError(f"{folder}: {seen[key]} and {name} have the same frame number {key}; "
                             "use --pair-by order, or rename them")
        seen[key] = name
        keys.append(key)
    return keys


@dataclass
class RigRun:
    """Everything a rig run produced.

    Attributes
    ----------
    config : Config
    runs : dict of str to RunResult
        Each camera's run (its records, its calibration, its files).
    rig : RigResult
    epipolar_px : dict of str to dict of str to float
        For every camera but the first, per frame key, the RMS epipolar
        error of the corners after rectification, pixels
        (:func:`calib.calibrate.rig.epipolar_errors_px`).
    out_dir : Path or None
    files : dict
        Format -> written path (the rig's own files).
    timings_s : dict
    report_error : str
    """

    config: Config
    runs: dict[str, RunResult]
    rig: RigResult
    epipolar_px: dict[str, dict[str, float]]
    out_dir: Path | None = None
    files: dict[str, Path] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    report_error: str = ""

    @property
    def observations(self) -> Observations:
        """Every camera's observations (frames are the pairing keys)."""
        return Observations(Board.from_config(self.config.board),
                            [v for run in self.runs.values() for v in run.observations])

    def to_record(self, command: str = "run") -> dict[str, Any]:
        """rig.json: the cameras (name, folder, run.json), the rig, the epipolar errors per frame."""
        from calib import __version__

        return {
            "calib_version": __version__,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "command": command,
            "config": self.config.to_dict(),
            "cameras": [{"name": name, "image_folder": str(run.image_dir.resolve()),
                         "run_json": f"{name}/run.json",
                         "frames": {r.name: r.observation.frame for r in run.records if r.observation is not None}}
                        for name, run in self.runs.items()],
            "rig": self.rig.to_dict(),
            "epipolar_px": self.epipolar_px,
            "timings_s": dict(self.timings_s),
        }

    def summary(self) -> str:
        """A few lines for the terminal: each camera, then each pair's baseline and rotation."""
        lines = []
        unit = self.rig.unit
        for name, run in self.runs.items():
            c = run.calibration
            lines.append(f"[{name}] {run.image_dir}: {run.count('used')} used, {run.count('rejected')} rejected, "
                         f"{run.count('no board')} no board; RMS {c.rms_px:.3f} px; "
                         f"fx {c.value_of('fx'):.2f} fy {c.value_of('fy'):.2f} "
                         f"cx {c.value_of('cx'):.2f} cy {c.value_of('cy'):.2f} px")
        for name in self.rig.cameras[1:]:
            b, sb = self.rig.baseline(name)
            a, sa = self.rig.rotation_deg(name)
            p = self.rig.pairs[name]
            t = self.rig.T(name)
            ep = list(self.epipolar_px.get(name, {}).values())
            lines.append(f"{self.rig.cameras[0]} -> {name} ({self.rig.backend}): baseline {b:.3f} +- {sb:.3f} {unit}, "
                         f"T = [{t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}] {unit}, rotation {a:.4f} +- {sa:.4f} deg; "
                         f"{len(p.frames)} shared frames, RMS {p.rms_px:.3f} px"
                         + (f", epipolar RMS {float(np.sqrt(np.mean(np.square(ep)))):.3f} px" if ep else ""))
            for f, reason in p.rejected.items():
                lines.append(f"  frame {f} left out of the pair solve: {reason}")
        for path in self.files.values():
            lines.append(f"wrote {path}")
        for run in self.runs.values():
            for path in run.files.values():
                lines.append(f"wrote {path}")
        if self.report_error:
            lines.append(f"report not written: {self.report_error}")
        return "\n".join(lines)


def _warn_unpaired(records: dict[str, list[ImageRecord]], backend: str) -> None:
    keys = {cam: {r.observation.frame for r in recs if r.observation is not None} for cam, recs in records.items()}
    for cam, recs in records.items():
        others = set().union(*(k for c, k in keys.items() if c != cam))
        for r in recs:
            if r.observation is not None and r.observation.frame not in others:
                use = "used by the mrcal joint solve only" if backend == "mrcal" else \
                    "used for this camera's own calibration only"
                log.warning("%s: frame %s has the board in this camera only (%s)", r.path, r.observation.frame, use)


def run_rig_calibration(
    cameras: Sequence[tuple[str, str | Path]],
    config: Config,
    *,
    out_dir: str | Path | None = None,
    jobs: int = 1,
    progress: bool = False,
    pair_by: Literal["number", "order"] = "number",
) -> RigRun:
    """Calibrate a rig of cameras from one folder of images per camera.

    Parameters
    ----------
    cameras : sequence of (name, folder)
        Two or more cameras; the first is the reference of the rig.
    config : Config
        The same board, detector and calibration settings for every camera.
    out_dir : str or Path, optional
        Output folder; nothing is written if None.
    jobs : int
        Worker processes for detection.
    progress : bool
        Progress bar on stderr.
    pair_by : {"number", "order"}
        How frames pair across cameras (:func:`frame_keys`).

    Returns
    -------
    RigRun

    Raises
    ------
    ValueError
        Fewer than two cameras, or two with the same name.
    InputError
        A folder missing, empty, unreadable, or with file names that do not pair.
    ConfigError
        A folder in which no image shows the board (naming the folder).
    CalibrationError
        A camera cannot be calibrated, or two cameras share fewer than three frames.
    """
    jobs = check_jobs(jobs)
    names = [str(n) for n, _ in cameras]
    if len(names) < 2:
        raise ValueError(f"a rig needs at least two cameras; got {len(names)}")
    if len(set(names)) != len(names):
        raise ValueError(f"camera names must differ; got {', '.join(names)}")
    bad = [n for n in names if not CAMERA_NAME_RE.fullmatch(n)]
    if bad:
        raise ValueError(f"camera names must be letters, digits, _ and -, starting with a letter or _; got {bad[0]!r}")
    t0 = time.perf_counter()
    detected = {}
    for name, folder in cameras:
        detected[name] = detect_folder(folder, config, jobs=jobs, progress=progress, camera=name)
    for name, (folder, records, _, _) in detected.items():
        check_found(folder, records, config)
        keys = frame_keys([r.name for r in records], pair_by=pair_by, folder=folder)
        for r, key in zip(records, keys):
            if r.observation is not None:
                r.observation.frame = key
    timings = {"detect": time.perf_counter() - t0}
    _warn_unpaired({n: d[1] for n, d in detected.items()}, config.calibration.backend)

    t0 = time.perf_counter()
    founds: dict[str, list[ImageRecord]] = {}
    mono: dict[str, CalibrationResult] = {}
    for name, (folder, records, _, _) in detected.items():
        founds[name], mono[name] = calibrate_records(folder, records, config)
    observations = Observations(Board.from_config(config.board),
                                [r.observation for n in names for r in founds[n] if r.observation is not None])
    rig = calibrate_rig(observations, config=config.calibration, mono=mono, unit=config.board.unit)
    for name in names:
        mark_records(founds[name], rig.mono[name])
    epipolar = {}
    if all(rig.lens(n).K is not None for n in names):
        epipolar = {n: epipolar_errors_px(rig, observations, n, frames=rig.pairs[n].frames) for n in names[1:]}
    timings["calibrate"] = time.perf_counter() - t0

    out = None if out_dir is None else Path(out_dir)
    runs = {name: RunResult(config, folder, None if out is None else out / name, records, image_size=size,
                            calibration=rig.mono[name], timings_s={})
            for name, (folder, records, size, _) in detected.items()}
    result = RigRun(config, runs, rig, epipolar, out_dir=out, timings_s=timings)
    if out is not None:
        t0 = time.perf_counter()
        _write_rig_outputs(result, out, founds)
        timings["write"] = time.perf_counter() - t0
    return result


def _write_rig_outputs(result: RigRun, out_dir: Path, founds: dict[str, list[ImageRecord]]) -> None:
    from calib.io.corners_vnl import write_corners_vnl
    from calib.io.rig_yaml import write_rig_yaml, write_stereo_yaml
    from calib.io.ros_yaml import write_ros_yaml
    from calib.io.run_json import write_run_json

    config, rig = result.config, result.rig
    formats = config.formats
    pinhole = all(rig.lens(n).K is not None for n in rig.cameras)
    with staged_run(out_dir) as stage:
        per_camera: dict[str, dict[str, str]] = {}
        for name, run in result.runs.items():
            per_camera[name] = write_camera_files(stage, run, founds[name], prefix=f"{name}/", camera_name=name)
        names: dict[str, str] = {}
        write_rig_yaml(stage / RIG_NAMES["rig"], rig)  # a splined lens goes in with mrcal's intrinsics
        names["rig"] = RIG_NAMES["rig"]
        if pinhole and len(rig.cameras) == 2:
            second = rig.cameras[1]
            rect = stereo_rectify(rig, second)
            write_stereo_yaml(stage / RIG_NAMES["stereo"], rig, rect, camera=second)
            names["stereo"] = RIG_NAMES["stereo"]
            if "ros-yaml" in formats:
                to_m = UNITS_TO_MM[config.board.unit] / 1000.0  # ROS wants P's Tx in metres
                for side, cam, R_key, P_key in (("ros-left", rig.cameras[0], "R1", "P1"),
                                                ("ros-right", second, "R2", "P2")):
                    P = np.array(rect[P_key], dtype=np.float64)
                    P[:, 3] *= to_m
                    write_ros_yaml(stage / RIG_NAMES[side], rig.mono[cam], camera_name=cam,
                                   rectification=rect[R_key], projection=P)
                    names[side] = RIG_NAMES[side]
        if "corners-vnl" in formats:
            rows = []
            for name, run in result.runs.items():
                weights = weights_by_image(run.records)
                rows += [(f"{name}/{r.name}", r.corners if r.has_board else None, weights.get(r.name))
                         for r in run.records if r.image_size is not None]
            write_corners_vnl(stage / RIG_NAMES["corners-vnl"], rows)
            names["corners-vnl"] = RIG_NAMES["corners-vnl"]
        if "json" in formats:
            write_run_json(stage / RIG_NAMES["rig-json"], result.to_record("run"))
            names["rig-json"] = RIG_NAMES["rig-json"]
        publish_run(stage, out_dir, owned=CAMERA_FILES)
    for name, run in result.runs.items():
        run.files = {fmt: out_dir / path for fmt, path in per_camera[name].items()}
    result.files = {fmt: out_dir / path for fmt, path in names.items()}


def check_pair_by(value: str) -> Literal["number", "order"]:
    """`value` if it is one of :data:`PAIR_BY`; ValueError otherwise."""
    if value == "number":
        return "number"
    if value == "order":
        return "order"
    raise ValueError(f"pair_by must be one of {', '.join(PAIR_BY)}; got {value!r}")

