"""calib fleet: manifest, summary rules, and whole fleets on a local Dask cluster (2 worker processes).

The cluster tests share one small rendered fleet (640x480, 6 views a camera)
with three good cameras and three broken ones: no board, unreadable files,
too few views.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from calib.config import parse_config
from calib.errors import ConfigError, InputError
from calib.fleet import discover_cameras, load_manifest, run_fleet, write_summary
from calib.fleet.manifest import CameraSpec, list_camera_images
from calib.fleet.runner import input_hash, publish_camera
from calib.fleet.summary import CameraRow, find_outliers, fleet_csv, usability_of
from calib.fleet.synthetic import FLEET_BOARD, make_fleet, render_fleet
from calib.fleet.tasks import run_camera_job

CONFIG = {"board": FLEET_BOARD, "output": {"formats": ["opencv-yaml", "json"]}}


# --------------------------------------------------------------------------- units, no cluster


def test_manifest_folders_globs_and_overrides(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "v1.png").write_bytes(b"x")
    (tmp_path / "raw").mkdir()
    for n in ("b_1.png", "b_2.png", "c_1.png"):
        (tmp_path / "raw" / n).write_bytes(b"xy")
    (tmp_path / "fleet.yaml").write_text(
        "cameras:\n  camA: a\n  camB:\n    images: raw/b_*.png\n    overrides:\n      calibration.coefficients: 4\n")
    specs = load_manifest(tmp_path / "fleet.yaml")
    assert [(s.name, s.overrides) for s in specs] == [("camA", {}), ("camB", {"calibration.coefficients": 4})]
    assert [r.name for r in list_camera_images(specs[1])] == ["b_1.png", "b_2.png"]
    assert [r.size for r in list_camera_images(specs[0])] == [1]


@pytest.mark.parametrize("text, match", [
    ("cameras: []\n", r"cameras: expected a mapping"),
    ("cameras:\n  a: x\nextra: 1\n", r"extra: unknown key"),
    ("cameras:\n  a:\n    image: x\n", r"cameras\.a\.image: unknown key"),
    ("cameras:\n  a:\n    overrides: {}\n", r"cameras\.a\.images: expected a folder or glob"),
    ("cameras:\n  ../up: x\n", r"camera name '\.\./up' cannot name a folder"),
    ("cameras: [\n", r"not valid YAML"),
])
def test_manifest_errors_name_the_key(tmp_path, text, match):
    path = tmp_path / "fleet.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_manifest(path)


def test_discover_cameras_and_rigs_file_url(tmp_path):
    for name in ("cam10", "cam2", ".hidden"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "v.png").write_bytes(b"x")
    (tmp_path / "rig1" / "left").mkdir(parents=True)
    (tmp_path / "rig1" / "left" / "v.png").write_bytes(b"x")
    specs = discover_cameras(f"file://{tmp_path}")
    assert [(s.name, s.kind) for s in specs] == [("cam2", "camera"), ("cam10", "camera"), ("rig1", "rig")]
    assert specs[0].source.startswith("file://")
    with pytest.raises(InputError, match="no such folder"):
        discover_cameras(tmp_path / "missing")
    with pytest.raises(InputError, match=r"cam2: .*no images"):
        list_camera_images(CameraSpec("cam2", str(tmp_path / ".hidden" / "*.jpg")))


def test_bad_override_names_the_camera(tmp_path):
    from calib.fleet.runner import camera_config

    spec = CameraSpec("cam7", str(tmp_path), {"calibration.coefficients": 7})
    with pytest.raises(ConfigError, match=r"^camera cam7: the manifest: calibration\.coefficients.*7"):
        camera_config(parse_config(CONFIG), spec)
    assert camera_config(parse_config(CONFIG), CameraSpec("c", "x", {"calibration.coefficients": 4})
                         ).calibration.coefficients == 4


def test_rig_listing_and_hook(tmp_path):
    from calib.fleet.manifest import list_rig_images
    from calib.fleet.tasks import CameraJob

    for cam in ("left", "right"):
        (tmp_path / "rig1" / cam).mkdir(parents=True)
        (tmp_path / "rig1" / cam / "f1.png").write_bytes(b"x")
    spec = discover_cameras(tmp_path)[0]
    assert spec.kind == "rig"
    refs = list_rig_images(spec)
    assert [r.name for r in refs] == ["left/f1.png", "right/f1.png"]
    job = CameraJob("rig1", "rig", spec.source, spec.source, tuple((r.url, r.name) for r in refs),
                    parse_config(CONFIG).to_dict(), "0" * 64)
    outcome = run_camera_job(job)
    try:
        import calib.rig  # noqa: F401  (issue 10)
    except ImportError:
        assert outcome.status == "failed"
        assert outcome.reason == f"{spec.source}: a rig (one folder per camera); rig calibration is not in this version of calib"


def test_input_hash_follows_config_and_images(tmp_path):
    (tmp_path / "v.png").write_bytes(b"x")
    spec = CameraSpec("c", str(tmp_path))
    cfg = parse_config(CONFIG)
    h = input_hash(cfg, list_camera_images(spec))
    assert h == input_hash(parse_config(CONFIG), list_camera_images(spec))
    assert h != input_hash(parse_config({**CONFIG, "calibration": {"coefficients": 4}}), list_camera_images(spec))
    (tmp_path / "v.png").write_bytes(b"xy")
    assert h != input_hash(cfg, list_camera_images(spec))


def test_find_outliers_needs_both_fleet_and_own_sigma():
    fx = 600 + np.linspace(-1.5, 1.5, 12)
    rows = [CameraRow(f"c{i:02d}", "done", params={"fx": (float(v), 0.1), "cx": (320.0 + 0.1 * i, 0.1)})
            for i, v in enumerate(fx)]
    assert find_outliers(rows) == []
    rows[3].params["fx"] = (fx[3] - 12.0, 0.1)          # a focus error, ~12 robust sigmas
    rows[5].params["cx"] = (340.0, 20.0)                # far, but within 3 of its own sigma
    found = find_outliers(rows)
    assert [(o.camera, o.param) for o in found] == [("c03", "fx")]
    assert "MAD below the fleet median" in found[0].text and "check focus/lens" in found[0].text
    assert find_outliers(rows[:4]) == []                # fewer than MIN_CAMERAS


def test_usability_from_report_else_corner_rule():
    run = {"calibration": {"projection_uncertainty_px": {"centre": 0.1, "top-left": 1.4, "top-right": 0.5,
                                                         "bottom-left": 0.5, "bottom-right": 0.5}}}
    level, text = usability_of(run, None)
    assert level == "not usable" and "1.40 px > 1 px" in text
    assert usability_of(run, {"usability": {"level": "central region", "text": "t"}}) == ("central region", "t")
    assert usability_of({"calibration": {}}, {})[0] == "unknown"


def test_fleet_csv_columns():
    rows = [CameraRow("a", "done", views_used=6, rms_px=0.1, params={"fx": (600.0, 0.5)}, usable="whole image"),
            CameraRow("b", "failed", reason="b: no board")]
    lines = fleet_csv(rows).splitlines()
    assert lines[0].startswith("camera,status,reason,views_used,rms_px,fx,fx_std,")
    assert lines[1].startswith("a,done,,6,0.1000,600,0.5,") and lines[2].startswith("b,failed,b: no board,,,,")


def test_publish_camera_replaces_whole_folder(tmp_path):
    publish_camera(tmp_path, "c", {"run.json": b"1", "old.txt": b"o"})
    publish_camera(tmp_path, "c", {"run.json": b"2", "sub/x": b"x"})
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == ["c", "c/run.json", "c/sub", "c/sub/x"]
    assert (tmp_path / "c" / "run.json").read_bytes() == b"2"


# --------------------------------------------------------------------------- on a local cluster


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as lc:
        with Client(lc) as client:
            yield client


@pytest.fixture(scope="module")
def fleet_root(tmp_path_factory):
    """cam00..cam02 good (6 views), noboard, unreadable, fewviews (2 views, 3 needed)."""
    root = tmp_path_factory.mktemp("fleet")
    truths = make_fleet(4, seed=3, defects={3: "no views"})
    render_fleet(root, truths[:3], n_views=6, seed=3, jobs=2)
    render_fleet(tmp_path_factory.mktemp("broken"), [truths[3]], n_views=3, seed=3)[0].rename(root / "noboard")
    (root / "unreadable").mkdir()
    for i in range(2):
        (root / "unreadable" / f"v{i}.png").write_bytes(b"not a png")
    (root / "fewviews").mkdir()
    for i in range(2):
        shutil.copy(root / "cam00" / f"view{i:02d}.png", root / "fewviews" / f"view{i:02d}.png")
    return root, truths[:3]


def _by_name(states):
    return {s.name: s for s in states}


def test_fleet_failures_resume_and_ctrl_c(cluster, fleet_root, tmp_path):
    root, truths = fleet_root
    specs = discover_cameras(root)
    config = parse_config(CONFIG)
    out = tmp_path / "out"

    # Ctrl-C after the first camera is in: it keeps its folder, nothing else is half-there.
    def interrupt(p):
        if p.done:
            raise KeyboardInterrupt
    good = [s for s in specs if s.name.startswith("cam")]
    with pytest.raises(KeyboardInterrupt):
        run_fleet(good, config, out, client=cluster, progress=interrupt, time_limit_s=None)
    first = [p.name for p in out.iterdir()]
    assert len(first) == 1 and (out / first[0] / "run.json").exists() and (out / first[0] / "camera.yaml").exists()

    # The whole fleet, in child processes under a time limit: the first camera is skipped, broken ones fail.
    states = _by_name(run_fleet(specs, config, out, client=cluster, time_limit_s=300))
    assert states[first[0]].status == "skipped"
    assert all(states[t.name].status in ("done", "skipped") for t in truths)
    assert "no image in" in states["noboard"].reason and "shows a board of [9, 6]" in states["noboard"].reason
    assert "none of the 2 image files could be read" in states["unreadable"].reason
    assert "too few usable views to calibrate: 2 found, 3 needed" in states["fewviews"].reason
    assert {p.name for p in out.iterdir()} == {t.name for t in truths}    # no staging, no failed folders
    for t in truths:
        doc = json.loads((out / t.name / "run.json").read_text())
        assert doc["fleet"]["camera"] == t.name and len(doc["fleet"]["input_hash"]) == 64
        K = np.array(doc["calibration"]["camera_matrix"])
        assert abs(K[0, 0] - t.truth["fx"]) < 1.0 and abs(K[0, 2] - t.truth["cx"]) < 1.0

    csv_path, html_path, rows = write_summary(out, list(states.values()))
    lines = csv_path.read_text().splitlines()
    assert len(lines) == 1 + 6 and sum(",failed," in line for line in lines) == 3
    page = html_path.read_text()
    assert "too few usable views" in page and "<script" not in page and "src=" not in page

    # A re-run does nothing but the failed; --force redoes a camera.
    again = _by_name(run_fleet(specs, config, out, client=cluster, time_limit_s=None))
    assert [again[t.name].status for t in truths] == ["skipped"] * 3
    before = (out / "cam01" / "run.json").read_text()
    forced = _by_name(run_fleet([s for s in specs if s.name == "cam01"], config, out, client=cluster,
                                force=True, time_limit_s=None))
    assert forced["cam01"].status == "done"
    assert json.loads(before)["calibration"]["intrinsics"] == pytest.approx(
        json.loads((out / "cam01" / "run.json").read_text())["calibration"]["intrinsics"], abs=1e-9)


def _noise_png(path: Path, size=(1600, 1200)) -> Path:
    """Uniform 8-bit noise: OpenCV's classic board search takes long on it (opencv#23558)."""
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.random.default_rng(0).integers(0, 256, (size[1], size[0]), dtype=np.uint8)
    assert cv2.imwrite(str(path), img)
    return path


