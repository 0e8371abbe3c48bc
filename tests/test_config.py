"""Config schema: defaults, every guard, YAML errors with line numbers, overrides."""

from pathlib import Path

import pytest

from calib.config import (
    CalibrationConfig,
    Config,
    load_config,
    parse_config,
    parse_pattern,
    parse_square_size,
)
from calib.errors import ConfigError

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
BOARD = {"pattern": [9, 6], "square_size": "30 mm"}


def cfg(**sections) -> Config:
    raw = {"board": dict(BOARD)}
    raw.update(sections)
    return parse_config(raw)


def test_defaults():
    c = cfg()
    assert c.board.pattern == (9, 6)
    assert (c.board.square_size, c.board.unit) == (30.0, "mm")
    assert c.detector.method == "subpixel-edge"
    assert c.calibration == CalibrationConfig()
    assert c.calibration.backend == "opencv" and c.calibration.coefficients == 5
    assert c.output.formats == ("opencv-yaml", "corners-vnl", "json", "report")
    assert c.images.size_mismatch == "error"


def test_mrcal_defaults_to_opencv8_and_writes_cameramodel():
    c = cfg(calibration={"backend": "mrcal"})
    assert c.calibration.lensmodel == "LENSMODEL_OPENCV8"
    assert "cameramodel" in c.output.formats


def test_mrcal_lensmodel_name_becomes_pinhole():
    c = cfg(calibration={"backend": "mrcal", "model": "LENSMODEL_OPENCV12"})
    assert (c.calibration.model, c.calibration.coefficients) == ("pinhole", 12)


def test_splined_model_has_no_opencv_yaml():
    model = "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=100"
    c = cfg(calibration={"backend": "mrcal", "model": model})
    assert c.calibration.is_splined and c.calibration.lensmodel == model
    assert "opencv-yaml" not in c.output.formats and "cameramodel" in c.output.formats


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.yaml")), ids=lambda p: p.name)
def test_example_configs_load(path):
    c = load_config(path)
    assert c.source == str(path)


def test_example_configs_cover_the_issue():
    loaded = [load_config(p) for p in sorted(CONFIGS.glob("*.yaml"))]
    patterns = {c.board.pattern for c in loaded}
    assert {(9, 6), (11, 8)} <= patterns
    assert any(c.board.pattern == (9, 6) and c.board.square_size == 30 and c.board.unit == "mm" for c in loaded)
    assert any(c.calibration.backend == "mrcal" and c.calibration.is_splined for c in loaded)


@pytest.mark.parametrize(
    "value, expected", [("9x6", (9, 6)), ("11 x 8", (11, 8)), ([9, 6], (9, 6)), ((7, 5), (7, 5))]
)
def test_parse_pattern(value, expected):
    assert parse_pattern(value) == expected


@pytest.mark.parametrize("value", ["9", [9], [9, 6, 1], [2, 6], ["9", "6"], [9.0, 6], [True, 6], None])
def test_parse_pattern_rejects(value):
    with pytest.raises(ConfigError, match=r"board\.pattern: expected \[cols, rows\]"):
        parse_pattern(value)


@pytest.mark.parametrize(
    "value, expected",
    [("30 mm", (30.0, "mm")), ("2.5cm", (2.5, "cm")), ("0.03 m", (0.03, "m")), ("1 in", (1.0, "in"))],
)
def test_parse_square_size(value, expected):
    assert parse_square_size(value) == expected


def test_bare_number_square_size_names_the_missing_unit():
    with pytest.raises(ConfigError, match=r"board\.square_size: .*bare number has no unit.*got 30"):
        cfg(board={"pattern": [9, 6], "square_size": 30})


@pytest.mark.parametrize("value", ["30 furlongs", "-3 mm", "0 mm", "mm", [30, "mm"]])
def test_square_size_rejects(value):
    with pytest.raises(ConfigError, match=r"board\.square_size: expected a positive length"):
        parse_square_size(value)


@pytest.mark.parametrize(
    "sections, match",
    [
        ({"camera": {}}, r"^camera: unknown key; expected one of board, images, detector"),
        ({"detector": {"methd": "opencv"}}, r"^detector\.methd: unknown key; expected one of method"),
        ({"calibration": {"outliers": {"treshold": 3}}}, r"^calibration\.outliers\.treshold: unknown key"),
        ({"output": {"format": ["json"]}}, r"^output\.format: unknown key"),
        ({"images": {"size": "skip"}}, r"^images\.size: unknown key"),
    ],
)
def test_unknown_keys_are_errors(sections, match):
    with pytest.raises(ConfigError, match=match):
        cfg(**sections)


