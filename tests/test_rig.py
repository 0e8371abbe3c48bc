"""Rigs: pairing, the OpenCV and mrcal rig solves against exact truth, stereo.yaml / rig.yaml / ROS files, bad input.

The solver tests use exact projections (cv2.projectPoints of a known rig), so
the recovered R, T must match to numerical precision; the pipeline tests
render a small rig with :mod:`calib.synth` (exact truth) and run it end to end.
"""

from __future__ import annotations

import logging
import shutil

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from calib.calibrate.rig import (
    MIN_SHARED_FRAMES,
    calibrate_rig,
    epipolar_errors_px,
    leave_one_frame_out,
    stereo_rectify,
)
from calib.cli import main
from calib.config import CalibrationConfig, OutlierConfig, parse_config
from calib.errors import CalibrationError, ConfigError, InputError
from calib.io.opencv_yaml import read_opencv_yaml
from calib.io.ros_yaml import read_ros_yaml
from calib.observations import Board, Observation, Observations
from calib.rig import frame_keys, run_rig_calibration

BOARD = Board.chessboard((9, 6), 30.0)
K0 = np.array([[800.0, 0, 330.5], [0, 792.0, 244.2], [0, 0, 1]])
D0 = np.array([-0.21, 0.09, 8e-4, -5e-4, -0.02])
K1 = np.array([[905.0, 0, 371.3], [0, 899.0, 262.9], [0, 0, 1]])  # a 720x540 camera
D1 = np.array([-0.15, 0.05, -6e-4, 4e-4, 0.0])
R10 = np.array([0.012, -0.045, 0.008])
T10 = np.array([-119.0, 1.6, -2.4])


def _poses(n: int):
    for i in range(n):
        yield (np.array([0.35 * np.sin(1.3 * i), 0.35 * np.cos(0.9 * i), 0.1 * i]),
               np.array([-90.0 + 15 * np.sin(i), -70 + 12 * np.cos(2 * i), 750 + 35 * i]))


def _exact_rig(n: int = 10, *, drop_right=(), drop_left=(), noise: float = 0.0, seed: int = 0) -> Observations:
    rng = np.random.default_rng(seed)
    views = []
    for i, (r0, t0) in enumerate(_poses(n)):
        r1, t1 = cv2.composeRT(r0, t0, R10, T10)[:2]
        for cam, K, D, r, t, size, drop in (("left", K0, D0, r0, t0, (640, 480), drop_left),
                                              ("right", K1, D1, r1, t1, (720, 540), drop_right)):
            if i in drop:
                continue
            q = cv2.projectPoints(BOARD.object_points, r, t, K, D)[0].reshape(-1, 2)
            q = q + rng.normal(0.0, noise, q.shape) if noise else q
            views.append(Observation.full_view(cam, str(i), q, sigma_px=np.full(len(q), max(noise, 0.01)),
                                               image_size=size))
    return Observations(BOARD, views)


def _rotation_error_rad(R, r_true):
    """Angle of R R_true^T (cv2.Rodrigues would round angles below 1e-5 rad to 0)."""
    from calib.demo_stereo import rotation_angle_rad

    return rotation_angle_rad(R, cv2.Rodrigues(r_true.reshape(3, 1))[0])


# --------------------------------------------------------------------------- pairing


def test_frame_keys_by_number_and_by_order():
    assert frame_keys(["left01.jpg", "left2.jpg", "left10.jpg"]) == ["1", "2", "10"]
    assert frame_keys(["cam0_2024_0007.png"]) == ["7"]  # the last run of digits
    assert frame_keys(["b.png", "a.png"], pair_by="order") == ["0", "1"]


def test_frame_keys_guards():
    with pytest.raises(InputError, match=r"left/x\.jpg: no frame number .*--pair-by order"):
        frame_keys(["x.jpg"], folder="left")
    with pytest.raises(InputError, match=r"left1\.jpg and left01\.jpg have the same frame number 1"):
        frame_keys(["left1.jpg", "left01.jpg"], folder="left")
    with pytest.raises(ValueError, match="pair_by must be one of number, order; got 'name'"):
        frame_keys(["a1.jpg"], pair_by="name")


# --------------------------------------------------------------------------- the solves


