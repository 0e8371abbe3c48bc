"""report.html, report.md and report.json, all from one dict of numbers.

:func:`report_tables` lays the numbers out as tables of already formatted
strings (:func:`fmt`); the HTML and the Markdown writers only typeset those
tables, so the two show exactly the same digits, and the JSON holds the
unrounded values they were formatted from.

The HTML is one self-contained file: inline CSS, figures as base64 PNG
``data:`` URIs, no script and no external resource, so it opens offline in
any browser.
"""

from __future__ import annotations

import base64
import html
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["Table", "fmt", "render_html", "render_markdown", "report_tables", "write_report"]

USABILITY_TABLES = ("usability-checks", "parameters")
"""Tables of the first section, the verdict on the calibration."""

USABILITY_FIGURES = ("uncertainty_map", "coverage", "undistorted")
"""Figures of the first section."""

LEAD_TABLES = ("summary", "truth", "truth-intrinsics")
"""Tables of the detector comparison shown before its figures; the rest follow them."""

MISSING = "–"
"""Shown for a number that does not exist (no board, no calibration, no sigma)."""


def fmt(value: Any) -> str:
    """Format one number for the report: 4 significant digits, integers as they are.

    Examples
    --------
    >>> [fmt(v) for v in (0.0056429, 12.0, 3, None, float("nan"), 1.23456e-5, True)]
    ['0.005643', '12', '3', '–', '–', '1.235e-05', 'yes']
    """
    if value is None:
        return MISSING
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else MISSING
    return str(value)


@dataclass
class Table:
    """A table of formatted cells.

    Attributes
    ----------
    id : str
        HTML id (and Markdown anchor); tests find tables by it.
    title : str
    headers : list of str
    rows : list of list of str
    note : str
        A sentence under the title saying what the numbers are, with units.
    """

    id: str
    title: str
    headers: list[str]
    rows: list[list[str]] = field(default_factory=list)
    note: str = ""


SUMMARY_ROWS = (
    ("n_board", "views with board"),
    ("n_used", "used"),
    ("n_rejected", "rejected views"),
    ("n_outlier_corners", "outlier corners"),
    ("rms_px", "RMS (px)"),
    ("holdout_rms_px", "hold-out RMS, pooled (px)"),
    ("holdout_median_px", "hold-out, median of views (px)"),
    ("eq11_image_px2", "eq. 11 image (px²)"),
    ("eq11_image_frontal_px2", "eq. 11 image, frontal (px²)"),
    ("eq11_board_unit2", "eq. 11 board ({unit}²)"),
    ("detect_s", "detect (s)"),
    ("calibrate_s", "calibrate (s)"),
)
"""Summary table rows (one column per method): report.json ``summary`` key, label."""


def usability_tables(report: dict[str, Any]) -> list[Table]:
    """The first section's tables: the checks behind the verdict, and every fitted parameter with its 1-sigma."""
    u = report.get("usability")
    if not u:
        return []
    t = Table("usability-checks", "The checks behind the verdict", ["check", "value", "threshold", "passed", "what"],
              note=("Each check's value and threshold; a failed check decides the verdict, in the order listed "
                    "(views, uncertainty at the centre, residual structure, uncertainty over the image)."))
    for c in u["checks"]:
        unit = f" {c['unit']}" if c.get("unit") and c["unit"] != "views" else ""
        t.rows.append([c["name"], fmt(c["value"]) + (unit if c["value"] is not None else ""),
                       fmt(c["threshold"]) + unit, fmt(c["passed"]), c["text"]])
    t2 = Table("parameters", "Fitted parameters", ["parameter", "value", "1-sigma", "unit"],
               note=("Every intrinsic parameter of the fit (OpenCV's order and names), with its 1-sigma from the "
                     "solve's covariance scaled by the residual variance; 0 for a parameter held fixed. Sampling "
                     "uncertainty under the model: it does not include lens-model error."))
    splines = [p for p in u["parameters"] if p["name"].startswith("spline")]
    for p in u["parameters"]:
        if p["name"].startswith("spline"):
            continue
        unit = "px" if p["name"] in ("fx", "fy", "cx", "cy") else "-"
        t2.rows.append([p["name"], fmt(p["value"]), fmt(p["std"]), unit])
    if splines:
        stds = [p["std"] for p in splines if p["std"] is not None]
        t2.rows.append([f"{len(splines)} spline values", "see camera.cameramodel",
                        f"median {fmt(float(sorted(stds)[len(stds) // 2]))}" if stds else MISSING, "-"])
    return [t, t2]


