"""ChArUco boards for the renderer: the exact chessboard plus OpenCV's markers.

The image of a ChArUco board is, by the linearity of blur and pixel
integration, the image of its chessboard (rendered by :func:`render_board`
with exact corners) plus the image of the markers' difference to white.  The
chessboard layer is exact; the marker layer is OpenCV's own drawing
(``cv2.aruco.CharucoBoard.generateImage``, so the markers, their ids and the
legacy layout are OpenCV's), point-sampled on the board plane at 4 x 4
sub-samples per pixel through the renderer's exact inverse map
(:func:`calib.synth.camera.unproject_to_board`), blurred with the same
Gaussian and averaged over the pixel.  The marker layer is approximate (its
edges snap to the sub-sample grid, up to 1/8 px), but it lies at least
``sqrt(2) * (square_size - marker_size) / 2`` from every chessboard corner,
where the corners' truth does not depend on it: the truth of every corner is
the chessboard's, ``cv2.projectPoints`` of the board points.

Occluders (:class:`Occluder`: opaque polygons of one grey, in front of the
board, in image pixels) are drawn on the same sub-samples: the scene radiance
under a polygon is its grey instead of the board's (OpenCV's drawing of the
board, chessboard and markers), and the difference is blurred and averaged
over the pixel with the marker layer.  The occluder's edges snap to the
sub-sample grid like the markers' (up to 1/8 px); the truth of a corner does
not depend on them unless :func:`occluded_corners` flags it (within
``3 blur sigma + 1 px`` of a polygon).

Board frame: calib's (:class:`calib.observations.Board`): corner id 0 at the
origin, ``u`` along the squares' x, in the board's unit.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.observations import Board as BoardSpec
from calib.synth.board import Board
from calib.synth.camera import Camera, unproject_to_board
from calib.synth.renderer import SyntheticImage, render_board

__all__ = ["CHARUCO_OCCLUDERS", "CHARUCO_SCENARIOS", "Occluder", "make_charuco_scenario", "occluded_corners",
           "occluder_distance", "render_charuco"]

_TEXTURE_PX_PER_SQUARE = 240
"""Pixels per square of OpenCV's drawing of the board (its markers' bits snap to these)."""
_SUB = 4
"""Sub-samples per pixel side of the marker layer."""


@dataclasses.dataclass(frozen=True)
class Occluder:
    """An opaque polygon of one grey in front of the board.

    Parameters
    ----------
    polygon : (K, 2) array_like
        Its vertices, (x, y) image pixels, integer values at pixel centres;
        K >= 3, any simple polygon.
    grey : float
        Its radiance, 8-bit grey levels (before the camera's blur).
    """

    polygon: tuple[tuple[float, float], ...]
    grey: float = 128.0

    def __post_init__(self) -> None:
        poly = np.asarray(self.polygon, dtype=np.float64)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.isfinite(poly).all():
            raise ValueError(f"polygon must be K >= 3 finite (x, y) vertices; got {self.polygon!r}")
        if not (np.isfinite(self.grey) and 0.0 <= self.grey <= 255.0):
            raise ValueError(f"grey must be a level in [0, 255]; got {self.grey!r}")
        object.__setattr__(self, "polygon", tuple((float(x), float(y)) for x, y in poly))

    @property
    def vertices(self) -> NDArray[np.float64]:
        """(K, 2) float64 vertices, (x, y) pixels."""
        return np.asarray(self.polygon, dtype=np.float64)


def _fill(shape: tuple[int, int], occluders, sub: int) -> NDArray[np.bool_]:
    """(H sub, W sub) bool: the sub-samples (centres at ``(i + 0.5) / sub - 0.5`` pixels) inside an occluder."""
    layer = np.zeros((shape[0] * sub, shape[1] * sub), np.uint8)
    for occ in occluders:
        # pixel x -> sub-sample index (x + 0.5) sub - 0.5, in 1/16 of a sub-sample
        q = np.rint(((occ.vertices + 0.5) * sub - 0.5) * 16).astype(np.int32)
        cv2.fillPoly(layer, [q], 1, lineType=cv2.LINE_8, shift=4)
    return layer.astype(bool)


def occluder_distance(shape: tuple[int, int], occluders) -> NDArray[np.float64]:
    """Distance of each pixel centre to the nearest occluder, pixels (0 inside one; inf without occluders).

    Parameters
    ----------
    shape : (H, W)
    occluders : sequence of Occluder

    Returns
    -------
    (H, W) float64 ndarray
    """
    if not len(occluders):
        return np.full(shape, np.inf)
    inside = _fill(shape, occluders, 1)
    return np.asarray(cv2.distanceTransform((~inside).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE),
                      dtype=np.float64)


def occluded_corners(corners, occluders, blur_sigma: float) -> NDArray[np.bool_]:
    """Which corners an occluder covers or comes near: within ``3 blur_sigma + 1`` px of a polygon.

    Farther, the blurred occluder changes the corner's neighbourhood by less
    than 0.2 % of its grey difference to the board, and the corner is a
    plain X-junction.

    Parameters
    ----------
    corners : (N, 2) array_like
        (x, y) pixels.
    occluders : sequence of Occluder
    blur_sigma : float
        The image's Gaussian blur, pixels.

    Returns
    -------
    (N,) bool ndarray
    """
    q = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    reach = 3.0 * float(blur_sigma) + 1.0
    out = np.zeros(len(q), dtype=bool)
    for occ in occluders:
        contour = occ.vertices.astype(np.float32).reshape(-1, 1, 2)
        # pointPolygonTest: > 0 inside, < 0 outside, |value| the distance to the polygon's boundary
        d = np.array([cv2.pointPolygonTest(contour, (float(x), float(y)), True) for x, y in q])
        out |= d > -reach
    return out


def _texture(board: BoardSpec) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """OpenCV's drawing of the board in [0, 1], its (marker - chessboard) difference in [-1, 0] on the board's
    squares, and pixels per board unit."""
    sx, sy = board.squares
    n = _TEXTURE_PX_PER_SQUARE
    # OpenCV's board, as calib.charuco.charuco_board makes it (the renderer sits below that layer)
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, str(board.dictionary)))
    ids = np.arange(board.first_marker_id, board.first_marker_id + board.n_markers, dtype=np.int32)
    cv_board = cv2.aruco.CharucoBoard((sx, sy), float(board.square_size), float(board.marker_size or 0.0),
                                      dictionary, ids)
    cv_board.setLegacyPattern(bool(board.legacy_pattern))
    tex = cv_board.generateImage((sx * n, sy * n), marginSize=0, borderBits=1).astype(np.float64) / 255
    j, i = np.mgrid[0:sy * n, 0:sx * n] // n
    top_left_black = float(tex[n // 2, 2]) < 0.5 if not board.legacy_pattern else float(tex[2, 2]) < 0.5
    chess = ((i + j) % 2 == (1 if top_left_black else 0)).astype(np.float64)
    return tex, tex - chess, n / board.square_size


def render_charuco(
    camera: Camera,
    rvec,
    tvec,
    board: BoardSpec,
    *,
    blur_sigma: float = 1.0,
    noise_sigma: float = 2.0,
    black: float = 30.0,
    white: float = 220.0,
    rng: int | np.random.Generator | None = None,
    name: str = "",
    occluders=(),
) -> tuple[SyntheticImage, NDArray[np.bool_]]:
    """Render a ChArUco board photo with exact truth for every chessboard corner.

    Parameters
    ----------
    camera : Camera
    rvec, tvec : (3,) array_like
        ``rt_cam_board`` in calib's board frame (corner id 0 at the origin), tvec in board units.
    board : calib.observations.Board
        A ChArUco board (``Board.charuco``); the paper around it is white.
    blur_sigma, noise_sigma, black, white, rng, name
        As :func:`calib.synth.render_board` (no illumination gradient).
    occluders : sequence of Occluder
        Opaque polygons in front of the board (:func:`occluded_corners`
        says which corners they reach).

    Returns
    -------
    SyntheticImage
        ``corners`` are the truth of every corner id (some may be outside
        the image), ``image_float`` the noise-free image with markers.
    inside : (N,) bool ndarray
        Which corners lie inside the image, at least 1 px from its border.
    """
    if board.kind != "charuco":
        raise ValueError(f"board must be a ChArUco board; got {board.kind!r}")
    rng = np.random.default_rng(0 if rng is None else rng) if not isinstance(rng, np.random.Generator) else rng
    # The chessboard: top-left square black on both layouts but the legacy one of an even number of rows
    flip = board.legacy_pattern and board.squares[1] % 2 == 0
    chess = Board(board.pattern, board.square_size, margin=0.0)
    lo, hi = (white, black) if flip else (black, white)
    base = render_board(camera, rvec, tvec, chess, blur_sigma=blur_sigma, noise_sigma=0.0, black=lo, white=hi,
                        background=white, rng=0, name=name)
    # The markers: OpenCV's drawing minus the chessboard, on the board plane
    tex, diff, scale = _texture(board)
    w, h = camera.image_size
    off = (np.arange(_SUB) + 0.5) / _SUB - 0.5
    ys = (np.arange(h)[:, None] + off[None, :]).reshape(-1)
    xs = (np.arange(w)[:, None] + off[None, :]).reshape(-1)
    q = np.stack(np.meshgrid(xs, ys), axis=-1)
    p, ok = unproject_to_board(q, camera, rvec, tvec)
    # calib's frame -> OpenCV's drawing: origin one square up-left, then texture pixels (centres at +0.5)
    tu = (p[..., 0] + board.square_size) * scale - 0.5
    tv = (p[..., 1] + board.square_size) * scale - 0.5
    iu = np.rint(np.where(ok, tu, -1)).astype(np.int64)
    iv = np.rint(np.where(ok, tv, -1)).astype(np.int64)
    inside_tex = ok & (iu >= 0) & (iv >= 0) & (iu < diff.shape[1]) & (iv < diff.shape[0])
    layer = np.zeros(q.shape[:2])
    layer[inside_tex] = diff[iv[inside_tex], iu[inside_tex]]
    if len(occluders):  # (occluder - board) radiance, in units of the contrast, where a polygon covers the board
        radiance = np.ones(q.shape[:2])  # the white paper around the board
        radiance[inside_tex] = tex[iv[inside_tex], iu[inside_tex]]
        grey = np.zeros(q.shape[:2])
        covered = np.zeros(q.shape[:2], dtype=bool)
        for occ in occluders:
            mask = _fill((h, w), (occ,), _SUB)
            grey[mask] = (occ.grey - black) / (white - black)
            covered |= mask
        layer[covered] += grey[covered] - radiance[covered]
    if blur_sigma > 0:
        layer = np.asarray(cv2.GaussianBlur(layer, (0, 0), blur_sigma * _SUB), dtype=np.float64)
    layer = layer.reshape(h, _SUB, w, _SUB).mean(axis=(1, 3)) * (white - black)
    scale_out = 257.0 if base.bit_depth == 16 else 1.0
    image_float = base.image_float + layer * scale_out
    noisy = image_float + rng.normal(0.0, noise_sigma * scale_out, image_float.shape)
    image = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    c = base.corners
    inside = (c[:, 0] >= 1) & (c[:, 1] >= 1) & (c[:, 0] <= w - 2) & (c[:, 1] <= h - 2)
    synthetic = dataclasses.replace(base, image=image, image_float=image_float, noise_sigma=float(noise_sigma),
                                    background=float(white))
    return synthetic, inside


CHARUCO_SCENARIOS = {
    # name: (squares, marker fraction, legacy, square px, tilt deg, blur px, noise levels, shift px)
    "charuco-frontal": ((8, 6), 0.75, False, 45.0, 8.0, 1.0, 2.0, (0.0, 0.0)),
    "charuco-tilted": ((8, 6), 0.75, False, 45.0, 55.0, 1.0, 2.0, (0.0, 0.0)),
    "charuco-blur2": ((8, 6), 0.75, False, 45.0, 8.0, 2.0, 2.0, (0.0, 0.0)),
    "charuco-noisy": ((8, 6), 0.75, False, 45.0, 8.0, 1.0, 7.0, (0.0, 0.0)),
    "charuco-small": ((12, 9), 0.78, False, 24.0, 15.0, 0.8, 2.0, (0.0, 0.0)),
    "charuco-cut": ((8, 6), 0.75, False, 55.0, 15.0, 1.0, 2.0, (-260.0, 40.0)),
    "charuco-legacy": ((6, 6), 0.75, True, 45.0, 20.0, 1.0, 2.0, (0.0, 0.0)),
    "charuco-occluded": ((8, 6), 0.75, False, 45.0, 8.0, 1.0, 2.0, (0.0, 0.0)),
}
"""ChArUco benchmark scenarios, 640x480, hfov 60 deg, k1 = -0.05, k2 = 0.01, DICT_5X5_100, 25 mm squares.

``charuco-small``: markers at 78 % of 24 px squares; ``charuco-cut``: the
board's left part is beyond the image border; ``charuco-legacy``: the pre-4.6
layout of a 6 x 6 board; ``charuco-occluded``: the frontal view behind the
two :data:`CHARUCO_OCCLUDERS`."""

CHARUCO_OCCLUDERS = {
    "charuco-occluded": (
        Occluder(((250.0, 150.0), (335.0, 170.0), (325.0, 262.0), (240.0, 240.0)), 120.0),  # a grey card
        Occluder(((380.0, 292.0), (555.0, 232.0), (562.0, 252.0), (387.0, 312.0)), 70.0),  # a dark bar
    ),
}
"""The occluders of a scenario, image pixels: the card covers four corners and
three markers, the bar two corners and parts of three markers."""


def make_charuco_scenario(name: str, *, seed: int = 0) -> tuple[SyntheticImage, NDArray[np.bool_], BoardSpec]:
    """Render one of :data:`CHARUCO_SCENARIOS`: (image with truth, corners inside the image, the board).

    The scenario's occluders, if any, are :data:`CHARUCO_OCCLUDERS` ``[name]``.
    """
    from calib.synth.poses import pose_looking_at

    if name not in CHARUCO_SCENARIOS:
        raise ValueError(f"name must be one of {', '.join(CHARUCO_SCENARIOS)}; got {name!r}")
    squares, fraction, legacy, square_px, tilt, blur, noise, shift = CHARUCO_SCENARIOS[name]
    board = BoardSpec.charuco(squares, 25.0, 25.0 * fraction, "DICT_5X5_100", legacy_pattern=legacy)
    camera = Camera.from_fov((640, 480), 60.0, dist=(-0.05, 0.01, 0.0, 0.0), fx_over_fy=1.01, principal_offset=(3.7, -2.6))
    chess = Board(board.pattern, board.square_size, margin=0.0)
    distance = float(camera.K[0, 0] * board.square_size / square_px)
    rvec, tvec = pose_looking_at(chess, camera, distance=distance, tilt_deg=tilt, tilt_axis_deg=30.0,
                                 roll_deg=4.0, shift_px=shift)
    synthetic, inside = render_charuco(camera, rvec, tvec, board, blur_sigma=blur, noise_sigma=noise, rng=seed,
                                       name=name, occluders=CHARUCO_OCCLUDERS.get(name, ()))
    return synthetic, inside, board
