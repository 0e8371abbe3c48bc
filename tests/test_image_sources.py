"""Where the images come from: a folder, its subfolders (--recursive), a glob, a video file."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from calib.cli import main
from calib.errors import InputError
from calib.io.images import list_images, split_glob


def _invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], prog_name="calib", catch_exceptions=False)


def _touch(root: Path, *names: str) -> None:
    for name in names:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_bytes(b"x")


# ----------------------------------------------------------------------------- listing


def test_split_glob_takes_the_folder_before_the_first_wildcard(tmp_path):
    assert split_glob("photos/run2_*.png") == (Path("photos"), "run2_*.png")
    assert split_glob("photos/**/*.jpg") == (Path("photos"), "**/*.jpg")
    assert split_glob("*.png") == (Path("."), "*.png")
    assert split_glob("a/b[12]/c.png") == (Path("a"), "b[12]/c.png")
    assert split_glob("photos/") == (Path("photos"), None)
    odd = tmp_path / "odd[1]"  # a folder whose name looks like a glob is taken as given
    odd.mkdir()
    assert split_glob(str(odd)) == (odd, None)


def test_recursive_listing_in_natural_order_without_hidden_folders(tmp_path):
    _touch(tmp_path, "img10.png", "img2.png", "b/img1.png", "a/img10.png", "a/img9.JPG", ".cache/img0.png",
           "a/.hidden.png", "a/notes.txt")
    top = [p.relative_to(tmp_path).as_posix() for p in list_images(tmp_path)]
    assert top == ["img2.png", "img10.png"]
    deep = [p.relative_to(tmp_path).as_posix() for p in list_images(tmp_path, recursive=True)]
    assert deep == ["a/img9.JPG", "a/img10.png", "b/img1.png", "img2.png", "img10.png"]


def test_glob_listing(tmp_path):
    _touch(tmp_path, "run1_a.png", "run2_a.png", "run2_b.jpg", "run2_c.txt", "sub/run2_d.png")
    names = [p.relative_to(tmp_path).as_posix() for p in list_images(tmp_path, pattern="run2_*")]
    assert names == ["run2_a.png", "run2_b.jpg"]
    names = [p.relative_to(tmp_path).as_posix() for p in list_images(tmp_path, pattern="**/run2_*.png")]
    assert names == ["run2_a.png", "sub/run2_d.png"]
    names = [p.relative_to(tmp_path).as_posix() for p in list_images(tmp_path, pattern="run2_*.png", recursive=True)]
    assert names == ["run2_a.png", "sub/run2_d.png"]
    with pytest.raises(InputError, match=r"no images .* matching run3_\*"):
        list_images(tmp_path, pattern="run3_*")


def test_config_rejects_a_glob_that_leaves_the_folder():
    from calib.config import parse_config
    from calib.errors import ConfigError

    board = {"pattern": [9, 6], "square_size": "25 mm"}
    assert parse_config({"board": board, "images": {"glob": "*.png", "recursive": True}}).images.glob == "*.png"
    with pytest.raises(ConfigError, match="images.glob"):
        parse_config({"board": board, "images": {"glob": "../*.png"}})


# ----------------------------------------------------------------------------- through the CLI


@pytest.fixture
def nested(rendered_photos, tmp_path):
    """Six rendered photos in two subfolders, with the same file names in both."""
    src = sorted(rendered_photos(7).iterdir())
    root = tmp_path / "shoot"
    for sub, files in (("a", src[:3]), ("b", src[3:6])):
        (root / sub).mkdir(parents=True)
        for i, p in enumerate(files):
            shutil.copy(p, root / sub / f"img{i:02d}.png")
    return root


def test_recursive_run_names_images_by_their_path_below_the_folder(nested, board_yaml, tmp_path):
    out = tmp_path / "out"
    r = _invoke("run", "--images", nested, "--recursive", "--config", board_yaml(tmp_path), "--out", out,
                "--jobs", 1, "--no-report")
    assert r.exit_code == 0, r.output
    run = json.loads((out / "run.json").read_text())
    assert [im["file"] for im in run["images"]] == [f"{s}/img{i:02d}.png" for s in "ab" for i in range(3)]
    assert all(im["status"] in ("used", "rejected") and im["n_corners"] == 54 for im in run["images"])
    assert run["image_folder"] == str(nested.resolve())
    assert run["config"]["images"]["recursive"] is True
    assert "images: 6, used " in r.output
    # without --recursive the folder holds no image itself
    r = _invoke("run", "--images", nested, "--config", board_yaml(tmp_path), "--out", tmp_path / "o2", "--jobs", 1,
                "--no-report")
    assert r.exit_code == 1 and f"{nested}: no images" in r.stderr


def test_glob_in_images(nested, board_yaml, tmp_path):
    out = tmp_path / "out"
    r = _invoke("detect", "--images", f"{nested}/*/img0[01].png", "--config", board_yaml(tmp_path), "--out", out,
                "--jobs", 1)
    assert r.exit_code == 0, r.output
    run = json.loads((out / "run.json").read_text())
    assert [im["file"] for im in run["images"]] == ["a/img00.png", "a/img01.png", "b/img00.png", "b/img01.png"]
    assert [im["status"] for im in run["images"]] == ["found"] * 4
    assert run["config"]["images"]["glob"] == "*/img0[01].png"
    r = _invoke("detect", "--images", f"{nested}/*/none*.png", "--config", board_yaml(tmp_path), "--out", out)
    assert r.exit_code == 1 and "matching */none*.png" in r.stderr


# ----------------------------------------------------------------------------- a video


def _write_video(path: Path, images: list[Path], repeat: int, fps: float = 10.0) -> None:
    import cv2

    first = cv2.imread(str(images[0]))
    h, w = first.shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened(), "OpenCV cannot write MJPG .avi here"
    for p in images:
        frame = cv2.imread(str(p))
        for _ in range(repeat):
            writer.write(frame)
    writer.release()


def test_video_frames_sampled_with_near_duplicates_skipped(rendered_photos, board_yaml, tmp_path):
    photos = sorted(rendered_photos(7).iterdir())
    video = tmp_path / "run.avi"
    _write_video(video, photos, repeat=4)       # 7 poses, each held for 4 frames: 28 frames at 10 fps
    out = tmp_path / "out"
    r = _invoke("run", "--images", video, "--frame-step", 1, "--config", board_yaml(tmp_path), "--out", out,
                "--jobs", 1, "--no-report")
    assert r.exit_code == 0, r.output
    assert "video: " in r.output and "7 frames taken of 28" in r.output and "21 near duplicate" in r.output
    run = json.loads((out / "run.json").read_text())
    v = run["video"]
    assert v["n_frames"] == 28 and v["step"] == 1 and v["n_sampled"] == 28 and v["fps"] == pytest.approx(10.0)
    assert [f["index"] for f in v["frames"]] == [0, 4, 8, 12, 16, 20, 24]
    assert [f["time_s"] for f in v["frames"]] == pytest.approx([0.0, 0.4, 0.8, 1.2, 1.6, 2.0, 2.4])
    assert v["skipped"] == {"near duplicate": 21}
    assert [im["file"] for im in run["images"]] == [f["file"] for f in v["frames"]]
    assert all(im["status"] in ("used", "rejected") and im["n_corners"] == 54 for im in run["images"])
    assert run["image_folder"] == str((out / "frames").resolve())
    assert sorted(p.name for p in (out / "frames").iterdir()) == [f["file"] for f in v["frames"]]
    # every 8th frame: frames 0, 8, 16, 24 (poses 0, 2, 4, 6), none a duplicate of another
    r = _invoke("run", "--images", video, "--frame-step", 8, "--config", board_yaml(tmp_path), "--out", out,
                "--jobs", 1, "--no-report")
    assert r.exit_code == 0, r.output
    v = json.loads((out / "run.json").read_text())["video"]
    assert [f["index"] for f in v["frames"]] == [0, 8, 16, 24] and v["skipped"] == {}
    assert len(list((out / "frames").iterdir())) == 4       # the earlier run's frames are gone


def test_video_errors_are_one_line(board_yaml, tmp_path):
    r = _invoke("run", "--images", tmp_path / "missing.mp4", "--config", board_yaml(tmp_path), "--out",
                tmp_path / "out", "--no-report")
    assert r.exit_code == 1 and "missing.mp4: no such file" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video")
    r = _invoke("run", "--images", bad, "--config", board_yaml(tmp_path), "--out", tmp_path / "out", "--no-report")
    assert r.exit_code == 1 and "bad.mp4: cannot read the video" in r.stderr
    r = _invoke("run", "--images", tmp_path, "--frame-step", 2, "--config", board_yaml(tmp_path), "--no-report")
    assert r.exit_code == 2 and "--frame-step and --min-move are for a video file" in r.stderr
