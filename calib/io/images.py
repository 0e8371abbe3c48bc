"""Finding and reading the photos of a calibration run.

Images are read as stored (``cv2.IMREAD_UNCHANGED``): 8- or 16-bit, grey,
BGR or BGRA, without applying EXIF rotation (the pixels must be the
sensor's).  A file that is not a readable image raises :class:`InputError`
naming it; the pipeline records that per image and goes on.
"""

from __future__ import annotations

import contextlib
import re
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError

__all__ = ["IMAGE_SUFFIXES", "image_name", "image_size_of", "list_images", "read_image", "split_glob"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".pnm")
"""File name endings (case-insensitive) taken as images."""


def _natural_key(path: Path):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.as_posix())]


_GLOB_CHARS = re.compile(r"[*?\[]")


def split_glob(text: str) -> tuple[Path, str | None]:
    """A path that may hold a glob, as (folder, pattern relative to it or None).

    The folder is the part before the first component with ``*``, ``?`` or
    ``[``; a path without one (or one that exists as given) has no pattern.

    Examples
    --------
    >>> split_glob("photos/run2_*.png")
    (PosixPath('photos'), 'run2_*.png')
    >>> split_glob("photos/**/*.jpg")
    (PosixPath('photos'), '**/*.jpg')
    >>> split_glob("photos/")
    (PosixPath('photos'), None)
    """
    path = Path(text)
    if not _GLOB_CHARS.search(text) or path.exists():
        return path, None
    parts = path.parts
    first = next(i for i, part in enumerate(parts) if _GLOB_CHARS.search(part))
    folder = Path(*parts[:first]) if first else Path(".")
    return folder, "/".join(parts[first:])


def _hidden(rel: Path) -> bool:
    return any(part.startswith(".") for part in rel.parts)


def list_images(folder: str | Path, *, recursive: bool = False, pattern: str | None = None) -> list[Path]:
    """The image files of `folder`, in natural order of their path (img2 before img10).

    Parameters
    ----------
    folder : str or Path
    recursive : bool
        Also the images in subfolders (not in hidden ones).
    pattern : str, optional
        Only the files matching this glob relative to `folder` (``*.png``,
        ``**/*.jpg``); they must still end in an image suffix.

    Raises
    ------
    InputError
        ``folder: no such folder``, ``folder: not a folder`` or
        ``folder: no images (...)``.
    """
    folder = Path(folder)
    if not folder.exists():
        raise InputError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    try:
        if pattern is not None:
            found = folder.glob(pattern) if not recursive or pattern.startswith("**") else folder.rglob(pattern)
        else:
            found = folder.rglob("*") if recursive else folder.iterdir()
        paths = [p for p in found if p.suffix.lower() in IMAGE_SUFFIXES and not _hidden(p.relative_to(folder))
                 and p.is_file()]
    except OSError as exc:
        raise InputError(f"{folder}: cannot list the folder ({exc.strerror or exc})") from None
    if not paths:
        names = ", ".join(s.lstrip(".") for s in IMAGE_SUFFIXES)
        where = "matching " + pattern if pattern is not None else "in this folder" + (" or below" if recursive else "")
        raise InputError(f"{folder}: no images ({names}) {where}")
    return sorted(paths, key=lambda p: _natural_key(p.relative_to(folder)))


def image_name(path: str | Path, folder: str | Path) -> str:
    """An image's name in a run: its path relative to the run's folder, with ``/``."""
    try:
        return Path(path).relative_to(folder).as_posix()
    except ValueError:
        return Path(path).name


@contextlib.contextmanager
def _opencv_quiet():
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(level)


def read_image(path: str | Path) -> NDArray:
    """Read one image as stored.

    Parameters
    ----------
    path : str or Path
        A jpg, png, tif, bmp or pgm/ppm file.

    Returns
    -------
    (H, W) or (H, W, 3|4) ndarray, uint8, uint16 or float32
        Grey, BGR or BGRA; other integer depths are converted to float32.

    Raises
    ------
    InputError
        ``path: cannot read (...)``, ``path: empty file``,
        ``path: truncated JPEG`` or ``path: not an image or truncated``.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not data:
        raise InputError(f"{path}: empty file")
    if data[:3] == b"\xff\xd8\xff" and data.rfind(b"\xff\xd9") < len(data) // 2:
        # older OpenCV builds return a partly grey image for a truncated JPEG
        raise InputError(f"{path}: truncated JPEG (no end-of-image marker)")
    with _opencv_quiet():
        image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise InputError(f"{path}: not an image or truncated")
    if image.dtype not in (np.uint8, np.uint16, np.float32, np.float64):
        image = image.astype(np.float32)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (3, 4)):
        raise InputError(f"{path}: unsupported image layout {image.shape}")
    return image


def image_size_of(image: NDArray) -> tuple[int, int]:
    """(width, height) of an image array."""
    return int(image.shape[1]), int(image.shape[0])
