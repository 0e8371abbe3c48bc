"""benchmarks/speed.py: the median over processes of --processes, and a child's measurement records."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
import speed  # noqa: E402


def _run(ratio, t_calib, found=True):
    return {"t_calib": t_calib, "t_cv": t_calib / ratio, "ratio": ratio, "refine_us": 10 * ratio, "n": 54,
            "found_calib": found, "found_cv": True}


def test_median_of_processes_takes_each_numbers_median_and_the_ratios_own():
    runs = [_run(4.0, 8e-3), _run(3.5, 7e-3), _run(5.0, 6.5e-3)]
    m = speed.median_of_processes(runs)
    assert m["ratio"] == 4.0  # the median of the ratios, not of t_calib over the median t_cv
    assert m["t_calib"] == 7e-3 and m["refine_us"] == 40.0 and m["n"] == 54.0
    assert m["t_calib"] / m["t_cv"] != m["ratio"]
    assert m["found_calib"] is True and m["found_cv"] is True
    # a board missed in one process is missed
    assert speed.median_of_processes([_run(4.0, 8e-3), _run(4.0, 8e-3, found=False)])["found_calib"] is False
    assert speed.median_of_processes(runs[:2])["ratio"] == 3.75  # an even count: the mean of the middle two


def test_per_process_line_lists_every_process_in_order():
    assert speed._per_process("0.7MP", [_run(4.0, 8e-3), _run(3.5, 7e-3)]) == "0.7MP: 4.00, 3.50 (40, 35)"


def test_child_prints_one_json_record_per_size(monkeypatch, capsys):
    record = {"t_calib": 1.0, "ratio": 2.0, "found_calib": True}
    monkeypatch.setattr(speed, "measure_size", lambda label, *a: dict(record, size=label))
    assert speed.main(["--child", "--sizes", "0.7MP", "5MP", "--repeats", "1"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["label"] for line in lines] == ["0.7MP", "5MP"]
    assert lines[0] == {"label": "0.7MP", **record, "size": "0.7MP"}


def test_processes_must_be_positive():
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "speed.py"), "--processes", "0"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "--processes must be >= 1; got 0" in out.stderr
