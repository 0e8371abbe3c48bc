"""fleet.html: one self-contained page (inline SVG and CSS, no scripts, no external files).

Sections: the counts; cameras flagged as outliers, with the rule and its
threshold; cameras whose calibration is not usable; failures with their
reasons; a strip plot per intrinsic over the fleet (each dot a camera, the
median and the +-threshold band of robust z drawn); and every camera's row.
"""

from __future__ import annotations

import html
import math
import time
from typing import Sequence

import numpy as np

from calib.fleet.summary import CORNER_LEVEL_PX, MIN_CAMERAS, OWN_SIGMAS, Z_THRESHOLD, CameraRow

__all__ = ["fleet_html"]

_CSS = """
body{font-family:system-ui,sans-serif;margin:2em;max-width:1100px;color:#222}
table{border-collapse:collapse;font-size:13px;margin:.5em 0 1.5em}
td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}
td.l,th.l{text-align:left}
tr.failed td{background:#fde2e2} tr.flag td{background:#fff3cd}
.plots{display:flex;flex-wrap:wrap;gap:12px} .plots div{font-size:12px}
"""


def _e(text: object) -> str:
    return html.escape(str(text))


def _strip_svg(name: str, values: list[tuple[str, float]], flagged: set[str], *, width: int = 340,
               height: int = 70) -> str:
    """One parameter over the fleet: a dot per camera, the median line and the +-Z_THRESHOLD robust band."""
    x = np.array([v for _, v in values])
    med = float(np.median(x))
    scale = 1.4826 * float(np.median(np.abs(x - med)))
    lo, hi = float(x.min()), float(x.max())
    if scale > 0:
        lo, hi = min(lo, med - Z_THRESHOLD * scale), max(hi, med + Z_THRESHOLD * scale)
    span = (hi - lo) or 1.0
    lo, hi = lo - 0.05 * span, hi + 0.05 * span

    def px(v: float) -> float:
        return 10 + (width - 20) * (v - lo) / (hi - lo)

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}">']
    if scale > 0:
        a, b = px(med - Z_THRESHOLD * scale), px(med + Z_THRESHOLD * scale)
        parts.append(f'<rect x="{a:.1f}" y="8" width="{b - a:.1f}" height="{height - 30}" fill="#e8f0fe"/>')
    m = px(med)
    parts.append(f'<line x1="{m:.1f}" x2="{m:.1f}" y1="6" y2="{height - 20}" stroke="#1a73e8"/>')
    rng = np.random.default_rng(0)
    for cam, v in values:
        y = 12 + (height - 38) * rng.uniform()
        colour = "#d93025" if cam in flagged else "#333"
        parts.append(f'<circle cx="{px(v):.1f}" cy="{y:.1f}" r="3" fill="{colour}"><title>{_e(cam)}: {v:.6g}'
                     f'</title></circle>')
    parts.append(f'<text x="10" y="{height - 5}" font-size="10">{lo:.4g}</text>')
    parts.append(f'<text x="{width - 10}" y="{height - 5}" font-size="10" text-anchor="end">{hi:.4g}</text>')
    parts.append(f'<text x="{m:.1f}" y="{height - 5}" font-size="10" text-anchor="middle">median {med:.5g}</text>')
    parts.append("</svg>")
    return "".join(parts)