def test_missing_board():
    with pytest.raises(ConfigError, match=r"^board: missing"):
        parse_config({"detector": {"method": "opencv"}})
    with pytest.raises(ConfigError, match=r"^board\.pattern: missing"):
        parse_config({"board": {"square_size": "30 mm"}})
    with pytest.raises(ConfigError, match=r"^board\.square_size: missing"):
        parse_config({"board": {"pattern": [9, 6]}})


@pytest.mark.parametrize(
    "sections, match",
    [
        ({"detector": {"method": "sift"}}, r"detector\.method: expected one of subpixel-edge, paper, opencv, sb, harris; got 'sift'"),
        ({"detector": {"coarse": "fast"}}, r"detector\.coarse: expected one of classic, sb; got 'fast'"),
        ({"detector": {"half_window": 1}}, r"detector\.half_window: expected an integer >= 2 or null; got 1"),
        ({"detector": {"flags": ["adaptive"]}}, r"detector\.flags: unknown flag 'adaptive'"),
        ({"detector": {"flags": "adaptive_thresh"}}, r"detector\.flags: expected a list"),
        ({"images": {"size_mismatch": "crop"}}, r"images\.size_mismatch: expected one of error, skip; got 'crop'"),
        ({"calibration": {"backend": "mrcall"}}, r"calibration\.backend: expected one of opencv, mrcal; got 'mrcall'"),
        ({"calibration": {"model": "LENSMODEL_OPENCV8"}}, r"calibration\.model: expected one of pinhole, fisheye"),
        ({"calibration": {"coefficients": 6}}, r"calibration\.coefficients: expected one of 4, 5, 8, 12, 14 .*got 6"),
        ({"calibration": {"backend": "mrcal", "coefficients": 14}}, r"calibration\.coefficients: expected one of 4, 5, 8, 12 for the mrcal"),
        ({"calibration": {"backend": "mrcal", "model": "LENSMODEL_CAHVOR"}}, r"calibration\.model: with the mrcal backend"),
        ({"calibration": {"backend": "mrcal", "model": "LENSMODEL_OPENCV8", "coefficients": 5}}, r"calibration\.coefficients: LENSMODEL_OPENCV8 has 8"),
        ({"calibration": {"backend": "mrcal", "model": "LENSMODEL_SPLINED_STEREOGRAPHIC_order=5_Nx=16_Ny=12_fov_x_deg=100"}}, r"calibration\.model: expected order 2 or 3"),
        ({"calibration": {"backend": "mrcal", "fix": ["k3"]}}, r"calibration\.fix: only the opencv backend can fix"),
        ({"calibration": {"model": "fisheye", "coefficients": 5}}, r"calibration\.coefficients: the fisheye model has 4"),
        ({"calibration": {"fix": ["k7"]}}, r"calibration\.fix: unknown parameter 'k7' for the pinhole model"),
        ({"calibration": {"model": "fisheye", "fix": ["zero_tangent"]}}, r"calibration\.fix: unknown parameter 'zero_tangent' for the fisheye"),
        ({"calibration": {"fix": "k3"}}, r"calibration\.fix: expected a list"),
        ({"calibration": {"min_views": 1}}, r"calibration\.min_views: expected an integer >= 2; got 1"),
        ({"calibration": {"focal_estimate": -5}}, r"calibration\.focal_estimate: expected a number > 0.0 or null; got -5"),
        ({"calibration": {"board_warp": "yes"}}, r"calibration\.board_warp: expected true or false; got 'yes'"),
        ({"calibration": {"outliers": {"corner_threshold": 0.5}}}, r"calibration\.outliers\.corner_threshold: expected a number > 1.0; got 0.5"),
        ({"calibration": {"outliers": {"min_corner_fraction": 1.5}}}, r"min_corner_fraction: expected a number between 0 and 1; got 1.5"),
        ({"calibration": {"outliers": {"max_iterations": 0}}}, r"max_iterations: expected an integer >= 1; got 0"),
        ({"calibration": {"outliers": True}}, r"calibration\.outliers: expected a mapping"),
        ({"output": {"formats": ["pdf"]}}, r"output\.formats: expected auto or a list of opencv-yaml"),
        ({"output": {"camera_name": "my cam"}}, r"output\.camera_name: expected a name"),
        ({"calibration": {"coefficients": 12}, "output": {"formats": ["ros-yaml"]}}, r"output\.formats: ROS camera_info has no 12-coefficient"),
        ({"calibration": {"model": "fisheye"}, "output": {"formats": ["cameramodel"]}}, r"output\.formats: mrcal's \.cameramodel has no OpenCV fisheye"),
        ({"calibration": {"backend": "mrcal", "model": "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=100"}, "output": {"formats": ["opencv-yaml"]}}, r"output\.formats: a splined model cannot be written as OpenCV"),
    ],
)
def test_guards_name_key_value_and_expectation(sections, match):
    with pytest.raises(ConfigError, match=match):
        cfg(**sections)


