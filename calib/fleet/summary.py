"""The fleet's numbers: one row per camera, outliers against the fleet, the usability verdicts.

Each row is read back from the camera's own files (run.json, and report.json
when the report was built), so a resumed camera and a fresh one are
summarised the same way.

Outliers
--------
For each intrinsic parameter ``x`` (fx, fy, cx, cy and each distortion
coefficient) over the cameras that calibrated, the robust z-score of camera
``i`` is ``z_i = (x_i - median(x)) / (1.4826 MAD(x))`` where MAD is the
median absolute deviation (1.4826 MAD is the standard deviation for a
normal fleet).  A camera is flagged for ``x`` when ``|z_i| > Z_THRESHOLD``
**and** its deviation from the median is more than ``OWN_SIGMAS`` of its own
reported 1-sigma (so a camera with a poor calibration is not flagged for
noise the fleet spread does not show).  With fewer than :data:`MIN_CAMERAS`
calibrated cameras no outliers are flagged.

Usability
---------
From the camera's report.json ``usability`` block (its ``level`` and
``text``) when present; otherwise by this module's rule: not usable when the
projection uncertainty at the worst image corner (run.json) exceeds
:data:`CORNER_LEVEL_PX`.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["CORNER_LEVEL_PX", "MIN_CAMERAS", "OWN_SIGMAS", "Z_THRESHOLD", "CameraRow", "Outlier",
           "camera_rows", "find_outliers", "fleet_csv", "rig_rows"]

Z_THRESHOLD = 5.0
"""|robust z| above which a parameter is an outlier.  Iglewicz and Hoaglin's 3.5 is for one test; a fleet
makes one per camera and parameter, and the MAD of ~20 cameras is itself uncertain (its 5th percentile is
0.57 of the true sigma): for 22 normal cameras and 9 parameters, 3.5 flags at least one in 59 % of fleets,
5.0 in 10 % (simulated), before the own-sigma condition, which removes most of those in the poorly
determined coefficients."""

OWN_SIGMAS = 3.0
"""...and its deviation from the fleet median must exceed this many of the camera's own 1-sigma."""

MIN_CAMERAS = 5
"""Fewest calibrated cameras for outlier flags (the median and MAD of fewer mean little)."""

CORNER_LEVEL_PX = 1.0
"""Fallback usability rule: not usable when the corner projection uncertainty (1-sigma) exceeds this, pixels."""

CORNERS = ("top-left", "top-right", "bottom-left", "bottom-right")

_HINTS = {"fx": "check focus/lens", "fy": "check focus/lens", "cx": "check sensor/lens centring",
          "cy": "check sensor/lens centring"}


@dataclass
class Outlier:
    """One parameter of one camera far from the fleet.

    Attributes
    ----------
    camera, param : str
    value, median, z : float
        The camera's value and the fleet median (the parameter's unit: px for
        fx fy cx cy, none for distortion); the robust z-score.
    text : str
        ``fx 4.1 MAD below the fleet median (-12.3 px) — check focus/lens``,
        where "MAD" means robust standard deviations, 1.4826 MAD.
    """

    camera: str
    param: str
    value: float
    median: float
    z: float
    text: str


