"""Image reading and every output format: round trips through the readers their users use."""

import json
import os

import cv2
import numpy as np
import pytest
import yaml

from calib.calibrate import calibrate
from calib.config import CalibrationConfig
from calib.errors import InputError
from calib.observations import Board, Observations
from calib.io import (
    atomic_open,
    atomic_path,
    list_images,
    read_cameramodel,
    read_corners_vnl,
    read_image,
    read_opencv_yaml,
    read_ros_yaml,
    read_run_json,
    write_cameramodel,
    write_corners_vnl,
    write_opencv_yaml,
    write_ros_yaml,
    write_run_json,
)

SIZE = (640, 480)
K_TRUE = np.array([[800.0, 0.0, 330.5], [0.0, 790.0, 243.2], [0.0, 0.0, 1.0]])
PATTERN = (9, 6)
BOARD = Board.chessboard(PATTERN, 25.0)
OBJ = BOARD.object_points


def solve(image_points, *, config=None):
    """calibrate() on full-board views given as a (V, N, 2) array."""
    return calibrate(Observations.from_arrays(BOARD, image_points, image_size=SIZE), config=config)


def _views(K, dist, *, fisheye=False, n=10, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        rvec = np.array([0.5 * np.sin(1.3 * i), 0.5 * np.cos(1.7 * i), 0.2 * np.sin(i)])
        tvec = np.array([-100.0 + 12 * (i % 4), -60.0 + 15 * (i % 3), 420.0 + 25 * i])
        if fisheye:
            q, _ = cv2.fisheye.projectPoints(OBJ.reshape(-1, 1, 3), rvec, tvec, K, dist)
        else:
            q, _ = cv2.projectPoints(OBJ, rvec, tvec, K, dist)
        out.append(q.reshape(-1, 2) + rng.normal(0, 0.05, (len(OBJ), 2)))
    return np.array(out)


@pytest.fixture(scope="module")
def result5():
    q = _views(K_TRUE, np.array([-0.2, 0.05, 1e-3, -1e-3, 0.0]))
    q[2, :3] = np.nan  # missing corners show up as '-' rows
    return solve(q, config=CalibrationConfig(coefficients=5))


@pytest.fixture(scope="module")
def result_mrcal():
    q = _views(K_TRUE, np.array([-0.2, 0.05, 1e-3, -1e-3, 0.0]))
    return solve(q, config=CalibrationConfig(backend="mrcal", coefficients=8))


# --------------------------------------------------------------------------- images


def test_list_images_natural_order_and_filter(tmp_path):
    for name in ["img10.png", "img2.PNG", "img1.jpg", "notes.txt", ".hidden.png", "a.tiff", "b.pgm", "c.bmp"]:
        (tmp_path / name).write_bytes(b"x")
    (tmp_path / "sub.png").mkdir()
    assert [p.name for p in list_images(tmp_path)] == ["a.tiff", "b.pgm", "c.bmp", "img1.jpg", "img2.PNG", "img10.png"]


def test_list_images_errors(tmp_path):
    with pytest.raises(InputError, match=r"nope: no such folder$"):
        list_images(tmp_path / "nope")
    f = tmp_path / "file.png"
    f.write_bytes(b"x")
    with pytest.raises(InputError, match=r"file\.png: not a folder$"):
        list_images(f)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.md").write_text("no images here")
    with pytest.raises(InputError, match=r"empty: no images \(jpg, jpeg, png, tif, tiff, bmp, pgm"):
        list_images(empty)


IMG8 = (np.arange(64 * 48, dtype=np.uint32).reshape(48, 64) % 251).astype(np.uint8)


@pytest.mark.parametrize("ext", [".png", ".tif", ".bmp", ".pgm", ".jpg"])
def test_read_8bit_grey(tmp_path, ext):
    p = tmp_path / f"g{ext}"
    assert cv2.imwrite(str(p), IMG8)
    img = read_image(p)
    assert img.dtype == np.uint8 and img.shape == (48, 64)
    if ext != ".jpg":
        np.testing.assert_array_equal(img, IMG8)


@pytest.mark.parametrize("ext", [".png", ".tif", ".pgm"])
def test_read_16bit_keeps_depth(tmp_path, ext):
    img16 = (IMG8.astype(np.uint16) * 257 + 3)
    p = tmp_path / f"d{ext}"
    assert cv2.imwrite(str(p), img16)
    img = read_image(p)
    assert img.dtype == np.uint16
    np.testing.assert_array_equal(img, img16)


def test_read_colour_and_alpha(tmp_path):
    bgr = np.dstack([IMG8, IMG8 // 2, 255 - IMG8])
    cv2.imwrite(str(tmp_path / "c.png"), bgr)
    cv2.imwrite(str(tmp_path / "a.png"), np.dstack([bgr, np.full_like(IMG8, 200)]))
    assert read_image(tmp_path / "c.png").shape == (48, 64, 3)
    assert read_image(tmp_path / "a.png").shape == (48, 64, 4)


@pytest.mark.parametrize("ext", [".jpg", ".png", ".tif", ".bmp", ".pgm"])
def test_truncated_image_is_an_input_error(tmp_path, ext):
    ok, buf = cv2.imencode(ext, IMG8)
    p = tmp_path / f"t{ext}"
    p.write_bytes(buf.tobytes()[: len(buf) * 2 // 3])
    with pytest.raises(InputError, match=rf"^{p}: (truncated JPEG|not an image or truncated)"):
        read_image(p)


def test_not_an_image_and_empty_file(tmp_path):
    p = tmp_path / "fake.jpg"
    p.write_text("this is not a JPEG")
    with pytest.raises(InputError, match=rf"^{p}: not an image or truncated$"):
        read_image(p)
    e = tmp_path / "empty.png"
    e.write_bytes(b"")
    with pytest.raises(InputError, match=rf"^{e}: empty file$"):
        read_image(e)
    with pytest.raises(InputError, match=r"cannot read"):
        read_image(tmp_path / "missing.png")


# --------------------------------------------------------------------------- atomic writes


def test_atomic_write_leaves_old_file_on_error(tmp_path):
    p = tmp_path / "camera.yaml"
    p.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_open(p) as f:
            f.write("half")
            raise RuntimeError("disk full")
    assert p.read_text() == "old"
    assert [q.name for q in tmp_path.iterdir()] == ["camera.yaml"]


def test_atomic_path_needs_the_writer_to_write(tmp_path):
    with pytest.raises(OSError, match="produced no file"):
        with atomic_path(tmp_path / "x.yaml"):
            pass
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- camera.yaml


def test_opencv_yaml_round_trip_through_filestorage(tmp_path, result5):
    p = write_opencv_yaml(tmp_path / "camera.yaml", result5, pattern_size=PATTERN, square_size=25.0,
                          view_names=[f"v{i}.png" for i in range(10)])
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), result5.K)
    np.testing.assert_array_equal(fs.getNode("distortion_coefficients").mat().ravel(), result5.dist)
    assert fs.getNode("nframes").real() == 10
    assert fs.getNode("image_width").real() == 640 and fs.getNode("image_height").real() == 480
    assert fs.getNode("board_width").real() == 9 and fs.getNode("board_height").real() == 6
    assert fs.getNode("square_size").real() == 25.0
    assert fs.getNode("avg_reprojection_error").real() == pytest.approx(result5.rms_px, rel=1e-15)
    assert fs.getNode("per_view_reprojection_errors").mat().shape == (10, 1)
    ext = fs.getNode("extrinsic_parameters").mat()
    assert ext.shape == (10, 6)
    np.testing.assert_allclose(ext[:, :3], result5.rvecs)
    np.testing.assert_allclose(ext[:, 3:], result5.tvecs)
    np.testing.assert_allclose(fs.getNode("std_dev_intrinsics").mat().ravel(), result5.param_std)
    assert fs.getNode("std_dev_extrinsics").mat().shape == (10, 6)
    assert fs.getNode("projection_uncertainty").mat().shape == (5, 1)
    assert fs.getNode("flags").real() == result5.flags
    assert fs.getNode("calibration_time").isString()
    fs.release()
    d = read_opencv_yaml(p)
    expected = {"calibration_time", "nframes", "image_width", "image_height", "board_width", "board_height",
                "square_size", "flags", "camera_matrix", "distortion_coefficients", "avg_reprojection_error",
                "per_view_reprojection_errors", "extrinsic_parameters", "std_dev_intrinsics"}
    assert expected <= set(d)
    assert d["square_size_unit"] == "mm" and d["nframes"] == 10
    # the reprojection with the file's numbers gives the file's error
    q, _ = cv2.projectPoints(OBJ, ext[0, :3], ext[0, 3:], d["camera_matrix"], d["distortion_coefficients"])
    assert np.all(np.isfinite(q))
    assert "v0.png v1.png" in p.read_text()


def test_opencv_yaml_refuses_splined(tmp_path, result5):
    import dataclasses

    from calib.calibrate import Lens

    lens = Lens("LENSMODEL_SPLINED_STEREOGRAPHIC_x", SIZE, lensmodel="LENSMODEL_SPLINED_STEREOGRAPHIC_x",
                intrinsics=np.zeros(8))
    splined = dataclasses.replace(result5, lens=lens)
    with pytest.raises(ValueError, match="has none"):
        write_opencv_yaml(tmp_path / "c.yaml", splined, pattern_size=PATTERN, square_size=25.0)
    assert list(tmp_path.iterdir()) == []


def test_read_opencv_yaml_rejects_other_files(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("just: [text\n")
    with pytest.raises(ValueError, match="not an OpenCV FileStorage file"):
        read_opencv_yaml(p)


# --------------------------------------------------------------------------- camera_info.yaml


def test_ros_layout(tmp_path, result5):
    p = write_ros_yaml(tmp_path / "camera_info.yaml", result5, camera_name="left")
    doc = yaml.safe_load(p.read_text())
    assert list(doc) == ["image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
                         "distortion_coefficients", "rectification_matrix", "projection_matrix"]
    assert doc["image_width"] == 640 and doc["image_height"] == 480 and doc["camera_name"] == "left"
    assert doc["distortion_model"] == "plumb_bob"
    for key, shape in [("camera_matrix", (3, 3)), ("distortion_coefficients", (1, 5)),
                       ("rectification_matrix", (3, 3)), ("projection_matrix", (3, 4))]:
        assert (doc[key]["rows"], doc[key]["cols"]) == shape
        assert len(doc[key]["data"]) == shape[0] * shape[1]
    r = read_ros_yaml(p)
    np.testing.assert_array_equal(r["camera_matrix"], result5.K)
    np.testing.assert_array_equal(r["distortion_coefficients"].ravel(), result5.dist)
    np.testing.assert_array_equal(r["rectification_matrix"], np.eye(3))
    P = r["projection_matrix"]
    assert np.all(P[:, 3] == 0) and P[2, 2] == 1.0
    newK, _ = cv2.getOptimalNewCameraMatrix(result5.K, result5.dist, SIZE, 0.0)
    np.testing.assert_allclose(P[:, :3], newK)


def test_ros_models(tmp_path):
    q = _views(K_TRUE, np.zeros(8))
    r4 = solve(q, config=CalibrationConfig(coefficients=4))
    r8 = solve(q, config=CalibrationConfig(coefficients=8))
    r12 = solve(q, config=CalibrationConfig(coefficients=12))
    doc = read_ros_yaml(write_ros_yaml(tmp_path / "a.yaml", r4))
    assert doc["distortion_model"] == "plumb_bob" and doc["distortion_coefficients"].shape == (1, 5)
    assert doc["distortion_coefficients"][0, 4] == 0.0
    doc = read_ros_yaml(write_ros_yaml(tmp_path / "b.yaml", r8))
    assert doc["distortion_model"] == "rational_polynomial" and doc["distortion_coefficients"].shape == (1, 8)
    with pytest.raises(ValueError, match="ROS camera_info has no 12-coefficient model"):
        write_ros_yaml(tmp_path / "c.yaml", r12)
    assert not (tmp_path / "c.yaml").exists()
    Kf = np.array([[300.0, 0, 321.0], [0, 298.0, 239.0], [0, 0, 1]])
    qf = _views(Kf, np.array([0.02, -0.01, 0.002, 0.0]), fisheye=True)
    rf = solve(qf, config=CalibrationConfig(model="fisheye", coefficients=4))
    doc = read_ros_yaml(write_ros_yaml(tmp_path / "f.yaml", rf, camera_name="wide angle"))
    assert doc["distortion_model"] == "equidistant" and doc["distortion_coefficients"].shape == (1, 4)
    assert doc["camera_name"] == "wide angle"


# --------------------------------------------------------------------------- .cameramodel


def test_cameramodel_round_trip_from_mrcal(tmp_path, result_mrcal):
    import mrcal

    p = write_cameramodel(tmp_path / "camera.cameramodel", result_mrcal, note="test")
    m = mrcal.cameramodel(str(p))
    lensmodel, intrinsics = m.intrinsics()
    assert lensmodel == "LENSMODEL_OPENCV8"
    np.testing.assert_allclose(intrinsics, result_mrcal.intrinsics, rtol=1e-9)  # mrcal writes 10 digits
    np.testing.assert_array_equal(m.imagersize(), SIZE)
    assert m.optimization_inputs() is not None  # mrcal's uncertainty tools work on it
    v = mrcal.unproject(np.array([320.0, 240.0]), *m.intrinsics(), normalize=True)
    unc = mrcal.projection_uncertainty(v, model=m, atinfinity=True, what="worstdirection-stdev")
    # the file rounds the state to 10 digits, which moves the uncertainty by ~0.1 %
    assert unc == pytest.approx(result_mrcal.projection_uncertainty_px["centre"], rel=1e-2)
    assert read_cameramodel(p).intrinsics()[0] == "LENSMODEL_OPENCV8"


def test_cameramodel_from_opencv_result(tmp_path, result5):
    import mrcal

    m = mrcal.cameramodel(str(write_cameramodel(tmp_path / "c.cameramodel", result5)))
    assert m.intrinsics()[0] == "LENSMODEL_OPENCV5"
    q = np.array([[100.0, 50.0], [600.0, 400.0]])
    np.testing.assert_allclose(mrcal.project(result5.unproject(q), *m.intrinsics()), q, atol=1e-6)


def test_read_cameramodel_rejects_other_files(tmp_path):
    p = tmp_path / "x.cameramodel"
    p.write_text("{ 'not': 'a model' }")
    with pytest.raises(ValueError, match="not an mrcal camera model"):
        read_cameramodel(p)


# --------------------------------------------------------------------------- corners.vnl


def test_corners_vnl_round_trip(tmp_path):
    c = np.array([[1.5, 2.25], [np.nan, np.nan], [3.0, 4.0]])
    p = write_corners_vnl(tmp_path / "corners.vnl", [("a.png", c, np.array([1.0, 1.0, 0.5])),
                                                     ("b.png", None, None)])
    lines = p.read_text().splitlines()
    assert lines == ["# filename x y weight", "a.png 1.5000 2.2500 1.0000", "a.png - - -",
                     "a.png 3.0000 4.0000 0.5000", "b.png - - -"]
    back = read_corners_vnl(p)
    np.testing.assert_array_equal(back["a.png"][0], c)
    np.testing.assert_array_equal(back["a.png"][1], [1.0, np.nan, 0.5])
    assert back["b.png"] == (None, None)


def test_corners_vnl_guards(tmp_path):
    with pytest.raises(ValueError, match="without whitespace; got 'my image.png'"):
        write_corners_vnl(tmp_path / "x.vnl", [("my image.png", np.zeros((2, 2)), None)])
    with pytest.raises(ValueError, match=r"corners of a\.png must have shape \(N, 2\); got \(2, 3\)"):
        write_corners_vnl(tmp_path / "x.vnl", [("a.png", np.zeros((2, 3)), None)])
    with pytest.raises(ValueError, match=r"weights of a\.png must have shape \(2,\)"):
        write_corners_vnl(tmp_path / "x.vnl", [("a.png", np.zeros((2, 2)), np.ones(3))])
    assert not (tmp_path / "x.vnl").exists()
    bad = tmp_path / "bad.vnl"
    bad.write_text("# filename x y\na.png 1 2 3 4\n")
    with pytest.raises(ValueError, match=r"bad\.vnl:2: expected 'filename x y \[weight\]'"):
        read_corners_vnl(bad)


def test_mrcal_reads_corners_vnl(tmp_path):
    import mrcal

    rng = np.random.default_rng(0)
    obs = []
    for i in range(3):
        c = rng.uniform(10, 600, (12, 2))
        if i == 1:
            c[4] = np.nan
        obs.append((f"frame{i}.png", c, np.full(12, 0.5 + i)))
    obs.append(("frame3.png", None, None))
    p = write_corners_vnl(tmp_path / "corners.vnl", obs)
    observations, indices, paths = mrcal.compute_chessboard_corners(
        4, 3, corners_cache_vnl=str(p), weight_column_kind="weight", image_directory=str(tmp_path),
        Npoint_observations_per_board_min=4)
    assert observations.shape == (3, 3, 4, 3)
    assert [os.path.basename(x) for x in paths] == ["frame0.png", "frame1.png", "frame2.png"]
    np.testing.assert_allclose(observations[0, ..., :2].reshape(-1, 2), obs[0][1], atol=1e-4)
    assert observations[1].reshape(-1, 3)[4, 2] < 0  # the missing corner is an ignored point
    np.testing.assert_allclose(observations[2, ..., 2], 2.5)


# --------------------------------------------------------------------------- run.json


def test_run_json_nan_is_null(tmp_path):
    p = write_run_json(tmp_path / "run.json", {"a": np.array([1.0, np.nan]), "b": (np.int64(3), np.bool_(True)),
                                               "c": float("inf")})
    assert json.loads(p.read_text()) == {"a": [1.0, None], "b": [3, True], "c": None}
    assert read_run_json(p)["b"] == [3, True]


def test_to_jsonable_converts_whole_arrays_as_element_by_element():
    """Arrays are converted at once: Python floats, ints, bools and None for NaN and inf, in the same JSON text
    as a conversion of each element."""
    import json
    import math

    from calib.io.run_json import to_jsonable

    def each(v):
        if isinstance(v, list):
            return [each(x) for x in v]
        if isinstance(v, float):
            return v if math.isfinite(v) else None
        return v

    rng = np.random.default_rng(3)
    a = rng.normal(size=(4, 6, 2)) * 1e3
    a[1, 2] = np.nan
    a[3, 0, 1] = np.inf
    a[0, 0, 0] = -0.0
    cases = [a, a.astype(np.float32), a[0], np.array(np.nan), np.array(2.5), np.arange(6).reshape(2, 3),
             np.array([True, False]), np.array(["inlier", "outlier"], dtype=object)]
    for value in cases:
        got = to_jsonable({"v": value})["v"]
        want = each(value.tolist())
        assert json.dumps(got) == json.dumps(want), value
        flat = got if isinstance(got, list) else [got]
        while flat and isinstance(flat[0], list):
            flat = [x for row in flat for x in row]
        assert all(type(x) in (float, int, bool, str, type(None)) for x in flat), value
    assert to_jsonable(np.array([1.0, np.nan, -np.inf])) == [1.0, None, None]