def test_time_limit_stops_a_camera_on_a_pathological_image(cluster, tmp_path):
    """A 1600x1200 noise image (the largest calib searches at full size, without FAST_CHECK): bounded and reported."""
    import cv2

    from calib.detect import find_board
    from calib.timelimit import TimeLimitExceeded, call_with_time_limit

    noise = _noise_png(tmp_path / "cams" / "stuck" / "view00.png")
    # it really is pathological: the board search alone outlasts the camera's limit
    with pytest.raises(TimeLimitExceeded):
        call_with_time_limit(find_board, cv2.imread(str(noise), cv2.IMREAD_GRAYSCALE), (9, 6), seconds=3.0)
    t0 = time.perf_counter()
    states = run_fleet(discover_cameras(tmp_path / "cams"), parse_config(CONFIG), tmp_path / "out", client=cluster,
                       time_limit_s=3.0, report=False)
    wall = time.perf_counter() - t0
    assert [(s.name, s.status) for s in states] == [("stuck", "failed")]
    assert states[0].reason == f"{noise.parent}: time limit of 3 s exceeded (the camera was stopped)"
    assert 3.0 <= states[0].seconds < 15 and wall < 30
    assert not (tmp_path / "out" / "stuck").exists()
    _, _, rows = write_summary(tmp_path / "out", states)
    assert (rows[0].camera, rows[0].status, rows[0].reason) == ("stuck", "failed", states[0].reason)


