"""A video file as a calibration's input: frames sampled, near-duplicate views skipped.

What OpenCV's calibration sample and ROS's live calibrator do with a camera
stream, for a recorded file: every `step`-th frame is searched for the board
(OpenCV's board finder, the coarse corners only), and a frame is kept only if
its board moved: a frame whose corners all lie within `min_move_px` of those
of a frame already kept (the same board pose, a held camera) adds nothing to
the calibration and is skipped.  The kept frames are written as PNG files
(lossless) named by their frame index, and the run calibrates from them as
from a folder of photos; :meth:`VideoFrames.to_dict` is run.json's ``video``
block (each kept frame's file, index and time).
"""

from __future__ import annotations

import collections
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError

__all__ = ["FRAMES_DIR", "VIDEO_SUFFIXES", "VideoFrames", "extract_video_frames", "is_video", "near_duplicate",
           "sample_video"]

log = logging.getLogger("calib")

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv")
"""File name endings (case-insensitive) read as a video."""

MIN_MOVE_PX = 5.0
"""Default: a frame whose board corners all moved less than this (pixels) from a kept frame is a near duplicate."""

SAMPLES = 200
"""Default number of frames searched for the board, spread evenly over the video."""


def is_video(path: str | Path) -> bool:
    """Whether `path` names a video file (by its ending; it need not exist)."""
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


def near_duplicate(corners: NDArray, kept: list[NDArray], min_move_px: float) -> bool:
    """Whether every corner of `corners` is within `min_move_px` of the same corner of one of `kept`.

    The grid order of OpenCV's finder may run either way along a symmetric
    board, so the reversed order is compared too.

    Parameters
    ----------
    corners : (N, 2) ndarray
        (x, y) pixels.
    kept : list of (N, 2) ndarray
    min_move_px : float

    Examples
    --------
    >>> a = np.array([[10.0, 10.0], [20.0, 10.0], [30.0, 10.0]])
    >>> near_duplicate(a + 2.0, [a], 5.0), near_duplicate(a[::-1] + 1.0, [a], 5.0), near_duplicate(a + 6.0, [a], 5.0)
    (True, True, False)
    """
    if not kept:
        return False
    stack = np.stack(kept)                                    # (K, N, 2)
    move = np.linalg.norm(stack - corners[None], axis=-1).max(axis=1)
    move_rev = np.linalg.norm(stack - corners[::-1][None], axis=-1).max(axis=1)
    return bool(np.minimum(move, move_rev).min() < min_move_px)


@dataclass
class VideoFrames:
    """The frames taken from a video.

    Attributes
    ----------
    source : Path
        The video file.
    fps : float
        Frames per second as the file states it (0 if it does not).
    n_frames : int
        Frames in the file (as counted while reading).
    step : int
        Every `step`-th frame was searched for the board.
    min_move_px : float
        The near-duplicate threshold.
    folder : Path
        Where the kept frames were written.
    frames : list of dict
        Per kept frame: ``file``, ``index`` (0-based frame number) and ``time_s``.
    skipped : dict
        Sampled frames not kept, by reason (``no board``, ``near duplicate``).
    """

    source: Path
    fps: float
    n_frames: int
    step: int
    min_move_px: float
    folder: Path
    frames: list[dict[str, Any]] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """run.json's ``video`` block."""
        return {"file": str(self.source.resolve()), "fps": self.fps, "n_frames": self.n_frames,
                "step": self.step, "n_sampled": len(self.frames) + sum(self.skipped.values()),
                "min_move_px": self.min_move_px, "frames": self.frames, "skipped": dict(self.skipped)}


