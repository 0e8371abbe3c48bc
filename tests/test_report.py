"""The report: eq. (11) by hand, the three formats against each other and an independent recomputation.

A small synthetic run (8 views of 640x480 with known truth) is calibrated once per session with the
baselines; the tests read its files back.  Tolerances: formatted numbers agree to their 4 significant
digits; recomputed numbers to 1e-9 relative (same arithmetic) or 1e-6 px (a re-solved calibration).
"""

import html.parser
import json
import math
import re
import shutil
import subprocess
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from calib.errors import InputError
from calib.report import metrics

K_TRUE = np.array([[520.0, 0.0, 323.1], [0.0, 514.0, 236.4], [0.0, 0.0, 1.0]])  # fx != fy, cx, cy off centre
DIST_TRUE = (-0.20, 0.05, 2e-4, -1e-4, 0.0)
PATTERN = (9, 6)
SQUARE_MM = 25.0
BOUGUET_LEFT = "opencv-bouguet-stereo-640x480/left"


# --------------------------------------------------------------------------- eq. (11) by hand


def test_eq11_hand_computed_example():
    # 3 x 2 grid of unit squares, the middle corner of the top row moved 0.1 to the right.
    # Pairs along rows: |1.1 - 0| = 1.1, |2 - 1.1| = 0.9, 1, 1; along columns: 1, sqrt(0.1^2 + 1) = 1.0049876, 1.
    # Mean L' = (1.1 + 0.9 + 1 + 1 + 1 + 1.0049876 + 1) / 7 = 7.0049876 / 7 = 1.0007125.
    # Squared deviations: 0.0099868, 0.0101431, 4 x 5.077e-7, 1.8277e-5; sum 0.0200213; / 7 = 0.0028602 px^2.
    q = np.array([[0, 0], [1.1, 0], [2, 0], [0, 1], [1, 1], [2, 1]], dtype=np.float64)
    r = metrics.corner_distance_variance(q, (3, 2))
    assert r.n_pairs == 7
    assert r.mean == pytest.approx(1.0007125, abs=1e-7)
    assert r.variance == pytest.approx(0.0028602, abs=1e-7)
    assert r.sum_sq == pytest.approx(0.0200213, abs=1e-7)


def test_eq11_missing_corner_drops_its_pairs():
    q = np.array([[0, 0], [1.1, 0], [2, 0], [0, 1], [1, 1], [np.nan, np.nan]])
    r = metrics.corner_distance_variance(q, (3, 2))
    # left: 1.1, 0.9, 1 (row 2, 3-4), 1 (col 0-3), sqrt(1.01) (col 1-4): mean 1.0009975
    lengths = np.array([1.1, 0.9, 1.0, 1.0, math.sqrt(1.01)])
    assert r.n_pairs == 5
    assert r.variance == pytest.approx(np.mean((lengths - lengths.mean()) ** 2), rel=1e-12)


def test_eq11_pooled_keeps_each_views_mean():
    a = metrics.corner_distance_variance(np.array([[0, 0], [1.1, 0], [2, 0], [0, 1], [1, 1], [2, 1.0]]), (3, 2))
    b = metrics.corner_distance_variance(10 * np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1.0]]), (3, 2))
    assert b.variance == 0.0  # a perfect grid, whatever its spacing
    assert metrics.pooled_distance_variance([a, b]) == pytest.approx(a.sum_sq / 14, rel=1e-12)


