"""The ``calib`` command through click's test runner: outputs, numbers, bad inputs, exit codes."""

import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from calib.cli import main

@pytest.fixture(scope="session")
def photo_dir(rendered_photos):
    """Seven rendered 640x480 photos of a 9x6 board with blur, noise and barrel distortion (conftest)."""
    return rendered_photos(7)


def copy_photos(photo_dir, tmp_path, n=None):
    dst = tmp_path / "photos"
    dst.mkdir()
    for p in sorted(photo_dir.iterdir())[:n]:
        shutil.copy(p, dst / p.name)
    return dst


def invoke(*args, report=False):
    """Run the CLI; ``calib run`` skips the report unless `report` (it is tested with a stub below)."""
    args = [str(a) for a in args]
    if args and args[0] == "run" and not report and "--help" not in args:
        args.append("--no-report")
    return CliRunner().invoke(main, args, prog_name="calib", catch_exceptions=False)


def summary_value(stdout, name):
    m = re.search(rf"^\s+{name} =\s+([-0-9.]+) \+- ([0-9.]+) px$", stdout, re.M)
    assert m, stdout
    return float(m.group(1)), float(m.group(2))


# --------------------------------------------------------------------------- help and version


def test_help_reads_well():
    r = invoke("--help")
    assert r.exit_code == 0
    for word in ("run", "detect", "demo", "Exit codes", "calib demo"):
        assert word in r.output
    for cmd in ("run", "detect", "demo"):
        r = invoke(cmd, "--help")
        assert r.exit_code == 0
        assert re.search(rf"Example:\s+calib {cmd} ", r.output), r.output


def test_version():
    r = invoke("--version")
    assert r.exit_code == 0 and re.fullmatch(r"calib \d+\.\d+\.\d+\S*\n", r.output)


# --------------------------------------------------------------------------- run


@pytest.fixture(scope="module")
def default_run(board_yaml, photo_dir, tmp_path_factory):
    """``calib run`` with the default detector (subpixel-edge) on the rendered photos."""
    tmp = tmp_path_factory.mktemp("run")
    cfg = board_yaml(tmp, method="subpixel-edge")
    r = invoke("run", "--images", photo_dir, "--config", cfg, "--out", tmp / "out", "--jobs", 1)
    return r, tmp / "out"


