"""The rough edges a new user hits (issue: usable calibration): each defect with the test that caught it.

Warnings once and in one path form; a reused output folder holds one run; Ctrl-C during the report
leaves --out as it was; a pattern smaller than the board stops the run; the pattern suggestion is
fast; the summary names what it wrote and the images it skipped.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from calib.cli import main

@pytest.fixture(scope="module")
def photos9x6(rendered_photos):
    """Nine rendered 640x480 photos of a 9x6 board (conftest)."""
    return rendered_photos(9)


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for p in sorted(src.iterdir()):
        shutil.copy(p, dst / p.name)
    return dst


def _invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], prog_name="calib", catch_exceptions=False)


# ----------------------------------------------------------------------------- 1. each problem once


def test_image_problems_are_printed_once_in_one_path_form(board_yaml, photos9x6, tmp_path, monkeypatch):
    photos = _copy(photos9x6, tmp_path / "photos")
    (photos / "junk.png").write_bytes(b"not a png")
    small = cv2.imread(str(photos / "img00.png"))
    cv2.imwrite(str(photos / "odd.png"), small[:-2, :-2])
    cfg = board_yaml(tmp_path, extra="images:\n  size_mismatch: skip\n")
    monkeypatch.chdir(tmp_path)
    r = _invoke("run", "--images", "photos", "--config", cfg, "--out", "out", "--jobs", 1, "--baselines", "all")
    assert r.exit_code == 0, r.output
    assert r.stderr.count("junk.png") == 1, r.stderr
    assert r.stderr.count("odd.png") == 1, r.stderr
    assert "warning: photos/junk.png: not an image or truncated (skipped)" in r.stderr
    assert str(tmp_path / "photos") not in r.stderr  # the form the user typed, not an absolute one
    assert "  unreadable: junk.png" in r.stdout and "  size mismatch: odd.png" in r.stdout


# ----------------------------------------------------------------------------- 2. one run per folder


def test_reused_output_folder_keeps_no_file_of_the_earlier_run(board_yaml, photos9x6, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    for name in ("camera_info.yaml", "report.html", "report.json", "camera.yaml"):
        (out / name).write_text("from the earlier run of the other camera")
    (out / "compare").mkdir()
    (out / "compare" / "sb.json").write_text("{}")
    (out / "my-notes.txt").write_text("not calib's")
    r = _invoke("run", "--images", photos9x6, "--config", board_yaml(tmp_path), "--out", out, "--jobs", 1,
                "--no-report")
    assert r.exit_code == 0, r.output
    names = sorted(p.name for p in out.iterdir())
    assert names == ["camera.yaml", "corners.vnl", "my-notes.txt", "run.json"], names
    assert "earlier run" not in (out / "camera.yaml").read_text()
    assert (out / "my-notes.txt").read_text() == "not calib's"


# ----------------------------------------------------------------------------- 3. Ctrl-C in the report


def test_real_sigint_during_the_report_leaves_the_output_folder_as_it_was(board_yaml, photos9x6, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "camera.yaml").write_text("previous result")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-c", "from calib.cli import main; main()", "run", "--images",
                             str(photos9x6), "--config", str(board_yaml(tmp_path)), "--out", str(out), "--jobs", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 120
    in_report = False
    while time.monotonic() < deadline and proc.poll() is None:
        # the calibration's files are in the staging folder: the report stage has begun
        if any(p.name == "run.json" for p in out.glob(".calib-run-*/*")):
            in_report = True
            break
        time.sleep(0.02)
    assert in_report, "the run finished or failed before its report began"
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Interrupted; no output was left half-written." in stderr
    assert "Traceback" not in stderr
    assert sorted(p.name for p in out.iterdir()) == ["camera.yaml"]
    assert (out / "camera.yaml").read_text() == "previous result"
    assert "wrote" not in stdout


# ----------------------------------------------------------------------------- 4. pattern smaller than the board


@pytest.mark.parametrize("cols", [8, 7])
def test_a_pattern_smaller_than_the_board_stops_the_run(photos9x6, tmp_path, cols):
    from calib.config import parse_config
    from calib.errors import ConfigError
    from calib.observations import STATUS_FOUND, ImageRecord, Observation
    from calib.pipeline import check_pattern_not_smaller

    config = parse_config({"board": {"pattern": [cols, 6], "square_size": "25 mm"}})
    records = []
    for p in sorted(photos9x6.iterdir())[:3]:
        obs = Observation.full_view("camera", p.name, np.zeros((cols * 6, 2)), path=p, image_size=(640, 480))
        records.append(ImageRecord(p, STATUS_FOUND, image_size=(640, 480), observation=obs))
    with pytest.raises(ConfigError, match=rf"board.pattern: \[{cols}, 6\] is smaller than the board in the images "
                                          rf"\(the board finder sees \[9, 6\] in img00.png.*set board.pattern: \[9, 6\]"):
        check_pattern_not_smaller(records, config)
    right = parse_config({"board": {"pattern": [9, 6], "square_size": "25 mm"}})
    check_pattern_not_smaller(records, right)  # the board's own size passes


def test_pattern_8x6_on_the_real_9x6_board_through_the_cli(data_dir, tmp_path):
    """OpenCV's finder takes 8x6 on the Bouguet photos (12 views before); the run must stop."""
    images = data_dir / "opencv-bouguet-stereo-640x480" / "left"
    if not images.is_dir():
        pytest.skip(f"{images} not present")
    r = _invoke("run", "--images", images, "--pattern", "8x6", "--square-size", "30mm", "--out", tmp_path / "out",
                "--jobs", 2, "--no-report")
    assert r.exit_code == 1
    assert "board.pattern: [8, 6] is smaller than the board in the images" in r.stderr
    assert "set board.pattern: [9, 6]" in r.stderr
    assert not (tmp_path / "out" / "camera.yaml").exists()


