"""OpenCV's common settings as ``calib run`` options, each overriding its config key."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from calib.cli import main
from calib.cli.options import build_config, model_overrides


def _config(**options):
    return build_config(None, pattern=(9, 6), square_size="25 mm", more=model_overrides(**options))


def test_each_option_sets_its_key():
    c = _config(model="fisheye")
    assert c.calibration.model == "fisheye" and c.calibration.coefficients == 4
    c = _config(coefficients=8, fix_aspect_ratio=True, zero_tangent=True, fix_principal_point=True,
                camera_name="left", skip_odd_sizes=True)
    assert c.calibration.coefficients == 8
    assert set(c.calibration.fix) == {"aspect_ratio", "zero_tangent", "principal_point"}
    assert c.output.camera_name == "left" and c.images.size_mismatch == "skip"
    d = _config()
    assert d.calibration.fix == () and d.images.size_mismatch == "error"


def test_fix_options_add_to_the_files_fix_list(tmp_path):
    cfg = tmp_path / "b.yaml"
    cfg.write_text("board:\n  pattern: [9, 6]\n  square_size: 25 mm\ncalibration:\n  fix: [k3]\n")
    c = build_config(cfg, more=model_overrides(zero_tangent=True))
    assert c.calibration.fix == ("k3", "zero_tangent")


def test_a_bad_value_names_the_option():
    from calib.errors import ConfigError

    with pytest.raises(ConfigError, match=r"^--coefficients: calibration.coefficients: expected one of 4, 5, 8, 12, 14 for the opencv pinhole model; got 6$"):
        _config(coefficients=6)


def test_run_help_lists_them():
    r = CliRunner().invoke(main, ["run", "--help"])
    for option in ("--model", "--coefficients", "--fix-aspect-ratio", "--zero-tangent", "--fix-principal-point",
                   "--camera-name", "--skip-odd-sizes", "--baselines"):
        assert option in r.output, option