def test_opencv_rig_recovers_R_T_exactly_with_opencvs_convention():
    obs = _exact_rig()
    rig = calibrate_rig(obs, config=CalibrationConfig())
    # x_right = R x_left + T, T in the board's unit (mm): stereoCalibrate's convention
    assert np.abs(rig.T("right") - T10).max() < 1e-6
    assert _rotation_error_rad(rig.R("right"), R10) < 1e-8  # rad, 0.002 arcsec
    assert rig.rt_cam_ref[0].tolist() == [0.0] * 6
    assert rig.mono["right"].image_size == (720, 540)  # each camera its own size
    b, sb = rig.baseline("right")
    assert b == pytest.approx(float(np.linalg.norm(T10)), abs=1e-6)
    epi = epipolar_errors_px(rig, obs, "right")
    assert max(epi.values()) < 1e-4  # noise-free: every corner on its epipolar line


def test_rig_sigma_matches_the_scatter_over_noise_draws():
    """The 1-sigma of T must describe the spread of T over noise draws (within 35% for 12 draws)."""
    ts, sigmas = [], []
    for seed in range(12):
        rig = calibrate_rig(_exact_rig(noise=0.1, seed=seed),
                            config=CalibrationConfig(outliers=OutlierConfig(enabled=False)))
        ts.append(rig.T("right"))
        sigmas.append(rig.rt_std[1, 3:])
    spread = np.std(np.array(ts), axis=0, ddof=1)
    predicted = np.mean(np.array(sigmas), axis=0)
    assert np.all(spread < 1.35 * predicted) and np.all(spread > predicted / 1.35), (spread, predicted)


def test_mrcal_rig_joint_solve_recovers_R_T_and_uses_frames_one_camera_saw():
    obs = _exact_rig(12, drop_right=(2,), drop_left=(7,))
    # the true model (5 coefficients), no regularisation: exact data must give the exact rig
    rig = calibrate_rig(obs, config=CalibrationConfig(backend="mrcal", coefficients=5, regularization=False))
    assert rig.backend == "mrcal"
    assert np.abs(rig.T("right") - T10).max() < 1e-5  # mm
    assert _rotation_error_rad(rig.R("right"), R10) < 1e-8
    assert sorted(rig.extra["frames_one_camera"]) == ["2", "7"]
    model = rig.mono["right"].cameramodel
    assert np.abs(model.extrinsics_rt_fromref() - rig.rt_cam_ref[1]).max() < 1e-12
    assert np.all(rig.rt_std[1] > 0)


def test_a_camera_that_misses_frames_pairs_on_the_shared_ones():
    obs = _exact_rig(10, drop_right=(1, 4, 6))
    rig = calibrate_rig(obs)
    assert rig.pairs["right"].frames == ["0", "2", "3", "5", "7", "8", "9"]
    assert np.abs(rig.T("right") - T10).max() < 1e-6


def test_fewer_than_three_shared_frames_is_a_clear_error():
    obs = _exact_rig(8, drop_right=(0, 1, 2, 3, 4, 5))  # right sees only 6 and 7 of left's frames
    obs = Observations(BOARD, obs.views + [v for v in _exact_rig(12).views
                                           if v.camera == "right" and int(v.frame) >= 8])
    with pytest.raises(CalibrationError, match=r"cameras 'left' and 'right' share only 2 frames .*"
                                               rf"\(6, 7\); at least {MIN_SHARED_FRAMES} are needed"):
        calibrate_rig(obs)


def test_a_rig_needs_two_cameras():
    with pytest.raises(ValueError, match="a rig needs at least two cameras; got 1"):
        calibrate_rig(Observations(BOARD, [v for v in _exact_rig(4).views if v.camera == "left"]))


def test_leave_one_frame_out_is_at_least_the_in_sample_error():
    obs = _exact_rig(8, noise=0.1)
    rig = calibrate_rig(obs)
    inside = epipolar_errors_px(rig, obs, "right")
    held = leave_one_frame_out(obs, "right")
    assert set(held) == set(inside)
    rms_in = np.sqrt(np.mean(np.square(list(inside.values()))))
    rms_out = np.sqrt(np.mean(np.square(list(held.values()))))
    assert rms_in < rms_out < 2.0 * rms_in
    assert 0.05 < rms_in < 0.2  # px: about the 0.1 px noise


