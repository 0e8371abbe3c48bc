"""The observation model: which points of which board each camera saw, in which frame.

Pure data on numpy arrays, at the bottom of the package: detection produces
it, both calibration backends consume it, and ``corners.vnl``, ``run.json``
and the report read it.

* A :class:`Board` is the calibration object: its points by id, in the board
  frame, from the configuration.  A chessboard's ids are its inner corners in
  OpenCV's order (row-major, columns fastest), so id ``j * cols + i`` is the
  corner of row j, column i.
* An :class:`Observation` is one (camera, frame): the image it came from, the
  ids of the board points it saw, their image points, and per point the
  detector's 1-sigma and status.  A full chessboard view is simply an
  observation that saw every id.
* :class:`Observations` is the collection, indexed by camera and frame.  A
  single-camera run is the one-camera case, not a separate path.

Conventions: image points are (x, y) pixels, integer values at pixel centres
(OpenCV's); board points are (x, y, 0) in the board frame, in the board's
unit (the unit of its square size).  A pose ``rt_cam_board`` maps board
points into the camera frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BOARD_KINDS",
    "IMAGE_STATUSES",
    "Board",
    "ImageRecord",
    "Observation",
    "Observations",
    "STATUS_ERROR",
    "STATUS_FOUND",
    "STATUS_NO_BOARD",
    "STATUS_REJECTED",
    "STATUS_SIZE",
    "STATUS_UNREADABLE",
    "STATUS_USED",
    "board_object_points",
]

BOARD_KINDS = ("chessboard", "charuco")
"""The kinds of board calib knows."""


def board_object_points(pattern_size: tuple[int, int], square_size: float) -> NDArray[np.float64]:
    """Inner-corner positions of a flat chessboard, in OpenCV's corner order.

    Parameters
    ----------
    pattern_size : (int, int)
        Inner corners per row (cols) and per column (rows).
    square_size : float
        Side of one square, in the caller's unit.

    Returns
    -------
    (cols * rows, 3) float64 ndarray
        ``(i * square_size, j * square_size, 0)`` for row j, column i.

    Examples
    --------
    >>> board_object_points((3, 2), 30.0)[[0, 1, 3]]
    array([[ 0.,  0.,  0.],
           [30.,  0.,  0.],
           [ 0., 30.,  0.]])
    """
    cols, rows = pattern_size
    j, i = np.mgrid[0:rows, 0:cols]
    return np.stack([i.ravel() * square_size, j.ravel() * square_size, np.zeros(cols * rows)], axis=1).astype(
        np.float64
    )


@dataclass(frozen=True)
class Board:
    """A calibration board: its points by id, in the board frame.

    Attributes
    ----------
    kind : {"chessboard", "charuco"}
        The board's kind.
    pattern : (int, int)
        Inner corners per row and per column (OpenCV's ``patternSize``); for
        a ChArUco board its chessboard corners, ``(squares_x - 1, squares_y - 1)``.
    square_size : float
        Side of one square, in `unit`.
    unit : str
        Unit of `square_size`, of the object points and of the translations.
    marker_size : float or None
        ChArUco only: side of one marker, in `unit` (less than `square_size`).
    dictionary : str or None
        ChArUco only: OpenCV's predefined dictionary name, e.g. ``"DICT_4X4_1000"``.
    legacy_pattern : bool
        ChArUco only: the pre-4.6 layout (``CharucoBoard.setLegacyPattern``).
    first_marker_id : int
        ChArUco only: id of the board's first marker (the others follow).

    Notes
    -----
    A ChArUco board's point ids are OpenCV's ``charucoIds``: id
    ``j * (squares_x - 1) + i`` is the chessboard corner of row j, column i,
    the same order as a chessboard's.  Its object points are placed like a
    chessboard's, with id 0 at the origin: OpenCV's ``getChessboardCorners``
    are these plus ``(square_size, square_size, 0)`` (the origin of OpenCV's
    ChArUco frame is the board's outer corner).  Intrinsics do not depend on
    the origin; both backends use this one.

    Examples
    --------
    >>> board = Board.chessboard((9, 6), 30.0)
    >>> board.n_points, board.object_points[10].tolist()
    (54, [30.0, 30.0, 0.0])
    """

    kind: str
    pattern: tuple[int, int]
    square_size: float
    unit: str = "mm"
    marker_size: float | None = None
    dictionary: str | None = None
    legacy_pattern: bool = False
    first_marker_id: int = 0

    def __post_init__(self) -> None:
        if self.kind not in BOARD_KINDS:
            raise ValueError(f"kind must be one of {', '.join(BOARD_KINDS)}; got {self.kind!r}")
        cols, rows = self.pattern
        if cols < 2 or rows < 2:
            raise ValueError(f"pattern must be at least (2, 2) inner corners; got {self.pattern!r}")
        if not self.square_size > 0:
            raise ValueError(f"square_size must be positive; got {self.square_size!r}")
        if self.kind == "charuco":
            if self.marker_size is None or not 0 < self.marker_size < self.square_size:
                raise ValueError(f"marker_size must be positive and less than square_size {self.square_size!r}; "
                                 f"got {self.marker_size!r}")
            if not self.dictionary:
                raise ValueError("a ChArUco board needs its dictionary, e.g. 'DICT_4X4_1000'")
            if self.first_marker_id < 0:
                raise ValueError(f"first_marker_id must be >= 0; got {self.first_marker_id!r}")

    @classmethod
    def chessboard(cls, pattern: tuple[int, int], square_size: float, unit: str = "mm") -> Board:
        """A chessboard of `pattern` inner corners and squares of `square_size` `unit`."""
        return cls("chessboard", (int(pattern[0]), int(pattern[1])), float(square_size), unit)

    @classmethod
    def charuco(cls, squares: tuple[int, int], square_size: float, marker_size: float, dictionary: str, *,
                legacy_pattern: bool = False, first_marker_id: int = 0, unit: str = "mm") -> Board:
        """A ChArUco board of `squares` (x, y) squares, as ``cv2.aruco.CharucoBoard`` describes it.

        Examples
        --------
        >>> board = Board.charuco((8, 8), 25.4, 19.05, "DICT_4X4_1000")
        >>> board.pattern, board.n_points, board.squares, board.n_markers
        ((7, 7), 49, (8, 8), 32)
        """
        sx, sy = int(squares[0]), int(squares[1])
        return cls("charuco", (sx - 1, sy - 1), float(square_size), unit, float(marker_size), str(dictionary),
                   bool(legacy_pattern), int(first_marker_id))

    @classmethod
    def from_config(cls, board_config) -> Board:
        """The board of a :class:`calib.config.BoardConfig`."""
        if getattr(board_config, "type", "chessboard") == "charuco":
            cols, rows = board_config.pattern
            return cls.charuco((cols + 1, rows + 1), board_config.square_size, board_config.marker_size,
                               board_config.dictionary, legacy_pattern=board_config.legacy_pattern,
                               first_marker_id=board_config.first_marker_id, unit=board_config.unit)
        return cls.chessboard(board_config.pattern, board_config.square_size, board_config.unit)

    @property
    def squares(self) -> tuple[int, int]:
        """(squares_x, squares_y): squares per row and per column, ``pattern + 1``."""
        return self.pattern[0] + 1, self.pattern[1] + 1

    @property
    def n_markers(self) -> int:
        """ChArUco markers on the board (one per white square), 0 for a chessboard."""
        if self.kind != "charuco":
            return 0
        sx, sy = self.squares
        return (sx * sy) // 2

    @property
    def n_points(self) -> int:
        """Number of point ids, ``cols * rows`` for a chessboard."""
        return self.pattern[0] * self.pattern[1]

    @property
    def ids(self) -> NDArray[np.intp]:
        """All point ids, ``0 .. n_points - 1``."""
        return np.arange(self.n_points)

    @property
    def object_points(self) -> NDArray[np.float64]:
        """(n_points, 3) board-frame positions of every id, in `unit`."""
        return board_object_points(self.pattern, self.square_size)

    @property
    def grid(self) -> tuple[int, int, float]:
        """(cols, rows, spacing): the regular grid of a chessboard, as mrcal wants it."""
        return self.pattern[0], self.pattern[1], self.square_size


@dataclass
class Observation:
    """What one camera saw of the board in one frame.

    Attributes
    ----------
    camera : str
        The camera's name.
    frame : str
        The frame's key, unique per camera (the image's file name).
    ids : (M,) intp ndarray
        Board point ids the detector reported, increasing.
    points : (M, 2) float64 ndarray
        Their image points, (x, y) pixels; NaN rows for points the detector
        reported but could not place (e.g. the refiner failed).
    sigma_px : (M,) float64 ndarray
        1-sigma position uncertainty of each point, pixels (NaN if none).
    status : (M,) object ndarray of str
        The detector's status code of each point (``ok``, or why not; see
        :class:`calib.refine.CornerStatus`).
    path : Path or None
        The image file.
    image_size : (int, int) or None
        (width, height) of the image, pixels.
    method : str
        The detector method.
    reason : (M,) object ndarray of str
        Why each point has its status, in words ("" where there is nothing to say).
    """

    camera: str
    frame: str
    ids: NDArray[np.intp]
    points: NDArray[np.float64]
    sigma_px: NDArray[np.float64]
    status: NDArray
    path: Path | None = None
    image_size: tuple[int, int] | None = None
    method: str = ""
    reason: NDArray = field(default_factory=lambda: np.zeros(0, dtype=object))

    def __post_init__(self) -> None:
        self.ids = np.asarray(self.ids, dtype=np.intp).reshape(-1)
        m = len(self.ids)
        self.points = np.asarray(self.points, dtype=np.float64).reshape(m, 2)
        self.sigma_px = np.asarray(self.sigma_px, dtype=np.float64).reshape(m)
        self.status = np.asarray(self.status, dtype=object).reshape(m)
        reason = np.asarray([] if self.reason is None else self.reason, dtype=object)
        self.reason = np.full(m, "", dtype=object) if reason.size == 0 else reason.reshape(m)

    @classmethod
    def full_view(cls, camera: str, frame: str, points: NDArray, *, sigma_px: NDArray | None = None,
                  status: NDArray | None = None, **kwargs) -> Observation:
        """An observation of every id of a board, from (N, 2) points in id order (NaN rows allowed)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        n = len(points)
        return cls(camera, frame, np.arange(n), points,
                   np.full(n, np.nan) if sigma_px is None else sigma_px,
                   np.full(n, "ok", dtype=object) if status is None else status, **kwargs)

    @property
    def located(self) -> NDArray[np.bool_]:
        """(M,) which reported points have a position."""
        return np.isfinite(self.points).all(axis=1)

    def dense_points(self, n_points: int) -> NDArray[np.float64]:
        """(n_points, 2) image points by id, NaN for ids not seen or not placed."""
        out = np.full((n_points, 2), np.nan)
        out[self.ids] = self.points
        return out

    def dense_sigma(self, n_points: int) -> NDArray[np.float64]:
        """(n_points,) 1-sigma by id, pixels, NaN where unknown or not seen."""
        out = np.full(n_points, np.nan)
        out[self.ids] = self.sigma_px
        return out

    def dense_status(self, n_points: int, *, missing: str = "not seen") -> NDArray:
        """(n_points,) detector status by id; `missing` for ids not reported."""
        out = np.full(n_points, missing, dtype=object)
        out[self.ids] = self.status
        return out