def fleet_html(rows: Sequence[CameraRow], *, title: str = "Fleet calibration") -> str:
    """The page's HTML text for the fleet's rows (:func:`calib.fleet.summary.camera_rows`)."""
    ok = [r for r in rows if r.status in ("done", "skipped") and r.params]
    failed = [r for r in rows if r.status not in ("done", "skipped")]
    flagged = [r for r in rows if r.outliers]
    unusable = [r for r in ok if r.usable == "not usable"]
    out = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{_e(title)}</title>"
           f"<style>{_CSS}</style></head><body><h1>{_e(title)}</h1>",
           f"<p>{len(rows)} cameras: {len(ok)} calibrated ({sum(r.status == 'skipped' for r in rows)} of them "
           f"from an earlier run with the same inputs), {len(failed)} failed; {len(flagged)} flagged as outliers, "
           f"{len(unusable)} not usable. Written {_e(time.strftime('%Y-%m-%d %H:%M:%S %z'))}.</p>"]

    out.append("<h2>Outliers against the fleet</h2>")
    out.append(f"<p>Rule: robust z = (x &minus; median) / (1.4826&middot;MAD) over the {len(ok)} calibrated "
               f"cameras; flagged when |z| &gt; {Z_THRESHOLD:g} and the deviation exceeds {OWN_SIGMAS:g} of the "
               f"camera's own 1-sigma. \"MAD\" below counts robust standard deviations (1.4826&middot;MAD). "
               f"No flags with fewer than {MIN_CAMERAS} calibrated cameras.</p>")
    if flagged:
        out.append("<table><tr><th class=l>camera</th><th class=l>finding</th></tr>")
        for r in flagged:
            for o in r.outliers:
                out.append(f"<tr class=flag><td class=l>{_e(r.camera)}</td><td class=l>{_e(o.text)}</td></tr>")
        out.append("</table>")
    else:
        out.append("<p>None.</p>")

    out.append("<h2>Not usable</h2>")
    out.append(f"<p>From each camera's report (its usability verdict); without one, not usable when the "
               f"projection uncertainty at an image corner exceeds {CORNER_LEVEL_PX:g} px (1-sigma).</p>")
    if unusable:
        out.append("<table><tr><th class=l>camera</th><th class=l>why</th></tr>")
        out += [f"<tr><td class=l>{_e(r.camera)}</td><td class=l>{_e(r.usable_text)}</td></tr>" for r in unusable]
        out.append("</table>")
    else:
        out.append("<p>None.</p>")

    out.append("<h2>Failures</h2>")
    if failed:
        out.append("<table><tr><th class=l>camera</th><th class=l>status</th><th class=l>reason</th></tr>")
        out += [f"<tr class=failed><td class=l>{_e(r.camera)}</td><td class=l>{_e(r.status)}</td>"
                f"<td class=l>{_e(r.reason)}</td></tr>" for r in failed]
        out.append("</table>")
    else:
        out.append("<p>None.</p>")

    if ok:
        out.append("<h2>Intrinsics over the fleet</h2><p>Each dot a camera (red: flagged for that parameter); "
                   f"blue line the median, shaded the band |robust z| &le; {Z_THRESHOLD:g}.</p><div class=plots>")
        names = [n for n in ok[0].params if all(n in r.params for r in ok)]
        for n in names:
            flag = {o.camera for r in ok for o in r.outliers if o.param == n}
            unit = " (px)" if n in ("fx", "fy", "cx", "cy") else ""
            out.append(f"<div><b>{_e(n)}{unit}</b><br>{_strip_svg(n, [(r.camera, r.params[n][0]) for r in ok], flag)}"
                       "</div>")
        out.append("</div>")

    out.append("<h2>Cameras</h2>")
    names = list(ok[0].params)[:4] if ok else []
    out.append("<table><tr><th class=l>camera</th><th class=l>status</th><th>views</th><th>RMS px</th>"
               + "".join(f"<th>{_e(n)} &plusmn; 1&sigma;</th>" for n in names)
               + "<th>corner unc. px</th><th class=l>usable</th><th>s</th></tr>")
    for r in rows:
        cls = "failed" if r in failed else ("flag" if r.outliers else "")
        cells = "".join(f"<td>{r.params[n][0]:.2f} &plusmn; {r.params[n][1]:.2f}</td>" if n in r.params else "<td></td>"
                        for n in names)
        rms = "" if not math.isfinite(r.rms_px) else f"{r.rms_px:.3f}"
        unc = "" if not math.isfinite(r.uncertainty_corners_px) else f"{r.uncertainty_corners_px:.3f}"
        out.append(f"<tr class='{cls}'><td class=l>{_e(r.camera)}</td><td class=l>{_e(r.status)}</td>"
                   f"<td>{'' if r.views_used is None else r.views_used}</td><td>{rms}</td>{cells}<td>{unc}</td>"
                   f"<td class=l>{_e(r.usable)}</td><td>{r.seconds:.1f}</td></tr>")
    out.append("</table></body></html>")
    return "\n".join(out)