@dataclass
class CameraRow:
    """The summary of one camera (a line of fleet.csv).

    Attributes
    ----------
    camera, status, reason : str
    views_used : int or None
    rms_px : float
        RMS reprojection error, pixels (NaN if failed).
    params : dict of str -> (value, std)
        Every intrinsic with its 1-sigma (px for fx fy cx cy).
    uncertainty_corners_px : float
        Worst projection uncertainty (1-sigma) over the four image corners, pixels.
    uncertainty_centre_px : float
    usable, usable_text : str
        ``whole image`` / ``central region`` / ``not usable`` / ``unknown``; why.
    seconds : float
    outliers : list of Outlier
    """

    camera: str
    status: str
    reason: str = ""
    views_used: int | None = None
    rms_px: float = math.nan
    params: dict[str, tuple[float, float]] = field(default_factory=dict)
    uncertainty_corners_px: float = math.nan
    uncertainty_centre_px: float = math.nan
    usable: str = ""
    usable_text: str = ""
    seconds: float = 0.0
    worker: str = ""
    outliers: list[Outlier] = field(default_factory=list)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def usability_of(run: dict[str, Any], report: dict[str, Any] | None) -> tuple[str, str]:
    """(level, text): the report's verdict when it has one, else the corner-uncertainty rule."""
    block = (report or {}).get("usability")
    if isinstance(block, dict) and block.get("level"):
        return str(block["level"]), str(block.get("text", ""))
    unc = ((run.get("calibration") or {}).get("projection_uncertainty_px")) or {}
    corners = [float(unc[k]) for k in CORNERS if unc.get(k) is not None]
    if not corners:
        return "unknown", "no projection uncertainty in run.json"
    worst = max(corners)
    if worst > CORNER_LEVEL_PX:
        return "not usable", (f"projection uncertainty at the image corners {worst:.2f} px > {CORNER_LEVEL_PX:g} px "
                              f"(fleet rule; no verdict in report.json)")
    return "whole image", (f"projection uncertainty at the image corners {worst:.2f} px <= {CORNER_LEVEL_PX:g} px "
                           f"(fleet rule; no verdict in report.json)")


def camera_row(camera_dir: Path, name: str, status: str, reason: str = "", seconds: float = 0.0,
               worker: str = "") -> CameraRow:
    """The row of one camera from its folder (``status`` as the runner left it)."""
    row = CameraRow(name, status, reason, seconds=seconds, worker=worker)
    if status not in ("done", "skipped"):
        return row
    run = _read_json(camera_dir / "run.json")
    cal = (run or {}).get("calibration")
    if run is None or not isinstance(cal, dict):
        row.status, row.reason = "failed", f"{camera_dir / 'run.json'}: missing or without a calibration"
        return row
    row.views_used = int(cal.get("n_views_used") or 0)
    row.rms_px = float(cal.get("rms_px", math.nan))
    names = cal.get("param_names") or []
    values = cal.get("intrinsics") or []
    stds = cal.get("param_std") or [math.nan] * len(names)
    row.params = {n: (float(v), float(s)) for n, v, s in zip(names, values, stds)}
    unc = cal.get("projection_uncertainty_px") or {}
    corners = [float(unc[k]) for k in CORNERS if unc.get(k) is not None]
    row.uncertainty_corners_px = max(corners) if corners else math.nan
    row.uncertainty_centre_px = float(unc.get("centre", math.nan))
    row.usable, row.usable_text = usability_of(run, _read_json(camera_dir / "report.json"))
    if not seconds:
        row.seconds = float(sum(((run.get("fleet") or {}).get("seconds") or {}).values()))
    return row


def rig_rows(rig_dir: Path, name: str, status: str, reason: str = "", seconds: float = 0.0,
             worker: str = "") -> list[CameraRow]:
    """The rows of one rig from its folder: one per camera, named ``<rig>/<camera>``.

    A rig that calibrated has ``rig.json`` (its cameras and reference) and one
    ``<camera>/run.json`` each; each camera's row is read like a single
    camera's, its usability text followed by the rig's epipolar error against
    the reference camera (RMS over the frames, pixels).  A rig that failed, or
    whose rig.json is missing, is one row named `name`.
    """
    doc = _read_json(rig_dir / "rig.json") if status in ("done", "skipped") else None
    block = (doc or {}).get("rig") or {}
    cams = list(block.get("cameras") or [])
    if not cams:
        if status in ("done", "skipped"):
            status, reason = "failed", f"{rig_dir / 'rig.json'}: missing or without the rig's cameras"
        return [CameraRow(name, status, reason, seconds=seconds, worker=worker)]
    epipolar = (doc or {}).get("epipolar_px") or {}
    reference = str(block.get("reference") or cams[0])
    rows = []
    for cam in map(str, cams):
        row = camera_row(rig_dir / cam, f"{name}/{cam}", status, reason, seconds / len(cams), worker)
        errs = [float(v) for v in (epipolar.get(cam) or {}).values()]
        note = (f"reference camera of rig {name}" if cam == reference else
                f"rig {name}: epipolar RMS {math.sqrt(np.mean(np.square(errs))):.3f} px to {reference}"
                if errs else f"rig {name}")
        row.usable_text = f"{row.usable_text}; {note}" if row.usable_text else note
        rows.append(row)
    return rows