# --------------------------------------------------------------------------- files


def test_stereo_yaml_reads_back_and_rectifies(tmp_path):
    from calib.io.rig_yaml import write_rig_yaml, write_stereo_yaml

    rig = calibrate_rig(_exact_rig())
    rect = stereo_rectify(rig, "right")
    path = write_stereo_yaml(tmp_path / "stereo.yaml", rig, rect, camera="right")
    s = read_opencv_yaml(path)
    for key in ("M1", "D1", "M2", "D2", "R", "T", "E", "F", "R1", "R2", "P1", "P2", "Q"):
        assert key in s, key
    assert (s["image_width"], s["image_height"], s["camera_1"], s["camera_2"]) == (640, 480, "left", "right")
    assert np.allclose(s["T"].ravel(), T10, atol=1e-6)
    # a corner pair lands on the same row of the two rectified images
    r0, t0 = next(_poses(1))
    r1, t1 = cv2.composeRT(r0, t0, R10, T10)[:2]
    q0 = cv2.projectPoints(BOARD.object_points[:1], r0, t0, K0, D0)[0].reshape(2)
    q1 = cv2.projectPoints(BOARD.object_points[:1], r1, t1, K1, D1)[0].reshape(2)
    size = (int(s["image_width"]), int(s["image_height"]))
    rows = []
    for q, M, D, R, P, wh in ((q0, "M1", "D1", "R1", "P1", (640, 480)), (q1, "M2", "D2", "R2", "P2", (720, 540))):
        mx, my = cv2.initUndistortRectifyMap(s[M], s[D], s[R], s[P], size, cv2.CV_32FC1)
        # the rectified pixel whose source is nearest q
        d = (mx - q[0]) ** 2 + (my - q[1]) ** 2
        y, x = np.unravel_index(np.argmin(d), d.shape)
        rows.append(y)
        assert d[y, x] < 1.0
    assert abs(rows[0] - rows[1]) <= 1
    # E and F are R and T's: x1^T F x0 = 0 for the pair
    u0 = cv2.undistortPoints(q0.reshape(1, 1, 2), K0, D0, P=K0).reshape(2)
    u1 = cv2.undistortPoints(q1.reshape(1, 1, 2), K1, D1, P=K1).reshape(2)
    assert abs(np.append(u1, 1) @ s["F"] @ np.append(u0, 1)) < 1e-6
    rig_path = write_rig_yaml(tmp_path / "rig.yaml", rig)
    fs = cv2.FileStorage(str(rig_path), cv2.FILE_STORAGE_READ)
    assert [fs.getNode("cameras").at(i).string() for i in range(2)] == ["left", "right"]
    assert np.allclose(fs.getNode("right").getNode("T").mat().ravel(), T10, atol=1e-6)
    assert np.allclose(fs.getNode("left").getNode("R").mat(), np.eye(3))
    fs.release()


# --------------------------------------------------------------------------- pipeline, rendered


@pytest.fixture(scope="module")
def rendered_rig(tmp_path_factory):
    """6 frames seen by both cameras (640x480 and 720x540), frame 6 only in left/, rendered with exact truth."""
    from calib.demo_stereo import StereoTruth, render_rig, rig_poses
    from calib.synth import Board as SynthBoard, Camera

    truth = StereoTruth((Camera(K0, D0, (640, 480)), Camera(K1, D1, (720, 540))), np.concatenate([R10, T10]))
    board = SynthBoard((9, 6), 30.0, margin=1.0)
    poses = rig_poses(truth, board, 7, seed=3)
    root = tmp_path_factory.mktemp("rig")
    left, right = render_rig(root, truth, board, poses, jobs=2)
    (right / "right06.png").unlink()
    return root, left, right


def _config(**calibration):
    return parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"}, "detector": {"method": "opencv"},
                         "calibration": calibration,
                         "output": {"formats": ["opencv-yaml", "ros-yaml", "corners-vnl", "json"]}})


