"""Config schema: defaults, every guard, YAML errors with line numbers, overrides, the to_dict round trip."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from calib.config import (
    FORMAT_SUPPORT,
    BoardConfig,
    CalibrationConfig,
    Config,
    OutputConfig,
    auto_formats,
    default_coefficients,
    format_square_size,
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


# --------------------------------------------------------------------------- to_dict <-> parse_config

SPLINED = "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=100"

ROUND_TRIP = {
    "defaults": {},
    "pinhole4": {"calibration": {"coefficients": 4}},
    "pinhole5-fix": {"calibration": {"coefficients": 5, "fix": ["zero_tangent", "k3", "aspect_ratio"]}},
    "pinhole8": {"calibration": {"coefficients": 8, "fix": ["principal_point"]}},
    "pinhole12-ros-not": {"calibration": {"coefficients": 12}, "output": {"formats": ["opencv-yaml", "json"]}},
    "pinhole14": {"calibration": {"coefficients": 14, "fix": ["tauxy", "s1s2s3s4"]}},
    "fisheye": {"calibration": {"model": "fisheye", "fix": ["principal_point", "k4"]},
                "output": {"formats": ["opencv-yaml", "ros-yaml"]}},
    "mrcal-default": {"calibration": {"backend": "mrcal"}},
    "mrcal-opencv12": {"calibration": {"backend": "mrcal", "model": "LENSMODEL_OPENCV12"}},
    "mrcal-pinhole4": {"calibration": {"backend": "mrcal", "coefficients": 4, "focal_estimate": 1234.5}},
    "mrcal-splined": {"calibration": {"backend": "mrcal", "model": SPLINED, "board_warp": False,
                                      "regularization": False, "min_views": 5}},
    "detector": {"detector": {"method": "paper", "coarse": "sb", "half_window": 7,
                              "flags": ["adaptive_thresh", "fast_check"]}},
    "no-flags": {"detector": {"method": "harris", "flags": []}},
    "outliers": {"calibration": {"outliers": {"enabled": False, "corner_threshold": 3.5, "view_threshold": 2.5,
                                              "min_corner_fraction": 0.75, "max_iterations": 3}}},
    "no-formats": {"output": {"formats": []}},
    "ros-camera-name": {"output": {"formats": ["ros-yaml", "corners-vnl", "report"], "camera_name": "left/cam_0"}},
    "size-mismatch": {"images": {"size_mismatch": "skip"}},
    "board-11x8-inches": {"board": {"pattern": "11x8", "square_size": "1 in"}},
    "board-metres": {"board": {"pattern": [7, 5], "square_size": "0.1 m"}},
    "board-odd-size": {"board": {"pattern": [9, 6], "square_size": "30.123456789012 mm"}},
    "board-tiny": {"board": {"pattern": [9, 6], "square_size": "1.5e-05 m"}},
    "charuco": {"board": {"type": "charuco", "squares": [8, 8], "square_size": "1 in", "marker_size": "19.05 mm",
                          "dictionary": "DICT_4X4_1000"}},
    "charuco-legacy-first-id": {"board": {"type": "charuco", "squares": "12x9", "square_size": "30 mm",
                                          "marker_size": "22 mm", "dictionary": "DICT_5X5_100",
                                          "legacy_pattern": True, "first_marker_id": 46}},
    "chessboard-typed": {"board": {"type": "chessboard", "pattern": [9, 6], "square_size": "30 mm"}},
}


@pytest.mark.parametrize("sections", ROUND_TRIP.values(), ids=ROUND_TRIP.keys())
def test_to_dict_round_trips_through_parse_config_yaml_and_json(sections, tmp_path):
    c = cfg(**sections)
    d = c.to_dict()
    assert parse_config(d) == c
    assert parse_config(d).to_dict() == d  # and writes the same again
    assert parse_config(json.loads(json.dumps(d))) == c  # run.json
    p = tmp_path / "board.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))  # safe_dump fails on tuples or other non-YAML data
    assert load_config(p) == c
    assert Config.from_dict(d) == c


def test_to_dict_is_the_yaml_form():
    d = cfg(detector={"flags": ["fast_check"]}, calibration={"fix": ["k3"]}).to_dict()
    assert d["board"] == {"pattern": [9, 6], "square_size": "30 mm"}
    assert d["detector"]["flags"] == ["fast_check"]
    assert d["calibration"]["fix"] == ["k3"]
    assert d["calibration"]["coefficients"] == 5  # defaults are written out
    assert d["calibration"]["outliers"]["corner_threshold"] == 4.0
    assert d["output"]["formats"] == ["opencv-yaml", "corners-vnl", "json", "report"]
    assert "source" not in d and set(d) == {"board", "images", "detector", "calibration", "output"}


def test_source_is_kept_but_not_part_of_the_value(tmp_path):
    p = write(tmp_path, "board:\n  pattern: [9, 6]\n  square_size: 30 mm\n")
    c = load_config(p)
    assert c.source == str(p) and cfg() == c
    assert Config.from_dict(c.to_dict(), source="run.json").source == "run.json"


@pytest.mark.parametrize(
    "size, unit, text",
    [(30.0, "mm", "30 mm"), (2.5, "cm", "2.5 cm"), (0.1, "m", "0.1 m"), (1e-5, "m", "1e-05 m"),
     (30.123456789012, "mm", "30.123456789012 mm"), (1e16, "mm", "1e+16 mm")],
)
def test_format_square_size_reads_back_exactly(size, unit, text):
    assert format_square_size(size, unit) == text
    assert parse_square_size(text) == (size, unit)


# calib 0.1.0 stored dataclasses.asdict(config) in run.json: this is one, as json.loads reads it
CONFIG_0_1 = {
    "board": {"pattern": [9, 6], "square_size": 30.0, "unit": "mm"},
    "images": {"size_mismatch": "error"},
    "detector": {"method": "subpixel-edge", "coarse": "classic", "half_window": None, "flags": 9},
    "calibration": {"backend": "opencv", "model": "pinhole", "coefficients": 5, "fix": ["k3"], "min_views": 3,
                    "focal_estimate": None, "board_warp": True, "regularization": True,
                    "outliers": {"enabled": True, "corner_threshold": 4.0, "view_threshold": 3.0,
                                 "min_corner_fraction": 0.5, "max_iterations": 10}},
    "output": {"formats": ["opencv-yaml", "corners-vnl", "json", "report"], "camera_name": "camera"},
    "source": "board.yaml",
}


def test_from_dict_reads_the_run_json_of_calib_0_1():
    c = Config.from_dict(CONFIG_0_1)
    assert c == cfg(detector={"flags": ["adaptive_thresh", "fast_check"]}, calibration={"fix": ["k3"]})
    assert c.detector.flags == ("adaptive_thresh", "fast_check")  # 9 = 1 | 8
    mrcal = dict(CONFIG_0_1, board={"pattern": [11, 8], "square_size": 0.025, "unit": "m"},
                 detector=dict(CONFIG_0_1["detector"], flags=None),
                 calibration=dict(CONFIG_0_1["calibration"], backend="mrcal", coefficients=8, fix=[]),
                 output={"formats": ["cameramodel", "json"], "camera_name": "camera"}, source=None)
    c = Config.from_dict(mrcal)
    assert (c.board.pattern, c.board.square_size, c.board.unit) == ((11, 8), 0.025, "m")
    assert c.calibration.lensmodel == "LENSMODEL_OPENCV8" and c.detector.flags is None


def test_from_dict_validates_and_names_the_key():
    bad = dict(CONFIG_0_1, calibration=dict(CONFIG_0_1["calibration"], backend="ceres"))
    with pytest.raises(ConfigError, match=r"^run\.json: calibration\.backend: expected one of opencv, mrcal; "
                                          r"got 'ceres'$"):
        Config.from_dict(bad, source="run.json")
    with pytest.raises(ConfigError, match=r"^run\.json: detector\.flags: expected a list of board-finder flag "
                                          r"names .*got 4096$"):
        Config.from_dict(dict(CONFIG_0_1, detector={"flags": 4096}), source="run.json")
    with pytest.raises(ConfigError, match=r"^run\.json: calibration\.colour: unknown key"):
        Config.from_dict({"board": BOARD, "calibration": {"colour": "red"}}, source="run.json")


# --------------------------------------------------------------------------- defaults only in the dataclasses


@pytest.mark.parametrize(
    "calibration",
    [{}, {"backend": "mrcal"}, {"model": "fisheye"}, {"backend": "mrcal", "model": SPLINED},
     {"backend": "mrcal", "model": "LENSMODEL_OPENCV4"}, {"coefficients": 12}, {"backend": "mrcal", "coefficients": 5}],
    ids=repr,
)
def test_dataclass_defaults_are_what_parse_config_gives(calibration):
    parsed = cfg(calibration=calibration)
    assert CalibrationConfig(**calibration) == parsed.calibration
    built = Config(board=BoardConfig((9, 6), 30.0), calibration=CalibrationConfig(**calibration))
    assert built == parsed
    assert built.output.formats == auto_formats(parsed.calibration)


@pytest.mark.parametrize(
    "backend, model, n",
    [("opencv", "pinhole", 5), ("mrcal", "pinhole", 8), ("opencv", "fisheye", 4), ("mrcal", SPLINED, 0),
     ("mrcal", "LENSMODEL_OPENCV12", 12)],
)
def test_default_coefficients(backend, model, n):
    assert default_coefficients(backend, model) == n
    assert cfg(calibration={"backend": backend, "model": model}).calibration.coefficients == n


def test_dataclass_rejects_a_coefficient_count_its_model_name_contradicts():
    with pytest.raises(ValueError, match=r"model LENSMODEL_OPENCV8 has 8 coefficients; got coefficients=5"):
        CalibrationConfig(backend="mrcal", model="LENSMODEL_OPENCV8", coefficients=5)


def test_output_formats_auto_is_resolved_by_the_config():
    assert OutputConfig().formats is None  # auto: depends on the calibration
    assert cfg(output={"formats": "auto"}) == cfg()


# --------------------------------------------------------------------------- the format table


@pytest.mark.parametrize(
    "calibration, expected",
    [({}, ("opencv-yaml", "corners-vnl", "json", "report")),
     ({"model": "fisheye"}, ("opencv-yaml", "corners-vnl", "json", "report")),
     ({"backend": "mrcal"}, ("opencv-yaml", "cameramodel", "corners-vnl", "json", "report")),
     ({"backend": "mrcal", "model": SPLINED}, ("cameramodel", "corners-vnl", "json", "report"))],
    ids=repr,
)
def test_auto_formats(calibration, expected):
    assert cfg(calibration=calibration).output.formats == expected


MODELS = {"pinhole4": {"coefficients": 4}, "pinhole5": {}, "pinhole8": {"coefficients": 8},
          "pinhole12": {"coefficients": 12}, "pinhole14": {"coefficients": 14}, "fisheye": {"model": "fisheye"},
          "splined": {"backend": "mrcal", "model": SPLINED}}


@pytest.mark.parametrize("kind", MODELS)
@pytest.mark.parametrize("fmt", FORMAT_SUPPORT)
def test_explicit_formats_follow_the_table(fmt, kind):
    sections = {"calibration": MODELS[kind], "output": {"formats": [fmt]}}
    assert cfg(calibration=MODELS[kind]).calibration.model_kind == kind
    reason = FORMAT_SUPPORT[fmt].cannot_hold.get(kind)
    if reason is None:
        assert cfg(**sections).output.formats == (fmt,)
    else:
        with pytest.raises(ConfigError, match=rf"^output\.formats: {re.escape(reason)}$"):
            cfg(**sections)


def test_every_model_kind_in_the_table_exists():
    kinds = {kind for rule in FORMAT_SUPPORT.values() for kind in rule.cannot_hold}
    assert kinds <= set(MODELS)


# --------------------------------------------------------------------------- flags, and no OpenCV


def test_board_finder_flag_values_are_opencvs():
    import cv2

    from calib.detect import cb_flags
    from calib.methods import CB_FLAGS

    for name, value in CB_FLAGS.items():
        assert value == getattr(cv2, f"CALIB_CB_{name.upper()}"), name
    assert cb_flags(("adaptive_thresh", "normalize_image")) == cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    assert cb_flags(()) == 0 and cb_flags(None) is None
    with pytest.raises(ValueError, match=r"unknown board-finder flag 'adaptive'; expected some of adaptive_thresh"):
        cb_flags(["adaptive"])
    with pytest.raises(ValueError, match=r"flags must be a list of board-finder flag names; got 'fast_check'"):
        cb_flags("fast_check")


def test_config_and_cli_do_not_import_opencv():
    code = ("import sys, calib.config, calib.cli; "
            "print(sorted(m for m in ('cv2', 'numpy', 'calib.detect', 'mrcal') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
