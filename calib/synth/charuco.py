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
board, in image pixels) are a third layer, by the same linearity: under a
polygon the scene radiance is its grey instead of the board's (OpenCV's
drawing of the board, chessboard and markers), and that difference is
point-sampled at 16 x 16 sub-samples per pixel over the polygon's bounding
box (the markers under it are taken out of the marker layer on that layer's
own sub-samples), blurred with the same Gaussian and averaged over the
pixel.  The polygon's edges snap to the sub-sample grid (its area to 0.01 %), and
the chessboard's edges under it leave a trace of the exact layer less its
sub-sampled copy: at most 0.31 grey levels of a contrast of 190 inside the
occluders of :data:`CHARUCO_OCCLUDERS`.  Farther than ``3 blur sigma + 1 px``
from every polygon the image is the board's (to 0.04 levels), and
:func:`occluded_corners` flags the corners nearer than that.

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
_KERNEL_SIGMAS = 4.0
"""Reach of the blur around an occluder, sigmas (OpenCV's Gaussian kernel is cut at about 3)."""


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
    """(H sub, W sub) bool: the sub-samples (centres at ``(i + 0.5) / sub - 0.5`` pixels) inside an occluder.

    Even-odd rule on each row of sub-sample centres, the crossings of the
    polygon's edges half-open in y (a centre exactly on an edge counts on one
    side only, so the count is unbiased).
    """
    h, w = shape
    xs = (np.arange(w * sub) + 0.5) / sub - 0.5
    ys = (np.arange(h * sub) + 0.5) / sub - 0.5
    out = np.zeros((h * sub, w * sub), dtype=bool)
    for occ in occluders:
        v = occ.vertices
        x0, y0 = v[:, 0], v[:, 1]
        x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
        rows = (y0 <= ys[:, None]) != (y1 <= ys[:, None])  # (rows, edges): the edge crosses the row
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = np.where(rows, x0 + (ys[:, None] - y0) / (y1 - y0) * (x1 - x0), np.inf)
        out |= (np.sum(xc[:, None, :] < xs[None, :, None], axis=2) % 2).astype(bool)
    return out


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


_SUB_OCCLUDER = 16
"""Sub-samples per pixel side of an occluder's layer (on its bounding box only)."""


def _add_occluder(layer: NDArray[np.float64], occ: Occluder, front, camera: Camera, rvec, tvec, board: BoardSpec,
                  chess: NDArray[np.float64], scale: float, blur_sigma: float, black: float, white: float) -> None:
    """Add one occluder's (occluder - chessboard) radiance, blurred and pixel-averaged, to `layer` (grey levels).

    On :data:`_SUB_OCCLUDER` sub-samples per pixel side over the polygon's
    bounding box and the blur's reach: the chessboard's radiance there is
    `chess` (0 black, 1 white, in OpenCV's drawing's frame; white paper
    around it), point-sampled through the exact inverse map; the markers
    under the polygon are taken out of the marker layer on its own
    sub-samples.  The sub-samples under an occluder of `front` are left to it.
    """
    h, w = layer.shape
    sub = _SUB_OCCLUDER
    reach = int(np.ceil(_KERNEL_SIGMAS * blur_sigma)) + 2
    lo = np.maximum(np.floor(occ.vertices.min(axis=0)).astype(int) - reach, 0)
    hi = np.minimum(np.ceil(occ.vertices.max(axis=0)).astype(int) + reach + 1, (w, h))
    if np.any(hi <= lo):
        return
    bw, bh = hi - lo
    off = (np.arange(sub) + 0.5) / sub - 0.5
    xs = (lo[0] + np.arange(bw)[:, None] + off[None, :]).reshape(-1)
    ys = (lo[1] + np.arange(bh)[:, None] + off[None, :]).reshape(-1)
    p, ok = unproject_to_board(np.stack(np.meshgrid(xs, ys), axis=-1), camera, rvec, tvec)
    iu = np.rint(np.where(ok, (p[..., 0] + board.square_size) * scale - 0.5, -1)).astype(np.int64)
    iv = np.rint(np.where(ok, (p[..., 1] + board.square_size) * scale - 0.5, -1)).astype(np.int64)
    on_board = ok & (iu >= 0) & (iv >= 0) & (iu < chess.shape[1]) & (iv < chess.shape[0])
    radiance = np.ones(on_board.shape)  # contrast units: 0 black, 1 white (the paper)
    radiance[on_board] = chess[iv[on_board], iu[on_board]]
    shifted = [dataclasses.replace(o, polygon=tuple(map(tuple, o.vertices - lo))) for o in (occ, *front)]
    mask = _fill((int(bh), int(bw)), shifted[:1], sub)
    if len(shifted) > 1:
        mask &= ~_fill((int(bh), int(bw)), shifted[1:], sub)
    diff = np.where(mask, (occ.grey - black) / (white - black) - radiance, 0.0)
    if blur_sigma > 0:
        diff = cv2.GaussianBlur(diff, (0, 0), blur_sigma * sub, borderType=cv2.BORDER_CONSTANT)
    layer[lo[1]:hi[1], lo[0]:hi[0]] += diff.reshape(bh, sub, bw, sub).mean(axis=(1, 3)) * (white - black)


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
    if len(occluders):  # no marker under an occluder, on the same sub-samples (the chessboard: _add_occluder)
        layer[_fill((h, w), occluders, _SUB)] = 0.0
    if blur_sigma > 0:
        layer = np.asarray(cv2.GaussianBlur(layer, (0, 0), blur_sigma * _SUB), dtype=np.float64)
    layer = layer.reshape(h, _SUB, w, _SUB).mean(axis=(1, 3)) * (white - black)
    for k, occ in enumerate(occluders):  # the later occluders in front of the earlier ones
        _add_occluder(layer, occ, occluders[k + 1:], camera, rvec, tvec, board, tex - diff, scale, blur_sigma,
                      black, white)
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