def report_tables(report: dict[str, Any]) -> list[Table]:
    """Every table of the report, formatted (the HTML and the Markdown show these)."""
    unit = report["run"]["unit"]
    methods = report["methods"]
    summary = report["summary"]
    n_common = len(report["common_views"])
    tables = usability_tables(report)

    t = Table("summary", "Summary per method",
              ["quantity"] + list(methods),
              note=(f"RMS: the calibration's RMS reprojection error over its inlier corners, OpenCV's definition "
                    f"sqrt(sum |q_obs - q_proj|² / n), px. Hold-out: leave-one-out error pooled over the "
                    f"{n_common} views every method found, px. Eq. 11: the paper's corner-distance variance "
                    f"sum (L_i - L')² / N over adjacent corner pairs, pooled over the same views -- in the image, "
                    f"px² (all of them, and the {len(report['frontal_views'])} near-frontal ones, tilt <= "
                    f"{fmt(report['frontal_tilt_deg'])} degrees), and in the board plane, {unit}². Times: wall "
                    f"seconds of the method's detection over all images, and of its calibration."))
    for key, header in SUMMARY_ROWS:
        t.rows.append([header.format(unit=unit)] + [fmt(summary[m].get(key)) for m in methods])
    tables.append(t)

    truth = report.get("truth")
    if truth:
        t = Table("truth", "Against the ground truth (synthetic run)",
                  ["method", "corners", "corner RMS error (px)", "Cramér–Rao bound (px)", "error / bound",
                   "projection RMS error (px)", "projection max error (px)"],
                  note=(f"Corner error: RMS radial distance of the detected corners from the true ones, over the "
                        f"common views, px; the Cramér–Rao bound is the RMS over the same corners of the lowest "
                        f"RMS radial error any unbiased detector can reach (blur {fmt(truth['blur_sigma_px'])} px, "
                        f"noise {fmt(truth['noise_sigma_levels'])} grey levels). Projection error: "
                        f"|q_calibrated - q_true| for the same ray over a 32x24 grid of the image, px."))
        t2 = Table("truth-intrinsics", "Intrinsics against the ground truth (synthetic run)",
                   ["method", "fx error (px)", "fy error (px)", "cx error (px)", "cy error (px)"],
                   note="Calibrated minus true value, pixels (true fx, fy, cx, cy: "
                        + ", ".join(fmt(truth["camera"][k]) for k in ("fx", "fy", "cx", "cy")) + ").")
        for m in methods:
            r = truth["methods"].get(m, {})
            ie = r.get("intrinsics_error_px", {})
            t.rows.append([m, fmt(r.get("n_corners")), fmt(r.get("corner_rms_px")), fmt(r.get("crlb_rms_px")),
                           fmt(r.get("corner_over_crlb")), fmt(r.get("projection_rms_px")),
                           fmt(r.get("projection_max_px"))])
            t2.rows.append([m] + [fmt(ie.get(k)) for k in ("fx", "fy", "cx", "cy")])
        tables += [t, t2]

    t = Table("intrinsics", "Intrinsics per method",
              ["method", "fx (px)", "fy (px)", "cx (px)", "cy (px)", "fx 1-sigma", "fy 1-sigma", "cx 1-sigma",
               "cy 1-sigma"],
              note="Pinhole core of each method's calibration, with its 1-sigma from the solve (pixels).")
    for m in methods:
        k = report["intrinsics"].get(m, {})
        t.rows.append([m] + [fmt(k.get(n, {}).get("value")) for n in ("fx", "fy", "cx", "cy")]
                      + [fmt(k.get(n, {}).get("std")) for n in ("fx", "fy", "cx", "cy")])
    tables.append(t)

    t = Table("uncertainty", "Per-corner uncertainty from the refiner",
              ["method", "corners with sigma", "median sigma (px)", "90th pct sigma (px)", "max sigma (px)",
               "residual / sigma", "detector status"],
              note=("sigma: the refiner's own 1-sigma per axis, px (only calib's refiners give one). Residual / "
                    "sigma: RMS per-axis calibration residual of the inlier corners over their RMS sigma; near 1 "
                    "when sigma is right and the lens model fits (below 1 because the fit absorbs some error, "
                    "above 1 when the model or the corners are worse than sigma says)."))
    for m in methods:
        s = summary[m]
        status = ", ".join(f"{k}: {v}" for k, v in sorted(s.get("detector_status", {}).items())) or MISSING
        t.rows.append([m, fmt(s.get("sigma_n")), fmt(s.get("sigma_median_px")), fmt(s.get("sigma_p90_px")),
                       fmt(s.get("sigma_max_px")), fmt(s.get("residual_per_axis_over_sigma")), status])
    tables.append(t)

    t = Table("views-error", "Per view: reprojection and hold-out error (px)",
              ["view", "tilt (deg)"] + [f"{m} {c}" for m in methods for c in ("RMS", "hold-out")],
              note=("RMS: the view's RMS reprojection error in its method's calibration (inliers); hold-out: "
                    "its error when the intrinsics come from the other views. Pixels. Views marked * are not "
                    "common to all methods."))
    for v in report["views"]:
        cells = [v["file"] + ("" if v["common"] else " *"), fmt(v["tilt_deg"])]
        for m in methods:
            r = v["methods"].get(m, {})
            cells += [fmt(r.get("rms_px")), fmt(r.get("holdout_rms_px"))]
        t.rows.append(cells)
    tables.append(t)

    t = Table("views-eq11", "Per view: eq. (11) corner-distance variance",
              ["view"] + [f"{m} {c}" for m in methods for c in ("image (px²)", f"board ({unit}²)")],
              note=(f"Image: the paper's form, over the image distances of adjacent corners, px²; board: over "
                    f"their distances in the board plane (undistorted, mapped by the view's pose), {unit}²."))
    for v in report["views"]:
        cells = [v["file"] + ("" if v["common"] else " *")]
        for m in methods:
            r = v["methods"].get(m, {})
            cells += [fmt(r.get("eq11_image_px2")), fmt(r.get("eq11_board_unit2"))]
        t.rows.append(cells)
    tables.append(t)

    t = Table("rejected", "Views left out, and why", ["method", "view", "status", "reason"],
              note="Images a method found no board in, and views its calibration rejected as outliers.")
    for r in report["rejected"]:
        t.rows.append([r["method"], r["file"], r["status"], r["reason"] or MISSING])
    tables.append(t)

    t = Table("outliers", "Outlier corners", ["method", "view", "corner", "residual (px)"],
              note=("Corners the calibration rejected as outliers (beyond the robust threshold), with the length "
                    "of their residual under the final model, px; the first 30 per method."))
    for m in methods:
        for r in report["outliers"].get(m, [])[:30]:
            t.rows.append([m, r["file"], fmt(r["corner"]), fmt(r["residual_px"])])
    tables.append(t)

    timings = report["timings_s"]
    rep = timings.get("report", {})
    t = Table("timings", "Time", ["stage", "seconds"],
              note=("Wall time, seconds. Per method: its detection over all images and its calibration. The "
                    "report adds the baselines' detection and calibration (when run now), the hold-out "
                    "calibrations of every method (in parallel), and the figures; total is all of it."))
    for m in methods:
        mt = timings["methods"].get(m, {})
        t.rows.append([f"{m}: detect", fmt(mt.get("detect"))])
        t.rows.append([f"{m}: calibrate", fmt(mt.get("calibrate"))])
    for k in ("baselines", "holdout", "figures", "total"):
        if k in rep:
            t.rows.append([f"report: {k}", fmt(rep[k])])
    tables.append(t)
    return tables