def camera_rows(out_dir: str | Path, states: Sequence[Any]) -> list[CameraRow]:
    """Rows for the runner's camera states (:class:`calib.fleet.runner.CameraState`), outliers filled in.

    A rig (a state whose folder holds ``fleet.json`` of kind ``rig``, or
    whose ``kind`` is ``rig``) gives one row per camera (:func:`rig_rows`).
    """
    out = Path(out_dir)
    rows: list[CameraRow] = []
    for s in states:
        marker = _read_json(out / s.name / "fleet.json")
        if getattr(s, "kind", "") == "rig" or (marker or {}).get("fleet", {}).get("kind") == "rig":
            rows += rig_rows(out / s.name, s.name, s.status, s.reason, s.seconds, s.worker)
        else:
            rows.append(camera_row(out / s.name, s.name, s.status, s.reason, s.seconds, s.worker))
    for o in find_outliers(rows):
        next(r for r in rows if r.camera == o.camera).outliers.append(o)
    return rows


def _robust_scale(x: np.ndarray) -> tuple[float, float]:
    med = float(np.median(x))
    return med, 1.4826 * float(np.median(np.abs(x - med)))


def find_outliers(rows: Sequence[CameraRow], *, z_threshold: float = Z_THRESHOLD,
                  own_sigmas: float = OWN_SIGMAS) -> list[Outlier]:
    """Parameters far from the fleet median (see the module docstring for the rule).

    Examples
    --------
    >>> rows = [CameraRow(f"c{i}", "done", params={"fx": (600.0 + d, 0.2)})
    ...         for i, d in enumerate([-1, -0.5, 0, 0.3, 0.6, 1.0, -20.0])]
    >>> [(o.camera, o.param, round(o.z, 1)) for o in find_outliers(rows)]
    [('c6', 'fx', -22.5)]
    """
    ok = [r for r in rows if r.status in ("done", "skipped") and r.params]
    if len(ok) < MIN_CAMERAS:
        return []
    names = [n for n in ok[0].params if all(n in r.params for r in ok)]
    found = []
    for name in names:
        x = np.array([r.params[name][0] for r in ok])
        med, scale = _robust_scale(x)
        if not scale > 0:
            continue
        for r, xi in zip(ok, x):
            z = (xi - med) / scale
            std = r.params[name][1]
            if abs(z) > z_threshold and abs(xi - med) > own_sigmas * (std if math.isfinite(std) else 0.0):
                unit = " px" if name in ("fx", "fy", "cx", "cy") else ""
                d = 2 if unit else 5
                hint = _HINTS.get(name, "check the lens")
                text = (f"{name} {abs(z):.1f} MAD {'above' if z > 0 else 'below'} the fleet median "
                        f"({xi - med:+.{d}f}{unit}; threshold {z_threshold:g}) — {hint}")
                found.append(Outlier(r.camera, name, float(xi), med, float(z), text))
    return found


def fleet_csv(rows: Sequence[CameraRow]) -> str:
    """fleet.csv's text: one line per camera; parameters as ``<name>`` and ``<name>_std`` columns."""
    params: list[str] = []
    for r in rows:
        params += [n for n in r.params if n not in params]
    header = ["camera", "status", "reason", "views_used", "rms_px"]
    for n in params:
        header += [n, f"{n}_std"]
    header += ["uncertainty_corners_px", "uncertainty_centre_px", "usable", "outliers", "seconds", "worker"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)

    def num(v: float, fmt: str) -> str:
        return "" if v is None or not math.isfinite(v) else format(v, fmt)

    for r in rows:
        line: list[Any] = [r.camera, r.status, r.reason, "" if r.views_used is None else r.views_used,
                           num(r.rms_px, ".4f")]
        for n in params:
            v, s = r.params.get(n, (math.nan, math.nan))
            line += [num(v, ".6g"), num(s, ".3g")]
        line += [num(r.uncertainty_corners_px, ".4f"), num(r.uncertainty_centre_px, ".4f"), r.usable,
                 "; ".join(o.text for o in r.outliers), num(r.seconds, ".2f"), r.worker]
        w.writerow(line)
    return buf.getvalue()