def test_worker_killed_mid_camera_is_retried(cluster, fleet_root, tmp_path):
    root, truths = fleet_root
    marker = tmp_path / "killed-once"

    def dies_once(job):       # pickled by value: a worker runs it
        if not marker.exists():
            from distributed import get_worker

            marker.write_text(get_worker().address)
            threading.Thread(target=run_camera_job, args=(job,), daemon=True).start()
            time.sleep(1.5)                 # mid-camera: detection has started
            os.kill(os.getpid(), signal.SIGKILL)
        return run_camera_job(job)

    specs = [CameraSpec("cam02", str(root / "cam02"))]
    states = run_fleet(specs, parse_config(CONFIG), tmp_path / "out", client=cluster, time_limit_s=None,
                       task=dies_once)
    assert marker.exists() and states[0].status == "done"
    doc = json.loads((tmp_path / "out" / "cam02" / "run.json").read_text())
    assert doc["calibration"]["n_views_used"] == 6
    assert states[0].worker != marker.read_text() and not math.isnan(doc["calibration"]["rms_px"])
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["cam02"]


def test_cli_fleet_on_existing_scheduler(cluster, fleet_root, tmp_path):
    from click.testing import CliRunner

    from calib.cli import main

    root, _ = fleet_root
    (tmp_path / "fleet.yaml").write_text(f"root: {root}\ncameras:\n  cam00: cam00/view0*.png\n  noboard: noboard\n")
    (tmp_path / "board.yaml").write_text("board:\n  pattern: [9, 6]\n  square_size: 25 mm\n")
    args = ["fleet", "--manifest", str(tmp_path / "fleet.yaml"), "--config", str(tmp_path / "board.yaml"),
            "--out", str(tmp_path / "out"), "--no-report", "--time-limit", "0"]
    result = CliRunner().invoke(main, args, env={"DASK_SCHEDULER_ADDRESS": cluster.scheduler.address})
    assert result.exit_code == 1, result.output
    assert "1 of 2 cameras calibrated, 0 flagged as outliers, 0 not usable, 1 failed or not run" in result.output
    assert "noboard: failed: board.pattern: no image in" in result.output
    assert "Error: " in result.output and "1 of 2 cameras failed" in result.output
    assert (tmp_path / "out" / "fleet.csv").exists() and (tmp_path / "out" / "cam00" / "camera.yaml").exists()
    usage = CliRunner().invoke(main, ["fleet", "--config", str(tmp_path / "board.yaml")])
    assert usage.exit_code == 2 and "give one of --cameras ROOT or --manifest FILE" in usage.output