def _run_line(report: dict[str, Any]) -> str:
    r = report["run"]
    model = r.get("lensmodel") or r.get("model") or "no calibration"
    counts = r.get("image_counts") or {}
    parts = [f"{n} {status}" for status, n in sorted(counts.items())]
    used = f" ({', '.join(parts)})" if parts else ""
    return (f"{r['n_images']} images{used} from {r['image_folder']}, calibrated at {r['image_size'][0]}x"
            f"{r['image_size'][1]} px; "
            f"board {r['pattern_size'][0]}x{r['pattern_size'][1]} inner corners, {fmt(r['square_size'])} "
            f"{r['unit']} squares; {r.get('backend') or '-'} backend, {model}; methods: "
            f"{', '.join(report['methods'])} (the run's own: {report['primary']}).")


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;max-width:1100px;
color:#222;background:#fff;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.2em;margin-top:1.8em;border-bottom:1px solid #ddd}
h3{font-size:1.05em;margin-top:1.4em}
.usable{font-size:1.15em;padding:.7em 1em;border-left:6px solid}
.usable.good{background:#eef6ee;border-color:#2a7a2a}.usable.partial{background:#fff6e0;border-color:#c88a00}
.usable.bad{background:#fdecec;border-color:#b02020}
.verdict{background:#f4f4f8;border-left:5px solid #667;padding:.6em 1em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0;max-width:100%}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:right}
td{white-space:nowrap}th{white-space:normal;vertical-align:bottom}
table.wide{font-size:.75em}table.wide td{padding:.2em .3em}
#usability-checks td:last-child{white-space:normal;text-align:left}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
.note{color:#555;font-size:.85em;max-width:60em}figure{margin:1em 0}img{max-width:100%;height:auto}
figcaption{color:#555;font-size:.85em}.meta{color:#555}
#uncertainty td:last-child,#rejected td:last-child{white-space:normal;text-align:left;min-width:18em}
"""


def _level_class(level: str) -> str:
    return {"whole image": "good", "central region": "partial", "not usable": "bad"}.get(level, "partial")


def render_html(report: dict[str, Any], figures: list[dict[str, Any]]) -> str:
    """The self-contained HTML page: the verdict on the calibration first, then the detector comparison."""
    e = html.escape
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           '<meta name="viewport" content="width=device-width, initial-scale=1">',
           f"<title>calib report: {e(report['run'].get('image_folder') or '')}</title>",
           f"<style>{_CSS}</style></head><body>",
           "<h1>calib report</h1>",
           f'<p class="meta">{e(_run_line(report))}</p>']
    tables = report_tables(report)
    by_name = {f["name"]: f for f in figures}
    u = report.get("usability")
    out.append('<section id="usability"><h2>Is the calibration usable?</h2>')
    if u:
        head, _, rest = u["text"].partition(": ")
        out.append(f'<p class="usable {_level_class(u["level"])}" id="usable"><strong>{e(head)}:</strong> '
                   f'{e(rest)}</p>')
        for c in u["cautions"]:
            out.append(f'<p class="note">Caution: {e(c)}</p>')
    else:
        out.append('<p class="usable bad" id="usable">No calibration: nothing to judge.</p>')
    for t in (t for t in tables if t.id in USABILITY_TABLES):
        out.append(_html_table(t, level=3))
    for name in USABILITY_FIGURES:
        if name in by_name:
            out.append(_html_figure(by_name[name]))
            if name == "coverage" and u:
                out.append('<p><strong>Next views.</strong></p><ul id="advice">'
                           + "".join(f"<li>{e(a)}</li>" for a in u["coverage"]["advice"]) + "</ul>")
    out.append("</section>")
    out.append('<section id="comparison"><h2>Detector comparison</h2>')
    out.append(f'<p class="verdict" id="verdict">{e(report["verdict"]["text"])}</p>')
    for note in report.get("notes", []):
        out.append(f'<p class="note">Note: {e(note)}</p>')
    for t in (t for t in tables if t.id in LEAD_TABLES):
        out.append(_html_table(t, level=3))
    rest = [f for f in figures if f["name"] not in USABILITY_FIGURES]
    if rest:
        out.append("<h3>Figures</h3>")
        for f in rest:
            out.append(_html_figure(f))
    for t in (t for t in tables if t.id not in LEAD_TABLES and t.id not in USABILITY_TABLES):
        out.append(_html_table(t, level=3))
    out.append("</section>")
    out.append(f'<p class="meta">calib {e(report["calib_version"])}, report made {e(report["created"])}; '
               f'numbers in report.json, explained in docs/report.md.</p>')
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def _file_name(f: dict[str, Any]) -> str:
    """A figure's file name: ``name.png``, or ``name.jpg`` for a JPEG figure (``"format": "jpeg"``)."""
    return f"{f['name']}.{'jpg' if f.get('format') == 'jpeg' else 'png'}"


def _html_figure(f: dict[str, Any]) -> str:
    e = html.escape
    data = base64.b64encode(f["png"]).decode("ascii")
    mime = "image/jpeg" if f.get("format") == "jpeg" else "image/png"
    return (f'<figure id="fig-{e(f["name"])}"><img alt="{e(f["title"])}" '
            f'src="data:{mime};base64,{data}"><figcaption><strong>{e(f["title"])}.</strong> '
            f'{e(f["caption"])}</figcaption></figure>')


def _html_table(t: Table, level: int = 2) -> str:
    e = html.escape
    head = "".join(f"<th>{e(h)}</th>" for h in t.headers)
    rows = t.rows or [["none"] + [""] * (len(t.headers) - 1)]
    body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in rows)
    wide = " wide" if len(t.headers) > 7 else ""
    return (f'<h{level}>{e(t.title)}</h{level}><p class="note">{e(t.note)}</p>'
            f'<table id="{e(t.id)}" class="t{wide}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>')


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|")


def _md_table(t: Table, level: int = 2) -> str:
    lines = ["#" * level + f" {t.title}", "", f'<a id="{t.id}"></a>', "", t.note, "",
             "| " + " | ".join(_md_cell(h) for h in t.headers) + " |",
             "|" + "|".join("---" for _ in t.headers) + "|"]
    for row in t.rows or [["none"] + [""] * (len(t.headers) - 1)]:
        lines.append("| " + " | ".join(_md_cell(c) for c in row) + " |")
    return "\n".join(lines)


def render_markdown(report: dict[str, Any], figures: list[dict[str, Any]], figure_dir: str = "report-figures") -> str:
    """The Markdown report; figures are linked from `figure_dir`."""
    out = ["# calib report", "", _run_line(report), "", "## Is the calibration usable?", ""]
    u = report.get("usability")
    if u:
        head, _, rest = u["text"].partition(": ")
        out += [f"**{head}:** {rest}", ""]
        out += [f"Caution: {c}" for c in u["cautions"]] + ([""] if u["cautions"] else [])
    else:
        out += ["No calibration: nothing to judge.", ""]
    tables = report_tables(report)
    for t in (t for t in tables if t.id in USABILITY_TABLES):
        out += [_md_table(t, level=3), ""]
    by_name = {f["name"]: f for f in figures}
    for name in USABILITY_FIGURES:
        if name in by_name:
            f = by_name[name]
            out += [f"![{f['title']}]({figure_dir}/{_file_name(f)})", "", f"**{f['title']}.** {f['caption']}", ""]
            if name == "coverage" and u:
                out += ["**Next views.**", ""] + [f"- {a}" for a in u["coverage"]["advice"]] + [""]
    out += ["## Detector comparison", "", report["verdict"]["text"], ""]
    for note in report.get("notes", []):
        out += [f"Note: {note}", ""]
    for t in (t for t in tables if t.id in LEAD_TABLES):
        out += [_md_table(t, level=3), ""]
    rest = [f for f in figures if f["name"] not in USABILITY_FIGURES]
    if rest:
        out += ["### Figures", ""]
        for f in rest:
            out += [f"![{f['title']}]({figure_dir}/{_file_name(f)})", "", f"**{f['title']}.** {f['caption']}", ""]
    for t in (t for t in tables if t.id not in LEAD_TABLES and t.id not in USABILITY_TABLES):
        out += [_md_table(t, level=3), ""]
    out.append(f"calib {report['calib_version']}, report made {report['created']}; numbers in report.json, "
               f"explained in docs/report.md.")
    return "\n".join(out) + "\n"


def write_report(run_dir: str | Path, report: dict[str, Any], figures: list[dict[str, Any]]) -> dict[str, Path]:
    """Write the figures, report.json, report.md and report.html (each atomically).

    Figure files in ``report-figures/`` that this report does not draw (an earlier report's) are removed.

    Returns
    -------
    dict
        ``html``, ``md``, ``json`` -> file, ``figures`` -> folder.
    """
    from calib.io.atomic import atomic_open
    from calib.io.run_json import write_run_json

    run_dir = Path(run_dir)
    fig_dir = run_dir / "report-figures"
    fig_dir.mkdir(exist_ok=True)
    report["figures"] = [{"name": f["name"], "title": f["title"], "caption": f["caption"],
                          "file": f"{fig_dir.name}/{_file_name(f)}"} for f in figures]
    for f in figures:
        with atomic_open(fig_dir / _file_name(f), "wb") as fh:
            fh.write(f["png"])
    # the folder is the report's: a figure an earlier report drew and this one does not is stale
    written = {_file_name(f) for f in figures}
    for old in fig_dir.iterdir():
        if old.suffix in (".png", ".jpg") and old.name not in written and old.is_file():
            old.unlink()
    files = {"json": write_run_json(run_dir / "report.json", report)}
    with atomic_open(run_dir / "report.md") as fh:
        fh.write(render_markdown(report, figures, fig_dir.name))
    files["md"] = run_dir / "report.md"
    with atomic_open(run_dir / "report.html") as fh:
        fh.write(render_html(report, figures))
    files["html"] = run_dir / "report.html"
    files["figures"] = fig_dir
    return files
