"""Mixed board types in one run: images of the other board type are named, skipped, or stop the run in one line."""

from __future__ import annotations

import json
import re
import shutil

import cv2
import numpy as np
from click.testing import CliRunner

from calib.cli import main

CHARUCO_YAML = """\
board:
  type: charuco
  squares: [8, 6]
  square_size: 25 mm
  marker_size: 18.75 mm
  dictionary: DICT_5X5_100
"""


def _invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args] + ["--no-report"], prog_name="calib",
                              catch_exceptions=False)


def _charuco_photos(folder, n):
    """`n` rendered 640x480 photos of the ChArUco board of :data:`CHARUCO_YAML`, as charuco0.png, ..."""
    from calib.observations import Board
    from calib.synth import Board as Chess
    from calib.synth import Camera, pose_looking_at
    from calib.synth.charuco import render_charuco

    board = Board.charuco((8, 6), 25.0, 18.75, "DICT_5X5_100")
    camera = Camera.from_fov((640, 480), 60.0)
    names = []
    for i in range(n):
        rvec, tvec = pose_looking_at(Chess(board.pattern, 25.0, margin=0.0), camera, distance=400.0,
                                     tilt_deg=10.0 + 10 * i, tilt_axis_deg=30.0 * i)
        image = render_charuco(camera, rvec, tvec, board, rng=i)[0].image
        names.append(f"charuco{i}.png")
        assert cv2.imwrite(str(folder / names[-1]), image)
    return names


def test_chessboard_run_on_a_mixed_folder_names_the_charuco_images_and_goes_on(rendered_photos, board_yaml, tmp_path):
    photos = tmp_path / "photos"
    shutil.copytree(rendered_photos(8), photos)
    charuco = _charuco_photos(photos, 2)
    r = _invoke("run", "--images", photos, "--config", board_yaml(tmp_path), "--out", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 0, r.output
    warning = [line for line in r.stderr.splitlines() if "board.type" in line]
    assert warning == [f"warning: board.type: 2 image(s) show a board of the other type and are skipped: "
                       f"{charuco[0]}, {charuco[1]} (one board type a run)"]
    counts = re.search(r"^images: 10, used (\d+), rejected (\d+), no board 2, unreadable 0$", r.stdout, re.M)
    assert counts and int(counts[1]) + int(counts[2]) == 8 and int(counts[1]) >= 6, r.stdout
    run = json.loads((tmp_path / "out/run.json").read_text())
    reasons = {im["file"]: im.get("reason", "") for im in run["images"]}
    for name in charuco:
        assert reasons[name].startswith("the other board type: ") and "ArUco markers of DICT_5X5_1000" in reasons[name]
        assert reasons[name].endswith("(a ChArUco board?), but board.type is chessboard")
    assert not any(reasons[p.name].startswith("the other board type") for p in rendered_photos(8).iterdir())


def test_charuco_run_on_chessboard_photos_stops_in_one_line_naming_them(rendered_photos, tmp_path):
    cfg = tmp_path / "charuco.yaml"
    cfg.write_text(CHARUCO_YAML)
    photos = tmp_path / "photos"
    shutil.copytree(rendered_photos(3), photos)
    r = _invoke("run", "--images", photos, "--config", cfg, "--out", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 1 and "Traceback" not in r.output
    error = r.stderr.strip().splitlines()[-1]
    names = ", ".join(sorted(p.name for p in photos.iterdir()))
    assert error == (f"Error: {cfg}: board.type: no image in {photos} shows the board of board.type charuco "
                     f"(3 images: 3 no board): 3 image(s) show a chessboard of [9, 6] inner corners and no marker "
                     f"of DICT_5X5_100, but board.type is charuco ({names}): one board type a run")
    assert not (tmp_path / "out").exists()


def test_chessboard_run_on_charuco_photos_only_stops_naming_the_markers(board_yaml, tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    names = _charuco_photos(photos, 3)
    r = _invoke("run", "--images", photos, "--config", board_yaml(tmp_path), "--out", tmp_path / "out", "--jobs", 1)
    assert r.exit_code == 1 and "Traceback" not in r.output
    error = r.stderr.strip().splitlines()[-1]
    assert error.startswith(f"Error: {tmp_path / 'board.yaml'}: board.type: no image in {photos} shows the board of "
                            "board.type chessboard (3 images: 3 no board): 3 image(s) show ")
    assert error.endswith(f"({', '.join(names)}): one board type a run")
    assert re.search(r"show \d+ ArUco markers of DICT_5X5_1000 \(a ChArUco board\?\)", error)