def test_rig_run_end_to_end(rendered_rig, tmp_path, caplog):
    root, left, right = rendered_rig
    out = tmp_path / "out"
    with caplog.at_level(logging.WARNING, logger="calib"):
        run = run_rig_calibration([("left", left), ("right", right)], _config(), out_dir=out, jobs=1)
    assert any("left06.png: frame 6 has the board in this camera only" in m for m in caplog.messages)
    assert run.rig.pairs["right"].frames == ["0", "1", "2", "3", "4", "5"]
    # within 4 of its own 1-sigma of the truth (6 frames of OpenCV's corners: sigma(Tz) is about 0.3 mm)
    err_t, sigma_t = np.abs(run.rig.T("right") - T10), run.rig.rt_std[1, 3:]
    assert np.all(err_t < 4 * sigma_t) and sigma_t.max() < 1.0, (err_t, sigma_t)
    err_r = np.abs(run.rig.rt_cam_ref[1, :3] - R10)
    assert np.all(err_r < 4 * run.rig.rt_std[1, :3]), (err_r, run.rig.rt_std[1, :3])
    for name in ("stereo.yaml", "rig.yaml", "rig.json", "corners.vnl", "left.yaml", "right.yaml",
                 "left/camera.yaml", "left/run.json", "right/camera.yaml", "right/camera_info.yaml"):
        assert (out / name).is_file(), name
    assert not list(out.glob(".calib-staging-*"))
    ros_l, ros_r = read_ros_yaml(out / "left.yaml"), read_ros_yaml(out / "right.yaml")
    assert (ros_l["camera_name"], ros_r["camera_name"]) == ("left", "right")
    assert (ros_r["image_width"], ros_r["image_height"]) == (720, 540)
    P2 = ros_r["projection_matrix"]
    assert P2[0, 3] == pytest.approx(-P2[0, 0] * run.rig.baseline("right")[0] / 1000.0, rel=1e-3)  # -fx' B, B in m
    assert np.allclose(ros_l["projection_matrix"][:, 3], 0.0)
    assert np.allclose(ros_l["rectification_matrix"] @ ros_l["rectification_matrix"].T, np.eye(3))
    vnl = (out / "corners.vnl").read_text().splitlines()
    assert any(line.startswith("left/left00.png ") for line in vnl)
    assert any(line.startswith("right/right05.png ") for line in vnl)


def test_rig_run_pairs_by_order(rendered_rig, tmp_path):
    root, left, right = rendered_rig
    # order pairing over folders of equal length: the same frames as by number
    both = tmp_path / "left"
    both.mkdir()
    for p in sorted(left.iterdir())[:6]:
        shutil.copy(p, both / p.name.replace("left", "L_"))
    run = run_rig_calibration([("left", both), ("right", right)], _config(), jobs=1, pair_by="order")
    assert run.rig.pairs["right"].frames == ["0", "1", "2", "3", "4", "5"]


def test_rig_run_bad_folders_name_the_folder_and_write_nothing(rendered_rig, tmp_path):
    root, left, right = rendered_rig
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "out"
    with pytest.raises(InputError, match=str(empty)):
        run_rig_calibration([("left", left), ("right", empty)], _config(), out_dir=out)
    blank = tmp_path / "blank"
    blank.mkdir()
    cv2.imwrite(str(blank / "blank01.png"), np.full((480, 640), 128, np.uint8))
    with pytest.raises(ConfigError, match=f"no image in {blank} shows a board"):
        run_rig_calibration([("left", left), ("right", blank)], _config(), out_dir=out)
    few = tmp_path / "few"
    few.mkdir()
    for i in (0, 1):
        shutil.copy(right / f"right0{i}.png", few / f"right0{i}.png")
    shutil.copy(right / "right02.png", few / "right12.png")  # a frame number left/ lacks
    with pytest.raises(CalibrationError, match="share only 2 frames"):
        run_rig_calibration([("left", left), ("right", few)], _config(min_views=2), out_dir=out)
    assert not out.exists() or not any(out.iterdir())