def test_run_writes_files_and_prints_the_numbers(default_run, rendered_photos):
    r, out = default_run
    assert r.exit_code == 0, r.output
    assert "images: 7, used 7, rejected 0, no board 0, unreadable 0" in r.output
    assert re.search(r"RMS reprojection error: 0\.\d+ px", r.output)
    for name in ("camera.yaml", "corners.vnl", "run.json"):
        assert (out / name).is_file()
        assert f"wrote {out / name}" in r.output
    assert not list(out.glob(".*"))  # no temporary or staging files left
    fs = cv2.FileStorage(str(out / "camera.yaml"), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    std = fs.getNode("std_dev_intrinsics").mat().ravel()
    fs.release()
    K_true = rendered_photos.K
    for i, (name, true) in enumerate([("fx", K_true[0, 0]), ("fy", K_true[1, 1]), ("cx", K_true[0, 2]),
                                      ("cy", K_true[1, 2])]):
        value, sigma = summary_value(r.output, name)
        file_value = K[(0, 1, 0, 1)[i], (0, 1, 2, 2)[i]]
        assert value == pytest.approx(file_value, abs=1e-3)
        assert sigma == pytest.approx(std[i], abs=1e-3)
        assert abs(file_value - true) < 5 * std[i] + 0.05, name  # 5 sigma, plus rendering model error


def test_run_json_records_every_image(default_run):
    _, out = default_run
    run = json.loads((out / "run.json").read_text())
    assert run["pattern_size"] == [9, 6] and run["image_size"] == [640, 480]
    assert [im["status"] for im in run["images"]] == ["used"] * 7
    im = run["images"][0]
    assert im["method"] == "subpixel-edge" and len(im["corners"]) == 54 and len(im["residuals_px"]) == 54
    assert len(im["sigma_px"]) == 54 and im["view_rms_px"] > 0
    assert run["calibration"]["rms_px"] > 0 and run["calibration"]["param_names"][:4] == ["fx", "fy", "cx", "cy"]
    assert set(run["calibration"]["projection_uncertainty_px"]) == {"centre", "top-left", "top-right",
                                                                     "bottom-left", "bottom-right"}
    rows = [line.split() for line in (out / "corners.vnl").read_text().splitlines()[1:]]
    assert len(rows) == 7 * 54 and rows[0][0] == "img00.png"
    assert float(rows[0][1]) == pytest.approx(im["corners"][0][0], abs=1e-4)


def test_run_options_override_the_config(board_yaml, photo_dir, tmp_path):
    cfg = board_yaml(tmp_path, method="subpixel-edge")
    r = invoke("run", "--images", photo_dir, "--config", cfg, "--out", tmp_path / "out", "--jobs", 2,
               "--method", "opencv", "--backend", "mrcal", "--ros")
    assert r.exit_code == 0, r.output
    assert "LENSMODEL_OPENCV5 (mrcal backend)" in r.output
    run = json.loads((tmp_path / "out" / "run.json").read_text())
    assert {im["method"] for im in run["images"]} == {"opencv"}
    assert run["calibration"]["backend"] == "mrcal"
    import mrcal

    m = mrcal.cameramodel(str(tmp_path / "out" / "camera.cameramodel"))
    assert m.intrinsics()[0] == "LENSMODEL_OPENCV5"
    assert (tmp_path / "out" / "camera_info.yaml").is_file()


def test_run_without_config_file(photo_dir, tmp_path):
    r = invoke("run", "--images", photo_dir, "--pattern", "9x6", "--square-size", "25mm", "--method", "opencv",
               "--out", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 0, r.output
    assert (tmp_path / "out" / "camera.yaml").is_file()


def test_detect_writes_corner_files_only(photo_dir, tmp_path):
    r = invoke("detect", "--images", photo_dir, "--pattern", "9x6", "--method", "opencv", "--out", tmp_path / "o",
               "--jobs", 1)
    assert r.exit_code == 0, r.output
    assert "board found in 7" in r.output
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["corners.vnl", "run.json"]
    run = json.loads((tmp_path / "o" / "run.json").read_text())
    assert run["calibration"] is None and {im["status"] for im in run["images"]} == {"found"}


# --------------------------------------------------------------------------- bad input


def test_missing_folder(board_yaml, tmp_path):
    cfg = board_yaml(tmp_path)
    r = invoke("run", "--images", tmp_path / "nope", "--config", cfg, "--out", tmp_path / "out")
    assert r.exit_code == 1
    assert r.stderr == f"Error: {tmp_path / 'nope'}: no such folder\n"
    assert not (tmp_path / "out").exists()


def test_empty_folder(board_yaml, tmp_path):
    cfg = board_yaml(tmp_path)
    (tmp_path / "empty").mkdir()
    r = invoke("run", "--images", tmp_path / "empty", "--config", cfg, "--out", tmp_path / "out")
    assert r.exit_code == 1 and "empty: no images (jpg" in r.stderr


def test_unreadable_files_are_skipped_with_a_warning(board_yaml, photo_dir, tmp_path):
    photos = copy_photos(photo_dir, tmp_path)
    (photos / "junk.png").write_text("not a png")
    data = (photos / "img00.png").read_bytes()
    (photos / "cut.png").write_bytes(data[: len(data) // 2])
    cfg = board_yaml(tmp_path)
    r = invoke("run", "--images", photos, "--config", cfg, "--out", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 0, r.output
    assert f"warning: {photos / 'junk.png'}: not an image or truncated (skipped)" in r.stderr
    assert f"warning: {photos / 'cut.png'}: not an image or truncated (skipped)" in r.stderr
    assert re.search(r"images: 9, used \d, rejected \d, no board 0, unreadable 2", r.output)
    run = json.loads((tmp_path / "out" / "run.json").read_text())
    status = {im["file"]: im["status"] for im in run["images"]}
    assert status.pop("junk.png") == "unreadable" and status.pop("cut.png") == "unreadable"
    assert set(status.values()) <= {"used", "rejected"}


def test_image_without_board_is_recorded(board_yaml, photo_dir, tmp_path):
    photos = copy_photos(photo_dir, tmp_path)
    cv2.imwrite(str(photos / "wall.png"), np.full((480, 640), 128, np.uint8))
    r = invoke("run", "--images", photos, "--config", board_yaml(tmp_path), "--out", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 0, r.output
    assert "no board 1" in r.output
    run = json.loads((tmp_path / "out" / "run.json").read_text())
    wall = next(im for im in run["images"] if im["file"] == "wall.png")
    assert wall["status"] == "no board" and "board not found" in wall["reason"]
    assert "wall.png - - -" in (tmp_path / "out" / "corners.vnl").read_text()


def test_images_of_different_sizes(board_yaml, photo_dir, tmp_path):
    photos = copy_photos(photo_dir, tmp_path)
    img = cv2.imread(str(photos / "img01.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(photos / "img01.png"), cv2.copyMakeBorder(img, 0, 1, 0, 1, cv2.BORDER_REPLICATE))
    r = invoke("run", "--images", photos, "--config", board_yaml(tmp_path), "--out", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 1
    assert "images differ in size: most are 640x480, but img01.png (641x481)" in r.stderr
    assert "images.size_mismatch: skip" in r.stderr
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())
    cfg = board_yaml(tmp_path, extra="images:\n  size_mismatch: skip\n", name="skip.yaml")
    r = invoke("run", "--images", photos, "--config", cfg, "--out", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 0, r.output
    assert "size mismatch 1" in r.output
    run = json.loads((tmp_path / "out" / "run.json").read_text())
    odd = next(im for im in run["images"] if im["file"] == "img01.png")
    assert odd["status"] == "size mismatch" and odd["reason"] == "641x481, not 640x480 like the others"


def test_too_few_views(board_yaml, photo_dir, tmp_path):
    photos = copy_photos(photo_dir, tmp_path, n=2)
    out = tmp_path / "out"
    out.mkdir()
    (out / "camera.yaml").write_text("previous result")
    r = invoke("run", "--images", photos, "--config", board_yaml(tmp_path), "--out", out, "--jobs", 1)
    assert r.exit_code == 1
    assert "too few usable views to calibrate: 2 found, 3 needed (2 images: 2 found)" in r.stderr
    assert (out / "camera.yaml").read_text() == "previous result"  # nothing half-written or replaced
    assert [p.name for p in out.iterdir()] == ["camera.yaml"]


def test_pattern_that_matches_no_image(photo_dir, tmp_path):
    photos = copy_photos(photo_dir, tmp_path, n=3)
    cfg = tmp_path / "wrong.yaml"
    cfg.write_text("board:\n  pattern: [8, 6]\n  square_size: 25 mm\ndetector:\n  method: opencv\n")
    r = invoke("run", "--images", photos, "--config", cfg, "--out", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 1
    assert f"Error: {cfg}: board.pattern: no image in {photos} shows a board of [8, 6] inner corners" in r.stderr
    assert "check board.pattern" in r.stderr
    assert "the board finder accepts [9, 6] in img00.png" in r.stderr


def test_broken_yaml_names_the_line(tmp_path, photo_dir):
    cfg = tmp_path / "broken.yaml"
    cfg.write_text("board:\n  pattern: [9, 6\n  square_size: 25 mm\n")
    r = invoke("run", "--images", photo_dir, "--config", cfg)
    assert r.exit_code == 1 and re.match(rf"Error: {re.escape(str(cfg))}:3:\d+: invalid YAML", r.stderr)


def test_invalid_key_names_the_key(board_yaml, tmp_path, photo_dir):
    cfg = board_yaml(tmp_path, extra="  backend: ceres\n")
    r = invoke("run", "--images", photo_dir, "--config", cfg)
    assert r.exit_code == 1
    assert r.stderr == f"Error: {cfg}:8: calibration.backend: expected one of opencv, mrcal; got 'ceres'\n"


def test_missing_config_file(tmp_path, photo_dir):
    r = invoke("run", "--images", photo_dir, "--config", tmp_path / "none.yaml")
    assert r.exit_code == 1 and "none.yaml: no such config file" in r.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        (["run", "--bogus"], "No such option '--bogus'"),
        (["run", "--images", "x", "--pattern", "9x6", "--square-size", "1mm", "--backend", "ceres"], "'ceres' is not one of"),
        (["run", "--config", "x.yaml"], "Missing option '--images'"),
        (["run", "--images", "x"], "give --config FILE, or --pattern COLSxROWS"),
        (["run", "--images", "x", "--pattern", "9x6"], "give --square-size"),
        (["run", "--images", "x", "--pattern", "9"], "Invalid value for '--pattern'"),
        (["run", "--images", "x", "--pattern", "9x6", "--square-size", "30"], "with its unit (mm, cm, m, in), like '30 mm'; got '30'"),
        (["run", "--images", "x", "--pattern", "9x6", "--square-size", "1mm", "--jobs", "0"], "Invalid value for '--jobs'"),
        (["demo", "--views", "2"], "Invalid value for '--views'"),
        (["calibrate"], "No such command 'calibrate'"),
    ],
)
def test_usage_mistakes_exit_2(args, message):
    r = invoke(*args)
    assert r.exit_code == 2, r.output
    assert message in r.stderr
    assert "Try 'calib" in r.stderr


def test_ctrl_c_exits_130(board_yaml, monkeypatch, tmp_path, photo_dir):
    import calib.pipeline

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(calib.pipeline, "run_calibration", interrupted)
    r = invoke("run", "--images", photo_dir, "--config", board_yaml(tmp_path))
    assert r.exit_code == 130 and "Interrupted" in r.stderr


def test_interrupt_stops_the_workers(monkeypatch, tmp_path):
    """A Ctrl-C while workers run terminates them and leaves nothing running."""
    import calib.parallel as parallel

    calls = []

    def fake_as_completed(futures):
        calls.append(len(futures))
        raise KeyboardInterrupt

    monkeypatch.setattr(parallel, "as_completed", fake_as_completed)
    with pytest.raises(KeyboardInterrupt):
        parallel.parallel_map(pow, [(2, 3), (3, 2)], jobs=2, progress=False, desc="x", unit="x")
    assert calls == [2]


# --------------------------------------------------------------------------- demo


def test_demo_prints_truth_next_to_the_recovered_values(tmp_path):
    r = invoke("demo", "--views", 4, "--jobs", 2, "--method", "opencv", "--out", tmp_path / "demo")
    assert r.exit_code == 0, r.output
    assert re.search(r"^\s+true\s+recovered\s+1-sigma\s+error$", r.output, re.M)
    m = re.search(r"^fx\s+([-0-9.]+)\s+([-0-9.]+)\s+([0-9.]+)\s+([-+0-9.]+)$", r.output, re.M)
    assert m, r.output
    true, got, sigma, err = map(float, m.groups())
    assert true == pytest.approx(762.722, abs=1e-3)  # 1280 px across an 80 degree field of view
    assert abs(got - true) < 5 * sigma + 0.1
    assert "projection error over the image: RMS" in r.output
    assert len(list((tmp_path / "demo" / "images").glob("view*.png"))) == 4
    assert (tmp_path / "demo" / "camera.yaml").is_file()
    # the summary names every file the demo wrote, the report too
    assert f"wrote {tmp_path / 'demo' / 'report.html'}" in r.output and (tmp_path / "demo" / "report.html").is_file()


@pytest.fixture
def fake_report(monkeypatch):
    """calib.report's build_report replaced by a stand-in that records its calls (or fails)."""
    import types

    import calib.report.build

    record = types.SimpleNamespace(calls=[], fail=False)

    def build_report(run_dir, **options):
        record.calls.append((Path(run_dir), options))
        if record.fail:
            raise RuntimeError("plotting exploded")

    monkeypatch.setattr(calib.report.build, "build_report", build_report)
    return record


def test_run_calls_the_report_hook(board_yaml, photo_dir, tmp_path, fake_report):
    out = tmp_path / "out"
    r = invoke("run", "--images", photo_dir, "--config", board_yaml(tmp_path), "--out", out, "--jobs", 1,
               report=True)
    assert r.exit_code == 0, r.output
    # the report is built in the run's staging folder, beside the run's files, and published with them
    [(run_dir, options)] = fake_report.calls
    assert run_dir.parent == out and run_dir.name.startswith(".calib-run-") and options["folder"] == out
    assert (out / "run.json").is_file()
    assert not list(out.glob(".calib-*"))
    assert "report not written" not in r.output


def test_a_failing_report_does_not_fail_the_run(board_yaml, photo_dir, tmp_path, fake_report):
    fake_report.fail = True
    r = invoke("run", "--images", photo_dir, "--config", board_yaml(tmp_path), "--out", tmp_path / "out",
               "--jobs", 1, report=True)
    assert r.exit_code == 0, r.output
    assert "report not written: RuntimeError: plotting exploded" in r.output
    assert (tmp_path / "out" / "camera.yaml").is_file()


def test_no_report_skips_the_hook(board_yaml, photo_dir, tmp_path, fake_report):
    r = invoke("run", "--images", photo_dir, "--config", board_yaml(tmp_path), "--out", tmp_path / "out",
               "--jobs", 1)
    assert r.exit_code == 0 and fake_report.calls == []


# --------------------------------------------------------------------------- more inputs and failures


def test_16bit_and_colour_images(board_yaml, photo_dir, tmp_path):
    photos = tmp_path / "mixed"
    photos.mkdir()
    for i, p in enumerate(sorted(photo_dir.iterdir())):
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if i % 3 == 0:
            cv2.imwrite(str(photos / f"{p.stem}.tif"), img.astype(np.uint16) * 257)
        elif i % 3 == 1:
            cv2.imwrite(str(photos / f"{p.stem}.bmp"), cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
        else:
            cv2.imwrite(str(photos / f"{p.stem}.pgm"), img)
    r = invoke("run", "--images", photos, "--config", board_yaml(tmp_path), "--out", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 0, r.output
    assert re.search(r"images: 7, used \d, rejected \d, no board 0, unreadable 0", r.output)


def test_output_folder_that_is_a_file(board_yaml, photo_dir, tmp_path):
    (tmp_path / "out").write_text("a file")
    r = invoke("run", "--images", photo_dir, "--config", board_yaml(tmp_path), "--out", tmp_path / "out",
               "--jobs", 1)
    assert r.exit_code == 2 and "Invalid value for '--out'" in r.stderr  # click checks the option
    from calib.errors import InputError
    from calib.pipeline import run_calibration
    from calib.config import load_config

    with pytest.raises(InputError, match=rf"^{tmp_path / 'out'}: cannot write the outputs"):
        run_calibration(photo_dir, load_config(board_yaml(tmp_path)), out_dir=tmp_path / "out")
    assert (tmp_path / "out").read_text() == "a file"


def test_detector_failure_is_recorded_not_raised(board_yaml, photo_dir, tmp_path, monkeypatch):
    import calib.detect

    real = calib.detect.detect_corners

    def flaky(image, pattern_size, **kwargs):
        if image.shape[1] == 640 and flaky.calls == 0:
            flaky.calls += 1
            raise FloatingPointError("synthetic detector bug")
        return real(image, pattern_size, **kwargs)

    flaky.calls = 0
    monkeypatch.setattr(calib.detect, "detect_corners", flaky)
    r = invoke("run", "--images", photo_dir, "--config", board_yaml(tmp_path), "--out", tmp_path / "out",
               "--jobs", 1)
    assert r.exit_code == 0, r.output
    assert "img00.png: detector failed: FloatingPointError: synthetic detector bug (skipped)" in r.stderr
    run = json.loads((tmp_path / "out" / "run.json").read_text())
    assert run["images"][0]["status"] == "error"


def test_real_ctrl_c_stops_workers_and_leaves_nothing_half_written(tmp_path):
    """SIGINT to a running ``calib demo --jobs 2``: exit 130, workers gone, no temporary files."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "demo"
    proc = subprocess.Popen([sys.executable, "-c", "from calib.cli import main; main()", "demo", "--views", "12",
                             "--jobs", "2", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    children = set()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(children) < 2:  # wait until the pool's workers are busy
        time.sleep(0.2)
        children = _descendants(proc.pid)
    assert children, "no worker processes were started"
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Interrupted; no output was left half-written." in stderr
    assert "Traceback" not in stderr
    time.sleep(0.5)
    alive = [pid for pid in children if _running(pid)]
    assert not alive, f"worker processes still running: {alive}"
    leftovers = [p.name for p in out.rglob("*") if p.name.startswith(".")]
    assert not leftovers
    assert not (out / "camera.yaml").exists()


def _descendants(pid):
    from pathlib import Path

    found, todo = set(), [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                continue
            for k in kids:
                if k not in found:
                    found.add(k)
                    todo.append(k)
    return found


def _running(pid):
    from pathlib import Path

    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def test_ros_with_a_model_ros_cannot_hold(board_yaml, photo_dir, tmp_path):
    cfg = board_yaml(tmp_path).read_text().replace("coefficients: 5", "coefficients: 12")
    (tmp_path / "c12.yaml").write_text(cfg)
    r = invoke("run", "--images", photo_dir, "--config", tmp_path / "c12.yaml", "--ros", "--out", tmp_path / "o")
    assert r.exit_code == 1
    assert re.search(r"Error: --ros( --no-report)?: output\.formats: ROS camera_info has no 12-coefficient model", r.stderr)
    assert not (tmp_path / "o").exists()