def sample_video(path: str | Path, folder: str | Path, pattern_size: tuple[int, int], *, step: int | None = None,
                 samples: int = SAMPLES, min_move_px: float = MIN_MOVE_PX, flags: int | None = None) -> VideoFrames:
    """Take the frames of a video that show the board in a new pose, and write them as PNG files.

    Parameters
    ----------
    path : str or Path
        The video (anything OpenCV's ``VideoCapture`` reads: MJPG .avi, mp4, ...).
    folder : str or Path
        An existing, empty folder for the frames (``frame000120.png`` for
        frame 120).
    pattern_size : (int, int)
        The chessboard's inner corners per row and per column.
    step : int, optional
        Search every `step`-th frame; default such that about `samples`
        frames are searched.
    samples : int
        The number of frames to search when `step` is not given.
    min_move_px : float
        A frame whose board corners all lie within this many pixels of those
        of a kept frame is skipped (:func:`near_duplicate`).
    flags : int, optional
        ``cv2.CALIB_CB_*`` flags of the board finder.

    Returns
    -------
    VideoFrames

    Raises
    ------
    InputError
        ``path: no such file``, ``path: cannot read the video``, or
        ``path: no frame shows the board``.
    """
    from calib.detect import find_coarse_corners

    path, folder = Path(path), Path(folder)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise InputError(f"{path}: cannot read the video (OpenCV's VideoCapture cannot open it)")
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        stated = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        if step is None:
            step = max(1, stated // max(1, samples)) if stated > 0 else 1
        if step < 1:
            raise ValueError(f"step must be >= 1; got {step}")
        kept: list[NDArray] = []
        result = VideoFrames(path, fps, 0, step, float(min_move_px), folder)
        skipped: collections.Counter[str] = collections.Counter()
        index = -1
        while True:
            if not cap.grab():
                break
            index += 1
            if index % step:
                continue
            ok, frame = cap.retrieve()
            if not ok or frame is None:
                skipped["unreadable"] += 1
                continue
            corners = find_coarse_corners(frame, pattern_size, flags=flags)
            if corners is None:
                skipped["no board"] += 1
                continue
            if near_duplicate(corners, kept, min_move_px):
                skipped["near duplicate"] += 1
                continue
            name = f"frame{index:06d}.png"
            if not cv2.imwrite(str(folder / name), frame):
                raise InputError(f"{folder / name}: cannot write the frame")
            kept.append(corners)
            result.frames.append({"file": name, "index": index, "time_s": index / fps if fps > 0 else None})
        result.n_frames = index + 1
    finally:
        cap.release()
    result.skipped = dict(skipped)
    if result.n_frames == 0:
        raise InputError(f"{path}: cannot read the video (no frame could be decoded)")
    if not result.frames:
        raise InputError(f"{path}: no frame shows a board of {pattern_size[0]}x{pattern_size[1]} inner corners "
                         f"({result.n_frames} frames, every {step}-th searched)")
    log.info("%s: %d of %d searched frames kept (%s)", path, len(result.frames),
             len(result.frames) + sum(skipped.values()),
             ", ".join(f"{n} {k}" for k, n in skipped.items()) or "none skipped")
    return result


FRAMES_DIR = "frames"
"""The folder of an output folder that holds the frames taken from a video."""


def extract_video_frames(path: str | Path, out_dir: str | Path, pattern_size: tuple[int, int], **options
                         ) -> VideoFrames:
    """:func:`sample_video` into ``out_dir/frames``, replacing an earlier run's frames only once all are written.

    The frames are the run's images: the report's baselines read them again,
    and they stay for ``calib report`` and for the user to look at.

    Raises
    ------
    InputError
        As :func:`sample_video`, or when `out_dir` cannot be written.
    """
    import shutil
    import tempfile

    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=".calib-frames-", dir=out_dir))
    except OSError as exc:
        raise InputError(f"{out_dir}: cannot write the outputs ({exc.strerror or exc})") from None
    target = out_dir / FRAMES_DIR
    try:
        frames = sample_video(path, work, pattern_size, **options)
        if target.exists():
            shutil.rmtree(target)
        work.rename(target)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    frames.folder = target
    return frames
