"""The pipeline on the real photo sets in ../shared/data (skipped when absent).

Each set's SOURCE.md documents its board and quirks; the expectations below
come from there (e.g. udacity's two 1281x721 images and three cut-off boards).
"""

import json

import pytest

from calib.config import parse_config
from calib.errors import InputError
from calib.pipeline import run_calibration

SETS = {
    # name: (folder, pattern, square size, image size)
    "bouguet-left": ("opencv-bouguet-stereo-640x480/left", (9, 6), "30 mm", (640, 480)),
    "southeastleo-left": ("southeastleo-stereo-752x480/left", (11, 8), "1 mm", (752, 480)),
    "udacity": ("udacity-carnd-camera_cal-1280x720/images", (9, 6), "1 mm", (1280, 720)),
}


def config_for(pattern, square, **sections):
    raw = {"board": {"pattern": list(pattern), "square_size": square}, "images": {"size_mismatch": "skip"},
           "output": {"formats": ["opencv-yaml", "corners-vnl", "json"]}}  # the report has its own tests
    raw.update(sections)
    return parse_config(raw)


@pytest.fixture(scope="module")
def runs(data_dir, tmp_path_factory):
    """``run_calibration`` with the default detector on each set, once."""
    out = {}
    for name, (folder, pattern, square, _) in SETS.items():
        image_dir = data_dir / folder
        if not image_dir.is_dir():
            continue
        out[name] = run_calibration(image_dir, config_for(pattern, square), jobs=2,
                                    out_dir=tmp_path_factory.mktemp(name))
    return out


@pytest.mark.parametrize("name", sorted(SETS))
def test_run_completes(runs, name):
    if name not in runs:
        pytest.skip(f"{SETS[name][0]} not present")
    run = runs[name]
    c = run.calibration
    assert run.image_size == SETS[name][3]
    assert c.n_views_used >= 8
    assert 0.01 < c.rms_px < 1.0  # real corners: a few hundredths to tenths of a pixel
    for key in ("fx", "fy"):
        assert 0.5 * run.image_size[0] < c.value_of(key) < 3 * run.image_size[0]
        assert 0 < c.std_of(key) < 0.02 * c.value_of(key)
    w, h = run.image_size
    assert abs(c.value_of("cx") - w / 2) < 0.15 * w and abs(c.value_of("cy") - h / 2) < 0.15 * h
    for fmt in ("opencv-yaml", "corners-vnl", "json"):
        assert run.files[fmt].is_file()


def test_bouguet_matches_the_known_calibration(runs):
    """OpenCV's sample calibration of left??.jpg: fx ~ fy ~ 532-537 px, strong barrel k1 ~ -0.28."""
    if "bouguet-left" not in runs:
        pytest.skip("bouguet set not present")
    c = runs["bouguet-left"].calibration
    assert c.n_views_used == 13
    assert 525 < c.value_of("fx") < 545 and 525 < c.value_of("fy") < 545
    assert -0.35 < c.value_of("k1") < -0.2


def test_udacity_quirks_are_recorded(runs):
    if "udacity" not in runs:
        pytest.skip("udacity set not present")
    run = runs["udacity"]
    status = {r.name: r.status for r in run.records}
    assert status["calibration7.jpg"] == "size mismatch" and status["calibration15.jpg"] == "size mismatch"
    assert status["calibration1.jpg"] == "no board" and status["calibration5.jpg"] == "no board"
    doc = json.loads(run.files["json"].read_text())
    assert {im["file"]: im["status"] for im in doc["images"]} == status


def test_udacity_sizes_are_an_error_by_default(data_dir):
    folder = data_dir / SETS["udacity"][0]
    if not folder.is_dir():
        pytest.skip("udacity set not present")
    config = parse_config({"board": {"pattern": [9, 6], "square_size": "1 mm"}, "detector": {"method": "opencv"}})
    with pytest.raises(InputError, match=r"most are 1280x720, but calibration7\.jpg \(1281x721\), "
                                         r"calibration15\.jpg \(1281x721\)"):
        run_calibration(folder, config, jobs=2)


def test_mrcal_backend_on_bouguet(data_dir, tmp_path):
    folder = data_dir / SETS["bouguet-left"][0]
    if not folder.is_dir():
        pytest.skip("bouguet set not present")
    opencv = run_calibration(folder, config_for((9, 6), "30 mm", detector={"method": "opencv"},
                                                calibration={"coefficients": 5}), jobs=2)
    mrcal = run_calibration(folder, config_for((9, 6), "30 mm", detector={"method": "opencv"},
                                               calibration={"backend": "mrcal", "coefficients": 5},
                                               output={"formats": ["cameramodel", "json"]}),
                            jobs=2, out_dir=tmp_path)
    for key in ("fx", "fy", "cx", "cy"):
        sigma = max(opencv.calibration.std_of(key), mrcal.calibration.std_of(key))
        assert abs(opencv.calibration.value_of(key) - mrcal.calibration.value_of(key)) < 4 * sigma, key
    assert (tmp_path / "camera.cameramodel").is_file()


def test_bouguet_stereo_pair_baseline(data_dir, tmp_path):
    """OpenCV's stereo sample pairs: a baseline of about 99.8 mm, and stereo.yaml usable by initUndistortRectifyMap."""
    import cv2
    import numpy as np

    from calib.io.opencv_yaml import read_opencv_yaml
    from calib.rig import run_rig_calibration

    root = data_dir / "opencv-bouguet-stereo-640x480"
    if not (root / "left").is_dir():
        pytest.skip(f"{root} not present")
    run = run_rig_calibration([("left", root / "left"), ("right", root / "right")],
                              config_for((9, 6), "30 mm"), out_dir=tmp_path, jobs=2)
    b, sigma = run.rig.baseline("right")
    assert abs(b - 99.8) < 0.3 and sigma < 0.1, (b, sigma)  # mm
    assert run.rig.pairs["right"].frames == [str(i) for i in (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)]
    epi = np.array(list(run.epipolar_px["right"].values()))
    assert np.sqrt(np.mean(epi ** 2)) < 0.15  # px; OpenCV's corners give 0.27 (benchmarks/rig.py)
    s = read_opencv_yaml(tmp_path / "stereo.yaml")
    mx, my = cv2.initUndistortRectifyMap(s["M1"], s["D1"], s["R1"], s["P1"], (640, 480), cv2.CV_32FC1)
    assert mx.shape == (480, 640) and np.isfinite(mx).all()