def test_ctrl_c_on_the_command_keeps_finished_cameras(fleet_root, tmp_path):
    """SIGINT to the whole process group (what a terminal's Ctrl-C does) once the first camera is written."""
    import subprocess
    import sys

    root, truths = fleet_root
    cams = tmp_path / "cams"
    cams.mkdir()
    for t in truths:
        (cams / t.name).symlink_to(root / t.name)
    (tmp_path / "board.yaml").write_text("board:\n  pattern: [9, 6]\n  square_size: 25 mm\n")
    out = tmp_path / "out"
    cmd = [str(Path(sys.executable).with_name("calib")), "fleet", "--cameras", str(cams), "--config",
           str(tmp_path / "board.yaml"), "--out", str(out), "--workers", "1", "--no-report", "--time-limit", "0"]
    env = {k: v for k, v in os.environ.items() if k != "DASK_SCHEDULER_ADDRESS"}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, env=env)
    try:
        deadline = time.monotonic() + 240
        while not any((out / t.name / "run.json").exists() for t in truths) and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr.decode()
    finished = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert 1 <= len(finished) < 3 and all((out / n / "camera.yaml").exists() for n in finished)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    assert ",interrupted,interrupted before it finished (Ctrl-C)" in (out / "fleet.csv").read_text()