def test_cli_rig_run_and_errors(rendered_rig, tmp_path):
    root, left, right = rendered_rig
    out = tmp_path / "out"
    runner = CliRunner()
    res = runner.invoke(main, ["run", "--images", str(left), "--images", str(right), "--pattern", "9x6",
                               "--square-size", "30mm", "--method", "opencv", "--no-report", "--ros",
                               "--out", str(out), "-j", "1"])
    assert res.exit_code == 0, res.output
    assert "left -> right (opencv): baseline 119.0" in res.output
    s = read_opencv_yaml(out / "stereo.yaml")
    assert s["baseline"] == pytest.approx(float(np.linalg.norm(T10)), abs=0.5)
    empty = tmp_path / "empty"
    empty.mkdir()
    res = runner.invoke(main, ["run", "--images", str(left), "--images", str(empty), "--pattern", "9x6",
                               "--square-size", "30mm", "--no-report", "--out", str(tmp_path / "o2")])
    assert res.exit_code == 1
    assert str(empty) in res.output and "\n" not in res.output.strip().split("Error: ", 1)[1]
    res = runner.invoke(main, ["run", "--images", str(left), "--images", str(left), "--pattern", "9x6",
                               "--square-size", "30mm"])
    assert res.exit_code == 2 and "both named 'left'" in res.output


def test_config_cameras_list_round_trips_and_is_checked(tmp_path):
    c = parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"},
                      "cameras": [{"images": "data/left/"}, {"name": "R", "images": "data/right"}]})
    assert [(k.name, k.images) for k in c.cameras] == [("left", "data/left/"), ("R", "data/right")]
    assert parse_config(c.to_dict()) == c
    assert "cameras" not in parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"}}).to_dict()
    with pytest.raises(ConfigError, match=r"cameras\.1\.name: camera names must differ; 'left' is used twice"):
        parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"},
                      "cameras": [{"images": "a/left"}, {"images": "b/left"}]})
    with pytest.raises(ConfigError, match=r"cameras\.0\.images: expected the camera's image folder; got None"):
        parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"}, "cameras": [{"name": "x"}]})
    with pytest.raises(ConfigError, match=r"cameras\.0\.name: expected a name .*; got '0cam'"):
        parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"}, "cameras": [{"name": "0cam", "images": "x"}]})
    with pytest.raises(ConfigError, match=r"cameras: expected a list"):
        parse_config({"board": {"pattern": [9, 6], "square_size": "30 mm"}, "cameras": "left"})


@pytest.mark.parametrize("backend", ["opencv", "mrcal"])
def test_three_cameras_each_against_the_first(backend):
    r20, t20 = np.array([-0.02, 0.09, -0.01]), np.array([-240.0, -3.0, 5.0])
    obs = _exact_rig(10)
    extra = []
    for i, (r0, t0) in enumerate(_poses(10)):
        r2, t2 = cv2.composeRT(r0, t0, r20, t20)[:2]
        q = cv2.projectPoints(BOARD.object_points, r2, t2, K0, D1)[0].reshape(-1, 2)
        extra.append(Observation.full_view("third", str(i), q, sigma_px=np.full(len(q), 0.01), image_size=(640, 480)))
    obs = Observations(BOARD, obs.views + extra)
    config = CalibrationConfig(backend=backend, coefficients=5, regularization=False)
    rig = calibrate_rig(obs, config=config)
    assert rig.cameras == ["left", "right", "third"]
    assert np.abs(rig.T("right") - T10).max() < 1e-5 and np.abs(rig.T("third") - t20).max() < 1e-5  # mm
    assert _rotation_error_rad(rig.R("third"), r20) < 1e-8
    if backend == "opencv":
        assert rig.extra["joint_intrinsics"] is False  # camera 0 keeps one set of intrinsics


def test_cli_rig_from_the_configs_cameras_list(rendered_rig, tmp_path):
    import yaml

    root, left, right = rendered_rig
    cfg = tmp_path / "rig.yaml"
    cfg.write_text(yaml.safe_dump({"board": {"pattern": [9, 6], "square_size": "30 mm"},
                                   "detector": {"method": "opencv"},
                                   "cameras": [{"name": "cam0", "images": str(left)},
                                               {"name": "cam1", "images": str(right)}]}))
    res = CliRunner().invoke(main, ["run", "--config", str(cfg), "--no-report", "--out", str(tmp_path / "out"),
                                    "-j", "1"])
    assert res.exit_code == 0, res.output
    assert "cam0 -> cam1 (opencv): baseline 119.0" in res.output
    assert (tmp_path / "out" / "cam1" / "camera.yaml").is_file()
    assert read_opencv_yaml(tmp_path / "out" / "stereo.yaml")["camera_2"] == "cam1"