# ----------------------------------------------------------------------------- 5. the suggestion is fast


def test_wrong_pattern_suggestion_within_5_seconds(photos9x6):
    from calib.pipeline import suggest_pattern

    paths = sorted(photos9x6.iterdir())
    t0 = time.perf_counter()
    found = suggest_pattern(paths, (12, 4))
    seconds = time.perf_counter() - t0
    assert [s for _, s in found] == [(9, 6)] * 3
    assert seconds <= 5.0, f"{seconds:.1f} s"


# ----------------------------------------------------------------------------- 6. summary, help, docs


def test_summary_names_the_report_and_the_images_without_a_board(board_yaml, photos9x6, tmp_path):
    photos = _copy(photos9x6, tmp_path / "photos")
    cv2.imwrite(str(photos / "blank.png"), np.full((480, 640), 128, np.uint8))
    out = tmp_path / "out"
    r = _invoke("run", "--images", photos, "--config", board_yaml(tmp_path), "--out", out, "--jobs", 2)
    assert r.exit_code == 0, r.output
    assert "  no board: blank.png" in r.stdout
    assert f"wrote {out / 'report.html'}" in r.stdout
    assert re.search(r"^calibration: (Usable|Not usable)", r.stdout, re.M), r.stdout
    report = json.loads((out / "report.json").read_text())
    assert report["methods"] == ["opencv", "subpixel-edge"]  # by default only the cheap baseline
    assert report["run"]["folder"] == str(out.resolve())  # not the staging folder it was built in
    counts = report["run"]["image_counts"]
    assert counts["no board"] == 1 and counts.get("used", 0) + counts.get("rejected", 0) == 9, counts
    assert not list(out.glob(".calib-*"))


def test_report_help_and_no_report_notes(board_yaml, photos9x6, tmp_path):
    r = _invoke("report", "--help")
    assert "hold-out calibrations" in r.stdout and "reading and detecting" not in r.stdout
    out = tmp_path / "out"
    assert _invoke("run", "--images", photos9x6, "--config", board_yaml(tmp_path), "--out", out, "--jobs", 1,
                   "--no-report").exit_code == 0
    r = _invoke("report", out, "--jobs", 1)
    assert r.exit_code == 0, r.output
    assert "no other method to compare with" not in r.stdout
    assert "Only opencv's corners are in this run folder, so no detector is compared." in r.stdout
    assert "baselines off" not in r.stdout and "--no-report or --baselines none" in r.stdout
    assert r.stdout.startswith("calibration: ")