def test_top_level_must_be_a_mapping():
    with pytest.raises(ConfigError, match=r"expected a mapping"):
        parse_config([1, 2])


def test_overrides_win_and_are_named_in_errors():
    c = parse_config({"board": BOARD, "calibration": {"backend": "opencv"}}, overrides={"calibration.backend": "mrcal"})
    assert c.calibration.backend == "mrcal"
    c = parse_config({"board": BOARD}, overrides={"detector.method": None})  # None leaves the file's value
    assert c.detector.method == "subpixel-edge"
    with pytest.raises(ConfigError, match=r"^--method: detector\.method: expected one of"):
        parse_config({"board": BOARD}, overrides={"detector.method": "nope"},
                     override_origins={"detector.method": "--method"})


def test_error_caused_by_an_override_names_it(tmp_path):
    p = tmp_path / "board.yaml"
    p.write_text("board:\n  pattern: [9, 6]\n  square_size: 30 mm\ncalibration:\n  fix: [k3]\n")
    with pytest.raises(ConfigError, match=rf"^{p}:5: calibration\.fix: only the opencv backend can fix "
                                          r"parameters; got \['k3'\] \(with --backend mrcal\)$"):
        load_config(p, overrides={"calibration.backend": "mrcal"}, override_origins={"calibration.backend": "--backend"})


def write(tmp_path, text, name="board.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_file_errors_carry_file_and_line(tmp_path):
    p = write(tmp_path, "board:\n  pattern: [9, 6]\n  square_size: 30 mm\ncalibration:\n  backend: opencv\n  coefficients: 7\n")
    with pytest.raises(ConfigError, match=rf"^{p}:6: calibration\.coefficients: expected one of 4, 5, 8, 12, 14 .*got 7"):
        load_config(p)


def test_unknown_key_in_file_has_its_line(tmp_path):
    p = write(tmp_path, "board:\n  pattern: [9, 6]\n  square_size: 30 mm\n  colour: black\n")
    with pytest.raises(ConfigError, match=rf"^{p}:4: board\.colour: unknown key"):
        load_config(p)


def test_broken_yaml_reports_line_and_column(tmp_path):
    p = write(tmp_path, "board:\n  pattern: [9, 6\n  square_size: 30 mm\n")
    with pytest.raises(ConfigError, match=rf"^{p}:3:\d+: invalid YAML: "):
        load_config(p)


def test_tab_indented_yaml(tmp_path):
    p = write(tmp_path, "board:\n\tpattern: [9, 6]\n")
    with pytest.raises(ConfigError, match=rf"^{p}:2:\d+: invalid YAML"):
        load_config(p)


def test_missing_and_unreadable_config(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.yaml: no such config file"):
        load_config(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match=r"cannot read the config file"):
        load_config(tmp_path)  # a folder
    p = tmp_path / "bin.yaml"
    p.write_bytes(b"\xff\xfe\x00board")
    with pytest.raises(ConfigError, match=r"bin\.yaml: cannot read the config file"):
        load_config(p)


def test_empty_file_means_missing_board(tmp_path):
    p = write(tmp_path, "")
    with pytest.raises(ConfigError, match=rf"^{p}: board: missing"):
        load_config(p)


def test_to_dict_round_trips_to_plain_data():
    d = cfg(calibration={"fix": ["k3"]}).to_dict()
    assert d["board"]["pattern"] == (9, 6)
    assert d["calibration"]["fix"] == ("k3",)
    assert d["calibration"]["outliers"]["corner_threshold"] == 4.0