@dataclass
class Observations:
    """Every observation of one board, indexed by camera and frame.

    Attributes
    ----------
    board : Board
    views : list of Observation
        In the order they were made (per camera, the images' order).
    """

    board: Board
    views: list[Observation] = field(default_factory=list)

    def __post_init__(self) -> None:
        keys = [(v.camera, v.frame) for v in self.views]
        if len(set(keys)) != len(keys):
            dup = next(k for k in keys if keys.count(k) > 1)
            raise ValueError(f"observations must be unique per (camera, frame); got {dup!r} twice")
        for v in self.views:
            if len(v.ids) and (v.ids.min() < 0 or v.ids.max() >= self.board.n_points):
                raise ValueError(f"{v.frame}: point ids must be within 0..{self.board.n_points - 1}")

    @classmethod
    def from_arrays(
        cls,
        board: Board,
        image_points: NDArray,
        *,
        sigma_px: NDArray | None = None,
        image_size: tuple[int, int] | None = None,
        camera: str = "camera",
        frames: Sequence[str] | None = None,
    ) -> Observations:
        """One camera's full-board views from a (V, N, 2) array (NaN rows for points not located).

        Examples
        --------
        >>> board = Board.chessboard((3, 2), 1.0)
        >>> obs = Observations.from_arrays(board, np.zeros((4, 6, 2)), image_size=(64, 48))
        >>> obs.cameras, obs.frames("camera")[:2], obs.dense("camera")[0].shape
        (['camera'], ['view0', 'view1'], (4, 6, 2))
        """
        pts = np.asarray(image_points, dtype=np.float64)
        if pts.ndim != 3 or pts.shape[1:] != (board.n_points, 2):
            raise ValueError(f"image_points must have shape (V, {board.n_points}, 2) for this board; got {pts.shape}")
        n_views = len(pts)
        sigma = np.full(pts.shape[:2], np.nan) if sigma_px is None else np.asarray(sigma_px, dtype=np.float64)
        if sigma.shape != pts.shape[:2]:
            raise ValueError(f"sigma_px must have shape {pts.shape[:2]}; got {sigma.shape}")
        names = [f"view{i}" for i in range(n_views)] if frames is None else list(frames)
        if len(names) != n_views:
            raise ValueError(f"frames must name each of the {n_views} views; got {len(names)}")
        size = None if image_size is None else (int(image_size[0]), int(image_size[1]))
        return cls(board, [Observation.full_view(camera, names[i], pts[i], sigma_px=sigma[i], image_size=size)
                           for i in range(n_views)])

    def __iter__(self) -> Iterator[Observation]:
        return iter(self.views)

    def __len__(self) -> int:
        return len(self.views)

    @property
    def cameras(self) -> list[str]:
        """Camera names, in order of first appearance."""
        return list(dict.fromkeys(v.camera for v in self.views))

    def of_camera(self, camera: str) -> list[Observation]:
        """One camera's observations, in order."""
        return [v for v in self.views if v.camera == camera]

    def frames(self, camera: str) -> list[str]:
        """One camera's frame keys, in order."""
        return [v.frame for v in self.views if v.camera == camera]

    def get(self, camera: str, frame: str) -> Observation | None:
        """The observation of (camera, frame), or None."""
        return next((v for v in self.views if v.camera == camera and v.frame == frame), None)

    def image_size(self, camera: str) -> tuple[int, int] | None:
        """(width, height) of a camera's images, pixels (the first observation that knows it)."""
        return next((v.image_size for v in self.of_camera(camera) if v.image_size is not None), None)

    def dense(self, camera: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One camera's views as arrays by id.

        Returns
        -------
        image_points : (V, N, 2) float64 ndarray
            (x, y) pixels, NaN for points not seen or not placed.
        sigma_px : (V, N) float64 ndarray
            1-sigma per point, pixels, NaN where unknown.
        """
        views = self.of_camera(camera)
        n = self.board.n_points
        if not views:
            return np.zeros((0, n, 2)), np.zeros((0, n))
        return (np.stack([v.dense_points(n) for v in views]), np.stack([v.dense_sigma(n) for v in views]))


STATUS_FOUND = "found"
STATUS_USED = "used"
STATUS_REJECTED = "rejected"
STATUS_NO_BOARD = "no board"
STATUS_UNREADABLE = "unreadable"
STATUS_SIZE = "size mismatch"
STATUS_ERROR = "error"
IMAGE_STATUSES = (STATUS_FOUND, STATUS_USED, STATUS_REJECTED, STATUS_NO_BOARD, STATUS_UNREADABLE, STATUS_SIZE,
                  STATUS_ERROR)
"""What can happen to an image: ``found`` (board located; after calibration
``used`` or ``rejected``), ``no board``, ``unreadable``, ``size mismatch``,
``error`` (the detector failed unexpectedly)."""


@dataclass
class ImageRecord:
    """What happened to one image of a run, with its observation when a board was found.

    Attributes
    ----------
    path : Path
    status : str
        One of :data:`IMAGE_STATUSES`.
    reason : str
        Why, for every status but found/used.
    image_size : (int, int) or None
        (width, height) in pixels, None if unreadable.
    observation : Observation or None
        The board points the detector reported (None without a board).
    method : str
        Detector method.
    seconds : float
        Time spent reading and detecting this image.
    coarse : (N, 2) float64 ndarray or None
        The board finder's coarse corners the detector refined (grid order,
        pixels), for another refiner to start from; None if there are none.
    label : str
        The image's name in the run when it is not the file name: its path
        relative to the run's folder (``left/img01.png``) for images found in
        subfolders; "" otherwise.
    """

    path: Path
    status: str
    reason: str = ""
    image_size: tuple[int, int] | None = None
    observation: Observation | None = None
    method: str = ""
    seconds: float = 0.0
    coarse: NDArray[np.float64] | None = field(default=None, repr=False)
    label: str = ""

    @property
    def name(self) -> str:
        """The image's name in the run: `label`, else the file name."""
        return self.label or self.path.name

    def named(self, name: str) -> None:
        """Name the image `name` in the run (its observation's frame too)."""
        self.label = "" if name == self.path.name else name
        if self.observation is not None:
            self.observation.frame = name

    @property
    def has_board(self) -> bool:
        return self.observation is not None and self.status in (STATUS_FOUND, STATUS_USED, STATUS_REJECTED)

    @property
    def corners(self) -> NDArray[np.float64] | None:
        """(M, 2) image points of the observation, by id (NaN rows not placed), or None."""
        return None if self.observation is None else self.observation.points

    @property
    def sigma_px(self) -> NDArray[np.float64] | None:
        """(M,) 1-sigma of the observation's points, pixels, or None."""
        return None if self.observation is None else self.observation.sigma_px

    @property
    def corner_status(self) -> NDArray | None:
        """(M,) detector status of the observation's points, or None."""
        return None if self.observation is None else self.observation.status
