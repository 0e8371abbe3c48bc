"""The report's undistorted preview: a few views before and after removing the fitted distortion.

Each chosen view is shown twice as a small thumbnail: as taken, and
resampled (``cv2.remap``) to an ideal pinhole camera through the fitted lens
(any model: OpenCV's pinhole and fisheye, mrcal's, splined).  On both, the
board's rows and columns are drawn as straight lines from their first to
their last corner, with the corners as dots: where the lens bends lines the
dots leave the line on the photo and sit on it once undistorted, which is
what a usable calibration must show.  The thumbnails are JPEG, made with
OpenCV alone (no matplotlib), so the preview costs a few image reads.

Coordinates are (x, y) pixels, integer values at pixel centres.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.calibrate.lens import Lens

__all__ = ["choose_views", "pinhole_for", "preview_jpeg", "thumbnail_map", "undistort_thumbnail"]

THUMB_WIDTH = 320
"""Width of each thumbnail, pixels."""

_BEFORE, _AFTER = (40, 40, 230), (40, 170, 40)   # BGR: red on the photo, green once undistorted


def pinhole_for(lens: Lens) -> NDArray[np.float64]:
    """The ideal pinhole camera matrix the preview undistorts to: the lens's own K, or for a splined
    lens one with its focal length at the image centre and the principal point at the centre."""
    if lens.K is not None:
        return np.array(lens.K, dtype=np.float64)
    w, h = lens.image_size
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    rays = lens.unproject(np.array([c - [10.0, 0.0], c + [10.0, 0.0], c - [0.0, 10.0], c + [0.0, 10.0]]))
    fx = 20.0 / (rays[1, 0] - rays[0, 0])
    fy = 20.0 / (rays[3, 1] - rays[2, 1])
    return np.array([[fx, 0.0, c[0]], [0.0, fy, c[1]], [0.0, 0.0, 1.0]])


def undistort_thumbnail(image: NDArray, lens: Lens, K_new: NDArray, width: int = THUMB_WIDTH, *,
                        table: tuple[float, NDArray[np.float32]] | None = None
                        ) -> tuple[NDArray[np.uint8], NDArray[np.uint8], float]:
    """The photo and its undistorted version, both `width` pixels wide.

    The map is computed at thumbnail resolution only (each thumbnail pixel's
    ray through `K_new`, projected by the lens), and samples the photo
    downscaled to the same width, so the cost does not grow with the photo.
    `table` is :func:`thumbnail_map` for this lens, photo size and width, when
    the caller has it already (views of one camera share it).

    Returns
    -------
    before, after : (h, width, 3) uint8 ndarray
        BGR.
    scale : float
        Thumbnail pixels per photo pixel.
    """
    from calib._image import as_gray_uint8

    img = image if image.dtype == np.uint8 else cv2.normalize(as_gray_uint8(image), None, 0, 255, cv2.NORM_MINMAX)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    h, w = img.shape[:2]
    s, map_xy = thumbnail_map(lens, K_new, (w, h), width) if table is None else table
    th, tw = map_xy.shape[:2]
    small = cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
    after = cv2.remap(small, map_xy[..., 0], map_xy[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                      borderValue=(0, 0, 0))
    return np.asarray(small, dtype=np.uint8), np.asarray(after, dtype=np.uint8), s


def thumbnail_map(lens: Lens, K_new: NDArray, photo_size: tuple[int, int], width: int = THUMB_WIDTH
                  ) -> tuple[float, NDArray[np.float32]]:
    """Scale and remap table of a thumbnail `width` pixels wide of a photo of `photo_size` (width, height).

    Returns
    -------
    scale : float
        Thumbnail pixels per photo pixel.
    map_xy : (th, tw, 2) float32 ndarray
        For each thumbnail pixel of the undistorted view, where to sample the
        photo downscaled to the same width (its pixels): the pixel's ray
        through `K_new`, projected by the lens.
    """
    w, h = photo_size
    s = width / float(w)
    tw, th = width, max(1, round(h * s))
    # thumbnail pixel centre (i, j) <-> photo pixel ((i + 0.5) / s - 0.5, ...)
    u, v = np.meshgrid((np.arange(tw) + 0.5) / s - 0.5, (np.arange(th) + 0.5) / s - 0.5)
    rays = np.stack([(u - K_new[0, 2]) / K_new[0, 0], (v - K_new[1, 2]) / K_new[1, 1], np.ones_like(u)], axis=-1)
    q = lens.project(rays)                                    # photo pixels
    return s, ((q + 0.5) * s - 0.5).astype(np.float32)        # thumbnail pixels of the downscaled photo


def _grid_lines(img: NDArray[np.uint8], q: NDArray, pattern: tuple[int, int], colour) -> None:
    cols, rows = pattern
    grid = q.reshape(rows, cols, 2)
    ok = np.isfinite(grid).all(axis=-1)
    lines = [grid[r] for r in range(rows) if ok[r, 0] and ok[r, -1]]
    lines += [grid[:, c] for c in range(cols) if ok[0, c] and ok[-1, c]]
    for line in lines:
        a, b = line[0], line[-1]
        cv2.line(img, (round(a[0] * 16), round(a[1] * 16)), (round(b[0] * 16), round(b[1] * 16)), colour, 1,
                 cv2.LINE_AA, shift=4)
    for p in grid[ok]:
        cv2.circle(img, (round(p[0] * 16), round(p[1] * 16)), 20, (0, 215, 255), -1, cv2.LINE_AA, shift=4)


def _to_thumb(q: NDArray, s: float) -> NDArray:
    return (q + 0.5) * s - 0.5


def preview_jpeg(views: list[tuple[str, NDArray, NDArray]], lens: Lens, pattern: tuple[int, int], *,
                 width: int = THUMB_WIDTH, quality: int = 80) -> bytes:
    """One JPEG: a row per view, the photo (left) and its undistorted version (right), the board's lines drawn.

    Parameters
    ----------
    views : list of (name, image, corners)
        The photo (as read) and its (N, 2) corners in pixels, OpenCV's grid order.
    lens : Lens
        The fitted calibration.
    pattern : (int, int)
        Inner corners per row, per column.
    """
    K_new = pinhole_for(lens)
    rows = []
    tables: dict[tuple[int, int], tuple[float, NDArray[np.float32]]] = {}  # one per photo size
    for name, image, corners in views:
        size = (int(image.shape[1]), int(image.shape[0]))
        if size not in tables:
            tables[size] = thumbnail_map(lens, K_new, size, width)
        before, after, s = undistort_thumbnail(image, lens, K_new, width, table=tables[size])
        corners = np.asarray(corners, dtype=np.float64)
        _grid_lines(before, _to_thumb(corners, s), pattern, _BEFORE)
        rays = lens.unproject(corners)
        ideal = np.stack([K_new[0, 0] * rays[:, 0] + K_new[0, 2], K_new[1, 1] * rays[:, 1] + K_new[1, 2]], axis=1)
        _grid_lines(after, _to_thumb(ideal, s), pattern, _AFTER)
        for img, label in ((before, f"{name}: as taken"), (after, "undistorted")):
            (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.42, 1)
            cv2.rectangle(img, (0, 0), (tw + 10, th + base + 8), (0, 0, 0), -1)
            cv2.putText(img, label, (5, th + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
        gap = np.full((before.shape[0], 6, 3), 255, dtype=np.uint8)
        rows.append(np.hstack([before, gap, after]))
    sheet = rows[0] if len(rows) == 1 else np.vstack(
        [r for row in rows for r in (row, np.full((6, row.shape[1], 3), 255, dtype=np.uint8))][:-1])
    ok, buf = cv2.imencode(".jpg", sheet, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("cannot encode the preview as JPEG")
    return buf.tobytes()


def choose_views(corners: NDArray, used: NDArray, image_size: tuple[int, int], n: int = 3) -> list[int]:
    """Up to `n` used views that show the distortion best: those whose corners reach farthest from the centre.

    Parameters
    ----------
    corners : (V, N, 2) ndarray
        Every view's corners, pixels (NaN where missing).
    used : (V,) bool ndarray
    image_size : (int, int)

    Returns
    -------
    list of int
        View indices, in the run's order.
    """
    w, h = image_size
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    with np.errstate(invalid="ignore"):
        r = np.linalg.norm(np.asarray(corners, dtype=np.float64) - centre, axis=-1)
    reach = np.where(np.isfinite(r), r, -np.inf).max(axis=1) if len(r) else np.zeros(0)
    reach = np.where(np.asarray(used, dtype=bool), reach, -np.inf)
    order = [int(i) for i in np.argsort(-reach, kind="stable") if np.isfinite(reach[i])][:n]
    return sorted(order)


def read_views(folder: Path, names: list[str]) -> list[NDArray | None]:
    """The photos `names` in `folder`; None for one that cannot be read."""
    from calib.errors import InputError
    from calib.io.images import read_image

    out: list[NDArray | None] = []
    for name in names:
        try:
            out.append(read_image(folder / name))
        except InputError:
            out.append(None)
    return out