def test_eq11_board_plane_holds_for_a_tilted_view():
    """Exact corners of a 40-degree tilted board: large spread in the image, none in the board plane."""
    obj = np.array([[i * SQUARE_MM, j * SQUARE_MM, 0.0] for j in range(6) for i in range(9)])
    rvec, tvec = np.array([0.0, np.radians(40.0), 0.1]), np.array([-100.0, -60.0, 600.0])
    q, _ = cv2.projectPoints(obj, rvec, tvec, K_TRUE, np.array(DIST_TRUE))
    q = q.reshape(-1, 2)
    image = metrics.corner_distance_variance(q, PATTERN)
    xy = cv2.undistortPoints(q.reshape(-1, 1, 2), K_TRUE, np.array(DIST_TRUE),
                             criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)).reshape(-1, 2)
    rays = np.c_[xy, np.ones(len(xy))]
    board = metrics.corners_to_board(rays, rvec, tvec)
    np.testing.assert_allclose(board, obj[:, :2], atol=1e-6)  # mm
    assert image.variance > 1.0  # px^2: perspective and distortion
    assert metrics.corner_distance_variance(board, PATTERN).variance < 1e-12  # mm^2
    assert metrics.view_tilt_deg(rvec) == pytest.approx(40.0, abs=3.0)  # the 0.1 rad roll adds a little
    h = metrics.corners_to_board_homography(xy, obj)
    np.testing.assert_allclose(h, obj[:, :2], atol=1e-5)  # mm; findHomography works in float32-ish steps


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: metrics.corner_distance_variance(np.zeros((54, 3)), PATTERN), r"corners must have shape \(N, 2\)"),
        (lambda: metrics.corner_distance_variance(np.zeros((50, 2)), PATTERN), "needs 54 corners; got 50"),
        (lambda: metrics.corner_distance_variance(np.zeros((54, 2)), (9,)), "pattern_size must be two integers"),
        (lambda: metrics.view_rms_px(np.zeros((3, 2)), None), r"residuals_px must have shape \(V, N, 2\)"),
    ],
)
def test_metric_guards(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_rms_is_opencvs_definition():
    r = np.array([[[3.0, 4.0], [0.0, 0.0]], [[np.nan, np.nan], [1.0, 0.0]]])
    assert metrics.rms_px(r) == pytest.approx(math.sqrt((25 + 0 + 1) / 3))
    np.testing.assert_allclose(metrics.view_rms_px(r), [math.sqrt(12.5), 1.0])


# --------------------------------------------------------------------------- a synthetic run


@pytest.fixture(scope="session")
def synthetic_run(tmp_path_factory):
    """8 rendered 640x480 views with their truth, calibrated by ``run_calibration`` with the report."""
    from calib.config import parse_config
    from calib.pipeline import run_calibration
    from calib.report import build_report_or_reason
    from calib.report.truth import write_truth
    from calib.synth import Board, Camera, render_calibration_set

    camera = Camera(K=K_TRUE, dist=DIST_TRUE, image_size=(640, 480))
    board = Board(PATTERN, SQUARE_MM, margin=1.0)
    root = tmp_path_factory.mktemp("synthetic-run")
    images = root / "images"
    images.mkdir()
    views = render_calibration_set(8, camera=camera, board=board, seed=11, blur_sigma=0.8, noise_sigma=1.5,
                                   max_tilt_deg=40.0)
    for i, view in enumerate(views):
        assert cv2.imwrite(str(images / f"view{i:02d}.png"), view.image)
    write_truth(root / "truth.json", camera, board, [(v.rvec, v.tvec) for v in views],
                [f"view{i:02d}.png" for i in range(len(views))], blur_sigma=0.8, noise_sigma=1.5)
    config = parse_config({"board": {"pattern": list(PATTERN), "square_size": "25 mm"},
                           "calibration": {"coefficients": 5}})
    t0 = time.perf_counter()
    run = run_calibration(images, config, out_dir=root, jobs=2)
    run.report_error = build_report_or_reason(root, jobs=2, baseline_set="all")
    run.wall_s = time.perf_counter() - t0
    assert run.report_error == ""
    return run


class _Tables(html.parser.HTMLParser):
    """Every <table id=...> of a page as a list of rows of cell texts, and the verdict paragraph."""

    def __init__(self):
        super().__init__()
        self.tables, self.verdict = {}, None
        self._table = self._row = self._cell = None
        self._in_verdict = False
        self._text = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "table":
            self._table = self.tables.setdefault(attrs.get("id"), [])
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
        elif tag == "p" and attrs.get("id") == "verdict":
            self._in_verdict, self._text = True, []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self._table.append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None
        elif tag == "p" and self._in_verdict:
            self.verdict, self._in_verdict = "".join(self._text), False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._in_verdict:
            self._text.append(data)


def html_tables(path: Path):
    p = _Tables()
    p.feed(path.read_text(encoding="utf-8"))
    return p.tables, p.verdict


def md_tables(path: Path):
    """Tables of the Markdown report, found by their <a id=...> anchors."""
    tables, current = {}, None
    verdict = None
    lines = path.read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        m = re.fullmatch(r'<a id="([^"]+)"></a>', line)
        if m:
            current = tables.setdefault(m.group(1), [])
            continue
        if line == "## Detector comparison":
            verdict = lines[i + 2]
        if current is not None and line.startswith("|"):
            if re.fullmatch(r"\|(---\|)+", line):
                continue
            cells = [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            current.append(cells)
        elif current is not None and line.startswith("## "):
            current = None
    return tables, verdict


def as_number(cell: str) -> float | None:
    return None if cell == "–" else float(cell)


def agree(cell: str, value) -> bool:
    """A formatted cell shows `value` to its 4 significant digits."""
    if value is None:
        return cell == "–"
    return math.isclose(as_number(cell), value, rel_tol=5e-4, abs_tol=1e-12)


def test_report_files_and_verdict(synthetic_run):
    out = synthetic_run.out_dir
    for name in ("report.html", "report.md", "report.json"):
        assert (out / name).stat().st_size > 1000
    report = json.loads((out / "report.json").read_text())
    assert report["methods"] == ["subpixel-edge", "opencv", "sb", "harris"]
    assert report["units"]["eq11_image_px2"] == "px^2" and report["units"]["eq11_board_unit2"] == "mm^2"
    s = report["summary"]
    for key in ("holdout_median_px", "eq11_board_unit2"):
        values = {m: s[m][key] for m in report["methods"] if s[m][key] is not None}
        best = min(values, key=values.get)
        v = report["verdict"][key]
        assert v["best"] == best
        second = sorted(values.values())[1]
        assert v["factor"] == pytest.approx(second / values[best], rel=1e-12)
        assert best in report["verdict"]["text"]
    # calib's corners win on this synthetic set by a wide margin (benchmarks: <= 0.5x OpenCV's error)
    assert report["verdict"]["holdout_median_px"]["best"] == "subpixel-edge"
    assert s["subpixel-edge"]["holdout_rms_px"] <= 0.5 * s["opencv"]["holdout_rms_px"]
    # every figure the issue asks for (no mrcal here, so no uncertainty map)
    names = {f["name"] for f in report["figures"]}
    assert {"view_errors", "residual_vectors", "residual_histogram", "coverage", "board_error", "truth",
            "undistorted"} <= names
    preview = next(f for f in report["figures"] if f["name"] == "undistorted")
    assert preview["file"] == "report-figures/undistorted.jpg"
    assert (out / preview["file"]).read_bytes()[:3] == b"\xff\xd8\xff"        # a JPEG thumbnail sheet
    assert 'src="data:image/jpeg;base64,' in (out / "report.html").read_text()
    for f in report["figures"]:
        if f["name"] != "undistorted":
            assert (out / f["file"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_html_markdown_json_agree(synthetic_run):
    out = synthetic_run.out_dir
    report = json.loads((out / "report.json").read_text())
    h_tables, h_verdict = html_tables(out / "report.html")
    m_tables, m_verdict = md_tables(out / "report.md")
    assert h_verdict == report["verdict"]["text"]
    assert m_verdict == report["verdict"]["text"]
    assert set(h_tables) == set(m_tables) >= {"summary", "truth", "views-error", "views-eq11", "uncertainty"}
    for tid in h_tables:
        assert h_tables[tid] == m_tables[tid], tid
    # the summary: one row per quantity, one column per method
    from calib.report.render import SUMMARY_ROWS

    rows = {r[0]: r[1:] for r in h_tables["summary"][1:]}
    assert h_tables["summary"][0][1:] == report["methods"]
    for key, label in SUMMARY_ROWS:
        cells = rows[label.format(unit="mm")]
        for cell, m in zip(cells, report["methods"]):
            assert agree(cell, report["summary"][m][key]), (key, m, cell)
    # per view
    header = h_tables["views-error"][0]
    for row, view in zip(h_tables["views-error"][1:], report["views"]):
        assert row[0].rstrip(" *") == view["file"]
        for m in report["methods"]:
            for col, key in (("RMS", "rms_px"), ("hold-out", "holdout_rms_px")):
                assert agree(row[header.index(f"{m} {col}")], view["methods"][m].get(key)), (view["file"], m, key)
    for row, view in zip(h_tables["views-eq11"][1:], report["views"]):
        for k, m in enumerate(report["methods"]):
            assert agree(row[1 + 2 * k], view["methods"][m].get("eq11_image_px2"))
            assert agree(row[2 + 2 * k], view["methods"][m].get("eq11_board_unit2"))
    # truth
    for row in h_tables["truth"][1:]:
        t = report["truth"]["methods"][row[0]]
        assert agree(row[2], t["corner_rms_px"]) and agree(row[3], t["crlb_rms_px"])


def _load(path: Path) -> dict:
    return json.loads(path.read_text())


def _method_files(out: Path) -> dict[str, dict]:
    files = {"subpixel-edge": _load(out / "run.json")}
    for m in ("opencv", "sb", "harris"):
        files[m] = _load(out / "compare" / f"{m}.json")
    return files


def _views(payload):
    return [im for im in payload["images"] if im["status"] in ("used", "rejected")]


def _arr(v):
    return np.array([[np.nan, np.nan] if p is None else p for p in v], dtype=np.float64)


def _eq11_by_hand(q: np.ndarray) -> tuple[float, int]:
    """Sum of squared deviations and count, written out loop by loop (not calib's code)."""
    cols, rows = PATTERN
    grid = q.reshape(rows, cols, 2)
    lengths = []
    for j in range(rows):
        for i in range(cols):
            for dj, di in ((0, 1), (1, 0)):
                if j + dj < rows and i + di < cols:
                    d = math.dist(grid[j, i], grid[j + dj, i + di])
                    if math.isfinite(d):
                        lengths.append(d)
    mean = sum(lengths) / len(lengths)
    return sum((x - mean) ** 2 for x in lengths), len(lengths)


def _to_board(q, K, dist, rvec, tvec):
    xy = cv2.undistortPoints(q.reshape(-1, 1, 2), K, dist,
                             criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)).reshape(-1, 2)
    R, _ = cv2.Rodrigues(np.asarray(rvec, float))
    t = np.asarray(tvec, float)
    out = []
    for x, y in xy:
        v = np.array([x, y, 1.0])
        s = (R[:, 2] @ t) / (R[:, 2] @ v)  # ray meets the board plane
        out.append((R.T @ (s * v - t))[:2])
    return np.array(out)


def test_numbers_recomputed_from_saved_corners(synthetic_run):
    """RMS, eq. (11) in the image and in the board plane, from run.json and compare/*.json alone."""
    out = synthetic_run.out_dir
    report = _load(out / "report.json")
    common = report["common_views"]
    assert len(common) >= 7
    for m, payload in _method_files(out).items():
        s = report["summary"][m]
        views = _views(payload)
        # overall RMS: inlier corners of used views, OpenCV's definition
        sq = [np.sum(np.square(r)) for im in views if im["used"]
              for r, st in zip(im["residuals_px"], im["calibration_status"]) if st == "inlier"]
        assert s["rms_px"] == pytest.approx(math.sqrt(np.mean(sq)), rel=1e-9)
        assert s["rms_px"] == pytest.approx(payload["calibration"]["rms_px"], rel=1e-9)
        K = np.array(payload["calibration"]["camera_matrix"])
        dist = np.array(payload["calibration"]["distortion_coefficients"])
        img_sum = img_n = board_sum = board_n = 0.0
        for im in views:
            if im["file"] not in common:
                continue
            q = _arr(im["corners"])
            a, n = _eq11_by_hand(q)
            img_sum, img_n = img_sum + a, img_n + n
            b, nb = _eq11_by_hand(_to_board(q, K, dist, im["rvec"], im["tvec"]))
            board_sum, board_n = board_sum + b, board_n + nb
        assert s["eq11_image_px2"] == pytest.approx(img_sum / img_n, rel=1e-9)
        assert s["eq11_board_unit2"] == pytest.approx(board_sum / board_n, rel=1e-6)


def test_holdout_recomputed_with_opencv(synthetic_run):
    """The primary's hold-out error, re-solved view by view with cv2.calibrateCamera and cv2.solvePnP."""
    from calib.calibrate.opencv_backend import opencv_flags
    from calib.config import CalibrationConfig

    out = synthetic_run.out_dir
    report = _load(out / "report.json")
    views = _views(_load(out / "run.json"))
    obj = np.array([[i * SQUARE_MM, j * SQUARE_MM, 0.0] for j in range(6) for i in range(9)])
    flags = opencv_flags(CalibrationConfig(coefficients=5))
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    per_view, pooled = {}, []
    for k, held in enumerate(views):
        train = [im for j, im in enumerate(views) if j != k and im["used"]]
        objs, imgs = [], []
        for im in train:
            keep = np.array([st == "inlier" for st in im["calibration_status"]])
            objs.append(obj[keep])
            imgs.append(_arr(im["corners"])[keep])
        _, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, (640, 480), None, None, flags=flags, criteria=crit)
        q = _arr(held["corners"])
        ok = np.isfinite(q).all(axis=1)
        _, rvec, tvec = cv2.solvePnP(obj[ok], q[ok], K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        proj, _ = cv2.projectPoints(obj[ok], rvec, tvec, K, dist)
        r2 = np.sum((q[ok] - proj.reshape(-1, 2)) ** 2, axis=1)
        per_view[held["file"]] = math.sqrt(r2.mean())
        if held["file"] in report["common_views"]:
            pooled.extend(r2)
    for v in report["views"]:
        if v["file"] in per_view:
            assert v["methods"]["subpixel-edge"]["holdout_rms_px"] == pytest.approx(per_view[v["file"]], abs=1e-5)
    assert report["summary"]["subpixel-edge"]["holdout_rms_px"] == pytest.approx(math.sqrt(np.mean(pooled)), abs=1e-5)
    median = np.median([per_view[v] for v in report["common_views"]])
    assert report["summary"]["subpixel-edge"]["holdout_median_px"] == pytest.approx(median, abs=1e-5)


def test_synthetic_truth_and_bound(synthetic_run):
    """Error against the truth, recomputed from truth.json, and calib's corners within 1.5x the bound."""
    from calib.crlb import crlb_for_synthetic
    from calib.report.truth import read_truth
    from calib.synth import reorder_to_truth

    out = synthetic_run.out_dir
    report = _load(out / "report.json")
    truth = read_truth(out / "truth.json")
    t = report["truth"]["methods"]
    err, bound = [], []
    for im in _views(_load(out / "run.json")):
        if im["file"] not in report["common_views"]:
            continue
        qt = truth.views[im["file"]]["corners"]
        q = reorder_to_truth(_arr(im["corners"]), qt, PATTERN)
        ok = np.isfinite(q).all(axis=1)
        err.extend(np.linalg.norm(q[ok] - qt[ok], axis=1))
        bound.extend(crlb_for_synthetic(truth.synthetic_view(im["file"]))[ok])
    assert t["subpixel-edge"]["corner_rms_px"] == pytest.approx(math.sqrt(np.mean(np.square(err))), rel=1e-9)
    assert t["subpixel-edge"]["crlb_rms_px"] == pytest.approx(math.sqrt(np.mean(np.square(bound))), rel=1e-9)
    assert t["subpixel-edge"]["corner_rms_px"] <= 1.5 * t["subpixel-edge"]["crlb_rms_px"]
    assert t["opencv"]["corner_rms_px"] > t["subpixel-edge"]["corner_rms_px"]
    # the calibration against the true camera: within a few tenths of a pixel over the image
    assert t["subpixel-edge"]["projection_rms_px"] < 0.1
    assert abs(t["subpixel-edge"]["intrinsics_error_px"]["fx"]) < 1.0


def test_html_is_self_contained(synthetic_run):
    text = (synthetic_run.out_dir / "report.html").read_text(encoding="utf-8")
    assert "<script" not in text
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:|#)""", text)
    assert not re.search(r"url\((?!data:)", text)
    assert text.count('src="data:image/png;base64,') >= 6


# --------------------------------------------------------------------------- chromium


def test_html_renders_in_headless_chromium(synthetic_run, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium is not installed (.ci/run installs it)")
    shot = tmp_path / "shot.png"
    cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", "--hide-scrollbars", "--window-size=1200,2400",
           f"--screenshot={shot}", (synthetic_run.out_dir / "report.html").resolve().as_uri()]
    proc = subprocess.run(cmd, capture_output=True, timeout=120)
    assert proc.returncode == 0 and shot.exists(), proc.stderr.decode(errors="replace")[-2000:]
    image = cv2.imread(str(shot), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[:2] == (2400, 1200)
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    # not blank: text and figures cover a good part of the page, in several colours
    assert np.mean(grey < 200) > 0.02
    assert grey.std() > 20
    colours = {tuple(c) for c in image[::8, ::8].reshape(-1, 3) // 32}
    assert len(colours) > 10


# --------------------------------------------------------------------------- the commands


def invoke(*args):
    from calib.cli import main

    return CliRunner().invoke(main, [str(a) for a in args], prog_name="calib", catch_exceptions=False)


def test_cli_report_rebuilds_without_detecting(synthetic_run, tmp_path, monkeypatch):
    import calib.pipeline

    run_dir = tmp_path / "run"
    shutil.copytree(synthetic_run.out_dir, run_dir, ignore=shutil.ignore_patterns("images"))
    before = _load(run_dir / "report.json")

    def no_detection(*a, **k):
        raise AssertionError("calib report must not detect")

    monkeypatch.setattr(calib.pipeline, "detect_images", no_detection)
    monkeypatch.setattr(calib.pipeline, "detect_image", no_detection)
    (run_dir / "report.json").unlink()
    result = invoke("report", run_dir, "--jobs", 2)
    assert result.exit_code == 0, result.output
    assert "detectors: On the 8 views every method found" in result.output
    assert "Hold-out reprojection error (median of the views): " in result.output
    after = _load(run_dir / "report.json")
    assert after["verdict"]["text"] == before["verdict"]["text"]
    for m in before["methods"]:
        for key in ("rms_px", "holdout_rms_px", "eq11_image_px2", "eq11_board_unit2"):
            assert after["summary"][m][key] == pytest.approx(before["summary"][m][key], rel=1e-9)
    # --no-baselines: the run's own method alone
    result = invoke("report", run_dir, "--no-baselines", "--jobs", 1)
    assert result.exit_code == 0, result.output
    alone = _load(run_dir / "report.json")
    assert alone["methods"] == ["subpixel-edge"]
    assert alone["summary"]["subpixel-edge"]["holdout_rms_px"] == pytest.approx(
        before["summary"]["subpixel-edge"]["holdout_rms_px"], rel=1e-9)


def test_per_view_charts_need_three_methods_and_stale_figures_go(synthetic_run, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(synthetic_run.out_dir, run_dir, ignore=shutil.ignore_patterns("images"))
    figures = run_dir / "report-figures"
    assert {"view_errors.png", "eq11_views.png"} <= {p.name for p in figures.iterdir()}  # 4 methods compared
    result = invoke("report", run_dir, "--no-baselines", "--jobs", 1)
    assert result.exit_code == 0, result.output
    report = _load(run_dir / "report.json")
    names = [f["name"] for f in report["figures"]]
    assert "view_errors" not in names and "eq11_views" not in names
    assert {"residual_vectors", "coverage", "board_error"} <= set(names)
    # the folder holds this report's figures only, and every one it names
    assert sorted(p.name for p in figures.iterdir()) == sorted(Path(f["file"]).name for f in report["figures"])
    # the per-view tables keep the numbers the charts drew
    tables, _ = md_tables(run_dir / "report.md")
    assert len(tables["views-error"]) == 1 + len(report["views"])


def test_a_failed_report_stops_its_figure_thread(synthetic_run, tmp_path):
    import threading

    from calib.report import build_report

    run_dir = tmp_path / "run"
    shutil.copytree(synthetic_run.out_dir, run_dir, ignore=shutil.ignore_patterns("images"))
    payload = _load(run_dir / "run.json")
    payload["image_folder"] = str(tmp_path / "gone")
    (run_dir / "run.json").write_text(json.dumps(payload))
    with pytest.raises(InputError, match="image folder is gone"):
        build_report(run_dir, jobs=1)
    assert not [t for t in threading.enumerate() if t.name == "calib-report-figures"]


def test_an_interrupted_report_stops_its_figure_process(synthetic_run, tmp_path, monkeypatch):
    import os

    import calib.report.build
    from calib.report import build_report
    from calib.report.figproc import start_figure_process

    run_dir = tmp_path / "run"
    shutil.copytree(synthetic_run.out_dir, run_dir, ignore=shutil.ignore_patterns("images"))
    pids = []

    def interrupted(*args, **kwargs):
        process = start_figure_process()  # the one the report is using
        assert process is not None and process.alive()
        pids.append(process.pid)
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(calib.report.build, "compute_report", interrupted)
        with pytest.raises(KeyboardInterrupt):
            build_report(run_dir, detect=False, jobs=1)  # the figures were submitted: the process owes them
    with pytest.raises(ProcessLookupError):
        os.kill(pids[0], 0)
    # the next report starts a new one and has every figure
    result = build_report(run_dir, detect=False, jobs=1)
    assert {"coverage", "uncertainty_map", "residual_vectors", "residual_histogram", "board_error",
            "undistorted"} <= {f["name"] for f in result.report["figures"]}


def test_report_figures_are_the_same_bytes_without_the_figure_process(synthetic_run, tmp_path, monkeypatch):
    """When no process can be started, a thread draws the figures: the report is the same, figures included."""
    from calib.report import build_report
    from calib.report.figproc import FigureProcess, stop_figure_process

    dirs = {}
    for mode in ("process", "thread"):
        dirs[mode] = tmp_path / mode
        shutil.copytree(synthetic_run.out_dir, dirs[mode], ignore=shutil.ignore_patterns("images", "report*"))
    build_report(dirs["process"], detect=False, jobs=1)
    stop_figure_process()
    with monkeypatch.context() as m:
        m.setattr(FigureProcess, "start", lambda self: False)
        build_report(dirs["thread"], detect=False, jobs=1)
    names = sorted(p.name for p in (dirs["process"] / "report-figures").iterdir())
    assert len(names) >= 7  # the truth figure too, on a synthetic run
    assert names == sorted(p.name for p in (dirs["thread"] / "report-figures").iterdir())
    for name in names:
        assert (dirs["process"] / "report-figures" / name).read_bytes() == \
            (dirs["thread"] / "report-figures" / name).read_bytes(), name


def test_cli_report_errors(tmp_path):
    result = invoke("report", tmp_path / "nowhere")
    assert result.exit_code == 1
    assert "nowhere: no such folder" in result.output
    (tmp_path / "empty").mkdir()
    result = invoke("report", tmp_path / "empty")
    assert result.exit_code == 1
    assert "not a calibration run folder" in result.output
    result = invoke("report")
    assert result.exit_code == 2
    assert "Missing argument 'RUN_DIR'" in result.output


def test_cli_compare_and_run_without_baselines(synthetic_run, tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    for p in sorted((synthetic_run.out_dir / "images").iterdir())[:6]:
        shutil.copy(p, photos / p.name)
    board = tmp_path / "board.yaml"
    board.write_text("board:\n  pattern: [9, 6]\n  square_size: 25 mm\ndetector:\n  method: opencv\n")
    out = tmp_path / "cmp"
    result = invoke("compare", "--images", photos, "--config", board, "--out", out, "--jobs", 2)
    assert result.exit_code == 0, result.output
    assert "On the 6 views every method found" in result.output
    assert not (out / "camera.yaml").exists() and not (out / "run.json").exists()
    report = _load(out / "report.json")
    assert report["methods"] == ["opencv", "subpixel-edge", "sb", "harris"]  # --method leads
    assert {p.name for p in (out / "compare").iterdir()} >= {"index.json", "opencv.json", "subpixel-edge.json"}
    # usage mistakes exit 2, data problems 1
    result = invoke("compare", "--images", photos, "--out", out)
    assert result.exit_code == 2 and "give --config FILE, or --pattern" in result.output
    result = invoke("compare", "--images", tmp_path / "missing", "--config", board, "--out", out)
    assert result.exit_code == 1 and "missing" in result.output

    out = tmp_path / "fast"
    result = invoke("run", "--images", photos, "--config", board, "--out", out, "--no-baselines", "--jobs", 2)
    assert result.exit_code == 0, result.output
    report = _load(out / "report.json")
    assert report["methods"] == ["opencv"]
    assert not (out / "compare").exists()
    assert report["summary"]["opencv"]["holdout_rms_px"] > 0


# --------------------------------------------------------------------------- real photos


def test_report_on_bouguet_left(data_dir, tmp_path):
    """A real run: the formats agree and the eq. (11) numbers are those of the saved corners."""
    from calib.config import parse_config
    from calib.pipeline import run_calibration
    from calib.report import build_report_or_reason

    images = data_dir / BOUGUET_LEFT
    if not images.is_dir():
        pytest.skip(f"{images} not present")
    config = parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"}})
    run_calibration(images, config, out_dir=tmp_path, jobs=2)
    assert build_report_or_reason(tmp_path, jobs=2, baseline_set="all") == ""
    report = _load(tmp_path / "report.json")
    assert report["methods"] == ["subpixel-edge", "opencv", "sb", "harris"]
    assert report["run"]["n_images"] == 13
    assert len(report["common_views"]) >= 12
    h_tables, h_verdict = html_tables(tmp_path / "report.html")
    m_tables, m_verdict = md_tables(tmp_path / "report.md")
    assert h_tables == m_tables and m_verdict == report["verdict"]["text"]
    for m, payload in _method_files(tmp_path).items():
        sq, n = 0.0, 0
        for im in _views(payload):
            if im["file"] in report["common_views"]:
                a, k = _eq11_by_hand(_arr(im["corners"]))
                sq, n = sq + a, n + k
        assert report["summary"][m]["eq11_image_px2"] == pytest.approx(sq / n, rel=1e-9)
    # calib's hold-out error is no worse than OpenCV's on this set (benchmarks/calibration.py real)
    s = report["summary"]
    assert s["subpixel-edge"]["holdout_rms_px"] <= s["opencv"]["holdout_rms_px"]


def test_mrcal_run_has_projection_uncertainty_map(synthetic_run, tmp_path):
    from calib.config import parse_config
    from calib.pipeline import run_calibration
    from calib.report import build_report_or_reason

    config = parse_config({"board": {"pattern": list(PATTERN), "square_size": "25 mm"},
                           "calibration": {"backend": "mrcal", "coefficients": 5}})
    run_calibration(synthetic_run.out_dir / "images", config, out_dir=tmp_path, jobs=2)
    assert build_report_or_reason(tmp_path, baselines=False, jobs=2) == ""
    report = _load(tmp_path / "report.json")
    assert report["run"]["backend"] == "mrcal"
    assert "uncertainty_map" in {f["name"] for f in report["figures"]}
    grid = report["usability"] and _load(tmp_path / "run.json")["calibration"]["projection_uncertainty_grid"]
    assert np.asarray(grid["sigma_px"]).shape == (13, 17)
    assert report["summary"]["subpixel-edge"]["holdout_rms_px"] < 0.05  # px; the views are clean
    import mrcal

    region = mrcal.cameramodel(str(tmp_path / "camera.cameramodel")).valid_intrinsics_region()
    assert region is not None and region.shape[1] == 2


def test_demo_writes_its_truth_for_the_report(tmp_path, monkeypatch):
    """``calib demo``'s run folder holds truth.json, so its report shows the error against the truth and the bound."""
    from calib.demo import run_demo
    from calib.report import build_report

    demo = run_demo(tmp_path, n_views=3, jobs=2, report=False)  # the report is built below, alone
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert [v["file"] for v in truth["views"]] == ["view00.png", "view01.png", "view02.png"]
    np.testing.assert_allclose(truth["camera"]["K"], demo.camera.K, rtol=0, atol=0)
    result = build_report(tmp_path, baselines=False, jobs=1)
    t = result.report["truth"]["methods"]["subpixel-edge"]
    assert t["n_corners"] == 3 * 54
    assert t["corner_rms_px"] <= 1.5 * t["crlb_rms_px"]
    # the report's projection error is the demo's own comparison with the true camera
    assert t["projection_rms_px"] == pytest.approx(demo.projection_error_px["rms"], rel=1e-6)


def test_cli_report_reads_a_run_folder_of_calib_0_1(synthetic_run, tmp_path):
    """calib 0.1.0 stored ``dataclasses.asdict(config)`` in run.json; calib report still rebuilds from it."""
    from calib.config import parse_square_size
    from calib.detect import cb_flags

    run_dir = tmp_path / "run"
    shutil.copytree(synthetic_run.out_dir, run_dir, ignore=shutil.ignore_patterns("images"))
    before = _load(run_dir / "report.json")
    payload = _load(run_dir / "run.json")
    config = payload["config"]
    size, unit = parse_square_size(config["board"]["square_size"])
    config["board"].update(square_size=size, unit=unit)
    config["detector"]["flags"] = cb_flags(config["detector"]["flags"])
    config["source"] = None
    (run_dir / "run.json").write_text(json.dumps(payload))
    result = invoke("report", run_dir, "--no-baselines", "--jobs", 1)
    assert result.exit_code == 0, result.output
    after = _load(run_dir / "report.json")
    assert after["summary"]["subpixel-edge"]["holdout_rms_px"] == pytest.approx(
        before["summary"]["subpixel-edge"]["holdout_rms_px"], rel=1e-9)
    # a stored config this version cannot read is named, with its key
    payload["config"]["calibration"]["backend"] = "ceres"
    (run_dir / "run.json").write_text(json.dumps(payload))
    result = invoke("report", run_dir, "--no-baselines", "--jobs", 1)
    assert result.exit_code == 1
    assert "Error: run.json: calibration.backend: expected one of opencv, mrcal; got 'ceres'" in result.output


def test_first_section_is_the_verdict_on_the_calibration(synthetic_run):
    """The report opens with the calibration's usability, its checks, every parameter, the maps and the advice."""
    from calib.report.usability import LEVELS

    out = synthetic_run.out_dir
    report = _load(out / "report.json")
    u = report["usability"]
    assert u["level"] in LEVELS
    # 8 clean views, tilted up to 40 degrees: usable everywhere at the 1 px level
    assert u["level"] == "whole image", u["text"]
    run = _load(out / "run.json")
    sigma = np.asarray(run["calibration"]["projection_uncertainty_grid"]["sigma_px"], dtype=float)
    assert f"at most {np.nanmax(sigma):#.3g} px everywhere" in u["text"]
    names = [p["name"] for p in u["parameters"]]
    assert names == run["calibration"]["param_names"] and {"k1", "k2", "p1", "p2", "k3"} <= set(names)
    text = (out / "report.html").read_text(encoding="utf-8")
    head, _, rest = u["text"].partition(": ")
    assert text.index('id="usable"') < text.index('id="fig-uncertainty_map"') < text.index('id="advice"') \
        < text.index('id="comparison"') < text.index('id="verdict"')
    assert f"<strong>{head}:</strong> {rest}" in text.replace("&#x27;", "'")
    h_tables, _ = html_tables(out / "report.html")
    assert [r[0] for r in h_tables["parameters"][1:]] == names
    assert h_tables["usability-checks"][0] == ["check", "value", "threshold", "passed", "what"]
    md = (out / "report.md").read_text(encoding="utf-8")
    assert md.index("## Is the calibration usable?") < md.index("## Detector comparison")
    assert f"**{head}:** {rest}" in md
    for advice in u["coverage"]["advice"]:
        assert f"- {advice}" in md


_COVERAGE_PNG = """
import hashlib, sys
import numpy as np
from calib.report import plots
if sys.argv[1] == "warm":
    plots.warm_up()
rng = np.random.default_rng(3)
corners = rng.uniform(0, 639, size=(4, 54, 2)).reshape(4, 54, 2) * [1.0, 0.75]
print(hashlib.sha256(plots.plot_coverage(corners, (9, 6), (640, 480))).hexdigest())
"""


def test_plotting_warm_up_leaves_the_figures_the_same():
    """calib run warms matplotlib up in a thread during the detection; the figures must not change by a byte."""
    import sys

    digests = {mode: subprocess.run([sys.executable, "-c", _COVERAGE_PNG, mode], capture_output=True, text=True,
                                    check=True).stdout.strip() for mode in ("cold", "warm")}
    assert len(digests["cold"]) == 64
    assert digests["warm"] == digests["cold"]


def test_plotting_warm_up_starts_one_thread_per_process():
    from calib.report.build import start_plotting_warm_up

    first = start_plotting_warm_up()
    assert start_plotting_warm_up() is first
    first.join(timeout=60)
    assert not first.is_alive()


def test_report_notes_a_preview_left_out_when_the_photos_are_gone(synthetic_run, tmp_path):
    """``calib report`` after the image folder was moved: the numbers are there, and a note says why no preview."""
    import shutil

    from calib.config import parse_config
    from calib.pipeline import run_calibration
    from calib.report import build_report_or_reason

    images = tmp_path / "photos"
    shutil.copytree(synthetic_run.out_dir / "images", images)
    out = tmp_path / "run"
    config = parse_config({"board": {"pattern": list(PATTERN), "square_size": "25 mm"}})
    run_calibration(images, config, out_dir=out, jobs=1)
    shutil.rmtree(images)
    assert build_report_or_reason(out, baselines=False, jobs=1) == ""
    report = _load(out / "report.json")
    assert "undistorted" not in {f["name"] for f in report["figures"]}
    notes = [n for n in report["notes"] if "undistorted preview" in n]
    assert notes == [f"the undistorted preview is left out: the run's image folder {images} is not found"]
    page = (out / "report.html").read_text()
    assert notes[0] in page or html.escape(notes[0]) in page


def test_figures_drawn_ahead_are_used_only_for_the_same_inputs(synthetic_run, tmp_path, monkeypatch):
    """build_report(ahead=...) takes the figures submitted before run.json was read when their inputs equal
    run.json's, and draws them again when they do not (here: corners moved by 5 px)."""
    from calib.report import build_report
    from calib.report.build import figures_ahead, submit_own_figures
    from calib.report.figproc import FigureProcess, start_figure_process

    dirs = {}
    for mode in ("plain", "same", "other"):
        dirs[mode] = tmp_path / mode
        shutil.copytree(synthetic_run.out_dir, dirs[mode], ignore=shutil.ignore_patterns("images", "report*"))
    build_report(dirs["plain"], detect=False, jobs=1)
    assert start_figure_process() is not None
    payload = _load(dirs["same"] / "run.json")
    submitted = []
    submit = FigureProcess.submit

    def recorded(self, calls):
        submitted.append(sorted(calls))
        return submit(self, calls)

    monkeypatch.setattr(FigureProcess, "submit", recorded)
    ahead = figures_ahead()
    assert ahead is not None
    submit_own_figures(ahead, payload)
    assert submitted == [["coverage"], ["uncertainty_map"]]
    build_report(dirs["same"], detect=False, jobs=1, ahead=ahead)
    assert submitted[2:] == [["board_error", "residual_histogram", "residual_vectors"],  # none drawn twice
                             ["eq11_views", "view_errors"]]  # the per-view charts: 4 methods compared
    moved = json.loads(json.dumps(payload))
    for im in moved["images"]:
        if im.get("corners") is not None:
            im["corners"] = [[x + 5.0, y] if x is not None else [x, y] for x, y in im["corners"]]
    submitted.clear()
    ahead = figures_ahead()
    assert ahead is not None
    submit_own_figures(ahead, moved)
    build_report(dirs["other"], detect=False, jobs=1, ahead=ahead)
    assert ["coverage"] in submitted[2:]  # drawn again, from run.json
    assert ["uncertainty_map"] not in submitted[2:]  # the same inputs: not drawn again
    for mode in ("same", "other"):
        for name in ("coverage.png", "uncertainty_map.png", "residual_vectors.png"):
            assert (dirs[mode] / "report-figures" / name).read_bytes() == \
                (dirs["plain"] / "report-figures" / name).read_bytes(), (mode, name)


def test_the_runs_holdouts_are_fitted_beside_the_baselines_calibration(synthetic_run, tmp_path, monkeypatch):
    """With the baselines detected now, the run's own Gauss-Newton hold-outs are fitted in a thread while the
    baselines calibrate; the baselines' after them, in the report's thread; the numbers are those of a report
    that fits all of them in its own thread (calib report)."""
    import threading

    import calib.report.build as build_mod
    from calib.report import build_report

    run_dir = tmp_path / "run"
    shutil.copytree(synthetic_run.out_dir, run_dir, ignore=shutil.ignore_patterns("images", "report*", "compare"))
    fitted = []
    fast = build_mod._fast_holdouts

    def recorded(m, *args, **kwargs):
        fitted.append((m.method, threading.current_thread().name))
        return fast(m, *args, **kwargs)

    monkeypatch.setattr(build_mod, "_fast_holdouts", recorded)
    first = build_report(run_dir, jobs=1, baseline_set="cheap").report
    assert fitted[0] == ("subpixel-edge", "calib-report-holdout")
    assert [t for _, t in fitted[1:]] == ["MainThread"] * (len(first["methods"]) - 1)
    fitted.clear()
    again = build_report(run_dir, detect=False, jobs=1).report  # every fit in the report's thread
    assert all(t == "MainThread" for _, t in fitted) and len(fitted) == len(first["methods"])
    for m in first["methods"]:
        assert again["summary"][m]["holdout_rms_px"] == first["summary"][m]["holdout_rms_px"]
    assert [v["methods"] for v in again["views"]] == [v["methods"] for v in first["views"]]


def test_the_per_view_charts_are_drawn_by_the_figure_process(synthetic_run, tmp_path, monkeypatch):
    """With 3 methods or more the per-view bar charts go to the figure process too (they came to the figures'
    assembly already drawn), not to matplotlib in calib's own process; the same bytes as drawn here."""
    import calib.report.build as build_mod
    from calib.report import build_report
    from calib.report.figproc import draw_all, start_figure_process

    run_dir = tmp_path / "run"
    shutil.copytree(synthetic_run.out_dir, run_dir, ignore=shutil.ignore_patterns("images", "report*"))
    assert start_figure_process() is not None
    seen = {}
    figures = build_mod._figures

    def recorded(methods, report, arrays, folder, prerendered=None):
        seen.update(prerendered or {})
        seen["report"] = report
        return figures(methods, report, arrays, folder, prerendered)

    monkeypatch.setattr(build_mod, "_figures", recorded)
    build_report(run_dir, detect=False, jobs=1)
    assert len(seen["report"]["methods"]) >= 3
    assert isinstance(seen["view_errors"], bytes) and isinstance(seen["eq11_views"], bytes)
    here = draw_all(build_mod._per_view_figure_calls(seen["report"]))
    for name in ("view_errors", "eq11_views"):
        assert here[name] == seen[name] == (run_dir / "report-figures" / f"{name}.png").read_bytes(), name