def test_rig_through_the_fleet(cluster, tmp_path):
    """A subfolder with one folder per camera is a rig: calibrated as one, summarised one row per camera."""
    import cv2

    from calib.demo_stereo import StereoTruth, render_rig, rig_poses
    from calib.synth import Board

    left, right = (t.camera for t in make_fleet(2, seed=5))
    r = np.radians([0.5, -2.0, 0.3])
    t = -cv2.Rodrigues(r.reshape(3, 1))[0] @ np.array([100.0, 1.0, -2.0])   # right camera 100 mm to the right
    truth = StereoTruth((left, right), np.concatenate([r, t]))
    board = Board((9, 6), 25.0, margin=1.0)
    root = tmp_path / "cams"
    render_rig(root / "rig1", truth, board, rig_poses(truth, board, 5, seed=1), seed=1, blur_sigma=0.8, jobs=2)
    specs = discover_cameras(root)
    assert [(s.name, s.kind) for s in specs] == [("rig1", "rig")]
    out = tmp_path / "out"
    states = run_fleet(specs, parse_config(CONFIG), out, client=cluster, time_limit_s=300, report=False)
    assert [(s.name, s.status) for s in states] == [("rig1", "done")]
    assert {p.name for p in (out / "rig1").iterdir()} >= {"left", "right", "rig.json", "stereo.yaml", "fleet.json"}
    _, _, rows = write_summary(out, states)
    assert [r.camera for r in rows] == ["rig1/left", "rig1/right"]
    for row, cam in zip(rows, (left, right)):
        assert row.status == "done" and row.views_used == 5
        assert abs(row.params["fx"][0] - cam.K[0, 0]) < 4 * row.params["fx"][1] + 0.05
        assert abs(row.params["cx"][0] - cam.K[0, 2]) < 4 * row.params["cx"][1] + 0.05
    assert rows[0].usable_text.endswith("reference camera of rig rig1")
    assert re.search(r"rig rig1: epipolar RMS 0\.0\d\d px to left$", rows[1].usable_text)
    doc = json.loads((out / "rig1" / "rig.json").read_text())
    right_doc = doc["rig"]["cameras"]["right"]
    assert abs(right_doc["baseline"] - math.sqrt(100.0**2 + 1 + 4)) < 4 * right_doc["baseline_std"] + 0.01  # mm
    csv_text = (out / "fleet.csv").read_text()
    assert csv_text.count("\nrig1/") == 2
    # a re-run skips the rig as a whole
    again = run_fleet(specs, parse_config(CONFIG), out, client=cluster, time_limit_s=300, report=False)
    assert [s.status for s in again] == ["skipped"]