def test_user_docs_name_no_internal_issue_and_show_compare_options():
    root = Path(__file__).resolve().parents[1]
    import re as _re

    for doc in [root / "README.md", *(root / "docs").glob("*.md")]:
        text = doc.read_text(encoding="utf-8")
        assert not _re.search(r"\bissue\s*#?\d+|#\d{1,3}\b", text, _re.I), doc.name
    cli = (root / "docs" / "cli.md").read_text(encoding="utf-8")
    synopsis = cli[cli.index("calib compare"):][:600]
    for option in ("--backend", "--pattern", "--square-size"):
        assert option in synopsis, option


import re  # noqa: E402  (used above, at call time)


def test_the_runs_own_figures_are_drawn_before_its_files_are_written(board_yaml, photos9x6, tmp_path, monkeypatch):
    """The coverage goes to the figure process right after the detection, the uncertainty map right after the
    calibration, the residual figures right after the baseline's calibration (before compare/ is written and read
    back); the report takes them from there (no second drawing), with the bytes a rebuilt report draws from the
    files."""
    import calib.io.run_json
    import calib.pipeline
    from calib.report.figproc import FigureProcess

    events = []
    submit, write, write_json = FigureProcess.submit, calib.pipeline.write_run_files, calib.io.run_json.write_run_json
    calibrate = calib.pipeline.calibrate_records

    def calibrated(*args, **kwargs):
        events.append("calibrate")
        return calibrate(*args, **kwargs)

    def submitted(self, calls):
        events.append(",".join(sorted(calls)))
        return submit(self, calls)

    def written(*args, **kwargs):
        events.append("write")
        return write(*args, **kwargs)

    def written_json(path, *args, **kwargs):
        events.append(Path(path).name)
        return write_json(path, *args, **kwargs)

    monkeypatch.setattr(FigureProcess, "submit", submitted)
    monkeypatch.setattr(calib.pipeline, "write_run_files", written)
    monkeypatch.setattr(calib.io.run_json, "write_run_json", written_json)
    monkeypatch.setattr(calib.pipeline, "calibrate_records", calibrated)
    out = tmp_path / "out"
    r = _invoke("run", "--images", photos9x6, "--config", board_yaml(tmp_path), "--out", out, "--jobs", 2)
    assert r.exit_code == 0, r.output
    # each figure is submitted once, coverage and residuals before the files they are read back from
    assert events == ["coverage", "calibrate", "uncertainty_map", "write", "run.json", "calibrate",
                      "residual_vectors", "residual_histogram", "board_error", "subpixel-edge.json", "index.json",
                      "report.json"], events
    figures = {p.name: p.read_bytes() for p in (out / "report-figures").iterdir()}
    assert {"coverage.png", "uncertainty_map.png"} <= set(figures)
    monkeypatch.undo()
    r = _invoke("report", out, "--jobs", 1)
    assert r.exit_code == 0, r.output
    for name in ("coverage.png", "uncertainty_map.png", "residual_vectors.png", "board_error.png"):
        assert (out / "report-figures" / name).read_bytes() == figures[name], name


def test_ctrl_c_while_the_files_are_written_stops_the_figures_drawn_ahead(board_yaml, photos9x6, tmp_path,
                                                                           monkeypatch):
    """A run interrupted after its own figures were submitted and before its report took them: --out stays as it
    was, and the figure process, which would draw them for no one, is stopped."""
    import time as time_

    import calib.pipeline
    from calib.report.figproc import running_figure_process

    pids = []
    calibrate = calib.pipeline.run_calibration

    def busy_figure_process(*args, **kwargs):
        result = calibrate(*args, **kwargs)
        process = running_figure_process()
        assert process is not None
        pids.append(process.pid)
        process.submit({"busy": (time_.sleep, (60,), {})})  # the run's own figures queue behind it
        return result

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(calib.pipeline, "run_calibration", busy_figure_process)
    monkeypatch.setattr(calib.pipeline, "write_run_files", interrupted)
    out = tmp_path / "out"
    out.mkdir()
    (out / "camera.yaml").write_text("previous result")
    r = CliRunner().invoke(main, ["run", "--images", str(photos9x6), "--config", str(board_yaml(tmp_path)),
                                  "--out", str(out), "--jobs", "2"], prog_name="calib")
    assert r.exit_code == 130, r.output
    assert sorted(p.name for p in out.iterdir()) == ["camera.yaml"]
    assert (out / "camera.yaml").read_text() == "previous result"
    assert running_figure_process() is None
    with pytest.raises(ProcessLookupError):
        os.kill(pids[0], 0)