def _four_views_into_memory(root: Path, prefix: str) -> None:
    import fsspec

    fs = fsspec.filesystem("memory")
    for i in range(4):
        fs.pipe(f"/{prefix}/cam00/view{i:02d}.png", (root / "cam00" / f"view{i:02d}.png").read_bytes())


def test_memory_fsspec_store_read_by_in_process_workers(fleet_root, tmp_path):
    """A non-local fsspec store (memory://, no network here): listed by the client, fetched by the workers.

    memory:// lives in one process, so the workers are threads of this one
    (``processes=False``); the helper process then reads the fetched copies.
    """
    from distributed import Client, LocalCluster

    root, truths = fleet_root
    _four_views_into_memory(root, "memfleet")
    specs = discover_cameras("memory://memfleet")
    assert [(s.name, s.source) for s in specs] == [("cam00", "memory:///memfleet/cam00")]
    refs = list_camera_images(specs[0])
    assert [r.url for r in refs] == [f"memory:///memfleet/cam00/view{i:02d}.png" for i in range(4)]
    assert all(r.stamp.startswith("created=") and r.size > 10_000 for r in refs)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as client:
        states = run_fleet(specs, parse_config(CONFIG), tmp_path / "out", client=client, time_limit_s=300,
                           report=False)
    assert [(s.name, s.status) for s in states] == [("cam00", "done")]
    doc = json.loads((tmp_path / "out" / "cam00" / "run.json").read_text())
    assert doc["calibration"]["n_views_used"] == 4 and doc["fleet"]["source"] == "memory:///memfleet/cam00"
    K = np.array(doc["calibration"]["camera_matrix"])
    assert abs(K[0, 0] - truths[0].truth["fx"]) < 1.0 and abs(K[1, 2] - truths[0].truth["cy"]) < 1.0


def test_memory_store_is_not_seen_by_worker_processes(cluster, fleet_root, tmp_path):
    """The same store on a cluster of processes: each worker has its own empty memory:// -- failed, and said so."""
    root, _ = fleet_root
    _four_views_into_memory(root, "memfleet2")
    states = run_fleet(discover_cameras("memory://memfleet2"), parse_config(CONFIG), tmp_path, client=cluster,
                       time_limit_s=300, report=False)
    assert states[0].status == "failed"
    assert states[0].reason == ("memory:///memfleet2/cam00: cannot fetch the images "
                                "(no such file: /memfleet2/cam00/view00.png)")


def test_chained_fsspec_url_is_fetched_through_the_chain_by_worker_processes(cluster, fleet_root, tmp_path):
    """``simplecache::file://``: the URL the workers read keeps the chain, so they fetch through fsspec."""
    from calib.fleet import runner

    root, truths = fleet_root
    cams = tmp_path / "cams"
    (cams / "cam01").mkdir(parents=True)
    for i in range(4):
        shutil.copy(root / "cam01" / f"view{i:02d}.png", cams / "cam01" / f"view{i:02d}.png")
    specs = discover_cameras(f"simplecache::file://{cams}")
    assert [s.source for s in specs] == [f"simplecache::file://{cams}/cam01"]
    assert runner._local_folder(specs[0]) is None       # not read in place: fetched
    assert list_camera_images(specs[0])[0].url == f"simplecache::file://{cams}/cam01/view00.png"
    states = run_fleet(specs, parse_config(CONFIG), tmp_path / "out", client=cluster, time_limit_s=300,
                       report=False)
    assert [(s.name, s.status) for s in states] == [("cam01", "done")]
    K = np.array(json.loads((tmp_path / "out" / "cam01" / "run.json").read_text())["calibration"]["camera_matrix"])
    assert abs(K[0, 0] - truths[1].truth["fx"]) < 1.0 and abs(K[0, 2] - truths[1].truth["cx"]) < 1.0
